"""The learnt elevation pattern on a grid (the result's extras["elevation_pattern"])."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from radcal.antenna import PatternSpec, two_way_gain_db
from radcal.calib.energy.fit import EnergyFit
from radcal.calib.energy.torch_model import beam_gain_db, geometry
from radcal.config import EnergyConfig
from radcal.types import CalibrationProblem


def true_elevation_pattern(problem: CalibrationProblem) -> dict[str, list[float]] | None:
    """The true two-way pattern of a simulated problem (dB at elevation_deg), where it says:
    metadata["true_elevation_pattern"] (tests' generator) or the simulator's pattern spec."""
    meta = problem.metadata if isinstance(problem.metadata, dict) else {}
    if meta.get("true_elevation_pattern"):
        return meta["true_elevation_pattern"]
    spec = (meta.get("simulator") or {}).get("elevation_pattern")
    if not spec:
        return None
    grid = np.linspace(-15.0, 15.0, 601)
    return {"elevation_deg": grid.tolist(), "gain_db": two_way_gain_db(PatternSpec(**spec), np.radians(grid)).tolist()}


def elevation_pattern(fit: EnergyFit, problem: CalibrationProblem, cfg: EnergyConfig, step_deg: float = 0.05
                      ) -> dict[str, Any] | None:
    """The fit's two-way pattern (dB, peak 0; learnt, or given) on a grid, with the truth where the
    problem carries it (the result adds its "source": radcal.calib.energy.result)."""
    if fit.theta is None or fit.layout is None:
        return None
    span = cfg.beam_half_width_deg
    grid = np.arange(-span, span + 1e-9, step_deg)
    with torch.no_grad():
        G = beam_gain_db(torch.as_tensor(fit.theta), fit.layout, torch.as_tensor(grid), floor=cfg.beam_floor).numpy()
    out: dict[str, Any] = {"elevation_deg": grid.round(6).tolist(), "gain_db": (G - G.max()).tolist()}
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
