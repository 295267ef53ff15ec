"""Shared simulator fixtures: one small quick dataset per test session (it takes a few seconds)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from radcal.geometry import invert_transform
from radcal.sim import make_config
from radcal.sim.generate import true_extrinsic
from radcal.sim.scene import Scatterers, Scene, Trajectory, build_scene

QUICK_SMALL = {"scene": {"scenes": 1, "stops": 2}}


@pytest.fixture(scope="session")
def quick_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from radcal.sim import simulate_dataset

    return simulate_dataset(tmp_path_factory.mktemp("sim") / "quick", "quick", seed=3)


@pytest.fixture(scope="session")
def quick_scene():
    """(config, scene, T_lidar_radar) of the quick preset's first scene."""
    cfg = make_config("quick")
    scene = build_scene(cfg, "scene_00", np.random.default_rng(7))
    return cfg, scene, invert_transform(true_extrinsic(cfg))


def lone_target_scene(T_scene_target: np.ndarray, circumradius_m: float = 0.2, height_m: float = 1.0) -> Scene:
    """One reflector, nothing else, and a lidar parked at the origin for 10 s."""
    traj = Trajectory(
        t0_s=np.array([0.0]), duration_s=np.array([10.0]), xy0=np.zeros((1, 2)), xy1=np.zeros((1, 2)),
        yaw0=np.zeros(1), yaw1=np.zeros(1), ramp_s=0.5, height_m=height_m, stops_s=np.array([[0.0, 10.0]]),
    )  # fmt: skip
    empty = Scatterers(np.zeros((0, 3)), np.zeros(0), np.zeros((0, 3)), np.zeros(0))
    return Scene("lone", [], empty, T_scene_target[None], traj, circumradius_m)
