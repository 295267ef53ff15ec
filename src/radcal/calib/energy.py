"""The `energy` configuration: reprojection fitted jointly with a structured model of each
observation's received power, whose physics is fixed and whose shapes are learnt.

For observation k (target centre p_k = R p_lidar_k + t in the radar frame, range R_k, elevation
el_k = asin(p_k,z / R_k)) its peak power in dB is modelled as

    P_k = combine(A_g(k) - 10 n log10 R_k + G(el_k) + S(phi_k), N_k)

- A_g: a per-target amplitude (each physical reflector, i.e. each (scene, target), its own);
- n = 4: the radar equation's range law;
- G: the radar's two-way elevation pattern in dB, learnt: a cubic B-spline M(el) on knots
  `beam_knot_spacing_deg` apart (a P-spline: its third differences have a Gaussian prior, so a
  parabola in dB, i.e. a Gaussian beam, costs nothing and everything else is allowed as the data
  asks; stiff over the main lobe, loose outside it where sidelobes and nulls are, and no sidelobe
  above -6 dB), combined with a learnt sidelobe floor F: G = 10 log10(10^(M/10) + 10^(F/10)), anchored
  so that its peak is 0 dB (the amplitudes carry the level). Its centre is free: a beam tilted
  off the radar's mechanical plane is a constant elevation offset, which a rotation (sinusoidal
  in azimuth) and a height (1/R) cannot mimic, so it does not leak into the extrinsic;
- S: the reflector's RCS against aspect, a Fourier series in the aspect azimuth phi_k (the view
  direction in the target's frame, about the axis normal to all views: the target's vertical),
  with a Gaussian prior on every coefficient (smooth and small);
- combine(s, N) = 10 log10(10^(s/10) + 10^(N/10)) with N_k the local noise level read from the
  observation's own cells: a target seen weakly through sidelobes sinks into the noise.

The peak P_k is read from the observation's cells nearest its measured centre (not from the
whole sample radius, where other scatterers may be stronger), refined by a parabola in dB over
the neighbouring azimuth rows and range bins: the cell grid samples a 1.8 degree beam every 0.9
degree, which alone loses up to 1.5 dB at random; the parabola is exact for a Gaussian response
in dB, so the azimuth and range responses need no model of their own.

Fit: robust non-linear least squares (scipy's trust-region reflective, Jacobian by torch
autodiff) over the extrinsic and every nuisance at once. Residuals are whitened by noise levels
estimated from the residuals themselves (range, azimuth, energy; re-estimated over `passes`),
so the weights are those of the measurement model (radcal.calib.crb uses the same model). The
energy residuals go through a Cauchy loss: observations seen through sidelobes and clutter inside
the sample radius are far from any smooth pattern and must not pull the fit.

Beam-aware ray hinge: a target that the energy places in the main lobe (fitted gain within
`mainlobe_db` of the peak) must have its centre within the half-beam plus its angular radius
asin(r / R_k) of the beam's centre; the paper's zero-width ray is the wrong bound (DESIGN.md).

Staging and guard: reprojection alone first (from the initial guess: a 3 degree pitch error
puts every target in the wrong part of the beam, and a beam learnt there is wrong); then the beam
is initialised from the data (a grid over centre and width of a Gaussian with floor against the
reprojection fit's elevations); then the joint fit. The result falls back to the reprojection fit,
with the reason in the warnings, when the problem has no samples, too few observations lie in the
main lobe, the energy does not follow the model (robust std above `max_energy_std_db`), the energy
fit contradicts the reprojection (chi-square of the difference under the reprojection covariance
above `max_consistency_chi2`), or the energy adds no information (roll, pitch and z std not
`min_information_gain` times smaller than reprojection's). That threshold is 1.2, not more:
reprojection's curvature std is itself optimistic (its 95% intervals cover 0.73 of the time on
the paper preset), so a modest ratio already means real information. Measured: on `make demo`'s
99 observations the gain was 1.44; at the former 1.5 the result fell back to reprojection, 0.21 /
0.29 deg off in roll / pitch and 0.95 cm in z, while the energy fit was 0.05 / 0.01 deg and
0.19 cm; on the 35 benchmark problems (paper and six variants, 5 seeds) 1.2 and 1.5 decide the
same everywhere.

Decided by measurement (benchmarks/bench_energy.py, BENCHMARKS.md "energy"):
- on the tests' generator (~100 observations) staging and the floor are what the fit cannot do
  without (without staging pitch is 2.8 deg off on one seed, without the floor z 10 cm); on the
  paper preset (~250) the learnt shape (z worst 1.5 cm as a Gaussian), the sidelobes (3.3 cm)
  and robustness matter most; the RCS model halves the energy residual where clutter is low
  (1.4 to 0.7 dB on the tests' generator) and takes z from 0.50 to 0.35 cm median on the paper
  preset (BENCHMARKS.md, ablation);
- the reprojection residuals of simulate_problem are heavy-tailed (16-31 of ~250 centres more
  than 6 cm off): Cauchy at 1.5 std (`rep_robust_scale`) beat 3.0 and 1.0 over 20 problems;
- the consistency guard's threshold is 200, not a 99.9% quantile: reprojection's own model
  errors on simulated data reach a chi-square of ~50 where the energy fit is right;
- the learnt pattern must bend outside the main lobe and start where its gradient lives: with
  the third differences' prior at 0.3 dB everywhere and the knots started at -80 dB (under the
  floor), a sinc beam's -26 dB sidelobes were fitted as floor (energy residual std 4.2 dB, z
  median 0.68 cm, worst 1.44 cm on the paper preset, 5 seeds). Loose (3 dB) everywhere, from
  -40 dB: 1.4 dB and 0.30 cm, but on weak geometry (every target at one range) the free main
  lobe skewed to absorb a 6 cm z error that its curvature put at 1.1 cm, and one height went
  2 deg wrong in pitch unflagged. So the main lobe (|el| within `beam_stiff_halfwidths` = 3
  half-beams) stays at 0.3 dB, the first joint pass is stiff everywhere (a pattern free to bend
  at once bends to the reprojection stage's pitch error), and sidelobes are capped at -6 dB (a
  bump far out otherwise took the peak's place). Measured, 20 problems (4 beams x 5 seeds): z
  median 0.18-0.39 cm on every beam (sinc 0.18, worst 0.59), roll/pitch/yaw/x/y as before; on
  the tests' generator (12 problems) as before except asymmetric pitch (worst 0.16 against 0.10);
  the weak-geometry cases are flagged or honest again (tests/calib/test_weak_geometry.py);
- the free beam centre (a tilted antenna) is what bounds z: its Cramer-Rao bound with a learnt
  beam is 2-4x the known-beam one (radcal.calib.crb).
- the Jacobian is written out in numpy (`_NumpyModel`, checked against torch autodiff in the
  tests): torch.func.jacfwd took 0.1 s per call on these 60-parameter problems, numpy 2 ms.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch
from scipy.special import expit

from radcal.calib import so3
from radcal.config import CalibConfig, EnergyConfig
from radcal.geometry import make_transform, transform_to_xyz_rpy
from radcal.types import PARAMETER_NAMES, CalibrationProblem, CalibrationResult, Uncertainty

log = logging.getLogger(__name__)

CONFIG_NAME = "energy"
_LN10_10 = math.log(10.0) / 10.0
_Z95 = 1.959963984540054
_FOUR_LN2 = 4.0 * math.log(2.0)
_TWO_WAY_GAUSS_DB = 20.0 * math.log10(math.e) * _FOUR_LN2  # two-way Gaussian: -this (el/bw)^2 dB
_FLOOR_INIT_DB = -45.0  # the learnt floor's start
_SIDELOBE_CAP_DB = -6.0  # two-way: a uniform aperture's first sidelobe is -26.5 dB
_SIDELOBE_CAP_HALFWIDTHS = 3.0  # where the cap holds, independent of beam_stiff_halfwidths (the ablation turns that off)
# The learnt pattern's knots start no lower than this: a knot far under the floor has no gradient
# (the floor hides it) and stays there, so sidelobes above the floor were never learnt. Measured
# (paper preset, sinc beam, 5 seeds): knots started at -80 dB fitted the -26 dB sidelobes as floor,
# energy residual std 4.2 dB, z median 0.68 cm; from -40 dB: 1.4 dB and 0.30 cm (-50 dB: 0.28 cm).
_KNOT_INIT_MIN_DB = _FLOOR_INIT_DB + 5.0


# --- the data: each observation's peak power ----------------------------------------------------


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


def extract_peaks(problem: CalibrationProblem, cfg: EnergyConfig) -> PeakEnergies:
    """Peak power (dB) of every observation from its cells near the measured centre."""
    K = problem.num_observations
    groups = {key: i for i, key in enumerate(sorted(set(zip(problem.scene, problem.target.tolist()))))}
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
    res = float(problem.range_resolution_m)
    order = np.argsort(problem.sample_obs_index, kind="stable")
    counts = np.bincount(problem.sample_obs_index, minlength=K)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    for k in range(K):
        idx = order[starts[k] : starts[k] + counts[k]]
        if len(idx) < 3:
            continue
        e_db = problem.sample_energy[idx] * cfg.db_per_unit
        noise[k] = float(np.percentile(e_db, 25))
        bins = np.rint(rng_all[idx] / res - 0.5).astype(np.int64)
        az = az_all[idx]
        ua = np.unique(np.round(az, 6))
        step = float(np.median(np.diff(ua))) if len(ua) > 1 else np.radians(0.9)
        rows = np.rint(np.angle(np.exp(1j * (az - problem.radar_azimuth_rad[k]))) / step).astype(np.int64)
        b0 = int(np.rint(problem.radar_range_m[k] / res - 0.5))
        near = (np.abs(rows) <= 1) & (np.abs(bins - b0) <= 3)
        if not near.any():
            continue
        j = np.flatnonzero(near)[np.argmax(e_db[near])]
        if problem.sample_energy[idx][j] >= cfg.saturation_units:
            continue  # clipped: its true power is unknown
        cell = {(int(r), int(b)): float(v) for r, b, v in zip(rows, bins, e_db)}
        r0, bb = int(rows[j]), int(bins[j])
        mid = float(e_db[j])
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


# --- the model ------------------------------------------------------------------------------------


def bspline_basis(x: torch.Tensor, x0: float, h: float, n_coef: int) -> torch.Tensor:
    """(..., n_coef) uniform cubic B-spline basis on knots x0 + h i; x clamped into the span."""
    u = ((x - x0) / h).clamp(0.0, n_coef - 3 - 1e-9)
    i = torch.floor(u)
    t = u - i
    w = torch.stack(
        [(1 - t) ** 3 / 6, (3 * t**3 - 6 * t**2 + 4) / 6, (-3 * t**3 + 3 * t**2 + 3 * t + 1) / 6, t**3 / 6], -1
    )
    cols = i.long()[..., None] + torch.arange(4)
    out = torch.zeros(*x.shape, n_coef, dtype=x.dtype)
    return out.scatter_add(-1, cols, w)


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

    @property
    def sizes(self) -> dict[str, int]:
        return {
            "extrinsic": 6,
            "amplitude": self.num_groups,
            "knots": 0 if self.gaussian else self.num_knots,
            "gauss": 2 if self.gaussian else 0,
            "floor": 1,
            "rcs": 2 * self.rcs_order,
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


def _outer_grid(grid_deg: np.ndarray, half_beam_deg: float) -> np.ndarray:
    """Beyond _SIDELOBE_CAP_HALFWIDTHS half-beams no sidelobe may rise above _SIDELOBE_CAP_DB: where
    the pattern is free to bend, a bump far out otherwise takes the peak's place and the anchor."""
    return np.abs(grid_deg) > _SIDELOBE_CAP_HALFWIDTHS * half_beam_deg


def beam_gain_db(theta: torch.Tensor, layout: EnergyLayout, el_deg: torch.Tensor, floor: bool = True) -> torch.Tensor:
    """G(el) in dB (two-way, peak about 0) at elevations el_deg, with and without its floor."""
    sl = layout.slices()
    if layout.gaussian:
        centre, log_w = theta[sl["gauss"]][0], theta[sl["gauss"]][1]
        main = -_TWO_WAY_GAUSS_DB * ((el_deg - centre) / torch.exp(log_w)) ** 2
    else:
        B = bspline_basis(el_deg, layout.knot_x0_deg, layout.knot_h_deg, layout.num_knots)
        main = B @ theta[sl["knots"]]
    if not floor:
        return main
    F = theta[sl["floor"]][0]
    return torch.logaddexp(main * _LN10_10, F * _LN10_10) / _LN10_10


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


@dataclass
class Weights:
    """Noise levels and the switches of one pass."""

    sigma_range_m: float
    sigma_azimuth_rad: float
    sigma_energy_db: float
    energy: bool = True
    ray: np.ndarray | None = None  # (K,) bool: observations the hinge applies to
    floor: bool = True


def geometry(theta: torch.Tensor, data: EnergyData) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(K,) predicted range (m), azimuth (rad) and elevation (deg) of every target centre."""
    R = so3.euler_to_matrix(theta[:3])
    p = data.p_lidar @ R.T + theta[3:6]
    rng = torch.linalg.norm(p, dim=-1)
    return rng, torch.atan2(p[:, 1], p[:, 0]), torch.rad2deg(torch.asin(p[:, 2] / rng))


def predicted_peak_db(theta: torch.Tensor, layout: EnergyLayout, data: EnergyData, cfg: EnergyConfig,
                      floor: bool = True) -> torch.Tensor:
    """(K,) the model's peak power of every observation (dB)."""
    sl = layout.slices()
    rng, _, el = geometry(theta, data)
    s = theta[sl["amplitude"]][data.group] - 10.0 * cfg.range_exponent * torch.log10(rng)
    s = s + beam_gain_db(theta, layout, el, floor)
    if layout.rcs_order:
        m = torch.arange(1, layout.rcs_order + 1, dtype=theta.dtype)
        ang = data.aspect_rad[:, None] * m
        c = theta[sl["rcs"]]
        s = s + torch.cos(ang) @ c[: layout.rcs_order] + torch.sin(ang) @ c[layout.rcs_order :]
    return torch.logaddexp(s * _LN10_10, data.noise_db * _LN10_10) / _LN10_10


def residuals(theta: torch.Tensor, layout: EnergyLayout, data: EnergyData, cfg: EnergyConfig, w: Weights
              ) -> dict[str, torch.Tensor]:
    """Whitened residuals by part: rep (2K), energy (valid K), ray hinge, and the priors."""
    sl = layout.slices()
    rng, az, el = geometry(theta, data)
    out = {
        "rep": torch.cat([(data.range_m - rng) / w.sigma_range_m,
                          torch.atan2(torch.sin(data.azimuth_rad - az), torch.cos(data.azimuth_rad - az)) / w.sigma_azimuth_rad])
    }
    if not w.energy:
        return out
    pred = predicted_peak_db(theta, layout, data, cfg, w.floor)
    out["energy"] = (data.peak_db - pred)[data.valid] / w.sigma_energy_db
    if w.ray is not None and w.ray.any():
        centre = beam_centre_deg(theta, layout)
        bound = data.half_beam_deg + torch.rad2deg(torch.asin(torch.clamp(data.circumradius_m / rng, max=1.0)))
        hinge = torch.relu((el - centre).abs() - bound)
        out["ray"] = hinge[torch.as_tensor(np.flatnonzero(w.ray))] / 0.05  # degrees: a hard, one-sided bound
    prior = []
    if not layout.gaussian:
        c = theta[sl["knots"]]
        d3 = c[3:] - 3 * c[2:-1] + 3 * c[1:-2] - c[:-3]
        prior.append(d3 / torch.as_tensor(knot_smoothness_db(layout, cfg, data.half_beam_deg),
                                          dtype=theta.dtype))
        # the anchor: the pattern's peak is 0 dB (the amplitudes carry the level)
        grid = torch.linspace(layout.knot_x0_deg, layout.knot_x0_deg + layout.knot_h_deg * (layout.num_knots - 3), 241,
                              dtype=theta.dtype)
        main = beam_gain_db(theta, layout, grid, floor=False)
        prior.append((torch.logsumexp(main * 5.0, 0) / 5.0)[None] / 0.01)
        outer = torch.as_tensor(_outer_grid(grid.numpy(), data.half_beam_deg))
        prior.append(torch.relu(main[outer] - _SIDELOBE_CAP_DB) / 0.1)
    if layout.rcs_order:
        prior.append(theta[sl["rcs"]] / cfg.rcs_prior_db)
    prior.append((theta[sl["floor"]] + 45.0) / 15.0)  # a weak prior: floors are -30 to -60 dB two-way
    out["prior"] = torch.cat(prior)
    return out


def beam_centre_deg(theta: torch.Tensor, layout: EnergyLayout) -> torch.Tensor:
    """Elevation (deg) of the learnt pattern's peak (a soft argmax over a fine grid)."""
    if layout.gaussian:
        return theta[layout.slices()["gauss"]][0]
    grid = torch.linspace(layout.knot_x0_deg, layout.knot_x0_deg + layout.knot_h_deg * (layout.num_knots - 3), 241,
                          dtype=theta.dtype)
    main = beam_gain_db(theta, layout, grid, floor=False)
    return (torch.softmax(main * 5.0, 0) * grid).sum()


# --- the fit ---------------------------------------------------------------------------------------


def _rho(kind: str, z: np.ndarray) -> np.ndarray:
    """scipy's (rho, rho', rho'') of squared residuals z for a unit scale."""
    rho = np.empty((3, len(z)))
    if kind == "cauchy":
        t = 1.0 + z
        rho[0], rho[1], rho[2] = np.log1p(z), 1.0 / t, -1.0 / t**2
    elif kind == "huber":
        inner = z <= 1.0
        sz = np.sqrt(np.maximum(z, 1e-300))
        rho[0] = np.where(inner, z, 2.0 * sz - 1.0)
        rho[1] = np.where(inner, 1.0, 1.0 / sz)
        rho[2] = np.where(inner, 0.0, -0.5 / (sz * np.maximum(z, 1e-300)))
    else:
        rho[0], rho[1], rho[2] = z, 1.0, 0.0
    return rho


Robust = dict[str, tuple[str, float]]
"""Residual part -> (loss kind: "cauchy", "huber" or "linear", scale in that part's std)."""


def _bspline_np(x: np.ndarray, x0: float, h: float, n: int) -> tuple[np.ndarray, np.ndarray]:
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


def _rotation_and_derivatives(rpy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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


class _NumpyModel:
    """The residuals of `residuals` and their Jacobian, written out in numpy (about 50x faster
    than torch autodiff on problems this small; tests check the two against each other)."""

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
            self.B_grid, _ = _bspline_np(self.grid, layout.knot_x0_deg, layout.knot_h_deg, layout.num_knots)
            n = layout.num_knots
            D = np.zeros((n - 3, n))
            for i in range(n - 3):
                D[i, i : i + 4] = [-1, 3, -3, 1]
            self.D3 = D
            self.d3_sigma = knot_smoothness_db(layout, cfg, self.half_beam)
            self.outer = _outer_grid(self.grid, self.half_beam)
        m = np.arange(1, layout.rcs_order + 1)
        self.rcs_features = np.concatenate([np.cos(self.aspect[:, None] * m), np.sin(self.aspect[:, None] * m)], 1)

    def geometry(self, theta: np.ndarray) -> dict[str, np.ndarray]:
        R, dR = _rotation_and_derivatives(theta[:3])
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
        d_az = np.einsum("ki,kij->kj", np.stack([-p[:, 1], p[:, 0], 0 * rho2], 1) / rho2[:, None], dp)
        ds_dp = -p * (p[:, 2] / rng**3)[:, None]
        ds_dp[:, 2] += 1.0 / rng
        el = np.degrees(np.arcsin(s))
        d_el = np.degrees(np.einsum("ki,kij->kj", ds_dp, dp) / np.sqrt(1 - s**2)[:, None])
        return {"range": rng, "az": np.arctan2(p[:, 1], p[:, 0]), "el": el, "d_range": d_rng, "d_az": d_az, "d_el": d_el}

    def beam(self, theta: np.ndarray, el: np.ndarray, floor: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """G(el), dG/d(el), dG/d(beam parameters: knots or gauss, then floor) (K, P_beam + 1)."""
        L = self.layout
        if L.gaussian:
            c, lw = theta[self.sl["gauss"]]
            wdt = math.exp(lw)
            u = (el - c) / wdt
            M = -_TWO_WAY_GAUSS_DB * u**2
            dM_del = -2 * _TWO_WAY_GAUSS_DB * u / wdt
            dM_dp = np.stack([2 * _TWO_WAY_GAUSS_DB * u / wdt, 2 * _TWO_WAY_GAUSS_DB * u**2], 1)
        else:
            B, dB = _bspline_np(el, L.knot_x0_deg, L.knot_h_deg, L.num_knots)
            c = theta[self.sl["knots"]]
            M = B @ c
            dM_del = dB @ c
            dM_dp = B
        if not floor:
            return M, dM_del, np.concatenate([dM_dp, np.zeros((len(el), 1))], 1)
        F = theta[self.sl["floor"]][0]
        a = expit((M - F) * _LN10_10)
        G = np.logaddexp(M * _LN10_10, F * _LN10_10) / _LN10_10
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
        L, sl, cfg = self.layout, self.sl, self.cfg
        P = len(theta)
        g = self.geometry(theta)
        K = len(g["range"])
        dr = self.r_meas - g["range"]
        daz = np.angle(np.exp(1j * (self.az_meas - g["az"])))
        J_rep = np.zeros((2 * K, P))
        J_rep[:K, :6] = -g["d_range"] / w.sigma_range_m
        J_rep[K:, :6] = -g["d_az"] / w.sigma_azimuth_rad
        res = {"rep": np.concatenate([dr / w.sigma_range_m, daz / w.sigma_azimuth_rad])}
        jac = {"rep": J_rep}
        if not w.energy:
            return res, jac
        v = self.valid
        el, rng = g["el"][v], g["range"][v]
        G, dG_del, dG_dbeam = self.beam(theta, el, w.floor)
        s = theta[sl["amplitude"]][self.group[v]] - 10 * cfg.range_exponent * np.log10(rng) + G
        if L.rcs_order:
            s = s + self.rcs_features[v] @ theta[sl["rcs"]]
        N = self.N[v]
        b = expit((s - N) * _LN10_10)
        pred = np.logaddexp(s * _LN10_10, N * _LN10_10) / _LN10_10
        ds = np.zeros((len(el), P))
        ds[:, :6] = (-10 * cfg.range_exponent / (rng * math.log(10)))[:, None] * g["d_range"][v] + dG_del[:, None] * g["d_el"][v]
        ds[np.arange(len(el)), sl["amplitude"].start + self.group[v]] = 1.0
        beam_sl = sl["gauss"] if L.gaussian else sl["knots"]
        ds[:, beam_sl] = dG_dbeam[:, :-1]
        ds[:, sl["floor"]] = dG_dbeam[:, -1:]
        if L.rcs_order:
            ds[:, sl["rcs"]] = self.rcs_features[v]
        res["energy"] = (self.y[v] - pred) / w.sigma_energy_db
        jac["energy"] = -(b / w.sigma_energy_db)[:, None] * ds
        if w.ray is not None and w.ray.any():
            idx = np.flatnonzero(w.ray)
            c, dc = self.centre(theta)
            R_ = g["range"][idx]
            q = np.clip(self.rc / R_, 0, 1 - 1e-12)
            bound = self.half_beam + np.degrees(np.arcsin(q))
            dbound = np.degrees(-self.rc / (R_**2 * np.sqrt(1 - q**2)))[:, None] * g["d_range"][idx]
            off = g["el"][idx] - c
            h = np.abs(off) - bound
            on = h > 0
            res["ray"] = np.where(on, h, 0.0) / 0.05
            Jr = np.zeros((len(idx), P))
            Jr[:, :6] = np.sign(off)[:, None] * g["d_el"][idx] - dbound
            Jr -= np.sign(off)[:, None] * dc[None, :]
            jac["ray"] = Jr * (on / 0.05)[:, None]
        pr, pj = [], []
        if not L.gaussian:
            c_k = theta[sl["knots"]]
            pr.append(self.D3 @ c_k / self.d3_sigma)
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
            over = M[self.outer] - _SIDELOBE_CAP_DB
            pr.append(np.maximum(over, 0.0) / 0.1)
            J = np.zeros((int(self.outer.sum()), P))
            J[:, sl["knots"]] = (over > 0)[:, None] * self.B_grid[self.outer] / 0.1
            pj.append(J)
        if L.rcs_order:
            pr.append(theta[sl["rcs"]] / cfg.rcs_prior_db)
            J = np.zeros((2 * L.rcs_order, P))
            J[:, sl["rcs"]] = np.eye(2 * L.rcs_order) / cfg.rcs_prior_db
            pj.append(J)
        pr.append((theta[sl["floor"]] + 45.0) / 15.0)
        J = np.zeros((1, P))
        J[0, sl["floor"]] = 1 / 15.0
        pj.append(J)
        res["prior"] = np.concatenate(pr)
        jac["prior"] = np.concatenate(pj)
        return res, jac


def _solve(theta0: np.ndarray, layout: EnergyLayout, data: EnergyData, cfg: EnergyConfig, w: Weights,
           free: np.ndarray | None = None, robust: Robust | None = None, max_nfev: int = 200,
           model: _NumpyModel | None = None) -> tuple[np.ndarray, dict]:
    """Robust least squares over the free parameters; returns theta and the residual parts."""
    from scipy.optimize import least_squares

    model = model or _NumpyModel(layout, data, cfg)
    free = np.ones(len(theta0), dtype=bool) if free is None else free
    cache: dict = {}

    def evaluate(x: np.ndarray):
        key = x.tobytes()
        if cache.get("key") != key:
            theta = theta0.copy()
            theta[free] = x
            r, J = model(theta, w)
            cache.update(key=key, r=r, J=J)
        return cache["r"], cache["J"]

    r0, _ = evaluate(theta0[free])
    names = list(r0)
    offsets = np.cumsum([0] + [len(r0[k]) for k in names])
    segments = {k: slice(int(offsets[i]), int(offsets[i + 1])) for i, k in enumerate(names)}
    robust = {k: v for k, v in (robust or {}).items() if k in segments and v[0] != "linear"}

    def loss(z: np.ndarray) -> np.ndarray:
        rho = np.empty((3, len(z)))
        rho[0], rho[1], rho[2] = z, 1.0, 0.0
        for name, (kind, scale) in robust.items():
            seg = segments[name]
            c2 = scale**2
            r = _rho(kind, z[seg] / c2)
            rho[0, seg], rho[1, seg], rho[2, seg] = c2 * r[0], r[1], r[2] / c2
        return rho

    def f_np(x: np.ndarray) -> np.ndarray:
        r, _ = evaluate(x)
        return np.concatenate([r[k] for k in names])

    def j_np(x: np.ndarray) -> np.ndarray:
        _, J = evaluate(x)
        return np.concatenate([J[k] for k in names])[:, free]

    # Fixed typical scales (x_scale="jac" divides by column norms, and a column that is nearly
    # empty on a Monte Carlo subset then sends the trust region to infinity)
    x_scale = np.ones(len(theta0))
    x_scale[:3], x_scale[3:6] = 1e-3, 1e-2
    sol = least_squares(f_np, theta0[free], jac=j_np, loss=loss, method="trf", x_scale=x_scale[free], max_nfev=max_nfev,
                        xtol=1e-10, ftol=1e-10, gtol=1e-10)
    theta = theta0.copy()
    theta[free] = sol.x
    r, J = model(theta, w)
    fun = np.concatenate([r[k] for k in names])
    jac = np.concatenate([J[k] for k in names])[:, free]
    weights = loss(fun**2)[1]  # the IRLS weight of every residual at the solution
    return theta, {"residuals": r, "nfev": int(sol.nfev), "status": int(sol.status), "jac": jac, "fun": fun,
                   "weights": weights}


def _mad(x: np.ndarray) -> float:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return float("nan")
    return float(1.4826 * np.median(np.abs(x - np.median(x))))


def _theta_of(T: np.ndarray) -> np.ndarray:
    xyz, rpy = transform_to_xyz_rpy(T)
    return np.concatenate([np.radians(rpy), xyz])


def _T_of(theta: np.ndarray) -> np.ndarray:
    R = so3.euler_to_matrix(torch.as_tensor(theta[:3], dtype=torch.float64)).numpy()
    return make_transform(R, theta[3:6])


def _covariance6(J: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Gauss-Newton covariance (rad, m) of the extrinsic with every other free parameter marginalised;
    robust residuals carry their IRLS weight."""
    H = J.T @ (J * weights[:, None])
    try:
        cov = np.linalg.pinv(H, rcond=1e-12)
    except np.linalg.LinAlgError:
        return np.full((6, 6), np.inf)
    return cov[:6, :6]


def _to_reporting(cov_rad_m: np.ndarray) -> np.ndarray:
    scale = np.array([180.0 / math.pi] * 3 + [1.0] * 3)
    return cov_rad_m * scale[:, None] * scale[None, :]


@dataclass
class EnergyFit:
    """Everything a fit learnt, for the result's extras and the benchmarks."""

    T_radar_lidar: np.ndarray
    T_rep: np.ndarray
    used_energy: bool
    reason: str | None
    covariance: np.ndarray  # (6, 6) deg and m
    covariance_rep: np.ndarray
    sigmas: dict[str, float]
    theta: np.ndarray | None = None
    layout: EnergyLayout | None = None
    data: EnergyData | None = None
    nfev: int = 0
    info: dict = field(default_factory=dict)


def _make_data(problem: CalibrationProblem, peaks: PeakEnergies, T_for_aspect: np.ndarray) -> EnergyData:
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
    )


def _robust(cfg: EnergyConfig, first: bool = False) -> Robust:
    """Huber on reprojection from the initial guess (convex: safe far from the answer), Cauchy
    after it: a wrong peak (clutter taken for the target) is metres or degrees off and must not
    pull; Cauchy on the energy (sidelobes, clutter)."""
    if not cfg.robust:
        return {}
    return {"rep": ("huber" if first else "cauchy", cfg.rep_robust_scale), "energy": ("cauchy", cfg.robust_scale)}


def _fit_rep(problem: CalibrationProblem, data: EnergyData, cfg: EnergyConfig, layout: EnergyLayout
             ) -> tuple[np.ndarray, Weights, np.ndarray]:
    """Reprojection alone, three times (noise levels from the previous fit's residuals)."""
    theta = np.zeros(layout.size)
    theta[:6] = _theta_of(problem.T_radar_lidar_initial)
    w = Weights(0.05, math.radians(0.2), 2.0, energy=False)
    free = np.zeros(layout.size, dtype=bool)
    free[:6] = True
    K = problem.num_observations
    for i in range(3):
        theta, out = _solve(theta, layout, data, cfg, w, free, robust=_robust(cfg, first=i == 0))
        rep = out["residuals"]["rep"]
        w = Weights(max(_mad(rep[:K]) * w.sigma_range_m, 1e-3), max(_mad(rep[K:]) * w.sigma_azimuth_rad, 1e-5), 2.0,
                    energy=False)
    _, out = _solve(theta, layout, data, cfg, w, free, robust=_robust(cfg), max_nfev=1)
    return theta, w, _covariance6(out["jac"], out["weights"])


def _init_beam(theta: np.ndarray, layout: EnergyLayout, data: EnergyData, cfg: EnergyConfig, beamwidth_deg: float
               ) -> np.ndarray:
    """Centre and width of a Gaussian-with-floor beam that best explain the peaks at the
    reprojection fit's elevations (grid search; amplitudes by per-reflector means), as the start of
    the learnt pattern."""
    sl = layout.slices()
    with torch.no_grad():
        rng, _, el = geometry(torch.as_tensor(theta), data)
    el = el.numpy()
    v = np.zeros(len(el), dtype=bool)
    v[data.valid.numpy()] = True
    y = data.peak_db.numpy() + 10.0 * cfg.range_exponent * np.log10(rng.numpy())
    g = data.group.numpy()
    best = (np.inf, 0.0, beamwidth_deg)
    centres = np.arange(-1.5, 1.51, 0.1) if cfg.beam_from_data else np.array([0.0])
    widths = beamwidth_deg * (np.arange(0.5, 2.01, 0.1) if cfg.beam_from_data else np.array([1.0]))
    n_g = layout.num_groups

    def amplitudes(G: np.ndarray) -> np.ndarray:
        # per reflector: mean of (power - gain) over its main-lobe peaks, else over all of its peaks
        sel = v & (G > -12.0)
        num = np.bincount(g[sel], (y - G)[sel], n_g)
        cnt = np.bincount(g[sel], minlength=n_g)
        num_all = np.bincount(g[v], (y - G)[v], n_g)
        cnt_all = np.bincount(g[v], minlength=n_g)
        return np.where(cnt > 0, num / np.maximum(cnt, 1), num_all / np.maximum(cnt_all, 1))

    for c in centres:
        for bw in widths:
            G = np.maximum(-_TWO_WAY_GAUSS_DB * ((el - c) / bw) ** 2, -45.0)
            r = (y - G - amplitudes(G)[g])[v]
            cost = np.sum(np.log1p((r / 3.0) ** 2))
            if cost < best[0]:
                best = (cost, c, bw)
    _, c, bw = best
    G = np.maximum(-_TWO_WAY_GAUSS_DB * ((el - c) / bw) ** 2, -45.0)
    theta[sl["amplitude"]] = amplitudes(G)
    if layout.gaussian:
        theta[sl["gauss"]] = [c, math.log(bw)]
    else:
        knots = layout.knot_x0_deg + layout.knot_h_deg * (np.arange(layout.num_knots) - 1)
        theta[sl["knots"]] = np.maximum(-_TWO_WAY_GAUSS_DB * ((knots - c) / bw) ** 2, _KNOT_INIT_MIN_DB)
    theta[sl["floor"]] = _FLOOR_INIT_DB
    return theta


def fit_energy(problem: CalibrationProblem, config: CalibConfig | None = None) -> EnergyFit:
    """Staged fit of the `energy` configuration (see the module doc); no printing, no exits."""
    config = config or CalibConfig()
    cfg = config.energy
    peaks = extract_peaks(problem, cfg)
    span = cfg.beam_half_width_deg
    n_knots = int(round(2 * span / cfg.beam_knot_spacing_deg)) + 3
    layout = EnergyLayout(peaks.num_groups, n_knots, cfg.rcs_order, cfg.beam_shape == "gaussian",
                          knot_x0_deg=-span - cfg.beam_knot_spacing_deg, knot_h_deg=cfg.beam_knot_spacing_deg)
    data = _make_data(problem, peaks, problem.T_radar_lidar_initial)
    theta_rep, w_rep, cov_rep = _fit_rep(problem, data, cfg, layout)
    T_rep = _T_of(theta_rep)
    sigmas = {"range_m": w_rep.sigma_range_m, "azimuth_deg": math.degrees(w_rep.sigma_azimuth_rad)}

    def fallback(reason: str, **info) -> EnergyFit:
        return EnergyFit(T_rep, T_rep, False, reason, _to_reporting(cov_rep), _to_reporting(cov_rep), sigmas,
                         info=info)

    if not problem.has_samples:
        return fallback("the problem has no radar samples (samples.csv)")
    if peaks.valid.sum() < cfg.min_mainlobe_observations:
        return fallback(f"only {int(peaks.valid.sum())} observations have a usable peak")

    data = _make_data(problem, peaks, T_rep)  # aspects seen from the reprojection fit
    theta = theta_rep.copy() if cfg.rep_first else np.zeros(layout.size)
    if not cfg.rep_first:
        theta[:6] = _theta_of(problem.T_radar_lidar_initial)
    theta = _init_beam(theta, layout, data, cfg, float(problem.elevation_beamwidth_deg))
    w = Weights(w_rep.sigma_range_m, w_rep.sigma_azimuth_rad, 2.0, energy=True, floor=cfg.beam_floor)
    # a reflector without a usable peak (a Monte Carlo subset can drop all of its observations)
    # has no information on its amplitude: held, or the scaled trust region steps to infinity
    free = np.ones(layout.size, dtype=bool)
    seen = np.bincount(peaks.group[peaks.valid], minlength=layout.num_groups) > 0
    free[layout.slices()["amplitude"]] = seen
    nfev = 0
    out: dict = {}
    # the first pass holds the pattern stiff (nearly a Gaussian in dB): a pattern free to bend at
    # once bends to fit the reprojection stage's roll/pitch error instead of correcting it
    stiff = cfg.model_copy(update={"beam_smoothness": min(cfg.beam_mainlobe_smoothness, cfg.beam_smoothness)})
    for p in range(cfg.passes):
        first = stiff if p == 0 and cfg.stiff_first_pass else cfg
        theta, out = _solve(theta, layout, data, first, w, free, robust=_robust(cfg))
        nfev += out["nfev"]
        res = out["residuals"]
        K = problem.num_observations
        s_e = max(_mad(res["energy"]) * w.sigma_energy_db, 0.3)
        s_r = max(_mad(res["rep"][:K]) * w.sigma_range_m, 1e-3)
        s_a = max(_mad(res["rep"][K:]) * w.sigma_azimuth_rad, 1e-5)
        ray = None
        if cfg.beam_ray:
            with torch.no_grad():
                tt = torch.as_tensor(theta)
                _, _, el = geometry(tt, data)
                G = beam_gain_db(tt, layout, el, floor=cfg.beam_floor).numpy()
            ray = G >= -cfg.mainlobe_db
        w = Weights(s_r, s_a, s_e, energy=True, ray=ray, floor=cfg.beam_floor)
        if p == cfg.passes - 1 and ray is not None and ray.any():
            theta, out = _solve(theta, layout, data, cfg, w, free, robust=_robust(cfg))
            nfev += out["nfev"]
    # final curvature with the final weights
    _, out = _solve(theta, layout, data, cfg, w, free, robust=_robust(cfg), max_nfev=1)
    cov = _covariance6(out["jac"], out["weights"])
    sigmas.update(range_m=w.sigma_range_m, azimuth_deg=math.degrees(w.sigma_azimuth_rad), energy_db=w.sigma_energy_db)
    with torch.no_grad():
        tt = torch.as_tensor(theta)
        _, _, el = geometry(tt, data)
        G = beam_gain_db(tt, layout, el, floor=cfg.beam_floor).numpy()
    mainlobe = int((peaks.valid & (G >= -cfg.mainlobe_db)).sum())
    fit = EnergyFit(_T_of(theta), T_rep, True, None, _to_reporting(cov), _to_reporting(cov_rep), sigmas, theta, layout,
                    data, nfev, info={"mainlobe_observations": mainlobe,
                                      "valid_peaks": int(peaks.valid.sum())})
    if not cfg.guard:
        return fit
    d = theta[:6] - theta_rep[:6]
    try:
        chi2 = float(d @ np.linalg.solve(cov_rep, d))
    except np.linalg.LinAlgError:
        chi2 = float("inf")
    fit.info["consistency_chi2"] = chi2
    std_rep = np.sqrt(np.diag(cov_rep))[[0, 1, 5]]
    std_e = np.sqrt(np.diag(cov))[[0, 1, 5]]
    gain = float(np.min(std_rep / np.maximum(std_e, 1e-12)))
    fit.info["information_gain"] = gain
    reason = None
    if mainlobe < cfg.min_mainlobe_observations:
        reason = f"only {mainlobe} observations lie in the main lobe of the learnt beam (need {cfg.min_mainlobe_observations})"
    elif w.sigma_energy_db > cfg.max_energy_std_db:
        reason = f"the peaks do not follow the energy model (robust std {w.sigma_energy_db:.1f} dB > {cfg.max_energy_std_db} dB)"
    elif chi2 > cfg.max_consistency_chi2:
        reason = f"the energy fit contradicts the reprojection fit (chi-square {chi2:.1f} > {cfg.max_consistency_chi2})"
    elif gain < cfg.min_information_gain:
        reason = f"the energy adds too little information (roll/pitch/z std only {gain:.2f}x smaller than reprojection's)"
    if reason is not None:
        fb = fallback(reason, **fit.info)
        fb.theta, fb.layout, fb.data, fb.nfev = theta, layout, data, nfev
        return fb
    return fit


def true_elevation_pattern(problem: CalibrationProblem) -> dict[str, list[float]] | None:
    """The true two-way pattern of a simulated problem (dB at elevation_deg), where it says:
    metadata["true_elevation_pattern"] (tests' generator) or the simulator's pattern spec."""
    meta = problem.metadata if isinstance(problem.metadata, dict) else {}
    if meta.get("true_elevation_pattern"):
        return meta["true_elevation_pattern"]
    spec = (meta.get("simulator") or {}).get("elevation_pattern")
    if not spec:
        return None
    from radcal.sim.presets import PatternSpec
    from radcal.sim.radar import two_way_gain_db

    grid = np.linspace(-15.0, 15.0, 601)
    return {"elevation_deg": grid.tolist(), "gain_db": two_way_gain_db(PatternSpec(**spec), np.radians(grid)).tolist()}


def elevation_pattern(fit: EnergyFit, problem: CalibrationProblem, cfg: EnergyConfig, step_deg: float = 0.05
                      ) -> dict[str, list[float]] | None:
    """The learnt two-way pattern (dB, peak 0) on a grid, with the truth where the problem carries it."""
    if fit.theta is None or fit.layout is None:
        return None
    span = cfg.beam_half_width_deg
    grid = np.arange(-span, span + 1e-9, step_deg)
    with torch.no_grad():
        G = beam_gain_db(torch.as_tensor(fit.theta), fit.layout, torch.as_tensor(grid), floor=cfg.beam_floor).numpy()
    out = {"elevation_deg": grid.round(6).tolist(), "gain_db": (G - G.max()).tolist()}
    truth = true_elevation_pattern(problem)
    if truth:
        t = np.interp(grid, np.asarray(truth["elevation_deg"], float), np.asarray(truth["gain_db"], float))
        out["true_gain_db"] = (t - t.max()).tolist()
    if fit.data is not None:
        with torch.no_grad():
            tt = torch.as_tensor(fit.theta)
            rng, _, el = geometry(tt, fit.data)
            sl = fit.layout.slices()
            y = fit.data.peak_db - tt[sl["amplitude"]][fit.data.group] + 10 * cfg.range_exponent * torch.log10(rng)
            if fit.layout.rcs_order:
                m = torch.arange(1, fit.layout.rcs_order + 1, dtype=tt.dtype)
                ang = fit.data.aspect_rad[:, None] * m
                c = tt[sl["rcs"]]
                y = y - torch.cos(ang) @ c[: fit.layout.rcs_order] - torch.sin(ang) @ c[fit.layout.rcs_order :]
        v = fit.data.valid.numpy()
        out["observation_elevation_deg"] = el.numpy()[v].tolist()
        out["observation_gain_db"] = (y.numpy()[v] - G.max()).tolist()
    return out


FALLBACK_NOTE = "; reprojection alone, whose curvature overstates roll, pitch and z"
"""Why a fallback flags roll, pitch and z whatever their curvature std: reprojection sees them only
through the slant range of the targets' small elevations, a second-order effect. Measured, its pitch
error on the paper preset (5 seeds) is up to 6 times its curvature std (1.5 deg against 0.25), and with
every target at one height (issue 9, seed 1) its z was 27 cm off at a curvature std of 4.5 cm."""

DISAGREE_STD = 3.5
MIN_OBSERVATIONS = 10
"""Fewer observations leave 2K - 6 residual degrees of freedom, too few for noise levels estimated
from the residuals (4 observations: every std came out 2-30x too small on the paper preset)."""


def _honest_covariance(fit: EnergyFit) -> tuple[np.ndarray, np.ndarray, dict[str, str], tuple[str, ...]]:
    """The energy fit's covariance, with roll, pitch or z flagged where the energy fit and
    reprojection alone disagree on it by more than DISAGREE_STD of reprojection's std (one of them
    is wrong and nothing says which), and then all three widened to at least reprojection's std and
    the difference (the fit is coupled: wrong in one, suspect in all). Measured on the paper preset (3 scenes x 12 stops):
    normal scenes reach 2.8 (7 fits); every target at one height, pitch 4.4, where energy claimed
    0.11 deg and was 3.1 deg off. Widening wherever reprojection alone is weak was tried and
    dropped: that is where the energy is worth having (tests' generator, 60 observations:
    reprojection 1.3 deg, energy 0.04 deg and 0.03-0.05 deg off).
    Returns (cov, std, {parameter: why it was widened}, parameters to flag whatever their std)."""
    cov = np.array(fit.covariance, dtype=float)
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    notes: dict[str, str] = {}
    if not fit.used_energy:
        return cov, std, notes, ()
    std_rep = np.sqrt(np.clip(np.diag(fit.covariance_rep), 0.0, None))
    xyz_e, rpy_e = transform_to_xyz_rpy(fit.T_radar_lidar)
    xyz_r, rpy_r = transform_to_xyz_rpy(fit.T_rep)
    diff = np.abs(np.concatenate([rpy_e - rpy_r, xyz_e - xyz_r]))
    scale = np.ones(6)
    disagree = [i for i in (0, 1, 5) if np.isfinite(std_rep[i]) and diff[i] > DISAGREE_STD * std_rep[i]]
    if disagree:  # a coupled fit that is wrong in one of them is suspect in all three
        for i in (0, 1, 5):
            scale[i] = max(std[i], std_rep[i], diff[i]) / max(std[i], 1e-12)
    for i in disagree:
        unit = "deg" if i < 3 else "m"
        notes[PARAMETER_NAMES[i]] = (f"; the energy fit and reprojection alone disagree on it by {diff[i]:.3g} {unit}, "
                                     f"{diff[i] / std_rep[i]:.1f} times reprojection's std: the targets' geometry "
                                     "(one height, one range, or few) does not constrain it")
    for i in (0, 1, 5):
        if disagree and i not in disagree:
            notes[PARAMETER_NAMES[i]] = (f"; widened to reprojection's std and the difference of the two fits: they "
                                         f"disagree on {', '.join(PARAMETER_NAMES[j] for j in disagree)}, so the coupled "
                                         "energy fit is not trusted here either")
    if notes:
        cov = cov * scale[:, None] * scale[None, :]
        std = std * scale
    return cov, std, notes, tuple(PARAMETER_NAMES[i] for i in disagree)


def _rep_residuals(problem: CalibrationProblem, fit: EnergyFit) -> tuple[np.ndarray, np.ndarray]:
    """(K,) range (m) and azimuth (rad) residuals, measured minus predicted, of every observation."""
    T = fit.T_radar_lidar
    p = problem.T_lidar_target[:, :3, 3] @ T[:3, :3].T + T[:3, 3]  # as `geometry`: slant range
    dr = problem.radar_range_m - np.linalg.norm(p, axis=1)
    return dr, np.angle(np.exp(1j * (problem.radar_azimuth_rad - np.arctan2(p[:, 1], p[:, 0]))))


def calibrate_energy(problem: CalibrationProblem, config: CalibConfig | None = None,
                     progress: Callable[[int, int], None] | None = None) -> CalibrationResult:
    """Calibrate with the `energy` configuration; returns a CalibrationResult (loss "energy").

    The solver runs with one BLAS thread: its least-squares steps are SVDs of small Jacobians,
    where OpenBLAS's threads cost more than they give. Measured (paper preset, every target at
    one height, seed 0): 2.1 s on one thread against 3.3 s on two; two such calibrations side by
    side, 2.1 s each against 11.7 s (and up to 165 s inside `make bench`'s two workers).
    """
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        return _calibrate_energy(problem, config, progress)


def _calibrate_energy(problem: CalibrationProblem, config: CalibConfig | None,
                      progress: Callable[[int, int], None] | None) -> CalibrationResult:
    """calibrate_energy's work (see there for extras).

    extras: "elevation_pattern" ({elevation_deg, gain_db, true_gain_db where known,
    observation_elevation_deg, observation_gain_db}), "energy" (noise levels, beam centre,
    guard figures, which fit was returned), "T_radar_lidar_rep" (the reprojection stage's result),
    "rejected_observations" ([{obs_id, scene, stop, target, robust_z, reason}] left out of the refit).
    """
    config = config or CalibConfig(loss=CONFIG_NAME)
    t0 = time.perf_counter()
    fit = fit_energy(problem, config)
    dr, daz = _rep_residuals(problem, fit)
    # outliers (wrong associations, ghosts, moved targets): the robust fit found them, a refit
    # without them removes the pull the Cauchy tail still leaves (radcal.calib.outliers)
    from radcal.calib.outliers import reprojection_outliers

    rejection = reprojection_outliers(problem, dr, daz, fit.sigmas["range_m"], math.radians(fit.sigmas["azimuth_deg"]),
                                      config.energy.reject_outliers_std, config.energy.max_rejected_fraction)
    fit_problem = problem
    if len(rejection.rows):
        fit_problem = problem.subset(np.setdiff1d(np.arange(problem.num_observations), rejection.rows))
        fit = fit_energy(fit_problem, config)
        dr, daz = _rep_residuals(problem, fit)  # every observation's, the rejected ones included
    T = fit.T_radar_lidar
    cov, std, weak_notes, disagree = _honest_covariance(fit)
    too_few = fit_problem.num_observations < MIN_OBSERVATIONS
    est = np.concatenate([transform_to_xyz_rpy(T)[1], T[:3, 3]])
    from radcal.calib.uncertainty import weak_parameters

    poorly = [n for n in PARAMETER_NAMES if n in weak_parameters(std, config) or n in disagree]
    if not fit.used_energy:  # reprojection alone: its curvature overstates roll, pitch and z
        for name in ("roll", "pitch", "z"):
            weak_notes[name] = FALLBACK_NOTE
        poorly = [n for n in PARAMETER_NAMES if n in poorly or n in ("roll", "pitch", "z")]
    if too_few:
        poorly = PARAMETER_NAMES
    unc = Uncertainty(std=std, ci95_low=est - _Z95 * std, ci95_high=est + _Z95 * std, source="curvature",
                      covariance=cov, poorly_constrained=tuple(poorly))
    warnings = []
    if fit.reason is not None:
        warnings.append(f"energy: fell back to reprojection only: {fit.reason}")
    if rejection.warning:
        warnings.append(f"energy: {rejection.warning}")
    if rejection.observations:
        ids = ", ".join(str(o["obs_id"]) for o in rejection.observations[:20])
        ids += ", ..." if len(rejection.observations) > 20 else ""
        warnings.append(f"energy: rejected {len(rejection.observations)} outlier observations and refitted without "
                        f"them (obs_id {ids}; the report lists why)")
    from radcal.calib.checks import initial_guess_warning

    far = initial_guess_warning(problem.T_radar_lidar_initial, T)
    if far:
        warnings.append(far)
    if too_few:
        warnings.append(f"only {fit_problem.num_observations} observations (need {MIN_OBSERVATIONS}): too few to estimate "
                        "the noise and check the fit, so no parameter is constrained; collect more stops")
    warnings += [f"{n} is barely constrained by the data (curvature std {s:.3g} {'deg' if i < 3 else 'm'}"
                 f"{weak_notes.get(n, '')})"
                 for i, (n, s) in enumerate(zip(PARAMETER_NAMES, std)) if n in unc.poorly_constrained]
    info = dict(fit.info)
    info.update(used_energy=fit.used_energy, fallback_reason=fit.reason, noise=fit.sigmas, nfev=fit.nfev)
    if fit.theta is not None and fit.layout is not None:
        with torch.no_grad():
            info["beam_centre_deg"] = float(beam_centre_deg(torch.as_tensor(fit.theta), fit.layout))
            info["floor_db"] = float(fit.theta[fit.layout.slices()["floor"]][0])
    extras = {
        "elevation_pattern": elevation_pattern(fit, fit_problem, config.energy),
        "rejected_observations": rejection.observations,
        "energy": info,
        "T_radar_lidar_rep": fit.T_rep.tolist(),
        "uncertainties": {"curvature": unc},
        "config": config.model_dump(mode="json"),
    }
    if progress is not None:
        progress(1, 1)
    return CalibrationResult(
        loss=CONFIG_NAME,
        T_radar_lidar=T,
        T_radar_lidar_initial=np.asarray(problem.T_radar_lidar_initial, dtype=np.float64),
        final_losses={"rep_range_rms_m": float(np.sqrt(np.mean(dr**2))),
                      "rep_azimuth_rms_deg": float(np.degrees(np.sqrt(np.mean(daz**2)))),
                      "energy_std_db": float(fit.sigmas.get("energy_db", float("nan")))},
        loss_curves={},
        residual_range_m=dr,
        residual_azimuth_rad=daz,
        obs_id=problem.obs_id.copy(),
        iterations=int(fit.nfev),
        converged=True,
        elapsed_s=time.perf_counter() - t0,
        uncertainty=unc,
        warnings=tuple(warnings),
        extras=extras,
    )
