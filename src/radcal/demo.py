"""The demo use-case: simulate a paper-like dataset with known truth, calibrate it, write the report.

    demo(out, path="full" | "problem", ...) -> DemoResult   (never prints; `radcal demo` prints it)

1. full: `radcal.sim.simulate_dataset` (paper preset, reduced lidar resolution so it fits the
   time budget), then `radcal.pipeline.run_pipeline` (stops, maps, targets, radar, calibrate,
   evaluate) on it;
2. problem: `radcal.sim.simulate_problem` (the simulator's direct problem, no front end);

then, either way, `radcal.calib.calibrate_all` for the paper's four configurations, radcal's
`energy` configuration, and a small Monte Carlo of each on the problem; DIR/report.html (and
report.csv, report.json). `path="auto"` runs DEMO_AUTO_PATH. Budget: at most 5 minutes on 2 cores
(docs/method.md, "The demo's budget", has the measured times).
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from radcal.errors import ConfigError

if TYPE_CHECKING:  # the simulator, the calibration and the pipeline load when the demo runs, not with the CLI
    from radcal.config import CalibConfig, MonteCarloConfig
    from radcal.types import CalibrationProblem, CalibrationResult

DEMO_PRESET = "paper"
# Full lidar resolution (OS1-128 x 2048) costs most of the time budget in ray casting and
# registration; 1024 columns keep the targets well sampled at 25 m (0.35 deg per column).
DEMO_SIM_OVERRIDES: dict[str, Any] = {"lidar": {"columns": 1024}, "scene": {"stops": 7}}
# 5 scenes x 7 stops x 3 targets gives about 100 observations, the paper's 104 pairs; the preset's
# 20 stops per scene give about 280, which costs three times the optimiser time for the demo.
DEMO_PROBLEM_OVERRIDES: dict[str, Any] = {"scene": {"stops": 7}}
# 10 Monte Carlo runs of every configuration on ~100 observations add seconds, and Fig. 8 shows all five.
DEMO_MC_RUNS = 10
# What `--path auto` (and `make demo`) runs: the full pipeline, within the budget (docs/method.md).
DEMO_AUTO_PATH = "full"
DEMO_PATHS = ("auto", "full", "problem")

Say = Callable[[str], None]
"""say(text) reports what the demo is doing now (the CLI shows it in its status line)."""


@dataclasses.dataclass
class DemoResult:
    """What `demo` did: the folder, the path it ran, one line per step, the report's files
    ({"html", "csv", "json"}) and the headline of the report's primary configuration."""

    out: Path
    path: str  # "full" or "problem"
    steps: list[str]
    report: dict[str, Path]
    headline: dict[str, Any]


def demo(out: Path, *, path: str = "auto", force: bool = False, seed: int = 0, mc_runs: int = DEMO_MC_RUNS,
         say: Say = lambda text: None) -> DemoResult:
    """Run the demo into `out` (refused if it holds an earlier one, unless force); see the module doc."""
    from radcal.commands.report import (
        write_run_report,  # the report use-case still lives with its command
    )
    from radcal.io.atomic import prepare_output_dir

    if path not in DEMO_PATHS:
        raise ConfigError(f"--path must be auto, full or problem, not '{path}'")
    out = Path(out)
    chosen = DEMO_AUTO_PATH if path == "auto" else path
    prepare_output_dir(out, force, what="demo folder")
    steps = _demo_full(out, seed, mc_runs, say) if chosen == "full" else _demo_problem(out, seed, mc_runs, say)
    say("writing the report")
    report = write_run_report(out, out / "report.html", force=True, notes=steps)
    tables = json.loads(report["json"].read_text())
    return DemoResult(out=out, path=chosen, steps=steps, report=report, headline=_headline(tables))


def _demo_full(out: Path, seed: int, mc_runs: int, say: Say) -> list[str]:
    from radcal.config import RunConfig
    from radcal.io.problem import read_problem
    from radcal.pipeline import run_pipeline
    from radcal.sim import simulate_dataset

    steps = []
    say("simulating a paper-like dataset")
    t = time.perf_counter()
    # force: demo() has prepared `out` (a user's file left in a sub-folder must not stop the demo)
    dataset = simulate_dataset(out / "dataset", preset=DEMO_PRESET, seed=seed, force=True, **DEMO_SIM_OVERRIDES)
    steps.append(f"simulated dataset '{DEMO_PRESET}' (seed {seed}, lidar {DEMO_SIM_OVERRIDES['lidar']}) "
                 f"in {time.perf_counter() - t:.0f} s: {dataset}")
    config = RunConfig()
    config.monte_carlo.runs = mc_runs
    say("running the pipeline (stops, maps, targets, radar, calibrate)")
    t = time.perf_counter()
    run_pipeline(dataset, out / "run", config, force=True)
    steps.append(f"ran the full pipeline on it in {time.perf_counter() - t:.0f} s: {out / 'run'}")
    steps += _calibrate_configs(read_problem(out / "run" / "problem"), out / "run" / "configs", seed, mc_runs, say)
    return steps


def _demo_problem(out: Path, seed: int, mc_runs: int, say: Say) -> list[str]:
    from radcal.io.problem import write_problem
    from radcal.sim import simulate_problem

    steps = []
    say("simulating a paper-like calibration problem")
    t = time.perf_counter()
    problem = simulate_problem(None, DEMO_PRESET, seed, **DEMO_PROBLEM_OVERRIDES)
    write_problem(problem, out / "problem", force=True)
    steps.append(f"simulated the '{DEMO_PRESET}' preset's calibration problem directly (seed {seed}, "
                 f"{DEMO_PROBLEM_OVERRIDES['scene']['stops']} stops per scene, "
                 f"{problem.num_observations} observations) in {time.perf_counter() - t:.0f} s, without the "
                 f"front end (stops, maps, target fits, radar detection: `radcal demo --path full`)")
    steps += _calibrate_configs(problem, out / "calibrate", seed, mc_runs, say)
    return steps


def _calibrate_configs(problem: CalibrationProblem, folder: Path, seed: int, mc_runs: int, say: Say) -> list[str]:
    """The paper's four configurations, energy, and their Monte Carlo on `problem`, one result.json each under folder."""
    from radcal.calib import calibrate, calibrate_all
    from radcal.calib.robust_covariance import with_robust_uncertainty
    from radcal.config import CalibConfig, MonteCarloConfig
    from radcal.io.result import write_result

    steps = []
    say("calibrating the paper's four configurations")
    t = time.perf_counter()
    config = CalibConfig()
    results = calibrate_all(problem, config, progress=lambda name, done, total: say(
        f"calibrating {name}: {done}/{total}") if done % 25 == 0 else None)
    steps.append(f"calibrated {', '.join(results)} in {time.perf_counter() - t:.0f} s")
    say("calibrating radcal's energy configuration")
    t = time.perf_counter()
    results["energy"] = calibrate(problem, config.model_copy(update={"loss": "energy"}))
    steps.append(f"calibrated energy (radcal's structured beam and reflector model) in {time.perf_counter() - t:.0f} s")
    # the verdict speaks of energy: its uncertainty from the jackknife over targets (radcal.calib.
    # robust_covariance), not the 50 % Monte Carlo below (the robustness figure, Fig. 8)
    say("jackknife of energy over the targets (its uncertainty)")
    t = time.perf_counter()
    results["energy"] = with_robust_uncertainty(problem, config.model_copy(update={"loss": "energy"}), results["energy"])
    unc = results["energy"].uncertainty
    steps.append(f"energy's uncertainty: a jackknife over the targets ({unc.source if unc else 'none'}) "
                 f"in {time.perf_counter() - t:.0f} s")
    if mc_runs > 0:
        say(f"Monte Carlo, {mc_runs} runs per configuration")
        t = time.perf_counter()
        mc = MonteCarloConfig(runs=mc_runs, fraction=0.5, seed=seed)
        results = _with_monte_carlo(problem, results, config, mc, say)
        steps.append(f"Monte Carlo of {', '.join(results)}: {mc.runs} runs at {mc.fraction:.0%} of the observations "
                     f"per configuration in {time.perf_counter() - t:.0f} s")
    for name, res in results.items():
        write_result(res, folder / name.replace("+", "_"))
    return steps


def _with_monte_carlo(problem: CalibrationProblem, results: dict[str, CalibrationResult], config: CalibConfig,
                      mc: MonteCarloConfig, say: Say) -> dict[str, CalibrationResult]:
    """Each result with its Monte Carlo runs (no warnings or extras: as the demo always did); their
    uncertainty becomes the primary one only where the result has no jackknife (attach_monte_carlo)."""
    from radcal.calib import attach_monte_carlo, monte_carlo

    out = {}
    for name, res in results.items():
        say(f"Monte Carlo of {name}, {mc.runs} runs")
        mcr = monte_carlo(problem, config.model_copy(update={"loss": name}), mc)
        out[name] = attach_monte_carlo(res, mcr, mc, annotate=False)
    return out


def _headline(tables: dict[str, Any]) -> dict[str, Any]:
    primary = tables["primary"]
    values = next(r for r in tables["values"] if r["config"] == primary)
    err = next((r for r in tables["errors"] if r["config"] == primary), None)
    rep = next((r for r in tables["reprojection"] if r["config"] == primary), None)
    return {"config": primary, "values": values, "errors": err, "reprojection": rep,
            "levels": tables["verdict"]["levels"]}
