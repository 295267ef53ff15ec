"""The distributed part of a simulated radar scan: receiver noise, transmitter leakage and ground
clutter as complex Gaussian fields with a mean power map (the model is in radcal.sim.radar's
docstring). A mixin of radcal.sim.radar.RadarSimulator.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from radcal.antenna import pattern_gain
from radcal.sim.presets import RadarModelSpec
from radcal.sim.radar_signal import range_psf

FloatArray = NDArray[np.float64]


class DistributedReturns:
    """Noise and clutter fields of RadarSimulator, whose __init__ sets the state below."""

    spec: RadarModelSpec
    native_res_m: float
    k_counts: Any  # why: as RadarSimulator infers it (float ** float is Any to mypy); float would retype its users
    static_seed: int
    range_m: NDArray[np.floating]
    row_azimuth: FloatArray
    _noise_kernel: FloatArray
    _mean_cache: tuple[bytes, FloatArray] | None
    _static_field_cache: tuple[bytes, tuple[NDArray[np.float32], NDArray[np.float32]]] | None
    _az_integral_rad: float
    _range_integral_m: float

    def _make_noise_kernel(self) -> FloatArray:
        scale = self.spec.range_resolution_m / self.native_res_m
        # The main lobe (+-2 native cells) is what correlates the noise; its sidelobes add nothing visible.
        k = np.arange(-int(np.ceil(2.0 / scale)), int(np.ceil(2.0 / scale)) + 1)
        h = range_psf(k * scale, self.spec.window)
        return h / np.sqrt(np.sum(h**2))

    def mean_clutter_power(self, T_rows: FloatArray) -> FloatArray:
        """(A, B) expected power of noise, leakage and ground clutter, in counts."""
        return self.spec.noise_mean_counts + self.static_clutter_power(T_rows)

    def static_clutter_power(self, T_rows: FloatArray) -> FloatArray:
        """(A, B) expected power of leakage and ground clutter (cached per pose set)."""
        key = np.ascontiguousarray(T_rows).tobytes()
        if self._mean_cache is not None and self._mean_cache[0] == key:
            return self._mean_cache[1]
        mean = self._mean_clutter_power(T_rows) - self.spec.noise_mean_counts
        self._mean_cache = (key, mean)
        return mean

    def static_clutter_field(self, T_rows: FloatArray) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """The complex field of leakage and ground clutter: its speckle depends on where the radar
        is, not on when, so scans from one stop share it (a static radar sees static clutter)."""
        import zlib

        key = np.ascontiguousarray(T_rows).tobytes()
        if self._static_field_cache is not None and self._static_field_cache[0] == key:
            return self._static_field_cache[1]
        rng = np.random.default_rng([self.static_seed, zlib.crc32(key)])
        field = self.distributed_field(self.static_clutter_power(T_rows), rng)
        self._static_field_cache = (key, field)
        return field

    def _elevation_two_way_lookup(self, el_rad: FloatArray) -> FloatArray:
        """Two-way elevation gain by table (0.005 deg steps), for the big ground-clutter maps."""
        if not hasattr(self, "_el_table"):
            self._el_table = pattern_gain(self.spec.elevation_pattern, np.radians(np.arange(-18000, 18001) * 0.005)) ** 2
        i = np.rint(np.degrees(el_rad) / 0.005).astype(np.int64) + 18000
        return self._el_table[np.clip(i, 0, 36000)]

    def _mean_clutter_power(self, T_rows: FloatArray) -> FloatArray:
        spec = self.spec
        r = self.range_m[None, :]
        leak = spec.near_field_counts / (1.0 + (self.range_m / spec.near_field_range_m) ** 8)
        mean = spec.noise_mean_counts + np.broadcast_to(leak, (spec.num_azimuths, spec.num_bins))
        # Ground: the point of the ground at slant range r under each row's boresight; its
        # elevation in the radar frame is the z row of R^T applied to the unit direction.
        R = T_rows[:, :3, :3]
        h = T_rows[:, 2, 3][:, None]
        bs_x = R[:, 0, 0] * np.cos(self.row_azimuth) + R[:, 0, 1] * np.sin(self.row_azimuth)
        bs_y = R[:, 1, 0] * np.cos(self.row_azimuth) + R[:, 1, 1] * np.sin(self.row_azimuth)
        phi = np.arctan2(bs_y, bs_x)
        on_ground = r > h + 0.05
        rho = np.sqrt(np.clip(r**2 - h**2, 0.0, None))
        dz = ((R[:, 0, 2] * np.cos(phi) + R[:, 1, 2] * np.sin(phi))[:, None] * rho - R[:, 2, 2][:, None] * h) / r
        el = np.arcsin(np.clip(dz, -1.0, 1.0))
        grazing_sin = np.clip(h / r, 0.0, 1.0)
        sigma0 = 10.0 ** (spec.ground_gamma_db / 10.0) * grazing_sin
        area = r * self._az_integral_rad * self._range_integral_m
        ground = self.k_counts * sigma0 * area * self._elevation_two_way_lookup(el) / r**4
        return mean + np.where(on_ground, ground, 0.0)

    def distributed_field(
        self, mean_power: float | NDArray[np.floating], rng: np.random.Generator
    ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """Real and imaginary parts (A, B) of a complex Gaussian field with the given mean power.

        White noise is filtered by the range window (as a real receiver's noise passes the same
        FFT window) and by an AR(1) from row to row; float32 keeps it cheap.
        """
        from scipy.ndimage import convolve1d

        mean_power = np.asarray(mean_power, dtype=np.float32)
        A, B = self.spec.num_azimuths, self.spec.num_bins
        w = rng.standard_normal((A, 2, B), dtype=np.float32)
        w = convolve1d(w, self._noise_kernel.astype(np.float32), axis=2, mode="wrap")
        a = self.spec.noise_azimuth_correlation
        if a > 0:
            # AR(1) along the turn, y_n = x_n + a y_(n-1), by the doubling scan (y += a^k y shifted
            # by k, k = 1, 2, 4, 8): exact for the first 16 terms, a^16 is negligible; whole-array
            # steps are far cheaper than a loop over rows or a strided filter.
            k = 1
            while k < 16:
                w[k:] += np.float32(a**k) * w[:-k]
                k *= 2
            w *= np.float32(np.sqrt(1.0 - a * a))
        scale = np.sqrt(np.float32(0.5) * mean_power)
        return w[:, 0] * scale, w[:, 1] * scale
