from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

from radcal.geometry import rotation_angle_deg, transform_to_xyz_rpy
from radcal.io.dataset import open_dataset
from radcal.io.problem import read_problem
from radcal.sim import make_config, simulate_dataset, simulate_problem

from .conftest import QUICK_SMALL


def _digest(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(root.rglob("*")) if p.is_file()}


def test_dataset_reads_back_with_its_ground_truth(quick_dataset):
    cfg = make_config("quick")
    ds = open_dataset(quick_dataset)
    assert list(ds.scenes) == ["scene_00", "scene_01"]
    gt = ds.ground_truth
    assert gt is not None
    xyz, rpy = transform_to_xyz_rpy(gt.T_radar_lidar)
    assert np.allclose(xyz, cfg.mount.xyz_m) and np.allclose(rpy, cfg.mount.rpy_deg)
    guess = ds.config.initial_guess.as_matrix()
    assert 1.0 < rotation_angle_deg(guess[:3, :3], gt.T_radar_lidar[:3, :3]) < 2.0  # 1 deg per axis
    assert np.allclose(np.abs(guess[:3, 3] - gt.T_radar_lidar[:3, 3]), 0.05)
    for scene in ds.scenes:
        radar_t = ds.radar_timestamps(scene)
        lidar_t = ds.lidar_timestamps(scene)
        windows = gt.static_windows_us[scene]
        assert len(windows) == cfg.scene.stops and len(gt.T_scene_target[scene]) == 3
        assert set(gt.T_scene_lidar[scene]) == set(lidar_t.tolist())
        for start, end in windows:
            inside_radar = (radar_t >= start) & (radar_t + 250_000 <= end)
            inside_lidar = (lidar_t >= start) & (lidar_t + 100_000 <= end)
            assert inside_radar.sum() >= 3 and inside_lidar.sum() == cfg.motion.static_lidar_frames
            assert ((lidar_t + 100_000 < start) & (lidar_t > start - 1_000_000)).sum() >= 1  # moving before
            assert ((lidar_t > end) & (lidar_t < end + 1_000_000)).sum() >= 1  # and after
        scan = ds.load_radar(scene, int(radar_t[0]))
        assert scan.power.shape == (400, cfg.radar.num_bins) and scan.timestamp_us == radar_t[0]
        frame = ds.load_lidar(scene, int(lidar_t[0]))
        assert frame.num_points > 1000 and frame.intensity is not None
        imu = ds.load_imu(scene)
        assert imu is not None and np.median(np.diff(imu.t_us)) == 5000
        start, end = windows[0]
        still = (imu.t_us >= start) & (imu.t_us <= end)
        assert np.std(imu.gyro[still, 2]) < 0.005 and np.std(imu.accel[still, 0]) < 0.04
        assert np.abs(imu.gyro[~still, 2]).max() > 0.1  # it turns between stops
        assert np.mean(imu.accel[:, 2]) == pytest.approx(9.81, abs=0.1)


def test_same_seed_same_bytes_other_seed_other_bytes(tmp_path):
    a = _digest(simulate_dataset(tmp_path / "a", "quick", 11, **QUICK_SMALL))
    b = _digest(simulate_dataset(tmp_path / "b", "quick", 11, **QUICK_SMALL))
    c = _digest(simulate_dataset(tmp_path / "c", "quick", 12, **QUICK_SMALL))
    assert a == b
    assert len(a) > 10
    assert a != c


def test_problem_matches_the_geometry_and_round_trips(tmp_path):
    problem = simulate_problem(tmp_path / "p", "quick", 3)
    assert problem.num_observations >= 10 and problem.has_samples
    T = problem.T_radar_lidar_true
    c = problem.T_lidar_target[:, :3, 3] @ T[:3, :3].T + T[:3, 3]
    range_err = problem.radar_range_m - np.linalg.norm(c, axis=1)
    az_err = np.angle(np.exp(1j * (problem.radar_azimuth_rad - np.arctan2(c[:, 1], c[:, 0]))))
    # lidar centre noise 1 cm; the radar peak within the clutter-peak gate (0.15 m, 1.5 rows)
    # and, typically, within a bin and a fraction of an azimuth step
    assert np.abs(range_err).max() < 0.15 + 0.05 and np.std(range_err) < 0.04
    assert np.degrees(np.abs(az_err)).max() < 1.5 * 0.9 + 0.3 and np.degrees(np.std(az_err)) < 0.3
    # samples lie within the sample radius of their observation's centre
    centre = np.c_[problem.radar_range_m * np.cos(problem.radar_azimuth_rad), problem.radar_range_m * np.sin(problem.radar_azimuth_rad)]
    d = np.linalg.norm(problem.sample_xyz_radar[:, :2] - centre[problem.sample_obs_index], axis=1)
    assert d.max() <= 0.6 + 1e-9 and np.all(problem.sample_xyz_radar[:, 2] == 0)
    assert problem.sample_energy.max() > 100  # the reflector itself is among them
    back = read_problem(tmp_path / "p")
    assert back.num_observations == problem.num_observations
    assert np.allclose(back.T_radar_lidar_true, T, atol=1e-6)
    assert np.allclose(back.radar_range_m, problem.radar_range_m, atol=1e-6)


def test_targets_in_the_written_scans_are_where_the_ground_truth_puts_them(quick_dataset):
    """End to end through the files: encoder -> azimuth convention, range of bin i, poses."""
    from radcal.geometry import invert_transform

    ds = open_dataset(quick_dataset)
    gt = ds.ground_truth
    res = ds.config.radar.range_resolution_m
    checked = 0
    for scene in ds.scenes:
        radar_t, lidar_t = ds.radar_timestamps(scene), ds.lidar_timestamps(scene)
        for start, end in gt.static_windows_us[scene]:
            t_radar = int(radar_t[(radar_t >= start) & (radar_t + 250_000 <= end)][0])
            t_lidar = int(lidar_t[(lidar_t >= start) & (lidar_t + 100_000 <= end)][0])
            T_radar_scene = gt.T_radar_lidar @ invert_transform(gt.T_scene_lidar[scene][t_lidar])
            scan = ds.load_radar(scene, t_radar)
            for T in gt.T_scene_target[scene].values():
                p = T_radar_scene[:3, :3] @ T[:3, 3] + T_radar_scene[:3, 3]
                az = np.arctan2(p[1], p[0])
                row = int(np.argmin(np.abs(np.angle(np.exp(1j * (scan.azimuth_rad - az))))))
                bin_f = (np.linalg.norm(p) - scan.range_offset_m) / res - 0.5
                bins = np.arange(int(bin_f) - 23, int(bin_f) + 24)
                rows = (row + np.arange(-3, 4)) % scan.num_azimuths
                win = scan.power[np.ix_(rows, np.clip(bins, 0, scan.num_bins - 1))]
                i, j = np.unravel_index(np.argmax(win), win.shape)
                # A reflector far out of the beam can be outshone by its own tripod mast in the
                # main lobe just below it (physics, not a bug): check those in or near the beam.
                elevation_deg = np.degrees(np.arcsin(p[2] / np.linalg.norm(p)))
                if win[i, j] < 60 or abs(elevation_deg) > 4.0:
                    continue
                checked += 1
                plateau = bins[win[i] == win[i, j]]
                assert abs(plateau.mean() - bin_f) <= 1.0 and abs(i - 3) <= 1
    assert checked >= 6
