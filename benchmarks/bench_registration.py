"""Registration back ends side by side on the same frames: FPFH+RANSAC alone, then Open3D
point-to-plane ICP and small_gicp GICP refining that same start; time and pose error.

    .venv/bin/python benchmarks/bench_registration.py [--dataset DIR] [--preset paper] [--pairs 12]

Pairs are consecutive stops of each scene (the middle lidar frame of each), prepared once by
radcal.frontend.registration.prepare_sweep with the default MapConfig; every back end is the
front end's own function (global_registration; refine with icp_backend open3d / small_gicp),
so the comparison is of what `radcal run` would do. Error against the simulator's
T_scene_lidar: translation (cm) and rotation (deg) of T_target_source. The dataset is simulated
into a temporary folder unless --dataset names one. Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from _common import machine_info

BACKENDS = ("fpfh_ransac", "open3d_point_to_plane", "small_gicp_gicp")


def compare(dataset_root: Path, pairs: int) -> dict:
    from radcal.config import MapConfig
    from radcal.frontend.registration import global_registration, prepare_sweep, refine
    from radcal.geometry import invert_transform, rotation_angle_deg
    from radcal.io.dataset import open_dataset

    ds = open_dataset(dataset_root)
    gt = ds.ground_truth
    if gt is None:
        raise SystemExit(f"{dataset_root}: no ground_truth.yaml (a simulated dataset is needed)")
    cfg = MapConfig()
    rec: dict[str, dict[str, list[float]]] = {b: {"t_cm": [], "r_deg": [], "time_s": []} for b in BACKENDS}
    prep_s: list[float] = []
    done = 0
    for scene in ds.scenes:
        # one lidar frame per stop: the middle one of the frames inside the stop's static window
        stamps = np.asarray(ds.lidar_timestamps(scene))
        frames = []
        for t0, t1 in gt.static_windows_us[scene]:
            inside = stamps[(stamps >= t0) & (stamps <= t1)]
            if len(inside):
                frames.append(int(inside[len(inside) // 2]))
        prev = None
        for i, t in enumerate(frames):
            if done >= pairs:
                break
            c0 = time.perf_counter()
            sweep = prepare_sweep(i, ds.load_lidar(scene, t).xyz, cfg)
            prep_s.append(time.perf_counter() - c0)
            T_true = np.asarray(gt.T_scene_lidar[scene][t])
            if prev is not None:
                truth = invert_transform(prev[1]) @ T_true  # T_target_source, target = previous stop
                c0 = time.perf_counter()
                init = global_registration(sweep, prev[0], cfg, seed=i)
                fpfh_s = time.perf_counter() - c0
                results = {"fpfh_ransac": (init, fpfh_s)}
                for name, backend in (("open3d_point_to_plane", "open3d"), ("small_gicp_gicp", "small_gicp")):
                    c0 = time.perf_counter()
                    T, _, _ = refine(sweep, prev[0], init, cfg.model_copy(update={"icp_backend": backend}))
                    results[name] = (T, time.perf_counter() - c0)
                for name, (T, dt) in results.items():
                    rec[name]["t_cm"].append(100.0 * float(np.linalg.norm(T[:3, 3] - truth[:3, 3])))
                    rec[name]["r_deg"].append(rotation_angle_deg(T[:3, :3], truth[:3, :3]))
                    rec[name]["time_s"].append(dt)
                done += 1
            prev = (sweep, T_true)
        if done >= pairs:
            break
    out = {"pairs": done, "prepare_sweep_median_s": round(float(np.median(prep_s)), 3) if prep_s else None,
           "map_config": {k: cfg.model_dump()[k] for k in ("voxel_size_m", "icp_voxel_m", "icp_max_correspondence_m", "icp_max_iterations", "num_threads")},  # noqa: E501
           "backends": {}}  # fmt: skip
    for name, v in rec.items():
        if not v["t_cm"]:
            continue
        t, r, s = (np.array(v[k]) for k in ("t_cm", "r_deg", "time_s"))
        out["backends"][name] = {
            "median_translation_cm": round(float(np.median(t)), 3), "worst_translation_cm": round(float(t.max()), 3),
            "median_rotation_deg": round(float(np.median(r)), 4), "worst_rotation_deg": round(float(r.max()), 4),
            "failures_over_5cm_or_1deg": int(np.sum((t > 5.0) | (r > 1.0))),
            "median_time_s": round(float(np.median(s)), 3), "total_time_s": round(float(s.sum()), 2),
        }  # fmt: skip
    refined = [b for b in ("open3d_point_to_plane", "small_gicp_gicp") if b in out["backends"]]
    if len(refined) == 2:
        a, b = (out["backends"][k]["median_time_s"] for k in refined)
        out["open3d_over_small_gicp_time"] = round(a / b, 2) if b > 0 else None
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", type=Path, default=None)
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--pairs", type=int, default=12)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="radcal-bench-reg-"))
    report: dict = {"benchmark": "registration", "machine": machine_info()}
    try:
        root = args.dataset
        if root is None or not (root / "dataset.yaml").is_file():
            from radcal.sim import simulate_dataset

            root = simulate_dataset(args.dataset or tmp / "dataset", args.preset, args.seed, force=True)
        report["dataset"] = str(root)
        report.update(compare(Path(root), args.pairs))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    report["machine"]["load_avg_end"] = round(os.getloadavg()[0], 1)
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
