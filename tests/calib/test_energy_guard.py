"""The energy model's lack-of-fit guard (radcal.calib.energy.guard): structure left in the
residuals widens and flags roll, pitch and z; a model that explains the energy is left alone."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from energy_factory import make_energy_problem

from radcal.calib import calibrate
from radcal.calib import energy as en
from radcal.calib.energy import guard
from radcal.config import CalibConfig


@pytest.fixture(scope="module")
def home_fit():
    """A problem of the home physics and its energy fit (about 5 s)."""
    problem = make_energy_problem(1, "sinc", scenes=8)
    return problem, en.fit_energy(problem, CalibConfig())


def test_binned_f_is_about_one_on_noise_and_large_on_a_step():
    rng = np.random.default_rng(0)
    x = rng.uniform(0, 10, 200)
    group = rng.integers(0, 20, 200)
    noise = rng.normal(0, 1, 200)
    assert guard._binned_f(noise, x, group, 5) < 2.5
    assert guard._binned_f(noise + 1.0 * np.sign(x - 5), x, group, 5) > 10.0


def _naive_f(r: np.ndarray, x: np.ndarray, bins: int) -> float:
    edges = np.quantile(x, np.linspace(0, 1, bins + 1))
    b = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, bins - 1)
    return sum((b == i).sum() * r[b == i].mean() ** 2 for i in range(bins)) / (bins - 1)


def test_binned_f_takes_a_shared_error_of_one_reflector_as_fewer_observations():
    """Reflectors whose observations share an offset: the cluster-robust bin variance is never
    below the naive 1/n and, where a bin's observations cluster by reflector, above it."""
    f_cluster, f_naive = [], []
    for seed in range(20):
        rng = np.random.default_rng(seed)
        group = rng.integers(0, 8, 60)
        x = group + rng.uniform(0, 3, 60)  # bins hold a few reflectors each
        r = rng.normal(0, 1, 8)[group] + rng.normal(0, 0.5, 60)
        r = (r - r.mean()) / r.std()
        f_cluster.append(guard._binned_f(r, x, group, 5))
        f_naive.append(_naive_f(r, x, 5))
    assert np.all(np.array(f_cluster) <= np.array(f_naive) + 1e-9)
    assert np.mean(f_cluster) < 0.8 * np.mean(f_naive)


def test_a_model_that_explains_the_energy_is_not_flagged(home_fit):
    _, fit = home_fit
    assert fit.used_energy
    lof = fit.info["lack_of_fit"]
    assert lof["flagged"] == [] and lof["reason"] is None
    assert max(lof["statistic"].values()) < lof["threshold"]
    assert np.all(fit.inflation[[2, 3, 4]] == 1.0) and fit.inflation.max() < 1.6


def test_residual_structure_against_range_is_flagged_and_widens_roll_pitch_z(home_fit):
    _, fit = home_fit
    model = en.EnergyModel(fit.layout, fit.data, CalibConfig().energy)
    g = model.geometry(fit.theta)
    rng = g["range"]
    main = model.beam(fit.theta, g["el"][model.valid], True)[0] >= -CalibConfig().energy.mainlobe_db
    # +-8 dB: a range dependence r^-4 cannot follow (on 29 main-lobe observations the test sees
    # +-4 dB at F 3, under its 99.9 % point 5.4: the guard catches gross structure on small fits)
    step = np.where(rng > np.median(rng[model.valid][main]), 8.0, -8.0)
    data = dataclasses.replace(fit.data, peak_db=fit.data.peak_db + torch.as_tensor(step))
    lof = guard.lack_of_fit(fit.theta, fit.layout, data, CalibConfig().energy)
    assert lof.flagged == ("roll", "pitch", "z")
    assert lof.reason is not None and "against the range" in lof.reason
    assert lof.statistic["range"] > lof.threshold
    assert np.all(lof.inflation[[0, 1, 5]] == pytest.approx(np.sqrt(lof.statistic["range"]), rel=1e-2))
    assert np.all(lof.inflation[[2, 3, 4]] == 1.0)


def test_calibrate_widens_the_stated_std_by_the_guards_inflation(home_fit, monkeypatch):
    problem, _ = home_fit
    result = calibrate(problem, CalibConfig(loss="energy"))
    base = result.uncertainty.std
    base_inflation = np.ones(6)
    base_inflation[[0, 1, 5]] = result.extras["energy"]["lack_of_fit"]["inflation"]
    flagged = guard.LackOfFit({"range": 9.0}, 5.0, np.array([3.0, 3.0, 1.0, 1.0, 1.0, 3.0]), ("roll", "pitch", "z"),
                              "test")
    monkeypatch.setattr(guard, "lack_of_fit", lambda *a: flagged)
    wide = calibrate(problem, CalibConfig(loss="energy")).uncertainty.std
    np.testing.assert_allclose(wide / base, flagged.inflation / base_inflation, rtol=1e-3)
