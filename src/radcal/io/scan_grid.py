"""The polar grid a problem's radar samples lie on: azimuths per turn, range bin size, and the grid's
phases, so that a sample's row and bin are integers however many decimals its position was written
with (issue 17: rounding to 0.1 mm scattered the unique azimuths and broke peak extraction).

A problem declares azimuths_per_turn and range_resolution_m (problem.yaml `radar:`); an old one
may not, and `infer_azimuths_per_turn` / `infer_range_resolution` then recover them from the samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

MIN_AZIMUTHS_PER_TURN = 8
MAX_AZIMUTHS_PER_TURN = 100_000


@dataclass(frozen=True)
class ScanGrid:
    """Row a lies at azimuth (2 pi a + azimuth_phase) / azimuths_per_turn; bin b's centre at
    (b + 0.5 + range_phase) * range_resolution_m (range_phase in [-0.5, 0.5): a range offset)."""

    azimuths_per_turn: int
    range_resolution_m: float
    azimuth_phase_rad: float = 0.0
    range_phase: float = 0.0

    @property
    def azimuth_step_rad(self) -> float:
        return 2.0 * math.pi / self.azimuths_per_turn

    def rows(self, azimuth_rad: np.ndarray) -> np.ndarray:
        """Integer row of each azimuth (nearest grid row, in (-N/2, N/2])."""
        return np.rint((np.asarray(azimuth_rad) * self.azimuths_per_turn - self.azimuth_phase_rad) / (2 * math.pi)
                       ).astype(np.int64)

    def bins(self, range_m: np.ndarray) -> np.ndarray:
        """Integer bin of each range (nearest bin centre)."""
        return np.rint(np.asarray(range_m) / self.range_resolution_m - 0.5 - self.range_phase).astype(np.int64)


def _phase(x: np.ndarray) -> float:
    """The circular mean of x (in cycles) modulo 1, in [-0.5, 0.5)."""
    if len(x) == 0:
        return 0.0
    z = np.mean(np.exp(2j * np.pi * x))
    return float(((np.angle(z) / (2 * np.pi)) + 0.5) % 1.0 - 0.5)


def _row_gaps(azimuth_rad: np.ndarray, obs_index: np.ndarray) -> np.ndarray:
    """Within each observation, the gaps between consecutive distinct rows (the largest gaps of its
    sorted azimuths: same-row samples differ only by their written precision)."""
    gaps = []
    order = np.lexsort((azimuth_rad, obs_index))
    az, obs = azimuth_rad[order], obs_index[order]
    for k in np.unique(obs):
        d = np.diff(az[obs == k])
        d = d[(d > 0) & (d < math.pi)]
        if len(d) == 0:
            continue
        gaps.append(d[d > 0.5 * d.max()])
    return np.concatenate(gaps) if gaps else np.zeros(0)


def infer_azimuths_per_turn(azimuth_rad: np.ndarray, obs_index: np.ndarray) -> int | None:
    """Azimuths per turn of the samples' grid: a first step from the median gap between rows, then
    the integer N near 2 pi / step on which the samples' azimuths line up best (|mean exp(i N az)|,
    insensitive to how many decimals the positions carry). None when no observation has two rows."""
    gaps = _row_gaps(np.asarray(azimuth_rad, float), np.asarray(obs_index))
    if len(gaps) == 0:
        return None
    n0 = 2 * math.pi / float(np.median(gaps))
    if not np.isfinite(n0):
        return None
    lo = max(MIN_AZIMUTHS_PER_TURN, int(math.floor(0.9 * n0)))
    hi = min(MAX_AZIMUTHS_PER_TURN, int(math.ceil(1.1 * n0)))
    if lo > hi:
        return None
    candidates = np.arange(lo, hi + 1)
    score = [abs(np.mean(np.exp(1j * n * azimuth_rad))) for n in candidates]
    return int(candidates[int(np.argmax(score))])


def infer_range_resolution(range_m: np.ndarray, azimuth_rad: np.ndarray, obs_index: np.ndarray,
                           azimuths_per_turn: int | None) -> float | None:
    """Range bin size of the samples' grid: the median gap between bins within a row, refined by a
    fit through the origin of every sample's range above its row's nearest one against the whole
    number of bins between them (rows span a few bins, so a first step 1 % off still counts them
    right). None without two bins in any row."""
    range_m, obs_index = np.asarray(range_m, float), np.asarray(obs_index)
    row = np.zeros(len(range_m), dtype=np.int64)
    if azimuths_per_turn:
        row = ScanGrid(azimuths_per_turn, 1.0).rows(azimuth_rad)
    key = obs_index * (2 * MAX_AZIMUTHS_PER_TURN) + row
    gaps = _row_gaps(range_m, key)
    if len(gaps) == 0:
        return None
    res = float(np.median(gaps))
    _, inverse = np.unique(key, return_inverse=True)
    nearest = np.full(inverse.max() + 1, np.inf)
    np.minimum.at(nearest, inverse, range_m)
    d = range_m - nearest[inverse]
    b = np.rint(d / res)
    if not np.any(b > 0):
        return None
    res = float(np.sum(d * b) / np.sum(b * b))
    return res if np.isfinite(res) and res > 0 else None


def scan_grid(sample_xyz: np.ndarray, azimuths_per_turn: int, range_resolution_m: float) -> ScanGrid:
    """The grid of known size the samples lie on, its phases read from the samples."""
    az = np.arctan2(sample_xyz[:, 1], sample_xyz[:, 0])
    rng = np.linalg.norm(sample_xyz[:, :2], axis=1)
    a_phase = 2 * math.pi * _phase(az * azimuths_per_turn / (2 * math.pi))
    r_phase = _phase(rng / range_resolution_m - 0.5)
    return ScanGrid(int(azimuths_per_turn), float(range_resolution_m), a_phase, r_phase)


def scan_azimuths_per_turn(encoder: np.ndarray, encoder_size: int) -> int | None:
    """Rows per turn of a scan: encoder_size over its median encoder step (None for one row)."""
    steps = np.mod(np.diff(np.asarray(encoder, dtype=np.int64)), int(encoder_size))
    steps = steps[steps > 0]
    if len(steps) == 0:
        return None
    n = int(round(encoder_size / float(np.median(steps))))
    return n if MIN_AZIMUTHS_PER_TURN <= n <= MAX_AZIMUTHS_PER_TURN else None
