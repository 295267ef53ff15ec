"""A board-style problem without samples (issue 17): a radar of wide elevation beam (18 deg, as TU
Delft's), a few boards at 2-10 m seen from a handful of stops, about 29 detections, and an initial
guess tilted so that reprojection alone, which barely sees roll, pitch and z from boards at one
height, leaves the targets off the radar plane."""

from __future__ import annotations

import numpy as np

from radcal.geometry import invert_transform, make_transform, transform_from_xyz_rpy
from radcal.types import CalibrationProblem

TRUE_XYZ_M = (0.12, -0.05, -0.08)
TRUE_RPY_DEG = (0.5, 1.5, -1.0)
RANGE_NOISE_M = 0.02
AZIMUTH_NOISE_DEG = 0.4


def make_board_problem(seed: int = 0, num_observations: int = 29, beamwidth_deg: float = 18.0,
                       guess_rpy_deg: tuple[float, float, float] = (-6.0, 14.0, 2.0),
                       guess_xyz_m: tuple[float, float, float] = (0.0, 0.0, 0.1)) -> CalibrationProblem:
    rng = np.random.default_rng(seed)
    T_true = transform_from_xyz_rpy(TRUE_XYZ_M, TRUE_RPY_DEG)
    T_lr = invert_transform(T_true)  # T_lidar_radar
    T, r_meas, az_meas, stop, target = [], [], [], [], []
    boards = 4
    while len(T) < num_observations:
        k = len(T)
        r = rng.uniform(2.0, 10.0)
        az = np.radians(rng.uniform(-35.0, 35.0))
        h = rng.uniform(-0.05, 0.05)  # boards at about the radar's height: inside the beam, little to fix z and pitch
        p_radar = np.array([r * np.cos(az), r * np.sin(az), h])
        p_lidar = T_lr[:3, :3] @ p_radar + T_lr[:3, 3]
        T.append(make_transform(np.eye(3), p_lidar))
        rho = np.linalg.norm(p_radar)
        r_meas.append(rho + rng.normal(0.0, RANGE_NOISE_M))
        az_meas.append(np.arctan2(p_radar[1], p_radar[0]) + np.radians(rng.normal(0.0, AZIMUTH_NOISE_DEG)))
        stop.append(k // boards)
        target.append(k % boards)
    K = len(T)
    return CalibrationProblem(
        obs_id=np.arange(K, dtype=np.int64), scene=("boards",) * K, stop=np.array(stop, dtype=np.int64),
        target=np.array(target, dtype=np.int64), T_lidar_target=np.stack(T), radar_range_m=np.array(r_meas),
        radar_azimuth_rad=np.array(az_meas),
        T_radar_lidar_initial=transform_from_xyz_rpy(
            np.add(TRUE_XYZ_M, guess_xyz_m), np.add(TRUE_RPY_DEG, guess_rpy_deg)),
        circumradius_m=0.3, elevation_beamwidth_deg=beamwidth_deg, azimuth_beamwidth_deg=1.8,
        T_radar_lidar_true=T_true,
    )
