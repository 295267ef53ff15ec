"""Whether a radar range offset can be told from the extrinsic's translation, for the `energy`
configuration's `calib.energy.range_offset: auto` (docs/method.md "Range offset").

A constant offset b adds the same length to every measured range; a translation t adds u_k . t,
u_k the unit vector towards target k. Targets all around the radar make the two distinguishable;
targets that span little azimuth do not (b and the translation along the targets' mean direction
are then nearly one parameter, and estimating b costs x, y most of what the data held). The test is
the measurement model's own: the Gauss-Newton covariance of reprojection (range and azimuth
residuals at the fit's noise levels) with and without b, at the current estimate; b is estimated
when no translation std grows by more than `max_std_inflation`, the targets' azimuths spread
by at least MIN_AZIMUTH_SPREAD_DEG and there are at least MIN_OBSERVATIONS observations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from radcal.types import PARAMETER_NAMES, CalibrationProblem

TESTED = np.array([3, 4, 5])  # x, y, z: the offset trades with the translation (z: targets at one height)
# fewer observations than this: too few residual degrees of freedom for one more parameter (as
# radcal.calib.energy.result.MIN_OBSERVATIONS, under which nothing is called constrained)
MIN_OBSERVATIONS = 10
# targets' circular azimuth spread (deg) under which the offset is not estimated whatever the std
# ratio: at the fit's own noise levels a narrow fan can look separable (measured: a +-30 deg fan,
# spread 16-17 deg, gave 1.1-1.45x at the fit against 2.4-2.7x at the truth); +-90 deg is 54 deg
MIN_AZIMUTH_SPREAD_DEG = 30.0


@dataclass(frozen=True)
class OffsetSeparability:
    """The test's figures: the largest std factor (and on which parameter), the offset's
    correlation with x, y, z, the targets' azimuth spread and its std (m) were it estimated."""

    std_inflation: float
    worst_parameter: str
    correlation_xyz: tuple[float, float, float]
    azimuth_spread_deg: float
    offset_std_m: float

    def as_dict(self) -> dict[str, object]:
        return {"std_inflation": round(self.std_inflation, 3), "worst_parameter": self.worst_parameter,
                "correlation_xyz": [round(c, 3) for c in self.correlation_xyz],
                "azimuth_spread_deg": round(self.azimuth_spread_deg, 1), "offset_std_m": self.offset_std_m}


def _jacobian(problem: CalibrationProblem, T_radar_lidar: np.ndarray, sigma_range_m: float,
              sigma_azimuth_rad: float) -> np.ndarray:
    """(2K, 7) whitened d(range, azimuth)/d(rotation vector, translation, offset) at T."""
    q = problem.T_lidar_target[:, :3, 3] @ T_radar_lidar[:3, :3].T  # R c: a small rotation w moves p by w x q
    p = q + T_radar_lidar[:3, 3]
    u = p / np.maximum(np.linalg.norm(p, axis=1, keepdims=True), 1e-9)
    rho2 = np.maximum(p[:, 0] ** 2 + p[:, 1] ** 2, 1e-12)
    g = np.stack([-p[:, 1] / rho2, p[:, 0] / rho2, np.zeros(len(p))], axis=1)  # d azimuth / dp
    K = len(p)
    J = np.zeros((2 * K, 7))
    J[:K, :3], J[:K, 3:6], J[:K, 6] = np.cross(q, u), u, 1.0  # d(u.p)/dw = u.(w x q) = w.(q x u)
    J[K:, :3], J[K:, 3:6] = np.cross(q, g), g
    J[:K] /= sigma_range_m
    J[K:] /= sigma_azimuth_rad
    return J


def offset_separability(problem: CalibrationProblem, T_radar_lidar: np.ndarray, sigma_range_m: float,
                        sigma_azimuth_rad: float) -> OffsetSeparability:
    """How much estimating a range offset would widen the extrinsic (see the module's docstring)."""
    J = _jacobian(problem, np.asarray(T_radar_lidar, dtype=float), max(sigma_range_m, 1e-6), max(sigma_azimuth_rad, 1e-9))
    with_offset = np.linalg.pinv(J.T @ J, rcond=1e-12)
    without = np.linalg.pinv(J[:, :6].T @ J[:, :6], rcond=1e-12)
    ratio = np.sqrt(np.clip(np.diag(with_offset)[:6], 0.0, None) / np.maximum(np.diag(without), 1e-300))
    ratio = np.where(np.isfinite(ratio), ratio, np.inf)
    worst = int(TESTED[np.argmax(ratio[TESTED])])
    std = np.sqrt(np.clip(np.diag(with_offset), 0.0, None))
    cx, cy, cz = (float(with_offset[6, 3 + i] / max(std[6] * std[3 + i], 1e-300)) for i in range(3))
    p = problem.T_lidar_target[:, :3, 3] @ T_radar_lidar[:3, :3].T + T_radar_lidar[:3, 3]
    az = np.arctan2(p[:, 1], p[:, 0])
    # circular spread: 0 for one azimuth, 180 deg-ish for targets all around
    resultant = float(np.hypot(np.mean(np.cos(az)), np.mean(np.sin(az)))) if len(az) else 1.0
    spread = math.degrees(math.sqrt(max(-2.0 * math.log(max(resultant, 1e-12)), 0.0)))
    return OffsetSeparability(float(ratio[worst]), PARAMETER_NAMES[worst], (cx, cy, cz), spread, float(std[6]))


def offset_decision(sep: OffsetSeparability, max_std_inflation: float, num_observations: int) -> tuple[bool, str]:
    """(estimate it, why) for the `auto` mode."""
    if num_observations < MIN_OBSERVATIONS:
        return False, (f"not estimated: only {num_observations} observations (need {MIN_OBSERVATIONS}); set "
                       "calib.estimate_range_offset to force it")
    if sep.azimuth_spread_deg < MIN_AZIMUTH_SPREAD_DEG:
        return False, (f"not estimated: the targets span too little azimuth to separate it from the translation "
                       f"(circular spread {sep.azimuth_spread_deg:.0f} deg, need {MIN_AZIMUTH_SPREAD_DEG:g}); set "
                       "calib.estimate_range_offset to force it")
    if sep.std_inflation <= max_std_inflation:
        return True, (f"estimated: the targets' geometry separates it from the translation (estimating it widens "
                      f"{sep.worst_parameter} by {sep.std_inflation:.2f}x at most, limit {max_std_inflation:g}x)")
    return False, (f"not estimated: the targets' geometry does not separate it from the translation (it would widen "
                   f"{sep.worst_parameter} by {sep.std_inflation:.2f}x, limit {max_std_inflation:g}x; offset-x/y/z "
                   f"correlation {', '.join(f'{c:+.2f}' for c in sep.correlation_xyz)}); set "
                   "calib.estimate_range_offset to force it")
