"""calibrate_energy: the fit, its outlier refit, the honest covariance and the CalibrationResult."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np
import torch

from radcal.calib.energy.fit import EnergyFit, fit_energy
from radcal.calib.energy.pattern import elevation_pattern
from radcal.calib.energy.torch_model import beam_centre_deg
from radcal.config import CalibConfig
from radcal.geometry import transform_to_xyz_rpy
from radcal.types import (
    PARAMETER_NAMES,
    CalibrationProblem,
    CalibrationResult,
    Uncertainty,
)

CONFIG_NAME = "energy"
_Z95 = 1.959963984540054


FALLBACK_NOTE = "; reprojection alone, whose curvature overstates roll, pitch and z"
"""Why a fallback flags roll, pitch and z whatever their curvature std: reprojection sees them only
through the slant range of the targets' small elevations, a second-order effect. Measured, its pitch
error on the paper preset (5 seeds) is up to 6 times its curvature std (1.5 deg against 0.25), and with
every target at one height (issue 9, seed 1) its z was 27 cm off at a curvature std of 4.5 cm."""

DISAGREE_STD = 3.5
MIN_OBSERVATIONS = 10
"""Fewer observations leave 2K - 6 residual degrees of freedom, too few for noise levels estimated
from the residuals (4 observations: every std came out 2-30x too small on the paper preset)."""


def honest_covariance(fit: EnergyFit) -> tuple[np.ndarray, np.ndarray, dict[str, str], tuple[str, ...]]:
    """The energy fit's covariance, with roll, pitch or z flagged where the energy fit and
    reprojection alone disagree on it by more than DISAGREE_STD of reprojection's std (one of them
    is wrong and nothing says which), and then all three widened to at least reprojection's std and
    the difference (the fit is coupled: wrong in one, suspect in all). Measured on the paper preset (3 scenes x 12 stops):
    normal scenes reach 2.8 (7 fits); every target at one height, pitch 4.4, where energy claimed
    0.11 deg and was 3.1 deg off. Widening wherever reprojection alone is weak was tried and
    dropped: that is where the energy is worth having (tests' generator, 60 observations:
    reprojection 1.3 deg, energy 0.04 deg and 0.03-0.05 deg off).
    Returns (cov, std, {parameter: why it was widened}, parameters to flag whatever their std)."""
    cov = np.array(fit.covariance, dtype=float)
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    notes: dict[str, str] = {}
    if not fit.used_energy:
        return cov, std, notes, ()
    std_rep = np.sqrt(np.clip(np.diag(fit.covariance_rep), 0.0, None))
    xyz_e, rpy_e = transform_to_xyz_rpy(fit.T_radar_lidar)
    xyz_r, rpy_r = transform_to_xyz_rpy(fit.T_rep)
    diff = np.abs(np.concatenate([rpy_e - rpy_r, xyz_e - xyz_r]))
    scale = np.ones(6)
    disagree = [i for i in (0, 1, 5) if np.isfinite(std_rep[i]) and diff[i] > DISAGREE_STD * std_rep[i]]
    if disagree:  # a coupled fit that is wrong in one of them is suspect in all three
        for i in (0, 1, 5):
            scale[i] = max(std[i], std_rep[i], diff[i]) / max(std[i], 1e-12)
    for i in disagree:
        unit = "deg" if i < 3 else "m"
        notes[PARAMETER_NAMES[i]] = (f"; the energy fit and reprojection alone disagree on it by {diff[i]:.3g} {unit}, "
                                     f"{diff[i] / std_rep[i]:.1f} times reprojection's std: the targets' geometry "
                                     "(one height, one range, or few) does not constrain it")
    for i in (0, 1, 5):
        if disagree and i not in disagree:
            notes[PARAMETER_NAMES[i]] = (f"; widened to reprojection's std and the difference of the two fits: they "
                                         f"disagree on {', '.join(PARAMETER_NAMES[j] for j in disagree)}, so the coupled "
                                         "energy fit is not trusted here either")
    if notes:
        cov = cov * scale[:, None] * scale[None, :]
        std = std * scale
    return cov, std, notes, tuple(PARAMETER_NAMES[i] for i in disagree)


def rep_residuals(problem: CalibrationProblem, fit: EnergyFit) -> tuple[np.ndarray, np.ndarray]:
    """(K,) range (m) and azimuth (rad) residuals, measured minus predicted, of every observation."""
    T = fit.T_radar_lidar
    p = problem.T_lidar_target[:, :3, 3] @ T[:3, :3].T + T[:3, 3]  # as `geometry`: slant range
    dr = problem.radar_range_m - np.linalg.norm(p, axis=1)
    return dr, np.angle(np.exp(1j * (problem.radar_azimuth_rad - np.arctan2(p[:, 1], p[:, 0]))))


def calibrate_energy(problem: CalibrationProblem, config: CalibConfig | None = None,
                     progress: Callable[[int, int], None] | None = None) -> CalibrationResult:
    """Calibrate with the `energy` configuration; returns a CalibrationResult (loss "energy").

    The solver runs with one BLAS thread: its least-squares steps are SVDs of small Jacobians,
    where OpenBLAS's threads cost more than they give. Measured (paper preset, every target at
    one height, seed 0): 2.1 s on one thread against 3.3 s on two; two such calibrations side by
    side, 2.1 s each against 11.7 s (and up to 165 s inside `make bench`'s two workers).
    """
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        return _calibrate_energy(problem, config, progress)


def _calibrate_energy(problem: CalibrationProblem, config: CalibConfig | None,
                      progress: Callable[[int, int], None] | None) -> CalibrationResult:
    """calibrate_energy's work (see there for extras).

    extras: "elevation_pattern" ({elevation_deg, gain_db, true_gain_db where known,
    observation_elevation_deg, observation_gain_db}), "energy" (noise levels, beam centre,
    guard figures, which fit was returned), "T_radar_lidar_rep" (the reprojection stage's result),
    "rejected_observations" ([{obs_id, scene, stop, target, robust_z, reason}] left out of the refit).
    """
    config = config or CalibConfig(loss=CONFIG_NAME)
    t0 = time.perf_counter()
    fit = fit_energy(problem, config)
    dr, daz = rep_residuals(problem, fit)
    # outliers (wrong associations, ghosts, moved targets): the robust fit found them, a refit
    # without them removes the pull the Cauchy tail still leaves (radcal.calib.outliers)
    from radcal.calib.outliers import reprojection_outliers

    rejection = reprojection_outliers(problem, dr, daz, fit.sigmas["range_m"], math.radians(fit.sigmas["azimuth_deg"]),
                                      config.energy.reject_outliers_std, config.energy.max_rejected_fraction)
    fit_problem = problem
    if len(rejection.rows):
        fit_problem = problem.subset(np.setdiff1d(np.arange(problem.num_observations), rejection.rows))
        fit = fit_energy(fit_problem, config)
        dr, daz = rep_residuals(problem, fit)  # every observation's, the rejected ones included
    T = fit.T_radar_lidar
    cov, std, weak_notes, disagree = honest_covariance(fit)
    too_few = fit_problem.num_observations < MIN_OBSERVATIONS
    est = np.concatenate([transform_to_xyz_rpy(T)[1], T[:3, 3]])
    from radcal.calib.uncertainty import weak_parameters

    poorly = [n for n in PARAMETER_NAMES if n in weak_parameters(std, config) or n in disagree]
    if not fit.used_energy:  # reprojection alone: its curvature overstates roll, pitch and z
        for name in ("roll", "pitch", "z"):
            weak_notes[name] = FALLBACK_NOTE
        poorly = [n for n in PARAMETER_NAMES if n in poorly or n in ("roll", "pitch", "z")]
    if too_few:
        poorly = PARAMETER_NAMES
    unc = Uncertainty(std=std, ci95_low=est - _Z95 * std, ci95_high=est + _Z95 * std, source="curvature",
                      covariance=cov, poorly_constrained=tuple(poorly))
    warnings = []
    if fit.reason is not None:
        warnings.append(f"energy: fell back to reprojection only: {fit.reason}")
    if rejection.warning:
        warnings.append(f"energy: {rejection.warning}")
    if rejection.observations:
        ids = ", ".join(str(o["obs_id"]) for o in rejection.observations[:20])
        ids += ", ..." if len(rejection.observations) > 20 else ""
        warnings.append(f"energy: rejected {len(rejection.observations)} outlier observations and refitted without "
                        f"them (obs_id {ids}; the report lists why)")
    from radcal.calib.checks import initial_guess_warning

    far = initial_guess_warning(problem.T_radar_lidar_initial, T)
    if far:
        warnings.append(far)
    if too_few:
        warnings.append(f"only {fit_problem.num_observations} observations (need {MIN_OBSERVATIONS}): too few to estimate "
                        "the noise and check the fit, so no parameter is constrained; collect more stops")
    warnings += [f"{n} is barely constrained by the data (curvature std {s:.3g} {'deg' if i < 3 else 'm'}"
                 f"{weak_notes.get(n, '')})"
                 for i, (n, s) in enumerate(zip(PARAMETER_NAMES, std)) if n in unc.poorly_constrained]
    info = dict(fit.info)
    info.update(used_energy=fit.used_energy, fallback_reason=fit.reason, noise=fit.sigmas, nfev=fit.nfev)
    if fit.theta is not None and fit.layout is not None:
        with torch.no_grad():
            info["beam_centre_deg"] = float(beam_centre_deg(torch.as_tensor(fit.theta), fit.layout))
            info["floor_db"] = float(fit.theta[fit.layout.slices()["floor"]][0])
    extras = {
        "elevation_pattern": elevation_pattern(fit, fit_problem, config.energy),
        "rejected_observations": rejection.observations,
        "energy": info,
        "T_radar_lidar_rep": fit.T_rep.tolist(),
        "uncertainties": {"curvature": unc},
        "config": config.model_dump(mode="json"),
    }
    if progress is not None:
        progress(1, 1)
    return CalibrationResult(
        loss=CONFIG_NAME,
        T_radar_lidar=T,
        T_radar_lidar_initial=np.asarray(problem.T_radar_lidar_initial, dtype=np.float64),
        final_losses={"rep_range_rms_m": float(np.sqrt(np.mean(dr**2))),
                      "rep_azimuth_rms_deg": float(np.degrees(np.sqrt(np.mean(daz**2)))),
                      "energy_std_db": float(fit.sigmas.get("energy_db", float("nan")))},
        loss_curves={},
        residual_range_m=dr,
        residual_azimuth_rad=daz,
        obs_id=problem.obs_id.copy(),
        iterations=int(fit.nfev),
        converged=True,
        elapsed_s=time.perf_counter() - t0,
        uncertainty=unc,
        warnings=tuple(warnings),
        extras=extras,
    )
