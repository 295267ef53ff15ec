"""The energy fit's two starts (radcal.calib.energy.starts): the objective it compares, the rule
that picks a start, how the two ends are combined and their spread stated, and the fit when the
staged start ends in a worse local minimum (what tripod seed 3 did end to end, BENCHMARKS.md
sessions 32 and 33)."""

from __future__ import annotations

import numpy as np
import pytest
from energy_factory import make_energy_problem

import radcal.calib.energy.fit as fit_module
from radcal.calib.energy.fit import fit_energy
from radcal.calib.energy.model import Weights
from radcal.calib.energy.solver import theta_of
from radcal.calib.energy.starts import better_of_two, combine_ends, robust_cost, spread_inflation
from radcal.config import CalibConfig, EnergyConfig
from radcal.geometry import make_transform


def test_robust_cost_is_the_sum_of_the_cauchy_huber_and_plain_squares_written_out():
    rng = np.random.default_rng(0)
    parts = {"rep": rng.normal(0, 3, 40), "energy": rng.normal(0, 2, 30), "prior": rng.normal(0, 1, 10)}
    c_rep, c_e = 1.5, 2.5
    naive = (np.sum(np.where(np.abs(parts["rep"]) <= c_rep, parts["rep"] ** 2, 2 * c_rep * np.abs(parts["rep"]) - c_rep**2))
             + np.sum(c_e**2 * np.log1p(parts["energy"] ** 2 / c_e**2)) + np.sum(parts["prior"] ** 2))  # fmt: skip
    got = robust_cost(parts, {"rep": ("huber", c_rep), "energy": ("cauchy", c_e)})
    assert got == pytest.approx(naive, rel=1e-12)
    assert robust_cost(parts, {"rep": ("linear", c_rep)}) == pytest.approx(sum(float(np.sum(v**2)) for v in parts.values()), rel=1e-12)


def _passes(z: float, sigma_energy_db: float) -> tuple[np.ndarray, Weights, int, None]:
    return np.array([z]), Weights(0.005, 3e-4, sigma_energy_db), 7, None


def test_the_free_start_is_kept_only_where_it_costs_less_under_both_fits_noise_levels():
    staged, free = _passes(1.0, 2.0), _passes(0.0, 3.0)
    # cost: |theta| scaled by the weights' energy std; free lower under both
    kept, info = better_of_two(staged, free, lambda th, w: float(abs(th[0]) + 1) / w.sigma_energy_db)
    assert kept[0][0] == 0.0 and info["kept"] == "free" and kept[2] == 14
    # lower under the free fit's own noise level only: the staged one stays
    kept, info = better_of_two(staged, free, lambda th, w: abs(th[0]) if w.sigma_energy_db == 3.0 else -abs(th[0]))
    assert kept[0][0] == 1.0 and info["kept"] == "staged"
    assert info["cost_staged"] == [-1.0, 1.0] and info["cost_free"] == [0.0, 0.0]


def test_spread_inflation_is_the_larger_variance_plus_the_weighted_spread_written_out():
    kept = np.array([0.02, 0.03, 0.01, 0.001, 0.002, 0.004])
    other = np.array([0.03, 0.02, 0.01, 0.002, 0.001, 0.003])
    d = np.array([0.0, 0.01, 0.0, 0.0, 0.0, 0.009])
    f = spread_inflation(kept, other, d, 0.25)
    naive = [np.sqrt(max(k * k, o * o) + 0.25 * x * x) / k for k, o, x in zip(kept, other, d)]
    assert f == pytest.approx(naive, rel=1e-12)
    assert np.all(kept * f >= np.maximum(kept, other))  # never more confident than either end


def _theta(z: float, pattern: float) -> np.ndarray:
    return np.concatenate([theta_of(make_transform(np.eye(3), np.array([0.1, 0.0, z]))), [pattern, 0.5]])


@pytest.mark.parametrize("choice", ["mean", "lower_cost"])
def test_combine_ends_returns_the_mean_or_the_kept_end_and_covers_the_spread(choice):
    cov_kept = np.diag([0.02, 0.02, 0.01, 0.001, 0.001, 0.003]) ** 2
    cov_other = np.diag([0.02, 0.02, 0.01, 0.001, 0.001, 0.004]) ** 2
    cfg = EnergyConfig(start_choice=choice, start_disagreement_std=1.0)
    theta, f, info = combine_ends(_theta(0.010, 1.0), cov_kept, _theta(0.0, 2.0), cov_other, cfg, offset=True)
    z_std = 0.003 * f[5]
    if choice == "mean":
        assert theta[5] == pytest.approx(0.005) and theta[-1] == pytest.approx(0.5)
        assert z_std == pytest.approx(np.sqrt(0.004**2 + 0.01**2 / 4))
    else:
        assert theta[5] == pytest.approx(0.010)
        assert z_std == pytest.approx(np.sqrt(0.004**2 + 0.01**2 / 2))
    assert theta[6] == 1.0  # the kept end's pattern
    assert info["disagree"] and info["apart_parameter"] == "z" and info["apart_std"] == pytest.approx(2.5)
    assert info["apart_difference"] == pytest.approx(-0.010)
    assert f[:5] == pytest.approx([1, 1, 1, 1, 1])  # the axes they agree on keep their std
    _, _, agree = combine_ends(_theta(0.0035, 1.0), cov_kept, _theta(0.0, 2.0), cov_other, cfg)
    assert not agree["disagree"] and agree["apart_std"] == pytest.approx(0.88, abs=0.01)


@pytest.fixture(scope="module")
def problem():
    return make_energy_problem(0, "sinc", scenes=3)


def _z_error(fit, problem) -> float:
    return abs(float(fit.T_radar_lidar[2, 3] - problem.T_radar_lidar_true[2, 3]))


def _with(config: CalibConfig, **energy) -> CalibConfig:
    return config.model_copy(update={"energy": config.energy.model_copy(update=energy)})


@pytest.fixture(scope="module")
def reference_fits(problem):
    return {c: fit_energy(problem, _with(CalibConfig(), free_start=True, start_choice=c)) for c in ("mean", "lower_cost")}


SHIFT_M = 0.05  # the stuck end's z offset: 1.6 of the larger curvature std here (3 cm was 0.96)


@pytest.mark.parametrize("choice", ["mean", "lower_cost"])
def test_a_staged_fit_stuck_in_a_worse_minimum_is_covered_by_the_stated_std(problem, reference_fits, monkeypatch,
                                                                             choice):
    """The stiff-first-pass run is made to end 5 cm off in z (a worse local minimum: its cost is
    higher). lower_cost returns the free start's, where the unperturbed fit is; mean returns
    halfway; either way the stated z std covers the spread and the disagreement is flagged."""
    config = _with(CalibConfig(), free_start=True, start_choice=choice)  # off by default
    reference = reference_fits[choice]
    original = fit_module._joint_passes

    def stuck(problem_, layout, data, cfg: EnergyConfig, theta, w, free, plumbing, first_pass=0):
        out = original(problem_, layout, data, cfg, theta, w, free, plumbing, first_pass)
        if cfg.stiff_first_pass:  # the staged run: left SHIFT_M off in z
            th = out[0].copy()
            th[5] += SHIFT_M
            return (th, *out[1:])
        return out

    monkeypatch.setattr(fit_module, "_joint_passes", stuck)
    fit = fit_energy(problem, config)
    start = fit.info["start"]
    assert start["kept"] == "free" and start["disagree"] and start["apart_parameter"] == "z"
    moved = float(fit.T_radar_lidar[2, 3] - reference.T_radar_lidar[2, 3])
    assert moved == pytest.approx(SHIFT_M / 2 if choice == "mean" else 0.0, abs=0.1 * SHIFT_M)
    # the spread term: at least half the shift about the mean, 1/sqrt(2) of it about one end
    z_std = float(np.sqrt(fit.covariance[5, 5])) * fit.inflation[5] * fit.start_spread[5]
    assert z_std >= (0.5 if choice == "mean" else 0.7) * SHIFT_M
    assert z_std >= float(np.sqrt(reference.covariance[5, 5])) * reference.inflation[5] * reference.start_spread[5]
    if choice == "lower_cost":
        return
    # with the second start off, the stuck fit is what comes back, its std blind to the other minimum
    off = fit_energy(problem, _with(config, free_start=False))
    assert float(off.T_radar_lidar[2, 3] - reference.T_radar_lidar[2, 3]) == pytest.approx(SHIFT_M, abs=0.1 * SHIFT_M)
    assert "start" not in off.info and float(np.sqrt(off.covariance[5, 5])) * off.inflation[5] < 0.7 * SHIFT_M
