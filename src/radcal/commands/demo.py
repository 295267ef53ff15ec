"""`radcal demo [--out DIR] [--force]`: simulate a paper-like dataset, calibrate it, write the report.

It runs the newest end-to-end path that works (and says which):

1. full: `radcal.sim.simulate_dataset` (paper preset, reduced lidar resolution so it fits the
   time budget), then `radcal.pipeline.run_pipeline` (stops, maps, targets, radar, calibrate,
   evaluate) on it;
2. problem: `radcal.sim.simulate_problem` (the simulator's direct problem, no front end);

then, either way, `radcal.calib.calibrate_all` for the paper's four configurations, radcal's
`energy` configuration, and a small Monte Carlo of each on the problem. `--path auto` picks DEMO_AUTO_PATH.

Either way it writes DIR/report.html (and report.csv, report.json) and prints the headline numbers.
Budget: at most 5 minutes on 2 cores.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np
import typer

log = logging.getLogger(__name__)

DEMO_PRESET = "paper"
# Full lidar resolution (OS1-128 x 2048) costs most of the time budget in ray casting and
# registration; 1024 columns keep the targets well sampled at 25 m (0.35 deg per column).
DEMO_SIM_OVERRIDES: dict[str, Any] = {"lidar": {"columns": 1024}, "scene": {"stops": 7}}
# 5 scenes x 7 stops x 3 targets gives about 100 observations, the paper's 104 pairs; the preset's
# 20 stops per scene give about 280, which costs three times the optimiser time for the demo.
DEMO_PROBLEM_OVERRIDES: dict[str, Any] = {"scene": {"stops": 7}}
# The Monte Carlo covers every configuration since the MLP's 8-sample defaults: a 100-run Monte
# Carlo of mlp takes 155 s on the 276-observation paper problem (BENCHMARKS.md), so the demo's 10
# runs of each on ~100 observations add seconds, and Fig. 8 shows all five.
DEMO_MC_RUNS = 10
# What `--path auto` (and `make demo`) runs: the full pipeline. Measured on an idle 2-core machine
# (2026-12-13): 107 s in all (simulate 29 s, pipeline 36 s, the five configurations 25 s, the
# Monte Carlo 11 s), within the 5-minute budget.
DEMO_AUTO_PATH = "full"


def register(app: typer.Typer) -> None:
    @app.command("demo")
    def demo(
        out: Path = typer.Option(Path("runs/demo"), "--out", "-o", help="Folder for the dataset, the run and the report."),
        force: bool = typer.Option(False, "--force", help="Replace an earlier demo in that folder."),
        seed: int = typer.Option(0, "--seed", help="Seed of the simulation."),
        mc_runs: int = typer.Option(DEMO_MC_RUNS, "--mc-runs", help="Monte Carlo runs per configuration (paper: 100)."),
        path: str = typer.Option("auto", "--path", help="auto | full | problem: which end-to-end path to run."),
    ) -> None:
        """Simulate a paper-like dataset with known truth, calibrate it end to end, and write the report."""
        from radcal.cli import console
        from radcal.errors import ConfigError

        if path not in ("auto", "full", "problem"):
            raise ConfigError(f"--path must be auto, full or problem, not '{path}'")
        t0 = time.perf_counter()
        with console.status("radcal demo") as status:
            summary = run_demo(out, force=force, seed=seed, mc_runs=mc_runs, path=path,
                               say=lambda text: status.update(f"radcal demo: {text}"))
        _print_summary(console, summary, time.perf_counter() - t0)


@dataclasses.dataclass
class DemoSummary:
    out: Path
    path: str  # "full" or "problem"
    steps: list[str]
    report: dict[str, Path]
    headline: dict[str, Any]


def _need(module: str, name: str) -> Any:
    """`module.name`, or a one-line error saying that this part of radcal is not in this build yet."""
    import importlib

    from radcal.errors import MissingDependencyError

    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError):
        raise MissingDependencyError(f"radcal demo needs {module}.{name}, which this build does not have yet") from None


def _full_path_available() -> bool:
    try:
        _need("radcal.pipeline", "run_pipeline")
        _need("radcal.sim", "simulate_dataset")
    except Exception:
        return False
    return True


def run_demo(out: Path, *, force: bool = False, seed: int = 0, mc_runs: int = DEMO_MC_RUNS, path: str = "auto",
             say: Callable[[str], None] = lambda text: None) -> DemoSummary:
    """Library side of `radcal demo` (no printing): returns what it did and where the report is."""
    from radcal.commands.report import write_run_report
    from radcal.errors import MissingDependencyError
    from radcal.io.atomic import prepare_output_dir

    out = Path(out)
    chosen = path
    if path == "auto":
        chosen = "full" if DEMO_AUTO_PATH == "full" and _full_path_available() else "problem"
    if chosen == "full" and not _full_path_available():
        raise MissingDependencyError("--path full needs radcal.sim.simulate_dataset and radcal.pipeline.run_pipeline, "
                                     "which this build does not have yet; use --path problem")
    prepare_output_dir(out, force, what="demo folder")
    steps = _demo_full(out, seed, mc_runs, say) if chosen == "full" else _demo_problem(out, seed, mc_runs, say)
    say("writing the report")
    report = write_run_report(out, out / "report.html", force=True, notes=steps)
    tables = json.loads(report["json"].read_text())
    return DemoSummary(out=out, path=chosen, steps=steps, report=report, headline=_headline(tables))


def _demo_full(out: Path, seed: int, mc_runs: int, say: Callable[[str], None]) -> list[str]:
    from radcal.config import RunConfig

    run_pipeline = _need("radcal.pipeline", "run_pipeline")
    simulate_dataset = _need("radcal.sim", "simulate_dataset")

    steps = []
    say("simulating a paper-like dataset")
    t = time.perf_counter()
    dataset = simulate_dataset(out / "dataset", preset=DEMO_PRESET, seed=seed, **DEMO_SIM_OVERRIDES)
    steps.append(f"simulated dataset '{DEMO_PRESET}' (seed {seed}, lidar {DEMO_SIM_OVERRIDES['lidar']}) "
                 f"in {time.perf_counter() - t:.0f} s: {dataset}")
    config = RunConfig()
    config.monte_carlo.runs = mc_runs
    say("running the pipeline (stops, maps, targets, radar, calibrate)")
    t = time.perf_counter()
    run_pipeline(dataset, out / "run", config)
    steps.append(f"ran the full pipeline on it in {time.perf_counter() - t:.0f} s: {out / 'run'}")
    from radcal.io.problem import read_problem

    steps += _calibrate_configs(read_problem(out / "run" / "problem"), out / "run" / "configs", seed, mc_runs, say)
    return steps


def _demo_problem(out: Path, seed: int, mc_runs: int, say: Callable[[str], None]) -> list[str]:
    from radcal.io.problem import write_problem

    simulate_problem = _need("radcal.sim", "simulate_problem")

    steps = []
    say("simulating a paper-like calibration problem")
    t = time.perf_counter()
    problem = simulate_problem(None, DEMO_PRESET, seed, **DEMO_PROBLEM_OVERRIDES)
    write_problem(problem, out / "problem")
    steps.append(f"simulated the '{DEMO_PRESET}' preset's calibration problem directly (seed {seed}, "
                 f"{DEMO_PROBLEM_OVERRIDES['scene']['stops']} stops per scene, "
                 f"{problem.num_observations} observations) in {time.perf_counter() - t:.0f} s, without the "
                 f"front end (stops, maps, target fits, radar detection: `radcal demo --path full`)")
    steps += _calibrate_configs(problem, out / "calibrate", seed, mc_runs, say)
    return steps


def _calibrate_configs(problem, folder: Path, seed: int, mc_runs: int, say: Callable[[str], None]) -> list[str]:
    """The paper's four configurations and their Monte Carlo on `problem`, one result.json each under folder."""
    from radcal.config import CalibConfig, MonteCarloConfig

    calibrate_all = _need("radcal.calib", "calibrate_all")
    steps = []
    say("calibrating the paper's four configurations")
    t = time.perf_counter()
    config = CalibConfig()
    results = calibrate_all(problem, config, progress=lambda name, done, total: say(
        f"calibrating {name}: {done}/{total}") if done % 25 == 0 else None)
    steps.append(f"calibrated {', '.join(results)} in {time.perf_counter() - t:.0f} s")
    say("calibrating radcal's energy configuration")
    t = time.perf_counter()
    results["energy"] = _need("radcal.calib", "calibrate")(problem, config.model_copy(update={"loss": "energy"}))
    steps.append(f"calibrated energy (radcal's structured beam and reflector model) in {time.perf_counter() - t:.0f} s")
    if mc_runs > 0:
        say(f"Monte Carlo, {mc_runs} runs per configuration")
        t = time.perf_counter()
        mc = MonteCarloConfig(runs=mc_runs, fraction=0.5, seed=seed)
        with_mc, how = _with_monte_carlo(problem, results, config, mc, say)
        steps.append(f"Monte Carlo of {', '.join(results)}: {how} in {time.perf_counter() - t:.0f} s")
        results.update(with_mc)
    for name, res in results.items():
        _write_result(res, folder / name.replace("+", "_"))
    return steps


def _with_monte_carlo(problem, results: dict, config, mc, say: Callable[[str], None]) -> tuple[dict, str]:
    """Each result with its Monte Carlo runs and their uncertainty attached (when radcal.calib has one)."""
    try:
        monte_carlo = _need("radcal.calib", "monte_carlo")
    except Exception:
        return results, "not run (radcal.calib.monte_carlo is not in this build yet)"
    out = {}
    for name, res in results.items():
        say(f"Monte Carlo of {name}, {mc.runs} runs")
        mcr = monte_carlo(problem, config.model_copy(update={"loss": name}), mc)
        runs = _first_attr(mcr, ("parameters", "runs", "monte_carlo"))
        unc = _first_attr(mcr, ("uncertainty",))
        update: dict[str, Any] = {}
        if runs is not None:
            update["monte_carlo"] = np.asarray(runs, dtype=float)
        if unc is not None:
            update["uncertainty"] = unc
        out[name] = dataclasses.replace(res, **update)
    return out, f"{mc.runs} runs at {mc.fraction:.0%} of the observations per configuration"


def _first_attr(obj: Any, names: tuple[str, ...]) -> Any:
    for n in names:
        if isinstance(obj, dict) and n in obj:
            return obj[n]
        if hasattr(obj, n):
            return getattr(obj, n)
    return None


def _write_result(result, folder: Path) -> None:
    """result.json and the exports (YAML, URDF, ROS tf, ...) of one configuration."""
    from radcal.io.result import write_result

    write_result(result, folder)


def _headline(tables: dict[str, Any]) -> dict[str, Any]:
    primary = tables["primary"]
    values = next(r for r in tables["values"] if r["config"] == primary)
    err = next((r for r in tables["errors"] if r["config"] == primary), None)
    rep = next((r for r in tables["reprojection"] if r["config"] == primary), None)
    return {"config": primary, "values": values, "errors": err, "reprojection": rep,
            "levels": tables["verdict"]["levels"]}


def _print_summary(console: Any, s: DemoSummary, elapsed_s: float) -> None:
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
