"""The mesh fit of a reflector (TargetDetectConfig.fit_model `mesh`, and `both` with the plate fit): the reflector as
dataset.yaml describes it (radcal.reflector.ReflectorModel: its plates and its foam, by default the
paper's two blocks) fitted to the raw points near a candidate.

fit_target: point-to-plane ICP from many starting orientations (6 DoF), scored by the truncated
data-to-model distance; fit_target_hung: the same for a reflector hung catch-rain (yaw and centre
only). radcal.frontend.targets finds the candidates and picks between this and the plate fit.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from radcal.config import TargetDetectConfig
from radcal.frontend.plate_fit import rotation_z_to as _rotation_z_to
from radcal.geometry import invert_transform, make_transform, transform_points
from radcal.reflector import ReflectorModel, catch_rain_rotation, mounting_rotation, sample_mesh_surface

FloatArray = NDArray[np.float64]


def target_model_points(circumradius_m: float, spacing_m: float = 0.01, model: ReflectorModel | None = None) -> tuple[FloatArray, FloatArray]:
    """Points (P, 3) and normals (P, 3) sampled on the reflector+foam surface, in the target frame
    (model: the declared target; None, the octahedral reflector with the default foam).

    Foam faces inside the metal octant they cover are kept: the lidar sees the foam's outside
    only, and the truncated score does not mind unseen surface.
    """
    v, t, _ = (model or ReflectorModel(circumradius_m=circumradius_m)).mesh()
    points, normals, _ = sample_mesh_surface(v, t, spacing_m, seed=0)
    return points, normals


def candidate_rotations(num_yaw: int = 24) -> FloatArray:
    """(R, 3, 3) starting orientations: the 24 proper cube rotations, each turned about the vertical.

    The plates' faces line up with the data in one of the 24 cube orientations once the yaw is
    right; the foam then tells them apart. Turning every one about z covers any mounting whose
    plates are not tilted off those 24 by more than ICP's basin (tens of degrees).
    """
    cube = Rotation.create_group("O").as_matrix()  # 24
    yaws = Rotation.from_euler("z", (np.arange(num_yaw) * 2 * np.pi / num_yaw)[:, None]).as_matrix()
    tilts = [np.eye(3), catch_rain_rotation()]
    return np.array([y @ t @ c for y in yaws for t in tilts for c in cube])


def _score(tree: cKDTree, pts_target: FloatArray, truncate_m: float) -> float:
    d, _ = tree.query(pts_target, distance_upper_bound=truncate_m)
    d = np.minimum(d, truncate_m)
    return float(np.mean(d**2))


def fit_target(
    points_scene: FloatArray, centre_guess: FloatArray | None, circumradius_m: float, config: TargetDetectConfig, seed: int = 0,
    model: ReflectorModel | None = None,
) -> tuple[FloatArray, float]:
    """T_scene_target and the RMS point-to-model distance of the best fit of the model to the points."""
    import open3d as o3d

    model_xyz, model_normals = target_model_points(circumradius_m, config.model_spacing_m, model)
    tree = cKDTree(model_xyz)
    model_cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(model_xyz))
    model_cloud.normals = o3d.utility.Vector3dVector(model_normals)
    pts = np.asarray(points_scene, dtype=np.float64)
    rng = np.random.default_rng(seed)
    sub = pts[rng.choice(len(pts), min(len(pts), 200), replace=False)]
    centroid = pts.mean(axis=0) if centre_guess is None else np.asarray(centre_guess, float)
    model_centroid = model_xyz.mean(axis=0)  # the foam puts it well off the target's origin
    trunc = config.fit_truncate_m
    # Coarse: score every start orientation, its centre placed so that the model's centroid
    # lies on the data's, and keep the best few for ICP.
    R = candidate_rotations(config.num_yaw_starts)  # (C, 3, 3)
    # x_target = R^T (x_scene - centroid) + model_centroid, for all C starts at once
    local = np.einsum("cji,nj->cni", R, sub - centroid) + model_centroid
    d, _ = tree.query(local.reshape(-1, 3), distance_upper_bound=3 * trunc)
    cost = np.mean(np.minimum(d, 3 * trunc).reshape(len(R), -1) ** 2, axis=1)
    scored = [
        (float(cost[c]), make_transform(R[c], centroid - R[c] @ model_centroid)) for c in np.argsort(cost)
    ]
    reg = o3d.pipelines.registration
    data = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    best: tuple[float, FloatArray] | None = None
    for _, T0 in scored[: config.num_icp_starts]:
        init = invert_transform(T0)
        T = init
        for dist in (3 * trunc, trunc):
            res = reg.registration_icp(
                data, model_cloud, dist, T, reg.TransformationEstimationPointToPlane(reg.TukeyLoss(k=dist)),
                reg.ICPConvergenceCriteria(max_iteration=40),
            )
            T = np.asarray(res.transformation)
        s = _score(tree, transform_points(T, pts), trunc)
        if best is None or s < best[0]:
            best = (s, T)
    assert best is not None
    return invert_transform(best[1]), float(np.sqrt(best[0]))


def fit_target_hung(
    points_scene: FloatArray, up_scene: FloatArray, circumradius_m: float, config: TargetDetectConfig,
    model: ReflectorModel | None = None,
) -> tuple[FloatArray, float]:
    """Like fit_target for a reflector in its kind's standard mounting (radcal.reflector.mounting_rotation:
    octahedral catch-rain, trihedral axis level): only the yaw about the vertical and the centre
    are free (4 DoF instead of 6).

    Sparse scan lines fit many 6-DoF poses of a hung reflector; fixing roll and pitch keeps the
    fit on target (measured in docs/method.md, "A 4-DoF fit for hung reflectors").
    """
    model_xyz, model_normals = target_model_points(circumradius_m, config.model_spacing_m, model)
    tree = cKDTree(model_xyz)
    pts = np.asarray(points_scene, dtype=np.float64)
    R_up = _rotation_z_to(up_scene) @ np.eye(3)
    C = mounting_rotation(model.kind if model is not None else "octahedral")
    trunc = config.fit_truncate_m

    def rot(yaw: float) -> FloatArray:
        c, s_ = np.cos(yaw), np.sin(yaw)
        return R_up @ np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]]) @ C

    def score(yaw: float, t: FloatArray, cap: float) -> float:
        d, _ = tree.query((pts - t) @ rot(yaw), distance_upper_bound=cap)
        return float(np.mean(np.minimum(d, cap) ** 2))

    starts = _hung_starts(pts, tree, rot, model_xyz.mean(axis=0), config)
    best: tuple[float, float, FloatArray] | None = None
    # ICP on at most 600 points: a paper-preset target has up to 4000, and the fit is no better for them.
    fit_pts = pts[np.random.default_rng(1).choice(len(pts), min(len(pts), 600), replace=False)]
    for _, yaw0, t0 in starts[: config.num_icp_starts]:
        x = _hung_icp(np.r_[yaw0, t0], fit_pts, tree, model_xyz, model_normals, rot, trunc)
        sc = score(x[0], x[1:], trunc)
        if best is None or sc < best[0]:
            best = (sc, x[0], x[1:].copy())
    assert best is not None
    return make_transform(rot(best[1]), best[2]), float(np.sqrt(best[0]))


def _hung_starts(
    pts: FloatArray, tree: cKDTree, rot: Callable[[float], FloatArray], model_centroid: FloatArray, config: TargetDetectConfig
) -> list[tuple[float, float, FloatArray]]:
    """(coarse cost, yaw, centre) starts for fit_target_hung's ICP, best first.

    Every yaw (5 deg steps) and centre offsets around the centroid-matched placement (the sides
    the lidar saw pull the data's centroid off the model's by up to ~10 cm).
    """
    centroid = pts.mean(axis=0)
    trunc = config.fit_truncate_m
    yaws = np.arange(config.num_yaw_starts * 3) * 2 * np.pi / (config.num_yaw_starts * 3)
    g = np.arange(-1, 2) * 0.06
    offsets = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    sub = pts[np.random.default_rng(0).choice(len(pts), min(len(pts), 150), replace=False)]
    starts = []
    for y in yaws:
        R = rot(y)
        t = centroid - R @ model_centroid + offsets  # (O, 3)
        local = np.einsum("onj,jk->onk", sub[None, :, :] - t[:, None, :], R)
        d, _ = tree.query(local.reshape(-1, 3), distance_upper_bound=2 * trunc)
        cost = np.mean(np.minimum(d, 2 * trunc).reshape(len(offsets), -1) ** 2, axis=1)
        k = int(np.argmin(cost))
        starts.append((float(cost[k]), y, t[k]))
    starts.sort(key=lambda x: x[0])
    return starts


def _hung_icp(
    x: FloatArray,
    fit_pts: FloatArray,
    tree: cKDTree,
    model_xyz: FloatArray,
    model_normals: FloatArray,
    rot: Callable[[float], FloatArray],
    trunc: float,
) -> FloatArray:
    """(yaw, centre) refined from `x` by point-to-plane ICP, the solve robust (soft L1)."""
    from scipy.optimize import least_squares

    for cap in (3 * trunc, 3 * trunc, trunc, trunc, trunc):  # ICP: correspondences, then a robust solve
        local = (fit_pts - x[1:]) @ rot(x[0])
        d, idx = tree.query(local)
        keep = d < cap
        if keep.sum() < 6:
            break
        m, n, q = model_xyz[idx[keep]], model_normals[idx[keep]], fit_pts[keep]

        def residual(v, m=m, n=n, q=q):
            return np.einsum("ij,ij->i", (q - v[1:]) @ rot(v[0]) - m, n)

        x = least_squares(residual, x, loss="soft_l1", f_scale=0.5 * trunc, x_scale=[0.1, 0.05, 0.05, 0.05]).x
    return x
