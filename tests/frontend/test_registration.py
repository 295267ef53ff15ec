from __future__ import annotations

import numpy as np
import pytest

from radcal.config import MapConfig
from radcal.frontend.registration import build_scene_map, open3d_threads, prepare_sweep, register_pair
from radcal.geometry import invert_transform, rotation_angle_deg


def _poses(pose, n, seed=1):
    rng = np.random.default_rng(seed)
    out = [pose([0, 0, 1.0], [0, 0, 0])]
    for _ in range(n - 1):
        out.append(out[-1] @ pose([rng.uniform(1, 3), rng.uniform(-1, 1), 0], [0, 0, rng.uniform(-60, 60)]))
    return out


@pytest.mark.parametrize("backend", ["small_gicp", "open3d"])
def test_fpfh_registers_a_large_turn_without_a_guess(make_frame, pose, backend):
    config = MapConfig(icp_backend=backend)
    T0, T1 = pose([0, 0, 1], [0, 0, 0]), pose([2.5, -1.0, 1], [0, 0, 75])
    a = prepare_sweep(0, make_frame(T0, seed=0).xyz, config)
    b = prepare_sweep(1, make_frame(T1, seed=1).xyz, config)
    pair = register_pair(b, a, config)  # no guesses: FPFH + RANSAC must find it
    truth = invert_transform(T0) @ T1
    assert pair.how == "fpfh"
    assert np.linalg.norm(pair.T_target_source[:3, 3] - truth[:3, 3]) < 0.01
    assert rotation_angle_deg(pair.T_target_source[:3, :3], truth[:3, :3]) < 0.1


@pytest.mark.slow
def test_scene_map_poses_and_dropped_stop(make_frame, pose):
    poses = _poses(pose, 5)
    rng = np.random.default_rng(5)
    junk = rng.uniform(-30, 30, (3000, 3))  # a sweep of noise: must be dropped, and say why

    def sweep(i):
        return junk if i == 2 else make_frame(poses[i], seed=i, fraction=0.4).xyz

    m = build_scene_map("yard", [0, 1, 2, 3, 4], sweep, MapConfig())
    assert m.stop_index == (0, 1, 3, 4)
    assert len(m.dropped) == 1 and "yard stop 2: dropped" in m.dropped[0]
    for k, s in enumerate(m.stop_index):
        T = poses[0] @ m.T_scene_lidar[k]
        assert np.linalg.norm(T[:3, 3] - poses[s][:3, 3]) < 0.01
        assert rotation_angle_deg(T[:3, :3], poses[s][:3, :3]) < 0.1
    assert np.all(m.fitness > 0.8)
    assert m.points.dtype == np.float32 and len(m.points) > 1000


def test_open3d_threads_sets_the_limit_and_restores_it():
    import open3d as o3d

    if not hasattr(o3d.utility, "set_max_threads"):
        pytest.skip("Open3D < 0.20 has no thread limit")
    before = o3d.utility.get_max_threads()
    with open3d_threads(1):
        assert o3d.utility.get_max_threads() == 1
    assert o3d.utility.get_max_threads() == before


def test_scene_map_is_bit_identical_run_to_run(make_frame, pose):
    """The default config (one thread): seeded RANSAC and sequential sums give the same map each time.

    With MapConfig(num_threads=2) this fails (tried 2026-12-13: T_scene_lidar differs), which is
    why the default is 1 (radcal.frontend.registration's docstring).
    """
    poses = _poses(pose, 3, seed=2)

    def sweep(i):
        return make_frame(poses[i], seed=i, fraction=0.2).xyz

    a, b = (build_scene_map("yard", [0, 1, 2], sweep, MapConfig()) for _ in range(2))
    assert a.stop_index == b.stop_index == (0, 1, 2)
    for name in ("T_scene_lidar", "fitness", "rmse_m", "points"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert [e.how for e in a.edges] == [e.how for e in b.edges]
