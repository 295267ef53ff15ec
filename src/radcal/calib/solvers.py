"""Configurations beside the paper's four that bring a solver of their own.

`energy` (issue 11): reprojection fitted jointly with a structured model of the radar's return
energy (radcal.calib.energy). `calibrate` dispatches to SOLVERS[config.loss] when the loss is here.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from radcal.calib.energy import calibrate_energy
from radcal.calib.energy.refit import refit_energy
from radcal.config import CalibConfig
from radcal.types import CalibrationProblem, CalibrationResult

Progress = Callable[[int, int], None]
"""progress(done, total) is called after every iteration (the CLI draws its bar with it)."""

Solver = Callable[[CalibrationProblem, CalibConfig, "Progress | None"], CalibrationResult]

SOLVERS: dict[str, Solver] = {"energy": calibrate_energy}

Refit = Callable[..., np.ndarray]
"""refit(subset, config, **budget) -> (4, 4) T_radar_lidar: the solver's estimate on a subset without
the full result's reports (the jackknife's replicates at calibrate's budget; the Monte Carlo's runs
with max_nfev and tol from montecarlo.run_budget)."""

REFITS: dict[str, Refit] = {"energy": refit_energy}
