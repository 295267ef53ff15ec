"""Issue 17's checks on the inputs and constraints of the default configuration: the scan grid
(samples written at 3, 4, 6 decimals), the declared-beam constraint (board-style problems without
samples) and the range offset (biases -0.3 to +0.3 m).

    .venv/bin/python benchmarks/bench_issue17.py [--seeds 5] [--board-seeds 10] [--offset-seeds 3]
        [--parts precision,beam,offset] [--out FILE]

precision: simulator `paper` preset, 3 scenes x 12 stops, seeds 0..N-1; samples rounded to 6, 4
and 3 decimals (problem.yaml declaring azimuths_per_turn, and not: an old file); the largest
difference from full precision of the `energy` result (deg, mm) and whether it used the energy.
beam: tests/calib/board_factory.py problems (29 detections, 18 deg beam, no samples, a tilted
initial guess), seeds 0..N-1; the most a target lies outside the beam (deg, <= 0: all within)
with and without calib.beam_constraint and for `rep`, and the default's reprojection cost over
the best within the beam (SLSQP from the truth, the result and the initial guess).
offset: the `paper` preset problems above with their measured ranges and samples shifted by the
bias (the cells a radar with that range offset reports); per loss (energy, rep) and bias, the
offset's error (mm) and the extrinsic errors (deg, cm) against the unbiased problem's without
--estimate-range-offset. Prints one JSON object.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "calib"))

SMALL = {"scenes": 3, "stops": 12}
BIASES_M = (-0.3, -0.1, 0.1, 0.3)


def _params(T: np.ndarray) -> np.ndarray:
    from radcal.geometry import transform_to_xyz_rpy

    xyz, rpy = transform_to_xyz_rpy(T)
    return np.concatenate([rpy, xyz])


def _errors(T: np.ndarray, T_true: np.ndarray) -> list[float]:
    e = np.abs(_params(T) - _params(T_true))
    return [round(float(v), 4) for v in e * [1, 1, 1, 100, 100, 100]]  # deg, cm


def precision(seeds: int) -> list[dict[str, Any]]:
    from radcal.calib import calibrate
    from radcal.config import CalibConfig
    from radcal.sim import simulate_problem

    rows = []
    for seed in range(seeds):
        p = simulate_problem(None, "paper", seed, scene=SMALL)
        ref = calibrate(p, CalibConfig())
        for decimals in (6, 4, 3):
            for declared in (True, False):
                q = dataclasses.replace(p, sample_xyz_radar=np.round(p.sample_xyz_radar, decimals),
                                        azimuths_per_turn=p.azimuths_per_turn if declared else None)
                r = calibrate(q, CalibConfig())
                d = np.abs(_params(r.T_radar_lidar) - _params(ref.T_radar_lidar))
                rows.append({"seed": seed, "decimals": decimals, "declared": declared,
                             "used_energy": bool(r.extras["energy"]["used_energy"]),
                             "max_angle_diff_deg": float(d[:3].max()), "max_xyz_diff_mm": float(1000 * d[3:].max())})
    return rows


def beam(seeds: int) -> list[dict[str, Any]]:
    import test_beam_constraint as tb
    from board_factory import make_board_problem

    from radcal.calib import calibrate
    from radcal.config import CalibConfig

    rows = []
    for seed in range(seeds):
        p = make_board_problem(seed, **tb.GUESS)
        out: dict[str, Any] = {"seed": seed}
        for name, cfg in (("default", CalibConfig()), ("default_off", CalibConfig(beam_constraint=False)),
                          ("rep", CalibConfig(loss="rep"))):
            r = calibrate(p, cfg)
            el, bound = tb._elevation_and_bound(p, r.T_radar_lidar)
            out[f"{name}_excess_deg"] = round(float(np.max(np.abs(el) - bound)), 3)
            out[f"{name}_errors"] = _errors(r.T_radar_lidar, p.T_radar_lidar_true)
            if name == "default":
                best = tb._best_within_beam(p, [r.T_radar_lidar, p.T_radar_lidar_true, p.T_radar_lidar_initial])
                out["cost_over_best"] = round(tb._cost(p, r.T_radar_lidar) / best, 4)
                out["at_bound"] = r.extras["beam_constraint"]["at_bound_observations"]
        rows.append(out)
    return rows


def offset(seeds: int) -> list[dict[str, Any]]:
    from test_range_offset import shifted

    from radcal.calib import calibrate
    from radcal.config import CalibConfig
    from radcal.sim import simulate_problem

    rows = []
    for seed in range(seeds):
        p = simulate_problem(None, "paper", seed, scene=SMALL)
        for loss in ("energy", "rep"):
            base = _errors(calibrate(p, CalibConfig(loss=loss)).T_radar_lidar, p.T_radar_lidar_true)
            rows.append({"seed": seed, "loss": loss, "bias_m": 0.0, "estimated": False, "errors": base})
            for b in BIASES_M:
                t0 = time.perf_counter()
                r = calibrate(shifted(p, b), CalibConfig(loss=loss, estimate_range_offset=True))
                err = _errors(r.T_radar_lidar, p.T_radar_lidar_true)
                rows.append({"seed": seed, "loss": loss, "bias_m": b, "estimated": True,
                             "offset_error_mm": round(1000 * (r.extras["range_offset_m"] - b), 2), "errors": err,
                             "worst_ratio": round(max(e / max(e0, 1e-3) for e, e0 in zip(err, base)), 3),
                             "wall_s": round(time.perf_counter() - t0, 1)})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--board-seeds", type=int, default=10)
    ap.add_argument("--offset-seeds", type=int, default=3)
    ap.add_argument("--parts", default="precision,beam,offset")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    parts = args.parts.split(",")
    t0 = time.perf_counter()
    out: dict[str, Any] = {}
    if "precision" in parts:
        out["precision"] = precision(args.seeds)
    if "beam" in parts:
        out["beam"] = beam(args.board_seeds)
    if "offset" in parts:
        out["offset"] = offset(args.offset_seeds)
    out["wall_s"] = round(time.perf_counter() - t0, 1)
    text = json.dumps(out, indent=1)
    if args.out:
        args.out.write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
