"""The joint passes from two starts, and how their ends are combined and their spread stated.

The energy objective is not convex in the elevation pattern: on tripod seed 3 (end to end, issue
16) the staged fit (first pass with a stiff pattern) ended in a local minimum 8.3 mm off in z, and
one observation at the outlier threshold was enough to move it to another (5.2 mm off); the same
passes without the stiff first pass reached a third, of lower cost than both under every one of
their noise levels (3.3 mm off; BENCHMARKS.md, session 32). The stiff first pass is kept as one
start (it keeps the pattern from bending to the reprojection fit's roll/pitch error), the free one
is the other. Which end is nearer the truth the cost does not say reliably: on the outlier tests'
moved target (paper seed 0) the free start's fit had the lower cost and was 9.6 mm off in z with a
stated std of 3.1 mm, the staged one 8.9 mm with 4.2 mm. So combine_ends returns the mean of the
two ends by default (calib.energy.start_choice) and states a std that covers both (session 33).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from radcal.calib.energy.model import Weights
from radcal.calib.energy.solver import Robust, scaled_rho, transform_of
from radcal.config import EnergyConfig
from radcal.geometry import transform_to_xyz_rpy
from radcal.types import PARAMETER_NAMES

# theta, the final weights, nfev, what was left out of range/azimuth (fit._joint_passes' return)
Passes = tuple[np.ndarray, Weights, int, Any]


def robust_cost(residuals: dict[str, np.ndarray], robust: Robust) -> float:
    """The solver's objective (twice scipy's cost) of whitened residual parts: each part's sum of
    squares, through its robust loss (kind, scale in that part's std) where it has one."""
    total = 0.0
    for name, r in residuals.items():
        z = np.square(np.asarray(r, dtype=float))
        if name in robust and robust[name][0] != "linear":
            total += float(np.sum(scaled_rho(*robust[name], z)[0]))
        else:
            total += float(np.sum(z))
    return total


def better_of_two(staged: Passes, free: Passes, cost: Callable[[np.ndarray, Weights], float]
                  ) -> tuple[Passes, dict[str, Any]]:
    """The free start's passes where their cost is lower than the staged ones' under both fits'
    weights, else the staged ones; nfev is both runs'. Returns it and the figures (fit.info["start"])."""
    weights = (staged[1], free[1])
    c_staged = [cost(staged[0], w) for w in weights]
    c_free = [cost(free[0], w) for w in weights]
    use_free = all(f < s for s, f in zip(c_staged, c_free))
    pick = free if use_free else staged
    info = {"kept": "free" if use_free else "staged", "cost_staged": [round(c, 3) for c in c_staged],
            "cost_free": [round(c, 3) for c in c_free]}
    return (pick[0], pick[1], staged[2] + free[2], pick[3]), info


def _params(theta: np.ndarray) -> np.ndarray:
    """(6,) roll, pitch, yaw (deg), x, y, z (m) of theta's extrinsic, as the result states them."""
    xyz, rpy = transform_to_xyz_rpy(transform_of(theta))
    return np.concatenate([rpy, xyz])


def combine_ends(theta_kept: np.ndarray, cov_kept: np.ndarray, theta_other: np.ndarray, cov_other: np.ndarray,
                 cfg: EnergyConfig, offset: bool = False) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """The returned state and the factors on the kept end's std from both starts' ends (theta) and
    curvature covariances (deg, m); offset: theta's last entry is the range offset.
    cfg.start_choice "lower_cost": the kept end; "mean": its pattern with the extrinsic (and
    range offset) halfway to the other end's. The std: each
    axis's larger curvature variance plus the equal mixture's spread about the returned point
    (a quarter of the difference squared about the mean, half about one end: spread_inflation).
    Returns theta, the (6,) factors and fit.info["start"]'s figures."""
    p_kept, p_other = _params(theta_kept), _params(theta_other)
    s_kept = np.sqrt(np.clip(np.diag(cov_kept), 0, None))
    s_other = np.sqrt(np.clip(np.diag(cov_other), 0, None))
    d = p_other - p_kept
    theta = theta_kept
    if cfg.start_choice == "mean":
        theta = theta_kept.copy()
        theta[:6] = 0.5 * (theta_kept[:6] + theta_other[:6])
        if offset:  # the range offset trades with the translation: halfway too
            theta[-1] = 0.5 * (theta_kept[-1] + theta_other[-1])
    weight = 0.25 if cfg.start_choice == "mean" else 0.5
    factors = spread_inflation(s_kept, s_other, d, weight)
    apart = np.abs(d) / np.maximum(np.maximum(s_kept, s_other), 1e-15)
    worst = int(np.argmax(apart))
    return theta, factors, {
        "choice": cfg.start_choice, "kept_params": p_kept.tolist(), "other_params": p_other.tolist(),
        "kept_std": s_kept.tolist(), "other_std": s_other.tolist(), "inflation": np.round(factors, 3).tolist(),
        "apart_std": round(float(apart[worst]), 2), "apart_parameter": PARAMETER_NAMES[worst],
        "apart_difference": float(d[worst]), "disagree": bool(apart[worst] > cfg.start_disagreement_std)}


def spread_inflation(kept_std: np.ndarray, other_std: np.ndarray, difference: np.ndarray, weight: float
                     ) -> np.ndarray:
    """(6,) factors on the kept end's std that make each axis's std
    sqrt(max(kept_std**2, other_std**2) + weight * difference**2): no more confident than either
    start's curvature (each is that of the minimum its start ended in and does not see the
    other), and covering the other end where they disagree."""
    var = np.maximum(np.square(kept_std), np.square(other_std)) + weight * np.square(difference)
    return np.sqrt(var) / np.maximum(kept_std, 1e-15)
