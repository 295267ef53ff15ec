"""Radar samples around a target's return: every cell within sample_radius_m of its centre.

Each sample is the cell's position in the radar frame, (r cos theta, r sin theta, 0) for a 2D
radar, and its energy as read from the scan (the regression loss's data); the ray direction is
the normalised position, so it is not stored.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from radcal.types import RadarScan

FloatArray = NDArray[np.float64]


def cells_near(
    scan: RadarScan, range_m: float, azimuth_rad: float, radius_m: float
) -> tuple[FloatArray, FloatArray]:
    """(positions (M, 3) in the radar frame, energies (M,)) of the cells within radius_m of the centre."""
    centre = np.array([range_m * np.cos(azimuth_rad), range_m * np.sin(azimuth_rad)])
    rng = scan.range_m
    b = np.flatnonzero(np.abs(rng - range_m) <= radius_m)
    if len(b) == 0:
        return np.zeros((0, 3)), np.zeros(0)
    # Rows whose ray passes within radius_m of the centre (plus half a row for the cell width).
    half = np.arcsin(min(radius_m / max(range_m, radius_m), 1.0)) + np.pi / max(scan.num_azimuths, 1)
    d_az = np.angle(np.exp(1j * (scan.azimuth_rad - azimuth_rad)))
    rows = np.flatnonzero(np.abs(d_az) <= half)
    az = scan.azimuth_rad[rows][:, None]
    r = rng[b][None, :]
    x, y = r * np.cos(az), r * np.sin(az)
    keep = (x - centre[0]) ** 2 + (y - centre[1]) ** 2 <= radius_m**2
    xyz = np.column_stack([x[keep], y[keep], np.zeros(int(keep.sum()))])
    energy = scan.power[np.ix_(rows, b)][keep].astype(np.float64)
    return xyz, energy
