"""The energy Monte Carlo's runs stop at the solver budget its config gives (monte_carlo.max_evaluations,
.tol), while the jackknife's refits and calibrate keep calibrate's own (200 evaluations, 1e-10)."""

from __future__ import annotations

import numpy as np
import pytest
from energy_factory import make_energy_problem

import radcal.calib.energy.fit as energy_fit
from radcal.calib import calibrate
from radcal.calib.energy.solver import SOLVE_MAX_NFEV, SOLVE_TOL
from radcal.calib.montecarlo import monte_carlo_sequential
from radcal.calib.robust_covariance import jackknife_folds, replicate_estimates
from radcal.config import CalibConfig, MonteCarloConfig
from radcal.geometry import transform_to_xyz_rpy


@pytest.fixture(scope="module")
def problem():
    return make_energy_problem(0, "gaussian", scenes=3, stops=5)


def _recording_solves(monkeypatch) -> list[tuple[int, float, int]]:
    """Every solve's (max_nfev, tol, nfev) from here on."""
    calls: list[tuple[int, float, int]] = []
    solve = energy_fit.solve

    def recorded(*args, **kwargs):
        theta, out = solve(*args, **kwargs)
        calls.append((kwargs["max_nfev"], kwargs["tol"], out["nfev"]))
        return theta, out

    monkeypatch.setattr(energy_fit, "solve", recorded)
    return calls


def _params(T: np.ndarray) -> np.ndarray:
    xyz, rpy = transform_to_xyz_rpy(T)
    return np.concatenate([rpy, xyz])


def test_the_monte_carlo_runs_stop_at_the_budget_its_config_gives(problem, monkeypatch):
    calls = _recording_solves(monkeypatch)
    mc = MonteCarloConfig(runs=2, fraction=0.6, seed=1, max_evaluations=9, tol=1e-6)
    runs = monte_carlo_sequential(problem, CalibConfig(loss="energy"), mc, refit=True)
    assert runs.parameters.shape == (2, 6) and np.isfinite(runs.parameters).all()
    solves = [c for c in calls if c[0] != 1]  # the curvature's single evaluations aside
    assert solves and all(c[:2] == (9, 1e-6) for c in solves)
    assert all(n <= 9 for _, _, n in solves) and any(n == 9 for _, _, n in solves)  # the cap did bind
    # by default the runs stop sooner than calibrate's solves (BENCHMARKS.md: the figure measured the same)
    assert MonteCarloConfig().max_evaluations < SOLVE_MAX_NFEV


def test_after_a_cheap_monte_carlo_the_jackknife_refits_keep_calibrates_budget_and_estimate(problem, monkeypatch):
    config = CalibConfig(loss="energy")
    calls = _recording_solves(monkeypatch)
    monte_carlo_sequential(problem, config, MonteCarloConfig(runs=1, fraction=0.6, max_evaluations=5, tol=1e-4),
                           refit=True)
    calls.clear()
    folds = jackknife_folds(problem, 8, config.seed)
    # two of the jackknife's replicates through its own path: without fold 1 (compared), and fold 1 alone
    replicate = replicate_estimates(problem, config, (folds != 1).astype(np.int64))[0]
    assert calls and all(c[:2] in ((SOLVE_MAX_NFEV, SOLVE_TOL), (1, SOLVE_TOL)) for c in calls)
    full = calibrate(problem.subset(np.flatnonzero(folds != 1)), config)
    assert full.extras["energy"]["used_energy"]
    np.testing.assert_array_equal(replicate, full.parameters)  # identical numbers, not merely close
