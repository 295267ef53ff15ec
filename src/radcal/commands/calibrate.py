"""`radcal calibrate PROBLEM -o DIR [--loss NAME | --all-losses] [--monte-carlo K] [--config FILE]
[--estimate-range-offset] [--force] [--radar-frame NAME] [--lidar-frame NAME] [--parent radar|lidar] [--json]`.

Reads a problem (format v1), calibrates it, and writes result.json and the exports (calibration
yaml/json, URDF joint, ROS static transforms, Boreas txt) into DIR; with --all-losses one
sub-folder per configuration and summary.json. A problem without samples.csv runs the
configurations that need none (rep, rep+ray).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from radcal.commands.choices import Loss, Parent, value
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
    from radcal.config import CalibConfig, MonteCarloConfig


def load_calib_configs(path: Path | None) -> tuple[CalibConfig, MonteCarloConfig]:
    """(CalibConfig, MonteCarloConfig) from a YAML with `calib:` / `monte_carlo:` sections (a run.yaml).

    The Monte Carlo runs only when asked for: by --monte-carlo, or by the file's own monte_carlo
    section (RunConfig's default of 100 runs is for `radcal run`)."""
    from radcal.config import RunConfig, read_yaml, validate_config

    raw = read_yaml(path) if path is not None else {}
    run = validate_config(RunConfig, raw, path)
    mc = run.monte_carlo
    if not (isinstance(raw, dict) and "monte_carlo" in raw):
        mc = mc.model_copy(update={"runs": 0})
    return run.calib, mc


def _loss_names(problem: Any, loss: str | None, all_losses: bool, default: str) -> list[str]:
    """The configurations to run: --loss, the config's, or (--all-losses) the paper's four that the problem allows."""
    from radcal.calib.losses import needs_samples
    from radcal.cli import err_console
    from radcal.types import LOSS_NAMES

    if not all_losses:
        return [loss or default]
    names = [n for n in LOSS_NAMES if problem.has_samples or not needs_samples(n)]
    skipped = [n for n in LOSS_NAMES if n not in names]
    if skipped:
        err_console.print(f"radcal: {', '.join(skipped)} skipped: the problem has no samples.csv "
                          "(the regression needs the radar samples)", markup=False, highlight=False)
    return names


def _calibrate_with_bar(problem: Any, names: list[str], calib: Any, mc: Any) -> dict[str, Any]:
    """calibrate_with_uncertainty for each configuration, drawing a progress bar per configuration."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
    )

    from radcal.calib import calibrate_with_uncertainty
    from radcal.cli import err_console
    from radcal.interrupts import raise_if_interrupted

    results = {}
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  console=err_console, transient=True, disable=not err_console.is_terminal) as bar:
        for name in names:
            cfg = calib.model_copy(update={"loss": name})
            task = bar.add_task(f"{name}: optimising", total=None)

            def fit_progress(done: int, total: int, _t: Any = task) -> None:
                raise_if_interrupted()
                bar.update(_t, completed=done, total=total)

            def mc_progress(done: int, runs: int, _t: Any = task, _name: str = name) -> None:
                raise_if_interrupted()
                if done == 0:  # the Monte Carlo starts
                    bar.update(_t, description=f"{_name}: Monte Carlo", completed=0, total=runs)
                else:
                    bar.update(_t, completed=done)

            results[name] = calibrate_with_uncertainty(
                problem, cfg, mc, progress=fit_progress, mc_progress=mc_progress)
            bar.remove_task(task)
    return results


def _table(console: Any, results: dict[str, Any], truth: Any) -> None:
    from rich import box
    from rich.table import Table

    from radcal.geometry import transform_to_parameters

    table = Table(title="T_radar_lidar: roll, pitch, yaw in deg; x, y, z in m", box=box.SIMPLE_HEAD, pad_edge=False)
    for col in ("", "roll", "pitch", "yaw", "x", "y", "z", "s", "conv"):
        table.add_column(col, justify="left" if not col else "right", no_wrap=True)
    ref = None
    if truth is not None:
        ref = transform_to_parameters(truth)
        table.add_row("truth", *[f"{v:.3f}" for v in ref], "", "")
    for name, r in results.items():
        p = r.parameters
        table.add_row(name, *[f"{v:.3f}" for v in p], f"{r.elapsed_s:.1f}", "yes" if r.converged else "NO")
        if r.uncertainty is not None:
            src = {"monte_carlo": "MC", "curvature": "curv", "jackknife": "jk"}.get(r.uncertainty.source, r.uncertainty.source)
            table.add_row(f"  std {src}", *[f"{v:.3f}" for v in r.uncertainty.std], "", "")
        if ref is not None:
            table.add_row("  error", *[f"{v:+.3f}" for v in p - ref], "", "")
    console.print(table)


EXAMPLES = examples(
    "radcal calibrate runs/p -o runs/cal --loss rep",
    "radcal calibrate runs/p -o runs/cal --all-losses --monte-carlo 20 --radar-frame navtech --lidar-frame os_sensor",
    "radcal calibrate runs/p -o runs/cal --json | jq .results.energy.parameters",
)


def register(app: typer.Typer) -> None:  # long only by its typer option declarations (one per CLI option)
    @app.command("calibrate", epilog=EXAMPLES)
    def calibrate_cmd(
        problem_dir: Path = typer.Argument(..., metavar="PROBLEM", help="Problem folder (format v1: problem.yaml, observations.csv, samples.csv)."),
        out: Path = typer.Option(..., "--out", "-o", metavar="DIR", help="Folder to write result.json and the exports into."),
        loss: Loss | None = typer.Option(None, "--loss", case_sensitive=False, help="Loss configuration (default: the config's calib.loss, energy); rep, mlp, mlp+ray and rep+ray are the paper's."),
        all_losses: bool = typer.Option(False, "--all-losses", help="Run the paper's four configurations."),
        monte_carlo_runs: int | None = typer.Option(None, "--monte-carlo", min=0, metavar="K", help="K Monte Carlo runs on random 50% subsamples, K >= 0 (default: none)."),
        config_file: Path | None = typer.Option(None, "--config", metavar="FILE", help="YAML with calib: and monte_carlo: sections (start one with `radcal config`)."),
        estimate_range_offset: bool = typer.Option(False, "--estimate-range-offset", help="Fit a radar range offset jointly."),
        force: bool = typer.Option(False, "--force", help="Replace what is in --out."),
        radar_frame: str = radar_frame_option(),
        lidar_frame: str = lidar_frame_option(),
        parent: Parent = parent_option(),
        as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
    ) -> None:
        """Calibrate T_radar_lidar from a problem folder and write result.json and the exports."""
        from radcal.calib import check_loss
        from radcal.calib.summary import result_folder_name, write_calibration_summary
        from radcal.cli import console, err_console
        from radcal.errors import ConfigError
        from radcal.io.outputs import check_output_dir, prepare_output_dir
        from radcal.io.problem import read_problem
        from radcal.io.result import write_result

        loss_name = value(loss)
        frames = export_frames(radar_frame, lidar_frame, parent)
        if loss_name is not None and all_losses:
            raise ConfigError("give --loss NAME or --all-losses, not both")
        inputs = {"problem folder": problem_dir}
        check_output_dir(out, force, "calibration output folder", inputs=inputs)  # before any work
        calib, mc = load_calib_configs(config_file)
        if estimate_range_offset:
            calib = calib.model_copy(update={"estimate_range_offset": True})
        if monte_carlo_runs is not None:
            mc = mc.model_copy(update={"runs": monte_carlo_runs})
        problem = read_problem(problem_dir)
        names = _loss_names(problem, loss_name, all_losses, calib.loss)
        for name in names:
            check_loss(problem, name)  # a refusal is one line, before any file is written
        results = _calibrate_with_bar(problem, names, calib, mc)
        prepare_output_dir(out, force, "calibration output folder", inputs=inputs)  # after the work: Ctrl-C leaves --out as it was

        folders = {}
        for name, result in results.items():
            folder = out / result_folder_name(name) if all_losses else out
            write_result(result, folder, problem_dir=problem_dir)
            write_frame_exports(result, folder, frames)
            folders[name] = folder
        if all_losses:
            write_calibration_summary(out, problem_dir, results)
        for r in results.values():
            for w in r.warnings:
                err_console.print(f"radcal: warning: {w}", markup=False, highlight=False)
        if as_json:
            print_json(_json_summary(results, folders, problem.T_radar_lidar_true))
            return
        _table(console, results, problem.T_radar_lidar_true)
        for name, r in results.items():
            if "beam_constraint" in r.extras:
                from radcal.calib.energy.constraints import beam_constraint_line

                console.print(f"{name}: {beam_constraint_line(r.extras['beam_constraint'])}", markup=False)
            source = (r.extras.get("energy") or {}).get("elevation_pattern")
            if source and source != "learnt from this problem":  # calib.energy.elevation_pattern_file was set
                console.print(f"{name}: elevation pattern {source}", markup=False, highlight=False)
        console.print(f"wrote {', '.join(str(f / 'result.json') for f in folders.values())}", markup=False)


def _json_summary(results: dict[str, Any], folders: dict[str, Path], truth: Any) -> dict[str, Any]:
    doc: dict[str, Any] = {"results": {n: result_summary(r, folders[n]) for n, r in results.items()}}
    if truth is not None:
        doc["T_radar_lidar_true"] = [[float(v) for v in row] for row in truth]
    return doc
