"""bench_centre_sensitivity's centre errors: each kind moves the centres as its docstring says, the
same at every stop that sees a target."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

ROOT = Path(__file__).resolve().parents[2]


def _load():
    sys.path.insert(0, str(ROOT / "benchmarks"))
    spec = importlib.util.spec_from_file_location("bench_centre_sensitivity", ROOT / "benchmarks" / "bench_centre_sensitivity.py")
    module = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def sens():
    return _load()


def _poses(n: int = 6) -> np.ndarray:
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.random(n, random_state=3).as_matrix()
    T[:, :3, 3] = np.random.default_rng(4).uniform(-20.0, 20.0, (n, 3))
    return T


# Two targets, each seen at three stops.
TARGETS = [("scene_00", 0), ("scene_00", 1), ("scene_00", 0), ("scene_00", 1), ("scene_00", 0), ("scene_00", 1)]


def test_none_up_and_toward_move_the_centres_as_named(sens) -> None:
    T = _poses()
    rng = np.random.default_rng(0)
    np.testing.assert_array_equal(sens.moved_centres(T, TARGETS, "none", rng), T)
    up = sens.moved_centres(T, TARGETS, "up_3", rng)
    np.testing.assert_allclose(up[:, :3, 3] - T[:, :3, 3], np.tile([0.0, 0.0, 0.003], (6, 1)), atol=1e-12)
    toward = sens.moved_centres(T, TARGETS, "toward_3", rng)
    np.testing.assert_allclose(np.linalg.norm(T[:, :3, 3], axis=1) - np.linalg.norm(toward[:, :3, 3], axis=1), 0.003, atol=1e-12)
    np.testing.assert_array_equal(up[:, :3, :3], T[:, :3, :3])


def test_a_random_error_is_one_per_target_fixed_in_its_frame(sens) -> None:
    T = _poses()
    moved = sens.moved_centres(T, TARGETS, "iso_4", np.random.default_rng(0))
    in_target = np.einsum("kji,kj->ki", T[:, :3, :3], moved[:, :3, 3] - T[:, :3, 3])  # R^T d per sighting
    np.testing.assert_allclose(in_target[0::2], np.tile(in_target[0], (3, 1)), atol=1e-12)
    np.testing.assert_allclose(in_target[1::2], np.tile(in_target[1], (3, 1)), atol=1e-12)
    assert not np.allclose(in_target[0], in_target[1])
    vertical = sens.moved_centres(T, TARGETS, "vertical_4", np.random.default_rng(0))
    d = vertical[:, :3, 3] - T[:, :3, 3]
    np.testing.assert_array_equal(d[:, :2], 0.0)
    np.testing.assert_allclose(d[0::2, 2], d[0, 2])


def test_a_tilt_turns_each_target_by_its_angle_and_keeps_its_centre(sens) -> None:
    T = _poses()
    tilted = sens.moved_centres(T, TARGETS, "tilt_3", np.random.default_rng(0))
    np.testing.assert_array_equal(tilted[:, :3, 3], T[:, :3, 3])
    turn = np.einsum("kji,kjl->kil", T[:, :3, :3], tilted[:, :3, :3])  # R^T R' per sighting
    np.testing.assert_allclose(np.degrees(Rotation.from_matrix(turn).magnitude()), 3.0, atol=1e-9)
    np.testing.assert_allclose(turn[0::2], np.tile(turn[0], (3, 1, 1)), atol=1e-12)


def test_a_shared_error_is_one_offset_of_its_size_in_every_targets_frame(sens) -> None:
    T = _poses()
    moved = sens.moved_centres(T, TARGETS, "shared_3", np.random.default_rng(0))
    in_target = np.einsum("kji,kj->ki", T[:, :3, :3], moved[:, :3, 3] - T[:, :3, 3])
    np.testing.assert_allclose(in_target, np.tile(in_target[0], (6, 1)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(in_target[0]), 0.003, atol=1e-12)


def test_a_stop_error_moves_every_target_of_that_stop_alike(sens) -> None:
    T = _poses()
    stops = [("scene_00", 0), ("scene_00", 0), ("scene_00", 1), ("scene_00", 1), ("scene_00", 2), ("scene_00", 2)]
    moved = sens.moved_centres(T, TARGETS, "stopturn_0.02", np.random.default_rng(0), stops)
    E = moved @ np.linalg.inv(T)  # the error each sighting got, applied in the lidar frame
    np.testing.assert_allclose(E[0], E[1], atol=1e-12)
    assert not np.allclose(E[0], E[2], atol=1e-9)
    np.testing.assert_allclose(np.degrees(Rotation.from_matrix(E[:, :3, :3]).magnitude()), 0.02, atol=1e-9)
    shifted = sens.moved_centres(T, TARGETS, "stopshift_3", np.random.default_rng(0), stops)
    np.testing.assert_allclose((shifted @ np.linalg.inv(T))[4, :3, :3], np.eye(3), atol=1e-12)
