"""Regenerate the report images of docs/report.md (docs/img/report_*.png) from three simulated runs.

    .venv/bin/python docs/gen_report_images.py   # about 3-4 minutes on 2 shared cores

- good: the simulator's `paper` preset as a problem with 7 stops per scene (about 100
  observations, like `radcal demo`), calibrated with rep, mlp and energy; Monte Carlo (10 runs
  at 50%) for rep and energy;
- wrong initial guess: the same problem with the initial guess 8 deg and 40 cm off on every
  axis (the simulator's mount.guess_error_deg / guess_error_m), rep and energy;
- moved target: the good problem with target 1 of scene_01 moved 36 cm (0.3 m in x, 0.2 m in
  y of its lidar pose) in the second half of that scene's stops, as if knocked between stops,
  rep and energy.

Each report is built by radcal.evaluate.report.build_report exactly as `radcal report` builds
it; its figures are downscaled and palette-quantised here so the docs stay small. The numbers
docs/report.md quotes are printed as JSON at the end.
"""

from __future__ import annotations

import dataclasses
import io
import json
import sys
import time
from pathlib import Path

import numpy as np
from PIL import Image

from radcal.calib import calibrate
from radcal.calib.montecarlo import monte_carlo
from radcal.config import CalibConfig, MonteCarloConfig
from radcal.evaluate import metrics
from radcal.evaluate.report import ReportInput, build_report
from radcal.sim import simulate_problem
from radcal.types import CalibrationProblem, CalibrationResult

IMG = Path(__file__).with_name("img")
MAX_WIDTH_PX = 760  # readable in a browser, a fifth of the bytes of the report's own figures
COLOURS = 96  # palette size of the saved PNGs; plots have few colours

SIM = {"scene": {"stops": 7}}
WRONG_GUESS = {"mount": {"guess_error_deg": 8.0, "guess_error_m": 0.4}}
MOVED = ("scene_01", 1, (0.3, 0.2, 0.0))  # scene, target, shift in the lidar frame (m)

# which figures of which run docs/report.md shows
SHOWN = {
    "good": ("fig-6", "fig-7", "fig-8", "fig-9", "fig-10", "elevation-pattern", "loss-curves", "overlay"),
    "wrongguess": ("fig-6", "fig-7", "overlay"),
    "moved": ("fig-6",),
}


def small_png(png: bytes) -> bytes:
    """The figure at most MAX_WIDTH_PX wide with a COLOURS palette."""
    im = Image.open(io.BytesIO(png)).convert("RGB")
    if im.width > MAX_WIDTH_PX:
        im = im.resize((MAX_WIDTH_PX, round(im.height * MAX_WIDTH_PX / im.width)), Image.LANCZOS)
    out = io.BytesIO()
    im.quantize(COLOURS, method=Image.Quantize.MEDIANCUT).save(out, format="PNG", optimize=True)
    return out.getvalue()


def with_monte_carlo(problem: CalibrationProblem, result: CalibrationResult, runs: int = 10) -> CalibrationResult:
    mcr = monte_carlo(problem, CalibConfig(loss=result.loss), MonteCarloConfig(runs=runs, fraction=0.5, seed=0))
    return dataclasses.replace(result, monte_carlo=mcr.parameters, uncertainty=mcr.uncertainty)


def move_target(problem: CalibrationProblem, scene: str, target: int, shift_m: tuple[float, float, float]
                ) -> tuple[CalibrationProblem, list[int]]:
    """The problem with one target's lidar pose shifted in the later half of its scene's stops."""
    rows = [k for k in range(problem.num_observations) if problem.scene[k] == scene and problem.target[k] == target]
    stops = sorted({int(problem.stop[k]) for k in rows})
    moved = [k for k in rows if int(problem.stop[k]) >= stops[len(stops) // 2]]
    T = problem.T_lidar_target.copy()
    T[moved, :3, 3] += np.asarray(shift_m)
    return dataclasses.replace(problem, T_lidar_target=T), [int(problem.obs_id[k]) for k in moved]


def summary(report, problem: CalibrationProblem, results: dict[str, CalibrationResult]) -> dict:
    t = report.tables
    out = {"observations": problem.num_observations, "primary": t["primary"],
           "verdict": t["verdict"]["lines"], "levels": t["verdict"]["levels"],
           "reprojection": {r["config"]: {"median_cm": round(r["median_cm"], 2), "max_cm": round(r["max_cm"], 2),
                                          "outside_beam": r["outside_beam_bound"], "n": r["count"]}
                            for r in t["reprojection"]},
           "errors": {r["config"]: {k: round(r[k], 3) for k in ("roll", "pitch", "yaw", "x", "y", "z")}
                      for r in t["errors"]},
           "worst": [{k: (round(v, 2) if isinstance(v, float) else v) for k, v in r.items()
                      if k in ("obs_id", "scene", "stop", "target", "error_cm", "robust_z")} for r in t["residuals"][:6]],
           "warnings": {n: list(r.warnings) for n, r in results.items()}}
    for n, r in results.items():
        err = r.extras.get("regression_error")
        if err:
            out[f"{n}_regression_median_abs"] = {k: round(float(np.median(np.abs(v))), 2) for k, v in err.items()}
            out[f"{n}_regression_iterations"] = r.extras.get("regression_iterations")
    return out


def main() -> int:
    IMG.mkdir(exist_ok=True)
    t0 = time.perf_counter()
    good = simulate_problem(None, "paper", 0, **SIM)
    wrong = simulate_problem(None, "paper", 0, **SIM, **WRONG_GUESS)
    moved, moved_ids = move_target(good, *MOVED)
    runs = {
        "good": (good, {"rep": with_monte_carlo(good, calibrate(good, CalibConfig(loss="rep"))),
                        "mlp": calibrate(good, CalibConfig(loss="mlp")),
                        "energy": with_monte_carlo(good, calibrate(good, CalibConfig(loss="energy")))}, "energy"),
        "wrongguess": (wrong, {n: calibrate(wrong, CalibConfig(loss=n)) for n in ("rep", "energy")}, "rep"),
        "moved": (moved, {n: calibrate(moved, CalibConfig(loss=n)) for n in ("rep", "energy")}, "rep"),
    }
    facts: dict = {"moved_obs_id": moved_ids}
    total = 0
    for label, (problem, results, primary) in runs.items():
        report = build_report(ReportInput(results=results, problem=problem, primary=primary,
                                          T_radar_lidar_true=problem.T_radar_lidar_true,
                                          title=f"radcal report ({label})"))
        for key in SHOWN[label]:
            data = small_png(report.figures[key])
            (IMG / f"report_{label}_{key}.png").write_bytes(data)
            total += len(data)
        facts[label] = summary(report, problem, results)
        facts[label]["initial_error"] = [round(float(v), 3) for v in
                                         metrics.parameter_errors(problem.T_radar_lidar_initial,
                                                                  problem.T_radar_lidar_true).per_axis]
    facts["bytes"] = total
    facts["seconds"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(facts, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
