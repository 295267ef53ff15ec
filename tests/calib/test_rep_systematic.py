"""rep's stated pitch holds the truth though its refits agree on a biased pitch (issue 18).

On the simulator rep ends 1.5-3.5 deg below the true pitch on nearly every problem, and the
jackknife (refits from the same guess by the same Adam) and the curvature see none of it:
radcal.calib.robust_covariance.SYSTEMATIC_STD adds the error its data cannot explain."""

from __future__ import annotations

import numpy as np
import pytest

from radcal.calib import calibrate
from radcal.calib.robust_covariance import SYSTEMATIC_STD, jackknife_uncertainty, with_robust_uncertainty, with_systematic
from radcal.config import CalibConfig
from radcal.geometry import transform_to_xyz_rpy
from radcal.types import Uncertainty

PITCH = 1


def test_a_systematic_std_adds_in_quadrature_and_zero_changes_nothing():
    std = np.array([0.3, 0.4, 0.02, 0.002, 0.002, 0.03])
    unc = Uncertainty(std=std, ci95_low=-2.36 * std, ci95_high=2.36 * std, source="jackknife",
                      covariance=np.diag(std**2), poorly_constrained=())
    assert with_systematic(unc, (0.0,) * 6) is unc
    out = with_systematic(unc, (0.0, 1.5, 0.0, 0.0, 0.0, 0.0))
    np.testing.assert_allclose(out.std, [0.3, np.hypot(0.4, 1.5), 0.02, 0.002, 0.002, 0.03])
    np.testing.assert_allclose(out.ci95_high[PITCH], np.hypot(2.36 * 0.4, 1.959963984540054 * 1.5))
    np.testing.assert_allclose(out.ci95_low, -out.ci95_high)  # still about the estimate
    np.testing.assert_allclose(np.diag(out.covariance), out.std**2)


@pytest.mark.slow
def test_rep_pitch_interval_holds_the_truth_on_a_simulated_problem():
    """paper preset, 7 stops, seed 1 (98 observations; the benchmark's `paper` problem 1): rep's pitch
    is 1.67 deg off; the jackknife widened to the curvature said +-0.83 deg (the code before this
    fails here), the stated interval now holds the truth (the constant and the stand term, 1.44 deg
    here), and yaw, x, y (what reprojection fixes) keep their width."""
    from radcal.sim import simulate_problem

    problem = simulate_problem(None, "paper", 1, scene={"stops": 7})
    config = CalibConfig(loss="rep")
    result = calibrate(problem, config)
    xyz, rpy = transform_to_xyz_rpy(problem.T_radar_lidar_true)
    truth = np.concatenate([rpy, xyz])
    error = np.asarray(result.parameters) - truth
    assert 1.2 < -error[PITCH] < 2.2, error  # the bias this is about (measured 1.67 deg)
    stated = with_robust_uncertainty(problem, config, result).uncertainty
    assert stated.ci95_low[PITCH] <= truth[PITCH] <= stated.ci95_high[PITCH], (stated.ci95_low, stated.ci95_high)
    assert stated.ci95_high[PITCH] - result.parameters[PITCH] < 4.5  # a bound, not a shrug (4.09 deg with the stand term)
    assert "pitch" in stated.poorly_constrained  # and the verdict is told so
    jk, curvature = jackknife_uncertainty(problem, config, result), result.uncertainty
    assert jk is not None and curvature is not None
    half = lambda u: (np.asarray(u.ci95_high) - np.asarray(u.ci95_low)) / 2.0  # noqa: E731
    for i in (2, 4):  # yaw, y: no systematic term where the data explain the error, the width as before
        assert SYSTEMATIC_STD["rep"][i] == 0.0
        assert half(stated)[i] == pytest.approx(max(half(jk)[i], half(curvature)[i]), rel=1e-9)
        assert stated.ci95_low[i] <= truth[i] <= stated.ci95_high[i]
