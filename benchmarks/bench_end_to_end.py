"""End to end against the direct problem, per axis, over seeds (issue 16: "`radcal run` on each build
is within 1.5x of the direct problem's error per axis", 5 seeds of a paper-size dataset).

    PYTHONPATH=src:benchmarks .venv/bin/python benchmarks/bench_end_to_end.py --build default --seeds 5 \
        [--sim JSON] [--fit-model mesh|plates|both] [--jobs 1] --out e2e_default.json [--resume]
    PYTHONPATH=src:benchmarks .venv/bin/python benchmarks/bench_end_to_end.py --rescore e2e_default.json
    ... --build tripod --seed-list 3 --keep /tmp/e2e_tripod  # one seed; keep its run folder and direct problem

For each seed, bench_frontend.frontend_report with --direct: simulate the build, run the pipeline to
the calibration, calibrate the simulator's direct problem of the same seed. The JSON (rewritten
after every seed, so a stopped run keeps the seeds it finished; --resume skips them) holds each
seed's report whole and the summary: per axis (roll, pitch, yaw in deg; x, y, z in mm) the RMSE
and median |error| of `radcal run` and of the direct problem over the seeds, their ratio (the
check: <= 1.5), the run's mean signed error (a bias shows there), the median of the direct problem's
stated 1-sigma and the run's RMSE over it (reads a ratio over tiny direct errors), and the targets
found. A seed whose run ended without a calibration is counted and left out of the axes.
--keep DIR keeps each seed's run folder (DIR/seed_N/run, its calibration problem in run/problem) and
direct problem (DIR/seed_N/direct_problem), so the calibration alone can be rerun on them in seconds.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

AXES = ("roll_deg", "pitch_deg", "yaw_deg", "x_mm", "y_mm", "z_mm")
RATIO_LIMIT = 1.5
_TO_REPORTED = np.array([1.0, 1.0, 1.0, 1000.0, 1000.0, 1000.0])  # deg stay deg, m -> mm


def _rmse(e: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(np.square(e), axis=0))


def axis_summary(run_err: np.ndarray, direct_err: np.ndarray, direct_std: np.ndarray | None = None) -> dict[str, dict[str, float | None]]:
    """Per axis over seeds: run and direct RMSE and median |error|, run/direct RMSE ratio, the run's
    mean signed error, and (with direct_std) the median direct 1-sigma and the run RMSE over it.
    Inputs (seeds, 6) in (roll, pitch, yaw) deg and (x, y, z) m; outputs in deg and mm."""
    run = np.asarray(run_err, dtype=float).reshape(-1, 6) * _TO_REPORTED
    direct = np.asarray(direct_err, dtype=float).reshape(-1, 6) * _TO_REPORTED
    run_rmse, direct_rmse = _rmse(run), _rmse(direct)
    # the median: one seed's curvature can call an axis barely constrained and state a sigma 40x the others'
    sigma = None if direct_std is None else np.median(np.asarray(direct_std, dtype=float).reshape(-1, 6) * _TO_REPORTED, axis=0)
    out: dict[str, dict[str, float | None]] = {}
    for i, axis in enumerate(AXES):
        out[axis] = {
            "run_rmse": float(run_rmse[i]), "direct_rmse": float(direct_rmse[i]),
            "ratio": float(run_rmse[i] / direct_rmse[i]) if direct_rmse[i] > 0 else None,
            "run_median_abs": float(np.median(np.abs(run[:, i]))), "direct_median_abs": float(np.median(np.abs(direct[:, i]))),
            "run_mean": float(np.mean(run[:, i])),
            "direct_sigma_median": None if sigma is None else float(sigma[i]),
            "run_over_direct_sigma": None if sigma is None or sigma[i] <= 0 else float(run_rmse[i] / sigma[i]),
        }  # fmt: skip
    return out


def _signed(entry: dict) -> list[float]:
    return [*entry["signed_rpy_deg"], *entry["signed_xyz_m"]]


def summarise(seeds: list[dict]) -> dict:
    """The summary of bench_frontend reports (with --direct), one per seed."""
    done = [r for r in seeds if "calibration" in r and "direct_problem" in r]
    counted = [r["frontend"] for r in seeds if r["frontend"]["targets_found"] is not None]  # a run stopped at the radar: not counted
    found = sum(int(fe["targets_found"]) for fe in counted)
    expected = sum(int(fe["targets_expected"]) for fe in counted)
    summary: dict = {"seeds": [r["seed"] for r in seeds], "seeds_without_calibration": [r["seed"] for r in seeds if r not in done],
                     "targets_found": found, "targets_expected": expected, **_target_checks(seeds),
                     "stopped": {str(r["seed"]): r["stopped"] for r in seeds if "stopped" in r}}  # fmt: skip
    if done:
        stds = [r["direct_problem"]["std"] for r in done]
        direct_std = np.array(stds) if all(s is not None for s in stds) else None
        summary["axes"] = axis_summary(np.array([_signed(r["calibration"]) for r in done]),
                                       np.array([_signed(r["direct_problem"]) for r in done]), direct_std)  # fmt: skip
        ratios = [a["ratio"] for a in summary["axes"].values()]
        summary["within_1_5x"] = all(r is not None and r <= RATIO_LIMIT for r in ratios)
    return summary


def _target_checks(seeds: list[dict]) -> dict:
    """Issue 16's target checks over the seeds: false targets (all seeds'), the largest per-seed centre
    median, the worst centre and orientation errors (None where a record predates them)."""
    fes = [r["frontend"] for r in seeds if "stopped" not in r]  # a stopped run has no fitted target to measure

    def values(key: str) -> list | None:
        found = [fe.get(key) for fe in fes]
        return None if not found or any(v is None for v in found) else found

    def most(key: str) -> float | None:
        v = values(key)
        return None if v is None else float(max(v))

    false = values("false_targets")
    return {"false_targets": None if false is None else int(sum(false)), "target_median_m_max": most("target_median_m"),
            "target_worst_m": most("target_worst_m"), "target_worst_deg": most("target_worst_deg")}


def table(summary: dict) -> str:
    """The per-axis markdown table of a summary."""
    lines = ["| axis | run RMSE | direct RMSE | ratio | run median abs | direct median abs | run mean | direct 1-sigma (median) | run RMSE / sigma |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]  # fmt: skip

    def f(v: float | None) -> str:
        return "-" if v is None else f"{v:.4g}"

    for axis, a in summary.get("axes", {}).items():
        ratio = f(a["ratio"]) if a["ratio"] is None or a["ratio"] <= RATIO_LIMIT else f"**{f(a['ratio'])}**"
        cells = [f(a["run_rmse"]), f(a["direct_rmse"]), ratio, f(a["run_median_abs"]), f(a["direct_median_abs"]),
                 f(a["run_mean"]), f(a["direct_sigma_median"]), f(a["run_over_direct_sigma"])]  # fmt: skip
        lines.append(f"| {axis} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def seed_table(seeds: list[dict]) -> str:
    """One row per seed: targets found, centre median, observations, signed errors of run and direct."""
    lines = ["| seed | targets found | false | centre median / worst (mm) | orientation median / worst (deg) | obs. run / direct | "
             "run roll / pitch / yaw (deg) | run x / y / z (mm) | direct roll / pitch / yaw (deg) | direct x / y / z (mm) |",
             "| ---: | ---: | ---: | ---: | ---: | ---: | --- | --- | --- | --- |"]  # fmt: skip

    def pair(fe: dict, keys: tuple[str, str], scale: float, digits: int) -> str:
        return " / ".join("-" if fe.get(k) is None else f"{fe[k] * scale:.{digits}f}" for k in keys)

    def errs(entry: dict | None, scale: float, key: str) -> str:
        return "-" if entry is None else " / ".join(f"{v * scale:+.4f}" if scale == 1 else f"{v * scale:+.2f}" for v in entry[key])

    for r in seeds:
        if "stopped" in r:
            found = "-" if r["frontend"]["targets_found"] is None else r["frontend"]["targets_found"]
            lines.append(f"| {r['seed']} | {found} of {r['frontend']['targets_expected']} | stopped at {r['stopped']['stage']}: "
                         f"{r['stopped']['reason']} |  |  |  |  |  |  |  |")
            continue
        fe, run, direct = r["frontend"], r.get("calibration"), r.get("direct_problem")
        centre = pair(fe, ("target_median_m", "target_worst_m"), 1000, 2)
        orientation = pair(fe, ("target_median_deg", "target_worst_deg"), 1, 2)
        obs = f"{fe['observations']} / {direct['observations'] if direct else '-'}"
        lines.append(f"| {r['seed']} | {fe['targets_found']} of {fe['targets_expected']} | {fe.get('false_targets', '-')} | {centre} | "
                     f"{orientation} | {obs} | {errs(run, 1, 'signed_rpy_deg')} | "
                     f"{errs(run, 1000, 'signed_xyz_m')} | {errs(direct, 1, 'signed_rpy_deg')} | {errs(direct, 1000, 'signed_xyz_m')} |")  # fmt: skip
    return "\n".join(lines)


def _write(path: Path, doc: dict) -> None:
    """Atomically: a stopped run leaves the previous seed's file whole."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".")
    with os.fdopen(fd, "w") as fh:
        json.dump(doc, fh, indent=1)
    os.replace(tmp, path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--build", default="default", help="a target build of bench_targets.BUILDS")
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--seeds", type=int, default=5, help="seeds 0..N-1")
    ap.add_argument("--seed-list", default=None, help="these seeds instead, comma separated (e.g. 3 or 0,2)")
    ap.add_argument("--keep", type=Path, default=None, help="keep each seed's run folder and direct problem under this folder")
    ap.add_argument("--sim", default="{}", help="more simulator overrides, JSON (merged over the build's)")
    ap.add_argument("--fit-model", choices=("mesh", "plates", "both"), default=None)
    ap.add_argument("--jobs", type=int, default=None, help="stops/map/targets.jobs (default: the run config's)")
    ap.add_argument("--out", type=Path, default=None, help="JSON written after every seed")
    ap.add_argument("--resume", action="store_true", help="keep the seeds already in --out and run the others")
    ap.add_argument("--rescore", type=Path, default=None, help="only summarise an earlier --out file")
    args = ap.parse_args()
    if args.rescore is not None:
        doc = json.loads(args.rescore.read_text())
        doc["summary"] = summarise(doc["runs"])
    else:
        from bench_frontend import _sim_overrides, frontend_report
        from bench_targets import BUILDS

        overrides = _sim_overrides(args.build, json.loads(args.sim))
        doc = {"benchmark": "end_to_end", "build": args.build, "set": BUILDS[args.build][0], "preset": args.preset,
               "sim_overrides": overrides, "fit_model": args.fit_model, "jobs": args.jobs, "runs": []}  # fmt: skip
        if args.resume and args.out is not None and args.out.exists():
            doc["runs"] = json.loads(args.out.read_text())["runs"]
        seeds = range(args.seeds) if args.seed_list is None else [int(s) for s in args.seed_list.split(",")]
        for seed in seeds:
            if any(r["seed"] == seed for r in doc["runs"]):
                continue
            kept = None if args.keep is None else args.keep / f"seed_{seed}"
            report = frontend_report(args.preset, seed, overrides, run=None if kept is None else kept / "run", direct=True,
                                     fit_model=args.fit_model, jobs=args.jobs,
                                     direct_out=None if kept is None else kept / "direct_problem")  # fmt: skip
            doc["runs"].append(report)
            doc["summary"] = summarise(doc["runs"])
            if args.out is not None:
                _write(args.out, doc)
            print(f"seed {seed} done: {json.dumps(doc['summary'].get('axes', {}).get('z_mm'))}", file=sys.stderr, flush=True)
        doc["summary"] = summarise(doc["runs"])
    if args.out is not None and args.rescore is None:
        _write(args.out, doc)
    json.dump(doc["summary"], sys.stdout, indent=1)
    print()
    print(table(doc["summary"]))
    print()
    print(seed_table(doc["runs"]))


if __name__ == "__main__":
    main()
