"""Is the stated uncertainty right? Coverage of the 95 % intervals, |error| / sigma, a calibration
curve and the verdict's "good", over simulated problems with known truth (issue 18).

    .venv/bin/python benchmarks/bench_uncertainty.py [--seeds 6] [--methods rep,energy]
        [--variants tuned,held_out] [--jobs 2] [--cache DIR] [--plot docs/img/uncertainty_calibration.png]
        [--out FILE]

Problems: radcal.sim.simulate_problem on the `paper` preset with 7 stops per scene (~100
observations, as the demo and issue 18's measurement), under the variants of bench_accuracy.py.
Decided before any tuning (BENCHMARKS.md says the same): TUNED are the variants the uncertainty
was developed on, HELD_OUT (bench_accuracy.HELD_OUT, the radar physics no model here was built
on) are only measured, and the two are reported apart.

Per (variant, seed), one task: every method's calibrate(), its curvature uncertainty, and the
jackknife over targets (radcal.calib.robust_covariance) that is now the primary one; the task's
figures are cached as JSON under --cache (a rerun only computes what is missing). Per group of
variants, method and estimator: the share of 95 % intervals that hold the truth per axis (aim
0.90-0.98), the median |error| / sigma per axis (aim 0.45-0.9), the observed coverage at the
nominal 50/68/90/95/99 %, and the verdict's "good" (radcal.evaluate.report.parameter_level): the
share of the parameters it calls good whose true error is within the stated limit (aim >= 0.9).
Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from _common import machine_info
from bench_accuracy import HELD_OUT, VARIANTS, _error, _init_worker, _params

AXES = ("roll_deg", "pitch_deg", "yaw_deg", "x_cm", "y_cm", "z_cm")
BASE_STOPS = 7
# decided before tuning (issue 18): developed on these, the held-out physics only measured
TUNED = ("paper", "half_stops", "flat_targets", "beam_gaussian")
HELD = ("po_rcs", "po_rcs_gain_spread", "two_ray_ground", "po_two_ray_sinc", "po_two_ray_asymmetric",
        "po_two_ray_artefacts")
assert set(HELD) <= HELD_OUT and not set(TUNED) & HELD_OUT  # bench_accuracy's held-out physics, none tuned on
LEVELS = (0.50, 0.68, 0.90, 0.95, 0.99)


def _deep_merge(a: dict, b: dict) -> dict:
    out = dict(a)
    for k, v in b.items():
        out[k] = _deep_merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def overrides(preset: str, variant: str) -> dict:
    """The simulator overrides of a variant on the BASE_STOPS-stop problem (half_stops halves those)."""
    from radcal.sim import make_config

    base = {"scene": {"stops": BASE_STOPS}}
    return _deep_merge(base, VARIANTS[variant][1](make_config(preset, base)))


def _estimator(unc, truth: np.ndarray, est: np.ndarray) -> dict:
    """The interval's half-widths and quantile, so the coverage at any level can be recomputed."""
    std = np.asarray(unc.std, float)
    half95 = (np.asarray(unc.ci95_high, float) - np.asarray(unc.ci95_low, float)) / 2.0
    return {"std": std.tolist(), "z95": (half95 / np.maximum(std, 1e-300)).tolist(),
            "poorly_constrained": list(unc.poorly_constrained)}


def run_task(preset: str, variant: str, seed: int, methods: list[str], cache: str | None) -> dict:
    path = Path(cache) / f"{variant}_{seed}.json" if cache else None
    row: dict = json.loads(path.read_text()) if path and path.exists() else {"variant": variant, "seed": seed, "methods": {}}
    from radcal.calib.solvers import SOLVERS as _solvers

    # a paper loss cached before its loss profile existed is recomputed (its fit is cheap)
    todo = [m for m in methods if m not in row["methods"] or (m not in _solvers and "loss_profile" not in row["methods"][m])]
    # a paper loss cached before its stand term existed gets that alone (its fit redone and checked against the cache's)
    from radcal.calib.robust_covariance import STAND_TERM_AXES

    stand = [m for m in methods if m not in todo and m in STAND_TERM_AXES and "failed" not in row["methods"][m]
             and "stand_shift" not in row["methods"][m]]
    if not todo and not stand:
        return row
    from _loss_profile import loss_profile_uncertainty
    from radcal.calib import calibrate
    from radcal.calib.robust_covariance import jackknife_deviations, jackknife_uncertainty
    from radcal.calib.solvers import SOLVERS
    from radcal.config import CalibConfig
    from radcal.sim import simulate_problem

    problem = simulate_problem(None, preset, seed, **overrides(preset, variant))
    truth = _params(problem.T_radar_lidar_true)
    row["observations"] = problem.num_observations
    for name in stand:
        row["methods"][name].update(_stand_entry(problem, CalibConfig(loss=name), truth, row["methods"][name]["error"]))
    for name in todo:
        config = CalibConfig(loss=name)
        t0 = time.perf_counter()
        try:
            result = calibrate(problem, config)
            t1 = time.perf_counter()
            d = jackknife_deviations(problem, config, result)
            jk = jackknife_uncertainty(problem, config, result, deviations=d)
        except Exception as exc:  # one method failing must not hide the others' figures
            row["methods"][name] = {"failed": f"{type(exc).__name__}: {exc}"}
            continue
        m = {"error": _error(result.parameters, truth).tolist(), "fit_s": round(t1 - t0, 2),
             "jackknife_s": round(time.perf_counter() - t1, 2), "curvature": _estimator(result.uncertainty, truth, result.parameters),
             "fell_back": bool(result.extras.get("energy", {}).get("used_energy") is False)}  # fmt: skip
        if jk is not None:
            m["jackknife"] = _estimator(jk, truth, result.parameters)
            m["jackknife"]["deviations"] = np.round(d, 6).tolist()
        if name not in SOLVERS:  # the paper's losses: the loss's own minimum and width (calib.loss_profile)
            t2 = time.perf_counter()
            lp = loss_profile_uncertainty(problem, result, config)
            if lp is not None:
                m["loss_profile"] = _estimator(lp, truth, result.parameters)
            m["loss_profile_s"] = round(time.perf_counter() - t2, 2)
        if name in STAND_TERM_AXES:
            m.update(_stand_entry(problem, config, truth, None, result))
        row["methods"][name] = m
    if path:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(row))
    return row


def _stand_entry(problem, config, truth: np.ndarray, cached_error: list[float] | None, result=None) -> dict:
    """The stand term's shift (radcal.calib.stand_bias), its seconds, and, where the fit is redone
    for it, how far the redone fit's error is from the cached one (0: the same fit)."""
    from radcal.calib import calibrate
    from radcal.calib.stand_bias import stand_bias_shift

    out: dict = {}
    if result is None:
        result = calibrate(problem, config)
        out["refit_vs_cache"] = float(np.max(np.abs(_error(result.parameters, truth) - np.asarray(cached_error))))
    t0 = time.perf_counter()
    shift = stand_bias_shift(problem, config, result)
    out["stand_shift"] = None if shift is None else np.round(shift, 6).tolist()
    out["stand_s"] = round(time.perf_counter() - t0, 2)
    return out


def _quantile_ratio(z95: np.ndarray, level: float) -> np.ndarray:
    """The interval's half-width at `level` over its 95 % one: Student's t when z95 says so, else
    the normal's ratio (the normal's interval, or one widened beyond its quantile)."""
    from scipy.stats import norm, t

    t975 = {d: t.ppf(0.975, d) for d in range(1, 200)}
    out = np.empty_like(z95)
    for i, z in np.ndenumerate(z95):
        dof = next((d for d, q in t975.items() if abs(q - z) < 1e-6), None)
        out[i] = (t.ppf(0.5 + level / 2, dof) / z) if dof is not None else norm.ppf(0.5 + level / 2) / norm.ppf(0.975)
    return out


ESTIMATORS = ("stated", "jackknife", "curvature", "max", "loss_profile", "max_profile", "jackknife_mad", "robust")
"""What the summary compares: "stated", what radcal states now (with_robust_uncertainty: "max" for
the paper's losses, "robust" for energy, each with robust_covariance.SYSTEMATIC_STD added in
quadrature where it has a term: rep's pitch and x, energy's x; rep also its stand term on roll and
pitch, robust_covariance.systematic_std); the jackknife and the curvature as such; "max", per axis the wider
of the two (the curvature where the estimate follows the guess, which no refit sees; rep's stated
before its systematic term); "loss_profile", the distance to the L1 loss's own minimum plus its
cluster-robust width (benchmarks/_loss_profile.py), and "max_profile", "max" widened to it (both
measured, not chosen); "jackknife_mad", the jackknife's spread from the median absolute deviation
of its replicates (a replicate that fell back to reprojection does not set it); "robust",
radcal.calib.robust_covariance.robust_jackknife (energy's since issue 18): the jackknife without the
replicates beyond 3 robust std of the median (Hampel), Student's t at the kept count - 1; a flagged
parameter's interval the widest of it, the plain jackknife's and the curvature's."""


def _with_systematic(a: tuple[np.ndarray, np.ndarray, list[str]], s: tuple[float, ...] | None
                     ) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """a with a systematic std added in quadrature (robust_covariance.with_systematic)."""
    if s is None:
        return a
    sv = np.asarray(s, dtype=float)
    std = np.sqrt(a[0] ** 2 + sv**2)
    half = np.sqrt((a[0] * a[1]) ** 2 + (1.959963984540054 * sv) ** 2)
    return std, half / np.maximum(std, 1e-300), a[2]


def _wider(a: tuple[np.ndarray, np.ndarray, list[str]], b: dict | None) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """a widened, axis by axis, to b's 95 % half-width where that is wider (robust_covariance.at_least)."""
    if b is None:
        return a
    sb, zb = np.array(b["std"]), np.array(b["z95"])
    use_b = sb * zb > a[0] * a[1]
    return np.where(use_b, sb, a[0]), np.where(use_b, zb, a[1]), a[2]


PRIMARY = "stated"
PLOTTED = {"curvature": "curvature (stated before issue 18)", "jackknife": "plain jackknife",
           "stated": "stated now (energy: robust jackknife; each + its systematic term)"}


def derive(h: dict, estimator: str, method: str) -> tuple[np.ndarray, np.ndarray, list[str]] | None:
    """(std, 95 % quantile, flagged parameters) of one method's figures under an estimator."""
    from radcal.calib.robust_covariance import at_least_curvature_applies, systematic_std

    if estimator == "stated":  # as with_robust_uncertainty: "max" or "robust", then the systematic terms
        base = derive(h, "max" if at_least_curvature_applies(method) else "robust", method)
        return None if base is None else _with_systematic(base, tuple(systematic_std(method, h.get("stand_shift"))))
    if estimator == "max_profile":
        base = derive(h, "max", method)
        return None if base is None or "loss_profile" not in h else _wider(base, h["loss_profile"])
    cur, jk = h.get("curvature"), h.get("jackknife")
    if estimator == "loss_profile":
        lp = h.get("loss_profile")
        return None if lp is None else (np.array(lp["std"]), np.array(lp["z95"]), lp["poorly_constrained"])
    if estimator == "curvature":
        return np.array(cur["std"]), np.array(cur["z95"]), cur["poorly_constrained"]
    if jk is None:
        return None
    if estimator == "jackknife":
        return np.array(jk["std"]), np.array(jk["z95"]), jk["poorly_constrained"]
    if estimator == "jackknife_mad":
        d = np.array(jk["deviations"])
        mad = 1.4826 * np.median(np.abs(d - np.median(d, 0)), 0)
        return np.sqrt(len(d) - 1) * mad, np.array(jk["z95"]), jk["poorly_constrained"]
    if estimator == "robust":
        return _robust(cur, jk)
    if estimator == "max":
        sc, sj = np.array(cur["std"]), np.array(jk["std"])
        hc, hj = sc * np.array(cur["z95"]), sj * np.array(jk["z95"])
        use_j = hj >= hc
        std = np.where(use_j, sj, sc)
        return std, np.where(use_j, jk["z95"], cur["z95"]), jk["poorly_constrained"]
    raise ValueError(estimator)


def _robust(cur: dict, jk: dict) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """The library's robust_jackknife on the cached figures (intervals about 0: only widths matter)."""
    from radcal.calib.robust_covariance import robust_jackknife
    from radcal.types import Uncertainty

    def unc(h: dict) -> Uncertainty:
        half = np.array(h["std"]) * np.array(h["z95"])
        return Uncertainty(std=np.array(h["std"]), ci95_low=-half, ci95_high=half, source="cached",
                           covariance=np.diag(np.array(h["std"]) ** 2), poorly_constrained=tuple(h["poorly_constrained"]))

    flagged = tuple(jk["poorly_constrained"]) + tuple(cur["poorly_constrained"])
    r = robust_jackknife(unc(jk), np.array(jk["deviations"]), unc(cur), flagged)
    std = np.asarray(r.std)
    return std, np.asarray(r.ci95_high) / np.maximum(std, 1e-300), sorted(set(flagged))


def summarise_group(rows: list[dict], method: str, estimator: str) -> dict | None:
    from radcal.evaluate.report import parameter_level, stated_limit

    have = [(r["methods"][method], d) for r in rows if "error" in r["methods"].get(method, {})
            if (d := derive(r["methods"][method], estimator, method)) is not None]
    if not have:
        return None
    E = np.abs(np.array([h["error"] for h, _ in have]))
    S = np.array([d[0] for _, d in have])
    Z = np.array([d[1] for _, d in have])
    ratio = E / np.maximum(S, 1e-300)
    curve = {}
    for level in LEVELS:
        half = Z * _quantile_ratio(Z, level) * S
        curve[f"{level:.2f}"] = round(float((E <= half).mean()), 3)
    cover95 = (E <= Z * S).mean(0)
    good_hits, good_n = 0, 0
    for (_, d), e in zip(have, E):
        for i in range(6):
            flagged = ["roll", "pitch", "yaw", "x", "y", "z"][i] in d[2]
            if parameter_level(i, d[0][i] * d[1][i], flagged) == "good":
                good_n += 1
                good_hits += int(e[i] <= stated_limit(i))
    return {"n": len(have), "coverage95": dict(zip(AXES, np.round(cover95, 3).tolist())),
            "median_error_over_sigma": dict(zip(AXES, np.round(np.median(ratio, 0), 2).tolist())),
            "calibration_curve": curve,
            "verdict_good": {"said_good": good_n, "within_limit": good_hits,
                             "share": round(good_hits / good_n, 3) if good_n else None},
            "fell_back": int(sum(h.get("fell_back", False) for h, _ in have))}


def summarise(rows: list[dict], methods: list[str]) -> dict:
    out: dict = {}
    # "pooled": issue 18's check as written (every problem, >= 60); tuned and held-out apart as decided
    for group, names in (("pooled", TUNED + HELD), ("tuned", TUNED), ("held_out", HELD)):
        rs = [r for r in rows if r["variant"] in names]
        out[group] = {"variants": [v for v in names if any(r["variant"] == v for r in rs)], "problems": len(rs),
                      "methods": {m: {e: s for e in ESTIMATORS if (s := summarise_group(rs, m, e))}
                                  for m in methods}}
    return out


def plot(summary: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 4), sharey=True)
    for ax, group in zip(axes, ("tuned", "held_out")):
        ax.plot([0, 1], [0, 1], color="0.6", lw=1, ls="--", label="ideal")
        for m, ests in summary[group]["methods"].items():
            for e, label in PLOTTED.items():
                if e not in ests:
                    continue
                s = ests[e]
                xs = [float(k) for k in s["calibration_curve"]]
                ax.plot(xs, list(s["calibration_curve"].values()), marker="o" if e == PRIMARY else "x",
                        ls="-" if e == PRIMARY else ":", label=f"{m}: {label}")
        ax.set_title(f"{group.replace('_', '-')} variants ({summary[group]['problems']} problems)")
        ax.set_xlabel("nominal coverage of the interval")
        ax.set_xlim(0.45, 1.0)
        ax.set_ylim(0.0, 1.02)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("observed share holding the truth (6 axes pooled)")
    axes[1].legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--seeds", type=int, default=6, help="seeds 0..N-1 of every variant (the cache is keyed by variant and seed)")
    ap.add_argument("--variants", default="tuned,held_out")
    ap.add_argument("--methods", default="rep,energy")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--cache", default=None, help="folder for each task's JSON (reruns reuse it)")
    ap.add_argument("--plot", type=Path, default=None)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--from-cache", action="store_true", help="summarise what --cache holds, computing nothing")
    args = ap.parse_args()
    groups = {"tuned": TUNED, "held_out": HELD}
    variants = [w for v in args.variants.split(",") if v for w in groups.get(v, (v,))]
    methods = args.methods.split(",")
    tasks = [(args.preset, v, s, methods, args.cache) for s in range(args.seeds) for v in variants]
    t0 = time.perf_counter()
    rows = []
    if args.from_cache:
        rows = [json.loads(p.read_text()) for p in sorted(Path(args.cache).glob("*.json"))]
        rows = [r for r in rows if r["variant"] in variants]
        tasks = []
    with ProcessPoolExecutor(max(1, args.jobs), mp_context=get_context("spawn"), initializer=_init_worker) as pool:
        futures = {pool.submit(run_task, *t): t for t in tasks}
        for f in as_completed(futures):
            rows.append(f.result())
            print(json.dumps({"done": f"{futures[f][1]} seed {futures[f][2]}",
                              "elapsed_s": round(time.perf_counter() - t0)}), file=sys.stderr, flush=True)
    summary = summarise(rows, methods)
    if args.plot:
        plot(summary, args.plot)
    machine = machine_info()
    machine.update(load_avg_end=round(os.getloadavg()[0], 1), jobs=args.jobs)
    report = {"benchmark": "uncertainty", "preset": args.preset, "stops_per_scene": BASE_STOPS, "seeds": args.seeds,
              "methods": methods, "tuned": list(TUNED), "held_out": list(HELD), "machine": machine,
              "wall_s": round(time.perf_counter() - t0, 1), "summary": summary, "runs": rows}  # fmt: skip
    text = json.dumps(report, indent=1)
    if args.out:
        args.out.write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
