"""Accuracy against ground truth: the paper's four configurations, `energy`, the baselines and
the initial guess, on the simulator's `paper` preset and harder variants; coverage of the
reported 95 % intervals; each method's RMSE over the Cramer-Rao bound.

    .venv/bin/python benchmarks/bench_accuracy.py [--seeds 5] [--variants paper,half_stops,...]
        [--methods initial,rep,mlp,mlp+ray,rep+ray,energy,baseline-2d,baseline-persic]
        [--crb-variants paper] [--jobs 2] [--preset paper] [--set calib.KEY=VALUE ...] [--out FILE]

Problems come from radcal.sim.simulate_problem, the simulator's direct problem (target poses
with the lidar fit's noise, radar centres and samples from simulated scans), not from the front
end on simulated files: 35 problems through the front end would not fit the 30-minute budget
(benchmarks/bench_stages.py times the front end; issue 5 bounds its accuracy against this).

Per variant, method and axis: median and worst absolute error over the seeds (roll, pitch, yaw
in degrees; x, y, z in cm), the RMSE, and the coverage of the method's reported 95 % interval
(result.uncertainty: the curvature interval of calibrate, the energy fit's own; the baselines
report none). With --crb-variants, the Cramer-Rao bound (radcal.calib.crb) of the `energy`
measurement model (reprojection plus peak energy; lidar target centres, per-target amplitudes,
RCS against aspect and the learnt beam as nuisance parameters; the physical limit of what the
measurements hold) and of the `rep` model (geometry only), at the truth, with the noise levels a
fit of the energy configuration measures; RMSE / bound per method. Each (variant, seed) is one
task; --jobs processes run them with one torch thread each. Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from _common import REAL_SCAN_ARTEFACTS, machine_info

AXES = ("roll_deg", "pitch_deg", "yaw_deg", "x_cm", "y_cm", "z_cm")
SCALE = np.array([1.0, 1.0, 1.0, 100.0, 100.0, 100.0])  # degrees, metres -> cm

# name -> (what it is, simulator overrides as a function of the preset's SimConfig)
VARIANTS: dict[str, tuple[str, Callable[[Any], dict]]] = {
    "paper": ("the preset as it is", lambda c: {}),
    "half_stops": ("half the stops per scene", lambda c: {"scene": {"stops": max(1, c.scene.stops // 2)}}),
    "radar_noise_x2": ("twice the radar's receiver noise power (+3 dB)",
                       lambda c: {"radar": {"noise_mean_counts": 2.0 * c.radar.noise_mean_counts}}),
    "guess_5deg_30cm": ("initial guess 5 deg and 0.3 m off on every axis",
                        lambda c: {"mount": {"guess_error_deg": 5.0, "guess_error_m": 0.3}}),
    "flat_targets": ("all targets at 1.00-1.05 m height (radar at ~1.05 m)",
                     lambda c: {"scene": {"target_height_m": [1.0, 1.05]}}),
    "beam_1deg": ("1 deg vertical beam (one-way -3 dB)", lambda c: {"radar": {"elevation_pattern": {"beamwidth_deg": 1.0}}}),
    "beam_3deg": ("3 deg vertical beam (one-way -3 dB)", lambda c: {"radar": {"elevation_pattern": {"beamwidth_deg": 3.0}}}),
}  # fmt: skip

# Held-out radar physics (issue 17): the reflector's RCS from its plates (radcal.sim.rcs_po),
# reflectors that differ by N(0, 2 dB), the two-ray ground (Fresnel, asphalt), under three beam
# shapes. Decided before any tuning on them: report them apart, never tune on them.
_BEAMS = {
    "gaussian": {"kind": "gaussian_floor", "beamwidth_deg": 1.8, "floor_db": -30.0},
    "sinc": {"kind": "sinc", "beamwidth_deg": 1.8, "floor_db": -30.0},
    "asymmetric": {"kind": "asymmetric", "beamwidth_deg": 1.8, "tilt_deg": 0.5, "upper_beamwidth_deg": 1.35,
                   "lower_beamwidth_deg": 2.4, "floor_db": -30.0},
}
_PO = {"rcs_model": "physical_optics"}
_SPREAD = {"target_gain_spread_db": 2.0}
_GROUND = {"ground": {"kind": "two_ray", "permittivity": 3.2, "permittivity_imag": 0.2, "roughness_m": 0.0005}}
_ARTEFACTS = dict(REAL_SCAN_ARTEFACTS)
HELD_OUT_VARIANTS: dict[str, tuple[str, Callable[[Any], dict]]] = {
    "po_rcs": ("physical-optics RCS of the plates (sinc beam)", lambda c: {"radar": _PO}),
    "po_rcs_triple_only": ("physical optics, cups only (no dihedral flashes, no plates): which part costs z",
                           lambda c: {"radar": {**_PO, "rcs_bounces": [3]}}),
    "po_rcs_gain_spread": ("physical-optics RCS, reflector gains N(0, 2 dB)", lambda c: {"radar": {**_PO, **_SPREAD}}),
    "two_ray_ground": ("home RCS, two-ray asphalt ground (eps 3.2-0.2j, 0.5 mm rough)", lambda c: {"radar": _GROUND}),
    "po_two_ray_sinc": ("physical optics + gains N(0, 2 dB) + two-ray ground, sinc beam",
                        lambda c: {"radar": {**_PO, **_SPREAD, **_GROUND, "elevation_pattern": _BEAMS["sinc"]}}),
    "po_two_ray_gaussian": ("physical optics + gains N(0, 2 dB) + two-ray ground, Gaussian beam",
                            lambda c: {"radar": {**_PO, **_SPREAD, **_GROUND, "elevation_pattern": _BEAMS["gaussian"]}}),
    "po_two_ray_asymmetric": ("physical optics + gains N(0, 2 dB) + two-ray ground, asymmetric tilted beam",
                              lambda c: {"radar": {**_PO, **_SPREAD, **_GROUND, "elevation_pattern": _BEAMS["asymmetric"]}}),
    "po_two_ray_artefacts": (("physical optics + gains + two-ray ground + real-scan artefacts (occlusion, noise texture, "
                              "interference, saturation at 68 dB; radcal.sim.radar_artefacts), sinc beam"),
                             lambda c: {"radar": {**_PO, **_SPREAD, **_GROUND, "artefacts": _ARTEFACTS}}),
}  # fmt: skip
VARIANTS.update({  # the home physics under the other beams: the controls of the po_two_ray_* variants
    "beam_gaussian": ("Gaussian elevation beam (home physics)", lambda c: {"radar": {"elevation_pattern": _BEAMS["gaussian"]}}),
    "beam_asymmetric": ("asymmetric tilted elevation beam (home physics)",
                        lambda c: {"radar": {"elevation_pattern": _BEAMS["asymmetric"]}}),
})
# Development variants of issue 17's energy model (fixed before any tuning on them, BENCHMARKS.md
# "issue 17: energy under held-out physics"): the held-out physics with other parameters (concrete
# and wet-soil grounds, wider gain spreads, other beam widths and tilts), run on seeds 100+ (--first-seed)
_DEV_GROUND_CONCRETE = {"ground": {"kind": "two_ray", "permittivity": 5.5, "permittivity_imag": 0.6, "roughness_m": 0.002}}
_DEV_GROUND_SOIL = {"ground": {"kind": "two_ray", "permittivity": 9.0, "permittivity_imag": 2.0, "roughness_m": 0.001}}
DEV_VARIANTS: dict[str, tuple[str, Callable[[Any], dict]]] = {
    "dev_po_concrete_sinc22": ("dev: PO + gains N(0, 3 dB) + two-ray concrete (eps 5.5-0.6j, 2 mm), sinc beam 2.2 deg",
                               lambda c: {"radar": {**_PO, "target_gain_spread_db": 3.0, **_DEV_GROUND_CONCRETE,
                                                    "elevation_pattern": {"kind": "sinc", "beamwidth_deg": 2.2, "floor_db": -28.0}}}),
    "dev_po_soil_gauss15": ("dev: PO + gains N(0, 1.5 dB) + two-ray wet soil (eps 9-2j, 1 mm), Gaussian beam 1.5 deg",
                            lambda c: {"radar": {**_PO, "target_gain_spread_db": 1.5, **_DEV_GROUND_SOIL,
                                                 "elevation_pattern": {"kind": "gaussian_floor", "beamwidth_deg": 1.5, "floor_db": -32.0}}}),
    "dev_po_cups_asym": ("dev: PO cups only + gains N(0, 2.5 dB), no ground, asymmetric beam tilted -0.4 deg (2.0 up, 1.4 down)",
                         lambda c: {"radar": {**_PO, "rcs_bounces": [3], "target_gain_spread_db": 2.5,
                                              "elevation_pattern": {"kind": "asymmetric", "beamwidth_deg": 1.7, "tilt_deg": -0.4,
                                                                    "upper_beamwidth_deg": 2.0, "lower_beamwidth_deg": 1.4,
                                                                    "floor_db": -30.0}}}),
}  # fmt: skip
VARIANTS.update(DEV_VARIANTS)
VARIANTS.update(HELD_OUT_VARIANTS)
HELD_OUT: frozenset[str] = frozenset(HELD_OUT_VARIANTS)
"""Variants nobody tunes on (issue 17): the summary marks them `held_out`."""
BASELINES = ("baseline-2d", "baseline-persic")


def default_methods() -> list[str]:
    from radcal.calib.solvers import SOLVERS as FURTHER_CONFIGS
    from radcal.types import LOSS_NAMES

    return ["initial", *LOSS_NAMES, *(["energy"] if "energy" in FURTHER_CONFIGS else []), *BASELINES]


def _params(T: np.ndarray) -> np.ndarray:
    from radcal.geometry import transform_to_xyz_rpy

    xyz, rpy = transform_to_xyz_rpy(T)
    return np.concatenate([rpy, xyz])


def _error(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    d = np.asarray(estimate, float) - truth
    d[:3] = (d[:3] + 180.0) % 360.0 - 180.0
    return d


def _config(sets: list[str]):
    import yaml

    from radcal.config import CalibConfig

    upd: dict = {}
    for item in sets:
        key, _, value = item.partition("=")
        upd[key.removeprefix("calib.")] = yaml.safe_load(value)
    return CalibConfig(**{**CalibConfig().model_dump(), **upd})


def _init_worker() -> None:
    import torch
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(1)
    threadpool_limits(limits=1)  # one thread of everything per worker: the workers fill the cores


def run_task(preset: str, variant: str, seed: int, methods: list[str], sets: list[str], crb: bool) -> dict:
    """Every method on one simulated problem; errors in degrees and metres (scaled later)."""
    from radcal.calib import calibrate
    from radcal.calib.baselines import persic_two_step, planar_fit
    from radcal.sim import make_config, simulate_problem

    config = _config(sets)
    t0 = time.perf_counter()
    problem = simulate_problem(None, preset, seed, **VARIANTS[variant][1](make_config(preset)))
    out: dict = {"variant": variant, "seed": seed, "observations": problem.num_observations,
                 "samples": 0 if problem.sample_energy is None else int(len(problem.sample_energy)),
                 "simulate_s": round(time.perf_counter() - t0, 2), "error": {}, "time_s": {}, "covered": {},
                 "std": {}, "warnings": {}}  # fmt: skip
    truth = _params(problem.T_radar_lidar_true)
    for name in methods:
        t0 = time.perf_counter()
        try:
            if name == "initial":
                est, result = _params(problem.T_radar_lidar_initial), None
            else:
                if name == "baseline-2d":
                    result = planar_fit(problem)
                elif name == "baseline-persic":
                    result = persic_two_step(problem, config)
                else:
                    result = calibrate(problem, config.model_copy(update={"loss": name}))
                est = result.parameters
        except Exception as exc:  # one method failing must not hide the others' figures
            out["warnings"][name] = [f"failed: {type(exc).__name__}: {exc}"]
            continue
        out["time_s"][name] = round(time.perf_counter() - t0, 2)
        out["error"][name] = _error(est, truth).tolist()
        unc = getattr(result, "uncertainty", None)
        if unc is not None:
            lo, hi = _error(unc.ci95_low, truth), _error(unc.ci95_high, truth)
            out["covered"][name] = ((lo <= 0) & (hi >= 0)).tolist()
            out["std"][name] = np.asarray(unc.std, float).tolist()
        if result is not None and result.warnings:
            out["warnings"][name] = list(result.warnings)[:3]
    if crb:
        out["crb"] = _crb(problem, config, preset)
    return out


def _crb(problem, config, preset: str) -> dict:
    """Bound std (degrees, metres) of the rep and energy measurement models at the truth."""
    try:
        from radcal.calib import energy as en
        from radcal.calib.crb import cramer_rao_bound
    except ImportError as exc:
        return {"error": f"not available: {exc}"}
    from radcal.sim import make_config

    try:
        fit = en.fit_energy(problem, config.model_copy(update={"loss": "energy"}))
        s = fit.sigmas
        kw = dict(sigma_range_m=s["range_m"], sigma_azimuth_rad=math.radians(s["azimuth_deg"]),
                  sigma_lidar_m=make_config(preset).problem.target_position_noise_m, sigmas_include_lidar=True)  # fmt: skip
        out = {"sigmas": {k: float(v) for k, v in s.items()}, "rep": cramer_rao_bound(problem, "rep", **kw).std.tolist()}
        if fit.theta is not None:
            out["energy"] = cramer_rao_bound(problem, "energy", fit=fit, sigma_energy_db=s.get("energy_db", 1.5), **kw).std.tolist()
        else:
            out["energy_error"] = f"energy model not fitted: {fit.reason}"
        return out
    except Exception as exc:
        return {"error": f"{type(exc).__name__}: {exc}"}


def _axes(values: np.ndarray, digits: int = 4) -> dict:
    return dict(zip(AXES, np.round(values, digits).tolist()))


def summarise(rows: list[dict], methods: list[str], variants: list[str]) -> dict:
    summary: dict = {}
    for variant in variants:
        rs = sorted((r for r in rows if r["variant"] == variant), key=lambda r: r["seed"])
        entry: dict = {"description": VARIANTS[variant][0], "held_out": variant in HELD_OUT, "seeds": [r["seed"] for r in rs],
                       "observations_median": float(np.median([r["observations"] for r in rs])) if rs else 0,
                       "methods": {}}  # fmt: skip
        for name in methods:
            have = [r for r in rs if name in r["error"]]
            if not have:
                continue
            E = np.abs(np.array([r["error"][name] for r in have])) * SCALE
            m = {"n": len(have), "median": _axes(np.median(E, 0)), "worst": _axes(E.max(0)),
                 "rmse": _axes(np.sqrt((E**2).mean(0))), "time_s_median": float(np.median([r["time_s"][name] for r in have]))}  # fmt: skip
            cov = [r["covered"][name] for r in have if name in r["covered"]]
            if cov:
                C = np.array(cov, dtype=bool)
                m["coverage"] = {"fraction": round(float(C.mean()), 3), "covered": int(C.sum()), "of": int(C.size),
                                 "per_axis": _axes(C.mean(0), 3)}  # fmt: skip
            if name != "rep" and all("rep" in r["error"] for r in have) and name != "initial":
                R = np.abs(np.array([r["error"]["rep"] for r in have])) * SCALE
                worse = E > R + 1e-9
                m["axes_worse_than_rep"] = [f"seed {r['seed']} {AXES[a]}" for i, r in enumerate(have) for a in range(6) if worse[i, a]]
            entry["methods"][name] = m
        crbs = [r["crb"] for r in rs if "crb" in r]
        if crbs:
            entry["crb"] = _crb_summary(crbs, entry["methods"])
        summary[variant] = entry
    return summary


def _crb_summary(crbs: list[dict], methods: dict) -> dict:
    out: dict = {}
    errors = [c["error"] for c in crbs if "error" in c]
    if errors:
        out["not_available"] = errors[0]
    for model in ("energy", "rep"):
        stds = [c[model] for c in crbs if model in c]
        if len(stds) != len(crbs) or not stds:
            continue
        bound = np.sqrt(np.mean((np.array(stds) * SCALE) ** 2, 0))  # RMS of the per-seed bounds
        out[model] = {"bound": _axes(bound, 5),
                      "rmse_over_bound": {name: _axes(np.array([m["rmse"][a] for a in AXES]) / bound, 2)
                                          for name, m in methods.items() if name != "initial"}}  # fmt: skip
    if "energy" not in out and not errors:
        reasons = [c.get("energy_error") for c in crbs if c.get("energy_error")]
        if reasons:
            out["energy_not_available"] = reasons[0]
    return out


def aims(summary: dict, rows: list[dict] | None = None) -> dict:
    """The accuracy aims of issue 4 (best configuration, paper preset) and issue 11 (energy)."""
    out: dict = {}
    paper = summary.get("paper", {}).get("methods", {})
    a4 = np.array([0.3, 0.3, 0.05, 1.0, 1.0, 2.0])
    best = {n: m for n, m in paper.items() if n not in ("initial", *BASELINES)}
    if best:
        met = {n: bool(np.all(np.array([m["median"][a] for a in AXES]) <= a4)) for n, m in best.items()}
        out["issue4_paper_median"] = {"aim": _axes(a4), "met_by": [n for n, ok in met.items() if ok]}
    a11 = np.array([0.1, 0.1, 0.02, 0.3, 0.3, 0.5])
    if any("energy" in v.get("methods", {}) for v in summary.values()):
        out["issue11_energy_median"] = {"aim": _axes(a11), "per_variant": {
            v: {"met": bool(np.all(np.array([e["methods"]["energy"]["median"][a] for a in AXES]) <= a11)),
                "axes_worse_than_rep": len(e["methods"]["energy"].get("axes_worse_than_rep", []))}
            for v, e in summary.items() if "energy" in e.get("methods", {})}}  # fmt: skip
    held = _issue17(summary, rows or [])
    if held:
        out["issue17_held_out"] = held
    return out


def _issue17(summary: dict, rows: list[dict]) -> dict:
    """Issue 17's check on each held-out variant: energy's medians against issue 11's aims, the
    seeds where energy is worse than rep in roll, pitch or z by more than rep's own 1 sigma, and
    the x, y, yaw RMSE over rep's (aim <= 1.5)."""
    a11 = np.array([0.1, 0.1, 0.02, 0.3, 0.3, 0.5])
    out: dict = {}
    for v, e in summary.items():
        m = e.get("methods", {})
        if not e.get("held_out") or "energy" not in m or "rep" not in m:
            continue
        worse = []
        for r in rows:
            if r["variant"] != v or "energy" not in r["error"] or "rep" not in r["error"] or "rep" not in r["std"]:
                continue
            sd = np.array(r["std"]["rep"])
            en, rp = np.abs(np.array(r["error"]["energy"])), np.abs(np.array(r["error"]["rep"]))
            worse += [f"seed {r['seed']} {AXES[a]}" for a in (0, 1, 5) if en[a] > rp[a] + sd[a]]
        ratio = {a: round(m["energy"]["rmse"][a] / max(m["rep"]["rmse"][a], 1e-12), 2) for a in ("yaw_deg", "x_cm", "y_cm")}
        out[v] = {"medians_met": bool(np.all(np.array([m["energy"]["median"][a] for a in AXES]) <= a11)),
                  "worse_than_rep_by_its_sigma": worse, "rmse_over_rep": ratio,
                  "rmse_ratio_met": bool(all(x <= 1.5 for x in ratio.values()))}  # fmt: skip
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--first-seed", type=int, default=0, help="seeds first-seed .. first-seed + seeds - 1 (dev variants: 100)")
    ap.add_argument("--variants", default=",".join(v for v in VARIANTS if v not in HELD_OUT and v not in DEV_VARIANTS),
                    help="comma-separated; 'held_out' / 'dev' stand for every held-out / development variant (default: the others)")
    ap.add_argument("--methods", default=None, help="comma-separated (default: every one)")
    ap.add_argument("--mlp-variants", default=None,
                    help="run the MLP configurations (mlp, mlp+ray: the costly ones) only on these variants (default: all)")
    ap.add_argument("--crb-variants", default="paper", help="variants to compute the Cramer-Rao bound on ('' for none)")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--set", dest="sets", action="append", default=[], help="calib.KEY=VALUE (YAML value)")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    variants = [w for v in args.variants.split(",") if v for w in (sorted(HELD_OUT, key=list(VARIANTS).index) if v == "held_out"
                                                          else list(DEV_VARIANTS) if v == "dev" else [v])]
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown:
        ap.error(f"unknown variant(s) {', '.join(unknown)} (valid: {', '.join(VARIANTS)})")
    methods = args.methods.split(",") if args.methods else default_methods()
    crb_variants = {v for v in args.crb_variants.split(",") if v}
    mlp_variants = set(args.mlp_variants.split(",")) if args.mlp_variants is not None else set(variants)

    def methods_of(v: str) -> list[str]:
        return [m for m in methods if v in mlp_variants or m not in ("mlp", "mlp+ray")]

    # the costliest tasks first, so that the pool's last task is a short one
    tasks = [(args.preset, v, s, methods_of(v), args.sets, v in crb_variants) for v in variants
             for s in range(args.first_seed, args.first_seed + args.seeds)]
    tasks.sort(key=lambda t: -len(t[3]))
    t0 = time.perf_counter()
    rows: list[dict] = []
    if args.jobs <= 1:
        _init_worker()
        for t in tasks:
            rows.append(run_task(*t))
            print(json.dumps({"done": f"{t[1]} seed {t[2]}"}), file=sys.stderr, flush=True)
    else:
        with ProcessPoolExecutor(args.jobs, mp_context=get_context("spawn"), initializer=_init_worker) as pool:
            futures = {pool.submit(run_task, *t): t for t in tasks}
            for f in as_completed(futures):
                rows.append(f.result())
                t = futures[f]
                print(json.dumps({"done": f"{t[1]} seed {t[2]}", "elapsed_s": round(time.perf_counter() - t0)}), file=sys.stderr, flush=True)
    rows.sort(key=lambda r: (variants.index(r["variant"]), r["seed"]))
    summary = summarise(rows, methods, variants)
    machine = machine_info()
    machine.update(load_avg_end=round(os.getloadavg()[0], 1), jobs=args.jobs, torch_threads_per_job=1)
    report = {"benchmark": "accuracy", "preset": args.preset, "source": "radcal.sim.simulate_problem (direct problem)",
              "seeds": args.seeds, "first_seed": args.first_seed, "methods": methods,
              "mlp_variants": sorted(mlp_variants), "calib_overrides": args.sets, "machine": machine,
              "wall_s": round(time.perf_counter() - t0, 1), "summary": summary, "aims": aims(summary, rows), "runs": rows}  # fmt: skip
    text = json.dumps(report, indent=1)
    if args.out:
        args.out.write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
