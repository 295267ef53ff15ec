from __future__ import annotations

import numpy as np

from radcal.geometry import transform_points
from radcal.sim.lidar import OS1_128_BEAM_ALTITUDE_DEG, LidarSimulator


def _scene_points(frame, T_cols, lidar):
    """Points of a frame in the scene frame, each with its own column's pose."""
    column = np.round(frame.time_s / lidar.spec.frame_period_s * lidar.spec.columns).astype(int)
    R, t = T_cols[column, :3, :3], T_cols[column, :3, 3]
    return np.einsum("nij,nj->ni", R, frame.xyz) + t


def test_beam_table_is_the_os1_128():
    assert len(OS1_128_BEAM_ALTITUDE_DEG) == 128
    assert OS1_128_BEAM_ALTITUDE_DEG[0] == 20.95 and OS1_128_BEAM_ALTITUDE_DEG[-1] == -21.82


def test_static_frame_lies_on_the_surfaces_within_the_noise(quick_scene):
    cfg, scene, _ = quick_scene
    lidar = LidarSimulator(scene, cfg.lidar)
    s, _e = scene.trajectory.stops_s[0]
    T_cols = scene.trajectory.T_scene_lidar(s + 0.2 + lidar.column_time_s)
    frame = lidar.frame(T_cols, 123, np.random.default_rng(0))
    assert frame.num_points > 0.3 * cfg.lidar.columns * 128 / cfg.lidar.beam_stride
    assert np.linalg.norm(frame.xyz, axis=1).min() >= cfg.lidar.min_range_m - 0.1
    d = lidar.distance_to_surfaces(transform_points(T_cols[0], frame.xyz))
    # range noise is 1.5-3 cm (1 sigma): 4 sigma of the weakest returns bounds nearly all points
    assert np.quantile(d, 0.99) < 4 * cfg.lidar.range_noise_weak_m
    # along each ray the error is the range noise: unbiased, 1.5-3 cm
    r = np.linalg.norm(frame.xyz, axis=1)
    dirs = frame.xyz / r[:, None]
    t_hit, _, _ = lidar.cast(np.broadcast_to(T_cols[0, :3, 3], dirs.shape), dirs @ T_cols[0, :3, :3].T)
    err = r - t_hit
    assert abs(np.mean(err)) < 0.002
    assert cfg.lidar.range_noise_m <= np.std(err) <= cfg.lidar.range_noise_weak_m
    assert frame.intensity is not None and frame.intensity.max() > 0


def test_moving_frame_is_distorted_and_static_frame_is_not(quick_scene):
    cfg, scene, _ = quick_scene
    lidar = LidarSimulator(scene, cfg.lidar.model_copy(update={"range_noise_m": 0.0, "range_noise_weak_m": 0.0}))
    s, e = scene.trajectory.stops_s[0]
    out = {}
    for name, t0 in (("static", s + 0.2), ("moving", e + 0.25)):
        T_cols = scene.trajectory.T_scene_lidar(t0 + lidar.column_time_s)
        frame = lidar.frame(T_cols, 0, np.random.default_rng(0))
        exact = _scene_points(frame, T_cols, lidar)
        standing = exact[:, 2] > 0.3  # off the ground: sliding along the ground would hide the smear
        one_pose = lidar.distance_to_surfaces(transform_points(T_cols[0], frame.xyz[standing]))
        per_column = lidar.distance_to_surfaces(exact[standing])
        out[name] = (np.quantile(one_pose, 0.9), np.quantile(per_column, 0.9))
    assert out["static"][0] < 1e-3 and out["static"][1] < 1e-3
    assert out["moving"][1] < 1e-3  # each column is exact in its own pose...
    assert out["moving"][0] > 0.02, out  # ...but the frame as one rigid cloud is smeared by the motion


def test_same_seed_same_frame(quick_scene):
    cfg, scene, _ = quick_scene
    lidar = LidarSimulator(scene, cfg.lidar)
    T_cols = scene.trajectory.T_scene_lidar(1.0 + lidar.column_time_s)
    a = lidar.frame(T_cols, 0, np.random.default_rng(3))
    b = lidar.frame(T_cols, 0, np.random.default_rng(3))
    assert np.array_equal(a.xyz, b.xyz) and np.array_equal(a.intensity, b.intensity)
