"""Where `radcal run`'s extrinsic error comes from, per axis: the lidar side (stop poses, target fits)
against the radar side (issue 16's end-to-end check, "within 1.5x of the direct problem's error").

    PYTHONPATH=src:benchmarks .venv/bin/python benchmarks/bench_error_budget.py --build issue16 --seeds 0,2 \
        [--sim JSON] > budget.json

Per seed: simulate the build, run the pipeline to its calibration problem (the default config), then
calibrate that problem (the same observations, radar centres and energy samples) with each sighting's
T_lidar_target taken four ways:
- `run`: as the pipeline made it (inv(T_scene_lidar) T_scene_target, both estimated);
- `true_stops`: the estimated target with the true stop pose (the target fit's error alone);
- `true_targets`: the true target with the estimated stop pose (the stop poses' error alone);
- `true_lidar`: both true (what is left is the radar side's and the observations' own).
The estimated scene frame is put on the true one by check.align_scene, as frontend.check does. Also
the simulator's direct problem of the seed. Prints one JSON object: per seed and way, the signed
error per axis (roll, pitch, yaw in deg; x, y, z in mm), and per way the RMSE and mean over seeds.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from _common import machine_info

AXES = ("roll_deg", "pitch_deg", "yaw_deg", "x_mm", "y_mm", "z_mm")
WAYS = ("run", "true_stops", "true_targets", "true_lidar", "direct")
_TO_REPORTED = np.array([1.0, 1.0, 1.0, 1000.0, 1000.0, 1000.0])


def lidar_target_ways(problem: Any, run_dir: Path, dataset: Any) -> dict[str, np.ndarray]:
    """T_lidar_target (K, 4, 4) of the problem's sightings, for the four ways of the module docstring."""
    from radcal.frontend.check import _true_pose, align_scene
    from radcal.geometry import invert_transform
    from radcal.io import run_artefacts as art

    gt = dataset.ground_truth
    stops, maps, targets = art.load_stops(run_dir / "stops"), art.load_maps(run_dir / "map"), art.load_targets(run_dir / "targets")
    G_of, T_est_of = {}, {}
    for scene, m in maps.items():
        by_index = {s.index: s for s in stops[scene].stops}
        pairs = [(i, T, _true_pose(gt, scene, by_index[i])) for i, T in zip(m.stop_index, m.T_scene_lidar)]
        pairs = [(i, T, Tt) for i, T, Tt in pairs if Tt is not None]
        G_of[scene] = align_scene(np.array([T for _, T, _ in pairs]), np.array([Tt for _, _, Tt in pairs]))
        T_est_of.update({(scene, int(i)): G_of[scene] @ T for i, T, _ in pairs})
    ways: dict[str, list[np.ndarray]] = {w: [] for w in WAYS[:4]}
    for k in range(problem.num_observations):
        scene, i, tid = problem.scene[k], int(problem.stop[k]), int(problem.target[k])
        stop = next(s for s in stops[scene].stops if s.index == i)
        stop_true = _true_pose(gt, scene, stop)
        stop_est = T_est_of[(scene, i)]
        target_est = G_of[scene] @ next(t for t in targets[scene].targets if t.target_id == tid).T_scene_target
        truth = gt.T_scene_target[scene]
        target_true = np.asarray(truth[min(truth, key=lambda q: np.linalg.norm(np.asarray(truth[q])[:3, 3] - target_est[:3, 3]))])
        # The true target keeps the estimated orientation modulo nothing: the plates' symmetries give the
        # radar the same target, and the energy model's orientation terms are what the fit said.
        target_true = np.c_[np.r_[target_est[:3, :3], [[0, 0, 0]]], np.r_[target_true[:3, 3], 1.0]]
        ways["run"].append(invert_transform(stop_est) @ target_est)
        ways["true_stops"].append(invert_transform(stop_true) @ target_est)
        ways["true_targets"].append(invert_transform(stop_est) @ target_true)
        ways["true_lidar"].append(invert_transform(stop_true) @ target_true)
    return {w: np.stack(v) for w, v in ways.items()}


def seed_errors(build_overrides: dict[str, Any], seed: int) -> dict[str, Any]:
    from dataclasses import replace

    from radcal.calib.optimize import calibrate
    from radcal.config import RunConfig
    from radcal.geometry import transform_to_parameters, wrap_parameter_angles
    from radcal.io.dataset import open_dataset
    from radcal.io.problem import read_problem
    from radcal.pipeline import run_pipeline
    from radcal.sim import simulate_dataset, simulate_problem

    tmp = Path(tempfile.mkdtemp(prefix="bench_error_budget_"))
    try:
        root = simulate_dataset(tmp / "dataset", preset="paper", seed=seed, **build_overrides)
        from bench_frontend import _with_fit_and_jobs

        config = _with_fit_and_jobs(RunConfig(), None, 1)
        run_pipeline(root, tmp / "run", config, to_stage="calibrate")
        dataset = open_dataset(root)
        problem = read_problem(tmp / "run" / "problem")
        T_true = dataset.ground_truth.T_radar_lidar

        def error(p: Any) -> list[float]:
            e = wrap_parameter_angles(transform_to_parameters(calibrate(p, config.calib).T_radar_lidar) - transform_to_parameters(T_true))
            return (np.asarray(e) * _TO_REPORTED).round(5).tolist()

        ways = lidar_target_ways(problem, tmp / "run", dataset)
        out: dict[str, Any] = {w: error(replace(problem, T_lidar_target=T)) for w, T in ways.items()}
        # The pipeline's own T_lidar_target against the one rebuilt here from its artefacts (a check of the rebuild).
        out["rebuilt_off_m"] = float(np.abs(ways["run"][:, :3, 3] - problem.T_lidar_target[:, :3, 3]).max())
        out["direct"] = error(simulate_problem(None, "paper", seed, **build_overrides))
        return out
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--build", default="default", help="a bench_targets build")
    ap.add_argument("--seeds", default="0,1,2,3,4", help="seeds separated by commas")
    ap.add_argument("--sim", default="{}", help="JSON overrides of the simulator config, merged over the build's")
    args = ap.parse_args()
    from bench_frontend import _sim_overrides

    overrides = _sim_overrides(args.build, json.loads(args.sim))
    runs = {}
    for seed in [int(s) for s in args.seeds.split(",")]:
        runs[seed] = seed_errors(overrides, seed)
        print(f"seed {seed}: {json.dumps(runs[seed])}", file=sys.stderr)
    summary = {}
    for way in WAYS:
        e = np.array([r[way] for r in runs.values()])
        summary[way] = {axis: {"rmse": round(float(np.sqrt(np.mean(e[:, j] ** 2))), 5), "mean": round(float(e[:, j].mean()), 5)}
                        for j, axis in enumerate(AXES)}  # fmt: skip
    print(json.dumps({"benchmark": "error_budget", "build": args.build, "overrides": overrides, "machine": machine_info(),
                      "runs": runs, "summary": summary}, indent=1))  # fmt: skip


if __name__ == "__main__":
    main()
