"""What with_robust_uncertainty states for energy (issue 18): the robust jackknife plus energy's
systematic x term, the same in result.json, and flag warnings that quote that stated std.

The refits are replaced by fixed deviations (monkeypatched jackknife_deviations), so each figure
can be checked against a hand computation; the full fit is rep's on a seeded synthetic problem,
relabelled energy (what is tested is the uncertainty's assembly, not energy's fit)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from problem_factory import make_problem

from radcal.calib import calibrate, robust_covariance
from radcal.calib.robust_covariance import SYSTEMATIC_STD, with_robust_uncertainty
from radcal.config import CalibConfig
from radcal.io.result import result_to_dict

ROLL, PITCH, X = 0, 1, 3
T975_7 = 2.3646242515927844  # Student's t, 7 dof (8 refits, none set aside)


@pytest.fixture(scope="module")
def fitted():
    problem = make_problem(seed=3, with_samples=False)
    result = calibrate(problem, CalibConfig(loss="rep", iterations=300))
    assert result.uncertainty is not None
    return problem, result


def _stated(fitted, monkeypatch, deviations: np.ndarray, loss: str = "energy"):
    problem, result = fitted
    est = np.asarray(result.parameters, dtype=float)
    half = np.array([0.05, 0.05, 0.05, 0.001, 0.001, 0.001])  # a narrow curvature: it sets nothing here
    curvature = dataclasses.replace(result.uncertainty, std=half / 1.96, ci95_low=est - half, ci95_high=est + half,
                                    poorly_constrained=())
    result = dataclasses.replace(result, loss=loss, uncertainty=curvature, warnings=())
    monkeypatch.setattr(robust_covariance, "jackknife_deviations", lambda *a, **k: deviations)
    return with_robust_uncertainty(problem, CalibConfig(loss=loss), result)


def _plain_std(d: np.ndarray) -> np.ndarray:
    return np.sqrt(7 / 8 * ((d - d.mean(0)) ** 2).sum(0))


def test_energy_states_its_systematic_x_term_and_result_json_says_the_same(fitted, monkeypatch):
    # refits spread evenly (no Hampel outlier on any axis), each axis in its own order
    rng = np.random.default_rng(2)
    d = np.stack([rng.permutation(np.linspace(-a, a, 8)) for a in (0.02, 0.02, 0.01, 5e-4, 5e-4, 5e-4)], axis=1)
    out = _stated(fitted, monkeypatch, d)
    u = out.uncertainty
    s = SYSTEMATIC_STD["energy"]
    assert s[X] == pytest.approx(0.002) and [v for i, v in enumerate(s) if i != X] == [0.0] * 5
    jk = _plain_std(d)  # no refit set aside (normal draws): the robust jackknife is the plain one
    assert u.std[X] == pytest.approx(np.hypot(jk[X], 0.002), rel=1e-9)  # 5 mm refits' spread: 2 mm more
    half = (np.asarray(u.ci95_high) - np.asarray(u.ci95_low)) / 2.0
    assert half[X] == pytest.approx(np.hypot(T975_7 * jk[X], 1.959963984540054 * 0.002), rel=1e-9)
    for i in (ROLL, PITCH, 2, 4, 5):  # no term: the jackknife's width as it is
        assert u.std[i] == pytest.approx(jk[i], rel=1e-9) and half[i] == pytest.approx(T975_7 * jk[i], rel=1e-9)
    doc = json.loads(json.dumps(result_to_dict(out)))
    assert doc["uncertainty"]["std"]["x"] == pytest.approx(u.std[X], rel=1e-12)
    assert doc["uncertainty"]["ci95_high"]["x"] - doc["parameters"]["x"] == pytest.approx(half[X], rel=1e-9)
    assert "x" not in doc["uncertainty"]["poorly_constrained"]  # 2 mm is no weakness (threshold 5 cm)


def test_energy_flag_warning_quotes_the_stated_robust_std(fitted, monkeypatch):
    """One refit jumps 2 deg in roll: the plain jackknife's 0.74 deg raises the flag (over 0.5 deg),
    the robust jackknife without it states 0.03 deg. The warning quotes the stated std (the code
    before quoted only 0.74 deg, which neither the table nor result.json states) and the plain one
    as the reason for the flag."""
    d = np.random.default_rng(4).normal(0.0, [0.01, 0.01, 0.01, 1e-4, 1e-4, 1e-4], size=(8, 6))
    d[5, ROLL] = 2.0
    out = _stated(fitted, monkeypatch, d)
    plain, stated = _plain_std(d)[ROLL], out.uncertainty.std[ROLL]
    assert plain > 0.5 > 10 * stated  # the flag comes from the plain spread
    assert "roll" in out.uncertainty.poorly_constrained
    (warning,) = [w for w in out.warnings if w.startswith("roll ")]
    assert warning == (f"roll is barely constrained by the data (jackknife std {stated:.3g} deg; "
                       f"{plain:.3g} deg with the outlying refits)")
    doc = json.loads(json.dumps(result_to_dict(out)))
    assert f"{doc['uncertainty']['std']['roll']:.3g}" == f"{stated:.3g}"  # what the warning quotes first


def test_rep_flag_warning_quotes_its_stated_std_with_the_systematic_term(fitted, monkeypatch):
    d = np.random.default_rng(5).normal(0.0, [0.01, 0.6, 0.01, 1e-4, 1e-4, 1e-4], size=(8, 6))
    out = _stated(fitted, monkeypatch, d, loss="rep")
    stated = out.uncertainty.std[PITCH]
    shift = out.extras["stand_bias_shift"]  # rep's stand term (radcal.calib.stand_bias), in quadrature with the constant
    assert shift is not None
    systematic = np.hypot(SYSTEMATIC_STD["rep"][PITCH], shift[PITCH])
    assert stated == pytest.approx(np.hypot(_plain_std(d)[PITCH], systematic), rel=1e-9)
    (warning,) = [w for w in out.warnings if w.startswith("pitch ")]
    assert warning == f"pitch is barely constrained by the data (jackknife std {stated:.3g} deg, with rep systematic error)"


def test_jackknife_deviations_wrap_angles_across_the_seam(fitted, monkeypatch):
    """A replicate on the other side of +-180 deg differs by the short way round, in degrees; x, y, z
    are plain differences (radcal.geometry.wrap_parameter_angles, shared with stand_bias)."""
    problem, result = fitted
    est = np.asarray(result.parameters, dtype=float)
    rpy = np.array([179.75, est[1], -179.5])  # the full fit's roll and yaw next to the seam
    result = dataclasses.replace(result, T_radar_lidar=_transform(est[3:], rpy))
    replicate = np.array([-179.5, est[1] + 0.25, 179.5, est[3] + 0.01, est[4], est[5] - 0.02])

    def replicates(problem, config, folds):
        return np.tile(replicate, (int(folds.max()) + 1, 1))

    monkeypatch.setattr(robust_covariance, "replicate_estimates", replicates)
    d = robust_covariance.jackknife_deviations(problem, CalibConfig(loss="rep"), result)
    assert d is not None
    np.testing.assert_allclose(d[0], [0.75, 0.25, -1.0, 0.01, 0.0, -0.02], atol=1e-9)


def _transform(xyz: np.ndarray, rpy_deg: np.ndarray) -> np.ndarray:
    from radcal.geometry import transform_from_xyz_rpy

    return transform_from_xyz_rpy(xyz, rpy_deg)
