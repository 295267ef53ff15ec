"""Lidar point fields by name, and the LidarFrame built from one file's named columns.

Field names are matched case-insensitively to LidarFrame's: x, y, z; intensity (also `i`,
`intensities`); ring (also `r`, `ring_id`, `laser_id`, `channel`); per-point time (also `t`,
`time_s`, `timestamp`, `timestamps`), in seconds. Other fields are read and ignored.

Per-point time: LidarFrame.time_s is relative to the frame's timestamp. A time field whose values
exceed ABSOLUTE_TIME_THRESHOLD_S is taken as absolute (epoch) seconds, as in PJLab's PCD and
ROS-converted clouds, and made relative; smaller values are taken as already relative (Boreas's
.bin `time` field is seconds since the file name's timestamp).
"""

from __future__ import annotations

import logging
import re
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from radcal.errors import SensorFileError
from radcal.types import LidarFrame

log = logging.getLogger("radcal.io.lidar_files")  # why: the CLI prints the logger name; keep it as before the split

DEFAULT_BIN_FIELDS = ("x", "y", "z", "intensity")
BOREAS_BIN_FIELDS = ("x", "y", "z", "intensity", "ring", "time")
RADIATE_CSV_FIELDS = ("x", "y", "z", "intensity", "ring")
LIDAR_SUFFIXES = (".bin", ".pcd", ".ply", ".npy", ".csv")
ABSOLUTE_TIME_THRESHOLD_S = 1e5  # a day: no sweep lasts that long, every epoch time exceeds it

_ALIASES = {
    "x": "x",
    "y": "y",
    "z": "z",
    "intensity": "intensity",
    "intensities": "intensity",
    "i": "intensity",
    "ring": "ring",
    "r": "ring",
    "ring_id": "ring",
    "laser_id": "ring",
    "channel": "ring",
    "time": "time",
    "t": "time",
    "time_s": "time",
    "timestamp": "time",
    "timestamps": "time",
}


def canonical_field(name: str) -> str | None:
    """LidarFrame's name for a file's field name (x, y, z, intensity, ring, time), or None."""
    return _ALIASES.get(name.strip().lower())


def _timestamp_from_name(path: Path) -> int | None:
    return int(path.stem) if re.fullmatch(r"\d+", path.stem) else None


def frame_from_columns(
    columns: dict[str, NDArray],
    path: str | Path,
    timestamp_us: int | None = None,
) -> LidarFrame:
    """Build a LidarFrame from named columns of one file (names as in the file; aliases resolved).

    timestamp_us: the frame's time; default the file name's digits, else the earliest absolute
    per-point time, else 0.
    """
    path = Path(path)
    named: dict[str, NDArray] = {}
    for name, values in columns.items():
        key = canonical_field(name)
        if key is not None and key not in named:
            named[key] = np.asarray(values).reshape(-1)
    missing = [k for k in ("x", "y", "z") if k not in named]
    if missing:
        raise SensorFileError(
            f"lidar file has no {', '.join(missing)} field (fields: {', '.join(columns) or 'none'})", path
        )
    xyz = np.stack([named["x"], named["y"], named["z"]], axis=1).astype(np.float64)
    if xyz.shape[0] == 0:
        raise SensorFileError("lidar file holds no points", path)
    finite = np.all(np.isfinite(xyz), axis=1)
    num_dropped = int(xyz.shape[0] - finite.sum())
    if num_dropped == xyz.shape[0]:
        raise SensorFileError(f"lidar file holds no finite point (all {num_dropped} are NaN or infinite)", path)
    if num_dropped:
        log.debug("%s: dropped %d of %d points with non-finite x, y or z", path, num_dropped, xyz.shape[0])
    xyz = xyz[finite]

    intensity = named["intensity"][finite].astype(np.float64) if "intensity" in named else None
    ring = None
    if "ring" in named:
        ring_f = named["ring"][finite].astype(np.float64)
        if not np.all(np.isfinite(ring_f)) or np.any(np.abs(ring_f) > 65535):
            raise SensorFileError("ring field has NaN, infinite or out-of-range values (a beam index is 0..65535)", path)
        ring = np.rint(ring_f).astype(np.int64)

    if timestamp_us is None:
        timestamp_us = _timestamp_from_name(path)
    time_s = None
    if "time" in named:
        t = named["time"][finite].astype(np.float64)
        absolute = bool(np.nanmax(np.abs(t)) > ABSOLUTE_TIME_THRESHOLD_S) if np.any(np.isfinite(t)) else False
        if absolute:
            if timestamp_us is None:
                timestamp_us = int(np.floor(np.nanmin(t) * 1e6))
            time_s = t - timestamp_us / 1e6  # float64 epoch seconds resolve ~0.2 us: enough
        else:
            time_s = t
    return LidarFrame(
        timestamp_us=int(timestamp_us or 0), xyz=xyz, intensity=intensity, ring=ring, time_s=time_s
    )
