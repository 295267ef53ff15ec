"""Calibration and timestamp files of the public datasets radcal.io.importers reads (Boreas,
Oxford Radar RobotCar, RADIATE): their extrinsics in radcal's z-up radar frame, the Boreas radar's
bin size over time, RADIATE's frame times.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from radcal.errors import ConfigError, DatasetError
from radcal.geometry import check_transform, invert_transform, transform_from_xyz_rpy, transform_to_xyz_rpy

BOREAS_RESOLUTION_CHANGE_S = 1_632_182_400  # 2021-09-21 00:00 UTC, pyboreas's `upgrade_time`
BOREAS_RESOLUTION_BEFORE_M = 0.0596
BOREAS_RESOLUTION_AFTER_M = 0.04381
OXFORD_RANGE_RESOLUTION_M = 0.0438
RADIATE_RANGE_RESOLUTION_M = 0.173611
RADIATE_NUM_AZIMUTHS = 400

Z_DOWN_TO_Z_UP = np.diag([1.0, -1.0, -1.0, 1.0])
"""T_radcal_boreas for a radar frame: x forward, y right, z down -> x forward, y left, z up."""

RADIATE_LIDAR_TO_RADAR_YAW_DEG = -90.0
"""RADIATE's Velodyne frame has y forward; a yaw of -90 deg takes it to the radar's x forward."""


def boreas_range_resolution(t_us: int) -> float:
    """The Boreas radar's bin size at a time: 0.0596 m until 2021-09-21, 0.04381 m after."""
    return BOREAS_RESOLUTION_AFTER_M if t_us / 1e6 > BOREAS_RESOLUTION_CHANGE_S else BOREAS_RESOLUTION_BEFORE_M


def read_matrix_txt(path: str | Path) -> NDArray[np.float64]:
    """A 4 x 4 transform written as text (4 rows of 4 numbers)."""
    path = Path(path)
    try:
        values = np.loadtxt(path, dtype=np.float64, ndmin=2)
    except (OSError, ValueError) as exc:
        raise ConfigError(f"cannot read a 4 x 4 transform ({exc})", path) from None
    if values.shape != (4, 4):
        raise ConfigError(f"expected a 4 x 4 transform, found {values.shape[0]} x {values.shape[1]} numbers", path)
    try:
        values = check_transform(values, "the transform", tol=1e-3)  # text files keep ~6 digits
    except Exception as exc:  # noqa: BLE001 - check_transform's own error names the problem
        raise ConfigError(str(exc), path) from None
    u, _, vt = np.linalg.svd(values[:3, :3])  # the nearest rotation, so products stay rigid
    values[:3, :3] = u @ vt
    return values


def boreas_T_radar_lidar(path: str | Path) -> NDArray[np.float64]:
    """calib/T_radar_lidar.txt of a Boreas sequence, converted to radcal's z-up radar frame."""
    return Z_DOWN_TO_Z_UP @ read_matrix_txt(path)


def read_radiate_calib(path: str | Path) -> NDArray[np.float64]:
    """T_radar_lidar from RADIATE's calibration YAML (lidar_calib: T metres, R degrees).

    RADIATE places the radar at the origin and gives the lidar's T and R in the Velodyne's own
    frame (x right, y forward); radcal's radar frame is x forward, so T_radar_lidar is
    Rz(-90 deg) @ T(T, R). Measured on shared/realdata: with it the lidar lies a median 0.35 m from
    bright radar pixels (alignment_score), against 0.57 m with the translation applied after the
    yaw and 1.0-4.2 m with the other quarter turns or a mirror (tests/io/test_importers.py).
    """
    from radcal.config import read_yaml

    doc = read_yaml(path)
    try:
        calib = doc["lidar_calib"]
        t = [float(v) for v in calib["T"]]
        r = [float(v) for v in calib.get("R", [0.0, 0.0, 0.0])]
    except (TypeError, KeyError, ValueError) as exc:
        raise ConfigError(f"not a RADIATE calibration: needs lidar_calib: {{T: [x, y, z], R: [rx, ry, rz]}} ({exc})", path) from None
    if len(t) != 3 or len(r) != 3:
        raise ConfigError("lidar_calib T and R must have 3 values each", path)
    return transform_from_xyz_rpy([0, 0, 0], [0, 0, RADIATE_LIDAR_TO_RADAR_YAW_DEG]) @ transform_from_xyz_rpy(t, r)


def read_radiate_timestamps(path: str | Path) -> dict[int, int]:
    """RADIATE's <sensor>.txt: 'Frame: 000001 Time: 1574859771.744660' -> {frame: t_us}."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise DatasetError(f"cannot read RADIATE timestamps ({exc})", path) from None
    out: dict[int, int] = {}
    for number, line in enumerate(lines, 1):
        if not line.strip():
            continue
        m = re.match(r"\s*Frame:\s*(\d+)\s+Time:\s*([0-9.]+)", line)
        if m is None:
            raise DatasetError(f"line {number} is not 'Frame: NNNNNN Time: SECONDS': {line.strip()!r}", path)
        seconds, _, fraction = m.group(2).partition(".")
        out[int(m.group(1))] = int(seconds) * 1_000_000 + int((fraction + "000000")[:6])
    if not out:
        raise DatasetError("no timestamp in RADIATE timestamp file", path)
    return out


def read_oxford_extrinsics(folder: str | Path, lidar: str = "velodyne_left") -> NDArray[np.float64]:
    """T_radar_lidar from the Oxford SDK's extrinsics/radar.txt and <lidar>.txt (x y z r p y,
    metres and radians, R = Rz Ry Rx, in the vehicle's z-down frame), in radcal's z-up radar frame."""
    folder = Path(folder)

    def pose(name: str) -> NDArray[np.float64]:
        path = folder / f"{name}.txt"
        try:
            values = [float(v) for v in path.read_text(encoding="utf-8").split()]
        except (OSError, ValueError) as exc:
            raise ConfigError(f"cannot read Oxford extrinsics ({exc})", path) from None
        if len(values) != 6:
            raise ConfigError(f"expected 'x y z roll pitch yaw', found {len(values)} numbers", path)
        return transform_from_xyz_rpy(values[:3], np.degrees(values[3:]))

    return Z_DOWN_TO_Z_UP @ invert_transform(pose("radar")) @ pose(lidar)


def initial_guess_of(T_radar_lidar: NDArray[np.float64]) -> dict[str, list[float]]:
    """dataset.yaml's initial_guess (xyz_m, rpy_deg) of a transform."""
    xyz, rpy = transform_to_xyz_rpy(T_radar_lidar)
    return {"xyz_m": [float(v) for v in xyz], "rpy_deg": [float(v) for v in rpy]}
