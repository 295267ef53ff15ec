"""`radcal demo [--out DIR] [--force] [--seed N] [--mc-runs K] [--path auto|full|problem]`: simulate a
paper-like dataset, calibrate it, write the report (radcal.demo does it) and print the headline numbers.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from radcal.commands.choices import DemoPath
from radcal.commands.help import examples
from radcal.demo import DEMO_MC_RUNS

if TYPE_CHECKING:
    from radcal.demo import DemoResult


EXAMPLES = examples(
    "radcal demo                          # runs/demo/report.html, about 2.5 minutes",
    "radcal demo -o runs/demo2 --path problem --mc-runs 3 --force",
)


def register(app: typer.Typer) -> None:
    @app.command("demo", epilog=EXAMPLES)
    def demo(
        out: Path = typer.Option(Path("runs/demo"), "--out", "-o", metavar="DIR", help="Folder for the dataset, the run and the report."),
        force: bool = typer.Option(False, "--force", help="Replace an earlier demo in that folder."),
        seed: int = typer.Option(0, "--seed", metavar="N", help="Seed of the simulation."),
        mc_runs: int = typer.Option(DEMO_MC_RUNS, "--mc-runs", metavar="K", help="Monte Carlo runs per configuration (paper: 100)."),
        path: DemoPath = typer.Option(DemoPath.auto, "--path", case_sensitive=False, help="Which end-to-end path: full (simulated recording through the front end), problem (a simulated problem straight to the calibration) or auto (today: full)."),
    ) -> None:
        """Simulate a paper-like dataset with known truth, calibrate it end to end, and write the report."""
        from radcal.cli import console, err_console
        from radcal.demo import demo as run_demo

        t0 = time.perf_counter()
        with err_console.status("radcal demo") as status:
            result = run_demo(out, force=force, seed=seed, mc_runs=mc_runs, path=path.value,
                              say=lambda text: status.update(f"radcal demo: {text}"))
        _print_summary(console, result, time.perf_counter() - t0)


def _print_summary(console: Any, s: DemoResult, elapsed_s: float) -> None:
    from radcal.types import PARAMETER_NAMES

    console.print(f"radcal demo ({s.path} path) finished in {elapsed_s:.0f} s:")
    for step in s.steps:
        console.print(f"  - {step}", markup=False, highlight=False, soft_wrap=True)
    h = s.headline
    v = h["values"]
    console.print(f"T_radar_lidar ({h['config']}): roll {v['roll']:.3f} pitch {v['pitch']:.3f} yaw {v['yaw']:.3f} deg, "
                  f"x {v['x']:.4f} y {v['y']:.4f} z {v['z']:.4f} m", markup=False, soft_wrap=True)
    if h["errors"]:
        e = h["errors"]
        console.print("error vs ground truth: " + ", ".join(
            f"{p} {e[p]:+.3f} {'deg' if i < 3 else 'cm'}" for i, p in enumerate(PARAMETER_NAMES)), markup=False, soft_wrap=True)
    if h["reprojection"]:
        console.print(f"median reprojection error {h['reprojection']['median_cm']:.2f} cm", markup=False, soft_wrap=True)
    if h["levels"]:
        console.print("constrained: " + ", ".join(f"{p} {lvl}" for p, lvl in h["levels"].items()), markup=False, soft_wrap=True)
    console.print(f"report: {s.report['html'].resolve()}", markup=False, highlight=False, soft_wrap=True)
