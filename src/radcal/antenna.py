"""A radar antenna's one-way power pattern in one plane, shared by the simulator (which draws scans
with it) and the report (which draws a simulated problem's true pattern beside the learnt one)."""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from radcal.config import StrictModel

FloatArray = NDArray[np.float64]
_FOUR_LN2 = 4.0 * np.log(2.0)


class PatternSpec(StrictModel):
    """A one-way antenna power pattern in one plane (azimuth or elevation), as a function of angle.

    `beamwidth_deg` is the one-way half-power (-3 dB) width, the datasheet convention; the radar
    applies the pattern twice (transmit and receive). Kinds:
    - `gaussian_floor`: exp(-4 ln2 (theta/bw)^2) plus a constant sidelobe floor;
    - `sinc`: sinc^2 of a uniform aperture (two-way sinc^4), first sidelobe -13.3 dB, plus floor;
    - `asymmetric`: Gaussian with its own widths above and below a boresight tilted by `tilt_deg`;
    - `table`: linear interpolation of `table_db` at `table_deg` (outside: the end values).
    `tilt_deg` shifts the boresight for every kind (an antenna mounted off its nominal axis).
    """

    kind: Literal["gaussian_floor", "sinc", "asymmetric", "table"] = "sinc"
    beamwidth_deg: float = Field(1.8, gt=0, lt=90)
    floor_db: float = Field(-30.0, le=0)  # far sidelobes and null filling, one-way
    tilt_deg: float = 0.0
    upper_beamwidth_deg: float | None = Field(None, gt=0, lt=90)  # asymmetric: above boresight
    lower_beamwidth_deg: float | None = Field(None, gt=0, lt=90)  # asymmetric: below boresight
    table_deg: list[float] = Field(default_factory=list)
    table_db: list[float] = Field(default_factory=list)


def pattern_gain(spec: PatternSpec, angle_rad: FloatArray) -> FloatArray:
    """One-way power gain (1 on boresight) of the pattern at angles (rad) off the nominal axis."""
    theta = np.degrees(np.asarray(angle_rad, dtype=float)) - spec.tilt_deg
    floor = 10.0 ** (spec.floor_db / 10.0)
    bw = spec.beamwidth_deg
    if spec.kind == "gaussian_floor":
        g = np.exp(-_FOUR_LN2 * (theta / bw) ** 2)
    elif spec.kind == "sinc":
        # Uniform aperture: one-way power sinc^2, half power at theta = bw / 2 (np.sinc(0.443) ^ 2 = 0.5).
        g = np.sinc(0.886 * theta / bw) ** 2
    elif spec.kind == "asymmetric":
        up = spec.upper_beamwidth_deg or bw
        down = spec.lower_beamwidth_deg or bw
        g = np.exp(-_FOUR_LN2 * (theta / np.where(theta >= 0, up, down)) ** 2)
    elif spec.kind == "table":
        if len(spec.table_deg) < 2 or len(spec.table_deg) != len(spec.table_db):
            from radcal.errors import ConfigError

            raise ConfigError("a 'table' antenna pattern needs table_deg and table_db of equal length >= 2")
        return 10.0 ** (np.interp(theta, spec.table_deg, spec.table_db) / 10.0)
    else:  # pragma: no cover - pydantic restricts kind
        raise ValueError(spec.kind)
    return g * (1.0 - floor) + floor


def two_way_gain_db(spec: PatternSpec, angle_rad: FloatArray) -> FloatArray:
    """The two-way (transmit and receive) gain in dB of a one-way pattern."""
    return 20.0 * np.log10(pattern_gain(spec, angle_rad))


def flat_top_limit_rad(beamwidth_rad: float, row_step_rad: float) -> float:
    """The widest azimuth span that the cells within half a dB of an unclipped return's peak can
    cover: the main lobe's one-way -0.5 dB width (a Gaussian lobe's bw sqrt(0.5 / 3); the two-way
    one is narrower) plus one row of sampling. A wider flat top is the receiver's compression: the
    main lobe and its sidelobes pressed to one level (real Navtech scans top out near 68 dB)."""
    return float(beamwidth_rad * np.sqrt(0.5 / 3.0) + row_step_rad)
