"""The Cramer-Rao lower bound on the six extrinsic parameters: the best standard deviation any
unbiased method could reach from a problem's measurements, for a given measurement model.

Measurement models (Gaussian noise, the levels given or taken from a fit):

- `rep`: per observation k, the lidar's target centre (3 values, sigma_lidar_m each) and the
  radar's range (sigma_range_m) and azimuth (sigma_azimuth_rad) of it; the true target centres
  are nuisance parameters (3 K of them), observed by the lidar.
- `energy`: `rep` plus each observation's peak power in dB (sigma_energy_db), the structured
  model of radcal.calib.energy: per-target amplitudes and the reflector's RCS against aspect are
  nuisance parameters, and so is the elevation pattern (`beam="learnt"`: its spline knots and
  floor, with the estimator's own smoothness prior as prior information, since a spline with a
  knot per observation could otherwise explain any energy; the bound is then the one of a method
  that must learn the beam) or it is known (`beam="known"`: the true pattern, from the problem's
  metadata, fitted once by the same spline and held).

The Fisher information is J^T diag(1/sigma^2) J with J the Jacobian of the predicted
measurements by torch autodiff (float64), at the evaluation point (by default the true
T_radar_lidar and the nuisance values of an energy fit); the bound is the 6 x 6 block of its
inverse, marginalising every nuisance parameter. Reported in degrees and metres.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import torch

from radcal.calib import energy as en
from radcal.config import CalibConfig, EnergyConfig
from radcal.errors import ProblemError
from radcal.types import CalibrationProblem


@dataclass(frozen=True)
class CramerRaoBound:
    """Lower bound on the std of (roll, pitch, yaw) in degrees and (x, y, z) in metres."""

    model: str
    beam: str
    std: np.ndarray  # (6,)
    covariance: np.ndarray  # (6, 6)
    sigmas: dict[str, float]
    num_observations: int
    num_energy: int

    def ratio(self, rmse: np.ndarray) -> np.ndarray:
        """RMSE / bound per parameter (1 is the best possible; same units as std)."""
        return np.asarray(rmse, dtype=float) / self.std


def _known_beam_knots(problem: CalibrationProblem, layout: en.EnergyLayout) -> np.ndarray:
    truth = en.true_elevation_pattern(problem)
    if not truth:
        raise ProblemError("beam='known' needs the true elevation pattern (a simulated problem's metadata)")
    el = np.asarray(truth["elevation_deg"], float)
    g = np.asarray(truth["gain_db"], float)
    B, _ = en.bspline_basis_np(el, layout.knot_x0_deg, layout.knot_h_deg, layout.num_knots)
    knots, *_ = np.linalg.lstsq(B, g - g.max(), rcond=None)
    return knots


def _evaluation_point(problem: CalibrationProblem, use_energy: bool, beam: str, T: np.ndarray,
                      fit: en.EnergyFit | None, config: CalibConfig
                      ) -> tuple[en.EnergyLayout, en.EnergyData, np.ndarray]:
    """The layout, data and parameter vector (P,) the bound is evaluated at: T's extrinsic, and for
    "energy" the fit's nuisance values (its beam, or the true one fitted by the spline)."""
    if use_energy:
        if fit is None:  # the bound's model has no range offset: its nuisance values from a fit without one
            fit = en.fit_energy(problem, config.model_copy(update={"energy": config.energy.model_copy(update={"range_offset": "off"})}))
        if fit.theta is None or fit.layout is None or fit.data is None:
            raise ProblemError(f"the energy model could not be fitted: {fit.reason}")
        layout, data = fit.layout, fit.data
        theta_n = fit.theta[: layout.size].copy()  # a fit's estimated range offset, if any, taken as known
        if layout.gaussian:
            raise ValueError("the bound is defined for the learnt spline beam (beam_shape: spline)")
        if beam == "known":
            theta_n[layout.slices()["knots"]] = _known_beam_knots(problem, layout)
    else:
        peaks = en.extract_peaks(problem, config.energy)
        layout = en.EnergyLayout(peaks.num_groups, 4, 0, True, 0.0, 1.0)
        data = en.make_energy_data(problem, peaks, T)
        theta_n = np.zeros(layout.size)
    theta_n[:6] = en.theta_of(T)
    return layout, data, theta_n


def _nuisance_prior(P: int, n_pre: int, nuis_energy: np.ndarray, sl: dict[str, slice], layout: en.EnergyLayout,
                    data: en.EnergyData, cfg: EnergyConfig, theta_n: np.ndarray, beam: str) -> np.ndarray:
    """(P, P) prior information of the nuisance: what the estimator assumes too (module doc); the
    nuisance columns start at n_pre, in the order of nuis_energy's (P_model,) True entries."""
    prior = np.zeros((P, P))
    pos: dict[int | np.integer, int] = {i: n_pre + j for j, i in enumerate(np.flatnonzero(nuis_energy))}
    rcs = [pos[i] for i in range(sl["rcs"].start, sl["rcs"].stop)]
    prior[rcs, rcs] += 1.0 / cfg.rcs_prior_db**2
    rcs_el = [pos[i] for i in range(sl["rcs_el"].start, sl["rcs_el"].stop)]
    prior[rcs_el, rcs_el] += 1.0 / cfg.rcs_elevation_prior_db**2
    if beam == "learnt":
        knots = [pos[i] for i in range(sl["knots"].start, sl["knots"].stop)]
        model_np = en.EnergyModel(layout, data, cfg)
        Dk = model_np.D3 / model_np.d3_sigma[:, None]  # stiff over the main lobe, as the fit
        prior[np.ix_(knots, knots)] += Dk.T @ Dk
        # the anchor (peak at 0 dB) removes the amplitude / pattern-level degeneracy
        M = model_np.B_grid @ theta_n[sl["knots"]]
        sm = np.exp(5 * (M - M.max()))
        a = (sm / sm.sum()) @ model_np.B_grid / 0.01
        prior[np.ix_(knots, knots)] += np.outer(a, a)
        fl = pos[sl["floor"].start]
        prior[fl, fl] += 1.0 / 15.0**2
    return prior


def _nuisance_mask(layout: en.EnergyLayout, use_energy: bool, beam: str) -> np.ndarray:
    """(P,) bool: the model parameters that are nuisance (amplitudes, RCS; the beam when learnt)."""
    sl = layout.slices()
    nuis_energy = np.zeros(layout.size, dtype=bool)
    if use_energy:
        nuis_energy[sl["amplitude"]] = True
        nuis_energy[sl["rcs"]] = True
        nuis_energy[sl["rcs_el"]] = True
        if beam == "learnt":
            nuis_energy[sl["knots"]] = True
            nuis_energy[sl["floor"]] = True
    return nuis_energy


# why long: one bound whose steps (evaluation point, information, nuisance prior, marginal) share their arrays
def cramer_rao_bound(
    problem: CalibrationProblem,
    model: str = "energy",
    *,
    sigma_range_m: float,
    sigma_azimuth_rad: float,
    sigma_lidar_m: float = 0.0,
    sigma_energy_db: float = 1.5,
    beam: str = "learnt",
    T_radar_lidar: np.ndarray | None = None,
    fit: en.EnergyFit | None = None,
    config: CalibConfig | None = None,
    sigmas_include_lidar: bool = False,
) -> CramerRaoBound:
    """The bound for `model` ("rep" or "energy") at T_radar_lidar (default: the truth).

    For "energy", `fit` (an en.fit_energy result on this problem) supplies the nuisance values
    (amplitudes, RCS, and the learnt beam); without one, a fit is made (calib.energy.range_offset
    off). The bound's model has no range offset: it is the bound for a radar whose offset is known
    (a fit's estimated offset is taken as that), and calib.estimate_range_offset is refused.

    sigmas_include_lidar: the radar sigmas were estimated from a fit's residuals (EnergyFit.sigmas),
    which hold the lidar centres' noise too. With the centres as nuisance (sigma_lidar_m > 0) that
    noise would then count twice and inflate the bound (measured on the paper preset: the energy
    fit's RMSE came out at 0.3 of such a bound in roll, which no unbiased estimator can reach), so
    each measurement type's variance is reduced by the mean lidar variance it propagates,
    sigma_lidar^2 |d measurement / d centre|^2, floored at (0.2 sigma)^2."""
    if model not in ("rep", "energy"):
        raise ValueError(f"unknown measurement model {model!r} (rep, energy)")
    if beam not in ("learnt", "known"):
        raise ValueError(f"unknown beam {beam!r} (learnt, known)")
    config = config or CalibConfig(loss="energy")
    if config.estimate_range_offset:
        raise ProblemError("the Cramer-Rao bound does not model a radar range offset (calib.estimate_range_offset "
                           "is set): compute it without, i.e. for a radar whose offset is known")
    cfg = config.energy
    T = T_radar_lidar if T_radar_lidar is not None else problem.T_radar_lidar_true
    if T is None:
        raise ProblemError("the Cramer-Rao bound needs T_radar_lidar (the problem has no ground truth)")
    K = problem.num_observations
    use_energy = model == "energy"
    layout, data, theta_n = _evaluation_point(problem, use_energy, beam, T, fit, config)
    sl = layout.slices()
    nuis_energy = _nuisance_mask(layout, use_energy, beam)
    free_idx = torch.as_tensor(np.flatnonzero(nuis_energy))
    base = torch.as_tensor(theta_n, dtype=torch.float64)
    p0 = data.p_lidar.clone()
    with_positions = sigma_lidar_m > 0

    def unpack(phi: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        theta = base.clone()
        theta = theta.index_put((torch.arange(6),), phi[:6])
        n = 6
        p = p0
        if with_positions:
            p = phi[n : n + 3 * K].reshape(K, 3)
            n += 3 * K
        theta = theta.index_put((free_idx,), phi[n:]) if len(free_idx) else theta
        return theta, p

    def mean(phi: torch.Tensor) -> torch.Tensor:
        theta, p = unpack(phi)
        d = dataclasses.replace(data, p_lidar=p)
        rng, az, _ = en.geometry(theta, d)
        parts = [rng / sigma_range_m, az / sigma_azimuth_rad]
        if with_positions:
            parts.insert(0, p.reshape(-1) / sigma_lidar_m)
        if use_energy:
            parts.append(en.predicted_peak_db(theta, layout, d, cfg, floor=cfg.beam_floor)[d.valid] / sigma_energy_db)
        return torch.cat(parts)

    phi0 = torch.cat([base[:6]] + ([p0.reshape(-1)] if with_positions else []) + [base[free_idx]])
    J = torch.autograd.functional.jacobian(mean, phi0, vectorize=True).numpy()
    n_pre = 6 + (3 * K if with_positions else 0)
    sigmas = {"range_m": sigma_range_m, "azimuth_rad": sigma_azimuth_rad, "energy_db": sigma_energy_db}
    if with_positions and sigmas_include_lidar:
        J, sigmas = _without_lidar_share(J, K, use_energy, sigmas, sigma_lidar_m)
    info = J.T @ J
    if use_energy:
        info = info + _nuisance_prior(len(phi0), n_pre, nuis_energy, sl, layout, data, cfg, theta_n, beam)
    cov_full = np.linalg.pinv(info, rcond=1e-13)
    cov = en.to_reporting_units(cov_full[:6, :6])
    return CramerRaoBound(
        model=model,
        beam=beam if use_energy else "none",
        std=np.sqrt(np.clip(np.diag(cov), 0.0, None)),
        covariance=cov,
        sigmas={"range_m": sigmas["range_m"], "azimuth_deg": math.degrees(sigmas["azimuth_rad"]),
                "lidar_m": sigma_lidar_m, "energy_db": sigmas["energy_db"] if use_energy else float("nan")},
        num_observations=K,
        num_energy=int(len(data.valid)) if use_energy else 0,
    )


def _without_lidar_share(
    J: np.ndarray, K: int, use_energy: bool, sigmas: dict[str, float], sigma_lidar_m: float
) -> tuple[np.ndarray, dict[str, float]]:
    """J's radar rows rescaled to radar-only sigmas (cramer_rao_bound's sigmas_include_lidar).

    J's rows are [lidar centres (3K), range (K), azimuth (K), energy (rest)], each divided by its
    sigma; its columns [6 extrinsic, 3K centres, ...]."""
    J = J.copy()
    blocks = {"range_m": slice(3 * K, 4 * K), "azimuth_rad": slice(4 * K, 5 * K)}
    if use_energy:
        blocks["energy_db"] = slice(5 * K, J.shape[0])
    out = dict(sigmas)
    for name, rows in blocks.items():
        sigma = sigmas[name]
        d_centre = J[rows, 6 : 6 + 3 * K] * sigma  # unscaled d measurement / d centre
        lidar_var = float(np.mean(np.sum(d_centre**2, axis=1))) * sigma_lidar_m**2
        new = math.sqrt(max(sigma**2 - lidar_var, (0.2 * sigma) ** 2))
        J[rows] *= sigma / new
        out[name] = new
    return J, out
