"""The model's geometry, beam and peak power in torch, for what needs autograd or works on
tensors: radcal.calib.crb's Fisher information (it differentiates through the lidar target
centres too, which `EnergyModel` has no Jacobian for) and the learnt pattern on a grid. The
solver uses `EnergyModel`; the tests check the two against each other.
"""

from __future__ import annotations

import torch

from radcal.calib import so3
from radcal.calib.energy.model import (
    LN10_10,
    TWO_WAY_GAUSS_DB,
    EnergyData,
    EnergyLayout,
)
from radcal.config import EnergyConfig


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



def beam_gain_db(theta: torch.Tensor, layout: EnergyLayout, el_deg: torch.Tensor, floor: bool = True) -> torch.Tensor:
    """G(el) in dB (two-way, peak about 0) at elevations el_deg, with and without its floor."""
    sl = layout.slices()
    if layout.gaussian:
        centre, log_w = theta[sl["gauss"]][0], theta[sl["gauss"]][1]
        main = -TWO_WAY_GAUSS_DB * ((el_deg - centre) / torch.exp(log_w)) ** 2
    else:
        B = bspline_basis(el_deg, layout.knot_x0_deg, layout.knot_h_deg, layout.num_knots)
        main = B @ theta[sl["knots"]]
    if not floor:
        return main
    F = theta[sl["floor"]][0]
    return torch.logaddexp(main * LN10_10, F * LN10_10) / LN10_10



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
    if layout.rcs_elevation_size:
        assert data.view_elevation is not None
        u = data.view_elevation[:, None]
        m = torch.arange(1, layout.rcs_elevation_aspect_order + 1, dtype=theta.dtype)
        feats = torch.cat([u ** torch.arange(1, layout.rcs_elevation_order + 1, dtype=theta.dtype),
                           u * torch.cos(data.aspect_rad[:, None] * m), u * torch.sin(data.aspect_rad[:, None] * m)], 1)
        s = s + feats @ theta[sl["rcs_el"]]
    return torch.logaddexp(s * LN10_10, data.noise_db * LN10_10) / LN10_10


def beam_centre_deg(theta: torch.Tensor, layout: EnergyLayout) -> torch.Tensor:
    """Elevation (deg) of the learnt pattern's peak (a soft argmax over a fine grid)."""
    if layout.gaussian:
        return theta[layout.slices()["gauss"]][0]
    grid = torch.linspace(layout.knot_x0_deg, layout.knot_x0_deg + layout.knot_h_deg * (layout.num_knots - 3), 241,
                          dtype=theta.dtype)
    main = beam_gain_db(theta, layout, grid, floor=False)
    return (torch.softmax(main * 5.0, 0) * grid).sum()
