"""calib.energy.elevation_pattern_file: a known elevation pattern in place of the learnt one."""

from __future__ import annotations

import numpy as np
import pytest
from energy_factory import make_energy_problem

from radcal.calib import calibrate, calibrate_with_uncertainty, monte_carlo
from radcal.calib.energy import true_elevation_pattern
from radcal.config import CalibConfig, MonteCarloConfig
from radcal.errors import ConfigError
from radcal.io.elevation_pattern import ElevationPattern, write_elevation_pattern

Z_TOLERANCE_M = 0.005  # issue 17's z aim


def _config(**energy) -> CalibConfig:
    config = CalibConfig(loss="energy")
    config.energy = config.energy.model_copy(update=energy)
    return config


@pytest.fixture(scope="module")
def asymmetric_problem():
    return make_energy_problem(2, "asymmetric")  # seeded: the learnt pattern costs this one 2.7 cm of z


@pytest.fixture(scope="module")
def learnt_result(asymmetric_problem):
    return calibrate(asymmetric_problem, _config())


def _truth(problem) -> ElevationPattern:
    truth = true_elevation_pattern(problem)
    return ElevationPattern(np.asarray(truth["elevation_deg"]), np.asarray(truth["gain_db"]))


def test_the_true_pattern_given_recovers_z_within_tolerance_and_better_than_the_learnt_one(asymmetric_problem,
                                                                                           learnt_result, tmp_path):
    problem, learnt = asymmetric_problem, learnt_result
    truth = true_elevation_pattern(problem)
    path = write_elevation_pattern(tmp_path / "beam.csv", _truth(problem))
    given = calibrate(problem, _config(elevation_pattern_file=path))
    z_true = problem.T_radar_lidar_true[2, 3]
    z_learnt, z_given = abs(learnt.parameters[5] - z_true), abs(given.parameters[5] - z_true)
    assert z_given < Z_TOLERANCE_M, z_given
    assert z_given < 0.5 * z_learnt, (z_given, z_learnt)
    assert given.extras["energy"]["used_energy"] and not given.extras["energy"]["pattern_check"]["refused"]
    assert given.extras["energy"]["elevation_pattern"] == f"given: {path}, held fixed"
    assert given.extras["elevation_pattern"]["source"] == f"given: {path}, held fixed"
    assert learnt.extras["elevation_pattern"]["source"] == "learnt from this problem"
    # held fixed: the result's pattern is the file's, to the spline's fit in the main lobe
    pat = given.extras["elevation_pattern"]
    el, g = np.asarray(pat["elevation_deg"]), np.asarray(pat["gain_db"])
    main = np.interp(el, truth["elevation_deg"], truth["gain_db"]) > -6.0
    np.testing.assert_allclose(g[main], np.interp(el[main], truth["elevation_deg"], truth["gain_db"]), atol=0.6)


def test_a_bad_pattern_file_is_the_users_error_before_any_fit(asymmetric_problem, tmp_path):
    path = tmp_path / "beam.csv"
    path.write_text("elevation_deg,gain\n0,0\n")
    with pytest.raises(ConfigError) as exc:
        calibrate(asymmetric_problem, _config(elevation_pattern_file=path))
    assert str(exc.value) == (f"{path}: elevation pattern header is 'elevation_deg,gain', expected "
                              "'elevation_deg,two_way_gain_db' or 'elevation_deg,one_way_gain_db'")


def test_a_pattern_far_narrower_than_the_true_one_is_refused_and_the_learnt_fit_returned(asymmetric_problem,
                                                                                          learnt_result, tmp_path):
    truth = _truth(asymmetric_problem)
    peak = truth.elevation_deg[np.argmax(truth.gain_db)]
    narrow = ElevationPattern(peak + 0.6 * (truth.elevation_deg - peak), truth.gain_db)  # 40 % too narrow
    path = write_elevation_pattern(tmp_path / "narrow.csv", narrow)
    result = calibrate(asymmetric_problem, _config(elevation_pattern_file=path))
    np.testing.assert_allclose(result.parameters, learnt_result.parameters, atol=1e-9)
    check = result.extras["energy"]["pattern_check"]
    assert check["refused"] and check["in_learnt_std"] > 3.0
    assert result.warnings[0].startswith(f"energy: the given elevation pattern {path} does not fit this problem's "
                                         f"peaks: with it {check['parameter']} differs from the fit with the pattern learnt by ")
    assert result.extras["energy"]["elevation_pattern"].startswith("learnt from this problem (the given elevation pattern")


def test_with_a_learnt_correction_the_pattern_moves_from_the_file_but_z_still_holds(asymmetric_problem, tmp_path):
    path = write_elevation_pattern(tmp_path / "beam.csv", _truth(asymmetric_problem))
    result = calibrate(asymmetric_problem, _config(elevation_pattern_file=path, elevation_pattern_correction_db=0.5))
    assert abs(result.parameters[5] - asymmetric_problem.T_radar_lidar_true[2, 3]) < Z_TOLERANCE_M
    assert result.extras["energy"]["elevation_pattern"] == (f"given: {path}, with a learnt correction "
                                                            "(prior std 0.5 dB per knot)")
    fixed = calibrate(asymmetric_problem, _config(elevation_pattern_file=path))
    gain = np.asarray(result.extras["elevation_pattern"]["gain_db"])
    assert np.abs(gain - np.asarray(fixed.extras["elevation_pattern"]["gain_db"])).max() > 0.01  # it did learn


def test_the_monte_carlo_of_a_refused_pattern_refits_with_the_pattern_learnt(asymmetric_problem, tmp_path):
    truth = _truth(asymmetric_problem)
    peak = truth.elevation_deg[np.argmax(truth.gain_db)]
    narrow = ElevationPattern(peak + 0.6 * (truth.elevation_deg - peak), truth.gain_db)  # refused, as above
    path = write_elevation_pattern(tmp_path / "narrow.csv", narrow)
    mc = MonteCarloConfig(runs=2, max_evaluations=10)
    result = calibrate_with_uncertainty(asymmetric_problem, _config(elevation_pattern_file=path), mc, robust=False)
    assert result.extras["energy"]["pattern_check"]["refused"]
    learnt_runs = monte_carlo(asymmetric_problem, _config(), mc).parameters
    given_runs = monte_carlo(asymmetric_problem, _config(elevation_pattern_file=path), mc).parameters
    np.testing.assert_array_equal(result.monte_carlo, learnt_runs)
    assert np.abs(given_runs - learnt_runs).max() > 1e-6  # the runs would differ with the refused pattern
