"""Speed of the simulator: the `paper` preset at full lidar resolution (OS1-128, 2048 columns).

Goal (issue 3): at most 3 minutes on 2 cores. Prints one JSON object: wall time of
simulate_dataset and simulate_problem, what they wrote (stops, scans, frames, points, bytes),
and the machine. Usage: `.venv/bin/python benchmarks/bench_simulate.py [--preset paper] [--keep DIR]`.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

from _common import machine_info


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="paper")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--keep", type=Path, default=None, help="write the dataset here and keep it")
    args = parser.parse_args()

    from radcal.io.dataset import open_dataset
    from radcal.sim import simulate_dataset, simulate_problem

    tmp = Path(tempfile.mkdtemp(prefix="radcal-bench-sim-"))
    out = args.keep or tmp / "dataset"
    try:
        t0, c0 = time.perf_counter(), time.process_time()
        simulate_dataset(out, args.preset, args.seed, force=True)
        t_dataset, c_dataset = time.perf_counter() - t0, time.process_time() - c0
        t0, c0 = time.perf_counter(), time.process_time()
        problem = simulate_problem(None, args.preset, args.seed)
        t_problem, c_problem = time.perf_counter() - t0, time.process_time() - c0
        ds = open_dataset(out)
        gt = ds.ground_truth
        n_radar = sum(len(ds.radar_timestamps(s)) for s in ds.scenes)
        lidar_files = sorted(out.rglob("lidar/*.bin"))
        n_points = sum(p.stat().st_size for p in lidar_files) // 16  # x, y, z, intensity float32
        size = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
        result = {
            "benchmark": "simulate",
            "preset": args.preset,
            "seed": args.seed,
            "dataset_wall_s": round(t_dataset, 1),
            "dataset_cpu_s": round(c_dataset, 1),  # all threads; with other load on the machine, wall > cpu / cores
            "problem_wall_s": round(t_problem, 1),
            "problem_cpu_s": round(c_problem, 1),
            "goal_dataset_wall_s": 180,
            "scenes": len(ds.scenes),
            "stops": sum(len(w) for w in gt.static_windows_us.values()) if gt else None,
            "radar_scans": n_radar,
            "lidar_frames": len(lidar_files),
            "lidar_points_per_frame": round(n_points / max(len(lidar_files), 1)),
            "dataset_mb": round(size / 1e6, 1),
            "problem_observations": problem.num_observations,
            "problem_samples": 0 if problem.sample_energy is None else len(problem.sample_energy),
            "machine": {"nproc": os.cpu_count(), "cpu": machine_info()["cpu"], "date": time.strftime("%Y-%m-%d"),
                        "load_average_1min_after": round(os.getloadavg()[0], 1)},
        }
        print(json.dumps(result, indent=2))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
