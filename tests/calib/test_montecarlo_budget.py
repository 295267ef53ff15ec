"""The energy Monte Carlo's runs stop at the solver budget its config gives (monte_carlo.max_evaluations,
.tol) and warm-start their outlier refit (monte_carlo.warm_refit), while the jackknife's refits and
calibrate keep calibrate's own (200 evaluations, 1e-10, cold)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from energy_factory import make_energy_problem

import radcal.calib.energy.fit as energy_fit
import radcal.calib.energy.result as energy_result
from radcal.calib import calibrate
from radcal.calib.energy.model import EnergyLayout, Weights
from radcal.calib.energy.peaks import PeakEnergies
from radcal.calib.energy.refit import refit_energy
from radcal.calib.energy.solver import SOLVE_MAX_NFEV, SOLVE_TOL
from radcal.calib.energy.warm import WarmStart, refit_peaks
from radcal.calib.energy.warm import start as warm_start
from radcal.calib.montecarlo import monte_carlo_sequential, run_budget
from radcal.calib.robust_covariance import jackknife_folds, replicate_estimates
from radcal.config import CalibConfig, MonteCarloConfig
from radcal.geometry import transform_to_xyz_rpy

# a warm-started outlier refit at the Monte Carlo's budget against the cold one at calibrate's, on
# this problem (28 observations, two outliers): measured 0.004 deg and 2.0 mm (z) apart, where the
# cold refit at the Monte Carlo's budget is 0.16 deg and 46 mm from it (it has not converged)
WARM_ANGLE_TOL_DEG, WARM_TRANSLATION_TOL_M = 0.01, 0.003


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


def _with_outliers(problem, rows=(3, 17), shift_m=0.6):
    """The problem with `rows`' radar ranges `shift_m` off: wrong associations the fit rejects."""
    rng = problem.radar_range_m.copy()
    rng[list(rows)] += shift_m
    return dataclasses.replace(problem, radar_range_m=rng)


def _recording_warm_starts(monkeypatch) -> list:
    """The warm start (None: cold) of every fit_energy call from here on."""
    calls: list = []
    fit = energy_result.fit_energy

    def recorded(*args, **kwargs):
        calls.append(kwargs.get("warm"))
        return fit(*args, **kwargs)

    monkeypatch.setattr(energy_result, "fit_energy", recorded)
    return calls


def test_a_warm_started_outlier_refit_lands_where_the_cold_one_does(problem, monkeypatch):
    """The Monte Carlo's outlier refit starts from the run's first fit and runs the last joint pass
    only; at the Monte Carlo's budget it lands within WARM_ANGLE_TOL_DEG / WARM_TRANSLATION_TOL_M of
    the cold refit (the whole staged fit again) at calibrate's budget, and leaves the outliers out."""
    bad = _with_outliers(problem)
    config = CalibConfig(loss="energy")
    budget = run_budget(MonteCarloConfig())
    assert budget["warm_refit"] is True  # the Monte Carlo's default
    starts = _recording_warm_starts(monkeypatch)
    cold = refit_energy(bad, config)  # calibrate's budget, cold: the jackknife's refit
    assert starts == [None, None]  # the first fit and the cold refit
    starts.clear()
    warm = refit_energy(bad, config, **budget)
    assert len(starts) == 2 and starts[0] is None and isinstance(starts[1], WarmStart)
    assert not {3, 17} & set(starts[1].rows.tolist())  # the refit left the outliers out
    d = np.abs(_params(warm) - _params(cold))
    assert d[:3].max() <= WARM_ANGLE_TOL_DEG and d[3:].max() <= WARM_TRANSLATION_TOL_M, d


def test_the_warm_start_matches_amplitudes_by_reflector_and_restricts_the_masks():
    layout = EnergyLayout(num_groups=3, num_knots=0, rcs_order=1, gaussian=True, knot_x0_deg=0.0, knot_h_deg=1.0)
    theta_old = np.arange(layout.size, dtype=float) + 1.0
    weights = Weights(0.02, 0.003, 1.5, ray=np.array([True, False, True, True]),
                      rep_keep=np.array([True, True, False, True]))
    peaks = PeakEnergies(np.array([40.0, 41.0, 42.0, 43.0]), np.full(4, -20.0), np.array([True, True, False, True]),
                         np.array([0, 1, 1, 2]), 3)
    warm = WarmStart(theta_old, layout, [("a", 0), ("a", 1), ("b", 0)], weights, np.array([0, 2, 3]), peaks)
    new_layout = dataclasses.replace(layout, num_groups=2)
    theta_rep = np.full(new_layout.size, -7.0)
    theta, w = warm_start(warm, new_layout, [("a", 0), ("b", 0)], theta_rep)
    old, new = layout.slices(), new_layout.slices()
    np.testing.assert_array_equal(theta[new["amplitude"]], theta_old[old["amplitude"]][[0, 2]])
    for name in ("extrinsic", "gauss", "floor", "rcs"):
        np.testing.assert_array_equal(theta[new[name]], theta_old[old[name]])
    np.testing.assert_array_equal(w.ray, [True, True, True])
    np.testing.assert_array_equal(w.rep_keep, [True, False, True])
    assert (w.sigma_range_m, w.sigma_azimuth_rad, w.sigma_energy_db) == (0.02, 0.003, 1.5)
    sub = refit_peaks(warm, [("a", 0), ("a", 1), ("b", 0)])  # observation 2 is of ("a", 1)
    assert sub is not None and sub.num_groups == 3
    np.testing.assert_array_equal(sub.peak_db, [40.0, 42.0, 43.0])
    np.testing.assert_array_equal(sub.valid, [True, False, True])
    np.testing.assert_array_equal(sub.group, [0, 1, 2])
    regrouped = refit_peaks(dataclasses.replace(warm, rows=np.array([0, 3])), [("a", 0), ("b", 0)])
    assert regrouped is not None and regrouped.num_groups == 2
    np.testing.assert_array_equal(regrouped.group, [0, 1])  # ("a", 1) gone: ("b", 0) is now group 1
