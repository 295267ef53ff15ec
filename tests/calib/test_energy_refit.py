"""The energy refit of a subset (the jackknife's replicates, the Monte Carlo's runs) gives
calibrate's estimate, from the same solves (radcal.calib.energy.refit)."""

from __future__ import annotations

import numpy as np
import pytest
from energy_factory import make_energy_problem

import radcal.calib.energy.fit as energy_fit
from radcal.calib import calibrate, solvers
from radcal.calib.energy.refit import refit_energy
from radcal.calib.robust_covariance import jackknife_folds, replicate_estimates
from radcal.config import CalibConfig
from radcal.geometry import transform_to_xyz_rpy

# the refit is calibrate's fit to the same tolerances: equal up to rounding. Looser stopping rules
# were measured to move replicates (refit.py): a 100-evaluation cap moved one here by 0.26 deg,
# a 1e-8 tolerance by 1e-4 deg (and a `half_stops` replicate across the guard); this fails on both
ANGLE_TOL_DEG, TRANSLATION_TOL_M = 1e-7, 1e-9


def _params(T: np.ndarray) -> np.ndarray:
    xyz, rpy = transform_to_xyz_rpy(T)
    return np.concatenate([rpy, xyz])


def _assert_close(a: np.ndarray, b: np.ndarray) -> None:
    d = np.abs(np.asarray(a) - np.asarray(b))
    assert d[..., :3].max() <= ANGLE_TOL_DEG and d[..., 3:].max() <= TRANSLATION_TOL_M, d


@pytest.fixture(scope="module")
def problem():
    return make_energy_problem(0, "gaussian", scenes=3, stops=5)


def _counting_solves(monkeypatch) -> list[int]:
    nfev: list[int] = []
    solve = energy_fit.solve

    def counted(*args, **kwargs):
        theta, out = solve(*args, **kwargs)
        nfev.append(out["nfev"])
        return theta, out

    monkeypatch.setattr(energy_fit, "solve", counted)
    return nfev


def test_a_refit_gives_calibrates_estimate_from_the_same_solves(problem, monkeypatch):
    sub = problem.subset(np.flatnonzero(jackknife_folds(problem, 8, 0) != 1))
    config = CalibConfig(loss="energy")
    nfev = _counting_solves(monkeypatch)
    cold = calibrate(sub, config)
    cold_nfev, nfev[:] = list(nfev), []
    fast = refit_energy(sub, config)
    assert cold.extras["energy"]["used_energy"]  # the energy fit itself, not a fallback, is compared
    _assert_close(_params(fast), cold.parameters)
    assert nfev == cold_nfev  # solve for solve: no stopping rule of its own


@pytest.mark.slow
def test_the_jackknife_through_the_refit_equals_it_through_calibrate(problem, monkeypatch):
    config = CalibConfig(loss="energy")
    folds = jackknife_folds(problem, 8, config.seed)
    fast = replicate_estimates(problem, config, folds)
    monkeypatch.delitem(solvers.REFITS, "energy")  # the path before the refit: calibrate() per replicate
    cold = replicate_estimates(problem, config, folds)
    assert fast.shape == cold.shape == (8, 6)
    _assert_close(fast, cold)
    assert np.abs(cold - cold.mean(0))[:, :3].max() > 0.01  # the replicates do move (deg): a real check
