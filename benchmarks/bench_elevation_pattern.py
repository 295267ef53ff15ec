"""A known elevation pattern (calib.energy.elevation_pattern_file) against the learnt one, and
against wrong ones a user with only a datasheet would give (issue 17).

    .venv/bin/python benchmarks/bench_elevation_pattern.py --variants dev --seeds 2 --first-seed 100
        [--patterns learnt,true,true-prior,datasheet,wide,narrow] [--out FILE.jsonl]

Per (variant, seed) one problem from radcal.sim.simulate_problem (bench_accuracy's variants: dev
variants on seeds 100+, held-out ones on 0+, reported apart) and `calibrate` (loss energy) under
each pattern:
- learnt: today's default (no file);
- true: the simulator's true two-way pattern written as a file, held fixed;
- true-prior: the same with a learnt correction (calib.energy.elevation_pattern_correction_db, --prior-db);
- datasheet: the other textbook shape of the declared beamwidth, untilted (a Gaussian where the
  truth is a sinc or asymmetric, a sinc where it is a Gaussian; one-way floor -30 dB), held fixed;
- wide / narrow: the true pattern 10 % wider / narrower about its peak, held fixed.
Each row: errors (deg, m), the stated std (result.uncertainty: the honest covariance, widened by
the lack-of-fit guard), the poorly constrained parameters, the guard's figures, whether the energy
fit was returned. Rows are appended to --out as JSON lines as they finish (a killed run keeps
what it did); a summary (medians per variant and pattern) is printed at the end.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from _common import machine_info
from bench_accuracy import DEV_VARIANTS, HELD_OUT, VARIANTS, _error, _init_worker, _params

PATTERNS = ("learnt", "true", "true-prior", "datasheet", "wide", "narrow")
SCALE = np.array([1.0, 1.0, 1.0, 100.0, 100.0, 100.0])  # deg, m -> cm
AXES = ("roll_deg", "pitch_deg", "yaw_deg", "x_cm", "y_cm", "z_cm")


def _true_spec(problem):
    from radcal.antenna import PatternSpec

    return PatternSpec(**problem.metadata["simulator"]["elevation_pattern"])


def pattern_for(problem, name: str):
    """The ElevationPattern a user would give under `name` (None: learnt)."""
    from radcal.antenna import PatternSpec, two_way_gain_db
    from radcal.calib.energy import true_elevation_pattern
    from radcal.io.elevation_pattern import ElevationPattern

    if name == "learnt":
        return None
    grid = np.linspace(-15.0, 15.0, 1201)
    if name == "datasheet":
        truth = _true_spec(problem)
        kind = "sinc" if truth.kind == "gaussian_floor" else "gaussian_floor"
        spec = PatternSpec(kind=kind, beamwidth_deg=float(problem.elevation_beamwidth_deg), floor_db=-30.0)
        return ElevationPattern(grid, two_way_gain_db(spec, np.radians(grid)))
    t = true_elevation_pattern(problem)
    el, g = np.asarray(t["elevation_deg"], float), np.asarray(t["gain_db"], float)
    peak = el[np.argmax(g)]
    factor = {"true": 1.0, "true-prior": 1.0, "wide": 1.1, "narrow": 0.9}[name]
    return ElevationPattern(peak + (el - peak) * factor, g - g.max())


def run_one(variant: str, seed: int, patterns: list[str], prior_db: float, tmp: Path) -> list[dict]:
    from radcal.calib import calibrate
    from radcal.config import CalibConfig
    from radcal.io.elevation_pattern import write_elevation_pattern
    from radcal.sim import make_config, simulate_problem

    problem = simulate_problem(None, "paper", seed, **VARIANTS[variant][1](make_config("paper")))
    truth = _params(problem.T_radar_lidar_true)
    rows = []
    for name in patterns:
        pat = pattern_for(problem, name)
        upd: dict = {}
        if pat is not None:
            path = tmp / f"{variant}_{seed}_{name}.csv"
            write_elevation_pattern(path, pat)
            upd = {"elevation_pattern_file": path,
                   "elevation_pattern_correction_db": prior_db if name == "true-prior" else 0.0}
        config = CalibConfig(loss="energy")
        config.energy = config.energy.model_copy(update=upd)
        t0 = time.perf_counter()
        result = calibrate(problem, config)
        err = _error(result.parameters, truth)
        unc = result.uncertainty
        info = result.extras.get("energy", {})
        rows.append({"variant": variant, "held_out": variant in HELD_OUT, "seed": seed, "pattern": name,
                     "error": err.tolist(), "std": np.asarray(unc.std, float).tolist() if unc is not None else None,
                     "poorly_constrained": list(unc.poorly_constrained) if unc is not None else [],
                     "used_energy": info.get("used_energy"), "fallback_reason": info.get("fallback_reason"),
                     "lack_of_fit": info.get("lack_of_fit"), "source": info.get("elevation_pattern"),
                     "energy_std_db": result.final_losses.get("energy_std_db"),
                     "time_s": round(time.perf_counter() - t0, 1), "warnings": list(result.warnings)[:4]})
    return rows


def summarise(rows: list[dict]) -> dict:
    """Per variant and pattern: median |error| per axis, z |error| / stated z std per seed, flags."""
    out: dict = {}
    for r in rows:
        out.setdefault(r["variant"], {}).setdefault(r["pattern"], []).append(r)
    summary: dict = {}
    for v, by in out.items():
        summary[v] = {}
        for p, rs in by.items():
            e = np.abs(np.array([r["error"] for r in rs])) * SCALE
            z_ratio = [abs(r["error"][5]) / r["std"][5] if r["std"] and r["std"][5] > 0 else None for r in rs]
            summary[v][p] = {"seeds": [r["seed"] for r in rs], "median": dict(zip(AXES, np.round(np.median(e, 0), 4).tolist())),
                             "z_cm": np.round(e[:, 5], 3).tolist(),
                             "z_std_cm": [round(100 * r["std"][5], 3) if r["std"] else None for r in rs],
                             "z_error_over_std": [None if q is None else round(q, 2) for q in z_ratio],
                             "z_flagged": ["z" in r["poorly_constrained"] for r in rs],
                             "lack_of_fit_flagged": [bool((r["lack_of_fit"] or {}).get("flagged")) for r in rs],
                             "used_energy": [r["used_energy"] for r in rs]}
    return summary


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variants", default="dev", help="comma-separated; 'dev' / 'held_out' stand for those sets")
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--first-seed", type=int, default=100)
    ap.add_argument("--patterns", default=",".join(PATTERNS))
    ap.add_argument("--prior-db", type=float, default=0.5, help="true-prior's elevation_pattern_correction_db")
    ap.add_argument("--out", type=Path, default=None, help="JSON lines, appended as rows finish")
    args = ap.parse_args()
    variants = [w for v in args.variants.split(",") if v for w in
                (list(DEV_VARIANTS) if v == "dev" else sorted(HELD_OUT, key=list(VARIANTS).index) if v == "held_out" else [v])]
    unknown = [v for v in variants if v not in VARIANTS]
    patterns = args.patterns.split(",")
    if unknown or set(patterns) - set(PATTERNS):
        ap.error(f"unknown variant(s) or pattern(s): {unknown} {sorted(set(patterns) - set(PATTERNS))}")
    _init_worker()
    machine = machine_info()
    t0 = time.perf_counter()
    rows: list[dict] = []
    with tempfile.TemporaryDirectory() as tmp:
        for v in variants:
            for s in range(args.first_seed, args.first_seed + args.seeds):
                new = run_one(v, s, patterns, args.prior_db, Path(tmp))
                rows += new
                if args.out:
                    with open(args.out, "a") as fh:
                        fh.writelines(json.dumps(r) + "\n" for r in new)
                print(json.dumps({"done": f"{v} seed {s}", "elapsed_s": round(time.perf_counter() - t0)}),
                      file=sys.stderr, flush=True)
    machine.update(load_avg_end=round(os.getloadavg()[0], 1))
    print(json.dumps({"benchmark": "elevation_pattern", "machine": machine, "wall_s": round(time.perf_counter() - t0, 1),
                      "prior_db": args.prior_db, "summary": summarise(rows)}, indent=1))


if __name__ == "__main__":
    main()
