"""Single-view sightings of one reflector: is the target fit's stated apex error honest (issue 16)?

    PYTHONPATH=src:benchmarks .venv/bin/python benchmarks/bench_single_view.py --seeds 32 [--build trihedral]
        [--range-m 6 8] [--columns 2048 --beam-stride 1]

Per seed: one reflector of the build (radcal.sim.targets) on its stand over bare ground, one lidar
stop at a random range in --range-m and a random direction, the reflector turned to face the stop
within +-30 deg (as radcal.sim.scene turns a trihedral to the yard's centre); one static frame.
radcal.frontend.targets.find_targets_with_inputs runs on it with the default config, the target
declared as a user would (kind and circumradius: no foam). Per seed it reports whether the target
was kept, by which fit (the declared model's ray fit or the plate fit), its apex error, the apex
standard error that fit stated, and their ratio; a pose kept over 3 stated errors off is counted
"false_confident" (a confident wrong answer). Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

import numpy as np

from _common import machine_info


def sighting(cfg: Any, seed: int, range_m: tuple[float, float], frames: int) -> tuple[np.ndarray, list[tuple[np.ndarray, np.ndarray]], np.ndarray]:
    """(T_scene_target, [(each frame's points in the scene frame, the lidar's origin)], the voxelised map, as
    bench_targets merges it) of one seed."""
    from bench_targets import _voxel
    from radcal.geometry import make_transform, transform_points
    from radcal.reflector import target_transform
    from radcal.sim.lidar import LidarSimulator
    from radcal.sim.scene import Scene, _add_target, _mesh, _ScatterBuilder
    from radcal.sim.targets import TARGET_BUILDS

    rng = np.random.default_rng(seed)
    kind = TARGET_BUILDS[cfg.targets.build].kind
    lo, hi = cfg.scene.target_height_m
    apex = np.array([0.0, 0.0, rng.uniform(lo, hi)])
    towards = rng.uniform(-np.pi, np.pi)  # the stop's direction from the target
    stop_xy = rng.uniform(*range_m) * np.array([np.cos(towards), np.sin(towards)])
    T_target = target_transform(apex, towards + rng.uniform(-np.radians(30), np.radians(30)), kind)
    meshes = [_mesh(np.array([[-50.0, -50, 0], [50, -50, 0], [50, 50, 0], [-50, 50, 0]]), np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int32), "ground")]
    sc = _ScatterBuilder()
    _add_target(meshes, sc, T_target, cfg.scene.circumradius_m, cfg.scene.foam, cfg.targets)
    scene = Scene("single_view", meshes, sc.build(rng), T_target[None], None, cfg.scene.circumradius_m, target_kind=kind)  # type: ignore[arg-type]  # no trajectory: one pose
    yaw = rng.uniform(-np.pi, np.pi)
    c, s = np.cos(yaw), np.sin(yaw)
    T_lidar = make_transform(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), np.r_[stop_xy, cfg.lidar.height_m])
    lidar = LidarSimulator(scene, cfg.lidar)
    sweeps = [(transform_points(T_lidar, lidar.frame(np.broadcast_to(T_lidar, (cfg.lidar.columns, 4, 4)), 0, rng).xyz), T_lidar[:3, 3])
              for _ in range(frames)]  # fmt: skip
    return T_target, sweeps, _voxel(np.concatenate([_voxel(s, 0.2) for s, _ in sweeps]), 0.1)


def run_seed(cfg: Any, seed: int, range_m: tuple[float, float], frames: int) -> dict[str, Any]:
    """One seed's row: kept or why not, which fit, apex error, stated apex error (mm), orientation error (deg).
    Open3D on one thread, as the pipeline runs it: on more its RANSAC is not reproducible (bench_targets.run_scene)."""
    from radcal.frontend.registration import open3d_threads

    with open3d_threads(1):
        return _run_seed(cfg, seed, range_m, frames)


def _run_seed(cfg: Any, seed: int, range_m: tuple[float, float], frames: int) -> dict[str, Any]:
    import radcal.frontend.targets as targets
    from radcal.config import TargetDetectConfig, TargetSpec
    from radcal.frontend.target_model import reflector_model
    from radcal.reflector import symmetric_angle_deg

    T_true, sweeps, map_points = sighting(cfg, seed, range_m, frames)
    spec = TargetSpec(kind=_kind(cfg), circumradius_m=cfg.scene.circumradius_m)
    found, sightings = targets.find_targets_with_inputs("single_view", map_points, sweeps, cfg.scene.circumradius_m, 1,
                                                        TargetDetectConfig(), model=reflector_model(spec))  # fmt: skip
    row: dict[str, Any] = {"seed": seed, "range_m": round(float(np.linalg.norm(sweeps[0][1][:2] - T_true[:2, 3])), 2)}
    if not found.targets:
        return {**row, "kept": False, "why": list(found.rejected)}
    kept = found.targets[0]
    T, sigma = kept.T_scene_target, kept.apex_sigma_m  # what the kept fit stated (NaN: none)
    err = float(np.linalg.norm(T[:3, 3] - T_true[:3, 3]))
    return {**row, "kept": True, "fit": kept.fit,
            "apex_err_mm": round(1000 * err, 2), "stated_sigma_mm": round(1000 * sigma, 2), "err_over_sigma": round(err / sigma, 2),
            "rot_err_deg": round(symmetric_angle_deg(T[:3, :3], T_true[:3, :3], _kind(cfg)), 3)}  # fmt: skip


def _kind(cfg: Any) -> Any:
    from radcal.sim.targets import TARGET_BUILDS

    return TARGET_BUILDS[cfg.targets.build].kind


def main() -> None:
    from radcal.sim.presets import make_config

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=32)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--build", default="trihedral", help="radcal.sim.targets.TARGET_BUILDS name")
    ap.add_argument("--range-m", type=float, nargs=2, default=(6.0, 8.0))
    ap.add_argument("--columns", type=int, default=2048)
    ap.add_argument("--beam-stride", type=int, default=1)
    ap.add_argument("--frames-per-stop", type=int, default=2, help="static frames at the stop (independent noise), as bench_targets")
    ap.add_argument("--overrides", default="{}", help='JSON overrides of the simulator config, e.g. \'{"lidar": {"range_noise_m": 0.02}}\'')
    args = ap.parse_args()
    overrides = json.loads(args.overrides)
    overrides.setdefault("targets", {})["build"] = args.build
    overrides.setdefault("lidar", {}).update({"columns": args.columns, "beam_stride": args.beam_stride})
    cfg = make_config("paper", overrides)
    t0 = time.process_time()
    rows = []
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        rows.append(run_seed(cfg, seed, tuple(args.range_m), args.frames_per_stop))
        print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    kept = [r for r in rows if r["kept"]]
    summary = {
        "kept_pct": round(100.0 * len(kept) / len(rows), 1),
        "kept_by_ray": sum(r["fit"] == "ray" for r in kept),
        "worst_err_mm": max((r["apex_err_mm"] for r in kept), default=None),
        "median_err_mm": round(float(np.median([r["apex_err_mm"] for r in kept])), 2) if kept else None,
        "worst_err_over_sigma": max((r["err_over_sigma"] for r in kept), default=None),
        "false_confident": sum(r["err_over_sigma"] > 3.0 for r in kept),
        "over_10mm": sum(r["apex_err_mm"] > 10.0 for r in kept),
        "cpu_s": round(time.process_time() - t0, 1),
    }
    json.dump({"benchmark": "single_view", "build": args.build, "range_m": list(args.range_m), "seeds": args.seeds,
               "first_seed": args.first_seed, "columns": args.columns, "beam_stride": args.beam_stride,
               "frames_per_stop": args.frames_per_stop, "overrides": json.loads(args.overrides),
               "machine": machine_info(), "summary": summary, "rows": rows}, sys.stdout, indent=1)  # fmt: skip
    print()


if __name__ == "__main__":
    main()
