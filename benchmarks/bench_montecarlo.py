"""The `energy` Monte Carlo (the paper's Fig. 8): its wall and CPU time, and whether its figure
(per-axis std and mean of the runs) is that of the runs at calibrate's solver budget (issue 18).

    OMP_NUM_THREADS=1 python benchmarks/bench_montecarlo.py [--problem tune|VARIANT:SEED] [--runs 100]
        [--budget config|reference|EVALS,TOL] [--warm-refit config|on|off] [--save DIR/NAME.npy] [--compare DIR/REF.npy] [--jobs 2]

--problem tune: the pipeline's paper-size problem (--problem-dir, default /tmp/s23/run/problem;
simulated as simulate_problem(None, "paper", 0) when absent); VARIANT:SEED: bench_accuracy's
variant (HELD_OUT ones included) of the paper preset. --budget config: MonteCarloConfig's
defaults (what `radcal calibrate` runs); reference: calibrate's own (200 evaluations, 1e-10).
CPU seconds are the parent's and its workers' (RUSAGE_CHILDREN). The figure is "the same" when,
per axis, the std is within STD_RTOL of the reference's and the mean within MEAN_IN_STD of its
std (fixed before measuring: the std of a std from 100 runs is ~7 %).

Held out (never tuned on; HELD_OUT_PROBLEMS): po_two_ray_sinc:0 and po_rcs_gain_spread:1 (session
24; the first rejected 15 evaluations, so it is half-tuned), po_two_ray_gaussian:2 (session 25, new).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import cpu_s_with_workers, machine_info  # noqa: E402

STD_RTOL = 0.10
MEAN_IN_STD = 0.1
HELD_OUT_PROBLEMS = ("po_two_ray_sinc:0", "po_rcs_gain_spread:1", "po_two_ray_gaussian:2")
AXES = ("roll_deg", "pitch_deg", "yaw_deg", "x_mm", "y_mm", "z_mm")


def load_problem(which: str, problem_dir: str):
    from radcal.sim import simulate_problem

    if which == "tune":
        if Path(problem_dir).exists():
            from radcal.io.problem import read_problem

            return read_problem(problem_dir)
        return simulate_problem(None, "paper", 0)
    from bench_accuracy import VARIANTS
    from radcal.sim import make_config

    variant, seed = which.split(":")
    return simulate_problem(None, "paper", int(seed), **VARIANTS[variant][1](make_config("paper")))


def _mc_config(budget: str, runs: int, warm_refit: str = "config"):
    from radcal.calib.energy.solver import SOLVE_MAX_NFEV, SOLVE_TOL
    from radcal.config import MonteCarloConfig

    warm = {} if warm_refit == "config" else {"warm_refit": warm_refit == "on"}
    if budget == "config":
        return MonteCarloConfig(runs=runs, **warm)
    if budget == "reference":  # calibrate's solves, cold refits
        return MonteCarloConfig(runs=runs, max_evaluations=SOLVE_MAX_NFEV, tol=SOLVE_TOL, warm_refit=False)
    evals, tol = budget.split(",")
    return MonteCarloConfig(runs=runs, max_evaluations=int(evals), tol=float(tol), **warm)


def figure(params: np.ndarray) -> dict[str, list[float]]:
    """Per-axis std and mean of the runs (degrees, millimetres)."""
    p = np.asarray(params, dtype=float).copy()
    p[:, 3:] *= 1000.0
    return {"std": [round(float(v), 5) for v in p.std(0, ddof=1)], "mean": [round(float(v), 5) for v in p.mean(0)]}


def compare(new: np.ndarray, ref: np.ndarray) -> dict:
    """The criteria against a reference set of the same runs, and the paired per-run differences."""
    a, b = np.asarray(new, dtype=float).copy(), np.asarray(ref, dtype=float).copy()
    a[:, 3:] *= 1000.0
    b[:, 3:] *= 1000.0
    s_ref = b.std(0, ddof=1)
    std_ratio = a.std(0, ddof=1) / s_ref
    mean_shift = (a.mean(0) - b.mean(0)) / s_ref
    d = np.abs(a - b) / s_ref
    return {"std_ratio": np.round(std_ratio, 4).tolist(), "mean_shift_in_std": np.round(mean_shift, 4).tolist(),
            "paired_median_in_std": np.round(np.median(d, 0), 4).tolist(),
            "paired_max_in_std": np.round(d.max(0), 4).tolist(),
            "same": bool(np.all(np.abs(std_ratio - 1) <= STD_RTOL) and np.all(np.abs(mean_shift) <= MEAN_IN_STD))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problem", default="tune")
    ap.add_argument("--problem-dir", default="/tmp/s23/run/problem")
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--budget", default="config")
    ap.add_argument("--warm-refit", choices=("config", "on", "off"), default="config",
                    help="the outlier refit warm-started from each run's first fit (reference: off)")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (monte_carlo uses one per core)")
    ap.add_argument("--save", default=None, help="write the runs' parameters (runs, 6) here (.npy)")
    ap.add_argument("--compare", default=None, help="a reference .npy of the same runs")
    args = ap.parse_args()
    from radcal.calib.montecarlo import monte_carlo_sequential
    from radcal.config import CalibConfig

    info = machine_info()
    problem = load_problem(args.problem, args.problem_dir)
    mc = _mc_config(args.budget, args.runs, args.warm_refit)
    load0 = os.getloadavg()
    t0, c0 = time.perf_counter(), cpu_s_with_workers()
    runs = monte_carlo_sequential(problem, CalibConfig(loss="energy"), mc, jobs=args.jobs, refit=True)
    wall, cpu = time.perf_counter() - t0, cpu_s_with_workers() - c0
    out = {**info, "problem": args.problem, "observations": problem.num_observations, "runs": args.runs,
           "budget": {"max_evaluations": mc.max_evaluations, "tol": mc.tol, "warm_refit": mc.warm_refit}, "jobs": args.jobs,
           "wall_s": round(wall, 1), "cpu_s": round(cpu, 1), "idle_estimate_s": round(cpu / max(args.jobs, 1), 1),
           "load_avg_before": [round(v, 1) for v in load0], "load_avg_after": [round(v, 1) for v in os.getloadavg()],
           "axes": AXES, **figure(runs.parameters)}
    if args.save:
        np.save(args.save, runs.parameters)
    if args.compare:
        out["against_reference"] = compare(runs.parameters, np.load(args.compare))
    print(json.dumps(out))


if __name__ == "__main__":
    main()
