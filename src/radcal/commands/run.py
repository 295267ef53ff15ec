"""`radcal run DATASET --out RUN [--from STAGE] [--to STAGE] [--config FILE] [--force]`, and one
command per front-end stage (`radcal stops|map|targets|radar DATASET --out RUN`: the run up to
that stage). Finished stages are kept in RUN and reused; a changed config re-runs what it affects.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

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


def run_command(dataset: Path, out: Path, from_stage: str | None, to_stage: str | None, config_file: Path | None, force: bool) -> None:
    from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

    from radcal.cli import console
    from radcal.config import RunConfig
    from radcal.pipeline import load_run_config, run_pipeline

    config = load_run_config(config_file) if config_file is not None else RunConfig()
    t0 = time.perf_counter()
    columns = (SpinnerColumn(finished_text="-"), TextColumn("{task.description}"), TimeElapsedColumn())
    with Progress(*columns, console=console, transient=False) as bar:
        tasks: dict[str, Any] = {}

        def on_stage(stage: str, what: str) -> None:
            if what == "start":
                tasks[stage] = bar.add_task(f"{stage}", total=None)
            elif what == "loaded":
                bar.add_task(f"{stage}: cached", total=1, completed=1)
            elif what == "done" and stage in tasks:
                bar.update(tasks[stage], total=1, completed=1, description=f"{stage}: done")

        def progress(stage: str, text: str) -> None:
            if stage in tasks:
                bar.update(tasks[stage], description=f"{stage}: {text}")

        result = run_pipeline(dataset, out, config, from_stage=from_stage, to_stage=to_stage, force=force,
                              progress=progress, on_stage=on_stage)  # fmt: skip
    for stage, summary in result.summaries.items():
        tag = "cached" if stage in result.loaded else f"{summary.elapsed_s:.1f} s"
        console.print(f"  {_summary_line(stage, summary)}  [{tag}]", markup=False, highlight=False)
    for w in result.warnings:
        console.print(f"  warning: {w}", markup=False, highlight=False)
    console.print(f"run {out}: ran {', '.join(result.ran) or 'nothing'} in {time.perf_counter() - t0:.1f} s", markup=False)


def register(app: typer.Typer) -> None:
    @app.command("run")
    def run(
        dataset: Path = typer.Argument(..., help="Dataset folder (format v1)."),
        out: Path = typer.Option(..., "--out", "-o", help="Run folder: artefacts of every stage; an earlier run of the same dataset is resumed."),
        from_stage: str | None = typer.Option(None, "--from", help="Re-run from this stage: stops, map, targets, radar, calibrate, evaluate."),
        to_stage: str | None = typer.Option(None, "--to", help="Stop after this stage."),
        config: Path | None = typer.Option(None, "--config", help="RunConfig YAML (sections stops, map, targets, radar, calib, ...)."),
        force: bool = typer.Option(False, "--force", help="Replace the run folder's contents."),
    ) -> None:
        """Dataset to calibration: stops, maps, targets, radar returns, calibrate, report (cached per stage)."""
        run_command(dataset, out, from_stage, to_stage, config, force)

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
        dataset: Path = typer.Argument(..., help="Dataset folder (format v1)."),
        out: Path = typer.Option(..., "--out", "-o", help="Run folder (shared with radcal run)."),
        config: Path | None = typer.Option(None, "--config", help="RunConfig YAML."),
        force: bool = typer.Option(False, "--force", help="Replace the run folder's contents."),
        rerun: bool = typer.Option(False, "--rerun", help=f"Re-run {stage} even when cached."),
    ) -> None:
        run_command(dataset, out, stage if rerun else None, stage, config, force)

    command.__doc__ = helps[stage]
    app.command(stage)(command)
