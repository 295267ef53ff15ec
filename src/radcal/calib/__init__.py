"""The calibration core: the paper's optimiser, its loss configurations, batched Monte Carlo.

    calibrate(problem, config) -> CalibrationResult
    calibrate_all(problem, config) -> {loss name: CalibrationResult}   (the paper's four)
    monte_carlo(problem, config, mc) -> MonteCarloResult               (radcal.calib.montecarlo)
    calibrate_with_uncertainty(problem, config, mc) -> CalibrationResult, the Monte Carlo attached
    SOLVERS: configurations with a solver of their own (energy)        (radcal.calib.solvers)
"""

from __future__ import annotations

from radcal.calib.losses import LOSS_CONFIGS, LOSS_TERMS
from radcal.calib.montecarlo import (
    MonteCarloResult,
    attach_monte_carlo,
    calibrate_with_uncertainty,
    monte_carlo,
)
from radcal.calib.optimize import calibrate, calibrate_all, check_loss
from radcal.calib.solvers import SOLVERS
from radcal.io.result import read_result, write_result

__all__ = [
    "LOSS_CONFIGS", "LOSS_TERMS", "SOLVERS", "MonteCarloResult", "attach_monte_carlo", "calibrate",
    "calibrate_all", "calibrate_with_uncertainty", "check_loss", "monte_carlo", "read_result", "write_result",
]
