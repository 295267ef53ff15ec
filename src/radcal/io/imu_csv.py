"""A dataset scene's imu.csv (docs/formats.md): t_us,wx,wy,wz,ax,ay,az in rad/s and m/s^2."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from radcal.errors import DatasetError
from radcal.io.atomic import write_text_atomic
from radcal.types import ImuData

IMU_COLUMNS = ("t_us", "wx", "wy", "wz", "ax", "ay", "az")


def imu_to_csv(imu: ImuData) -> str:
    """imu.csv text: t_us,wx,wy,wz,ax,ay,az; floats with 17 significant digits (exact round trip)."""
    t = np.asarray(imu.t_us, dtype=np.int64)
    gyro = np.asarray(imu.gyro, dtype=np.float64).reshape(-1, 3)
    accel = np.asarray(imu.accel, dtype=np.float64).reshape(-1, 3)
    if not (len(t) == len(gyro) == len(accel)):
        raise DatasetError(f"IMU data has {len(t)} times, {len(gyro)} gyro and {len(accel)} accel rows")
    lines = [",".join(IMU_COLUMNS)]
    values = np.concatenate([gyro, accel], axis=1)
    lines += [f"{ti}," + ",".join(repr(float(v)) for v in row) for ti, row in zip(t.tolist(), values)]
    return "\n".join(lines) + "\n"


def write_imu_csv(path: str | Path, imu: ImuData) -> Path:
    return write_text_atomic(path, imu_to_csv(imu))


def read_imu_csv(path: str | Path) -> ImuData:
    """Read imu.csv (header t_us,wx,wy,wz,ax,ay,az; rad/s and m/s^2)."""
    path = Path(path)
    try:
        with open(path, encoding="utf-8") as fh:
            header = [h.strip() for h in fh.readline().strip().split(",")]
    except OSError as exc:
        raise DatasetError(f"cannot read IMU file ({exc})", path) from None
    if header != list(IMU_COLUMNS):
        raise DatasetError(f"IMU CSV header is '{','.join(header)}', expected '{','.join(IMU_COLUMNS)}'", path)
    try:
        t_us = np.loadtxt(path, delimiter=",", skiprows=1, usecols=0, dtype=np.int64, ndmin=1)
        values = np.loadtxt(path, delimiter=",", skiprows=1, usecols=range(1, 7), dtype=np.float64, ndmin=2)
    except ValueError as exc:
        raise DatasetError(f"cannot parse IMU CSV ({exc})", path) from None
    if len(t_us) and np.any(np.diff(t_us) <= 0):
        k = int(np.flatnonzero(np.diff(t_us) <= 0)[0]) + 1
        raise DatasetError(f"IMU times must increase; row {k + 1} has t_us {t_us[k]} after {t_us[k - 1]}", path)
    if not np.all(np.isfinite(values)):
        raise DatasetError("IMU CSV has NaN or infinite values", path)
    return ImuData(t_us=t_us, gyro=values[:, :3].copy(), accel=values[:, 3:].copy())
