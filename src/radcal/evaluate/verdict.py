"""The verdict: good / fair / poor per parameter from the stated 95 % interval, and what to collect next."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from radcal.evaluate import metrics
from radcal.evaluate.report_input import (
    ReportInput,
)
from radcal.types import PARAMETER_NAMES, CalibrationResult, Uncertainty

# A parameter is called well constrained ("good") when its 95 % interval lies within +-LIMIT_GOOD of
# the estimate, poorly constrained when it reaches beyond +-LIMIT_POOR or the fit flags it. The
# limits are what matters for fusing radar with lidar at 20-50 m: 0.2 deg is 7-17 cm there, 1 deg
# is 35-87 cm, i.e. a different radar cell. (They were 1-sigma limits of 0.1 / 0.5 deg and 1 / 3
# cm: the same intervals at 1.96 sigma.)
LIMIT_GOOD = {"deg": 0.2, "m": 0.02}
LIMIT_POOR = {"deg": 1.0, "m": 0.06}
STD_GOOD = {u: v / 1.96 for u, v in LIMIT_GOOD.items()}  # the same limits as 1-sigma, for older callers
STD_POOR = {u: v / 1.96 for u, v in LIMIT_POOR.items()}


# --- verdict ----------------------------------------------------------------------------------


def _unit(i: int) -> str:
    return metrics.PARAMETER_UNITS[i]


def _fmt_std(v: float, unit: str) -> str:
    return f"{v:.3f} deg" if unit == "deg" else f"{v * 100:.2f} cm"


def stated_limit(i: int) -> float:
    """The error (deg or m) that a "good" on parameter i promises not to exceed (at 95 %)."""
    return LIMIT_GOOD[_unit(i)]


def parameter_level(i: int, half_width_95: float, flagged: bool) -> str:
    """good / fair / poor of parameter i from the half-width of its 95 % interval."""
    u = _unit(i)
    if flagged or not np.isfinite(half_width_95) or half_width_95 > LIMIT_POOR[u]:
        return "poor"
    return "good" if half_width_95 <= LIMIT_GOOD[u] else "fair"


# the verdict's sources, best first: the jackknife over targets was measured against the truth
# (BENCHMARKS.md "Uncertainty"); the curvature was not (energy's is overconfident off its model);
# the 50 % Monte Carlo is the paper's robustness figure (Fig. 8), a spread of half-data fits
# (energy falls back on some halves), not the full fit's uncertainty: the last resort
VERDICT_SOURCES = ("jackknife", "curvature", "monte_carlo")
SOURCE_LIMITS = {
    "jackknife": ("a jackknife over the targets (refits without 1/8 of them at a time); it cannot see an error "
                  "shared by every target (a range offset, a beam model wrong the same way for all)"),
    "curvature": ("the fit's curvature, which assumes its own model is right; on physics it was not built on the "
                  "energy configuration's was 4x too narrow in z (`radcal calibrate` states a jackknife)"),
    "monte_carlo": ("the 50 % subsample Monte Carlo (the paper's robustness figure): the spread of fits on half "
                    "the data, wider than the full fit's uncertainty and not checked as one"),
}


def verdict_uncertainty(res: CalibrationResult) -> Uncertainty | None:
    """The uncertainty the verdict speaks from (VERDICT_SOURCES order)."""
    found: dict[str, Uncertainty] = {}
    for u in [res.uncertainty, *(res.extras.get("uncertainties") or {}).values()]:
        if isinstance(u, Uncertainty) and u.source in VERDICT_SOURCES:
            found.setdefault(u.source, u)
    if not found and res.monte_carlo is not None and len(res.monte_carlo) > 1:
        s = metrics.monte_carlo_spread(res.monte_carlo)
        found["monte_carlo"] = Uncertainty(std=s["std"], ci95_low=s["ci95_low"], ci95_high=s["ci95_high"],
                                           source="monte_carlo")
    return next((found[k] for k in VERDICT_SOURCES if k in found), None)


def verdict(inp: ReportInput, name: str) -> dict[str, Any]:
    """Plain-language judgement of configuration `name`: which parameters to trust, what data to collect next."""
    res = inp.results[name]
    unc = verdict_uncertainty(res)
    levels: dict[str, str] = {}
    lines: list[str] = []
    if unc is None:
        lines.append(f"'{name}' carries no uncertainty (no Monte Carlo, no curvature), so this report cannot say "
                     "how far to trust it; run the Monte Carlo (monte_carlo.runs > 0).")
    else:
        half = (np.asarray(unc.ci95_high, float) - np.asarray(unc.ci95_low, float)) / 2.0
        flagged = set(unc.poorly_constrained)
        for i, p in enumerate(PARAMETER_NAMES):
            levels[p] = parameter_level(i, float(half[i]), p in flagged)

        def listing(ps: list[str]) -> str:
            return ", ".join(f"{p} (±{_fmt_std(half[PARAMETER_NAMES.index(p)], _unit(PARAMETER_NAMES.index(p)))})"
                             for p in ps)

        for lvl, text in (("good", "Well constrained"), ("fair", "Moderately constrained"),
                          ("poor", "Poorly constrained, do not rely on them")):
            ps = [p for p in PARAMETER_NAMES if levels[p] == lvl]
            if ps:
                lines.append(f"{text}: {listing(ps)}.")
        lines.append(f"(± is the 95 % interval, from {SOURCE_LIMITS.get(unc.source, unc.source)}. Well constrained: "
                     f"within ±{LIMIT_GOOD['deg']} deg / ±{LIMIT_GOOD['m'] * 100:.0f} cm; poorly beyond "
                     f"±{LIMIT_POOR['deg']} deg / ±{LIMIT_POOR['m'] * 100:.0f} cm.)")
    if inp.T_radar_lidar_true is not None:
        e = metrics.parameter_errors(res.T_radar_lidar, inp.T_radar_lidar_true)
        lines.append("Against the ground truth: " + ", ".join(
            f"{p} {v:+.3f} {u}" for p, u, v in zip(PARAMETER_NAMES, metrics.ERROR_UNITS, e.per_axis)) + ".")
    advice = _data_advice(inp, res, levels)
    return {"config": name, "levels": levels, "lines": lines, "advice": advice, "source": unc.source if unc else None,
            "warnings": list(res.warnings), "converged": bool(res.converged)}


def _data_advice(inp: ReportInput, res: CalibrationResult, levels: Mapping[str, str]) -> list[str]:
    """What data would tighten the weak parameters, from the geometry the problem actually has."""
    advice: list[str] = []
    if not res.converged:
        advice.append("The optimiser did not report convergence: raise calib.iterations or check the loss curves.")
    prob = inp.problem
    if prob is None:
        return advice
    check = metrics.elevation_check(prob, res.T_radar_lidar)
    rng = check.range_m
    az = np.asarray(prob.radar_azimuth_rad, dtype=float)
    sectors = np.unique(np.floor((az + np.pi) / (np.pi / 4)).astype(int) % 8)
    half_beam = prob.elevation_beamwidth_deg / 2.0
    weak = [p for p, lvl in levels.items() if lvl != "good"]
    if any(p in weak for p in ("roll", "pitch", "z")):
        spread = float(np.ptp(check.elevation_deg)) if len(check.elevation_deg) else 0.0
        near = int(np.sum(rng < 8.0))
        advice.append(
            "Roll, pitch and z live in the radar's missing elevation: range and azimuth barely change with them. "
            f"The target centres span {spread:.2f} deg of elevation against a {prob.elevation_beamwidth_deg:.1f} deg beam, "
            f"and {near} of {len(rng)} observations are closer than 8 m. Collect targets at several heights that step "
            f"through the beam (about ±{half_beam:.1f} deg, i.e. ±{np.tan(np.radians(half_beam)) * 5 * 100:.0f} cm at 5 m), "
            "at close range (3-8 m), all around the robot, and use a configuration that reads the energy (energy, mlp, mlp+ray)."
        )
        if not prob.has_samples:
            advice.append("This problem has no energy samples (samples.csv): without them only reprojection and "
                          "ray-pass losses can run, and roll, pitch and z stay weak.")
    if any(p in weak for p in ("yaw", "x", "y")) or len(sectors) < 6:
        advice.append(
            f"Targets were seen in {len(sectors)} of 8 azimuth sectors (45 deg each) at {rng.min():.1f}-{rng.max():.1f} m: "
            "yaw and x, y are best fixed by targets all around the robot and at a spread of ranges; "
            "add stops that put targets in the empty sectors."
        )
    if len(rng) < 60:
        advice.append(f"Only {len(rng)} observations: the paper used 104; more stops shrink every uncertainty "
                      "roughly as 1/sqrt(n).")
    if check.count_outside_beam:
        advice.append(f"{check.count_outside_beam} of {len(rng)} lidar target centres lie outside even the beam-aware "
                      "elevation bound after calibration: the main beam cannot reach them there, so the radar saw them "
                      "through its elevation sidelobes (close, strong reflectors), or the association or the pitch/roll "
                      "estimate is wrong. The paper's ray-pass loss pulls every one of them towards the radar plane; "
                      "targets placed within the main beam (heights near the radar's at long range) avoid that.")
    return advice
