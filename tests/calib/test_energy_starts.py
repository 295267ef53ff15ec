"""The energy fit's two starts (radcal.calib.energy.starts): the objective it compares, the rule
that picks a start, and the fit keeping the lower-cost one when the staged start ends in a worse
local minimum (what tripod seed 3 did end to end, BENCHMARKS.md session 32)."""

from __future__ import annotations

import numpy as np
import pytest
from energy_factory import make_energy_problem

import radcal.calib.energy.fit as fit_module
from radcal.calib.energy.fit import fit_energy
from radcal.calib.energy.model import Weights
from radcal.calib.energy.starts import better_of_two, robust_cost
from radcal.config import CalibConfig, EnergyConfig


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


@pytest.fixture(scope="module")
def problem():
    return make_energy_problem(0, "sinc", scenes=3)


def _z_error(fit, problem) -> float:
    return abs(float(fit.T_radar_lidar[2, 3] - problem.T_radar_lidar_true[2, 3]))


def test_a_staged_fit_stuck_in_a_worse_minimum_is_replaced_by_the_free_starts(problem, monkeypatch):
    """The stiff-first-pass run is made to end 3 cm off in z (a worse local minimum: its cost is
    higher); the fit returns the free start's, as close to the truth as the unperturbed fit."""
    config = CalibConfig()
    config = config.model_copy(update={"energy": config.energy.model_copy(update={"free_start": True})})
    reference = fit_energy(problem, config)
    original = fit_module._joint_passes

    def stuck(problem_, layout, data, cfg: EnergyConfig, theta, w, free, plumbing, first_pass=0):
        out = original(problem_, layout, data, cfg, theta, w, free, plumbing, first_pass)
        if cfg.stiff_first_pass:  # the staged run: left 3 cm off in z
            th = out[0].copy()
            th[5] += 0.03
            return (th, *out[1:])
        return out

    monkeypatch.setattr(fit_module, "_joint_passes", stuck)
    fit = fit_energy(problem, config)
    assert fit.info["start"]["kept"] == "free"
    assert _z_error(fit, problem) < max(2 * _z_error(reference, problem), 0.005)
    # with the second start off (the default), the stuck fit is what comes back
    off = fit_energy(problem, config.model_copy(update={"energy": config.energy.model_copy(update={"free_start": False})}))
    assert _z_error(off, problem) > 0.02 and "start" not in off.info
