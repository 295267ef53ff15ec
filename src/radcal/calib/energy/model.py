"""The energy model, the one definition the solver uses: the parameter layout, the fit's constant
data, and `EnergyModel`, whose call gives the whitened residuals by part and their Jacobian
written out in numpy (docs/method.md gives the model; the tests check the Jacobian against torch
autograd and finite differences).

Shapes: K observations, V of them with a usable peak, P parameters (`EnergyLayout.size`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from scipy.special import expit

from radcal.calib.energy.peaks import PeakEnergies, aspect_azimuth
from radcal.config import EnergyConfig
from radcal.types import CalibrationProblem

LN10_10 = math.log(10.0) / 10.0
FOUR_LN2 = 4.0 * math.log(2.0)
TWO_WAY_GAUSS_DB = 20.0 * math.log10(math.e) * FOUR_LN2  # two-way Gaussian: -this (el/bw)^2 dB
FLOOR_INIT_DB = -45.0  # the learnt floor's start
SIDELOBE_CAP_DB = -6.0  # two-way: a uniform aperture's first sidelobe is -26.5 dB
SIDELOBE_CAP_HALFWIDTHS = 3.0  # where the cap holds, independent of beam_stiff_halfwidths (the ablation turns that off)
# Knots start no lower: one far under the floor has no gradient and stays there (docs/method.md)
KNOT_INIT_MIN_DB = FLOOR_INIT_DB + 5.0
RCS_ELEVATION_UNIT_DEG = 10.0  # the view elevation's scale in the RCS polynomial (targets are seen within +-15 deg)


@dataclass
class EnergyLayout:
    """Where each part of the parameter vector lives: extrinsic (rpy rad, xyz m), amplitudes (dB),
    beam knots (dB), floor (dB), RCS Fourier coefficients (dB), beam centre and width (Gaussian)."""

    num_groups: int
    num_knots: int
    rcs_order: int
    gaussian: bool
    knot_x0_deg: float
    knot_h_deg: float
    rcs_elevation_order: int = 0  # polynomial order of the RCS in the view's elevation (0: none)
    rcs_elevation_aspect_order: int = 0  # Fourier order in aspect of the RCS's slope in that elevation
    # a given elevation pattern's knots (radcal.calib.energy.given_pattern): the smoothness prior
    # then holds the correction to it smooth, and pattern_prior_db > 0 pulls each knot towards it
    pattern_knots_db: np.ndarray | None = None
    pattern_prior_db: float = 0.0

    @property
    def rcs_elevation_size(self) -> int:
        return self.rcs_elevation_order + 2 * self.rcs_elevation_aspect_order

    @property
    def sizes(self) -> dict[str, int]:
        return {
            "extrinsic": 6,
            "amplitude": self.num_groups,
            "knots": 0 if self.gaussian else self.num_knots,
            "gauss": 2 if self.gaussian else 0,
            "floor": 1,
            "rcs": 2 * self.rcs_order,
            "rcs_el": self.rcs_elevation_size,
        }

    def slices(self) -> dict[str, slice]:
        out, start = {}, 0
        for name, n in self.sizes.items():
            out[name] = slice(start, start + n)
            start += n
        return out

    @property
    def size(self) -> int:
        return sum(self.sizes.values())


def knot_smoothness_db(layout: EnergyLayout, cfg: EnergyConfig, half_beam_deg: float) -> np.ndarray:
    """(num_knots - 3,) prior std (dB) of each third difference of the knots: `beam_smoothness`
    outside the main lobe (sidelobes and nulls need the spline to bend there), the stiffer
    `beam_mainlobe_smoothness` over it (|el| within `beam_stiff_halfwidths` half-beams)."""
    centres = layout.knot_x0_deg + layout.knot_h_deg * (np.arange(layout.num_knots - 3) + 0.5)
    inner = np.abs(centres) <= cfg.beam_stiff_halfwidths * half_beam_deg
    return np.where(inner, min(cfg.beam_mainlobe_smoothness, cfg.beam_smoothness), cfg.beam_smoothness)


def outer_grid(grid_deg: np.ndarray, half_beam_deg: float) -> np.ndarray:
    """Beyond SIDELOBE_CAP_HALFWIDTHS half-beams no sidelobe may rise above SIDELOBE_CAP_DB: where
    the pattern is free to bend, a bump far out otherwise takes the peak's place and the anchor."""
    return np.abs(grid_deg) > SIDELOBE_CAP_HALFWIDTHS * half_beam_deg


@dataclass
class EnergyData:
    """Constant tensors of one fit."""

    p_lidar: torch.Tensor  # (K, 3)
    range_m: torch.Tensor  # (K,)
    azimuth_rad: torch.Tensor  # (K,)
    peak_db: torch.Tensor  # (K,) (0 where invalid)
    noise_db: torch.Tensor  # (K,)
    valid: torch.Tensor  # (V,) long: rows with a usable peak
    group: torch.Tensor  # (K,) long
    aspect_rad: torch.Tensor  # (K,)
    circumradius_m: float
    half_beam_deg: float
    view_elevation: torch.Tensor | None = None  # (K,) the view's elevation in the target frame, in RCS_ELEVATION_UNIT_DEG


@dataclass
class Weights:
    """Noise levels and the switches of one pass."""

    sigma_range_m: float
    sigma_azimuth_rad: float
    sigma_energy_db: float
    energy: bool = True
    ray: np.ndarray | None = None  # (K,) bool: observations the hinge applies to
    floor: bool = True
    rep_keep: np.ndarray | None = None  # (K,) bool: observations whose range/azimuth and energy terms count (None: all)


def make_energy_data(problem: CalibrationProblem, peaks: PeakEnergies, T_for_aspect: np.ndarray) -> EnergyData:
    f64 = torch.float64
    return EnergyData(
        p_lidar=torch.as_tensor(problem.T_lidar_target[:, :3, 3], dtype=f64),
        range_m=torch.as_tensor(problem.radar_range_m, dtype=f64),
        azimuth_rad=torch.as_tensor(problem.radar_azimuth_rad, dtype=f64),
        peak_db=torch.as_tensor(np.nan_to_num(peaks.peak_db), dtype=f64),
        noise_db=torch.as_tensor(np.nan_to_num(peaks.noise_db, nan=-100.0), dtype=f64),
        valid=torch.as_tensor(np.flatnonzero(peaks.valid)),
        group=torch.as_tensor(peaks.group),
        aspect_rad=torch.as_tensor(aspect_azimuth(problem, T_for_aspect), dtype=f64),
        circumradius_m=float(problem.circumradius_m),
        half_beam_deg=float(problem.elevation_beamwidth_deg) / 2.0,
        view_elevation=torch.as_tensor(view_elevation_deg(problem, T_for_aspect) / RCS_ELEVATION_UNIT_DEG, dtype=f64),
    )


def view_elevation_deg(problem: CalibrationProblem, T_radar_lidar: np.ndarray) -> np.ndarray:
    """(K,) elevation (deg) of the direction towards the radar in each target's frame, above the
    plane normal to the axis aspect_azimuth turns about (for reflectors hung alike: the target's
    horizon): a reflector's RCS changes with it too (the cups' lit area, the flashes)."""
    o_lidar = -T_radar_lidar[:3, :3].T @ T_radar_lidar[:3, 3]
    d = o_lidar[None] - problem.T_lidar_target[:, :3, 3]
    v = np.einsum("kji,kj->ki", problem.T_lidar_target[:, :3, :3], d)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    axis = np.linalg.eigh(v.T @ v)[1][:, 0]  # as aspect_azimuth's
    axis *= np.sign(axis[np.argmax(np.abs(axis))])  # a fixed sign: the learnt slope's meaning
    return np.degrees(np.arcsin(np.clip(v @ axis, -1.0, 1.0)))


def rcs_elevation_features(view_elevation: np.ndarray, aspect_rad: np.ndarray, order: int, aspect_order: int
                           ) -> np.ndarray:
    """(K, order + 2 aspect_order) the RCS's terms in the view's elevation u (scaled): u, u^2, ...,
    then u cos(m aspect), u sin(m aspect): a slope in u alone is a shift of the learnt beam, one
    that changes with the aspect (each cup's lit area) is not."""
    u = view_elevation[:, None]
    m = np.arange(1, aspect_order + 1)
    return np.concatenate([u ** np.arange(1, order + 1), u * np.cos(aspect_rad[:, None] * m),
                           u * np.sin(aspect_rad[:, None] * m)], 1)


def bspline_basis_np(x: np.ndarray, x0: float, h: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(K, n) cubic B-spline basis at x and its derivative in x (zero where x is clamped)."""
    u_raw = (x - x0) / h
    u = np.clip(u_raw, 0.0, n - 3 - 1e-9)
    inside = (u_raw >= 0.0) & (u_raw <= n - 3 - 1e-9)
    i = np.floor(u).astype(np.int64)
    t = u - i
    w = np.stack([(1 - t) ** 3 / 6, (3 * t**3 - 6 * t**2 + 4) / 6, (-3 * t**3 + 3 * t**2 + 3 * t + 1) / 6, t**3 / 6], -1)
    dw = np.stack([-((1 - t) ** 2) / 2, 1.5 * t**2 - 2 * t, -1.5 * t**2 + t + 0.5, t**2 / 2], -1) / h
    dw *= inside[:, None]
    B = np.zeros((len(x), n))
    dB = np.zeros((len(x), n))
    rows = np.repeat(np.arange(len(x)), 4)
    cols = (i[:, None] + np.arange(4)).reshape(-1)
    np.add.at(B, (rows, cols), w.reshape(-1))
    np.add.at(dB, (rows, cols), dw.reshape(-1))
    return B, dB


def rotation_and_derivatives(rpy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R = Rz Ry Rx and dR/d(roll, pitch, yaw) (3, 3, 3)."""
    cr, sr = np.cos(rpy[0]), np.sin(rpy[0])
    cp, sp = np.cos(rpy[1]), np.sin(rpy[1])
    cy, sy = np.cos(rpy[2]), np.sin(rpy[2])
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1.0]])
    dRx = np.array([[0, 0, 0], [0, -sr, -cr], [0, cr, -sr]])
    dRy = np.array([[-sp, 0, cp], [0, 0, 0], [-cp, 0, -sp]])
    dRz = np.array([[-sy, -cy, 0], [cy, -sy, 0], [0, 0, 0.0]])
    return Rz @ Ry @ Rx, np.stack([Rz @ Ry @ dRx, Rz @ dRy @ Rx, dRz @ Ry @ Rx])


class EnergyModel:
    """The model's whitened residuals and their Jacobian, written out in numpy: 50x faster than
    torch autodiff on problems this small (tests/calib/test_energy.py checks it against autograd on
    a torch transcription and against finite differences)."""

    def __init__(self, layout: EnergyLayout, data: EnergyData, cfg: EnergyConfig) -> None:
        self.layout, self.cfg = layout, cfg
        self.sl = layout.slices()
        self.p_l = data.p_lidar.numpy()
        self.r_meas = data.range_m.numpy()
        self.az_meas = data.azimuth_rad.numpy()
        self.y = data.peak_db.numpy()
        self.N = data.noise_db.numpy()
        self.valid = data.valid.numpy()
        self.group = data.group.numpy()
        self.aspect = data.aspect_rad.numpy()
        self.rc = data.circumradius_m
        self.half_beam = data.half_beam_deg
        if not layout.gaussian:
            hi = layout.knot_x0_deg + layout.knot_h_deg * (layout.num_knots - 3)
            self.grid = np.linspace(layout.knot_x0_deg, hi, 241)
            self.B_grid, _ = bspline_basis_np(self.grid, layout.knot_x0_deg, layout.knot_h_deg, layout.num_knots)
            n = layout.num_knots
            D = np.zeros((n - 3, n))
            for i in range(n - 3):
                D[i, i : i + 4] = [-1, 3, -3, 1]
            self.D3 = D
            self.d3_sigma = knot_smoothness_db(layout, cfg, self.half_beam)
            self.outer = outer_grid(self.grid, self.half_beam)
        m = np.arange(1, layout.rcs_order + 1)
        self.rcs_features = np.concatenate([np.cos(self.aspect[:, None] * m), np.sin(self.aspect[:, None] * m)], 1)
        if layout.rcs_elevation_size:
            assert data.view_elevation is not None
            self.rcs_el_features = rcs_elevation_features(data.view_elevation.numpy(), self.aspect,
                                                          layout.rcs_elevation_order, layout.rcs_elevation_aspect_order)

    def geometry(self, theta: np.ndarray) -> dict[str, np.ndarray]:
        """Every target centre's predicted "range" (K,) m, "az" (K,) rad, "el" (K,) deg, and their
        derivatives "d_range", "d_az", "d_el" (K, 6) in (roll, pitch, yaw, x, y, z)."""
        R, dR = rotation_and_derivatives(theta[:3])
        p = self.p_l @ R.T + theta[3:6]
        K = len(p)
        dp = np.zeros((K, 3, 6))  # dp / d(rpy, t)
        for i in range(3):
            dp[:, :, i] = self.p_l @ dR[i].T
        dp[:, :, 3:] = np.eye(3)
        rng = np.linalg.norm(p, axis=1)
        rho2 = p[:, 0] ** 2 + p[:, 1] ** 2
        s = p[:, 2] / rng
        d_rng = np.einsum("ki,kij->kj", p / rng[:, None], dp)
        d_az = np.einsum("ki,kij->kj", np.stack([-p[:, 1], p[:, 0], 0 * rho2], 1) / np.maximum(rho2, 1e-12)[:, None], dp)
        ds_dp = -p * (p[:, 2] / rng**3)[:, None]
        ds_dp[:, 2] += 1.0 / rng
        el = np.degrees(np.arcsin(s))
        # a centre straight above or below the radar (a guess far off) has no finite slope: kept finite, no warning
        d_el = np.degrees(np.einsum("ki,kij->kj", ds_dp, dp) / np.sqrt(np.maximum(1 - s**2, 1e-12))[:, None])
        return {"range": rng, "az": np.arctan2(p[:, 1], p[:, 0]), "el": el, "d_range": d_rng, "d_az": d_az, "d_el": d_el}

    def beam(self, theta: np.ndarray, el: np.ndarray, floor: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """G(el), dG/d(el), dG/d(beam parameters: knots or gauss, then floor) (K, P_beam + 1)."""
        L = self.layout
        if L.gaussian:
            c, lw = theta[self.sl["gauss"]]
            wdt = math.exp(lw)
            u = (el - c) / wdt
            M = -TWO_WAY_GAUSS_DB * u**2
            dM_del = -2 * TWO_WAY_GAUSS_DB * u / wdt
            dM_dp = np.stack([2 * TWO_WAY_GAUSS_DB * u / wdt, 2 * TWO_WAY_GAUSS_DB * u**2], 1)
        else:
            B, dB = bspline_basis_np(el, L.knot_x0_deg, L.knot_h_deg, L.num_knots)
            c = theta[self.sl["knots"]]
            M = B @ c
            dM_del = dB @ c
            dM_dp = B
        if not floor:
            return M, dM_del, np.concatenate([dM_dp, np.zeros((len(el), 1))], 1)
        F = theta[self.sl["floor"]][0]
        a = expit((M - F) * LN10_10)
        G = np.logaddexp(M * LN10_10, F * LN10_10) / LN10_10
        return G, a * dM_del, np.concatenate([a[:, None] * dM_dp, (1 - a)[:, None]], 1)

    def centre(self, theta: np.ndarray) -> tuple[float, np.ndarray]:
        """The beam's peak elevation and its gradient in the full parameter vector."""
        g = np.zeros(len(theta))
        if self.layout.gaussian:
            g[self.sl["gauss"].start] = 1.0
            return float(theta[self.sl["gauss"]][0]), g
        M = self.B_grid @ theta[self.sl["knots"]]
        sm = np.exp(5 * (M - M.max()))
        sm /= sm.sum()
        c = float(sm @ self.grid)
        g[self.sl["knots"]] = 5 * ((sm * self.grid) @ self.B_grid - c * (sm @ self.B_grid))
        return c, g

    def __call__(self, theta: np.ndarray, w: Weights) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """Whitened residuals by part and their Jacobians (rows, P), theta (P,): "rep" (2K: range,
        then azimuth), with w.energy also "energy" (V), "ray" (the hinge's observations) and "prior"."""
        P = len(theta)
        g = self.geometry(theta)
        K = len(g["range"])
        dr = self.r_meas - g["range"]
        daz = np.angle(np.exp(1j * (self.az_meas - g["az"])))
        J_rep = np.zeros((2 * K, P))
        J_rep[:K, :6] = -g["d_range"] / w.sigma_range_m
        J_rep[K:, :6] = -g["d_az"] / w.sigma_azimuth_rad
        res = {"rep": np.concatenate([dr / w.sigma_range_m, daz / w.sigma_azimuth_rad])}
        if w.rep_keep is not None:  # a peak the learnt beam says is not the reflector's (outside_beam.py)
            keep = np.tile(w.rep_keep, 2).astype(float)
            res["rep"] = res["rep"] * keep
            J_rep *= keep[:, None]
        jac = {"rep": J_rep}
        if not w.energy:
            return res, jac
        res["energy"], jac["energy"] = self._energy(theta, g, w)
        if w.ray is not None and w.ray.any():
            res["ray"], jac["ray"] = self._ray(theta, g, w.ray)
        res["prior"], jac["prior"] = self._priors(theta)
        return res, jac

    def _energy(self, theta: np.ndarray, g: dict[str, np.ndarray], w: Weights) -> tuple[np.ndarray, np.ndarray]:
        """(V,) whitened peak-power residuals and their (V, P) Jacobian."""
        L, sl, cfg = self.layout, self.sl, self.cfg
        P = len(theta)
        v = self.valid
        el, rng = g["el"][v], g["range"][v]
        G, dG_del, dG_dbeam = self.beam(theta, el, w.floor)
        s = theta[sl["amplitude"]][self.group[v]] - 10 * cfg.range_exponent * np.log10(rng) + G
        if L.rcs_order:
            s = s + self.rcs_features[v] @ theta[sl["rcs"]]
        if L.rcs_elevation_size:
            s = s + self.rcs_el_features[v] @ theta[sl["rcs_el"]]
        N = self.N[v]
        b = expit((s - N) * LN10_10)
        pred = np.logaddexp(s * LN10_10, N * LN10_10) / LN10_10
        ds = np.zeros((len(el), P))
        ds[:, :6] = (-10 * cfg.range_exponent / (rng * math.log(10)))[:, None] * g["d_range"][v] + dG_del[:, None] * g["d_el"][v]
        ds[np.arange(len(el)), sl["amplitude"].start + self.group[v]] = 1.0
        beam_sl = sl["gauss"] if L.gaussian else sl["knots"]
        ds[:, beam_sl] = dG_dbeam[:, :-1]
        ds[:, sl["floor"]] = dG_dbeam[:, -1:]
        if L.rcs_order:
            ds[:, sl["rcs"]] = self.rcs_features[v]
        if L.rcs_elevation_size:
            ds[:, sl["rcs_el"]] = self.rcs_el_features[v]
        r_e, J_e = (self.y[v] - pred) / w.sigma_energy_db, -(b / w.sigma_energy_db)[:, None] * ds
        if w.rep_keep is not None:  # the stand's power, not the reflector's seen down the beam's skirt
            m = w.rep_keep[v].astype(float)
            r_e, J_e = r_e * m, J_e * m[:, None]
        return r_e, J_e

    def _ray(self, theta: np.ndarray, g: dict[str, np.ndarray], ray: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The beam-aware ray hinge of the observations in ray (K,) bool, in 0.05 deg, and its Jacobian."""
        P = len(theta)
        idx = np.flatnonzero(ray)
        c, dc = self.centre(theta)
        R_ = g["range"][idx]
        q = np.clip(self.rc / R_, 0, 1 - 1e-12)
        bound = self.half_beam + np.degrees(np.arcsin(q))
        dbound = np.degrees(-self.rc / (R_**2 * np.sqrt(1 - q**2)))[:, None] * g["d_range"][idx]
        off = g["el"][idx] - c
        h = np.abs(off) - bound
        on = h > 0
        Jr = np.zeros((len(idx), P))
        Jr[:, :6] = np.sign(off)[:, None] * g["d_el"][idx] - dbound
        Jr -= np.sign(off)[:, None] * dc[None, :]
        return np.where(on, h, 0.0) / 0.05, Jr * (on / 0.05)[:, None]

    def _priors(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The priors as residuals: knots' third differences, the 0 dB anchor, the sidelobe cap
        (spline beams), the RCS coefficients, the floor; and their Jacobian."""
        L, sl, cfg = self.layout, self.sl, self.cfg
        P = len(theta)
        pr, pj = [], []
        if not L.gaussian:
            c_k = theta[sl["knots"]]
            c_0 = 0.0 if L.pattern_knots_db is None else L.pattern_knots_db
            pr.append(self.D3 @ (c_k - c_0) / self.d3_sigma)
            J = np.zeros((self.D3.shape[0], P))
            J[:, sl["knots"]] = self.D3 / self.d3_sigma[:, None]
            pj.append(J)
            M = self.B_grid @ c_k
            m0 = M.max()
            sm = np.exp(5 * (M - m0))
            pr.append(np.array([(m0 + np.log(sm.sum()) / 5) / 0.01]))
            J = np.zeros((1, P))
            J[0, sl["knots"]] = (sm / sm.sum()) @ self.B_grid / 0.01
            pj.append(J)
            over = M[self.outer] - SIDELOBE_CAP_DB
            pr.append(np.maximum(over, 0.0) / 0.1)
            J = np.zeros((int(self.outer.sum()), P))
            J[:, sl["knots"]] = (over > 0)[:, None] * self.B_grid[self.outer] / 0.1
            pj.append(J)
        if not L.gaussian and L.pattern_knots_db is not None and L.pattern_prior_db > 0:
            pr.append((c_k - L.pattern_knots_db) / L.pattern_prior_db)
            J = np.zeros((L.num_knots, P))
            J[:, sl["knots"]] = np.eye(L.num_knots) / L.pattern_prior_db
            pj.append(J)
        if L.rcs_order:
            pr.append(theta[sl["rcs"]] / cfg.rcs_prior_db)
            J = np.zeros((2 * L.rcs_order, P))
            J[:, sl["rcs"]] = np.eye(2 * L.rcs_order) / cfg.rcs_prior_db
            pj.append(J)
        if L.rcs_elevation_size:
            pr.append(theta[sl["rcs_el"]] / cfg.rcs_elevation_prior_db)
            J = np.zeros((L.rcs_elevation_size, P))
            J[:, sl["rcs_el"]] = np.eye(L.rcs_elevation_size) / cfg.rcs_elevation_prior_db
            pj.append(J)
        pr.append((theta[sl["floor"]] + 45.0) / 15.0)
        J = np.zeros((1, P))
        J[0, sl["floor"]] = 1 / 15.0
        pj.append(J)
        return np.concatenate(pr), np.concatenate(pj)
