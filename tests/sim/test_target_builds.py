from __future__ import annotations

import typing

import numpy as np

from radcal.sim.presets import TargetBuildSpec, make_config
from radcal.sim.scene import MATERIAL_NAMES, _add_target
from radcal.sim.targets import TARGET_BUILDS, target_transform


def test_every_build_is_a_preset_choice_and_back():
    names = typing.get_args(TargetBuildSpec.model_fields["build"].annotation)
    assert set(names) == set(TARGET_BUILDS)
    assert make_config("quick", {"targets": {"build": "foam_three"}}).targets.build == "foam_three"


def _target_meshes(build: str, specular: bool = False):
    meshes: list = []

    class _Sink:
        def add(self, *args, **kwargs) -> None:
            pass

    T = target_transform(np.array([2.0, 1.0, 1.2]), 0.3)
    _add_target(meshes, _Sink(), T, 0.2, True, TargetBuildSpec(build=build, specular_plates=specular))
    return meshes


def test_no_foam_is_metal_only_and_three_blocks_have_36_foam_triangles():
    foam = MATERIAL_NAMES.index("foam")
    assert not np.any(_target_meshes("no_foam")[0].material == foam)
    assert (_target_meshes("foam_three")[0].material == foam).sum() == 36
    assert np.all(_target_meshes("default", specular=True)[0].material[:12] == MATERIAL_NAMES.index("metal_specular"))


def test_tripod_has_three_legs_reaching_the_ground_0p4_m_out():
    mast, tripod = _target_meshes("default"), _target_meshes("tripod")
    assert len(mast) == 2 and len(tripod) == 5
    feet = [m.vertices[m.vertices[:, 2] < 1e-9].mean(axis=0) for m in tripod[2:]]
    assert np.allclose([np.hypot(f[0] - 2.0, f[1] - 1.0) for f in feet], 0.4, atol=0.02)
    assert tripod[1].vertices[:, 2].min() > 0.4  # the mast starts at the hub, half way up


def test_specular_plates_return_far_fewer_lidar_points():
    from radcal.sim.lidar import LidarSimulator
    from radcal.sim.presets import LidarModelSpec
    from radcal.sim.scene import Scene

    counts = []
    for specular in (False, True):
        scene = Scene("s", _target_meshes("no_foam", specular), None, np.zeros((0, 4, 4)), None, 0.2)  # type: ignore[arg-type]
        lidar = LidarSimulator(scene, LidarModelSpec(columns=1024, dropout=0.0, weak_dropout=0.0))
        T = np.broadcast_to(np.eye(4) @ np.diag([1.0, 1, 1, 1]), (1024, 4, 4)).copy()
        T[:, 2, 3] = 1.0
        frame = lidar.frame(T, 0, np.random.default_rng(0))
        counts.append(len(frame.xyz))
    assert counts[0] > 100 and counts[1] < 0.4 * counts[0]


def test_trihedral_build_faces_the_yard_and_the_radar_uses_its_one_lobe():
    from radcal.reflector import TRIHEDRAL_AXIS
    from radcal.sim.scene import build_scene

    cfg = make_config("quick", {"targets": {"build": "trihedral"}})
    scene = build_scene(cfg, "s", np.random.default_rng(0))
    assert scene.target_kind == "trihedral"
    for T in scene.T_scene_target:
        axis = T[:3, :3] @ TRIHEDRAL_AXIS
        assert abs(axis[2]) < 1e-9  # level
        to_centre = -T[:2, 3] / np.linalg.norm(T[:2, 3])
        assert axis[:2] @ to_centre > np.cos(np.radians(30.0)) - 1e-9
    meshes = _target_meshes("trihedral")
    assert len(meshes[0].triangles) == 3  # three plates, no foam


def test_post_stand_is_one_8_cm_post_without_legs():
    post = _target_meshes("foam_cup_post")
    assert len(post) == 2  # the reflector and its post
    xy = post[1].vertices[:, :2] - [2.0, 1.0]
    assert np.isclose(np.linalg.norm(xy, axis=1).max(), 0.04)
    assert post[1].vertices[:, 2].min() < 1e-9  # from the ground
    foam = MATERIAL_NAMES.index("foam")
    assert (post[0].material == foam).sum() == 12  # one block
    assert len(_target_meshes("trihedral_post")[0].triangles) == 3
