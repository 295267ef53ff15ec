from __future__ import annotations

import numpy as np

from radcal.config import TargetDetectConfig
from radcal.frontend.targets import find_targets, fit_target, target_model_points
from radcal.geometry import rotation_angle_deg, transform_points
from radcal.sim.targets import target_transform

A = 0.2


def _target_points(T, rng, n=2000, noise=0.01):
    model, _ = target_model_points(A, 0.005)
    return transform_points(T, model[rng.choice(len(model), n)]) + rng.normal(0, noise, (n, 3))


def test_fit_recovers_pose_and_the_foam_makes_yaw_unique(rng):
    for _ in range(3):
        T = target_transform(np.array([rng.uniform(-5, 5), rng.uniform(-5, 5), 1.0]), rng.uniform(-np.pi, np.pi))
        T_fit, rmse = fit_target(_target_points(T, rng), None, A, TargetDetectConfig())
        assert np.linalg.norm(T_fit[:3, 3] - T[:3, 3]) < 0.01
        assert rotation_angle_deg(T_fit[:3, :3], T[:3, :3]) < 2.0  # not one of the 23 cube look-alikes
        assert rmse < 0.02


def test_find_targets_in_a_yard_with_clutter(rng):
    ground = np.column_stack([rng.uniform(-10, 10, 40000), rng.uniform(-10, 10, 40000), rng.normal(0, 0.01, 40000)])
    truth = [target_transform(np.array([3.0, 1.0, 1.2]), 0.4), target_transform(np.array([-2.0, 4.0, 0.7]), 2.0)]
    parts = [ground]
    for T in truth:
        parts.append(_target_points(T, rng))
        z = np.linspace(0.0, T[2, 3] - A, 40)  # the mast
        parts.append(np.column_stack([np.full(40, T[0, 3]), np.full(40, T[1, 3]), z]))
    pole = np.column_stack([rng.normal(-4, 0.05, 500), rng.normal(-4, 0.05, 500), rng.uniform(0, 4, 500)])
    bush = rng.normal(0, 1, (2000, 3))
    bush = bush / np.linalg.norm(bush, axis=1, keepdims=True) * [0.6, 0.5, 0.4] + [5.0, -5.0, 0.4]
    parts += [pole, bush]
    cloud = np.concatenate(parts)
    found = find_targets("yard", cloud, [cloud], A, expected=2, config=TargetDetectConfig())
    assert len(found.targets) == 2 and found.warnings == ()
    for T in truth:
        err = min(np.linalg.norm(t.T_scene_target[:3, 3] - T[:3, 3]) for t in found.targets)
        assert err < 0.015
