"""Navtech CIR/CTS-class FMCW scanning radar: polar power scans from point scatterers and noise.

Per azimuth row a (400 per 0.25 s turn, each at its own time, so a scan taken while moving is
distorted) the radar sits at T_scene_radar(t_a) and looks along the row's encoder azimuth.
Every point scatterer j within `azimuth_window_deg` of the row adds the complex amplitude

    A = sqrt(K * sigma_j * g_az(daz)^2 * g_el(el)^2 / r^4) * exp(i (4 pi r / lambda + phi_j))

(radar equation: received power ~ sigma G^2 / r^4, two-way antenna pattern g one-way power
gain, K set by `reference_level_db`: the power of 1 m^2 at 10 m on boresight), spread over the
range bins by the range point-spread function of the sweep (a Hann-windowed FFT: main lobe
1.44 c/2B wide at -3 dB, sidelobes -31 dB; the 0.0438 m bins oversample it). Only cells near
scatterers get the PSF; everywhere else is noise. Distributed returns are complex Gaussian with
a mean power map: receiver noise (`noise_mean_counts`, fitted to the empty cells of a real
Oxford scan), transmitter leakage at short range, and constant-gamma ground clutter seen through
the elevation pattern; the noise is new in every scan, the clutter speckle is fixed for a radar
pose (seeded by it), as a static radar sees it. The noise is filtered by the same range window (so it is correlated in
range as a real scan's is) and correlated row to row (AR(1), `noise_azimuth_correlation`).

Output encoding (what a Navtech sends): power P in counts, an integer n = round(P), then
uint8 v = round(20 log10 n) clipped to 0..255, i.e. 10 log10 of power in half-dB steps,
saturating at 127.5 dB. The real Oxford scans take exactly these values (0, 6, 9, 12, 14, 15,
17, ...: 20 log10 of 1, 2, 3, 4, 5, 6, 7).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import cast

import numpy as np
from numpy.typing import NDArray

from radcal.antenna import pattern_gain
from radcal.geometry import invert_transform, wrap_angle
from radcal.sim.presets import RadarModelSpec
from radcal.sim.radar_clutter import DistributedReturns
from radcal.sim.radar_signal import navtech_decode_db, navtech_encode, range_psf  # noqa: F401  (public here before the split)
from radcal.sim.scene import Scene
from radcal.sim.targets import SPEED_OF_LIGHT_M_S, reflector_rcs_m2
from radcal.types import RadarScan

FloatArray = NDArray[np.float64]


# --- the simulator -------------------------------------------------------------------------------


@dataclass
class PointReturns:
    """Coherent point returns of one scan: row, range (m), complex amplitude (sqrt counts)."""

    row: NDArray[np.int64]
    range_m: FloatArray
    amplitude: NDArray[np.complex128]


class RadarSimulator(DistributedReturns):
    """Simulates scans of one scene. T_lidar_radar is the true mount (inverse of T_radar_lidar)."""

    def __init__(
        self,
        scene: Scene,
        spec: RadarModelSpec,
        T_lidar_radar: FloatArray,
        *,
        include_clutter: bool = True,
        static_seed: int = 0,
        static_speckle: bool = True,
    ) -> None:
        self.scene = scene
        self.static_seed = int(static_seed)  # seeds the speckle of distributed clutter, per radar pose
        # False: draw clutter and noise as one field per scan (half the cost; for one scan per pose)
        self.static_speckle = static_speckle
        self.spec = spec
        self.T_lidar_radar = np.asarray(T_lidar_radar, dtype=float)
        self.wavelength_m = SPEED_OF_LIGHT_M_S / spec.frequency_hz
        self.native_res_m = SPEED_OF_LIGHT_M_S / (2.0 * spec.sweep_bandwidth_hz)
        self.k_counts = 10.0 ** (spec.reference_level_db / 10.0) * 10.0**4  # 1 m^2 at 10 m
        A = spec.num_azimuths
        step = spec.encoder_size // A if spec.encoder_size % A == 0 else spec.encoder_size / A
        self.encoder = np.round(np.arange(A) * step).astype(np.int64) % spec.encoder_size
        from radcal.io.radar_png import azimuth_from_encoder

        self.row_azimuth = azimuth_from_encoder(self.encoder, spec.encoder_size, "cw")
        self.range_m = (np.arange(spec.num_bins) + 0.5) * spec.range_resolution_m
        s = scene.scatterers
        self.clutter = s if include_clutter else None
        self._noise_kernel = self._make_noise_kernel()
        self._mean_cache: tuple[bytes, FloatArray] | None = None
        self._static_field_cache: tuple[bytes, tuple[NDArray[np.float32], NDArray[np.float32]]] | None = None
        # any held-out physics on: targets go through radcal.sim.target_returns (else the home model)
        self.held_out_physics = (spec.rcs_model != "lobes" or spec.ground.kind != "none" or spec.target_gain_spread_db > 0
                                 or spec.artefacts.occlusion_loss_db > 0)  # fmt: skip
        self._occlusion = None
        if spec.artefacts.occlusion_loss_db > 0:
            from radcal.sim.radar_artefacts import RadarOcclusion

            self._occlusion = RadarOcclusion(scene)
        if self.held_out_physics and spec.multipath:
            from radcal.errors import ConfigError

            raise ConfigError("radar.multipath (a constant ground coefficient) cannot be combined with the held-out "
                              "physics; use radar.ground.kind=two_ray for the ground bounce")
        self._min_power = 1e-2 * spec.noise_mean_counts  # 20 dB under the noise: not worth the PSF
        # Effective area factors of distributed clutter: azimuth integral of the two-way pattern and
        # range integral of the squared PSF, for the expected power of a cell.
        th = np.radians(np.linspace(-20, 20, 4001))
        self._az_integral_rad = float(np.trapezoid(pattern_gain(spec.azimuth_pattern, th) ** 2, th))
        x = np.linspace(-40, 40, 8001)
        self._range_integral_m = float(np.trapezoid(range_psf(x, spec.window) ** 2, x)) * self.native_res_m

    # poses and timing ------------------------------------------------------------------------

    def row_times_s(self, t0_s: float) -> FloatArray:
        return t0_s + np.arange(self.spec.num_azimuths) * self.spec.rotation_period_s / self.spec.num_azimuths

    def row_poses(self, t0_s: float) -> FloatArray:
        """(A, 4, 4) T_scene_radar at each row's time."""
        return self.scene.trajectory.T_scene_lidar(self.row_times_s(t0_s)) @ self.T_lidar_radar

    # coherent point returns --------------------------------------------------------------------

    def _candidate_pairs(
        self, xyz_scene: FloatArray, T_rows: FloatArray, peak_power: FloatArray | None = None
    ) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """(row, scatterer) pairs near each scatterer's azimuth (mid-scan pose).

        With peak_power (power on azimuth boresight), a scatterer only gets the rows where its
        azimuth sidelobes can still rise above `min_power`: the window shrinks to the main lobe
        for weak clutter, which is most of it.
        """
        spec = self.spec
        A = spec.num_azimuths
        T_mid_inv = invert_transform(T_rows[A // 2])
        p = xyz_scene @ T_mid_inv[:3, :3].T + T_mid_inv[:3, 3]
        az = np.arctan2(p[:, 1], p[:, 0])
        # Row azimuths decrease (cw): row a looks at -2 pi a / A.
        row_f = np.mod(-az / (2.0 * np.pi) * A, A)
        w_max = int(np.ceil(spec.azimuth_window_deg / (360.0 / A))) + 1
        if peak_power is None:
            w = np.full(len(xyz_scene), w_max)
        else:
            # envelope[k]: the largest two-way azimuth gain at k or more rows off the scatterer
            # (one row of slack for motion within the scan and rounding)
            off = np.radians((np.arange(w_max + 1) - 1.5).clip(0) * 360.0 / A)
            g2 = pattern_gain(spec.azimuth_pattern, off) ** 2
            envelope = np.maximum.accumulate(g2[::-1])[::-1]
            w = np.sum(envelope[None, :] * peak_power[:, None] > self._min_power, axis=1)
        w = np.minimum(w, w_max)
        counts = 2 * w + 1
        j = np.repeat(np.arange(len(xyz_scene)), counts)
        start = np.repeat(np.cumsum(counts) - counts, counts)
        offsets = np.arange(len(j)) - start - np.repeat(w, counts)
        rows = (np.round(row_f).astype(np.int64)[j] + offsets) % A
        return rows, j

    def _legs(self, T_rows: FloatArray, rows: NDArray[np.int64], xyz: FloatArray) -> dict[str, FloatArray]:
        """Per pair: range, azimuth offset from the row's boresight, elevation, unit vector to radar (scene)."""
        R = T_rows[rows, :3, :3]
        d_scene = xyz - T_rows[rows, :3, 3]
        # R^T (x - o), written out: einsum over (n, 3, 3) is several times slower
        p = np.stack([R[:, 0, i] * d_scene[:, 0] + R[:, 1, i] * d_scene[:, 1] + R[:, 2, i] * d_scene[:, 2] for i in range(3)], 1)
        rng_m = np.linalg.norm(p, axis=1)
        az = np.arctan2(p[:, 1], p[:, 0])
        el = np.arcsin(np.clip(p[:, 2] / np.maximum(rng_m, 1e-9), -1.0, 1.0))
        return {
            "range": rng_m,
            "daz": wrap_angle(az - self.row_azimuth[rows]),
            "el": el,
            "to_radar": -d_scene / np.maximum(rng_m, 1e-9)[:, None],
        }

    def azimuth_two_way(self, daz_rad: FloatArray) -> FloatArray:
        """Two-way azimuth gain of a row at daz off its boresight.

        With `azimuth_smear` the antenna turns one row step while the row is measured, so the
        gain is the pattern averaged over that step (three points at -1/3, 0, +1/3 of it).
        """
        spec = self.spec
        if not spec.azimuth_smear:
            return pattern_gain(spec.azimuth_pattern, daz_rad) ** 2
        step = 2.0 * np.pi / spec.num_azimuths
        return cast(FloatArray, sum(pattern_gain(spec.azimuth_pattern, daz_rad + f * step) ** 2 for f in (-1 / 3, 0.0, 1 / 3)) / 3.0)

    def point_returns(self, T_rows: FloatArray, *, targets: bool = True) -> PointReturns:
        """Every coherent return of one scan (rows posed by T_rows)."""
        out_rows, out_range, out_amp = [], [], []
        min_power = self._min_power

        def emit(rows, range_m, power, phase):
            keep = power > min_power
            out_rows.append(rows[keep])
            out_range.append(range_m[keep])
            out_amp.append(np.sqrt(power[keep]) * np.exp(1j * phase[keep]))

        c = self.clutter
        if c is not None and len(c.xyz):
            emit(*self._clutter_returns(T_rows))
        if targets and len(self.scene.T_scene_target) and self.held_out_physics:
            from radcal.sim.target_returns import target_returns

            for rows, range_m, power, phase in target_returns(self, T_rows):
                emit(rows, range_m, power, phase)
        elif targets and len(self.scene.T_scene_target):
            for rows, range_m, power, phase in self._home_target_returns(T_rows):
                emit(rows, range_m, power, phase)

        return PointReturns(
            np.concatenate(out_rows) if out_rows else np.zeros(0, np.int64),
            np.concatenate(out_range) if out_range else np.zeros(0),
            np.concatenate(out_amp) if out_amp else np.zeros(0, np.complex128),
        )

    def _clutter_returns(self, T_rows: FloatArray) -> tuple[NDArray[np.int64], FloatArray, FloatArray, FloatArray]:
        """(rows, range_m, power, phase) of the point clutter (self.clutter, not empty)."""
        spec = self.spec
        c = self.clutter
        assert c is not None
        T_mid = invert_transform(T_rows[self.spec.num_azimuths // 2])
        p_mid = c.xyz @ T_mid[:3, :3].T + T_mid[:3, 3]
        r_mid = np.linalg.norm(p_mid, axis=1)
        el_mid = np.arcsin(np.clip(p_mid[:, 2] / np.maximum(r_mid, 1e-9), -1, 1))
        peak = self.k_counts * c.rcs_m2 * pattern_gain(spec.elevation_pattern, el_mid) ** 2 / np.maximum(r_mid - 0.5, 0.5) ** 4
        rows, j = self._candidate_pairs(c.xyz, T_rows, peak * 1.5)
        leg = self._legs(T_rows, rows, c.xyz[j])
        facing = np.einsum("ni,ni->n", c.normal[j], leg["to_radar"])
        omni = np.all(c.normal[j] == 0.0, axis=1)
        rcs = c.rcs_m2[j] * np.where(omni, 1.0, np.clip(facing, 0.0, None) ** 2)
        g2 = self.azimuth_two_way(leg["daz"]) * pattern_gain(spec.elevation_pattern, leg["el"]) ** 2
        power = self.k_counts * rcs * g2 / np.maximum(leg["range"], 0.5) ** 4
        if self._occlusion is not None:
            power = power * self.occlusion_factor(T_rows, c.xyz)[j]
        return rows, leg["range"], power, 4.0 * np.pi * leg["range"] / self.wavelength_m + c.phase_rad[j]

    def _home_target_returns(self, T_rows: FloatArray) -> Iterator[tuple[NDArray[np.int64], FloatArray, FloatArray, FloatArray]]:
        """(rows, range_m, power, phase) of the reflectors by the home model, one per path (direct, ground bounces)."""
        spec = self.spec
        lam = self.wavelength_m
        T_t = self.scene.T_scene_target
        centres = T_t[:, :3, 3]
        rows, k = self._candidate_pairs(centres, T_rows)
        paths = [(centres, centres, 0)]
        if spec.multipath:
            image = centres * np.array([1.0, 1.0, -1.0])  # mirror in the ground z = 0
            paths += [(centres, image, 1), (image, centres, 1), (image, image, 2)]
        for out_pt, back_pt, bounces in paths:
            l1 = self._legs(T_rows, rows, out_pt[k])
            l2 = l1 if back_pt is out_pt else self._legs(T_rows, rows, back_pt[k])
            # Aspect of the reflector: the direction it is lit from (the real radar, or its image).
            view = np.einsum("nji,nj->ni", T_t[k, :3, :3], l1["to_radar"] * (np.array([1, 1, -1]) if out_pt is not centres else 1))
            rcs = reflector_rcs_m2(view, self.scene.circumradius_m, spec.frequency_hz, spec.rcs_floor_db, self.scene.target_kind)
            # both legs share the azimuth (the ground image lies under the target)
            g_el = pattern_gain(spec.elevation_pattern, l1["el"]) * pattern_gain(spec.elevation_pattern, l2["el"])
            g2 = self.azimuth_two_way(l1["daz"]) * g_el
            power = self.k_counts * rcs * g2 / np.maximum(l1["range"] * l2["range"], 0.25) ** 2
            power = power * spec.ground_reflection_coeff ** (2 * bounces)
            path_m = l1["range"] + l2["range"]
            yield rows, path_m / 2.0, power, 2.0 * np.pi * path_m / lam + np.pi * bounces

    def occlusion_factor(self, T_rows: FloatArray, xyz: FloatArray) -> FloatArray:
        """(N,) power factor of points seen from the mid-scan radar: 1, or the occlusion loss."""
        if self._occlusion is None:
            return np.ones(len(xyz))
        vis = self._occlusion.visible(T_rows[self.spec.num_azimuths // 2, :3, 3], xyz)
        return np.where(vis, 1.0, 10.0 ** (-self.spec.artefacts.occlusion_loss_db / 10.0))

    def accumulate(self, returns: PointReturns) -> NDArray[np.complex128]:
        """The coherent field (A, B): each return spread over range bins by the PSF."""
        spec = self.spec
        A, B = spec.num_azimuths, spec.num_bins
        field_re = np.zeros(A * B)
        field_im = np.zeros(A * B)
        if len(returns.row) == 0:
            return (field_re + 1j * field_im).reshape(A, B)
        res = spec.range_resolution_m
        scale = res / self.native_res_m  # native cells per output bin
        b = returns.range_m / res - 0.5  # fractional bin of each return
        snr = np.abs(returns.amplitude) ** 2 / spec.noise_mean_counts
        # Range sidelobes fall as 1/x^3 in amplitude (Hann), 1/x (rect): draw the PSF out to where
        # a sidelobe is 20 dB under the noise.
        power_law = 6.0 if spec.window == "hann" else 2.0
        x_max = np.clip((100.0 * np.maximum(snr, 1.0)) ** (1.0 / power_law), 2.0, spec.psf_max_half_width_native)
        half_bins = np.ceil(x_max / scale).astype(np.int64)
        buckets = 8 * np.ceil(half_bins / 8).astype(np.int64)  # a few widths, each one vectorised
        flats, vals = [], []
        for hw in np.unique(buckets):
            sel = np.flatnonzero(buckets == hw)
            offs = np.arange(-hw, hw + 1)
            idx = np.floor(b[sel]).astype(np.int64)[:, None] + offs[None, :]
            x = (idx - b[sel][:, None]) * scale
            val = self._psf_lookup(x) * returns.amplitude[sel][:, None]
            ok = (idx >= 0) & (idx < B)
            flats.append((returns.row[sel][:, None] * B + idx)[ok])
            vals.append(val[ok])
        flat = np.concatenate(flats)
        val = np.concatenate(vals)
        field_re = np.bincount(flat, weights=val.real, minlength=A * B)  # type: ignore[assignment]  # bincount with weights is float64
        field_im = np.bincount(flat, weights=val.imag, minlength=A * B)  # type: ignore[assignment]  # (as above)
        return (field_re + 1j * field_im).reshape(A, B)

    _PSF_STEPS = 512  # table samples per native cell: the table's error is far under the noise

    def _psf_lookup(self, x_native: FloatArray) -> FloatArray:
        """range_psf by table look-up (nearest of 512 samples per native cell), for speed."""
        if not hasattr(self, "_psf_table"):
            n = int(np.ceil(self.spec.psf_max_half_width_native + 2)) * self._PSF_STEPS
            self._psf_table = range_psf(np.arange(n + 1) / self._PSF_STEPS, self.spec.window)
        i = np.minimum(np.rint(np.abs(x_native) * self._PSF_STEPS).astype(np.int64), len(self._psf_table) - 1)
        return self._psf_table[i]

    # a whole scan ---------------------------------------------------------------------------------

    def power_counts(self, T_rows: FloatArray, rng: np.random.Generator, *, targets: bool = True) -> NDArray[np.float32]:
        """(A, B) received power in counts (before the uint8 encoding)."""
        coherent = self.accumulate(self.point_returns(T_rows, targets=targets))
        art = self.spec.artefacts
        noise: float | NDArray[np.float32] = np.float32(self.spec.noise_mean_counts)
        if art.noise_texture_db > 0:
            from radcal.sim.radar_artefacts import textured_noise_power

            noise = textured_noise_power(self.spec.noise_mean_counts, coherent.shape, art.noise_texture_db, rng)
        if self.static_speckle:
            re, im = self.distributed_field(noise, rng)  # receiver noise: new every scan
            static_re, static_im = self.static_clutter_field(T_rows)
            re += static_re
            im += static_im
        elif art.noise_texture_db > 0:
            re, im = self.distributed_field(noise + self.static_clutter_power(T_rows), rng)
        else:
            re, im = self.distributed_field(self.mean_clutter_power(T_rows), rng)
        re += coherent.real.astype(np.float32)
        im += coherent.imag.astype(np.float32)
        power = re * re + im * im
        if art.interference_rows_per_scan > 0:
            from radcal.sim.radar_artefacts import interference

            power = interference(power, self.spec.noise_mean_counts, art, rng)
        if art.saturation_db is not None:
            from radcal.sim.radar_artefacts import saturate

            power = saturate(power, art.saturation_db)
        return power

    def scan(self, t0_s: float, rng: np.random.Generator, epoch_us: int = 0) -> RadarScan:
        """The scan whose first row is measured at scene time t0_s; file times are epoch_us + scene time."""
        from radcal.io.radar_png import make_radar_scan

        spec = self.spec
        T_rows = self.row_poses(t0_s)
        power = navtech_encode(self.power_counts(T_rows, rng))
        t0_us = epoch_us + int(round(t0_s * 1e6))
        times_us = t0_us + np.round(np.arange(spec.num_azimuths) * spec.rotation_period_s / spec.num_azimuths * 1e6).astype(np.int64)
        return make_radar_scan(
            times_us, self.encoder, power, range_resolution_m=spec.range_resolution_m,
            encoder_size=spec.encoder_size, azimuth_direction="cw",
        )  # fmt: skip
