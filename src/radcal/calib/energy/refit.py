"""A refit of the `energy` configuration on a subset of the data (the jackknife's replicates, the
Monte Carlo's runs): calibrate_energy's estimate, without what only the full result needs.

The same staged fit, guard and outlier refit as calibrate_energy, cold from the initial guess as
every refit was, so that a refit that falls back to reprojection or lands elsewhere still does
(that movement is what the jackknife measures). What is left out: the result's curvature made
honest, its warnings and the elevation pattern's report (a replicate gives only its extrinsic),
and the solves' last digits: they stop at REFIT_TOL instead of SOLVE_TOL (1e-10, which the joint
passes of a half-data fit rarely meet before their 200 evaluations). BENCHMARKS.md ("Faster
energy refits") has what it moves and what it saves.

Measured and not used, because they move a replicate (the figure they exist for):
- warm starts from the full fit (its learnt pattern, RCS and amplitudes as the joint stage's
  start, one free pass instead of a stiff and a free one) moved two of eight jackknife replicates
  of a `paper` problem by 0.05 deg in roll and pitch and 2 cm in z toward the full fit, about half
  of their deviation: the pattern and roll/pitch/z trade along a flat valley, and where the fit
  ends in it depends on where it starts;
- fewer evaluations per solve (100 instead of 200) stopped a stiff pass before it had converged,
  and the replicate ended 0.26 deg away in roll (tests/calib/test_energy_refit.py's problem).
"""

from __future__ import annotations

import numpy as np

from radcal.config import CalibConfig
from radcal.types import CalibrationProblem

REFIT_TOL = 1e-8


def refit_energy(problem: CalibrationProblem, config: CalibConfig, tol: float = REFIT_TOL) -> np.ndarray:
    """(4, 4) T_radar_lidar that calibrate_energy(problem, config) returns, its solves stopped at
    `tol`. One BLAS thread, as calibrate_energy."""
    from threadpoolctl import threadpool_limits

    from radcal.calib.energy.result import _fit_without_outliers

    with threadpool_limits(limits=1, user_api="blas"):
        fit = _fit_without_outliers(problem, config, tol)[0]
    return np.asarray(fit.T_radar_lidar, dtype=float)
