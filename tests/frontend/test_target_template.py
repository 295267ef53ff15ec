"""The target template (radcal.frontend.target_template): foam not as declared, learnt from all sightings."""

from __future__ import annotations

import numpy as np
import pytest

from radcal.config import TargetDetectConfig
from radcal.frontend.target_template import MIN_SIGHTINGS, Sighting, learn_body, learn_template_refits, mounting_symmetries, refine_scene_targets
from radcal.geometry import invert_transform
from radcal.reflector import reflector_mesh, sample_mesh_surface, target_transform
from radcal.types import SceneTargets, TargetPose

pytestmark = pytest.mark.usefixtures("one_open3d_thread")  # reproducible fits (conftest)

A = 0.2
FOAM = (((0.0, -0.4, -0.3), (0.8, 0.4, 0.3)), ((-0.6, -0.9, -0.4), (0.3, -0.5, 0.4)))  # bench_targets' issue16 build, not declared
OTHER_FOAM = (((-0.9, 0.1, 0.1), (-0.1, 0.9, 0.7)),)  # one block in another octant


def _first_hit(origin: np.ndarray, direction: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """(N,) distance along unit rays from origin (3,) to the nearest triangle of tri (T, 3, 3) (Moller-Trumbore), inf for none."""
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    p = np.cross(direction[:, None], e2[None])
    det = np.einsum("tk,ntk->nt", e1, p)
    s = origin - tri[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.einsum("tk,ntk->nt", s, p) / det
        q = np.cross(s, e1)
        v = np.einsum("ntk,tk->nt", direction[:, None] * np.ones((1, len(tri), 1)), q) / det
        t = np.einsum("tk,tk->t", e2, q)[None] / det
    ok = (np.abs(det) > 1e-12) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-6)
    return np.where(ok, t, np.inf).min(axis=1)


def _sighting(rng: np.random.Generator, foam, noise_m: float = 0.02, stops: int = 4) -> tuple[Sighting, np.ndarray]:
    """One target (catch-rain, random yaw) seen from `stops` lidar positions 6-12 m away, within 90 deg
    of bearing, 0.5 m under its apex: the first hit of rays towards its surface, range noise along the
    ray, 200 points a stop. (Sighting with the true pose as its pass-1 pose, true T_scene_target)."""
    T = target_transform(np.array([0.0, 0.0, 1.5]), rng.uniform(-np.pi, np.pi))
    v, t, _ = reflector_mesh(A, foam)
    tri = (v @ T[:3, :3].T + T[:3, 3])[t]
    surface, _, _ = sample_mesh_surface(v, t, 0.008, seed=int(rng.integers(1 << 30)))
    aim = surface @ T[:3, :3].T + T[:3, 3]
    bearing0 = rng.uniform(-np.pi, np.pi)
    points, origins = [], []
    for _ in range(stops):
        bearing = bearing0 + rng.uniform(-0.5 * np.pi, 0.5 * np.pi)
        origin = np.array([np.cos(bearing), np.sin(bearing), 0.0]) * rng.uniform(6.0, 12.0) + [0.0, 0.0, 1.8]
        d = aim - origin
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        hit = _first_hit(origin, d, tri)
        seen = np.flatnonzero(np.isfinite(hit))
        seen = rng.choice(seen, min(len(seen), 120), replace=False)
        points.append(origin + d[seen] * (hit[seen] + rng.normal(0.0, noise_m, len(seen)))[:, None])
        origins.append(np.broadcast_to(origin, (len(seen), 3)))
    empty = np.zeros((0, 3))
    return Sighting(T, np.concatenate(points), np.concatenate(origins), empty, empty, np.array([0.0, 0.0, 1.0, 0.0])), T


def _in_foam(s: Sighting, T: np.ndarray, foam, margin_m: float = 0.03) -> np.ndarray:
    """(N,) the sighting's points within margin_m of a foam box (true pose)."""
    Ti = invert_transform(T)
    q = s.points @ Ti[:3, :3].T + Ti[:3, 3]
    out = np.zeros(len(q), bool)
    for lo, hi in foam:
        out |= np.all((q >= np.array(lo) * A - margin_m) & (q <= np.array(hi) * A + margin_m), axis=1)
    return out


def test_mounting_symmetries_keep_the_vertical():
    up = np.ones(3) / np.sqrt(3.0)
    G = mounting_symmetries("octahedral", "catch_rain")
    assert len(G) == 3 and np.allclose(G @ up, up)
    assert len(mounting_symmetries("trihedral", "catch_rain")) == 1  # its level mounting: no turn keeps it
    assert len(mounting_symmetries("octahedral", "any")) == 24


def test_the_body_learnt_from_the_other_sightings_is_the_foam():
    """Eight sightings of a target whose foam is not the declared one (bench_targets' issue16 layout,
    2 cm noise), at their true poses: of the points learnt as body (each from the other seven),
    at least 90 % lie on the foam, and at least half of the foam's points are found."""
    rng = np.random.default_rng(3)
    drawn = [_sighting(rng, FOAM) for _ in range(8)]
    masks, explained = learn_body([s for s, _ in drawn], A, TargetDetectConfig())
    foam = [_in_foam(s, T, FOAM) for s, T in drawn]
    body, on_foam = np.concatenate(masks), np.concatenate(foam)
    assert (body & on_foam).sum() >= 0.9 * body.sum()
    assert (body & on_foam).sum() >= 0.5 * on_foam.sum()
    assert min(explained) >= 0.5  # every sighting agrees with the others' template


def test_bare_plates_are_left_at_pass_1():
    """No foam: noise learns next to no body, and no sighting is refitted (a refit on a few points
    fewer only adds its own spread)."""
    rng = np.random.default_rng(5)
    drawn = [_sighting(rng, ()) for _ in range(6)]
    out = learn_template_refits([s for s, _ in drawn], A, TargetDetectConfig())
    assert not any(r.refitted for r in out.refits) and out.warnings == ()
    assert all(np.array_equal(r.T_scene_target, s.T_scene_target) for r, (s, _) in zip(out.refits, drawn))


def test_targets_built_differently_are_named_and_left_at_pass_1():
    """Half the targets carry one block in another octant: most sightings' off-plate points are not
    where the others' body is, and the pass keeps every pass-1 pose with one warning."""
    rng = np.random.default_rng(7)
    drawn = [_sighting(rng, OTHER_FOAM if i % 2 else FOAM) for i in range(6)]
    out = learn_template_refits([s for s, _ in drawn], A, TargetDetectConfig())
    assert not any(r.refitted for r in out.refits)
    assert len(out.warnings) == 1
    assert out.warnings[0].startswith("target template: not used: ") and out.warnings[0].endswith(
        " of 6 sightings have most of their off-plate points outside the body the others share "
        "(targets built differently, or too little of the body seen): pass-1 poses kept")


def test_declared_model_poses_alone_are_not_refitted_and_say_nothing():
    """Where every pose is the declared model's (the foam as declared: the quick preset), no pose
    would be refitted, so whether the sightings agree is not worth a line: the sightings of the
    test above, built differently, give no warning then."""
    from dataclasses import replace

    rng = np.random.default_rng(7)
    drawn = [replace(s, declared_pose=True) for s, _ in (_sighting(rng, OTHER_FOAM if i % 2 else FOAM) for i in range(6))]
    out = learn_template_refits(drawn, A, TargetDetectConfig())
    assert not any(r.refitted for r in out.refits) and out.warnings == ()
    assert all(np.array_equal(r.T_scene_target, s.T_scene_target) for r, s in zip(out.refits, drawn))


def test_scene_targets_are_unchanged_without_a_template_pass():
    rng = np.random.default_rng(9)
    drawn = [_sighting(rng, FOAM) for _ in range(MIN_SIGHTINGS)]
    found = [SceneTargets(f"s{i}", (TargetPose(f"s{i}", 0, s.T_scene_target, 0.01, len(s.points)),), 1, 1) for i, (s, _) in enumerate(drawn)]
    sightings = [[s] for s, _ in drawn]
    assert refine_scene_targets(found, sightings, A, TargetDetectConfig(fit_model="mesh")) == found
    assert refine_scene_targets(found, sightings, A, TargetDetectConfig(template_refit=False)) == found
    assert refine_scene_targets(found[:-1], sightings[:-1], A, TargetDetectConfig()) == found[:-1]  # too few sightings


def test_a_refitted_pose_carries_its_refits_own_stated_centre_error():
    """A pose the template pass refits takes that plate refit's apex standard error and is named a
    template fit; a pose it keeps keeps pass 1's figure and fit (eight sightings of the issue16 foam)."""
    from radcal.frontend.plate_fit import apex_sigma_m, fit_plates

    rng = np.random.default_rng(3)
    drawn = [_sighting(rng, FOAM) for _ in range(8)]
    found = [SceneTargets(f"s{i}", (TargetPose(f"s{i}", 0, s.T_scene_target, 0.01, len(s.points), 0.0123, "plates"),), 1, 1)
             for i, (s, _) in enumerate(drawn)]  # fmt: skip
    config = TargetDetectConfig()
    refined = [st.targets[0] for st in refine_scene_targets(found, [[s] for s, _ in drawn], A, config)]
    masks, _ = learn_body([s for s, _ in drawn], A, config)
    refitted = [i for i, t in enumerate(refined) if t.fit == "template"]
    assert refitted and all((t.apex_sigma_m, t.fit) == (0.0123, "plates") for i, t in enumerate(refined) if i not in refitted)
    for i in refitted:
        s, keep = drawn[i][0], ~masks[i]
        own = fit_plates(s.points[keep], s.plane[:3], A, config, origins_scene=s.origins[keep], passing=(s.passing_points, s.passing_origins))
        np.testing.assert_array_equal(refined[i].T_scene_target, own.T_scene_target)
        assert refined[i].apex_sigma_m == apex_sigma_m(own) <= config.max_apex_sigma_m


@pytest.mark.slow
def test_a_refit_refused_by_its_apex_error_says_how_many_times_its_points_would_pass():
    """The template pass keeps pass 1 where its refit fails a gate, and says why as pass 1's refusals
    do: a refit refused by max_apex_sigma_m ends with the factor of points from the same views that
    would place its apex, (error / limit)^2, and that at the plate RMSE two standard errors up."""
    from radcal.frontend.plate_fit import apex_sigma_m, fit_plates

    rng = np.random.default_rng(3)
    drawn = [_sighting(rng, FOAM) for _ in range(5)]
    config = TargetDetectConfig(max_apex_sigma_m=0.001)
    out = learn_template_refits([s for s, _ in drawn], A, config)
    masks, _ = learn_body([s for s, _ in drawn], A, config)
    refused = [i for i, r in enumerate(out.refits) if "fails a gate: apex standard error" in r.note]
    assert len(refused) >= 3 and not any(out.refits[i].refitted for i in refused)
    for i in refused:
        s, keep = drawn[i][0], ~masks[i]
        own = fit_plates(s.points[keep], s.plane[:3], A, config, origins_scene=s.origins[keep], passing=(s.passing_points, s.passing_origins))
        sigma, n = apex_sigma_m(own), sum(own.plate_inliers)
        factor = (sigma / 0.001) ** 2
        upper = factor * (1 + 2 * np.sqrt(0.5) / np.sqrt(n)) ** 2
        assert out.refits[i].note == (
            f"pass 1 kept: the refit without {int(masks[i].sum())} body points fails a gate: apex standard error {1000 * sigma:.1f} mm "
            f"over max_apex_sigma_m 0.001 (inliers per plate {list(own.plate_inliers)}, plate RMSE {own.plate_rmse_m:.3f} m); "
            f"{factor:.1f}x its points from the same views would bring it under the limit, {upper:.1f}x at two standard errors "
            "of its noise (more static sweeps per stop)")
