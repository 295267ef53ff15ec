"""The Cramer-Rao bound (radcal.calib.crb)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from energy_factory import make_energy_problem

from radcal.calib import energy as en
from radcal.calib.crb import cramer_rao_bound
from radcal.config import CalibConfig
from radcal.errors import ProblemError


@pytest.fixture(scope="module")
def problem_and_fit():
    p = make_energy_problem(0, "gaussian")
    return p, en.fit_energy(p, CalibConfig(loss="energy"))


KW = dict(sigma_range_m=0.015, sigma_azimuth_rad=math.radians(0.08))


def test_the_rep_bound_scales_with_the_noise_and_grows_with_lidar_nuisance(problem_and_fit):
    p, _ = problem_and_fit
    a = cramer_rao_bound(p, "rep", **KW)
    b = cramer_rao_bound(p, "rep", sigma_range_m=0.03, sigma_azimuth_rad=math.radians(0.16))
    np.testing.assert_allclose(b.std, 2 * a.std, rtol=1e-6)
    c = cramer_rao_bound(p, "rep", sigma_lidar_m=0.01, **KW)
    assert np.all(c.std > a.std)
    # roll, pitch and z are what reprojection cannot see well (docs/method.md, the energy configuration)
    assert a.std[0] > 0.2 and a.std[1] > 0.2 and a.std[5] > 0.03 and a.std[2] < 0.05


def test_fitted_sigmas_lose_the_lidar_share_they_hold(problem_and_fit):
    p, fit = problem_and_fit
    # the range is a unit-gradient function of the centre, so its lidar share is exactly sigma_lidar^2
    plain = cramer_rao_bound(p, "energy", fit=fit, sigma_lidar_m=0.01, sigma_energy_db=1.5, **KW)
    radar_only = cramer_rao_bound(p, "energy", fit=fit, sigma_lidar_m=0.01, sigma_energy_db=1.5,
                                  sigmas_include_lidar=True, **KW)
    assert radar_only.sigmas["range_m"] == pytest.approx(math.sqrt(0.015**2 - 0.01**2), rel=1e-6)
    assert radar_only.sigmas["azimuth_deg"] < 0.08 and radar_only.sigmas["energy_db"] < 1.5
    assert plain.sigmas["range_m"] == 0.015
    assert np.all(radar_only.std < plain.std)
    # floored: a fit sigma below the lidar share is not driven to zero
    floor = cramer_rao_bound(p, "rep", sigma_lidar_m=0.05, sigmas_include_lidar=True, **KW)
    assert floor.sigmas["range_m"] == pytest.approx(0.2 * 0.015)


def test_energy_adds_information_and_a_known_beam_adds_more(problem_and_fit):
    p, fit = problem_and_fit
    rep = cramer_rao_bound(p, "rep", **KW)
    learnt = cramer_rao_bound(p, "energy", fit=fit, sigma_energy_db=1.5, **KW)
    known = cramer_rao_bound(p, "energy", fit=fit, beam="known", sigma_energy_db=1.5, **KW)
    assert np.all(learnt.std <= rep.std * (1 + 1e-9))
    assert np.all(known.std <= learnt.std * (1 + 1e-6))
    assert learnt.std[0] < rep.std[0] / 5 and learnt.std[1] < rep.std[1] / 5
    assert learnt.num_energy > 30
    np.testing.assert_allclose(learnt.ratio(learnt.std), 1.0)


def test_the_energy_fit_is_within_a_few_bounds_of_the_truth(problem_and_fit):
    p, fit = problem_and_fit
    bound = cramer_rao_bound(p, "energy", fit=fit, sigma_energy_db=fit.sigmas["energy_db"],
                             sigma_range_m=fit.sigmas["range_m"], sigma_azimuth_rad=math.radians(fit.sigmas["azimuth_deg"]))
    from radcal.geometry import transform_to_xyz_rpy

    (xyz, rpy), (xyz0, rpy0) = transform_to_xyz_rpy(fit.T_radar_lidar), transform_to_xyz_rpy(p.T_radar_lidar_true)
    err = np.abs(np.concatenate([rpy - rpy0, xyz - xyz0]))
    assert np.all(err < 4 * bound.std), (err, bound.std)


def test_bad_requests_are_refused():
    p = make_energy_problem(0, "sinc", scenes=1)
    with pytest.raises(ValueError, match="unknown measurement model"):
        cramer_rao_bound(p, "mlp", **KW)
    import dataclasses

    with pytest.raises(ProblemError, match="no ground truth"):
        cramer_rao_bound(dataclasses.replace(p, T_radar_lidar_true=None), "rep", **KW)


def test_a_fit_with_the_range_offset_is_refused_with_the_reason():
    """The bound's model has no range offset: asked for one, it says so rather than bound another model."""
    problem = make_energy_problem(0)
    with pytest.raises(ProblemError, match=r"^the Cramer-Rao bound does not model a radar range offset \(calib.estimate_range_offset is set\)"):
        cramer_rao_bound(problem, "energy", sigma_range_m=0.02, sigma_azimuth_rad=0.002,
                         config=CalibConfig(estimate_range_offset=True))
