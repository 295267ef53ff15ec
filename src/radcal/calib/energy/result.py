"""calibrate_energy: the fit, its outlier refit, the honest covariance and the CalibrationResult."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from radcal.calib.energy.fit import EnergyFit, fit_energy
from radcal.calib.energy.given_pattern import disagreement, pattern_source, widen_to_difference, without_given_pattern
from radcal.calib.energy.pattern import elevation_pattern
from radcal.calib.energy.peaks import group_keys
from radcal.calib.energy.solver import SOLVE_MAX_NFEV, SOLVE_TOL
from radcal.calib.energy.torch_model import beam_centre_deg
from radcal.config import CalibConfig
from radcal.geometry import transform_to_xyz_rpy
from radcal.types import (
    PARAMETER_NAMES,
    CalibrationProblem,
    CalibrationResult,
    Uncertainty,
)

if TYPE_CHECKING:
    from radcal.calib.outliers import Rejection

    FitOutcome = tuple[EnergyFit, CalibrationProblem, Rejection, np.ndarray, np.ndarray]

CONFIG_NAME = "energy"
_Z95 = 1.959963984540054


# a fallback flags roll, pitch and z whatever their curvature std (reprojection overstates them: docs/method.md)
FALLBACK_NOTE = "; reprojection alone, whose curvature overstates roll, pitch and z"

DISAGREE_STD = 3.5  # energy and reprojection disagree beyond this many of reprojection's std (docs/method.md)
# too few residual degrees of freedom below this to estimate the noise from the residuals (docs/method.md)
MIN_OBSERVATIONS = 10


def honest_covariance(fit: EnergyFit) -> tuple[np.ndarray, np.ndarray, dict[str, str], tuple[str, ...]]:
    """The energy fit's covariance, with roll, pitch or z flagged where the energy fit and
    reprojection alone disagree on it by more than DISAGREE_STD of reprojection's std, and then all
    three widened to at least reprojection's std and the difference (the fit is coupled: wrong in
    one, suspect in all; docs/method.md has the measurements). With two starts (starts.py) the
    difference is the larger of either end's, so the returned point is flagged where either end is.
    Returns (cov, std, {parameter: why it was widened}, parameters to flag whatever their std)."""
    factor = fit.inflation * fit.start_spread  # lack of fit (guard.py), the two starts' spread (starts.py)
    cov = np.array(fit.covariance, dtype=float) * np.outer(factor, factor)
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    notes: dict[str, str] = {}
    if not fit.used_energy:
        return cov, std, notes, ()
    std_rep = np.sqrt(np.clip(np.diag(fit.covariance_rep), 0.0, None))
    xyz_e, rpy_e = transform_to_xyz_rpy(fit.T_radar_lidar)
    xyz_r, rpy_r = transform_to_xyz_rpy(fit.T_rep)
    diff = np.abs(np.concatenate([rpy_e - rpy_r, xyz_e - xyz_r]))
    start = fit.info.get("start") or {}
    for end in ("kept_params", "other_params"):  # two starts: as wide as either end would have been
        if end in start:
            diff = np.maximum(diff, np.abs(np.asarray(start[end]) - np.concatenate([rpy_r, xyz_r])))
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
    dr = problem.radar_range_m - np.linalg.norm(p, axis=1) - (fit.range_offset_m or 0.0)
    return dr, np.angle(np.exp(1j * (problem.radar_azimuth_rad - np.arctan2(p[:, 1], p[:, 0]))))


def calibrate_energy(problem: CalibrationProblem, config: CalibConfig | None = None,
                     progress: Callable[[int, int], None] | None = None) -> CalibrationResult:
    """Calibrate with the `energy` configuration; returns a CalibrationResult (loss "energy").

    One BLAS thread: the solver's SVDs of small Jacobians run slower on more (docs/method.md)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        return _calibrate_energy(problem, config, progress)


def _fit_without_outliers(problem: CalibrationProblem, config: CalibConfig, tol: float = SOLVE_TOL,
                          max_nfev: int = SOLVE_MAX_NFEV, *, warm: bool = False, lack_of_fit: bool = True
                          ) -> tuple[EnergyFit, CalibrationProblem, Rejection, np.ndarray, np.ndarray]:
    """The fit, refitted without the reprojection outliers it found (wrong associations, ghosts,
    moved targets: the Cauchy tail still pulls); returns (fit, the problem fitted, the rejection,
    every observation's range and azimuth residuals). tol, max_nfev: both fits' solver budget.
    warm: the refit starts from the first fit's state (radcal.calib.energy.warm: the Monte Carlo's
    runs); lack_of_fit: fit_energy's."""
    from radcal.calib.energy.warm import WarmStart
    from radcal.calib.outliers import reprojection_outliers

    fit = fit_energy(problem, config, tol, max_nfev, lack_of_fit=lack_of_fit)
    dr, daz = rep_residuals(problem, fit)
    rejection = reprojection_outliers(problem, dr, daz, fit.sigmas["range_m"], math.radians(fit.sigmas["azimuth_deg"]),
                                      config.energy.reject_outliers_std, config.energy.max_rejected_fraction)
    fit_problem = problem
    if len(rejection.rows):
        kept = np.setdiff1d(np.arange(problem.num_observations), rejection.rows)
        fit_problem = problem.subset(kept)
        start = None
        if warm and fit.theta is not None and fit.layout is not None and fit.weights is not None:
            start = WarmStart(fit.theta, fit.layout, group_keys(problem), fit.weights, kept, fit.peaks, fit.other_start)
        fit = fit_energy(fit_problem, config, tol, max_nfev, warm=start, lack_of_fit=lack_of_fit)
        dr, daz = rep_residuals(problem, fit)  # every observation's, the rejected ones included
    return fit, fit_problem, rejection, dr, daz


def _fit_checked(problem: CalibrationProblem, config: CalibConfig) -> tuple[FitOutcome, CalibConfig, str | None]:
    """_fit_without_outliers; with a given elevation pattern, checked against the fit with the
    pattern learnt (radcal.calib.energy.given_pattern): a wrong pattern moves roll, pitch and z by
    a bias its std does not show. The given pattern is refused (the learnt fit returned) where its
    fit fell back and the learnt one did not, or where they differ by more than
    elevation_pattern_max_disagreement of the learnt std; else its roll, pitch and z std are kept
    at least half their difference. Returns the fit, the config it used and why a refusal."""
    out = _fit_without_outliers(problem, config)
    cfg = config.energy
    if cfg.elevation_pattern_file is None or cfg.elevation_pattern_max_disagreement <= 0:
        return out, config, None
    learnt_config = without_given_pattern(config)
    learnt = _fit_without_outliers(problem, learnt_config)
    if not learnt[0].used_energy:  # nothing to check against: the given pattern's fit as it is
        return out, config, None
    name, diff, ratio = disagreement(out[0].T_radar_lidar, learnt[0].T_radar_lidar, honest_covariance(learnt[0])[1])
    worst = PARAMETER_NAMES.index(name)
    check = {"parameter": name, "difference": float(diff[worst]), "in_learnt_std": round(float(ratio[worst]), 2),
             "max": cfg.elevation_pattern_max_disagreement, "refused": False}
    why = None
    if not out[0].used_energy:
        why = f"the energy fit with it fell back to reprojection ({out[0].reason}) where the fit with the pattern learnt did not"
    elif ratio[worst] > cfg.elevation_pattern_max_disagreement:
        unit = "m" if name in ("x", "y", "z") else "deg"
        why = (f"with it {name} differs from the fit with the pattern learnt by {diff[worst]:.3g} {unit}, "
               f"{ratio[worst]:.1f} times that fit's std (more than {cfg.elevation_pattern_max_disagreement:g})")
    if why is None:
        out[0].info["pattern_check"] = check
        out[0].inflation = widen_to_difference(out[0].inflation, honest_covariance(out[0])[1], diff)
        return out, config, None
    learnt[0].info["pattern_check"] = {**check, "refused": True}
    return learnt, learnt_config, (f"the given elevation pattern {cfg.elevation_pattern_file} does not fit this "
                                   f"problem's peaks: {why}; returned the fit with the pattern learnt")


def _uncertainty(fit: EnergyFit, config: CalibConfig, too_few: bool) -> tuple[Uncertainty, dict[str, str]]:
    """The curvature uncertainty made honest (honest_covariance), its poorly constrained parameters,
    and {parameter: the note its warning carries}."""
    from radcal.calib.uncertainty import weak_parameters

    T = fit.T_radar_lidar
    cov, std, weak_notes, disagree = honest_covariance(fit)
    est = np.concatenate([transform_to_xyz_rpy(T)[1], T[:3, 3]])
    poorly: list[str] | tuple[str, ...] = [n for n in PARAMETER_NAMES if n in weak_parameters(std, config) or n in disagree]
    if not fit.used_energy:  # reprojection alone: its curvature overstates roll, pitch and z
        for name in ("roll", "pitch", "z"):
            weak_notes[name] = FALLBACK_NOTE
        poorly = [n for n in PARAMETER_NAMES if n in poorly or n in ("roll", "pitch", "z")]
    if too_few:
        poorly = PARAMETER_NAMES
    unc = Uncertainty(std=std, ci95_low=est - _Z95 * std, ci95_high=est + _Z95 * std, source="curvature",
                      covariance=cov, poorly_constrained=tuple(poorly))
    return unc, weak_notes


def _warnings(problem: CalibrationProblem, fit: EnergyFit, rejection: Rejection, num_fitted: int, unc: Uncertainty,
              weak_notes: dict[str, str]) -> list[str]:
    from radcal.calib.checks import initial_guess_warning

    warnings = []
    if fit.reason is not None:
        warnings.append(f"energy: fell back to reprojection only: {fit.reason}")
    beam_note = fit.beam_constraint.get("note")
    if fit.beam_constraint.get("enabled") and beam_note:
        warnings.append(f"energy: beam constraint {beam_note}")
    if rejection.warning:
        warnings.append(f"energy: {rejection.warning}")
    if rejection.observations:
        ids = ", ".join(str(o["obs_id"]) for o in rejection.observations[:20])
        ids += ", ..." if len(rejection.observations) > 20 else ""
        warnings.append(f"energy: rejected {len(rejection.observations)} outlier observations and refitted without "
                        f"them (obs_id {ids}; the report lists why)")
    start = fit.info.get("start") or {}
    if fit.used_energy and start.get("disagree"):
        name, diff = start["apart_parameter"], start["apart_difference"]
        value = f"{diff * 1e3:.2g} mm" if name in ("x", "y", "z") else f"{diff:.2g} deg"
        warnings.append(f"energy: the fit's two starts ended in different local minima ({name} {value} apart, "
                        f"{start['apart_std']:.1f} times the larger of their std); the stated std covers both")
    far = initial_guess_warning(problem.T_radar_lidar_initial, fit.T_radar_lidar)
    if far:
        warnings.append(far)
    if num_fitted < MIN_OBSERVATIONS:
        warnings.append(f"only {num_fitted} observations (need {MIN_OBSERVATIONS}): too few to estimate "
                        "the noise and check the fit, so no parameter is constrained; collect more stops")
    warnings += [f"{n} is barely constrained by the data (curvature std {s:.3g} {'deg' if i < 3 else 'm'}"
                 f"{weak_notes.get(n, '')})"
                 for i, (n, s) in enumerate(zip(PARAMETER_NAMES, unc.std)) if n in unc.poorly_constrained]
    return warnings


def _energy_info(fit: EnergyFit) -> dict[str, Any]:
    """extras["energy"]: the guard's figures, which fit was returned, noise levels, beam centre, floor,
    which elevation pattern (learnt or given)."""
    info = dict(fit.info)
    info.update(used_energy=fit.used_energy, fallback_reason=fit.reason, noise=fit.sigmas, nfev=fit.nfev)
    if fit.theta is not None and fit.layout is not None:
        with torch.no_grad():
            info["beam_centre_deg"] = float(beam_centre_deg(torch.as_tensor(fit.theta), fit.layout))
            info["floor_db"] = float(fit.theta[fit.layout.slices()["floor"]][0])
    return info


def _outside_beam_info(problem: CalibrationProblem, fit: EnergyFit) -> dict[str, Any]:
    """extras["outside_beam"]: the observations left out of the range/azimuth terms because the
    learnt beam puts their target far below its peak (radcal.calib.energy.outside_beam), and why."""
    from radcal.calib.energy.outside_beam import excluded_observations

    ob = fit.outside_beam
    if ob is None:
        return {"applied": False, "note": "the energy fit was not returned" if not fit.used_energy else None,
                "observations": []}
    return {"applied": ob.keep is not None, "threshold_db": ob.threshold_db, "note": ob.note,
            "observations": excluded_observations(problem, ob)}


def _calibrate_energy(problem: CalibrationProblem, config: CalibConfig | None,
                      progress: Callable[[int, int], None] | None) -> CalibrationResult:
    """calibrate_energy's work.

    extras: "elevation_pattern" ({elevation_deg, gain_db, source (learnt or the given file), true_gain_db where known,
    observation_elevation_deg, observation_gain_db}), "energy" (noise levels, beam centre,
    guard figures, which fit was returned), "T_radar_lidar_rep" (the reprojection stage's result),
    "rejected_observations" ([{obs_id, scene, stop, target, robust_z, reason}] left out of the refit),
    "outside_beam" ({applied, threshold_db, note, observations: [{obs_id, ..., gain_db, reason}]}: left
    out of the range/azimuth and energy terms; calib.energy.rep_outside_beam_db).
    """
    config = config or CalibConfig(loss=CONFIG_NAME)
    t0 = time.perf_counter()
    (fit, fit_problem, rejection, dr, daz), used, refused = _fit_checked(problem, config)
    unc, weak_notes = _uncertainty(fit, used, fit_problem.num_observations < MIN_OBSERVATIONS)
    warnings = _warnings(problem, fit, rejection, fit_problem.num_observations, unc, weak_notes)
    source = pattern_source(used.energy) + (f" ({refused})" if refused else "")
    if refused:
        warnings.insert(0, f"energy: {refused}")
    pattern = elevation_pattern(fit, fit_problem, used.energy)
    if pattern is not None:
        pattern["source"] = source
    extras = {
        "elevation_pattern": pattern,
        "rejected_observations": rejection.observations,
        "outside_beam": _outside_beam_info(fit_problem, fit),
        "energy": {**_energy_info(fit), "elevation_pattern": source},
        "T_radar_lidar_rep": fit.T_rep.tolist(),
        "range_offset_m": fit.range_offset_m,
        "range_offset": fit.range_offset,
        "beam_constraint": fit.beam_constraint,
        "uncertainties": {"curvature": unc},
        "config": config.model_dump(mode="json"),
    }
    if progress is not None:
        progress(1, 1)
    return CalibrationResult(
        loss=CONFIG_NAME,
        T_radar_lidar=fit.T_radar_lidar,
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
