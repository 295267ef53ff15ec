"""A bare trihedral seen once (benchmarks/bench_single_view.py's sighting, rebuilt here): the declared
model's ray fit states an apex error that a sparse single view does not bear out (BENCHMARKS.md, session 31)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

pytestmark = pytest.mark.usefixtures("one_open3d_thread")  # reproducible fits (conftest)


def _sighting(seed: int) -> tuple[Any, np.ndarray, list[tuple[np.ndarray, np.ndarray]], np.ndarray]:
    """(sim config, T_scene_target, two static frames [(points in the scene frame, lidar origin)], the
    voxelised map) of bench_single_view's seed: the `trihedral` build on its mast over bare ground, the
    stop 6-8 m off, the trihedral turned to face it within +-30 deg."""
    import open3d as o3d

    from radcal.geometry import make_transform, transform_points
    from radcal.reflector import target_transform
    from radcal.sim.lidar import LidarSimulator
    from radcal.sim.presets import make_config
    from radcal.sim.scene import Scene, _add_target, _mesh, _ScatterBuilder

    def voxel(points: np.ndarray, size_m: float) -> np.ndarray:
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points.astype(np.float64)))
        return np.asarray(pcd.voxel_down_sample(size_m).points)

    cfg = make_config("paper", {"targets": {"build": "trihedral"}, "lidar": {"columns": 2048, "beam_stride": 1}})
    rng = np.random.default_rng(seed)
    lo, hi = cfg.scene.target_height_m
    apex = np.array([0.0, 0.0, rng.uniform(lo, hi)])
    towards = rng.uniform(-np.pi, np.pi)
    stop_xy = rng.uniform(6.0, 8.0) * np.array([np.cos(towards), np.sin(towards)])
    T_target = target_transform(apex, towards + rng.uniform(-np.radians(30), np.radians(30)), "trihedral")
    ground = np.array([[-50.0, -50, 0], [50, -50, 0], [50, 50, 0], [-50, 50, 0]])
    meshes = [_mesh(ground, np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int32), "ground")]
    sc = _ScatterBuilder()
    _add_target(meshes, sc, T_target, cfg.scene.circumradius_m, cfg.scene.foam, cfg.targets)
    scene = Scene("single_view", meshes, sc.build(rng), T_target[None], None, cfg.scene.circumradius_m, target_kind="trihedral")  # type: ignore[arg-type]
    yaw = rng.uniform(-np.pi, np.pi)
    c, s = np.cos(yaw), np.sin(yaw)
    T_lidar = make_transform(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), np.r_[stop_xy, cfg.lidar.height_m])
    lidar = LidarSimulator(scene, cfg.lidar)
    sweeps = [(transform_points(T_lidar, lidar.frame(np.broadcast_to(T_lidar, (cfg.lidar.columns, 4, 4)), 0, rng).xyz), T_lidar[:3, 3])
              for _ in range(2)]  # fmt: skip
    return cfg, T_target, sweeps, voxel(np.concatenate([voxel(p, 0.2) for p, _ in sweeps]), 0.1)


@pytest.mark.xfail(strict=True, raises=AssertionError,
                   reason="open (BENCHMARKS.md, session 31): the rays' own minimum lies 13.9 mm off at a stated 4.0 mm")
def test_a_single_sparse_view_of_a_bare_trihedral_is_kept_within_its_stated_apex_error_or_refused(monkeypatch):
    """Seed 87 of bench_single_view (88 rays on the plates, 14 mm of range noise): the declared model's ray
    fit is kept 13.9 mm off (5.1 deg) at a stated apex error of 4.0 mm, 3.5 of them: a confident wrong
    answer. Not the nearest-surface fit's wrong basin: the ray fits from the mesh pose, from the plate pose
    and from the true pose all end 13.9-14.2 mm off, and the true pose's ray loss is the higher.
    Wanted: the pose within 3 stated errors and 1 cm of the truth, or refused with the reason."""
    import radcal.frontend.fit_choice as fit_choice
    import radcal.frontend.targets as targets
    from radcal.config import TargetDetectConfig, TargetSpec
    from radcal.frontend.target_model import reflector_model

    cfg, T_true, sweeps, map_points = _sighting(87)
    stated: list[Any] = []
    gate = fit_choice._mesh_gate_failure

    def record(mesh_rmse_m: float, ray: Any, config: TargetDetectConfig) -> str | None:
        stated.append(ray)
        return gate(mesh_rmse_m, ray, config)

    monkeypatch.setattr(fit_choice, "_mesh_gate_failure", record)
    model = reflector_model(TargetSpec(kind="trihedral", circumradius_m=cfg.scene.circumradius_m))
    found, _ = targets.find_targets_with_inputs("single_view", map_points, sweeps, cfg.scene.circumradius_m, 1, TargetDetectConfig(), model=model)
    if not found.targets:
        assert any("apex standard error" in why for why in found.rejected)
        return
    T = found.targets[0].T_scene_target
    err = float(np.linalg.norm(T[:3, 3] - T_true[:3, 3]))
    ray = next(r for r in stated if r is not None and np.allclose(r.T_scene_target, T))
    assert err < 0.01 and err < 3.0 * ray.apex_sigma_m
