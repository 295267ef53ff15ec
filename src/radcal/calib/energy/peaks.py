"""Each observation's peak power (dB) read from its radar cells, and the aspect it was seen from.

The peak is read from the cells nearest the measured centre (not the whole sample radius, where
other scatterers may be stronger) and refined by a parabola in dB over the neighbouring azimuth
rows and range bins: the grid samples a 1.8 degree beam every 0.9 degree, which alone loses up to
1.5 dB at random; the parabola is exact for a Gaussian response in dB.

Rows and bins are the scan's own integers (radcal.io.scan_grid), from the problem's declared
azimuths per turn and bin size, so that how many decimals the samples were written with does not
change which cells are neighbours (samples at 4 decimals once broke this: issue 17).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from radcal.config import EnergyConfig
from radcal.io.scan_grid import ScanGrid, infer_azimuths_per_turn, scan_grid
from radcal.types import CalibrationProblem


def group_keys(problem: CalibrationProblem) -> list[tuple[str, int]]:
    """The (scene, target) of each reflector's amplitude, in the fit's order."""
    return sorted(set(zip(problem.scene, problem.target.tolist())))

DEFAULT_AZIMUTHS_PER_TURN = 400  # Navtech's: the grid when neither declared nor inferable
# A peak whose row holds this many contiguous bins within one encoding step (db_per_unit) of it is a
# compressed one: as wide as a whole return (radcal.frontend.radar_detect: unclipped tops span <= 5
# bins, tops pressed by a compressing receiver 8-14, on the simulator's; real Navtech scans top out
# near 68 dB)
COMPRESSED_TOP_BINS = 8


def _flat_top_bins(cell: dict[tuple[int, int], float], row: int, bin_: int, peak_db: float, step_db: float) -> int:
    """How many contiguous bins of `row` around `bin_` read within step_db of peak_db."""
    n = 1
    for step in (-1, 1):
        b = bin_ + step
        while cell.get((row, b), -np.inf) >= peak_db - step_db:
            n += 1
            b += step
    return n


@dataclass(frozen=True)
class PeakEnergies:
    """Per observation (K): peak power and local noise in dB, whether it is usable, its reflector."""

    peak_db: np.ndarray  # (K,)
    noise_db: np.ndarray  # (K,)
    valid: np.ndarray  # (K,) bool: has cells near its centre and is not saturated
    group: np.ndarray  # (K,) int: index of its (scene, target), the amplitude it uses
    num_groups: int


def _parabola_offset(left: float, mid: float, right: float) -> float:
    """Height gain of the vertex of the parabola through three equally spaced values (mid is max)."""
    denom = left - 2.0 * mid + right
    if not np.isfinite(denom) or denom >= -1e-9:
        return 0.0
    x = 0.5 * (left - right) / denom
    return float(min(mid - 0.25 * (left - right) * x - mid, 3.0))


def problem_grid(problem: CalibrationProblem) -> ScanGrid:
    """The scan grid of the problem's samples: declared azimuths per turn (else inferred from the
    samples, else DEFAULT_AZIMUTHS_PER_TURN) and bin size, phases read from the samples."""
    assert problem.sample_xyz_radar is not None and problem.sample_obs_index is not None
    xyz = problem.sample_xyz_radar
    n = problem.azimuths_per_turn
    if n is None:
        n = infer_azimuths_per_turn(np.arctan2(xyz[:, 1], xyz[:, 0]), problem.sample_obs_index)
    return scan_grid(xyz, n or DEFAULT_AZIMUTHS_PER_TURN, float(problem.range_resolution_m))


def _relative_rows(grid: ScanGrid, azimuth_rad: np.ndarray, centre_rad: float) -> np.ndarray:
    """Rows relative to the row nearest centre_rad, across the wrap of the turn."""
    n = grid.azimuths_per_turn
    return (grid.rows(azimuth_rad) - grid.rows(np.array([centre_rad]))[0] + n // 2) % n - n // 2


def extract_peaks(problem: CalibrationProblem, cfg: EnergyConfig) -> PeakEnergies:
    """Peak power (dB) of every observation from its cells near the measured centre."""
    K = problem.num_observations
    groups = {key: i for i, key in enumerate(group_keys(problem))}
    group = np.array([groups[(s, int(t))] for s, t in zip(problem.scene, problem.target)], dtype=np.int64)
    peak = np.full(K, np.nan)
    noise = np.full(K, np.nan)
    valid = np.zeros(K, dtype=bool)
    if not problem.has_samples:
        return PeakEnergies(peak, noise, valid, group, len(groups))
    assert problem.sample_obs_index is not None and problem.sample_xyz_radar is not None
    assert problem.sample_energy is not None
    xyz = problem.sample_xyz_radar
    rng_all = np.linalg.norm(xyz[:, :2], axis=1)
    az_all = np.arctan2(xyz[:, 1], xyz[:, 0])
    grid = problem_grid(problem)
    order = np.argsort(problem.sample_obs_index, kind="stable")
    counts = np.bincount(problem.sample_obs_index, minlength=K)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    for k in range(K):
        idx = order[starts[k] : starts[k] + counts[k]]
        if len(idx) < 3:
            continue
        e_db = problem.sample_energy[idx] * cfg.db_per_unit
        noise[k] = float(np.percentile(e_db, 25))
        bins = grid.bins(rng_all[idx])
        rows = _relative_rows(grid, az_all[idx], float(problem.radar_azimuth_rad[k]))
        b0 = int(grid.bins(np.array([problem.radar_range_m[k]]))[0])
        near = (np.abs(rows) <= 1) & (np.abs(bins - b0) <= 3)
        if not near.any():
            continue
        j = np.flatnonzero(near)[np.argmax(e_db[near])]
        if problem.sample_energy[idx][j] >= cfg.saturation_units:
            continue  # clipped: its true power is unknown
        cell = {(int(r), int(b)): float(v) for r, b, v in zip(rows, bins, e_db)}
        r0, bb = int(rows[j]), int(bins[j])
        mid = float(e_db[j])
        if _flat_top_bins(cell, r0, bb, mid, cfg.db_per_unit) >= COMPRESSED_TOP_BINS:
            continue  # compressed by the receiver: its true power is unknown, as a clipped one's
        gain = 0.0
        for dr, db in ((1, 0), (0, 1)):
            lo = cell.get((r0 - dr, bb - db))
            hi = cell.get((r0 + dr, bb + db))
            if lo is not None and hi is not None and lo <= mid and hi <= mid:
                gain += _parabola_offset(lo, mid, hi)
        peak[k] = mid + gain
        valid[k] = True
    return PeakEnergies(peak, noise, valid, group, len(groups))


def aspect_azimuth(problem: CalibrationProblem, T_radar_lidar: np.ndarray) -> np.ndarray:
    """(K,) azimuth (rad) of the direction towards the radar in each target's frame, about the
    axis normal to all those directions (for reflectors hung alike: the target's vertical)."""
    o_lidar = -T_radar_lidar[:3, :3].T @ T_radar_lidar[:3, 3]
    d = o_lidar[None] - problem.T_lidar_target[:, :3, 3]
    v = np.einsum("kji,kj->ki", problem.T_lidar_target[:, :3, :3], d)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    axis = np.linalg.eigh(v.T @ v)[1][:, 0]  # the least-spread direction
    a = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(axis, a)
    return np.arctan2(v @ b, v @ a)
