"""The jackknife over targets holds its 95 % intervals where the curvature does not: on problems
whose observations of one reflector share an error (its phase centre, its ground bounce), which the
curvature, assuming independent observations, does not know about (issue 18)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from problem_factory import make_problem

from radcal.calib import calibrate
from radcal.calib.robust_covariance import jackknife_folds, target_clusters, with_robust_uncertainty
from radcal.config import CalibConfig
from radcal.geometry import transform_to_xyz_rpy

PLANAR = (2, 3, 4)  # yaw, x, y: what reprojection constrains (roll, pitch, z follow the guess)


def shared_error_problem(seed: int):
    """make_problem with a range and azimuth error common to all observations of each reflector."""
    p = make_problem(seed, num_observations=105, with_samples=False)
    rng = np.random.default_rng(1000 + seed)
    c = target_clusters(p)
    dr = rng.normal(0.0, 0.04, c.max() + 1)[c]
    daz = rng.normal(0.0, np.radians(0.25), c.max() + 1)[c]
    return dataclasses.replace(p, radar_range_m=p.radar_range_m + dr, radar_azimuth_rad=p.radar_azimuth_rad + daz)


def _covered(result, problem) -> np.ndarray:
    xyz, rpy = transform_to_xyz_rpy(problem.T_radar_lidar_true)
    truth = np.concatenate([rpy, xyz])
    u = result.uncertainty
    return ((u.ci95_low <= truth) & (truth <= u.ci95_high))[list(PLANAR)]


def test_folds_keep_each_reflector_whole_and_are_seeded():
    p = make_problem(0, num_observations=105, with_samples=False)
    folds, clusters = jackknife_folds(p, 8, seed=3), target_clusters(p)
    assert len(np.unique(clusters)) == 15 and len(np.unique(folds)) == 8
    for c in np.unique(clusters):
        assert len(np.unique(folds[clusters == c])) == 1
    np.testing.assert_array_equal(folds, jackknife_folds(p, 8, seed=3))


@pytest.fixture(scope="module")
def coverage() -> dict[str, float]:
    config = CalibConfig(loss="rep")  # the default iterations: a run stopped early is biased towards the guess
    curvature, jackknife = [], []
    for seed in range(6):
        problem = shared_error_problem(seed)
        result = calibrate(problem, config)
        curvature.append(_covered(result, problem))
        robust = with_robust_uncertainty(problem, config, result)
        assert robust.uncertainty.source == "jackknife"
        assert robust.extras["uncertainties"]["curvature"].source == "curvature"
        jackknife.append(_covered(robust, problem))
    return {"curvature": float(np.mean(curvature)), "jackknife": float(np.mean(jackknife))}


@pytest.mark.slow
def test_jackknife_intervals_hold_the_truth_when_observations_share_errors(coverage):
    # 18 intervals (yaw, x, y of 6 seeded problems). Measured: jackknife 1.00, curvature 0.83: the
    # code before issue 18 stated the curvature, and fails this band
    assert coverage["jackknife"] >= 16 / 18, coverage
    assert coverage["curvature"] < coverage["jackknife"], coverage  # the problem is hard for the curvature


def test_the_jackknife_never_clears_a_flag_the_fit_raised():
    """An energy fit that fell back flags roll, pitch and z whatever the spread says; the jackknife
    replacing its uncertainty may add flags but must keep those (and their warnings)."""
    problem = make_problem(seed=3, with_samples=False)
    config = CalibConfig(loss="rep", iterations=300)
    result = calibrate(problem, config)
    assert result.uncertainty is not None
    flagged = dataclasses.replace(result.uncertainty, poorly_constrained=("z",))
    note = "z is barely constrained by the data (curvature std 0.05 m; reprojection alone)"
    result = dataclasses.replace(result, uncertainty=flagged, warnings=(note,))
    out = with_robust_uncertainty(problem, config, result)
    assert out.uncertainty.source == "jackknife"
    assert "z" in out.uncertainty.poorly_constrained
    assert note in out.warnings


def test_energy_states_the_robust_jackknife_and_widens_a_flagged_parameter(monkeypatch):
    """energy (issue 18): one refit that jumps (a fallback, a dropped outlier) must not set x's spread:
    the jackknife over the other refits does, against a naive computation; and a parameter the fit flagged
    (flat targets: pitch biased 2-3 deg while the refits agree) gets an interval at least the fit's
    curvature's, so it holds a truth 2.5 deg off. The code before stated the plain jackknife: x's
    interval set by the one jump, pitch's 0.03 deg wide."""
    from radcal.calib import robust_covariance

    problem = make_problem(seed=3, with_samples=False)
    result = calibrate(problem, CalibConfig(loss="rep", iterations=300))
    assert result.uncertainty is not None
    est = np.asarray(result.parameters, dtype=float)
    curv_half = np.array([0.1, 3.0, 0.1, 0.01, 0.01, 0.02])  # pitch: the curvature made honest says 3 deg
    curvature = dataclasses.replace(result.uncertainty, std=curv_half / 1.96, ci95_low=est - curv_half,
                                    ci95_high=est + curv_half, poorly_constrained=("pitch",))
    result = dataclasses.replace(result, loss="energy", uncertainty=curvature, warnings=())
    rng = np.random.default_rng(1)
    d = rng.normal(0.0, [0.01, 0.01, 0.01, 1e-4, 1e-4, 1e-4], size=(8, 6))
    d[:, 0] = np.linspace(-0.02, 0.02, 8)  # roll: spread evenly, no replicate out
    d[7, 3] = 0.02  # one refit moves x by 2 cm
    monkeypatch.setattr(robust_covariance, "jackknife_deviations", lambda *a, **k: d)
    out = with_robust_uncertainty(problem, CalibConfig(loss="energy"), result).uncertainty
    half = (np.asarray(out.ci95_high) - np.asarray(out.ci95_low)) / 2.0
    kept = d[:7, 3]  # naive: the jump is ~200 robust std out; the jackknife over the other 7
    naive = np.sqrt(7 / 7 * ((kept - kept.mean()) ** 2).sum())
    s = robust_covariance.SYSTEMATIC_STD["energy"][3]  # energy's systematic x term, in quadrature
    assert out.std[3] == pytest.approx(np.hypot(naive, s), rel=1e-9)
    plain_half = 2.3646 * np.sqrt(7 / 8 * ((d[:, 3] - d[:, 3].mean()) ** 2).sum())
    assert half[3] < plain_half / 3  # the jump does not set it
    assert half[3] == pytest.approx(np.hypot(2.4469 * naive, 1.96 * s), rel=1e-3)  # Student's t at 6 dof
    assert out.std[0] == pytest.approx(np.sqrt(7 / 8 * ((d[:, 0] - d[:, 0].mean()) ** 2).sum()))  # none out: plain
    assert "pitch" in out.poorly_constrained and half[1] >= 3.0 - 1e-9  # the truth 2.5 deg off is inside
    assert not {"x", "yaw"} & set(out.poorly_constrained)
