"""Is an input plausible? Rules shared by the readers (issue 19): a number that is NaN or infinite,
an extrinsic whose lever arm or angles cannot be a rig's, a lidar frame whose declared fields make
it garbage. Each returns what is wrong (for the reader's one-line error) or nothing.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from radcal.errors import SensorFileError
from radcal.types import LidarFrame

MAX_LEVER_ARM_M = 100.0  # a radar and a lidar on one rig are metres apart; 100 m is a generous bound

# Lidar plausibility, measured (tests/io/test_lidar_files.py keeps the real files and the simulator's
# frames passing): real and simulated frames have at most 1.8% of points over 10 m above or below the sensor (Ouster OS-1-128), none beyond 1 km, no
# negative intensity; each wrong layout tried (3/5/6 floats read as 4, 4 as 3 or 6) gives 16-63%
# negative intensities, or, without an intensity, 10-50% of the points over 10 m high. Heights are
# the weaker evidence (a street canyon, a hillside), so with clean intensities only "most" counts.
HIGH_POINT_M = 10.0
MAX_HIGH_SHARE = 0.08  # no intensity field to check
MAX_HIGH_SHARE_WITH_INTENSITY = 0.5
FAR_POINT_M = 1000.0
MAX_FAR_SHARE = 0.01
MAX_BAD_INTENSITY_SHARE = 0.01


def non_finite_key(value: object, key: str = "") -> tuple[str, float] | None:
    """(dotted key, value) of the first NaN or infinite number in a nested mapping/list, else None."""
    if isinstance(value, dict):
        items: Any = ((f"{key}.{k}" if key else str(k), v) for k, v in value.items())
    elif isinstance(value, (list, tuple)):
        items = ((f"{key}[{i}]", v) for i, v in enumerate(value))
    elif isinstance(value, float) and not math.isfinite(value):
        return key, value
    else:
        return None
    for sub_key, sub in items:
        found = non_finite_key(sub, sub_key)
        if found is not None:
            return found
    return None


def extrinsic_problem(name: str, xyz_m: Sequence[float], rpy_deg: Sequence[float]) -> str | None:
    """What makes a T_radar_lidar as given (xyz_m, rpy_deg) implausible, or None: a lever arm
    beyond MAX_LEVER_ARM_M, an angle beyond one turn."""
    distance = math.hypot(*xyz_m)  # no overflow to inf
    if distance > MAX_LEVER_ARM_M:
        return (f"'{name}.xyz_m' puts the lidar {distance:g} m from the radar: metres are expected, and a rig's "
                f"lever arm within {MAX_LEVER_ARM_M:g} m")
    for i, angle in enumerate(rpy_deg):
        if abs(angle) > 360:
            return f"'{name}.rpy_deg[{i}]' is {angle:g}: degrees within one turn [-360, 360] are expected"
    return None


def implausibilities(frame: LidarFrame) -> list[str]:
    """What makes a frame implausible as a lidar's (heights of tens of metres in many points, points
    beyond any lidar's reach, negative or NaN intensities); empty when nothing does."""
    reasons = []
    has_intensity = frame.intensity is not None and len(frame.intensity) > 0
    high = float(np.mean(np.abs(frame.xyz[:, 2]) > HIGH_POINT_M))
    if high > (MAX_HIGH_SHARE_WITH_INTENSITY if has_intensity else MAX_HIGH_SHARE):
        reasons.append(f"{100 * high:.0f}% of the points are over {HIGH_POINT_M:g} m above or below the sensor")
    far = float(np.mean(np.linalg.norm(frame.xyz, axis=1) > FAR_POINT_M))
    if far > MAX_FAR_SHARE:
        reasons.append(f"{100 * far:.0f}% of the points are beyond {FAR_POINT_M:g} m")
    if has_intensity:
        bad = float(np.mean(~(np.asarray(frame.intensity) >= 0)))
        if bad > MAX_BAD_INTENSITY_SHARE:
            reasons.append(f"{100 * bad:.0f}% of the intensities are negative or NaN")
    return reasons


def check_plausible(frame: LidarFrame, fields: Sequence[str], path: Path, layout: str) -> LidarFrame:
    """The frame, or a SensorFileError naming the fields assumed and how to set them."""
    reasons = implausibilities(frame)
    if not reasons:
        return frame
    raise SensorFileError(
        f"read as {layout} ({', '.join(fields)}) the points look wrong: {'; '.join(reasons)}; declare the file's "
        "fields (dataset.yaml lidar.fields, e.g. [x, y, z] for 3 float32 a point; radcal inspect --fields), or set "
        "lidar.check_plausibility: false in dataset.yaml if the data are right",
        path,
    )
