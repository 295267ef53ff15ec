"""Weak geometry on simulated data (issue 9): targets all at one height, all at one range, or few.
The default `energy` result must name the parameters the data do not constrain (from its
uncertainty) rather than print confident numbers.

Measured (paper preset seed 0, 3 scenes x 12 stops; |error| and reported 1-sigma):
- one height (every reflector 1.0 m up): energy was 3.09 deg off in pitch, 0.43 deg in roll and
  5.0 cm in z while claiming 0.11 deg, 0.04 deg and 0.48 cm. Energy and reprojection alone disagree
  on pitch by 4.6 rep std, so roll, pitch and z are now widened (0.83 deg, 2.2 deg, 7.4 cm) and
  flagged. (`rep` itself flags pitch and z there: 0.52 deg, 5.2 cm.)
- one range (9-12 m): `rep` flags roll and z (0.52 deg, 5.6 cm); `energy` constrains them and is
  honest about it (roll 0.047 deg off at 1-sigma 0.052, z 1.3 cm at 2.9 cm): nothing to flag, and
  the test asserts every error within 3 of its reported std instead.
- few (1 scene, 2 targets, 3 stops: 4 observations): every parameter flagged.
- normal scenes (same size): nothing flagged.
"""

from __future__ import annotations

import numpy as np
import pytest

from radcal.calib import calibrate
from radcal.config import CalibConfig
from radcal.evaluate import metrics
from radcal.sim import simulate_problem

SMALL = {"scenes": 3, "stops": 12}
CASES = {
    "one_height": ({"target_height_m": [1.0, 1.0], **SMALL}, {"roll", "pitch", "z"}),
    "few": ({"scenes": 1, "targets": 2, "stops": 3}, {"roll", "pitch", "yaw", "x", "y", "z"}),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", list(CASES))
def test_the_result_names_the_unconstrained_parameters(case):
    scene, expected = CASES[case]
    problem = simulate_problem(None, "paper", 0, scene=scene)
    result = calibrate(problem, CalibConfig())
    flagged = set(result.uncertainty.poorly_constrained)
    assert expected <= flagged, f"{case}: flagged {sorted(flagged)}"
    for name in expected:
        assert any(w.startswith(f"{name} is barely constrained by the data") for w in result.warnings)
    if case == "few":
        assert any(w.startswith("only 4 observations (need 10): too few") for w in result.warnings)
    else:
        assert any(w.startswith("pitch is barely constrained") and "disagree on it by" in w for w in result.warnings)


@pytest.mark.slow
def test_one_height_where_the_energy_falls_back_still_flags_roll_pitch_and_z():
    # seed 1: the guard finds the energy uninformative; reprojection alone was 27 cm off in z at a
    # curvature std of 4.5 cm, which the threshold alone did not flag
    problem = simulate_problem(None, "paper", 1, scene=CASES["one_height"][0])
    result = calibrate(problem, CalibConfig())
    if result.extras["energy"]["used_energy"]:
        pytest.fail("seed 1 was chosen because the energy falls back on it; pick another seed")
    assert {"roll", "pitch", "z"} <= set(result.uncertainty.poorly_constrained)
    assert any(w.startswith("energy: fell back to reprojection only: ") for w in result.warnings)


@pytest.mark.slow
def test_one_range_energy_std_covers_its_errors():
    problem = simulate_problem(None, "paper", 0, scene={"target_range_m": [9.0, 12.0], "target_spread_m": 2.0, **SMALL})
    result = calibrate(problem, CalibConfig())
    err = np.abs(metrics.parameter_errors(result.T_radar_lidar, problem.T_radar_lidar_true).per_axis)
    std = np.asarray(result.uncertainty.std) * np.array([1, 1, 1, 100, 100, 100])
    assert np.all(err <= 3.0 * std), f"errors {err.round(3)} against 1-sigma {std.round(3)}"


@pytest.mark.slow
def test_normal_geometry_of_the_same_size_flags_nothing():
    problem = simulate_problem(None, "paper", 0, scene=SMALL)
    result = calibrate(problem, CalibConfig())
    assert result.uncertainty.poorly_constrained == ()
