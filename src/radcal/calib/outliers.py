"""Outlier rejection after a robust fit: observations whose reprojection residual is many robust
standard deviations off are left out and the problem is fitted again without them.

A robust loss (Cauchy) already keeps a wrong association, a multipath ghost or a target that
moved from pulling much, but not from pulling at all: on the paper preset with 10% of the
observations paired with the wrong target, z was 1.4 cm off (3.7x its clean error) under the
Cauchy loss alone and came back within the clean error once they were rejected and the problem
refitted (tests/calib/test_outliers.py; the figures are in that test's docstring). Rejection cannot
give back what the rejected observations carried: on seed 2 the clean problem without its 26
corrupted observations is itself 3.6 cm off in z (clean 0.3 cm).

The threshold (`EnergyConfig.reject_outliers_std`, 6) was decided by measurement on the paper
preset, seeds 0 and 1: at 4 and at 6 robust std every corrupted observation (wrong association,
ghost 1-3 m beyond the target, target moved 0.5 m) was rejected; 6 rejects 4-5 clean observations
of ~275 (the simulator's clutter peaks, a real heavy tail), 4 rejects 9-12, with no gain.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from radcal.types import CalibrationProblem


@dataclass(frozen=True)
class Rejection:
    """Which observation rows to leave out, why (one dict per rejected observation), and a
    warning when too many exceed the threshold to call them outliers."""

    rows: np.ndarray  # (R,) int rows into the problem
    observations: list[dict]
    warning: str | None = None


def reprojection_outliers(
    problem: CalibrationProblem,
    residual_range_m: np.ndarray,
    residual_azimuth_rad: np.ndarray,
    sigma_range_m: float,
    sigma_azimuth_rad: float,
    threshold_std: float,
    max_fraction: float,
) -> Rejection:
    """Rows whose range or azimuth residual exceeds `threshold_std` robust std (sigma_*: the
    robust noise levels of the fit). When more than `max_fraction` of the observations exceed it,
    nothing is rejected (that is not a few outliers: the data or the initial guess are wrong) and
    the warning says so. threshold_std <= 0: never reject."""
    K = problem.num_observations
    none = Rejection(np.zeros(0, dtype=np.int64), [])
    if threshold_std <= 0 or K == 0:
        return none
    z_r = np.abs(residual_range_m) / max(sigma_range_m, 1e-12)
    z_a = np.abs(residual_azimuth_rad) / max(sigma_azimuth_rad, 1e-15)
    z = np.maximum(z_r, z_a)
    rows = np.flatnonzero(~np.isfinite(z) | (z > threshold_std))
    if len(rows) == 0:
        return none
    if len(rows) > max_fraction * K:
        return Rejection(none.rows, [], (
            f"{len(rows)} of {K} observations have a reprojection residual above {threshold_std:g} robust std: "
            f"more than {max_fraction:.0%}, so none was rejected; check the initial guess, the range resolution "
            "and the target associations"))
    out = []
    for k in rows:
        if z_r[k] >= z_a[k]:
            what = f"range residual {residual_range_m[k] * 100:+.1f} cm ({z_r[k]:.0f} std)"
        else:
            what = f"azimuth residual {math.degrees(residual_azimuth_rad[k]):+.2f} deg ({z_a[k]:.0f} std)"
        out.append({
            "obs_id": int(problem.obs_id[k]), "scene": problem.scene[k], "stop": int(problem.stop[k]),
            "target": int(problem.target[k]), "robust_z": float(z[k]),
            "reason": f"{what} > {threshold_std:g} std: a wrong association, a ghost or a moved target?",
        })
    return Rejection(rows.astype(np.int64), out)
