"""The radar's signal chain outside the scene: the range point-spread function of the sweep and
the uint8 power encoding a Navtech sends (the model is in radcal.sim.radar's docstring).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def range_psf(x_native: NDArray[np.floating], window: str = "hann") -> FloatArray:
    """Amplitude (1 at 0) of the range response at x native resolution cells (c / 2B) off the peak."""
    x = np.asarray(x_native, dtype=float)
    if window == "rect":
        return np.sinc(x)
    near_one = np.abs(np.abs(x) - 1.0) < 1e-6
    denom = np.where(near_one, 1.0, 1.0 - x**2)
    return np.where(near_one, 0.5, np.sinc(x) / denom)


_ENCODE_LUT = np.clip(np.rint(20.0 * np.log10(np.maximum(np.arange(65536), 1.0))), 0, 255).astype(np.float32)


def navtech_encode(power_counts: NDArray[np.floating]) -> NDArray[np.float32]:
    """uint8-valued power: round(20 log10(round(P))) clipped to 0..255 (half-dB steps of power)."""
    n = np.rint(np.asarray(power_counts))
    big = n >= 65535  # 96 dB and up: the table ends there, compute those few directly
    v = _ENCODE_LUT[np.clip(n, 0, 65535).astype(np.int64)]
    if np.any(big):
        v[big] = np.clip(np.rint(20.0 * np.log10(n[big])), 0, 255)
    return v


def navtech_decode_db(value: FloatArray) -> FloatArray:
    """Power in dB (of counts) of a Navtech uint8 value."""
    return np.asarray(value, dtype=float) / 2.0
