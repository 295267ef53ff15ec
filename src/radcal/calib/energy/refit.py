"""A refit of the `energy` configuration on a subset of the data (the jackknife's replicates, the
Monte Carlo's runs): calibrate_energy's estimate, without what only the full result needs.

The same staged fit, guard and outlier refit as calibrate_energy, cold from the initial guess, to
the same tolerances, so that a refit that falls back to reprojection or lands elsewhere still does
(that movement is what the jackknife measures): it returns calibrate's T_radar_lidar exactly, and
leaves out the result's curvature made honest, its warnings and the elevation pattern's report.

Measured and not used, because they move replicates (BENCHMARKS.md "Energy refits: what keeps
the figure"):
- warm starts from the full fit (its learnt pattern, RCS and amplitudes as the joint stage's
  start, one free pass instead of a stiff and a free one) moved two of eight jackknife replicates
  of a `paper` problem by 0.05 deg in roll and pitch and 2 cm in z toward the full fit, about half
  of their deviation: the pattern and roll/pitch/z trade along a flat valley, and where the fit
  ends in it depends on where it starts;
- solves stopped at 100 evaluations: a stiff pass stopped before it had converged, and the
  replicate ended 0.26 deg away in roll (tests/calib/test_energy_refit.py's problem);
- solves stopped at 1e-8 instead of 1e-10 (`tol`; 20-35 % fewer CPU seconds): within 3e-4 deg on
  `paper` replicates, but one `half_stops` replicate then fell back to reprojection where the cold
  one did not, 2.8 deg away in roll (the guard is a threshold, and a replicate can sit on it).

Those rules are for the jackknife, whose figure is each replicate. The Monte Carlo's figure is the
spread of its runs (Fig. 8: per-axis std and mean), which a run moved by a fraction of that spread
leaves as it is, so its runs stop at their own budget (monte_carlo.max_evaluations and .tol,
passed here as max_nfev and tol; BENCHMARKS.md "The energy Monte Carlo's own solve budget") and
warm-start their outlier refit from the run's own first fit (warm_refit, from
monte_carlo.warm_refit; radcal.calib.energy.warm): not from the full-data fit, which would pull
every run toward it.
"""

from __future__ import annotations

import numpy as np

from radcal.calib.energy.solver import SOLVE_MAX_NFEV, SOLVE_TOL
from radcal.config import CalibConfig
from radcal.types import CalibrationProblem

REFIT_TOL = SOLVE_TOL  # looser moved a borderline replicate across the guard (module doc)
REFIT_MAX_NFEV = SOLVE_MAX_NFEV


def refit_energy(problem: CalibrationProblem, config: CalibConfig, tol: float = REFIT_TOL,
                 max_nfev: int = REFIT_MAX_NFEV, warm_refit: bool = False) -> np.ndarray:
    """(4, 4) T_radar_lidar that calibrate_energy(problem, config) returns (with `tol` and
    `max_nfev`, its solves stopped there instead; warm_refit: its outlier refit started from the
    first fit, radcal.calib.energy.warm: the Monte Carlo's budget). One BLAS thread, as
    calibrate_energy."""
    from threadpoolctl import threadpool_limits

    from radcal.calib.energy.result import _fit_without_outliers

    with threadpool_limits(limits=1, user_api="blas"):
        fit = _fit_without_outliers(problem, config, tol, max_nfev, warm=warm_refit, lack_of_fit=not warm_refit)[0]
    return np.asarray(fit.T_radar_lidar, dtype=float)
