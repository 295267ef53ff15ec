"""The robust least-squares solve of the energy model (scipy's trust-region reflective with
`EnergyModel`'s Jacobian) and the covariances read from its curvature."""

from __future__ import annotations

import math

import numpy as np
import torch

from radcal.calib import so3
from radcal.calib.energy.model import EnergyData, EnergyLayout, EnergyModel, Weights
from radcal.config import EnergyConfig
from radcal.geometry import make_transform, transform_to_xyz_rpy


def robust_rho(kind: str, z: np.ndarray) -> np.ndarray:
    """scipy's (rho, rho', rho'') of squared residuals z for a unit scale."""
    rho = np.empty((3, len(z)))
    if kind == "cauchy":
        t = 1.0 + z
        rho[0], rho[1], rho[2] = np.log1p(z), 1.0 / t, -1.0 / t**2
    elif kind == "huber":
        inner = z <= 1.0
        z_out = np.maximum(z, 1.0)  # the outer branch is used only where z > 1: no underflow to 0 and no divide warning at z = 0
        sz = np.sqrt(z_out)
        rho[0] = np.where(inner, z, 2.0 * sz - 1.0)
        rho[1] = np.where(inner, 1.0, 1.0 / sz)
        rho[2] = np.where(inner, 0.0, -0.5 / (sz * z_out))
    else:
        rho[0], rho[1], rho[2] = z, 1.0, 0.0
    return rho


def scaled_rho(kind: str, scale: float, z: np.ndarray) -> np.ndarray:
    """robust_rho of squared residuals z for a loss of that scale (in the residuals' units):
    scale^2 rho(z / scale^2) and its first two derivatives in z."""
    c2 = scale**2
    r = robust_rho(kind, z / c2)
    return np.stack([c2 * r[0], r[1], r[2] / c2])


Robust = dict[str, tuple[str, float]]
"""Residual part -> (loss kind: "cauchy", "huber" or "linear", scale in that part's std)."""


# scipy's xtol, ftol and gtol of every solve of the fit (a looser one for the refits was measured
# to move a replicate across the guard: radcal.calib.energy.refit)
SOLVE_TOL = 1e-10
SOLVE_MAX_NFEV = 200  # each solve's evaluation cap


def solve(theta0: np.ndarray, layout: EnergyLayout, data: EnergyData, cfg: EnergyConfig, w: Weights,
           free: np.ndarray | None = None, robust: Robust | None = None, max_nfev: int = SOLVE_MAX_NFEV,
           model: EnergyModel | None = None, tol: float = SOLVE_TOL) -> tuple[np.ndarray, dict]:
    """Robust least squares over the free parameters; returns theta and the residual parts."""
    from scipy.optimize import least_squares

    model = model or EnergyModel(layout, data, cfg)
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
            rho[:, segments[name]] = scaled_rho(kind, scale, z[segments[name]])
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
                        xtol=tol, ftol=tol, gtol=tol)
    theta = theta0.copy()
    theta[free] = sol.x
    r, J = model(theta, w)
    fun = np.concatenate([r[k] for k in names])
    jac = np.concatenate([J[k] for k in names])[:, free]
    weights = loss(fun**2)[1]  # the IRLS weight of every residual at the solution
    return theta, {"residuals": r, "nfev": int(sol.nfev), "status": int(sol.status), "jac": jac, "fun": fun,
                   "weights": weights}


def mad(x: np.ndarray) -> float:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return float("nan")
    return float(1.4826 * np.median(np.abs(x - np.median(x))))


def theta_of(T: np.ndarray) -> np.ndarray:
    xyz, rpy = transform_to_xyz_rpy(T)
    return np.concatenate([np.radians(rpy), xyz])


def transform_of(theta: np.ndarray) -> np.ndarray:
    R = so3.euler_to_matrix(torch.as_tensor(theta[:3], dtype=torch.float64)).numpy()
    return make_transform(R, theta[3:6])


def covariance6(J: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Gauss-Newton covariance (rad, m) of the extrinsic with every other free parameter marginalised;
    robust residuals carry their IRLS weight."""
    H = J.T @ (J * weights[:, None])
    try:
        cov = np.linalg.pinv(H, rcond=1e-12)
    except np.linalg.LinAlgError:
        return np.full((6, 6), np.inf)
    return cov[:6, :6]


def to_reporting_units(cov_rad_m: np.ndarray) -> np.ndarray:
    scale = np.array([180.0 / math.pi] * 3 + [1.0] * 3)
    return cov_rad_m * scale[:, None] * scale[None, :]
