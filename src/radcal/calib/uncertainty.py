"""How far to trust each parameter: from the curvature of the reprojection loss, and from the
spread of a Monte Carlo over subsamples.

Curvature: Gauss-Newton on the reprojection residuals, whitened by noise levels fitted to the
final residuals (range and azimuth each their own), gives cov = (J^T J)^-1 over the six
reporting parameters (roll, pitch, yaw in degrees; x, y, z in metres). The energy terms are left
out: there is no noise model for them to be honest about, so for energy configurations this
covariance is an upper bound in roll, pitch and z. With --estimate-range-offset the offset is a
seventh parameter, marginalised out.
"""

from __future__ import annotations

import numpy as np
import torch

from radcal.calib import so3
from radcal.config import CalibConfig
from radcal.geometry import transform_to_xyz_rpy
from radcal.types import PARAMETER_NAMES, CalibrationProblem, Uncertainty

_Z95 = 1.959963984540054


def _residual_fn(problem: CalibrationProblem, with_offset: bool):
    p = torch.as_tensor(problem.T_lidar_target[:, :3, 3], dtype=torch.float64)
    r_meas = torch.as_tensor(problem.radar_range_m, dtype=torch.float64)
    az_meas = torch.as_tensor(problem.radar_azimuth_rad, dtype=torch.float64)

    def residuals(theta: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        R = so3.euler_to_matrix(torch.deg2rad(theta[:3]))
        q = p @ R.T + theta[3:6]
        offset = theta[6] if with_offset else 0.0
        dr = r_meas - (torch.linalg.norm(q, dim=-1) + offset)
        daz = torch.atan2(torch.sin(az_meas - torch.atan2(q[:, 1], q[:, 0])), torch.cos(az_meas - torch.atan2(q[:, 1], q[:, 0])))
        return dr, daz

    return residuals


def weak_parameters(std: np.ndarray, config: CalibConfig) -> tuple[str, ...]:
    limits = np.array([config.weak_angle_std_deg] * 3 + [config.weak_translation_std_m] * 3)
    return tuple(n for n, s, lim in zip(PARAMETER_NAMES, std, limits) if not np.isfinite(s) or s > lim)


def curvature_uncertainty(
    problem: CalibrationProblem, T_radar_lidar: np.ndarray, config: CalibConfig, range_offset_m: float = 0.0
) -> Uncertainty:
    """Gauss-Newton covariance of the reprojection fit at T_radar_lidar (see the module doc)."""
    xyz, rpy = transform_to_xyz_rpy(T_radar_lidar)
    with_offset = bool(config.estimate_range_offset)
    theta0 = np.concatenate([rpy, xyz] + ([[range_offset_m]] if with_offset else []))
    fn = _residual_fn(problem, with_offset)
    theta = torch.as_tensor(theta0, dtype=torch.float64)
    dr, daz = fn(theta)
    n = problem.num_observations
    dof = max(n - len(theta0) / 2.0, 1.0)
    sigma_r = max(float(np.sqrt((dr.numpy() ** 2).sum() / dof)), 1e-6)
    sigma_az = max(float(np.sqrt((daz.numpy() ** 2).sum() / dof)), 1e-7)

    def whitened(t: torch.Tensor) -> torch.Tensor:
        a, b = fn(t)
        return torch.cat([a / sigma_r, b / sigma_az])

    # central differences: 2P evaluations (autograd needs a backward pass per residual, and
    # its vectorised forward mode took 10x longer to set up than this takes to run)
    steps = np.array([1e-4] * 3 + [1e-5] * 3 + ([1e-5] if with_offset else []))
    with torch.no_grad():
        cols = []
        for i, h in enumerate(steps):
            e = torch.zeros_like(theta)
            e[i] = h
            cols.append(((whitened(theta + e) - whitened(theta - e)) / (2 * h)).numpy())
    J = np.stack(cols, 1)  # (2N, P)
    info = J.T @ J
    eig = np.linalg.eigvalsh(info)
    if eig[0] <= eig[-1] * 1e-14:
        cov_full = np.full_like(info, np.inf)
    else:
        cov_full = np.linalg.inv(info)
    cov = cov_full[:6, :6]
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    est = theta0[:6]
    return Uncertainty(
        std=std,
        ci95_low=est - _Z95 * std,
        ci95_high=est + _Z95 * std,
        source="curvature",
        covariance=cov,
        poorly_constrained=weak_parameters(std, config),
    )


def monte_carlo_uncertainty(parameters: np.ndarray, config: CalibConfig) -> Uncertainty:
    """Std and the 2.5-97.5 percentile interval of (runs, 6) Monte Carlo parameters."""
    params = np.asarray(parameters, dtype=np.float64)
    std = params.std(axis=0, ddof=1) if len(params) > 1 else np.full(6, np.nan)
    return Uncertainty(
        std=std,
        ci95_low=np.percentile(params, 2.5, axis=0),
        ci95_high=np.percentile(params, 97.5, axis=0),
        source="monte_carlo",
        covariance=np.cov(params.T) if len(params) > 1 else None,
        poorly_constrained=weak_parameters(std, config),
    )
