"""The energy Monte Carlo over worker processes gives the figures of the same runs one by one."""

from __future__ import annotations

import numpy as np
import pytest
from energy_factory import make_energy_problem

from radcal.calib.montecarlo import monte_carlo_sequential
from radcal.config import CalibConfig, MonteCarloConfig


@pytest.mark.slow
def test_energy_monte_carlo_over_two_processes_equals_one_by_one():
    problem = make_energy_problem(0, "gaussian", scenes=3, stops=5)
    config, mc = CalibConfig(loss="energy"), MonteCarloConfig(runs=4, fraction=0.6, seed=2)
    one = monte_carlo_sequential(problem, config, mc, jobs=1)
    two = monte_carlo_sequential(problem, config, mc, jobs=2)
    np.testing.assert_array_equal(one.rows, two.rows)
    np.testing.assert_allclose(two.parameters, one.parameters, rtol=0, atol=1e-9)
