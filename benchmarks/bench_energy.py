"""The `energy` configuration against rep and the paper's configurations, on beams of several
shapes, with the Cramer-Rao bound beside the errors (issue 11; the bound is issue 7's).

Problems come from radcal.sim.simulate_problem (`--source sim`: the simulator's radar, its
`paper` preset, with the elevation pattern overridden per beam) or from the tests' small
generator (`--source factory`: tests/calib/energy_factory.py, the same physics, fast). Prints one
JSON object: per beam and configuration the median and worst absolute error per axis (degrees;
cm), the seeds on which an axis is worse than rep's, the wall time of each run, and, with
--crb, the bound (std) of the rep and energy measurement models and RMSE / bound.

    .venv/bin/python benchmarks/bench_energy.py --source sim --seeds 5 --configs rep,energy --crb
    .venv/bin/python benchmarks/bench_energy.py --source factory --seeds 3 --ablation
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pickle
import sys
import time
from pathlib import Path

import numpy as np

from _common import machine_info

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "calib"))

SIM_PATTERNS = {
    "gaussian": {"kind": "gaussian_floor", "beamwidth_deg": 1.8, "floor_db": -30.0},
    "sinc": {"kind": "sinc", "beamwidth_deg": 1.8, "floor_db": -30.0},
    "asymmetric": {"kind": "asymmetric", "beamwidth_deg": 1.8, "tilt_deg": 0.5, "upper_beamwidth_deg": 1.35,
                   "lower_beamwidth_deg": 2.4, "floor_db": -30.0},
    "table": {"kind": "table", "beamwidth_deg": 1.8, "floor_db": -30.0,
              "table_deg": [-15, -8, -5.5, -4, -3, -2.2, -1.6, -1.0, -0.5, 0.0, 0.4, 0.9, 1.4, 2.0, 2.6, 3.5, 5.0, 8, 15],
              "table_db": [-34, -27, -23, -19, -21, -13, -7.5, -3.0, -0.6, 0.0, -0.5, -2.6, -6.8, -14, -18, -17, -24, -29, -35]},
}
ABLATION = {  # the energy configuration with one part removed
    "energy": {},
    "-rcs (no aspect model)": {"rcs_order": 0},
    "-floor (main lobe only)": {"beam_floor": False},
    "-learnt shape (Gaussian)": {"beam_shape": "gaussian"},
    "-robust (least squares)": {"robust": False},
    "-staging (joint from guess)": {"rep_first": False},
    "-beam from data (nominal)": {"beam_from_data": False},
    "-beam ray hinge": {"beam_ray": False},
    "-guard": {"guard": False},
    "-sidelobes (0.3 dB everywhere)": {"beam_smoothness": 0.3},
    "-stiff main lobe (3 dB everywhere)": {"beam_stiff_halfwidths": 0.0},
    "-stiff first pass": {"stiff_first_pass": False},
}
SCALE = np.array([1, 1, 1, 100, 100, 100.0])  # degrees, cm
AXES = ("roll_deg", "pitch_deg", "yaw_deg", "x_cm", "y_cm", "z_cm")


def _problem(source: str, beam: str, seed: int, cache: Path | None):
    path = cache / f"{source}_{beam}_{seed}.pkl" if cache else None
    if path is not None and path.exists():
        return pickle.loads(path.read_bytes())
    if source == "sim":
        from radcal.sim import simulate_problem

        p = simulate_problem(None, "paper", seed, radar={"elevation_pattern": SIM_PATTERNS[beam]})
    else:
        from energy_factory import make_energy_problem

        p = make_energy_problem(seed, beam)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(pickle.dumps(p))
    return p


def _error(T: np.ndarray, T_true: np.ndarray) -> np.ndarray:
    from radcal.geometry import transform_to_xyz_rpy

    xyz, rpy = transform_to_xyz_rpy(T)
    xyz0, rpy0 = transform_to_xyz_rpy(T_true)
    d = np.concatenate([rpy - rpy0, xyz - xyz0])
    d[:3] = (d[:3] + 180.0) % 360.0 - 180.0
    return d * SCALE


def _run(problem, name: str, overrides: dict):
    from radcal.calib import calibrate
    from radcal.config import CalibConfig, EnergyConfig

    loss = "energy" if name in ABLATION else name
    cfg = CalibConfig(loss=loss, energy=EnergyConfig(**overrides))
    t0 = time.perf_counter()
    r = calibrate(problem, cfg)
    return r, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--source", choices=("sim", "factory"), default="sim")
    ap.add_argument("--beams", default="gaussian,sinc,asymmetric,table")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--configs", default="rep,energy", help="comma-separated; the paper's four and energy")
    ap.add_argument("--ablation", action="store_true", help="add the energy configuration with each part removed")
    ap.add_argument("--crb", action="store_true", help="the Cramer-Rao bound of rep and energy per problem")
    ap.add_argument("--cache", type=Path, default=None, help="keep generated problems here (pickles)")
    ap.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(max(1, int(os.environ.get("OMP_NUM_THREADS", "2") or 2)))
    configs = [c for c in args.configs.split(",") if c]
    if args.ablation:
        configs += [k for k in ABLATION if k not in configs]
    beams = args.beams.split(",")
    rows = []
    for beam in beams:
        for seed in range(args.seeds):
            t0 = time.perf_counter()
            p = _problem(args.source, beam, seed, args.cache)
            gen_s = time.perf_counter() - t0
            row = {"beam": beam, "seed": seed, "observations": p.num_observations, "generate_s": round(gen_s, 2),
                   "errors": {}, "time_s": {}, "warnings": {}}
            fits = {}
            for name in configs:
                r, dt = _run(p, name, ABLATION.get(name, {}))
                row["errors"][name] = _error(r.T_radar_lidar, p.T_radar_lidar_true).round(5).tolist()
                row["time_s"][name] = round(dt, 2)
                if r.warnings:
                    row["warnings"][name] = list(r.warnings)
                fits[name] = r
            if args.crb:
                from radcal.calib import energy as en
                from radcal.calib.crb import cramer_rao_bound
                from radcal.config import CalibConfig

                fit = en.fit_energy(p, CalibConfig(loss="energy"))
                s = fit.sigmas
                kw = dict(sigma_range_m=s["range_m"], sigma_azimuth_rad=math.radians(s["azimuth_deg"]))
                row["crb"] = {"rep": (cramer_rao_bound(p, "rep", **kw).std * SCALE).round(5).tolist()}
                if fit.theta is not None:
                    row["crb"]["energy"] = (cramer_rao_bound(p, "energy", fit=fit, sigma_energy_db=s.get("energy_db", 1.5), **kw).std * SCALE).round(5).tolist()  # noqa: E501
                row["noise"] = {k: round(v, 4) for k, v in s.items()}
            rows.append(row)
            print(json.dumps({"done": f"{beam} seed {seed}", "errors": row["errors"]}), file=sys.stderr, flush=True)
    summary = {}
    for beam in beams:
        rs = [r for r in rows if r["beam"] == beam]
        summary[beam] = {}
        for name in configs:
            E = np.abs(np.array([r["errors"][name] for r in rs]))
            entry = {"median": dict(zip(AXES, np.median(E, 0).round(4).tolist())),
                     "worst": dict(zip(AXES, E.max(0).round(4).tolist())),
                     "rmse": dict(zip(AXES, np.sqrt((E**2).mean(0)).round(4).tolist())),
                     "time_s_median": float(np.median([r["time_s"][name] for r in rs]))}
            if "rep" in configs and name != "rep":
                R = np.abs(np.array([r["errors"]["rep"] for r in rs]))
                entry["axes_worse_than_rep"] = [
                    f"seed {r['seed']} {AXES[a]}" for i, r in enumerate(rs) for a in range(6) if E[i, a] > R[i, a]]
            if args.crb and all("energy" in r.get("crb", {}) for r in rs):
                model = "energy" if name in ABLATION else "rep"
                bound = np.sqrt(np.mean(np.array([r["crb"][model] for r in rs]) ** 2, 0))
                entry["crb_" + model] = dict(zip(AXES, bound.round(4).tolist()))
                entry["rmse_over_crb"] = dict(zip(AXES, (np.sqrt((E**2).mean(0)) / bound).round(2).tolist()))
            summary[beam][name] = entry
    out = {"benchmark": "bench_energy", "source": args.source, "seeds": args.seeds, "machine": {**machine_info(), "torch_threads": int(os.environ.get("OMP_NUM_THREADS", "0") or 0)},  # noqa: E501
           "summary": summary, "runs": rows}
    text = json.dumps(out, indent=1)
    print(text)
    if args.out:
        args.out.write_text(text)


if __name__ == "__main__":
    main()
