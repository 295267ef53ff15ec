"""Lack-of-fit guard of the energy model (issue 17): does the model explain the peak powers, or is
there structure left in the residuals against the quantities that carry roll, pitch and z (the
predicted elevation, the range, the target's height in the radar frame, the view's elevation in
the target's frame)? Where there is, the energy's roll, pitch and z are widened and flagged.

The test: the main-lobe residuals (the observations that carry the geometry) in quantile bins of
each covariate; the bin means against the robust residual std give a reduced chi-square F per
covariate (about 1 when the model explains the energy: the fit removes little of B bins' worth of
structure). Observations of one reflector share its RCS error, so the bin means' variance is
taken cluster-robust (per reflector, about the bin mean) where that is larger. Roll, pitch and z std are multiplied
by sqrt(max(1, F)) of the largest F (the Birge-ratio inflation of a fit whose residual structure
says its noise model is too optimistic: on the development variants the fit's z error reached
2.3 of its std where F was 3, BENCHMARKS.md), and flagged when that F exceeds its 99.9 % point
(Bonferroni over the covariates).

`lack_of_fit` returns the figures and the inflation and changes nothing; fit_energy keeps them
(EnergyFit.inflation, info["lack_of_fit"]) and result.py applies them to the covariance in one line.
A sandwich covariance clustered by reflector was tried as the inflation and measured at 1.0-1.15
where the fit's z was 1.3-2.3 of its std off (BENCHMARKS.md): the shared RCS error is not what
makes the fit overconfident, the structure the model cannot follow is.

The other guard, `fallback_reason`, is fit_energy's exit to reprojection: too few main-lobe
observations, peaks that do not follow the model, a contradiction with the reprojection fit, or
too little information gained.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from scipy.stats import chi2 as chi2_dist

from radcal.calib.energy.model import RCS_ELEVATION_UNIT_DEG, EnergyData, EnergyLayout, EnergyModel, Weights
from radcal.config import EnergyConfig
from radcal.types import PARAMETER_NAMES

if TYPE_CHECKING:
    from radcal.calib.energy.fit import EnergyFit

BINS = 5  # quantile bins per covariate: 5-10 main-lobe observations each on a small fit
MIN_PER_BIN = 5
P_FALSE_FLAG = 1e-3  # a model that explains the energy is flagged this rarely (per fit)
GUARDED = (0, 1, 5)  # roll, pitch, z: what the energy determines


@dataclass(frozen=True)
class LackOfFit:
    """Reduced chi-square of the binned residuals per covariate, and what follows from it."""

    statistic: dict[str, float] = field(default_factory=dict)  # covariate -> F (reduced chi-square)
    threshold: float = math.inf  # F beyond this flags
    inflation: np.ndarray = field(default_factory=lambda: np.ones(6))  # (6,) factor on each std
    flagged: tuple[str, ...] = ()  # parameter names
    reason: str | None = None


def _covariates(data: EnergyData, geometry: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    rng, el = geometry["range"], geometry["el"]
    out = {"elevation": el, "range": rng, "height": rng * np.sin(np.radians(el))}
    if data.view_elevation is not None:  # seen from the reprojection fit: what the data holds
        out["view elevation"] = data.view_elevation.numpy() * RCS_ELEVATION_UNIT_DEG
    return out


def _binned_f(r: np.ndarray, x: np.ndarray, group: np.ndarray, bins: int) -> float:
    """Reduced chi-square of the bin means of the unit-variance residuals r over quantile bins of x."""
    edges = np.quantile(x, np.linspace(0.0, 1.0, bins + 1))
    b = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, bins - 1)
    terms = []
    for i in range(bins):
        sel = b == i
        n = int(sel.sum())
        if n < MIN_PER_BIN:
            continue
        mean = float(r[sel].mean())
        sums = np.bincount(group[sel], r[sel] - mean)  # per reflector: a shared RCS error adds up
        var = max(1.0 / n, float(np.sum(sums**2)) / n**2)
        terms.append(mean**2 / var)
    if len(terms) < 3:
        return float("nan")
    return float(np.sum(terms)) / (len(terms) - 1)


def lack_of_fit(theta: np.ndarray, layout: EnergyLayout, data: EnergyData, cfg: EnergyConfig) -> LackOfFit:
    """The guard's figures and inflation for the energy fit theta (P,)."""
    model = EnergyModel(layout, data, cfg)
    w = Weights(1.0, 1.0, 1.0, energy=True, floor=cfg.beam_floor)
    r_db = model(theta, w)[0]["energy"]
    g = model.geometry(theta)
    v = model.valid
    G = model.beam(theta, g["el"][v], cfg.beam_floor)[0]
    main = G >= -cfg.mainlobe_db
    if main.sum() < BINS * MIN_PER_BIN:
        return LackOfFit()
    s = 1.4826 * float(np.median(np.abs(r_db - np.median(r_db))))
    r = (r_db[main] - np.median(r_db[main])) / max(s, 1e-6)
    group = model.group[v][main]
    covs = {k: x[v][main] for k, x in _covariates(data, g).items()}
    stat = {k: round(_binned_f(r, x, group, BINS), 2) for k, x in covs.items()}
    dof = BINS - 1
    threshold = float(chi2_dist.ppf(1.0 - P_FALSE_FLAG / len(covs), dof) / dof)
    finite = {k: f for k, f in stat.items() if np.isfinite(f)}
    if not finite:
        return LackOfFit(stat, threshold)
    worst = max(finite, key=finite.__getitem__)
    inflation = np.ones(6)
    inflation[list(GUARDED)] = math.sqrt(max(1.0, finite[worst]))
    if finite[worst] <= threshold:
        return LackOfFit(stat, threshold, inflation)
    names = tuple(PARAMETER_NAMES[i] for i in GUARDED)
    reason = (f"the energy model leaves structure in its residuals against the {worst} (binned reduced chi-square "
              f"{finite[worst]:.1f} > {threshold:.1f}): {', '.join(names)} widened {inflation[GUARDED[0]]:.1f}x")
    return LackOfFit(stat, threshold, inflation, names, reason)


def fallback_reason(fit: EnergyFit, theta_rep: np.ndarray, cov: np.ndarray, cov_rep: np.ndarray, mainlobe: int,
                  cfg: EnergyConfig) -> str | None:
    """Why the energy fit must not be returned (None: it may); records the guard's figures in fit.info."""
    assert fit.theta is not None
    d = fit.theta[:6] - theta_rep[:6]
    try:
        chi2 = float(d @ np.linalg.solve(cov_rep, d))
    except np.linalg.LinAlgError:
        chi2 = float("inf")
    fit.info["consistency_chi2"] = chi2
    std_rep = np.sqrt(np.diag(cov_rep))[[0, 1, 5]]
    std_e = np.sqrt(np.diag(cov))[[0, 1, 5]]
    gain = float(np.min(std_rep / np.maximum(std_e, 1e-12)))
    fit.info["information_gain"] = gain
    sigma_energy_db = fit.sigmas["energy_db"]
    if mainlobe < cfg.min_mainlobe_observations:
        return f"only {mainlobe} observations lie in the main lobe of the learnt beam (need {cfg.min_mainlobe_observations})"
    if sigma_energy_db > cfg.max_energy_std_db:
        return f"the peaks do not follow the energy model (robust std {sigma_energy_db:.1f} dB > {cfg.max_energy_std_db} dB)"
    if chi2 > cfg.max_consistency_chi2:
        return f"the energy fit contradicts the reprojection fit (chi-square {chi2:.1f} > {cfg.max_consistency_chi2})"
    if gain < cfg.min_information_gain:
        return f"the energy adds too little information (roll/pitch/z std only {gain:.2f}x smaller than reprojection's)"
    return None


def apply_lack_of_fit(fit: EnergyFit, cfg: EnergyConfig) -> None:
    """Records the lack-of-fit guard's figures and inflation in the fit (the covariance is left as
    the curvature gave it: result.py widens it)."""
    assert fit.theta is not None and fit.layout is not None and fit.data is not None
    lof = lack_of_fit(fit.theta, fit.layout, fit.data, cfg)
    fit.inflation = lof.inflation
    fit.info["lack_of_fit"] = {"statistic": {k: f for k, f in lof.statistic.items() if math.isfinite(f)},
                               "threshold": round(lof.threshold, 2) if math.isfinite(lof.threshold) else None,
                               "inflation": round(float(lof.inflation.max()), 3), "flagged": list(lof.flagged),
                               "reason": lof.reason}
