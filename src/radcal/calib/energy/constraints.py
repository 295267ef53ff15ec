"""What the `energy` solve adds to the energy model (issue 17): the declared elevation beam as a
constraint of the least squares, and a radar range offset as one more parameter.

Beam constraint: a target the radar sees through its main lobe has its centre within the half-beam
plus its own angular radius of the radar plane, |el_k| <= bw/2 + asin(r_c / range_k). It is a
hinge residual (zero inside, linear beyond) whose scale is tightened until the solution satisfies
the bound (`solve_within_beam`), so it is a constraint of the solve, not a clip of its answer.
It binds every observation when the fit has no energy to go by (no samples, or the energy fit
rejected), and otherwise the observations the learnt beam puts in its main lobe: a strong
reflector is also seen through sidelobes (the simulator: 56 of 101 observations outside the
declared beam), and a bound on those would reject the truth (docs/method.md).

Range offset: the radar reports range_m = |p| + offset; when estimated, it is the last entry of
theta (after the model's layout) and enters the range residuals only.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from radcal.calib.energy.model import EnergyData, EnergyLayout, EnergyModel, Weights
from radcal.config import EnergyConfig

BEAM_MARGIN_DEG = 0.01  # the hinge starts this far inside the bound, so the solution lies within it
BEAM_SCALES_DEG = (0.01, 1e-3, 1e-4, 1e-5)  # the hinge's scale, tightened while the bound is broken
MAX_BEAM_COST_RATIO = 1.5  # keeping to the beam may cost reprojection this much, or the data contradict it


def beam_bound_deg(half_beam_deg: float, circumradius_m: float, range_m: np.ndarray) -> np.ndarray:
    """(K,) the farthest a seen target's centre can lie from the radar plane (deg)."""
    return half_beam_deg + np.degrees(np.arcsin(np.clip(circumradius_m / np.asarray(range_m), 0.0, 1.0)))


class ConstrainedModel(EnergyModel):
    """EnergyModel with the beam hinge ("beam" residuals) on `rows` and, with `offset`, the range
    offset as theta's last entry."""

    def __init__(self, layout: EnergyLayout, data: EnergyData, cfg: EnergyConfig, rows: np.ndarray | None,
                 offset: bool, scale_deg: float = BEAM_SCALES_DEG[0]) -> None:
        super().__init__(layout, data, cfg)
        self.rows = None if rows is None or len(rows) == 0 else np.asarray(rows, dtype=np.int64)
        self.offset = offset
        self.scale_deg = scale_deg
        self.bound = beam_bound_deg(self.half_beam, self.rc, self.r_meas)

    def __call__(self, theta: np.ndarray, w: Weights) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        res, jac = super().__call__(theta, w)
        if self.offset:
            K = len(self.r_meas)
            res["rep"][:K] -= theta[-1] / w.sigma_range_m
            jac["rep"][:K, -1] = -1.0 / w.sigma_range_m
        if self.rows is not None:
            res["beam"], jac["beam"] = self.beam_hinge(theta)
        return res, jac

    def beam_hinge(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        assert self.rows is not None  # called only where the constraint binds rows
        g = self.geometry(theta)
        el, d_el = g["el"][self.rows], g["d_el"][self.rows]
        over = np.abs(el) - (self.bound_at(theta)[self.rows] - BEAM_MARGIN_DEG)
        on = over > 0
        J = np.zeros((len(self.rows), len(theta)))
        J[:, :6] = (np.sign(el) * on / self.scale_deg)[:, None] * d_el
        return np.where(on, over, 0.0) / self.scale_deg, J

    def excess_deg(self, theta: np.ndarray) -> float:
        """The most any bound row's |elevation| exceeds its bound (<= 0: all within)."""
        if self.rows is None:
            return -math.inf
        el = self.geometry(theta)["el"][self.rows]
        return float(np.max(np.abs(el) - self.bound_at(theta)[self.rows]))

    def bound_at(self, theta: np.ndarray) -> np.ndarray:
        """The bound at the true ranges (measured less the offset, when estimated)."""
        if not self.offset:
            return self.bound
        return beam_bound_deg(self.half_beam, self.rc, np.maximum(self.r_meas - theta[-1], self.rc))


Solve = Callable[[np.ndarray, ConstrainedModel], tuple[np.ndarray, dict]]


def solve_within_beam(solve: Solve, theta: np.ndarray, model: ConstrainedModel) -> tuple[np.ndarray, dict]:
    """solve(theta, model), the hinge's scale tightened (BEAM_SCALES_DEG) while a bound row lies
    outside its bound; returns the last solve's (theta, out)."""
    for scale in BEAM_SCALES_DEG:
        model.scale_deg = scale
        theta, out = solve(theta, model)
        if model.excess_deg(theta[: len(theta)]) <= 0.0:
            break
    return theta, out


def beam_summary(model: ConstrainedModel, theta: np.ndarray, enabled: bool, applied_to: str,
                 note: str | None = None) -> dict[str, object]:
    """extras["beam_constraint"]: whether it is on, which observations it binds, how many lie at
    its bound, and why it was not applied where it was not."""
    out: dict[str, object] = {"enabled": enabled, "active": False, "bound_observations": 0,
                              "at_bound_observations": 0, "half_beam_deg": float(model.half_beam), "note": note}
    if not enabled:
        out["note"] = "off (calib.beam_constraint: false)"
        return out
    if model.rows is None:
        return out
    el = np.abs(model.geometry(theta)["el"][model.rows])
    at = el >= model.bound_at(theta)[model.rows] - BEAM_MARGIN_DEG - 0.01
    out.update(active=True, applied_to=applied_to, bound_observations=int(len(model.rows)),
               at_bound_observations=int(at.sum()), max_abs_elevation_deg=float(el.max()))
    return out


def beam_constraint_line(info: dict[str, object]) -> str:
    """One line for the calibrate summary: whether the beam constraint was active, on what."""
    if not info.get("enabled"):
        return "beam constraint: off (calib.beam_constraint: false)"
    if not info.get("active"):
        return f"beam constraint: on, {info.get('note') or 'not applied: no observation to bind'}"
    beam = 2 * float(info["half_beam_deg"])  # type: ignore[arg-type]
    return (f"beam constraint: active on {info['bound_observations']} observations ({info.get('applied_to')}), kept "
            f"within the declared {beam:g} deg elevation beam plus their angular radius; "
            f"{info['at_bound_observations']} at the bound")
