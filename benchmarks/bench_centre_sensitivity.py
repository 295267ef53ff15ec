"""How the calibration answers errors in the targets' centres (issue 16: what centre error the end-to-end
check, "within 1.5x of the direct problem's error per axis", can bear).

    PYTHONPATH=src:benchmarks .venv/bin/python benchmarks/bench_centre_sensitivity.py --seeds 5 [--draws 3] [--build NAME]
        [--variants iso_4,up_3,...]

Per seed, the simulator's direct problem (radcal.sim.simulate_problem, the true target poses with the
problem's own small lidar-fit noise) is calibrated as it is, and again with each target's centre
moved by an error of a given kind, the same at every stop that sees it, as a target fit's error is:
- `iso_S`: a random offset per target, S mm standard deviation on each axis (`--draws` draws per seed);
- `vertical_S` / `horizontal_S`: the same, along the lidar's up axis only / across it only;
- `up_S`: every target S mm up (a shared bias, e.g. a fit pulled towards foam on top);
- `toward_S`: every sighting's centre S mm towards the lidar (a fit pulled towards the sensor);
- `shared_S`: every target's centre moved by one random offset of S mm fixed in the target's frame (a
  fit pulled towards the same part of every target, as one build's foam does);
- `tilt_S`: each target's orientation turned by S deg about a random axis (its centre kept);
- `stopturn_S` / `stopshift_S`: each stop's lidar pose off by a random rotation of S deg (about a random
  axis) / a random shift of S mm on each axis, the same for every target it sees (a stop's
  registration error in the map);
- `drop_N`: N targets, drawn at random, left out (targets the front end did not find).
Prints one JSON object: per variant and axis (roll, pitch, yaw in deg; x, y, z in mm) the RMSE over
seeds and draws, its ratio to the unmoved problem's RMSE, and the mean signed error.
"""

from __future__ import annotations

import argparse
import json
import sys
import zlib
from typing import Any

import numpy as np

from _common import machine_info

AXES = ("roll_deg", "pitch_deg", "yaw_deg", "x_mm", "y_mm", "z_mm")
_TO_REPORTED = np.array([1.0, 1.0, 1.0, 1000.0, 1000.0, 1000.0])
VARIANTS = (
    "none",
    "iso_2",
    "iso_4",
    "iso_8",
    "vertical_4",
    "horizontal_4",
    "up_3",
    "toward_3",
    "shared_3",
    "tilt_1",
    "tilt_3",
    "stopturn_0.02",
    "stopshift_3",
    "drop_2",
)
RANDOM_KINDS = ("iso", "shared", "stopturn", "stopshift", "vertical", "horizontal", "tilt", "drop")


def moved_centres(
    T_lidar_target: np.ndarray,
    targets: list[tuple[str, int]],
    variant: str,
    rng: np.random.Generator,
    stops: list[tuple[str, int]] | None = None,
) -> np.ndarray:
    """T_lidar_target (K, 4, 4) with each target's centre moved by `variant`'s error (metres from mm);
    stops (K,): the (scene, stop) of each row, for the stop variants."""
    T = T_lidar_target.copy()
    if variant == "none":
        return T
    kind, size = variant.rsplit("_", 1)
    s = float(size) / 1000.0
    if kind in ("stopturn", "stopshift"):
        from scipy.spatial.transform import Rotation

        assert stops is not None
        error = {}
        for key in sorted(set(stops)):
            E = np.eye(4)
            if kind == "stopturn":
                axis = rng.normal(size=3)
                E[:3, :3] = Rotation.from_rotvec(np.radians(float(size)) * axis / np.linalg.norm(axis)).as_matrix()
            else:
                E[:3, 3] = rng.normal(0.0, s, 3)
            error[key] = E
        return np.stack([error[key] @ T[k] for k, key in enumerate(stops)])
    keys = sorted(set(targets))
    if kind == "toward":
        t = T[:, :3, 3]
        T[:, :3, 3] = t - s * t / np.linalg.norm(t, axis=1, keepdims=True)
        return T
    if kind == "up":
        T[:, 2, 3] += s
        return T
    if kind == "tilt":
        from scipy.spatial.transform import Rotation

        axis = {key: rng.normal(size=3) for key in keys}
        turn = {key: Rotation.from_rotvec(np.radians(float(size)) * a / np.linalg.norm(a)).as_matrix() for key, a in axis.items()}
        for k, key in enumerate(targets):
            T[k, :3, :3] = T[k, :3, :3] @ turn[key]
        return T
    if kind == "shared":
        d = rng.normal(size=3)
        d *= s / np.linalg.norm(d)
        T[:, :3, 3] += np.einsum("kij,j->ki", T[:, :3, :3], d)
        return T
    offset = {key: rng.normal(0.0, s, 3) for key in keys}
    for k, key in enumerate(targets):
        d = offset[key].copy()
        if kind == "vertical":
            d[:2] = 0.0
        elif kind == "horizontal":
            d[2] = 0.0
        # iso: fixed in the target's own frame, as a fit error is; vertical/horizontal: in the lidar's
        # frame, whose up is the scene's at a static stop on flat ground.
        T[k, :3, 3] += T[k, :3, :3] @ d if kind == "iso" else d
    return T


def without_targets(problem: Any, targets: list[tuple[str, int]], n: int, rng: np.random.Generator) -> Any:
    """The problem without the observations (and their samples) of n targets drawn at random."""
    keys = sorted(set(targets))
    gone = {keys[i] for i in rng.choice(len(keys), n, replace=False)}
    return problem.subset(np.flatnonzero([key not in gone for key in targets]))


def run(seeds: int, draws: int, overrides: dict[str, Any], variants: tuple[str, ...] = VARIANTS) -> dict[str, Any]:
    from dataclasses import replace

    from radcal.calib.optimize import calibrate
    from radcal.config import RunConfig
    from radcal.geometry import transform_to_parameters, wrap_parameter_angles
    from radcal.sim import simulate_problem

    config = RunConfig().calib
    variants = ("none", *[v for v in variants if v != "none"])
    errors: dict[str, list[np.ndarray]] = {v: [] for v in variants}
    for seed in range(seeds):
        problem = simulate_problem(None, "paper", seed, **overrides)
        targets = list(zip(problem.scene, problem.target.tolist()))
        stops = list(zip(problem.scene, problem.stop.tolist()))
        for variant in variants:
            rng = np.random.default_rng([seed, zlib.crc32(variant.encode())])  # each variant its own stream
            for _ in range(draws if variant.split("_")[0] in RANDOM_KINDS else 1):
                if variant.startswith("drop_"):
                    moved = without_targets(problem, targets, int(variant.split("_")[1]), rng)
                else:
                    moved = replace(problem, T_lidar_target=moved_centres(problem.T_lidar_target, targets, variant, rng, stops))
                res = calibrate(moved, config)
                e = wrap_parameter_angles(transform_to_parameters(res.T_radar_lidar) - transform_to_parameters(problem.T_radar_lidar_true))
                errors[variant].append(np.asarray(e) * _TO_REPORTED)
        print(f"seed {seed} done", file=sys.stderr)
    base = np.sqrt(np.mean(np.square(errors["none"]), axis=0))
    summary = {}
    for variant, e in errors.items():
        rmse = np.sqrt(np.mean(np.square(e), axis=0))
        summary[variant] = {axis: {"rmse": round(float(r), 5), "ratio": round(float(r / b), 2), "mean": round(float(m), 5)}
                            for axis, r, b, m in zip(AXES, rmse, base, np.mean(e, axis=0))}  # fmt: skip
    return {"benchmark": "centre_sensitivity", "seeds": seeds, "draws": draws, "overrides": overrides,
            "machine": machine_info(), "summary": summary}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--draws", type=int, default=3, help="random draws per seed of the random variants")
    ap.add_argument("--build", default="", help="a bench_targets build whose simulator overrides to use")
    ap.add_argument("--variants", default=",".join(VARIANTS), help="which variants, separated by commas (none is always run)")
    args = ap.parse_args()
    overrides: dict[str, Any] = {}
    if args.build:
        from bench_targets import BUILDS

        overrides = BUILDS[args.build][1]
    print(json.dumps(run(args.seeds, args.draws, overrides, tuple(args.variants.split(","))), indent=1))


if __name__ == "__main__":
    main()
