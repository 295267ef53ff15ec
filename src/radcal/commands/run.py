"""`radcal run DATASET -o RUN [--from STAGE] [--to STAGE] [--config FILE] [--force] [--json]` (and the
ROS frame options of the exports), and one
command per front-end stage (`radcal stops|map|targets|radar DATASET --out RUN`: the run up to
that stage). Finished stages are kept in RUN and reused; a changed config re-runs what it affects.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from radcal.commands.choices import Parent, Stage, value
from radcal.commands.help import examples
from radcal.commands.outputs import (
    JSON_HELP,
    export_frames,
    lidar_frame_option,
    parent_option,
    print_json,
    radar_frame_option,
    result_summary,
    write_frame_exports,
)

if TYPE_CHECKING:
    from radcal.types import StageSummary

FRONTEND_STAGES = ("stops", "map", "targets", "radar")


def _summary_line(stage: str, s: StageSummary) -> str:
    from radcal import types as t

    if isinstance(s, t.StopsSummary):
        return "stops: " + ", ".join(f"{k} {v} ({s.method[k]})" for k, v in s.stops.items())
    if isinstance(s, t.MapSummary):
        return "map: " + ", ".join(f"{k} {v} registered (fitness {s.median_fitness[k]:.2f})" for k, v in s.registered.items())
    if isinstance(s, t.TargetsSummary):
        return "targets: " + ", ".join(f"{k} {v}/{s.expected}" for k, v in s.found.items())
    if isinstance(s, t.RadarSummary):
        return f"radar: {s.observations} observations of {s.candidates} target sightings, {s.samples} samples"
    if isinstance(s, t.CalibrateSummary):
        xyz = ", ".join(f"{v:.4f}" for v in s.xyz_m)
        rpy = ", ".join(f"{v:.3f}" for v in s.rpy_deg)
        return f"calibrate ({s.loss}): T_radar_lidar xyz [{xyz}] m, rpy [{rpy}] deg"
    if isinstance(s, t.EvaluateSummary):
        return f"report: {s.report}"
    return stage


def run_command(dataset: Path, out: Path, from_stage: str | None, to_stage: str | None, config_file: Path | None,
                force: bool, frames: dict[str, str] | None = None, as_json: bool = False) -> None:
    from radcal.cli import console, err_console
    from radcal.config import RunConfig
    from radcal.pipeline import load_run_config, run_pipeline

    config = load_run_config(config_file) if config_file is not None else RunConfig()
    t0 = time.perf_counter()
    with _stage_progress(err_console) as (progress, on_stage):
        result = run_pipeline(dataset, out, config, from_stage=from_stage, to_stage=to_stage, force=force,
                              progress=progress, on_stage=on_stage)  # fmt: skip
    if frames is not None and result.result is not None:
        write_frame_exports(result.result, out / "calibrate", frames)
    for w in result.warnings:
        err_console.print(f"radcal: warning: {w}", markup=False, highlight=False)
    elapsed_s = time.perf_counter() - t0
    if as_json:
        print_json(_json_summary(out, result, elapsed_s))
        return
    for stage, summary in result.summaries.items():
        tag = "cached" if stage in result.loaded else f"{summary.elapsed_s:.1f} s"
        console.print(f"  {_summary_line(stage, summary)}  [{tag}]", markup=False, highlight=False)
    console.print(f"run {out}: ran {', '.join(result.ran) or 'nothing'} in {elapsed_s:.1f} s", markup=False)


@contextmanager
def _stage_progress(err_console: Any) -> Iterator[tuple[Callable[[str, str], None], Callable[[str, str], None]]]:
    """run_pipeline's progress and on_stage callbacks, drawing one line per stage on a terminal's stderr."""
    from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

    from radcal.interrupts import raise_if_interrupted

    columns = (SpinnerColumn(finished_text="-"), TextColumn("{task.description}"), TimeElapsedColumn())
    with Progress(*columns, console=err_console, transient=False, disable=not err_console.is_terminal) as bar:
        tasks: dict[str, Any] = {}

        def on_stage(stage: str, what: str) -> None:
            raise_if_interrupted()
            if what == "start":
                tasks[stage] = bar.add_task(f"{stage}", total=None)
            elif what == "loaded":
                bar.add_task(f"{stage}: cached", total=1, completed=1)
            elif what == "done" and stage in tasks:
                bar.update(tasks[stage], total=1, completed=1, description=f"{stage}: done")

        def progress(stage: str, text: str) -> None:
            raise_if_interrupted()
            if stage in tasks:
                bar.update(tasks[stage], description=f"{stage}: {text}")

        yield progress, on_stage


def _json_summary(out: Path, result: Any, elapsed_s: float) -> dict[str, Any]:
    doc: dict[str, Any] = {
        "run": str(out),
        "ran": list(result.ran),
        "cached": list(result.loaded),
        "elapsed_s": elapsed_s,
        "stages": {stage: _summary_line(stage, s) for stage, s in result.summaries.items()},
        "warnings": list(result.warnings),
    }
    if result.result is not None:
        doc["calibration"] = result_summary(result.result, out / "calibrate")
    if result.report is not None:
        doc["report"] = str(result.report)
    return doc


EXAMPLES = examples(
    "radcal run data/quick -o runs/quick",
    "radcal run data/quick -o runs/quick --from radar --config my.yaml --lidar-frame os_sensor",
)
_STAGE_HELP = "stops, map, targets, radar, calibrate or evaluate"


def register(app: typer.Typer) -> None:
    @app.command("run", epilog=EXAMPLES)
    def run(
        dataset: Path = typer.Argument(..., metavar="DATASET", help="Dataset folder (format v1)."),
        out: Path = typer.Option(..., "--out", "-o", metavar="DIR", help="Run folder: artefacts of every stage; an earlier run of the same dataset is resumed."),
        from_stage: Stage | None = typer.Option(None, "--from", case_sensitive=False, metavar="STAGE", help=f"Re-run from this stage: {_STAGE_HELP}."),
        to_stage: Stage | None = typer.Option(None, "--to", case_sensitive=False, metavar="STAGE", help=f"Stop after this stage: {_STAGE_HELP} (default: evaluate, the last)."),
        config: Path | None = typer.Option(None, "--config", metavar="FILE", help="RunConfig YAML (sections stops, map, targets, radar, calib, ...; start one with `radcal config`)."),
        force: bool = typer.Option(False, "--force", help="Replace the run folder's contents."),
        radar_frame: str = radar_frame_option(),
        lidar_frame: str = lidar_frame_option(),
        parent: Parent = parent_option(),
        as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
    ) -> None:
        """Dataset to calibration: stops, maps, targets, radar returns, calibrate, report (cached per stage)."""
        frames = export_frames(radar_frame, lidar_frame, parent)
        run_command(dataset, out, value(from_stage), value(to_stage), config, force, frames, as_json)

    for stage in FRONTEND_STAGES:
        _register_stage(app, stage)


def _register_stage(app: typer.Typer, stage: str) -> None:
    helps = {
        "stops": "Find the static stops of every scene (IMU, else lidar motion).",
        "map": "Register every stop's lidar sweep into one map per scene (runs stops first if needed).",
        "targets": "Find and fit the reflectors in the scene maps (runs the stages before if needed).",
        "radar": "Find each target's radar return and write the calibration problem (RUN/problem).",
    }

    def command(
        dataset: Path = typer.Argument(..., metavar="DATASET", help="Dataset folder (format v1)."),
        out: Path = typer.Option(..., "--out", "-o", metavar="DIR", help="Run folder (shared with radcal run)."),
        config: Path | None = typer.Option(None, "--config", metavar="FILE", help="RunConfig YAML."),
        force: bool = typer.Option(False, "--force", help="Replace the run folder's contents."),
        rerun: bool = typer.Option(False, "--rerun", help=f"Re-run {stage} even when cached."),
    ) -> None:
        run_command(dataset, out, stage if rerun else None, stage, config, force)

    command.__doc__ = helps[stage]
    app.command(stage, epilog=examples(f"radcal {stage} data/quick -o runs/quick"))(command)
