"""calib.energy.elevation_pattern_file: a known elevation pattern in place of the learnt one."""

from __future__ import annotations

import numpy as np
import pytest
from energy_factory import make_energy_problem

from radcal.calib import calibrate
from radcal.calib.energy import true_elevation_pattern
from radcal.config import CalibConfig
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


def test_the_true_pattern_given_recovers_z_within_tolerance_and_better_than_the_learnt_one(asymmetric_problem,
                                                                                           tmp_path):
    problem = asymmetric_problem
    truth = true_elevation_pattern(problem)
    path = write_elevation_pattern(tmp_path / "beam.csv", ElevationPattern(np.asarray(truth["elevation_deg"]),
                                                                           np.asarray(truth["gain_db"])))
    learnt = calibrate(problem, _config())
    given = calibrate(problem, _config(elevation_pattern_file=path))
    z_true = problem.T_radar_lidar_true[2, 3]
    z_learnt, z_given = abs(learnt.parameters[5] - z_true), abs(given.parameters[5] - z_true)
    assert z_given < Z_TOLERANCE_M, z_given
    assert z_given < 0.5 * z_learnt, (z_given, z_learnt)
    assert given.extras["energy"]["used_energy"]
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
