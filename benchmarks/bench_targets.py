"""Target-stage benchmark over reflector builds (issue 16): found %, false targets, centre and orientation error,
and how honest each kept target's stated centre error is (err_over_sigma, per fit that kept it).

    .venv/bin/python benchmarks/bench_targets.py --set tuned|held_out|all|NAME[,NAME] --seeds 5 [--preset paper]
        [--columns 2048 --beam-stride 1] [--frames-per-stop 2] [--seed-list 3]

Per build and seed: every scene of the preset is built by radcal.sim.scene with that build, the
lidar is cast from each stop's true pose (`--frames-per-stop` static frames, independent noise),
the sweeps in the scene frame are merged into a map like the pipeline's (0.2 m voxels per sweep,
then 0.1 m) and radcal.frontend.targets.find_targets runs on it with the default config. Stops and
maps are not under test (bench_frontend covers them). Prints one JSON object.

The split (BUILDS' first field; BENCHMARKS.md's sections on target builds): `tuned` and `dev` builds
may be looked at while the fit is developed; `held_out` builds (fixed before any tuning of the session
that added them: session 24, 2026-12-17 09:53 UTC; session 34, 2026-12-18 14:14 UTC) are run once with
the code as committed, and reported apart.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

import numpy as np

from _common import REAL_SCAN_ARTEFACTS, machine_info

BUILDS: dict[str, tuple[str, dict[str, Any]]] = {
    # name: (set, overrides of the simulator config). Sets: "tuned" (developed on from the start),
    # "dev" (added as held out by sessions 22-23, but run and looked at since, so development builds
    # now), "held_out" (fresh in session 24, fixed before any tuning, run once at the end).
    "default": ("tuned", {}),
    "no_foam": ("tuned", {"targets": {"build": "no_foam"}}),
    "small_offset": ("tuned", {"targets": {"build": "foam_small_offset"}, "scene": {"circumradius_m": 0.25},
                               "lidar": {"range_noise_m": 0.02}}),
    "tripod": ("tuned", {"targets": {"build": "tripod"}, "lidar": {"range_noise_m": 0.01, "range_noise_weak_m": 0.02}}),
    "specular": ("tuned", {"targets": {"specular_plates": True}}),
    "three_small": ("dev", {"targets": {"build": "foam_three"}, "scene": {"circumradius_m": 0.15},
                            "lidar": {"range_noise_m": 0.03, "range_noise_weak_m": 0.04}}),
    "large_noisy": ("dev", {"targets": {"build": "foam_one_large_tripod"}, "scene": {"circumradius_m": 0.3},
                            "lidar": {"range_noise_m": 0.04, "range_noise_weak_m": 0.04}}),
    "issue16": ("dev", {"targets": {"build": "foam_two_other_tripod"}, "lidar": {"range_noise_m": 0.02}}),
    "specular_offset": ("dev", {"targets": {"build": "foam_small_offset", "specular_plates": True},
                                "lidar": {"range_noise_m": 0.02}}),
    # Added 2026-12-17 (session 23) as held out; run and looked at since (BENCHMARKS.md): dev.
    # dataset.yaml declares only kind and circumradius, as a user would.
    "trihedral": ("dev", {"targets": {"build": "trihedral"}}),
    "trihedral_large_tripod": ("dev", {"targets": {"build": "trihedral_tripod"}, "scene": {"circumradius_m": 0.3},
                                       "lidar": {"range_noise_m": 0.02}}),
    "default_r015": ("dev", {"scene": {"circumradius_m": 0.15}}),
    "default_r030": ("dev", {"scene": {"circumradius_m": 0.3}}),
    # Session 28: the declared default target under the worst lidar noise (4 cm), to tell the
    # noise from the foam in large_noisy; looked at while the gates were studied: dev.
    "default_noise4": ("dev", {"lidar": {"range_noise_m": 0.04, "range_noise_weak_m": 0.04}}),
    # Fresh held-out builds, session 24 (fixed 2026-12-17 09:53 UTC, before any tuning): a foam layout
    # and a stand used nowhere else (one block in a cup, off the apex; an 8 cm post), a circumradius
    # and lidar noise not used elsewhere; a trihedral of another size on that post.
    # Session 34 moved fresh_cup_post to dev: run once per change for ten sessions, and its misses are
    # now diagnosed (BENCHMARKS.md, session 34).
    "fresh_cup_post": ("dev", {"targets": {"build": "foam_cup_post"}, "scene": {"circumradius_m": 0.22},
                               "lidar": {"range_noise_m": 0.025, "range_noise_weak_m": 0.035}}),
    "fresh_trihedral_post": ("held_out", {"targets": {"build": "trihedral_post"}, "scene": {"circumradius_m": 0.25},
                                          "lidar": {"range_noise_m": 0.012, "range_noise_weak_m": 0.025}}),
    # Fresh held-out builds, session 34 (fixed 2026-12-18 14:14 UTC, before any tuning of that session):
    # foam layouts used nowhere else, and radar physics other than the home model on both: the Navtech
    # artefacts of benchmarks/sim_realism.py on one, physical-optics RCS with reflector gains N(0, 2 dB)
    # on the other.
    "fresh_collar_tripod": ("held_out", {"targets": {"build": "foam_collar_tripod"}, "scene": {"circumradius_m": 0.18},
                                         "lidar": {"range_noise_m": 0.018, "range_noise_weak_m": 0.03},
                                         "radar": {"artefacts": dict(REAL_SCAN_ARTEFACTS)}}),
    # fresh_trihedral_backed is dev since session 34's diagnosis of its refusals (BENCHMARKS.md).
    "fresh_trihedral_backed": ("dev", {"targets": {"build": "trihedral_backed"}, "scene": {"circumradius_m": 0.28},
                                            "lidar": {"range_noise_m": 0.03, "range_noise_weak_m": 0.04},
                                            "radar": {"rcs_model": "physical_optics", "target_gain_spread_db": 2.0}}),
}  # fmt: skip
MATCH_M = 0.1  # a fit within this of a true centre found that target


def _voxel(points: np.ndarray, size_m: float) -> np.ndarray:
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points.astype(np.float64)))
    return np.asarray(pcd.voxel_down_sample(size_m).points)


def run_scene(cfg, name: str, seed: int, k: int, frames_per_stop: int, fit_model: str, detect: dict[str, Any] | None = None):
    """(scene, SceneTargets, the fit inputs, the config) of one simulated scene, Open3D on one thread.

    Why one thread, as the pipeline's targets stage runs it (MapConfig.num_threads): Open3D >= 0.20
    ignores OMP_NUM_THREADS, and on two threads its RANSAC plane segmentation (plate fit starts) is not
    reproducible; run on the same code, `small_offset`'s centre median came out 2.43, 2.56 and 2.64 mm
    and `issue16`'s 2.37, 2.42 and 2.71 mm (BENCHMARKS.md, session 31).
    """
    from radcal.frontend.registration import open3d_threads

    with open3d_threads(1):
        return _run_scene(cfg, name, seed, k, frames_per_stop, fit_model, detect)


def _run_scene(cfg, name: str, seed: int, k: int, frames_per_stop: int, fit_model: str, detect: dict[str, Any] | None):
    from radcal.config import TargetDetectConfig, TargetSpec
    from radcal.frontend.target_model import reflector_model
    from radcal.frontend.targets import find_targets_with_inputs
    from radcal.geometry import transform_points
    from radcal.sim.lidar import LidarSimulator
    from radcal.sim.scene import build_scene

    rng = np.random.default_rng([seed, k])
    scene = build_scene(cfg, name, rng)
    lidar = LidarSimulator(scene, cfg.lidar)
    sweeps = []
    for t0, t1 in scene.trajectory.stops_s:
        T = scene.trajectory.T_scene_lidar(np.array([0.5 * (t0 + t1)]))[0]
        for _ in range(frames_per_stop):
            frame = lidar.frame(np.broadcast_to(T, (cfg.lidar.columns, 4, 4)), 0, rng)
            sweeps.append((transform_points(T, frame.xyz), T[:3, 3]))
    map_points = _voxel(np.concatenate([_voxel(s, 0.2) for s, _ in sweeps]), 0.1)
    spec = TargetSpec(kind=scene.target_kind, circumradius_m=cfg.scene.circumradius_m)  # what a user declares: no foam
    config = TargetDetectConfig(**{"fit_model": fit_model, **(detect or {})})
    found, inputs = find_targets_with_inputs(name, map_points, sweeps, cfg.scene.circumradius_m, cfg.scene.targets, config,
                                             model=reflector_model(spec))  # fmt: skip
    return scene, found, inputs, config


def evaluate(scene, found) -> dict[str, Any]:
    from radcal.reflector import symmetric_angle_deg

    truth = scene.T_scene_target
    fits = [t.T_scene_target for t in found.targets]
    centre_err, rot_err, matched, over_sigma = [], [], set(), []
    for T in truth:
        d = [np.linalg.norm(F[:3, 3] - T[:3, 3]) for F in fits]
        if d and min(d) < MATCH_M:
            j = int(np.argmin(d))
            matched.add(j)
            centre_err.append(float(d[j]))
            rot_err.append(symmetric_angle_deg(fits[j][:3, :3], T[:3, :3], scene.target_kind))
            over_sigma.append((found.targets[j].fit, float(d[j]) / found.targets[j].apex_sigma_m))  # NaN: no stated figure
    return {"expected": len(truth), "found": len(centre_err), "false": len(fits) - len(matched),
            "centre_err_m": centre_err, "rot_err_deg": rot_err, "over_sigma": over_sigma, "warnings": list(found.warnings)}  # fmt: skip


def sigma_honesty(over_sigma: list[tuple[str, float]]) -> dict[str, dict[str, Any]]:
    """Per fit that kept the targets (TargetPose.fit) and for all: how many, how many state no centre
    error, and centre error / stated apex_sigma_m (median, 90th percentile, worst) of the others."""
    out: dict[str, dict[str, Any]] = {}
    for fit in sorted({f for f, _ in over_sigma}) + ["all"]:
        r = np.array([x for f, x in over_sigma if fit in (f, "all")])
        ok = r[np.isfinite(r)]
        out[fit] = {"n": len(r), "no_sigma": int(len(r) - len(ok))}
        if len(ok):
            out[fit].update({"median": round(float(np.median(ok)), 2), "p90": round(float(np.quantile(ok, 0.9)), 2),
                             "worst": round(float(ok.max()), 2)})  # fmt: skip
    return out


def add_reduced_scene_args(ap: argparse.ArgumentParser) -> None:
    """The builds, seeds and reduced lidar (1024 columns, every other beam, one frame a stop) of the
    benchmarks that look into bench_targets' scenes one candidate at a time."""
    ap.add_argument("--set", default="trihedral", help="build names of bench_targets.BUILDS, separated by commas")
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--columns", type=int, default=1024)
    ap.add_argument("--beam-stride", type=int, default=2)
    ap.add_argument("--frames-per-stop", type=int, default=1)


def bench_build(name: str, args) -> dict[str, Any]:
    from radcal.frontend.registration import open3d_threads
    from radcal.frontend.target_template import refine_scene_targets
    from radcal.sim.presets import make_config

    overrides = json.loads(json.dumps(BUILDS[name][1]))
    overrides.setdefault("lidar", {}).update({"columns": args.columns, "beam_stride": args.beam_stride})
    if args.scenes:
        overrides.setdefault("scene", {})["scenes"] = args.scenes
    cfg = make_config(args.preset, overrides)
    rows = []
    t0 = time.process_time()
    seed_list = getattr(args, "seed_list", None)
    seeds = range(args.seeds) if not seed_list else [int(s) for s in seed_list.split(",")]
    for seed in seeds:  # a seed is one dataset: the template pass runs over its scenes, as stage_targets does
        runs = [run_scene(cfg, f"scene_{k:02d}", seed, k, args.frames_per_stop, args.fit_model, json.loads(args.detect))
                for k in range(cfg.scene.scenes)]  # fmt: skip
        with open3d_threads(1):
            refined = refine_scene_targets([r[1] for r in runs], [r[2] for r in runs], cfg.scene.circumradius_m, runs[0][3],
                                           runs[0][0].target_kind)  # fmt: skip
        rows += [evaluate(r[0], found) for r, found in zip(runs, refined)]
    ce = np.array([e for r in rows for e in r["centre_err_m"]]) * 1000
    re = np.array([e for r in rows for e in r["rot_err_deg"]])
    expected = sum(r["expected"] for r in rows)
    return {
        "set": BUILDS[name][0], "overrides": BUILDS[name][1], "scenes": len(rows),
        "found_pct": round(100.0 * sum(r["found"] for r in rows) / expected, 1), "expected": expected,
        "false_targets": sum(r["false"] for r in rows),
        "centre_median_mm": round(float(np.median(ce)), 2) if len(ce) else None,
        "centre_worst_mm": round(float(ce.max()), 2) if len(ce) else None,
        "orientation_median_deg": round(float(np.median(re)), 3) if len(re) else None,
        "orientation_worst_deg": round(float(re.max()), 3) if len(re) else None,
        "err_over_sigma": sigma_honesty([x for r in rows for x in r["over_sigma"]]),
        "cpu_s": round(time.process_time() - t0, 1),
        "warnings": [w for r in rows for w in r["warnings"]][:12],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--set", default="tuned", help="tuned, dev, held_out, all, or build names separated by commas")
    ap.add_argument("--seeds", type=int, default=5, help="seeds 0..N-1")
    ap.add_argument("--seed-list", default=None, help="these seeds instead, comma separated (e.g. 3 or 0,2)")
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--scenes", type=int, default=0, help="scenes per seed (0: the preset's)")
    ap.add_argument("--columns", type=int, default=2048)
    ap.add_argument("--beam-stride", type=int, default=1)
    ap.add_argument("--frames-per-stop", type=int, default=2)
    ap.add_argument("--fit-model", default="both", choices=("mesh", "plates", "both"), help="TargetDetectConfig.fit_model")
    ap.add_argument("--detect", default="{}", help='JSON overrides of TargetDetectConfig, e.g. \'{"min_size_factor": 0.5}\'')
    args = ap.parse_args()
    if args.set in ("tuned", "dev", "held_out"):
        names = [n for n, (s, _) in BUILDS.items() if s == args.set]
    elif args.set == "all":
        names = list(BUILDS)
    else:
        names = args.set.split(",")
    report = {"benchmark": "targets", "preset": args.preset, "seeds": args.seed_list or args.seeds, "columns": args.columns,
              "beam_stride": args.beam_stride, "frames_per_stop": args.frames_per_stop, "fit_model": args.fit_model, "detect": json.loads(args.detect), "machine": machine_info(), "builds": {}}  # fmt: skip  # noqa: E501
    for name in names:
        report["builds"][name] = bench_build(name, args)
        print(json.dumps({name: report["builds"][name]}), file=sys.stderr, flush=True)
    json.dump(report, sys.stdout, indent=1)
    print()


if __name__ == "__main__":
    main()
