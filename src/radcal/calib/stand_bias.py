"""How far a reflector's stand could move rep's estimate: a per-problem systematic std from the data.

Why (BENCHMARKS.md "rep's systematic term from the stands"): a reflector a few degrees off a
narrow elevation beam is tens of dB down two-way, while the part of its mast at the radar's height
is inside the beam; the range peak near the lidar's prediction is then the mast's, at the target's
horizontal distance, shorter than the slant range to its centre by r (1 - cos elevation). Such a
bias is shared by every off-beam target and looks like a change of pitch (and, on some layouts,
roll), so neither the refits nor the curvature can see it. On the simulator, with the stands'
scatterers switched off, rep's pitch error fell from 1.7-2.6 deg to 0.8-1.1 deg and seed 1's roll
miss from 2.0 to 0.4 deg. Its size follows from the geometry alone: refit rep with every
observation above the radar's plane and outside the declared main lobe moved to where its mast,
vertical, crosses that plane (range and azimuth: the full bias, as if every such peak were the
mast's), and take how far the estimate moves. It is a width, not a correction: its sign is not the
error's (roll on seed 1's layout moves the other way), only its size follows the stands' effect.

    stand_bias_shift(problem, config, result) -> (6,) shift (deg, m) or None

The two fits (the ranges as read, and the stands') run in one batch from the problem's initial
guess with the same optimiser, as the estimate itself was made: the difference is what the stands
do to this estimator, its path included. The mast is taken as vertical (the lidar's z), not along
the radar's normal: the radar is tilted, and the stands' peaks, at the masts' crossings, hide that
tilt (a mast along the normal, range only, moved pitch a fifth as far as switching the stands off
did; BENCHMARKS.md compares the variants). What it cannot know: how many peaks really are the mast's (it
assumes all off-beam ones above the plane), a stand not under the reflector, a lidar not level.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from radcal.config import CalibConfig
from radcal.geometry import transform_to_parameters, wrap_parameter_angles
from radcal.types import CalibrationProblem, CalibrationResult

MIN_OFF_BEAM = 3  # fewer observations outside the main lobe: no stand bias worth refitting for


def stand_bias(problem: CalibrationProblem, T_radar_lidar: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """((K,) range, (K,) azimuth) the stand's return adds to each observation's under T_radar_lidar
    (m, rad): where the mast through the target centre, vertical, crosses the radar's plane, minus
    the centre's own range and azimuth; for the observations whose centre lies above the plane and
    outside the declared elevation main lobe (half the declared beamwidth), 0 for the others (a
    centre below the plane has its mast below it, out of the beam). The vertical is the lidar's z
    axis (the stands stand on the ground the lidar is levelled to)."""
    T = np.asarray(T_radar_lidar, dtype=float)
    c = problem.T_lidar_target[:, :3, 3] @ T[:3, :3].T + T[:3, 3]
    up = T[:3, 2] if T[2, 2] > 0 else -T[:3, 2]  # the lidar's z axis in the radar frame
    elevation_deg = np.degrees(np.arctan2(c[:, 2], np.linalg.norm(c[:, :2], axis=1)))
    mast = (elevation_deg > problem.elevation_beamwidth_deg / 2.0) & (abs(up[2]) > 0.5)
    m = c - (c[:, 2] / up[2])[:, None] * up  # the mast's point in the radar's plane
    d_range = np.linalg.norm(m, axis=1) - np.linalg.norm(c, axis=1)
    d_az = (np.arctan2(m[:, 1], m[:, 0]) - np.arctan2(c[:, 1], c[:, 0]) + np.pi) % (2 * np.pi) - np.pi
    return np.where(mast, d_range, 0.0), np.where(mast, d_az, 0.0)


def stand_bias_shift(problem: CalibrationProblem, config: CalibConfig, result: CalibrationResult) -> np.ndarray | None:
    """(6,) how far the estimate moves (roll, pitch, yaw in deg, x, y, z in m) when the ranges and
    azimuths outside the main lobe are the stands' (module doc), by the fit the result came from, from
    the same initial guess; None with fewer than MIN_OFF_BEAM such observations, or for a loss with
    samples or a solver of its own (only rep and rep+ray are refitted this way)."""
    from radcal.calib.losses import needs_samples
    from radcal.calib.optimize import optimise_batch
    from radcal.calib.solvers import SOLVERS

    if config.loss in SOLVERS or needs_samples(config.loss):  # the refit is of ranges and azimuths alone
        return None
    T = np.asarray(result.T_radar_lidar, dtype=float)
    d_range, d_az = stand_bias(problem, T)
    if int((d_range != 0).sum()) < MIN_OFF_BEAM:
        return None
    K = problem.num_observations
    both = problem.subset(np.r_[np.arange(K), np.arange(K)])  # the observations twice: as read, then the stands'
    both = dataclasses.replace(both, obs_id=np.arange(2 * K), radar_range_m=np.r_[problem.radar_range_m, problem.radar_range_m + d_range],
                               radar_azimuth_rad=np.r_[problem.radar_azimuth_rad, problem.radar_azimuth_rad + d_az],
                               sample_obs_index=None, sample_xyz_radar=None, sample_energy=None)
    masks = np.zeros((2, 2 * K), dtype=bool)
    masks[0, :K] = masks[1, K:] = True
    fit = optimise_batch(both, config, masks, [config.seed] * 2)
    return wrap_parameter_angles(transform_to_parameters(fit.T_radar_lidar[1]) - transform_to_parameters(fit.T_radar_lidar[0]))
