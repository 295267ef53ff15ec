"""Observations whose peak cannot be the reflector's, left out of the range/azimuth terms.

A reflector a few degrees off a narrow elevation beam is tens of dB down two-way, while the part
of its stand (mast, tripod) at the radar's height is inside the beam: the peak near the lidar's
prediction is then the stand's, at its horizontal distance, nearer than the slant range to the
reflector's centre (BENCHMARKS.md, issue 17). After the first joint pass the learnt pattern says
where that happens; those observations lose their range and azimuth terms, and their energy term
too (the stand's power, left in, pulls the beam's skirt and z: measured, docs/method.md). The
energy fit is then checked against reprojection on the same observations. Off by default
(calib.energy.rep_outside_beam_db 0): x better on the development variants, z and weak
geometries worse (BENCHMARKS.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from radcal.config import EnergyConfig
from radcal.types import CalibrationProblem

# leave nothing out when that would leave fewer than this fraction of the observations: the beam
# (or the fit) is then too wrong to say which peaks are the reflector's
MIN_KEPT_FRACTION = 0.25


@dataclass
class OutsideBeam:
    """Which observations' range/azimuth terms count (keep None: all) and the figures behind it."""

    keep: np.ndarray | None
    gain_db: np.ndarray  # (K,) the learnt beam's two-way gain at each target centre
    threshold_db: float
    note: str | None = None
    rows: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))


def outside_beam(gain_db: np.ndarray, cfg: EnergyConfig) -> OutsideBeam:
    """The observations the learnt beam puts more than cfg.rep_outside_beam_db below its peak
    (the pattern's peak is 0 dB: the anchor prior, or the Gaussian's), unless too many."""
    thr = float(cfg.rep_outside_beam_db)
    if thr <= 0:
        return OutsideBeam(None, gain_db, thr, "off (calib.energy.rep_outside_beam_db is 0)")
    out = gain_db < -thr
    K = len(gain_db)
    if not out.any():
        return OutsideBeam(None, gain_db, thr)
    if (K - out.sum()) < MIN_KEPT_FRACTION * K:
        return OutsideBeam(None, gain_db, thr, (
            f"not applied: {int(out.sum())} of {K} observations lie more than {thr:g} dB down the learnt beam, "
            f"which would leave fewer than {MIN_KEPT_FRACTION:.0%}: the beam or the fit is too uncertain to say "
            "which peaks are the reflectors'"))
    return OutsideBeam(~out, gain_db, thr, rows=np.flatnonzero(out))


def excluded_observations(problem: CalibrationProblem, ob: OutsideBeam) -> list[dict]:
    """result.json's record of each observation left out of the range/azimuth terms, and why."""
    return [{"obs_id": int(problem.obs_id[k]), "scene": problem.scene[k], "stop": int(problem.stop[k]),
             "target": int(problem.target[k]), "gain_db": round(float(ob.gain_db[k]), 1),
             "reason": (f"the learnt beam puts the target centre {-ob.gain_db[k]:.0f} dB below its peak "
                        f"(more than {ob.threshold_db:g} dB): the peak is likely its stand's or clutter's; "
                        "left out of the range/azimuth and energy terms")}
            for k in ob.rows]
