"""A measured alternative to rep's stated uncertainty that was NOT chosen (issue 18): the paper's
reprojection loss's own minimum and its cluster-robust width. bench_uncertainty.py's
"loss_profile" and "max_profile" rows.

Why it was tried: rep's pitch ends 1.5-3.5 deg below the truth on nearly every simulated problem
and its jackknife sees none of it (the refits start from the same guess and run the same Adam);
if Adam stopped short of the loss's minimum in a flat valley, the distance to the minimum would
show it. The interval is

    |estimate - loss minimum|  +  t(K-1) * sqrt(V),   V = H^-1 B H^-1 at the minimum

with H the L1 loss's expected Hessian under Laplace residuals (density at 0 from the mean absolute
residual) and B the score's variance summed per target cluster (K clusters: the observations of
one reflector share its error). Why not chosen (BENCHMARKS.md "rep's pitch: a bias its data cannot
show"): the minimum is itself 1-2 deg below the true pitch, and it widened none of the intervals
that missed the truth.
"""

from __future__ import annotations

import numpy as np
import torch

from radcal.config import CalibConfig
from radcal.geometry import transform_to_xyz_rpy
from radcal.types import CalibrationProblem, CalibrationResult, Uncertainty

# central-difference steps (deg, m) of the Jacobian, as the curvature's
_STEPS = np.array([1e-4] * 3 + [1e-5] * 3)


def _theta(T: np.ndarray) -> np.ndarray:
    xyz, rpy = transform_to_xyz_rpy(T)
    return np.concatenate([rpy, xyz])


def _rep_value(problem: CalibrationProblem, config: CalibConfig, offset_m: float):
    """theta -> the paper's Eq. 2 (w_r mean|dr| + w_az mean|daz|) at theta, the range offset held."""
    from radcal.calib.uncertainty import _residual_fn

    fn = _residual_fn(problem, False)

    def value(theta: np.ndarray) -> float:
        with torch.no_grad():
            dr, daz = fn(torch.as_tensor(theta, dtype=torch.float64))
        return float(config.w_range * (dr - offset_m).abs().mean() + config.w_azimuth * daz.abs().mean())

    return fn, value


def loss_minimum(problem: CalibrationProblem, T_radar_lidar: np.ndarray, config: CalibConfig,
                 scale: np.ndarray | None = None, offset_m: float = 0.0) -> np.ndarray:
    """(6,) roll, pitch, yaw (deg), x, y, z (m) minimising rep's L1 loss, by Powell from T_radar_lidar
    (derivative-free: the L1 loss has kinks at every zero residual). scale: a typical step per
    parameter (the curvature's std) so that one tolerance suits degrees and metres."""
    from scipy.optimize import minimize

    _, value = _rep_value(problem, config, offset_m)
    theta0 = _theta(T_radar_lidar)
    s = np.where(np.isfinite(scale) & (scale > 0), scale, 1.0) if scale is not None else np.ones(6)  # type: ignore[operator]
    f = lambda z: value(theta0 + s * z)  # noqa: E731
    # Powell alone stopped early in the flat valley (pitch 0.3 deg short of where Nelder-Mead went on)
    res = minimize(f, np.zeros(6), method="Powell", options={"xtol": 1e-4, "ftol": 1e-12, "maxfev": 20000})
    res = minimize(f, res.x, method="Nelder-Mead", options={"xatol": 1e-4, "fatol": 1e-12, "maxfev": 20000})
    return theta0 + s * np.asarray(res.x, dtype=float)


def _jacobians(fn, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 6) d(range residual)/d theta and d(azimuth residual)/d theta by central differences."""
    t = torch.as_tensor(theta, dtype=torch.float64)
    cols_r, cols_a = [], []
    with torch.no_grad():
        for i, h in enumerate(_STEPS):
            e = torch.zeros_like(t)
            e[i] = h
            (rp, ap), (rm, am) = fn(t + e), fn(t - e)
            cols_r.append(((rp - rm) / (2 * h)).numpy())
            cols_a.append(((ap - am) / (2 * h)).numpy())
    return np.stack(cols_r, 1), np.stack(cols_a, 1)


def l1_sandwich(problem: CalibrationProblem, theta: np.ndarray, config: CalibConfig,
                offset_m: float = 0.0) -> tuple[np.ndarray, int]:
    """(6, 6) cluster-robust covariance of rep's L1 M-estimate at theta, and the number of clusters."""
    from radcal.calib.robust_covariance import target_clusters
    from radcal.calib.uncertainty import _residual_fn

    fn = _residual_fn(problem, False)
    with torch.no_grad():
        dr, daz = (x.numpy() for x in fn(torch.as_tensor(theta, dtype=torch.float64)))
    dr = dr - offset_m
    Jr, Ja = _jacobians(fn, theta)
    # Laplace residuals: density at 0 is 1/(2b), b the mean absolute residual; the expected Hessian
    # of w|r| is then 2 f(0) w g g^T = (w / b) g g^T
    b_r, b_a = max(float(np.abs(dr).mean()), 1e-6), max(float(np.abs(daz).mean()), 1e-9)
    H = (config.w_range / b_r) * Jr.T @ Jr + (config.w_azimuth / b_a) * Ja.T @ Ja
    score = config.w_range * np.sign(dr)[:, None] * Jr + config.w_azimuth * np.sign(daz)[:, None] * Ja  # (N, 6)
    clusters = target_clusters(problem)
    K = int(clusters.max()) + 1
    S = np.zeros((K, 6))
    np.add.at(S, clusters, score)
    S -= S.mean(0)
    B = K / max(K - 1, 1) * S.T @ S
    Hinv = np.linalg.pinv(H)
    return Hinv @ B @ Hinv, K


def loss_profile_uncertainty(problem: CalibrationProblem, result: CalibrationResult,
                             config: CalibConfig) -> Uncertainty | None:
    """The interval of the module doc, symmetric about result's estimate; None below MIN_GROUPS clusters."""
    from radcal.calib.robust_covariance import MIN_GROUPS, _t975
    from radcal.calib.uncertainty import weak_parameters
    from radcal.geometry import wrap_parameter_angles

    offset = float(result.extras.get("range_offset_m") or 0.0)
    est = np.asarray(result.parameters, dtype=float)
    scale = None if result.uncertainty is None else np.asarray(result.uncertainty.std, dtype=float)
    theta_min = loss_minimum(problem, result.T_radar_lidar, config, scale, offset)
    V, K = l1_sandwich(problem, theta_min, config, offset)
    if K < MIN_GROUPS:
        return None
    t = _t975(K - 1)
    lag = np.abs(wrap_parameter_angles(theta_min - est))
    half = lag + t * np.sqrt(np.clip(np.diag(V), 0.0, None))
    std = half / t
    scale_v = std / np.maximum(np.sqrt(np.clip(np.diag(V), 0.0, None)), 1e-300)
    cov = V * scale_v[:, None] * scale_v[None, :]
    return Uncertainty(std=std, ci95_low=est - half, ci95_high=est + half, source="loss_profile", covariance=cov,
                       poorly_constrained=weak_parameters(std, config))

