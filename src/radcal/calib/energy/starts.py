"""The joint passes from two starts, the lower robust cost kept.

The energy objective is not convex in the elevation pattern: on tripod seed 3 (end to end, issue
16) the staged fit (first pass with a stiff pattern) ended in a local minimum 8.3 mm off in z, and
one observation at the outlier threshold was enough to move it to another (5.2 mm off); the same
passes without the stiff first pass reached a third, of lower cost than both under every one of
their noise levels (3.3 mm off; BENCHMARKS.md, session 32). The stiff first pass is kept as one
start (it keeps the pattern from bending to the reprojection fit's roll/pitch error), the free one
is the other, and the objective itself chooses: the free start's fit is kept only where its cost is
lower under both fits' final noise levels (each fit re-estimates them, so one set alone would
favour the fit it came from).

Off by default (`calib.energy.free_start`): a lower cost is not always a better z. On the outlier
tests' moved target (paper seed 0) the free start's fit had the lower cost and was 9.6 mm off in
z with a stated std of 3.1 mm, the staged one 8.9 mm with 4.2 mm.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from radcal.calib.energy.model import Weights
from radcal.calib.energy.solver import Robust, scaled_rho

# theta, the final weights, nfev, what was left out of range/azimuth (fit._joint_passes' return)
Passes = tuple[np.ndarray, Weights, int, Any]


def robust_cost(residuals: dict[str, np.ndarray], robust: Robust) -> float:
    """The solver's objective (twice scipy's cost) of whitened residual parts: each part's sum of
    squares, through its robust loss (kind, scale in that part's std) where it has one."""
    total = 0.0
    for name, r in residuals.items():
        z = np.square(np.asarray(r, dtype=float))
        if name in robust and robust[name][0] != "linear":
            total += float(np.sum(scaled_rho(*robust[name], z)[0]))
        else:
            total += float(np.sum(z))
    return total


def better_of_two(staged: Passes, free: Passes, cost: Callable[[np.ndarray, Weights], float]
                  ) -> tuple[Passes, dict[str, Any]]:
    """The free start's passes where their cost is lower than the staged ones' under both fits'
    weights, else the staged ones; nfev is both runs'. Returns it and the figures (fit.info["start"])."""
    weights = (staged[1], free[1])
    c_staged = [cost(staged[0], w) for w in weights]
    c_free = [cost(free[0], w) for w in weights]
    use_free = all(f < s for s, f in zip(c_staged, c_free))
    pick = free if use_free else staged
    info = {"kept": "free" if use_free else "staged", "cost_staged": [round(c, 3) for c in c_staged],
            "cost_free": [round(c, 3) for c in c_free]}
    return (pick[0], pick[1], staged[2] + free[2], pick[3]), info
