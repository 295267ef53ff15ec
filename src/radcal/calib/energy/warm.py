"""A warm start of the `energy` fit from an earlier fit of the same observations less a few: the
Monte Carlo's outlier refit starts from its run's own first fit instead of repeating the staged
fit from the initial guess.

The refit drops the outliers the first fit found and nothing else, so the first fit's pattern,
RCS, amplitudes and noise levels are the state its last joint pass would have started from; the
refit runs that last pass (and its hinge refit) only. Not for the jackknife, whose replicates must
equal calibrate's, nor for calibrate itself (radcal.calib.energy.refit). Measured against the cold
refit: BENCHMARKS.md "Warm-started outlier refits of the energy Monte Carlo".
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from radcal.calib.energy.model import EnergyLayout, Weights
from radcal.calib.energy.peaks import PeakEnergies


@dataclass(frozen=True)
class WarmStart:
    """An energy fit's final parameters and weights, and which of its observations the refit keeps."""

    theta: np.ndarray
    layout: EnergyLayout
    groups: list[tuple[str, int]]  # group_keys of the fitted problem
    weights: Weights
    rows: np.ndarray  # the refit's observations, as rows of the fitted problem
    peaks: PeakEnergies | None = None  # the fitted problem's (None: the refit reads its own)
    other: tuple[np.ndarray, Weights] | None = None  # the fit's other start's end and weights (energy.starts)


def refit_peaks(warm: WarmStart, groups: list[tuple[str, int]]) -> PeakEnergies | None:
    """The warm fit's peaks of the refit's observations (each observation's peak is read from its
    own cells: the same as extract_peaks on the refit's problem, measured equal on the Monte Carlo
    subsets of the tuning and held-out problems), grouped by the refit's reflectors."""
    if warm.peaks is None:
        return None
    p, index = warm.peaks, {key: i for i, key in enumerate(groups)}
    group = np.array([index[warm.groups[g]] for g in p.group[warm.rows]], dtype=np.int64)
    return PeakEnergies(p.peak_db[warm.rows], p.noise_db[warm.rows], p.valid[warm.rows], group, len(groups))


def start(warm: WarmStart, layout: EnergyLayout, groups: list[tuple[str, int]], theta_rep: np.ndarray
          ) -> tuple[np.ndarray, Weights]:
    """The refit's starting theta (layout, with the range offset last where theta_rep has one) and
    weights: the warm fit's, amplitudes matched by reflector, per-observation masks restricted to
    warm.rows. An entry the warm fit lacks (a range offset it did not fit) is theta_rep's."""
    theta = np.array(theta_rep, dtype=float, copy=True)
    new, old = layout.slices(), warm.layout.slices()
    for name, sl in new.items():
        if name != "amplitude" and sl.stop - sl.start == old[name].stop - old[name].start:
            theta[sl] = warm.theta[old[name]]
    index = {key: i for i, key in enumerate(warm.groups)}
    amp_new, amp_old = new["amplitude"], old["amplitude"]
    for j, key in enumerate(groups):
        if key in index:
            theta[amp_new.start + j] = warm.theta[amp_old.start + index[key]]
    if len(theta) > layout.size and len(warm.theta) > warm.layout.size:
        theta[-1] = warm.theta[-1]  # the range offset
    w = warm.weights
    w = dataclasses.replace(w, ray=None if w.ray is None else w.ray[warm.rows],
                            rep_keep=None if w.rep_keep is None else w.rep_keep[warm.rows])
    return theta, w
