"""Weak geometry on simulated data (issue 9): targets all at one height, all at one range, or few.
The default `energy` result must name the parameters the data do not constrain (from its
uncertainty) rather than print confident numbers.

Measured (paper preset seed 0, 3 scenes x 12 stops; |error| and reported 1-sigma):
- one height (every reflector 1.0 m up): pitch 3.09 deg off; before this check energy claimed
  0.11 deg; now 2.2 deg and flagged (energy and reprojection disagree by 4.6 rep std). z (5.0 cm
  off, claims 0.48 cm) and roll (0.43 deg off, claims 0.04) are NOT flagged: not met.
- one range (9-12 m): roll flagged (reprojection alone: 0.51 deg; energy's 0.05 deg rests on the beam alone).
- few (1 scene, 2 targets, 3 stops: 4 observations): every parameter flagged.
- normal scenes (same size): nothing flagged.
"""

from __future__ import annotations

import pytest

from radcal.calib import calibrate
from radcal.config import CalibConfig
from radcal.sim import simulate_problem

SMALL = {"scenes": 3, "stops": 12}
CASES = {
    "one_height": ({"target_height_m": [1.0, 1.0], **SMALL}, {"pitch"}),
    "one_range": ({"target_range_m": [9.0, 12.0], "target_spread_m": 2.0, **SMALL}, {"roll"}),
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
        assert any("does not constrain it" in w for w in result.warnings)


@pytest.mark.slow
def test_normal_geometry_of_the_same_size_flags_nothing():
    problem = simulate_problem(None, "paper", 0, scene=SMALL)
    result = calibrate(problem, CalibConfig())
    assert result.uncertainty.poorly_constrained == ()
