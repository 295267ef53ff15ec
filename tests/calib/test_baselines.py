"""Baselines on a simulated problem with known truth."""

from __future__ import annotations

import numpy as np
from problem_factory import make_problem

from radcal.calib.baselines import peak_energy, persic_two_step, planar_fit
from radcal.config import CalibConfig
from radcal.geometry import transform_to_xyz_rpy


def _errors(result, problem):
    xyz, rpy = transform_to_xyz_rpy(problem.T_radar_lidar_true)
    return result.parameters - np.concatenate([rpy, xyz])


def test_planar_fit_gets_x_y_yaw_and_leaves_roll_pitch_z_at_the_guess():
    p = make_problem(2)
    r = planar_fit(p)
    err = _errors(r, p)
    assert np.abs(err[3:5]).max() < 0.01 and abs(err[2]) < 0.05
    xyz0, rpy0 = transform_to_xyz_rpy(p.T_radar_lidar_initial)
    np.testing.assert_allclose(r.parameters[[0, 1, 5]], [rpy0[0], rpy0[1], xyz0[2]], atol=1e-9)


def test_persic_two_step_refines_roll_pitch_z_from_peak_energy():
    """On this generator the beam is exactly the baseline's Gaussian (plus a -28 dB floor), so the
    two-step method does well: roll and pitch within 0.2 degree, z within 2 cm (rep: 1 degree, 9 cm)."""
    p = make_problem(2)
    err = _errors(persic_two_step(p, CalibConfig(iterations=600)), p)
    assert np.abs(err[:2]).max() < 0.2 and abs(err[5]) < 0.02, err


def test_peak_energy_is_the_strongest_sample():
    p = make_problem(3, num_observations=4)
    peaks = peak_energy(p)
    for k in range(4):
        assert peaks[k] == p.sample_energy[p.sample_obs_index == k].max()
