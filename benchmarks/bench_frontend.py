"""Front-end benchmark: raw dataset files -> calibration, timed per stage, checked against truth.

    .venv/bin/python benchmarks/bench_frontend.py --preset paper [--dataset DIR] [--direct] [--icp-compare 10]
        [--fit-model mesh|plates|both] [--build NAME] [--sim JSON] [--jobs N]

Simulates the preset (unless --dataset names one already simulated; simulation time is not
counted), runs `radcal.pipeline.run_pipeline` up to the calibration into a fresh run folder, and
prints one JSON object: wall time per stage and in total, peak memory (RSS of this process, the
pipeline runs in it), and the front-end errors of radcal.frontend.check (issue 5's checks).
--direct also calibrates the simulator's direct problem for the same seed (same CalibConfig) and
reports both extrinsic errors. --icp-compare N registers N consecutive stop pairs with both ICP
backends from the same FPFH starts and reports their error against truth and their time.
--fit-model sets the run config's targets.fit_model (else its default); --build simulates one of
bench_targets.BUILDS (target builds, issue 16) and --sim further simulator overrides (JSON, e.g. a
lower lidar resolution), for the dataset and the direct problem alike; --jobs sets the pooled
stages' jobs. Each calibration's entry has its signed per-axis errors and its stated 1-sigma too.
bench_end_to_end.py runs frontend_report over seeds.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from _common import machine_info

if TYPE_CHECKING:
    from radcal.errors import RadcalError


def _extrinsic_error(T, T_true) -> dict:
    from radcal.geometry import rotation_angle_deg, transform_to_xyz_rpy

    xyz, rpy = transform_to_xyz_rpy(T)
    txyz, trpy = transform_to_xyz_rpy(T_true)
    return {
        "translation_m": float(np.linalg.norm(T[:3, 3] - T_true[:3, 3])),
        "rotation_deg": rotation_angle_deg(T[:3, :3], T_true[:3, :3]),
        "abs_rpy_deg": np.abs(rpy - trpy).round(4).tolist(),
        "abs_xyz_m": np.abs(xyz - txyz).round(5).tolist(),
    }


def icp_compare(dataset, stops: dict, pairs: int) -> dict:
    """Both ICP backends on the same consecutive stop pairs, from the same FPFH+RANSAC start."""
    from radcal.config import MapConfig
    from radcal.frontend.registration import global_registration, prepare_sweep, refine
    from radcal.geometry import invert_transform, rotation_angle_deg

    gt = dataset.ground_truth
    out: dict[str, dict[str, list[float]]] = {b: {"err_m": [], "err_deg": [], "time_s": []} for b in ("small_gicp", "open3d")}
    done = 0
    for scene, r in stops.items():
        cfg = MapConfig()
        prev = None
        for s in r.stops:
            t = s.lidar_timestamps_us[len(s.lidar_timestamps_us) // 2]
            sweep = prepare_sweep(s.index, dataset.load_lidar(scene, t).xyz, cfg)
            T_true = np.asarray(gt.T_scene_lidar[scene][t])
            if prev is not None and done < pairs:
                truth = invert_transform(prev[1]) @ T_true
                init = global_registration(sweep, prev[0], cfg)
                for backend in out:
                    c = cfg.model_copy(update={"icp_backend": backend})
                    t0 = time.perf_counter()
                    T, _, _ = refine(sweep, prev[0], init, c)
                    out[backend]["time_s"].append(time.perf_counter() - t0)
                    out[backend]["err_m"].append(float(np.linalg.norm(T[:3, 3] - truth[:3, 3])))
                    out[backend]["err_deg"].append(rotation_angle_deg(T[:3, :3], truth[:3, :3]))
                done += 1
            prev = (sweep, T_true)
        if done >= pairs:
            break
    return {
        b: {"pairs": len(v["err_m"]), "median_err_m": float(np.median(v["err_m"])), "median_err_deg": float(np.median(v["err_deg"])),
            "failures_over_5cm": int(np.sum(np.array(v["err_m"]) > 0.05)), "median_time_s": float(np.median(v["time_s"]))}
        for b, v in out.items()
    }  # fmt: skip


def _sim_overrides(build: str | None, extra: dict) -> dict:
    """The simulator overrides of a bench_targets build, with `extra` merged section by section over them."""
    merged: dict = {}
    if build is not None:
        from bench_targets import BUILDS

        merged = json.loads(json.dumps(BUILDS[build][1]))
    for section, values in extra.items():
        merged.setdefault(section, {}).update(values)
    return merged


def _with_fit_and_jobs(config, fit_model: str | None, jobs: int | None):
    """The run config with targets.fit_model and every pooled stage's jobs set where given."""
    if fit_model is not None:
        config = config.model_copy(update={"targets": config.targets.model_copy(update={"fit_model": fit_model})})
    if jobs is not None:
        config = config.model_copy(update={s: getattr(config, s).model_copy(update={"jobs": jobs}) for s in ("stops", "map", "targets")})
    return config


def _calibration_error(result, T_true) -> dict:
    """_extrinsic_error plus the signed per-axis errors (estimate minus truth) and the result's stated 1-sigma."""
    from radcal.geometry import transform_to_parameters, wrap_parameter_angles

    signed = wrap_parameter_angles(transform_to_parameters(result.T_radar_lidar) - transform_to_parameters(T_true))
    unc = result.uncertainty
    return {"loss": result.loss, **_extrinsic_error(result.T_radar_lidar, T_true),
            "signed_rpy_deg": signed[:3].round(6).tolist(), "signed_xyz_m": signed[3:].round(7).tolist(),
            "std": None if unc is None else np.asarray(unc.std).round(7).tolist(),
            "std_source": None if unc is None else unc.source}  # fmt: skip


def _stopped_report(error: RadcalError, stage: str, preset: str, overrides: dict) -> dict:
    """The report of a run that stopped at `stage` (radcal.errors.PipelineError): its reason, and no target
    found where it stopped before the radar stage (each of those stages stops only when it has none)."""
    from radcal.sim.presets import make_config

    scene = make_config(preset, overrides).scene
    found = 0 if stage in ("stops", "map", "targets") else None
    return {"stopped": {"stage": stage, "reason": error.reason},
            "frontend": {"targets_found": found, "targets_expected": scene.scenes * scene.targets, "observations": 0}}


def frontend_report(preset: str = "paper", seed: int = 0, overrides: dict | None = None, dataset: Path | None = None,
                    run: Path | None = None, direct: bool = False, icp_pairs: int = 0, fit_model: str | None = None,
                    jobs: int | None = None, direct_out: Path | None = None) -> dict:  # fmt: skip
    """Simulate (unless `dataset`), run the pipeline to the calibration, check it; the report main prints.
    direct_out: where the direct problem is written too (problem format v1; replaced if there)."""
    overrides = overrides or {}
    from radcal.config import RunConfig
    from radcal.errors import PipelineError
    from radcal.frontend.check import check_run
    from radcal.io.dataset import open_dataset
    from radcal.pipeline import run_pipeline

    tmp = Path(tempfile.mkdtemp(prefix="bench_frontend_"))
    report: dict = {"benchmark": "frontend", "preset": preset, "seed": seed, "sim_overrides": overrides,
                    "machine": {**machine_info(), "python": platform.python_version()}}  # fmt: skip
    try:
        dataset_root = dataset
        if dataset_root is None:
            from radcal.sim import simulate_dataset

            t0 = time.perf_counter()
            dataset_root = simulate_dataset(tmp / "dataset", preset=preset, seed=seed, **overrides)
            report["simulate_s"] = round(time.perf_counter() - t0, 1)
        run_dir = run or tmp / "run"
        if run_dir.exists():
            shutil.rmtree(run_dir)
        stage_s: dict[str, float] = {}
        stage_cpu_s: dict[str, float] = {}
        marks: dict[str, tuple[float, float]] = {}

        def cpu_s() -> float:  # this process's and its ended workers' (the targets stage's pool)
            children = resource.getrusage(resource.RUSAGE_CHILDREN)
            return time.process_time() + children.ru_utime + children.ru_stime

        def on_stage(stage: str, what: str) -> None:
            # CPU seconds too: on a shared machine the wall time says more about the neighbours.
            if what == "start":
                marks[stage] = (time.perf_counter(), cpu_s())
            elif what == "done":
                stage_s[stage] = round(time.perf_counter() - marks[stage][0], 2)
                stage_cpu_s[stage] = round(cpu_s() - marks[stage][1], 2)

        config = _with_fit_and_jobs(RunConfig(), fit_model, jobs)
        report["fit_model"] = config.targets.fit_model
        t0 = time.perf_counter()
        try:
            result = run_pipeline(dataset_root, run_dir, config, to_stage="calibrate", on_stage=on_stage)
        except PipelineError as e:  # the run stopped with its reason: a figure of the build, not a crash of the bench
            return {**report, **_stopped_report(e, next((s for s in marks if s not in stage_s), "?"), preset, overrides)}
        report["total_s"] = round(time.perf_counter() - t0, 1)
        report["stage_s"] = stage_s
        report["stage_cpu_s"] = stage_cpu_s
        report["cpu_s"] = round(sum(stage_cpu_s.values()), 1)
        report["load_average_1min"] = os.getloadavg()[0]
        report["peak_rss_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
        report["peak_rss_worker_mb"] = round(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024, 1)
        opened = open_dataset(dataset_root)
        errors = check_run(run_dir, opened)
        report["frontend"] = errors.summary()
        report["frontend_notes"] = errors.notes[:20]
        report["warnings"] = result.warnings[:30]
        gt = opened.ground_truth
        if result.result is not None and gt is not None:
            report["calibration"] = _calibration_error(result.result, gt.T_radar_lidar)
        if direct:
            from radcal.calib.optimize import calibrate
            from radcal.sim import simulate_problem

            problem = simulate_problem(direct_out, preset, seed, force=True, **overrides)
            res = calibrate(problem, config.calib)
            report["direct_problem"] = {"observations": problem.num_observations, **_calibration_error(res, problem.T_radar_lidar_true)}
        if icp_pairs:
            from radcal.pipeline import load_stops

            report["icp_compare"] = icp_compare(opened, load_stops(run_dir / "stops"), icp_pairs)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return report


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--dataset", type=Path, default=None, help="an already simulated dataset (else simulated into a temp folder)")
    ap.add_argument("--run", type=Path, default=None, help="run folder (default: a temp folder, removed)")
    ap.add_argument("--direct", action="store_true", help="also calibrate the simulator's direct problem")
    ap.add_argument("--icp-compare", type=int, default=0, metavar="N")
    ap.add_argument("--fit-model", choices=("mesh", "plates", "both"), default=None, help="targets.fit_model (default: the run config's)")
    ap.add_argument("--build", default=None, help="a target build of bench_targets.BUILDS (simulator overrides)")
    ap.add_argument("--sim", default="{}", help="more simulator overrides, JSON (merged over the build's)")
    ap.add_argument("--jobs", type=int, default=None, help="stops/map/targets.jobs (default: the run config's)")
    args = ap.parse_args()
    report = {"build": args.build, **frontend_report(args.preset, args.seed, _sim_overrides(args.build, json.loads(args.sim)), args.dataset,
                                                     args.run, args.direct, args.icp_compare, args.fit_model, args.jobs)}  # fmt: skip
    json.dump(report, sys.stdout, indent=1)
    print()


if __name__ == "__main__":
    main()
