"""Methods a user would pick instead of the paper's, for the benchmarks to compare against.

- `planar_fit`: x, y and yaw on the radar plane, as TIER IV's radar-lidar calibrator estimates
  them: a closed-form 2D rigid fit (Kabsch) of the lidar target centres' (x, y) to the radar's
  measured centres; roll, pitch and z stay at the initial guess.
- `persic_two_step`: Persic et al. (2017, 2019): reprojection first (radcal's `rep`), then roll,
  pitch and z refined from a parametric model of each target's peak energy against its elevation
  in the beam, x, y and yaw held: range-compensated peak power in dB,
  E_k + 40 log10(r_k) = a - c * elevation_k^2 (a Gaussian beam, in dB a parabola), fitted robustly.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.optimize import least_squares

from radcal.calib.optimize import calibrate
from radcal.config import CalibConfig
from radcal.errors import ProblemError
from radcal.geometry import (
    cartesian_to_polar,
    transform_from_xyz_rpy,
    transform_points,
    transform_to_xyz_rpy,
    wrap_angle,
)
from radcal.types import CalibrationProblem, CalibrationResult


def _result(problem: CalibrationProblem, name: str, T: np.ndarray, t0: float, extras: dict) -> CalibrationResult:
    p = transform_points(T, problem.T_lidar_target[:, :3, 3])
    r, az, _ = cartesian_to_polar(p)
    return CalibrationResult(
        loss=name,
        T_radar_lidar=T,
        T_radar_lidar_initial=np.asarray(problem.T_radar_lidar_initial, dtype=float),
        final_losses={},
        loss_curves={},
        residual_range_m=problem.radar_range_m - r,
        residual_azimuth_rad=wrap_angle(problem.radar_azimuth_rad - az),
        obs_id=problem.obs_id.copy(),
        iterations=0,
        converged=True,
        elapsed_s=time.perf_counter() - t0,
        extras=extras,
    )


def planar_fit(problem: CalibrationProblem) -> CalibrationResult:
    """x, y, yaw by a 2D Kabsch fit on the radar plane; roll, pitch, z from the initial guess."""
    t0 = time.perf_counter()
    xyz0, rpy0 = transform_to_xyz_rpy(problem.T_radar_lidar_initial)
    # lidar centres levelled by the initial roll and pitch, then fitted in the plane
    level = transform_from_xyz_rpy([0, 0, 0], [rpy0[0], rpy0[1], 0.0])
    src = transform_points(level, problem.T_lidar_target[:, :3, 3])[:, :2]
    dst = np.stack([problem.radar_range_m * np.cos(problem.radar_azimuth_rad),
                    problem.radar_range_m * np.sin(problem.radar_azimuth_rad)], 1)
    cs, cd = src.mean(0), dst.mean(0)
    H = (src - cs).T @ (dst - cd)
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R2 = Vt.T @ D @ U.T
    yaw = np.degrees(np.arctan2(R2[1, 0], R2[0, 0]))
    t2 = cd - R2 @ cs
    T = transform_from_xyz_rpy([t2[0], t2[1], xyz0[2]], [rpy0[0], rpy0[1], yaw])
    return _result(problem, "baseline-2d", T, t0, {"method": "2D Kabsch fit of x, y, yaw on the radar plane"})


def peak_energy(problem: CalibrationProblem) -> np.ndarray:
    """(K,) the strongest sample of each observation (NaN where it has none)."""
    if not problem.has_samples:
        raise ProblemError("the two-step baseline needs the radar samples (samples.csv)")
    assert problem.sample_obs_index is not None and problem.sample_energy is not None
    peak = np.full(problem.num_observations, -np.inf)
    np.maximum.at(peak, problem.sample_obs_index, problem.sample_energy)
    return np.where(np.isfinite(peak), peak, np.nan)


def persic_two_step(
    problem: CalibrationProblem,
    config: CalibConfig | None = None,
    *,
    db_per_unit: float = 0.5,
    range_exponent: float = 4.0,
) -> CalibrationResult:
    """Reprojection, then roll, pitch, z from peak energy against elevation (see the module doc)."""
    t0 = time.perf_counter()
    config = (config or CalibConfig()).model_copy(update={"loss": "rep"})
    rep = calibrate(problem, config)
    xyz, rpy = transform_to_xyz_rpy(rep.T_radar_lidar)
    peak_db = peak_energy(problem) * db_per_unit
    ok = np.isfinite(peak_db)
    p_lidar = problem.T_lidar_target[ok, :3, 3]
    y = peak_db[ok] + 10.0 * range_exponent * np.log10(problem.radar_range_m[ok])
    bw = np.radians(problem.elevation_beamwidth_deg)
    c0 = 2.0 * 10.0 * np.log10(np.e) * 4.0 * np.log(2.0) / bw**2  # two-way Gaussian, dB per rad^2

    def elevation(theta: np.ndarray) -> np.ndarray:
        T = transform_from_xyz_rpy([xyz[0], xyz[1], theta[2]], [theta[0], theta[1], rpy[2]])
        return cartesian_to_polar(transform_points(T, p_lidar))[2]

    def residuals(theta: np.ndarray) -> np.ndarray:
        a, log_c = theta[3], theta[4]
        return y - (a - np.exp(log_c) * elevation(theta) ** 2)

    x0 = np.array([rpy[0], rpy[1], xyz[2], np.percentile(y, 90), np.log(c0)])
    scale = np.array([1.0, 1.0, 0.05, 10.0, 1.0])
    fit = least_squares(residuals, x0, loss="soft_l1", f_scale=3.0, x_scale=scale)
    roll, pitch, z = fit.x[:3]
    T = transform_from_xyz_rpy([xyz[0], xyz[1], z], [roll, pitch, rpy[2]])
    return _result(problem, "baseline-persic", T, t0, {
        "method": "reprojection, then roll/pitch/z from peak energy vs elevation (Gaussian beam)",
        "beam_curvature_db_per_deg2": float(np.exp(fit.x[4]) * np.radians(1) ** 2),
        "amplitude_db": float(fit.x[3]),
    })


__all__ = ["peak_energy", "persic_two_step", "planar_fit"]
