"""A known elevation pattern (calib.energy.elevation_pattern_file) against the learnt one, and
against wrong ones a user with only a datasheet would give (issue 17).

    .venv/bin/python benchmarks/bench_elevation_pattern.py --variants dev --seeds 2 --first-seed 100
        [--patterns learnt,true,true-prior,datasheet,wide,narrow,reused] [--learn-seeds 10,11,12]
        [--reuse-cache DIR] [--out FILE.jsonl]

Per (variant, seed) one problem from radcal.sim.simulate_problem (bench_accuracy's variants: dev
variants on seeds 100+, held-out ones on 0+, reported apart) and `calibrate` (loss energy) under
each pattern:
- learnt: today's default (no file);
- true: the simulator's true two-way pattern written as a file, held fixed;
- true-prior: the same with a learnt correction (calib.energy.elevation_pattern_correction_db, --prior-db);
- datasheet: the other textbook shape of the declared beamwidth, untilted (a Gaussian where the
  truth is a sinc or asymmetric, a sinc where it is a Gaussian; one-way floor -30 dB), held fixed;
- wide / narrow: the true pattern 10 % wider / narrower about its peak, held fixed;
- reused: the intended workflow. The pattern learnt (default calibrate) on the same variant's
  problems of the --learn-seeds (disjoint from the evaluated seeds; the variant fixes the radar's
  pattern spec, the seed only the scenes, mount and noise: checked per problem), averaged as
  `radcal export-pattern` does (radcal.io.elevation_pattern.learnt_pattern and mean_pattern),
  written as a pattern file and given, held fixed, check on. Learnt once per variant (--reuse-cache
  keeps the file across runs).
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

PATTERNS = ("learnt", "true", "true-prior", "datasheet", "wide", "narrow", "reused")
SCALE = np.array([1.0, 1.0, 1.0, 100.0, 100.0, 100.0])  # deg, m -> cm
AXES = ("roll_deg", "pitch_deg", "yaw_deg", "x_cm", "y_cm", "z_cm")


def _true_spec(problem):
    from radcal.antenna import PatternSpec

    return PatternSpec(**problem.metadata["simulator"]["elevation_pattern"])


def _variant_problem(variant: str, seed: int):
    from radcal.sim import make_config, simulate_problem

    return simulate_problem(None, "paper", seed, **VARIANTS[variant][1](make_config("paper")))


def _versus_truth(pattern, problem) -> dict:
    """A pattern against the problem's true one where the truth is within 10 dB of its peak: RMS
    and worst difference (dB), and the shift of the peak (deg)."""
    from radcal.calib.energy import true_elevation_pattern

    t = true_elevation_pattern(problem)
    el, g = np.asarray(t["elevation_deg"], float), np.asarray(t["gain_db"], float)
    g = g - g.max()
    keep = (g >= -10.0) & (el >= pattern.elevation_deg[0]) & (el <= pattern.elevation_deg[-1])
    d = pattern.at(el[keep]) - g[keep]
    return {"rms_db": round(float(np.sqrt(np.mean(d**2))), 3), "max_abs_db": round(float(np.abs(d).max()), 3),
            "peak_shift_deg": round(float(pattern.elevation_deg[np.argmax(pattern.gain_db)] - el[np.argmax(g)]), 3)}


def reused_pattern(variant: str, learn_seeds: list[int], cache: Path) -> tuple[Path, dict]:
    """The variant's pattern learnt on learn_seeds' problems and averaged as `radcal export-pattern`
    does, as a pattern file under cache (read back where it is already there)."""
    from radcal.calib import calibrate
    from radcal.config import CalibConfig
    from radcal.io.elevation_pattern import learnt_pattern, mean_pattern, write_elevation_pattern

    path = cache / f"{variant}_learnt_{'-'.join(map(str, learn_seeds))}.csv"
    info_path = path.with_suffix(".json")
    if path.is_file() and info_path.is_file():
        return path, json.loads(info_path.read_text())
    patterns, learn, specs = [], [], []
    for s in learn_seeds:
        problem = _variant_problem(variant, s)
        specs.append(problem.metadata["simulator"]["elevation_pattern"])
        if specs[-1] != specs[0]:
            raise SystemExit(f"{variant}: the radar's pattern spec differs between seeds {learn_seeds[0]} and {s}")
        result = calibrate(problem, CalibConfig(loss="energy"))
        patterns.append(learnt_pattern(result.extras.get("elevation_pattern"), f"{variant} seed {s}"))
        err = _error(result.parameters, _params(problem.T_radar_lidar_true))
        learn.append({"seed": s, "z_cm": round(100 * abs(float(err[5])), 3), "versus_truth": _versus_truth(patterns[-1], problem)})
    pattern = mean_pattern(patterns)
    write_elevation_pattern(path, pattern, comment=f"bench_elevation_pattern: {variant} learnt on seeds {learn_seeds}")
    info = {"learn_seeds": learn_seeds, "spec": problem.metadata["simulator"]["elevation_pattern"], "learn_fits": learn,
            "versus_truth": _versus_truth(pattern, problem)}
    info_path.write_text(json.dumps(info))
    return path, info


def pattern_for(problem, name: str):
    """The ElevationPattern a user would give under `name` (None: learnt; reused: given by run_one)."""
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


def run_one(variant: str, seed: int, patterns: list[str], prior_db: float, tmp: Path,
            reused: tuple[Path, dict] | None = None) -> list[dict]:
    from radcal.calib import calibrate
    from radcal.config import CalibConfig
    from radcal.io.elevation_pattern import write_elevation_pattern

    problem = _variant_problem(variant, seed)
    if reused is not None and reused[1]["spec"] != problem.metadata["simulator"]["elevation_pattern"]:
        raise SystemExit(f"{variant} seed {seed}: the radar's pattern spec differs from the learning seeds'")
    truth = _params(problem.T_radar_lidar_true)
    rows = []
    for name in patterns:
        pat = None if name == "reused" else pattern_for(problem, name)
        upd: dict = {}
        if name == "reused" and reused is not None:
            upd = {"elevation_pattern_file": reused[0], "elevation_pattern_correction_db": 0.0}
        elif pat is not None:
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


def _unflagged(row: dict) -> int:
    """How many of roll, pitch, z are more than 3 stated std off without being flagged poorly constrained."""
    if not row["std"]:
        return 0
    return sum(abs(row["error"][i]) > 3 * row["std"][i] > 0 and AXES[i].split("_")[0] not in row["poorly_constrained"]
               for i in (0, 1, 5))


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
                             "used_energy": [r["used_energy"] for r in rs],
                             "refused": sum(p != "learnt" and str(r["source"]).startswith("learnt") for r in rs),
                             "unflagged_over_3_std": sum(_unflagged(r) for r in rs)}
    return summary


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variants", default="dev", help="comma-separated; 'dev' / 'held_out' stand for those sets")
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--first-seed", type=int, default=100)
    ap.add_argument("--patterns", default=",".join(PATTERNS))
    ap.add_argument("--prior-db", type=float, default=0.5, help="true-prior's elevation_pattern_correction_db")
    ap.add_argument("--learn-seeds", default="10,11,12", help="reused: the seeds the pattern is learnt on (disjoint from the evaluated)")
    ap.add_argument("--reuse-cache", type=Path, default=None, help="reused: keep the learnt pattern files here across runs")
    ap.add_argument("--out", type=Path, default=None, help="JSON lines, appended as rows finish")
    args = ap.parse_args()
    variants = [w for v in args.variants.split(",") if v for w in
                (list(DEV_VARIANTS) if v == "dev" else sorted(HELD_OUT, key=list(VARIANTS).index) if v == "held_out" else [v])]
    unknown = [v for v in variants if v not in VARIANTS]
    patterns = args.patterns.split(",")
    if unknown or set(patterns) - set(PATTERNS):
        ap.error(f"unknown variant(s) or pattern(s): {unknown} {sorted(set(patterns) - set(PATTERNS))}")
    learn_seeds = [int(x) for x in args.learn_seeds.split(",") if x]
    evaluated = range(args.first_seed, args.first_seed + args.seeds)
    if "reused" in patterns and (not learn_seeds or set(learn_seeds) & set(evaluated)):
        ap.error(f"--learn-seeds {learn_seeds} must be given and disjoint from the evaluated seeds {list(evaluated)}")
    _init_worker()
    machine = machine_info()
    t0 = time.perf_counter()
    rows: list[dict] = []
    reused_info: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        cache = args.reuse_cache or Path(tmp)
        cache.mkdir(parents=True, exist_ok=True)
        for v in variants:
            reused = reused_pattern(v, learn_seeds, cache) if "reused" in patterns else None
            if reused is not None:
                reused_info[v] = reused[1]
                print(json.dumps({"learnt": v, **reused[1]}), file=sys.stderr, flush=True)
            for s in evaluated:
                new = run_one(v, s, patterns, args.prior_db, Path(tmp), reused)
                rows += new
                if args.out:
                    with open(args.out, "a") as fh:
                        fh.writelines(json.dumps(r) + "\n" for r in new)
                print(json.dumps({"done": f"{v} seed {s}", "elapsed_s": round(time.perf_counter() - t0)}),
                      file=sys.stderr, flush=True)
    machine.update(load_avg_end=round(os.getloadavg()[0], 1))
    print(json.dumps({"benchmark": "elevation_pattern", "machine": machine, "wall_s": round(time.perf_counter() - t0, 1),
                      "prior_db": args.prior_db, "reused_patterns": reused_info, "summary": summarise(rows)}, indent=1))


if __name__ == "__main__":
    main()
