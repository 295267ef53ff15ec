"""`radcal export RESULT -o DIR [--radar-frame NAME] [--lidar-frame NAME] [--parent radar|lidar]`: write
a calibration's exports (calibration.yaml/.json, URDF joint, ROS 1/ROS 2 static transforms, Boreas txt)
again, with the frame names of your robot's tf tree, from a result.json that calibrate or run wrote.

`radcal export-pattern RESULT... -o FILE.csv`: the energy configuration's learnt elevation pattern (the
mean of several results' on datasets of one radar) as an elevation pattern file (docs/formats.md), for
calib.energy.elevation_pattern_file on the same radar.
"""

from __future__ import annotations

from pathlib import Path

import typer

from radcal.commands.choices import Parent
from radcal.commands.help import examples
from radcal.commands.outputs import export_frames, lidar_frame_option, parent_option, radar_frame_option

PATTERN_EXAMPLES = examples(
    "radcal export-pattern runs/cal -o navtech_elevation.csv",
    "radcal export-pattern runs/day1/calibrate runs/day2/calibrate runs/day3/calibrate -o navtech_elevation.csv",
)
EXAMPLES = examples(
    "radcal export runs/cal -o ros/ --radar-frame navtech --lidar-frame os_sensor",
    "radcal export runs/quick/calibrate/result.json -o ros/ --parent lidar --force",
)


def _one_result(path: Path, config: str | None):  # -> CalibrationResult
    from radcal.errors import ConfigError, RadcalError
    from radcal.io.result import read_result

    file = path / "result.json" if path.is_dir() else path
    if not file.is_file():
        raise RadcalError("no result.json here (give a calibrate or run output, or its result.json)", path)
    results = read_result(file)
    if config is not None:
        if config not in results:
            raise ConfigError(f"--config {config}: no such configuration in this result (have: {', '.join(results)})", file)
        return results[config]
    if len(results) > 1:
        raise ConfigError(f"this result holds {', '.join(results)}: choose one with --config NAME", file)
    return next(iter(results.values()))


def register(app: typer.Typer) -> None:
    @app.command("export", epilog=EXAMPLES)
    def export_cmd(
        result_path: Path = typer.Argument(..., metavar="RESULT", help="A result.json, or the folder holding it (radcal calibrate's --out, RUN/calibrate)."),
        out: Path = typer.Option(..., "--out", "-o", metavar="DIR", help="Folder to write the exports into."),
        config: str | None = typer.Option(None, "--config", metavar="NAME", help="Which configuration, when the result holds several."),
        radar_frame: str = radar_frame_option(),
        lidar_frame: str = lidar_frame_option(),
        parent: Parent = parent_option(),
        force: bool = typer.Option(False, "--force", help="Overwrite earlier exports in --out."),
    ) -> None:
        """Write a calibration's exports (URDF joint, tf static transforms, YAML/JSON, Boreas txt) with your frame names."""
        from radcal.cli import console
        from radcal.io.exports import write_exports

        frames = export_frames(radar_frame, lidar_frame, parent)
        result = _one_result(result_path, config)
        out.mkdir(parents=True, exist_ok=True)
        paths = write_exports(result, out, uncertainty=result.uncertainty, force=force, **frames)  # type: ignore[arg-type]
        console.print(f"wrote {out}: {', '.join(p.name for p in paths.values())} "
                      f"({frames['parent_frame']} -> {frames['child_frame']})", markup=False, highlight=False)

    @app.command("export-pattern", epilog=PATTERN_EXAMPLES)
    def export_pattern_cmd(
        result_paths: list[Path] = typer.Argument(..., metavar="RESULT", help="One or more result.json (or the folders holding them) of the energy configuration on datasets of the same radar: the file is the mean of their learnt patterns (dB)."),
        out: Path = typer.Option(..., "--out", "-o", metavar="FILE", help="The elevation pattern CSV to write."),
        config: str | None = typer.Option(None, "--config", metavar="NAME", help="Which configuration, when a result holds several."),
        force: bool = typer.Option(False, "--force", help="Overwrite an earlier file."),
    ) -> None:
        """Write the learnt elevation pattern of energy results as a file for calib.energy.elevation_pattern_file."""
        from radcal.cli import console
        from radcal.io.elevation_pattern import learnt_pattern, mean_pattern, write_elevation_pattern
        from radcal.io.outputs import check_output_file, open_output_file

        patterns = [learnt_pattern(_one_result(path, config).extras.get("elevation_pattern"), path) for path in result_paths]
        pattern = mean_pattern(patterns)
        # never over a result it reads, --force or not (a folder's result.json is the input)
        inputs = [("result", p / "result.json" if p.is_dir() else p) for p in result_paths]
        check_output_file(out, force, "elevation pattern file", inputs=inputs)
        open_output_file(out)
        names = ", ".join(str(p) for p in result_paths)
        write_elevation_pattern(out, pattern, comment=f"radcal export-pattern: the mean learnt pattern of {names}")
        console.print(f"wrote {out}: the learnt pattern of {len(patterns)} result(s), {len(pattern.elevation_deg)} "
                      f"elevations, {pattern.elevation_deg[0]:g} to {pattern.elevation_deg[-1]:g} deg",
                      markup=False, highlight=False)
