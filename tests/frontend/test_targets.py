from __future__ import annotations

import numpy as np
import pytest

from radcal.config import TargetDetectConfig
from radcal.frontend.targets import find_targets, fit_target, target_model_points
from radcal.geometry import rotation_angle_deg, transform_points
from radcal.sim.targets import target_transform

pytestmark = pytest.mark.usefixtures("one_open3d_thread")  # reproducible fits (conftest)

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


def _simulated_trihedral_scene(seed: int, k: int):
    """A paper-preset scene of trihedrals on masts (radcal.sim, build `trihedral`), its lidar at 1024
    columns and every 2nd beam, one frame per stop; the map voxelised as the pipeline's (0.2 m per
    sweep, then 0.1 m), as benchmarks/bench_targets.py does."""
    import open3d as o3d

    from radcal.sim.lidar import LidarSimulator
    from radcal.sim.presets import make_config
    from radcal.sim.scene import build_scene

    def voxel(p, size_m):
        return np.asarray(o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p)).voxel_down_sample(size_m).points)

    cfg = make_config("paper", {"targets": {"build": "trihedral"}, "lidar": {"columns": 1024, "beam_stride": 2}})
    rng = np.random.default_rng([seed, k])
    scene = build_scene(cfg, "s", rng)
    lidar = LidarSimulator(scene, cfg.lidar)
    sweeps = []
    for t0, t1 in scene.trajectory.stops_s:
        T = scene.trajectory.T_scene_lidar(np.array([0.5 * (t0 + t1)]))[0]
        frame = lidar.frame(np.broadcast_to(T, (cfg.lidar.columns, 4, 4)), 0, rng)
        sweeps.append((transform_points(T, frame.xyz), T[:3, 3]))
    map_points = voxel(np.concatenate([voxel(s, 0.2) for s, _ in sweeps]), 0.1)
    return scene, sweeps, map_points, cfg.scene.circumradius_m


def test_the_trihedrals_of_a_simulated_scene_are_found_and_fitted():
    """The shape gates and the fit follow the declared trihedral (head_gates: its height and its
    plates' least footprint from above, 0.63 of the octahedral one's; the mast under it left out of
    the fit, _on_the_stand): on the old code (one circumradius as the least head size, the mast in
    the fit) 1 of these 3 was found. Scene (0, 2) is one where all three are found (as in 2 of
    the 5 scenes of seed 0; benchmarks/bench_targets.py measures the rate)."""
    from radcal.config import TargetSpec
    from radcal.frontend.target_model import reflector_model

    scene, sweeps, map_points, a = _simulated_trihedral_scene(0, 2)
    model = reflector_model(TargetSpec(kind="trihedral", circumradius_m=a))
    found = find_targets("s", map_points, sweeps, a, 3, TargetDetectConfig(), model=model)
    assert len(found.targets) == 3, found.warnings
    for T in scene.T_scene_target:
        err = min(np.linalg.norm(t.T_scene_target[:3, 3] - T[:3, 3]) for t in found.targets)
        assert err < 0.01  # found, none false (3 fits, each within 1 cm of its own target)


def test_head_gates_follow_the_declared_kind_and_are_the_old_ones_for_the_default():
    """From the geometry (radcal.reflector): the plates' least footprint from above (octahedral
    (1 + 1/sqrt 3) a = 1.577 a, a level trihedral's edge a), the mounted height and the
    apex's offset; the default target's gates are the factors times its circumradius, as before."""
    from radcal.frontend.targets import head_gates
    from radcal.reflector import ReflectorModel, plate_footprint

    assert plate_footprint("octahedral") == pytest.approx(1 + 1 / np.sqrt(3), abs=1e-6)
    assert plate_footprint("trihedral") == pytest.approx(1.0, abs=1e-6)
    c = TargetDetectConfig()
    g = head_gates(ReflectorModel(circumradius_m=0.2), c)
    old = (c.head_height_factor * 0.2, c.min_size_factor * 0.2, c.max_size_factor * 0.2, 0.0)
    assert (g.height_m, g.min_size_m, g.max_size_m, g.mast_offset_m) == old
    t = head_gates(ReflectorModel("trihedral", 0.3, ()), c)
    assert t.min_size_m == pytest.approx(0.3 * c.min_size_factor / plate_footprint("octahedral"))
    assert t.height_m == pytest.approx(c.head_height_factor * 0.3 * np.sqrt(1.5) / 1.8763883748662837)  # trihedral sqrt(3/2) a tall
    assert t.mast_offset_m == pytest.approx(0.3 * 2 / (3 * np.sqrt(3)))  # the plates' centroid 2a/9 (1, 1, 1) from the apex, axis level


def _rod(p0, p1, n, rng, radius=0.012):
    t = rng.uniform(0, 1, n)[:, None]
    return p0 + t * (p1 - p0) + rng.normal(0, radius, (n, 3))


def test_a_low_target_on_a_tripod_is_a_candidate_a_bush_is_not():
    """The mast test looks neck_height_m (0.15 m) under the head: on a tripod whose hub is half way
    up the stand (as the simulator's), a target with its apex 0.64 m up has its hub 0.22 m up and
    the legs splay within 0.3 m under the head (the old default), where the map's points reached
    0.11-0.15 m out and 6 of 30 tripod targets were no candidates (dev build issue16). A bush, as
    wide under its top as the head, stays out. The map is voxelised as the pipeline's (0.1 m)."""
    import open3d as o3d

    from radcal.frontend.targets import detect_candidates

    rng = np.random.default_rng(3)
    ground = np.column_stack([rng.uniform(-6, 6, 40000), rng.uniform(-6, 6, 40000), rng.normal(0, 0.01, 40000)])
    T = target_transform(np.array([2.0, 1.0, 0.55]), 0.3)
    hub = np.array([2.0, 1.0, 0.22])
    stand = [_rod(hub, np.array([2.0, 1.0, 0.55 - A]), 60, rng)]
    stand += [_rod(hub, hub + [0.5 * np.cos(a), 0.5 * np.sin(a), -hub[2]], 80, rng) for a in (0.3, 2.4, 4.5)]
    bush = rng.normal(0, 1, (3000, 3))
    bush = bush / np.linalg.norm(bush, axis=1, keepdims=True) * [0.25, 0.25, 0.35] * rng.uniform(0, 1, (3000, 1)) ** (1 / 3)
    bush += [-3.0, 2.0, 0.4]
    cloud = np.concatenate([ground, _target_points(T, rng, 1500), *stand, bush])
    map_points = np.asarray(o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud)).voxel_down_sample(0.1).points)
    found, _ = detect_candidates(map_points, A, TargetDetectConfig())
    assert [np.round(c.centre[:2]).tolist() for c in found] == [[2.0, 1.0]]
    old, _ = detect_candidates(map_points, A, TargetDetectConfig(neck_height_m=0.3))
    assert old == []  # the legs in the neck


def _yard_with(T, surface_points, rng):
    ground = np.column_stack([rng.uniform(-6, 6, 20000), rng.uniform(-6, 6, 20000), rng.normal(0, 0.01, 20000)])
    mast = np.column_stack([np.full(40, T[0, 3]), np.full(40, T[1, 3]), np.linspace(0.0, T[2, 3] - A, 40)])
    return np.concatenate([ground, surface_points, mast])


def test_fit_model_both_finds_the_apex_when_the_foam_is_not_as_declared(rng):
    """Issue 16's user build (radcal.sim.targets `foam_two_other`: two blocks of other sizes and
    places) declared with the default foam: the mesh fit twists its foam onto the other blocks
    (7-13 cm off on the simulator's scenes), and `both` takes the plate fit's pose because the mesh
    pose's plate cost is over MESH_PLATE_COST_RATIO times the plate fit's. 1.5 cm: on six such
    synthetic targets (1 cm noise, every face sampled, hidden ones too; yaw at random) `both` was
    5.7-10.9 mm off, the mesh fit 71-90 mm."""
    from radcal.reflector import reflector_mesh, sample_mesh_surface
    from radcal.sim.targets import TARGET_BUILDS

    v, t, _ = reflector_mesh(A, TARGET_BUILDS["foam_two_other"].foam_blocks)
    surface, _, _ = sample_mesh_surface(v, t, 0.005, seed=3)
    T = target_transform(np.array([2.0, 1.0, 1.2]), 0.7)
    pts = transform_points(T, surface[rng.choice(len(surface), 2500)]) + rng.normal(0, 0.01, (2500, 3))
    cloud = _yard_with(T, pts, rng)
    mesh = find_targets("yard", cloud, [cloud], A, expected=1, config=TargetDetectConfig(fit_model="mesh"))
    both = find_targets("yard", cloud, [cloud], A, expected=1, config=TargetDetectConfig(fit_model="both"))
    assert len(both.targets) == 1, both.warnings
    assert np.linalg.norm(both.targets[0].T_scene_target[:3, 3] - T[:3, 3]) < 0.015
    assert all(np.linalg.norm(m.T_scene_target[:3, 3] - T[:3, 3]) > 0.03 for m in mesh.targets)  # what `both` is for


def test_fit_model_both_keeps_the_mesh_pose_when_the_foam_is_as_declared(rng):
    """The default build: the plate cost is flat next to the declared foam, and `both` keeps the mesh
    fit's pose (the same as fit_model `mesh`, to the float)."""
    T = target_transform(np.array([2.0, 1.0, 1.2]), 0.7)
    cloud = _yard_with(T, _target_points(T, rng), rng)
    mesh = find_targets("yard", cloud, [cloud], A, expected=1, config=TargetDetectConfig(fit_model="mesh"))
    both = find_targets("yard", cloud, [cloud], A, expected=1, config=TargetDetectConfig(fit_model="both"))
    assert len(both.targets) == 1 and np.array_equal(both.targets[0].T_scene_target, mesh.targets[0].T_scene_target)
    assert np.linalg.norm(both.targets[0].T_scene_target[:3, 3] - T[:3, 3]) < 0.01


def test_fit_model_both_ranks_candidates_by_one_measure_whichever_fit_they_kept():
    """Two candidates for one expected target: the issue-16 user build (foam not as declared, 1.5 cm
    noise, 1500 points; `both` keeps its plate fit, plate RMSE 0.018 m over its inliers) and sparse
    clutter that the declared foam fits (60 points on the default foam blocks, no plates; mesh RMSE
    0.009 m). Ranked by their RMSEs, which do not compare, the clutter was kept (dev `issue16` did
    this, BENCHMARKS.md session 25); ranked by the points fitted, the target is."""
    from radcal.reflector import reflector_mesh, sample_mesh_surface
    from radcal.sim.targets import TARGET_BUILDS

    rng = np.random.default_rng(4)
    v, t, _ = reflector_mesh(A, TARGET_BUILDS["foam_two_other"].foam_blocks)
    surface, _, _ = sample_mesh_surface(v, t, 0.005, seed=3)
    T = target_transform(np.array([2.0, 1.0, 1.2]), 0.7)
    pts = transform_points(T, surface[rng.choice(len(surface), 1500)]) + rng.normal(0, 0.015, (1500, 3))
    yard = _yard_with(T, pts, rng)
    fv, ft, part = reflector_mesh(A)
    foam, _, _ = sample_mesh_surface(fv, ft[part == 1], 0.005, seed=4)
    T_clutter = target_transform(np.array([-3.0, -2.0, 1.0]), 2.0)
    clutter = transform_points(T_clutter, foam[rng.choice(len(foam), 60)]) + rng.normal(0, 0.01, (60, 3))
    cloud = np.concatenate([yard, clutter])
    found = find_targets("yard", cloud, [cloud], A, expected=1, config=TargetDetectConfig(fit_model="both"))
    assert found.warnings == ("yard: 2 reflector-like objects found, kept the 1 best fits",)
    assert len(found.targets) == 1 and np.linalg.norm(found.targets[0].T_scene_target[:3, 3] - T[:3, 3]) < 0.02


def test_a_trihedrals_mast_is_measured_apart_from_the_shape_gates_neck():
    """_on_the_stand measures the mast STAND_NECK_M (0.3 m) under the head whatever neck_height_m
    the shape gates use: cut to 0.15 m for low tripods, it measured the mast on half the points and
    moved held-out trihedral fits (BENCHMARKS.md, session 28). Here the mast's points at 0.15-0.3 m
    under the head lean 3 cm off its axis below, so a 0.15 m window would place the mast elsewhere."""
    from radcal.frontend.targets import TargetCandidate, _on_the_stand
    from radcal.reflector import ReflectorModel

    rng = np.random.default_rng(5)
    model = ReflectorModel("trihedral", A, ())
    z = rng.uniform(0.0, 1.0, 600)
    lean = np.where(z < 0.55, 0.03, 0.0)  # the lower part of the neck sits 3 cm off in x
    mast = np.column_stack([3.0 + lean + rng.normal(0, 0.005, 600), rng.normal(1.0, 0.005, 600), z])
    h = mast[:, 2]
    cand = TargetCandidate(np.array([3.0, 1.0, 1.1]), 0.7, np.array([0.2, 0.2, 0.3]), 100)
    wide = _on_the_stand(mast, h, cand, model, TargetDetectConfig(neck_height_m=0.3))
    narrow = _on_the_stand(mast, h, cand, model, TargetDetectConfig(neck_height_m=0.15))
    np.testing.assert_array_equal(wide, narrow)
    assert wide.sum() > 0


def test_the_mast_test_measures_a_post_about_its_own_axis_not_the_heads_mean():
    """The neck's thickness is measured about its own axis (_is_a_mast): a body on one side pulls the
    head's mean off the mast (dev `fresh_cup_post`, an 8 cm post under a head whose mean lay up to 5 cm
    off it: three true targets no candidates at full resolution, BENCHMARKS.md, session 34). Here the
    head's mean lies 8 cm off a post of 5 cm radius: about the head's mean the neck spreads over
    max_mast_radius_m (0.1 m), about its axis 0.05 m. A neck as wide as a bush, or a thin pole 0.13 m off the
    head's middle, is still no mast."""
    from radcal.frontend.targets import _is_a_mast, head_of

    rng = np.random.default_rng(5)
    plane = np.array([0.0, 0.0, 1.0, 0.0])
    head = np.column_stack([rng.uniform(-0.12, 0.28, 800), rng.uniform(-0.2, 0.2, 800), rng.uniform(1.17, 1.6, 800)])
    angle = rng.uniform(0, 2 * np.pi, 12)
    post = np.column_stack([0.05 * np.cos(angle), 0.05 * np.sin(angle), rng.uniform(1.02, 1.15, 12)])
    assert np.quantile(np.linalg.norm(post[:, :2] - head[:, :2].mean(axis=0), axis=1), 0.9) > 0.1  # the old test's figure
    cand = head_of(np.concatenate([head, post]), plane, A, TargetDetectConfig())
    assert cand is not None and cand.num_points == 800
    bush = np.column_stack([rng.uniform(-0.2, 0.2, 12), rng.uniform(-0.2, 0.2, 12), post[:, 2]])
    assert head_of(np.concatenate([head, bush]), plane, A, TargetDetectConfig()) is None
    assert not _is_a_mast(head, post + [0.21, 0.0, 0.0], 0.1, 0.0)  # a thin pole 0.13 m off the head's mean
    assert _is_a_mast(head, post, 0.1, 0.0)


def test_a_post_cut_by_the_height_limit_is_no_candidate(rng):
    """A post taller than max_target_height_m (3 m) is cut there: its top 0.44 m under the cut is as
    wide as a reflector and stands on a thin neck, so it passed the shape gates and its plate fit every
    gate (a pole 2.5-3.2 m up, kept as a target on tuned `specular`, BENCHMARKS.md, session 35). The map
    goes on above the cut, so it is not the top of its object; the reflector on its mast stays."""
    from radcal.frontend.targets import detect_candidates

    T = target_transform(np.array([2.0, 1.0, 1.2]), 0.7)
    yard = _yard_with(T, _target_points(T, rng, n=1500), rng)
    z = rng.uniform(0.0, 5.0, 6000)
    a = rng.uniform(-np.pi, np.pi, 6000)
    post = np.column_stack([-3.0 + 0.07 * np.cos(a), -2.0 + 0.07 * np.sin(a), z]) + rng.normal(0, 0.02, (6000, 3))  # noise widens its head
    candidates, _ = detect_candidates(np.concatenate([yard, post]), A, TargetDetectConfig())
    assert [round(float(c.centre[0])) for c in candidates] == [2]
    short, _ = detect_candidates(np.concatenate([yard, post[z < 2.9]]), A, TargetDetectConfig())
    assert sorted(round(float(c.centre[0])) for c in short) == [-3, 2]  # a post that ends under the limit is its own top
