"""rep's stand term (radcal.calib.stand_bias): the stand's range and azimuth from the geometry, and a
stated interval that holds the truth on a problem whose off-beam peaks are the stands' (issue 18)."""

from __future__ import annotations

import numpy as np
import pytest
from problem_factory import make_problem

from radcal.calib import calibrate
from radcal.calib.robust_covariance import (
    SYSTEMATIC_STD,
    at_least_curvature,
    jackknife_uncertainty,
    systematic_std,
    with_robust_uncertainty,
    with_systematic,
)
from radcal.calib.stand_bias import stand_bias, stand_bias_shift
from radcal.config import CalibConfig
from radcal.geometry import make_transform, transform_to_xyz_rpy
from radcal.types import CalibrationProblem

ROLL, PITCH = 0, 1


def _problem(centres_lidar: np.ndarray, beamwidth_deg: float = 1.8) -> CalibrationProblem:
    K = len(centres_lidar)
    T = np.repeat(np.eye(4)[None], K, axis=0)
    T[:, :3, 3] = centres_lidar
    return CalibrationProblem(obs_id=np.arange(K), scene=("s",) * K, stop=np.zeros(K, dtype=np.int64),
                              target=np.arange(K), T_lidar_target=T, radar_range_m=np.linalg.norm(centres_lidar, axis=1),
                              radar_azimuth_rad=np.zeros(K), T_radar_lidar_initial=np.eye(4),
                              elevation_beamwidth_deg=beamwidth_deg)


def test_the_stand_is_where_its_vertical_mast_crosses_the_radar_plane():
    centres = np.array([[10.0, 0.0, 0.5], [10.0, 0.0, -0.5], [10.0, 0.0, 0.1]])  # above, below, in the beam
    d_range, d_az = stand_bias(_problem(centres), np.eye(4))
    np.testing.assert_allclose(d_range, [10.0 - np.hypot(10.0, 0.5), 0.0, 0.0], atol=1e-12)  # horizontal minus slant
    np.testing.assert_allclose(d_az, 0.0, atol=1e-12)
    # the lidar (the vertical) rolled by 5 deg against the radar: the mast leans sideways in the radar frame
    phi = np.radians(5.0)
    R = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(phi), -np.sin(phi)], [0.0, np.sin(phi), np.cos(phi)]])
    T = make_transform(R, np.zeros(3))
    c = (R @ centres[0])[None]  # the same radar-frame centre through the rolled lidar
    d_range, d_az = stand_bias(_problem(c @ np.linalg.inv(R).T), T)
    m = c[0] - c[0, 2] / R[2, 2] * R[:, 2]
    assert m[2] == pytest.approx(0.0, abs=1e-12)
    assert d_range[0] == pytest.approx(np.linalg.norm(m) - np.linalg.norm(c[0]), abs=1e-12)
    assert d_az[0] == pytest.approx(np.arctan2(m[1], m[0]) - np.arctan2(c[0, 1], c[0, 0]), abs=1e-12)
    assert abs(d_az[0]) > 1e-3  # a sideways lean moves the azimuth too


def test_no_term_for_a_configuration_with_samples_or_its_own_solver():
    problem = make_problem(0, 30, with_samples=False)
    result = calibrate(problem, CalibConfig(loss="rep", iterations=50))
    for loss in ("energy", "mlp"):
        assert stand_bias_shift(problem, CalibConfig(loss=loss), result) is None
    np.testing.assert_array_equal(systematic_std("energy", np.ones(6)), SYSTEMATIC_STD["energy"])
    np.testing.assert_allclose(systematic_std("rep", [0.3, -0.4, 9.0, 9.0, 9.0, 9.0]),
                               np.hypot(SYSTEMATIC_STD["rep"], [0.3, 0.4, 0, 0, 0, 0]))


def test_rep_roll_interval_holds_the_truth_when_the_peaks_are_the_stands():
    """problem_factory seed 0, 40 % of the targets above the beam with the stand's peak: rep's roll is
    1.54 deg off; the jackknife widened to the curvature, plus the constant, said +-1.10 deg (the code
    before the stand term fails here); the stand term (roll 1.46, pitch 1.37 deg) makes it hold."""
    problem = make_problem(0, 105, with_samples=False, stand_fraction=0.4, stand_db=-30.0, range_noise_m=0.005,
                           sidelobe_floor_db=-45.0)
    config = CalibConfig(loss="rep")
    result = calibrate(problem, config)
    xyz, rpy = transform_to_xyz_rpy(problem.T_radar_lidar_true)
    truth = np.concatenate([rpy, xyz])
    error = np.asarray(result.parameters) - truth
    assert 1.2 < abs(error[ROLL]) < 2.0, error  # what this is about (measured -1.54 deg)
    jk = jackknife_uncertainty(problem, config, result)
    assert jk is not None
    before = with_systematic(at_least_curvature(jk, result.uncertainty), SYSTEMATIC_STD["rep"])
    assert not before.ci95_low[ROLL] <= truth[ROLL] <= before.ci95_high[ROLL]  # the confident miss
    stated = with_robust_uncertainty(problem, config, result)
    unc = stated.uncertainty
    shift = np.asarray(stated.extras["stand_bias_shift"])
    assert abs(shift[ROLL]) > 1.0 and abs(shift[PITCH]) > 1.0  # measured 1.46, -1.37
    assert unc.ci95_low[ROLL] <= truth[ROLL] <= unc.ci95_high[ROLL]
    assert unc.ci95_low[PITCH] <= truth[PITCH] <= unc.ci95_high[PITCH]
    assert unc.ci95_high[ROLL] - result.parameters[ROLL] < 4.0  # a bound, not a shrug
    half = lambda u: (np.asarray(u.ci95_high) - np.asarray(u.ci95_low)) / 2.0  # noqa: E731
    np.testing.assert_allclose(half(unc)[2:], half(before)[2:], rtol=1e-9)  # yaw, x, y, z: no stand term
