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


def test_a_trihedral_on_a_mast_is_found_its_mast_left_out_of_the_fit():
    """The fit takes points only down to the declared target's height below the head's top: with
    the shape gates' head (2.2 circumradii) the mast under a trihedral, a quarter of the plate area
    of the octahedral reflector, pushes the RMSE over the gate (BENCHMARKS.md, session 23)."""
    from radcal.reflector import ReflectorModel, reflector_mesh, sample_mesh_surface

    rng = np.random.default_rng(7)
    ground = np.column_stack([rng.uniform(-8, 8, 30000), rng.uniform(-8, 8, 30000), rng.normal(0, 0.01, 30000)])
    v, t, _ = reflector_mesh(A, (), "trihedral")
    surface, _, _ = sample_mesh_surface(v, t, 0.005, seed=2)
    T = target_transform(np.array([3.0, 1.0, 1.2]), 0.4, "trihedral")
    plates = transform_points(T, surface[rng.choice(len(surface), 400)]) + rng.normal(0, 0.01, (400, 3))
    z = rng.uniform(0.0, plates[:, 2].min(), 400)  # a dense mast, as many points as the plates
    mast = np.column_stack([rng.normal(3.0, 0.01, 400), rng.normal(1.0, 0.01, 400), z])
    cloud = np.concatenate([ground, plates, mast])
    found = find_targets("yard", cloud, [cloud], A, expected=1, config=TargetDetectConfig(), model=ReflectorModel("trihedral", A, ()))
    assert len(found.targets) == 1, found.warnings
    assert np.linalg.norm(found.targets[0].T_scene_target[:3, 3] - T[:3, 3]) < 0.006
