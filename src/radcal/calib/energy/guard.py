"""Lack-of-fit guard of the energy model (issue 17): does the model explain the peak powers, or is
there structure left in the residuals against the quantities that carry roll, pitch and z (the
predicted elevation, the range, the target's height in the radar frame, the view's elevation in
the target's frame)? Where there is, the energy's roll, pitch and z are widened and flagged.

The test: the main-lobe residuals (the observations that carry the geometry) in quantile bins of
each covariate; the bin means against the robust residual std give a reduced chi-square F per
covariate (about 1 when the model explains the energy: the fit removes little of B bins' worth of
structure). Observations of one reflector share its RCS error, so the bin means' variance is
taken cluster-robust (per reflector) where that is larger. When the largest F exceeds its 99.9 %
point (Bonferroni over the covariates), roll, pitch and z std are multiplied by sqrt(F), the
Birge-ratio inflation of a fit whose residual structure says the noise model is too optimistic.

`lack_of_fit` returns the figures and the inflation; it changes nothing. result.py applies it:
    std, cov = std * lof.inflation, cov * np.outer(lof.inflation, lof.inflation)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.stats import chi2 as chi2_dist

from radcal.calib.energy.fit import EnergyFit
from radcal.calib.energy.model import EnergyModel, Weights, view_elevation_deg
from radcal.config import EnergyConfig
from radcal.types import PARAMETER_NAMES, CalibrationProblem

BINS = 5  # quantile bins per covariate: about 10 main-lobe observations each on a 50-observation fit
MIN_PER_BIN = 6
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


def _covariates(problem: CalibrationProblem, fit: EnergyFit, geometry: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    rng, el = geometry["range"], geometry["el"]
    return {"elevation": el, "range": rng, "height": rng * np.sin(np.radians(el)),
            "view elevation": view_elevation_deg(problem, fit.T_radar_lidar)}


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


def lack_of_fit(problem: CalibrationProblem, fit: EnergyFit, cfg: EnergyConfig) -> LackOfFit:
    """The guard's figures and inflation for an energy fit (no inflation for a fallback)."""
    if not fit.used_energy or fit.theta is None or fit.layout is None or fit.data is None:
        return LackOfFit()
    model = EnergyModel(fit.layout, fit.data, cfg)
    w = Weights(1.0, 1.0, 1.0, energy=True, floor=cfg.beam_floor)
    r_db = model(fit.theta, w)[0]["energy"]
    g = model.geometry(fit.theta)
    v = model.valid
    G = model.beam(fit.theta, g["el"][v], cfg.beam_floor)[0]
    main = G >= -cfg.mainlobe_db
    if main.sum() < BINS * MIN_PER_BIN:
        return LackOfFit()
    s = 1.4826 * float(np.median(np.abs(r_db - np.median(r_db))))
    r = (r_db[main] - np.median(r_db[main])) / max(s, 1e-6)
    group = model.group[v][main]
    covs = {k: x[v][main] for k, x in _covariates(problem, fit, g).items()}
    stat = {k: round(_binned_f(r, x, group, BINS), 2) for k, x in covs.items()}
    dof = BINS - 1
    threshold = float(chi2_dist.ppf(1.0 - P_FALSE_FLAG / len(covs), dof) / dof)
    finite = {k: f for k, f in stat.items() if np.isfinite(f)}
    if not finite or max(finite.values()) <= threshold:
        return LackOfFit(stat, threshold)
    worst = max(finite, key=finite.__getitem__)
    inflation = np.ones(6)
    inflation[list(GUARDED)] = math.sqrt(finite[worst])
    names = tuple(PARAMETER_NAMES[i] for i in GUARDED)
    reason = (f"the energy model leaves structure in its residuals against the {worst} (binned reduced chi-square "
              f"{finite[worst]:.1f} > {threshold:.1f}): {', '.join(names)} widened {inflation[GUARDED[0]]:.1f}x")
    return LackOfFit(stat, threshold, inflation, names, reason)
