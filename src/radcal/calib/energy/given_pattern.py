"""A known elevation pattern (calib.energy.elevation_pattern_file) in place of the learnt one.

The learnt pattern is what costs `energy` its z (BENCHMARKS.md, "issue 17: what the data can
give": z Cramer-Rao bound 0.5-0.8 cm with the beam learnt, 0.13-0.28 cm known). A pattern measured
on a range, or learnt once over several datasets of one radar (`radcal export-pattern`), is given
here: its spline knots are fitted to the file and held fixed (elevation_pattern_correction_db 0,
the default), or pulled towards it with that prior std (dB) while a smooth correction is learnt.
The amplitudes, the RCS, the extrinsic and the floor are learnt as before: the floor is not the
antenna's but the level a peak never falls below (the background in the target's cell, clutter),
which no datasheet gives (held far below, a true sinc pattern's nulls left the peaks there 4 dB
MAD unexplained on tests/calib's factory problems where the learnt floor took them to 1.4 dB).
Fixed is the default because the correction (0.5 dB) gave the same figures on the development
variants (true pattern, 5 seeds each: z median 0.21/0.36/0.29 cm against fixed 0.18/0.36/0.29;
BENCHMARKS.md, "issue 17: a known elevation pattern"), and fixed is the simpler.
"""

from __future__ import annotations

import dataclasses
import os
from functools import lru_cache
from pathlib import Path

import numpy as np
import torch

from radcal.calib.energy.model import EnergyData, EnergyLayout, bspline_basis_np
from radcal.calib.energy.torch_model import geometry
from radcal.config import CalibConfig, EnergyConfig
from radcal.geometry import transform_to_xyz_rpy
from radcal.io.elevation_pattern import ElevationPattern, read_elevation_pattern

CLIP_DB = -60.0  # a cubic spline in dB cannot follow a null to -inf: the file is fitted above this


@lru_cache(maxsize=8)
def _read(path: str, _mtime_ns: int) -> ElevationPattern:
    return read_elevation_pattern(path)


def given_pattern(cfg: EnergyConfig) -> ElevationPattern | None:
    """The configured pattern file, read once per file version (the Monte Carlo refits many times)."""
    if cfg.elevation_pattern_file is None:
        return None
    path = Path(cfg.elevation_pattern_file)
    try:
        mtime = os.stat(path).st_mtime_ns
    except OSError:
        mtime = -1  # read_elevation_pattern says what is wrong
    return _read(str(path), mtime)


def pattern_knots(pattern: ElevationPattern, layout: EnergyLayout) -> np.ndarray:
    """(num_knots,) spline knots (dB) whose curve best fits the pattern (clipped at CLIP_DB) over
    the spline's span, peak at 0 dB."""
    hi = layout.knot_x0_deg + layout.knot_h_deg * (layout.num_knots - 3)
    grid = np.linspace(layout.knot_x0_deg, hi, 8 * layout.num_knots)
    g = np.maximum(pattern.at(grid), CLIP_DB)
    B, _ = bspline_basis_np(grid, layout.knot_x0_deg, layout.knot_h_deg, layout.num_knots)
    knots, *_ = np.linalg.lstsq(B, g, rcond=None)
    return knots - (B @ knots).max()


def with_pattern(layout: EnergyLayout, pattern: ElevationPattern, cfg: EnergyConfig) -> EnergyLayout:
    """The layout carrying the pattern's knots and the prior std of the correction to them."""
    if layout.gaussian:
        return layout
    return dataclasses.replace(layout, pattern_knots_db=pattern_knots(pattern, layout),
                               pattern_prior_db=cfg.elevation_pattern_correction_db)


def init_given_beam(theta: np.ndarray, layout: EnergyLayout, data: EnergyData, cfg: EnergyConfig) -> np.ndarray:
    """theta with the knots at the pattern's and each reflector's amplitude the median of
    (power - gain) over its usable peaks in the main lobe (the floor as init_beam set it)."""
    assert layout.pattern_knots_db is not None
    sl = layout.slices()
    theta[sl["knots"]] = layout.pattern_knots_db
    with torch.no_grad():
        rng, _, el = geometry(torch.as_tensor(theta), data)
    B, _ = bspline_basis_np(el.numpy(), layout.knot_x0_deg, layout.knot_h_deg, layout.num_knots)
    G = B @ layout.pattern_knots_db
    y = data.peak_db.numpy() + 10.0 * cfg.range_exponent * np.log10(rng.numpy()) - G
    v = np.zeros(len(y), dtype=bool)
    v[data.valid.numpy()] = True
    g = data.group.numpy()
    for k in range(layout.num_groups):
        sel = v & (g == k)
        main = sel & (G >= -cfg.mainlobe_db)
        if sel.any():
            theta[sl["amplitude"].start + k] = float(np.median(y[main if main.any() else sel]))
    return theta


def hold_fixed(free: np.ndarray, layout: EnergyLayout) -> np.ndarray:
    """free without the knots when no correction is learnt."""
    sl = layout.slices()
    free = free.copy()
    if layout.pattern_prior_db <= 0:
        free[sl["knots"]] = False
    return free


def pattern_source(cfg: EnergyConfig) -> str:
    """What the result says about the elevation pattern it used."""
    if cfg.elevation_pattern_file is None:
        return "learnt from this problem"
    how = ("held fixed" if cfg.elevation_pattern_correction_db <= 0
           else f"with a learnt correction (prior std {cfg.elevation_pattern_correction_db:g} dB per knot)")
    return f"given: {cfg.elevation_pattern_file}, {how}"


CHECKED = (0, 1, 5)  # roll, pitch, z: what the elevation pattern moves
WIDEN_TO_DIFFERENCE = 0.5  # a given pattern's roll, pitch, z std is at least this times its difference from the learnt fit


def disagreement(T_given: np.ndarray, T_learnt: np.ndarray, std_learnt: np.ndarray
                 ) -> tuple[str, np.ndarray, np.ndarray]:
    """Between the fits with the pattern given and learnt: the worst of roll, pitch and z by the
    learnt fit's (honest) std, and every parameter's difference (deg, m) and that in the learnt
    std. The learnt fit's std is the scale: were the given pattern right, the two would differ by
    about the learnt one's noise (a known pattern's z bound is about a third of a learnt one's)."""
    from radcal.types import PARAMETER_NAMES

    xyz_g, rpy_g = transform_to_xyz_rpy(T_given)
    xyz_l, rpy_l = transform_to_xyz_rpy(T_learnt)
    diff = np.abs(np.concatenate([rpy_g - rpy_l, xyz_g - xyz_l]))
    ratio = diff / np.maximum(np.asarray(std_learnt, float), 1e-12)
    i = max(CHECKED, key=lambda j: ratio[j])
    return PARAMETER_NAMES[i], diff, ratio


def widen_to_difference(inflation: np.ndarray, std_given: np.ndarray, diff: np.ndarray) -> np.ndarray:
    """The inflation that keeps roll, pitch and z std at least WIDEN_TO_DIFFERENCE times the
    difference from the learnt fit: a wrong pattern moves them by a bias its own curvature does not
    show (a sinc datasheet on an asymmetric beam: z 3.6 cm off at a std of 0.9), and a right one
    differs from the learnt fit by about the learnt fit's noise, which this mostly stays under."""
    out = np.array(inflation, dtype=float)
    for i in CHECKED:
        out[i] *= max(1.0, WIDEN_TO_DIFFERENCE * diff[i] / max(float(std_given[i]), 1e-12))
    return out


def without_given_pattern(config: CalibConfig) -> CalibConfig:
    """config with the elevation pattern learnt (no calib.energy.elevation_pattern_file)."""
    return config.model_copy(update={"energy": config.energy.model_copy(update={"elevation_pattern_file": None})})


def config_for_result(config: CalibConfig, extras: dict) -> CalibConfig:
    """The config a result's refits (the jackknife, the Monte Carlo) must use: without the given
    pattern where the result refused it (extras["energy"]["pattern_check"]), so that they refit
    what was returned."""
    check = (extras.get("energy") or {}).get("pattern_check") or {}
    return without_given_pattern(config) if check.get("refused") else config
