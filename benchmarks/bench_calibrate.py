"""Accuracy and speed of the calibration core on the simulator's `paper` preset; prints JSON.

    .venv/bin/python benchmarks/bench_calibrate.py [--seeds 5] [--mc-runs 100] [--skip-mc]
        [--set calib.KEY=VALUE ...] [--out FILE]

Per seed: the paper's four configurations and the two baselines, errors against the true
extrinsic (degrees, metres), wall and CPU time of each; then, on seed 0, the batched Monte Carlo
(--mc-runs runs at 50%) of rep and of mlp. Medians over seeds are in "summary". The machine is
shared: CPU seconds (process time) are reported beside wall seconds, with the load average.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from _common import machine_info
from radcal.calib import calibrate
from radcal.calib.baselines import persic_two_step, planar_fit
from radcal.calib.montecarlo import monte_carlo
from radcal.config import CalibConfig, MonteCarloConfig
from radcal.geometry import transform_to_xyz_rpy
from radcal.types import LOSS_NAMES, PARAMETER_NAMES


def _truth(problem) -> np.ndarray:
    xyz, rpy = transform_to_xyz_rpy(problem.T_radar_lidar_true)
    return np.concatenate([rpy, xyz])


def _timed(fn):
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w, time.process_time() - c


def _row(result, truth, wall, cpu) -> dict:
    err = result.parameters - truth
    return {"error": dict(zip(PARAMETER_NAMES, np.round(err, 5).tolist())), "wall_s": round(wall, 2),
            "cpu_s": round(cpu, 2), "converged": bool(result.converged)}


def _set(config: CalibConfig, items: list[str]) -> CalibConfig:
    import yaml

    upd = {}
    for it in items:
        k, _, v = it.partition("=")
        upd[k.removeprefix("calib.")] = yaml.safe_load(v)
    return CalibConfig(**{**config.model_dump(), **upd})


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--first-seed", type=int, default=0, help="seeds first-seed .. first-seed+seeds-1")
    ap.add_argument("--mc-runs", type=int, default=100)
    ap.add_argument("--mc-runs-mlp", type=int, default=None, help="runs for the mlp Monte Carlo (default --mc-runs)")
    ap.add_argument("--skip-mc", action="store_true")
    ap.add_argument("--losses", default=",".join(LOSS_NAMES + ("baseline-2d", "baseline-persic")))
    ap.add_argument("--set", dest="sets", action="append", default=[])
    ap.add_argument("--out")
    args = ap.parse_args()
    from radcal.sim import simulate_problem

    config = _set(CalibConfig(), args.sets)
    losses = args.losses.split(",")
    report = {"benchmark": "calibrate", "machine": {**machine_info(), "torch_threads": __import__("torch").get_num_threads()}, "config": config.model_dump(), "seeds": {}}  # noqa: E501
    problems = {}
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        problem = simulate_problem(None, "paper", seed)
        problems[seed] = problem
        truth = _truth(problem)
        rows = {"num_observations": problem.num_observations, "num_samples": int(len(problem.sample_energy))}
        for name in losses:
            if name == "baseline-2d":
                fn = lambda: planar_fit(problem)  # noqa: B023, E731
            elif name == "baseline-persic":
                fn = lambda: persic_two_step(problem, config)  # noqa: B023, E731
            else:
                fn = lambda n=name: calibrate(problem, config.model_copy(update={"loss": n}))  # noqa: B023, E731
            res, wall, cpu = _timed(fn)
            rows[name] = _row(res, truth, wall, cpu)
        rows["all_four_wall_s"] = round(sum(rows[n]["wall_s"] for n in LOSS_NAMES if n in rows), 2)
        rows["all_four_cpu_s"] = round(sum(rows[n]["cpu_s"] for n in LOSS_NAMES if n in rows), 2)
        report["seeds"][seed] = rows
        print(json.dumps({"seed": seed, **rows}), flush=True)
    summary = {}
    for name in losses:
        errs = np.array([[report["seeds"][s][name]["error"][p] for p in PARAMETER_NAMES] for s in report["seeds"]])
        med = np.median(np.abs(errs), axis=0)
        summary[name] = {"median_abs_error": dict(zip(PARAMETER_NAMES, np.round(med, 4).tolist())),
                         "median_wall_s": float(np.median([report["seeds"][s][name]["wall_s"] for s in report["seeds"]])),
                         "median_cpu_s": float(np.median([report["seeds"][s][name]["cpu_s"] for s in report["seeds"]]))}
    report["summary"] = summary
    if not args.skip_mc:
        report["monte_carlo"] = {}
        first = problems[args.first_seed]
        for name in ("rep", "rep+ray", "mlp"):
            if name not in losses:
                continue
            runs = args.mc_runs_mlp if (name == "mlp" and args.mc_runs_mlp is not None) else args.mc_runs
            mc = MonteCarloConfig(runs=runs)
            mcr, wall, cpu = _timed(lambda n=name: monte_carlo(first, config.model_copy(update={"loss": n}), mc))  # noqa: B023
            report["monte_carlo"][name] = {"runs": runs, "wall_s": round(wall, 1), "cpu_s": round(cpu, 1),
                                           "std": dict(zip(PARAMETER_NAMES, np.round(mcr.uncertainty.std, 4).tolist()))}
            print(json.dumps({"monte_carlo": name, **report["monte_carlo"][name]}), flush=True)
    report["machine"]["load_avg_end"] = round(os.getloadavg()[0], 1)
    text = json.dumps(report, indent=1)
    if args.out:
        Path(args.out).write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
