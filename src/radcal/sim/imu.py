"""IMU: gyro and accelerometer of the planar robot, with white noise and a constant bias.

The IMU sits at `xyz_in_lidar_m` in the lidar frame with the lidar's axes (the OS1's internal
IMU). Specific force f = R^T (a - g) with g = (0, 0, -9.81) m/s^2 and a the acceleration of the
IMU point, including the lever-arm terms of turning (tangential and centripetal). At stops the
true motion is exactly zero, so the readings there are bias plus noise.
"""

from __future__ import annotations

import numpy as np

from radcal.sim.presets import ImuModelSpec
from radcal.sim.scene import Trajectory
from radcal.types import ImuData

GRAVITY_M_S2 = 9.81


def simulate_imu(trajectory: Trajectory, spec: ImuModelSpec, rng: np.random.Generator) -> ImuData:
    """Samples at spec.rate_hz over the whole trajectory (scene time from 0)."""
    n = int(np.floor(trajectory.end_s * spec.rate_hz)) + 1
    t_us = np.round(np.arange(n) * 1e6 / spec.rate_hz).astype(np.int64)
    p = trajectory.planar(t_us * 1e-6)
    yaw, w, dw = p["yaw"], p["yaw_rate"], p["yaw_acc"]
    c, s = np.cos(yaw), np.sin(yaw)
    ox, oy = spec.xyz_in_lidar_m[0], spec.xyz_in_lidar_m[1]
    lever = np.stack([c * ox - s * oy, s * ox + c * oy], axis=1)  # R o in the scene (xy)
    perp = np.stack([-lever[:, 1], lever[:, 0]], axis=1)  # z x (R o)
    a_xy = p["axy"] + dw[:, None] * perp - (w**2)[:, None] * lever
    # Body frame: rotate the scene acceleration by -yaw; z carries gravity only (flat ground).
    fx = c * a_xy[:, 0] + s * a_xy[:, 1]
    fy = -s * a_xy[:, 0] + c * a_xy[:, 1]
    accel = np.stack([fx, fy, np.full(n, GRAVITY_M_S2)], axis=1)
    gyro = np.stack([np.zeros(n), np.zeros(n), w], axis=1)
    gyro = gyro + rng.normal(0.0, spec.gyro_bias_rad_s, 3) + rng.normal(0.0, spec.gyro_noise_rad_s, (n, 3))
    accel = accel + rng.normal(0.0, spec.accel_bias_m_s2, 3) + rng.normal(0.0, spec.accel_noise_m_s2, (n, 3))
    return ImuData(t_us=t_us, gyro=gyro, accel=accel)
