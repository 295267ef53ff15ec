"""Synthetic inputs for the front-end tests: a structured scene of planes and boxes, IMU traces."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import numpy as np
import pytest

from radcal.geometry import invert_transform, transform_from_xyz_rpy, transform_points
from radcal.types import ImuData, LidarFrame


def _box_surface(rng: np.random.Generator, centre, size, n: int) -> np.ndarray:
    """n points on the surface of an axis-aligned box."""
    size = np.asarray(size, float)
    faces = rng.integers(0, 6, n)
    u = rng.uniform(-0.5, 0.5, (n, 3)) * size
    axis = faces // 2
    sign = np.where(faces % 2 == 0, -0.5, 0.5)
    u[np.arange(n), axis] = sign * size[axis]
    return u + np.asarray(centre, float)


def synthetic_scene(seed: int = 0, n_ground: int = 20000) -> np.ndarray:
    """(N, 3) points of a yard: ground, two walls and a dozen boxes of various sizes."""
    rng = np.random.default_rng(seed)
    parts = [np.column_stack([rng.uniform(-25, 25, n_ground), rng.uniform(-25, 25, n_ground), np.zeros(n_ground)])]
    wall_n = 8000
    parts.append(np.column_stack([np.full(wall_n, 20.0), rng.uniform(-20, 20, wall_n), rng.uniform(0, 4, wall_n)]))
    parts.append(np.column_stack([rng.uniform(-20, 15, wall_n), np.full(wall_n, -18.0), rng.uniform(0, 3, wall_n)]))
    for _ in range(14):
        c = np.array([rng.uniform(-15, 15), rng.uniform(-15, 15), 0.0])
        size = rng.uniform(0.5, 3.0, 3)
        c[2] = size[2] / 2
        parts.append(_box_surface(rng, c, size, 2500))
    return np.concatenate(parts)


@pytest.fixture(scope="session")
def scene_points() -> np.ndarray:
    return synthetic_scene(0)


@pytest.fixture(scope="session")
def make_frame(scene_points) -> Callable[..., LidarFrame]:
    """make_frame(T_scene_lidar, seed, noise_m, max_range_m) -> LidarFrame seen from that pose."""

    def make(T_scene_lidar, seed: int = 0, noise_m: float = 0.005, max_range_m: float = 30.0, t_us: int = 0, fraction: float = 0.8):
        rng = np.random.default_rng(seed)
        pts = transform_points(invert_transform(T_scene_lidar), scene_points)
        keep = (np.linalg.norm(pts, axis=1) < max_range_m) & (rng.random(len(pts)) < fraction)
        pts = pts[keep] + rng.normal(0, noise_m, (int(keep.sum()), 3))
        return LidarFrame(timestamp_us=t_us, xyz=pts)

    return make


def imu_trace(
    windows_s: list[tuple[float, float]], duration_s: float, rate_hz: float = 200.0, seed: int = 0
) -> ImuData:
    """IMU at rest inside windows_s, driving (turning, accelerating) elsewhere; with white noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(0, duration_s, 1 / rate_hz)
    static = np.zeros(len(t), bool)
    for a, b in windows_s:
        static |= (t >= a) & (t <= b)
    gyro = np.where(static[:, None], 0.0, np.column_stack([0.01 * np.sin(3 * t), 0.02 * np.cos(2 * t), 0.3 * np.sin(0.7 * t + 0.3)]))
    accel = np.tile([0.0, 0.0, 9.81], (len(t), 1))
    accel[~static, 0] += 0.8 * np.sin(1.3 * t[~static])
    gyro = gyro + rng.normal(0, 0.003, gyro.shape)
    accel = accel + rng.normal(0, 0.02, accel.shape)
    return ImuData(t_us=(t * 1e6).astype(np.int64), gyro=gyro, accel=accel)


@pytest.fixture(scope="session")
def make_imu() -> Callable[..., ImuData]:
    return imu_trace


@pytest.fixture(scope="session")
def pose() -> Callable[..., np.ndarray]:
    return transform_from_xyz_rpy


@pytest.fixture
def one_open3d_thread() -> Iterator[None]:
    """Open3D on one thread, as the pipeline's targets stage runs it: on more its RANSAC plane
    segmentation (the plate fit's starts) is not reproducible run to run (BENCHMARKS.md, session 31)."""
    from radcal.frontend.registration import open3d_threads

    with open3d_threads(1):
        yield
