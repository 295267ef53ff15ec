"""The calibration core: the paper's optimiser, its loss configurations, batched Monte Carlo.

    calibrate(problem, config) -> CalibrationResult
    calibrate_all(problem, config) -> {loss name: CalibrationResult}   (the paper's four)
    monte_carlo(problem, config, mc) -> MonteCarloResult               (radcal.evaluate.montecarlo)
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from radcal.calib.losses import LOSS_CONFIGS, LOSS_TERMS
from radcal.calib.optimize import calibrate, calibrate_all, check_loss
from radcal.io.result import read_result, write_result

if TYPE_CHECKING:
    from radcal.evaluate.montecarlo import MonteCarloResult


def monte_carlo(problem: Any, config: Any, mc: Any = None, progress: Any = None) -> "MonteCarloResult":
    """See radcal.evaluate.montecarlo.monte_carlo (imported here lazily: evaluate imports calib)."""
    from radcal.evaluate.montecarlo import monte_carlo as _monte_carlo

    return _monte_carlo(problem, config, mc, progress)


__all__ = [
    "LOSS_CONFIGS", "LOSS_TERMS", "calibrate", "calibrate_all", "check_loss", "monte_carlo",
    "read_result", "write_result",
]
