"""The mesh fit of a reflector (TargetDetectConfig.fit_model `mesh`, and `both` with the plate fit): the reflector as
dataset.yaml describes it (radcal.reflector.ReflectorModel: its plates and its foam, by default the
paper's two blocks) fitted to the raw points near a candidate.

fit_target: point-to-plane ICP from many starting orientations (6 DoF), scored by the truncated
data-to-model distance; fit_target_hung: the same for a reflector hung catch-rain (yaw and centre
only). ray_polish then refits that pose on the rays' range residuals, where the points' sensor
origins are known. Why both: the nearest-surface score finds the pose's basin from any start, but it
is biased under range noise (a point pushed into a foam block is nearer the block's other faces than
the face its ray hit). The range residual is the lidar's own measurement, unbiased at any noise, and
it states the apex's standard error. radcal.frontend.targets finds the candidates and picks between
this and the plate fit.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from radcal.config import TargetDetectConfig
from radcal.frontend.plate_fit import rotation_z_to as _rotation_z_to
from radcal.geometry import invert_transform, make_transform, transform_points
from radcal.reflector import ReflectorModel, catch_rain_rotation, mounting_rotation, sample_mesh_surface

FloatArray = NDArray[np.float64]
Cast = tuple[FloatArray, FloatArray, NDArray[np.bool_], NDArray[np.int64]]
"""_cast's (range residual (N,), hit surface's normal in the scene frame (N, 3), hit (N,), primitive id (N,))."""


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


def mesh_rmse(
    T_scene_target: FloatArray, points_scene: FloatArray, circumradius_m: float, config: TargetDetectConfig, model: ReflectorModel | None = None,
) -> float:
    """fit_target's figure (the RMS point-to-model distance, truncated at fit_truncate_m) of a given pose."""
    model_xyz, _ = target_model_points(circumradius_m, config.model_spacing_m, model)
    local = transform_points(invert_transform(np.asarray(T_scene_target, float)), np.asarray(points_scene, float))
    return float(np.sqrt(_score(cKDTree(model_xyz), local, config.fit_truncate_m)))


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


@dataclass(frozen=True)
class RayFit:
    """The ray-cast polish of a mesh pose (ray_polish): T_scene_target, the range noise measured on the
    model's surface (robust std of the rays' range residuals), the apex standard error that noise and
    the rays' geometry give, and the rays that hit the model within the robust band."""

    T_scene_target: FloatArray
    range_sigma_m: float
    apex_sigma_m: float
    num_rays: int
    behind_sigma_m: float = float("nan")  # the range noise seen behind the metal (NaN: under 10 such rays)
    num_behind: int = 0  # the points behind the metal that behind_sigma_m is measured on

    def explains_rays(self) -> bool:
        """Whether the declared model explains the rays: the noise of all their range residuals is within
        MODEL_NOISE_RATIO of the noise behind the metal, where nothing but range noise can put a point
        (the lidar does not see through a plate), whatever foam is or is not in front. Under 10 points
        behind the metal there is no evidence either way, and the apex gate judges the pose alone.

        The noise behind the metal is compared at one standard error over its estimate (BEHIND_MEDIAN_REL_SE):
        it is measured on 10-40 points, and on dev `three_small` it came out 18-20 mm on three sightings
        against 30-40 mm on the others (the same 3 cm lidar), which set their ray fits aside (2.4-3.4 mm
        off) for the nearest-surface poses (up to 11.1 mm off, with no apex gate). At the estimate alone
        9 % of sightings with 16 points behind the metal are so judged by chance, at one standard error 2 %;
        rays with 70 mm of noise against 30 mm behind are still caught on 75 % (two standard errors: 46 %).
        """
        spread = 1.0 + BEHIND_MEDIAN_REL_SE / np.sqrt(max(self.num_behind, 1))
        return not bool(self.range_sigma_m > MODEL_NOISE_RATIO * spread * self.behind_sigma_m)


TUKEY_C = 4.685  # Tukey's biweight constant, in robust sigmas: 95 % efficiency on Gaussian residuals
MODEL_NOISE_RATIO = 1.5
"""RayFit.explains_rays: where the declared model is right both noises are one (measured 0.9-1.2 on the
default target at 1.5-4 cm of noise); foam not as declared put 70-100 mm of "noise" on the rays against
2-3 cm behind the metal (BENCHMARKS.md, session 29)."""
BEHIND_MEDIAN_REL_SE = 1.17
"""Relative standard error of sigma from the median of n half-normal residuals, times sqrt(n): the
median's 1 / (2 f(m) sqrt(n)) with f(m) = 0.636 at m = 0.674 sigma, over m."""


def ray_polish(
    T_scene_target: FloatArray, points_scene: FloatArray, origins_scene: FloatArray, up_scene: FloatArray | None,
    circumradius_m: float, model: ReflectorModel | None = None, iterations: int = 12,
) -> RayFit | None:
    """The mesh pose refitted on range residuals: each point's measured range against the range at which
    its ray (from its sensor origin) meets the model first; None where the origins are unknown or
    fewer than 20 rays meet the model.

    Why: the lidar's noise is along the ray, and the ray sees only the model's first surface. The nearest-
    surface distance that fit_target scores is blind to which side of a surface a point lies: a point
    pushed by noise into a foam block is nearer to the block's other faces than to the face its ray hit,
    so the block's visible faces are fitted towards the sensor (under 4 cm of range noise the default
    target's centre was 10 mm nearer the sensor on average, 10.7 mm in median: BENCHMARKS.md, session
    29). Range residuals are the measurement itself, unbiased at any noise; the robust band (Tukey at
    TUKEY_C sigmas) is scaled by the noise measured on them, not set in metres. Gauss-Newton on each
    ray's hit plane, recast each iteration; up_scene: only the yaw about it and the apex move.
    """
    import open3d as o3d

    pts = np.asarray(points_scene, float)
    org = np.asarray(origins_scene, float)
    known = np.isfinite(org).all(axis=1)
    if known.sum() < 20:
        return None
    pts, org = pts[known], org[known]
    v, t, part = (model or ReflectorModel(circumradius_m=circumradius_m)).mesh()
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(_tensor(v.astype(np.float32)), _tensor(t.astype(np.uint32)))
    ray = pts - org
    rng_meas = np.linalg.norm(ray, axis=1)
    d = ray / rng_meas[:, None]
    T = np.array(T_scene_target, float)
    up = None if up_scene is None else np.asarray(up_scene, float) / np.linalg.norm(up_scene)
    r, _, hit, _ = _cast(scene, T, org, d, rng_meas)
    if hit.sum() < 20:
        return None
    for k in range(2):  # the noise measured at the start, then again at the pose it gave
        sigma = max(float(1.4826 * np.median(np.abs(r[hit] - np.median(r[hit])))), 1e-4)
        if k == 0:
            T = _best_shift(scene, T, org, d, rng_meas, TUKEY_C * sigma)
        T, (r, N, hit, prim) = _descend_rays(scene, T, org, d, rng_meas, pts, up, TUKEY_C * sigma, iterations)
    w = hit & (np.abs(r) < TUKEY_C * sigma)
    if w.sum() < 20:
        return None
    J = _ray_jacobian(N[w], d[w], pts[w], T[:3, 3], up)
    cov_t = sigma**2 * np.linalg.inv(J.T @ J + 1e-12 * np.eye(J.shape[1]))[-3:, -3:]
    return RayFit(T, sigma, float(np.sqrt(np.trace(cov_t))), int(w.sum()), *_behind_metal_sigma(r, hit, prim, part))


def _behind_metal_sigma(r: FloatArray, hit: NDArray[np.bool_], prim: NDArray[np.int64], part: NDArray[np.int32]) -> tuple[float, int]:
    """(the range noise (m) of the points measured beyond the plate their ray meets first (the median of a
    half-normal is 0.674 sigma), NaN under 10 such points; how many there are), from _cast's range
    residuals r, hits and primitive ids at the final pose."""
    metal = hit & (part[np.where(hit, prim, 0)] == 0)
    behind = r[metal]
    behind = behind[behind > 0]
    return (float(np.median(behind) / 0.674) if len(behind) >= 10 else float("nan")), len(behind)


def _best_shift(scene, T: FloatArray, org: FloatArray, d: FloatArray, rng_meas: FloatArray, c: float) -> FloatArray:
    """T moved to the lowest _ray_cost of a +-3 cm apex grid (1 cm steps) about it.

    Why: the nearest-surface fit's bias (its centre up to 2.5 cm nearer the sensor) can leave the
    start outside the range cost's basin, whose walls are rays leaving or reaching the model's edges.
    """

    g = np.arange(-3, 4) * 0.01
    shifts = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    R, apex = T[:3, :3], T[:3, 3]
    o_local = (org[None] - apex - shifts[:, None]) @ R  # (S, N, 3)
    rays = np.concatenate([o_local, np.broadcast_to(d @ R, o_local.shape)], axis=-1).reshape(-1, 6)
    t_hit = scene.cast_rays(_tensor(rays.astype(np.float32)))["t_hit"].numpy().astype(float).reshape(len(shifts), -1)
    hit = np.isfinite(t_hit)
    r = np.where(hit, rng_meas[None] - np.where(hit, t_hit, 0.0), 0.0)
    best = int(np.argmin(_ray_costs(r, hit, c)))
    return make_transform(R, apex + shifts[best])


def _ray_costs(r: FloatArray, hit: NDArray[np.bool_], c: float) -> FloatArray:
    """Mean Tukey biweight loss of the range residuals (..., N) at scale c, over the last axis; a ray
    that misses the model costs the loss's ceiling, as a residual beyond c does (a pose cannot gain by
    turning rays away)."""
    u2 = np.where(hit, np.minimum((r / c) ** 2, 1.0), 1.0)
    return np.mean(1.0 - (1.0 - u2) ** 3, axis=-1)


def _ray_cost(r: FloatArray, hit: NDArray[np.bool_], c: float) -> float:
    """_ray_costs of one pose's rays (N,)."""
    return float(_ray_costs(r, hit, c))


def _ray_jacobian(N: FloatArray, d: FloatArray, pts: FloatArray, apex: FloatArray, up: FloatArray | None) -> FloatArray:
    """d (range residual) / d (rotation about the apex (about `up` only, if given), translation) of rays
    meeting planes of normal N (scene frame) at about pts."""
    cos = np.sum(N * d, axis=1)
    cos = np.where(np.abs(cos) < 0.1, np.where(cos < 0, -0.1, 0.1), cos)  # a grazing ray: its range is the plane's edge, not a slope
    J = np.c_[np.cross(N, pts - apex) / cos[:, None], -N / cos[:, None]]
    return np.c_[J[:, :3] @ up, J[:, 3:]] if up is not None else J


def _descend_rays(
    scene, T: FloatArray, org: FloatArray, d: FloatArray, rng_meas: FloatArray, pts: FloatArray, up: FloatArray | None,
    c: float, iterations: int,
) -> tuple[FloatArray, Cast]:
    """(T, _cast at T) by Gauss-Newton (IRLS, Tukey at c) on the rays' range residuals, each ray's hit plane recast every
    step; a step is kept only where _ray_cost falls (halved up to six times). The cast at the pose
    returned comes back with it: ray_polish's figures are taken there."""
    r, N, hit, prim = _cast(scene, T, org, d, rng_meas)
    cost = _ray_cost(r, hit, c)
    for _ in range(iterations):
        w = np.where(hit, np.maximum(1.0 - (r / c) ** 2, 0.0) ** 2, 0.0)
        J = _ray_jacobian(N, d, pts, T[:3, 3], up)
        x = -np.linalg.solve(J.T @ (J * w[:, None]) + 1e-9 * np.eye(J.shape[1]), J.T @ (w * r))
        for scale in 0.5 ** np.arange(7):
            omega = scale * (x[0] * up if up is not None else x[:3])
            T_new = make_transform(Rotation.from_rotvec(omega).as_matrix() @ T[:3, :3], T[:3, 3] + scale * x[-3:])
            r_new, N_new, hit_new, prim_new = _cast(scene, T_new, org, d, rng_meas)
            cost_new = _ray_cost(r_new, hit_new, c)
            if cost_new < cost:
                break
        else:
            return T, (r, N, hit, prim)
        T, r, N, hit, prim, cost = T_new, r_new, N_new, hit_new, prim_new, cost_new
        if np.linalg.norm(scale * x[-3:]) < 1e-5 and np.linalg.norm(omega) < 1e-5:
            break
    return T, (r, N, hit, prim)


def _cast(scene, T: FloatArray, org: FloatArray, d: FloatArray, rng_meas: FloatArray) -> Cast:
    """(range residual (N,), the hit surface's normal in the scene frame (N, 3), hit (N,), the hit
    triangle's id (N,), meaningless where not hit) of each ray cast against the model at T_scene_target."""

    R, c = T[:3, :3], T[:3, 3]
    rays = np.c_[(org - c) @ R, d @ R].astype(np.float32)
    ans = scene.cast_rays(_tensor(rays))
    t_hit = ans["t_hit"].numpy().astype(float)
    hit = np.isfinite(t_hit)
    N = ans["primitive_normals"].numpy().astype(float) @ R.T
    r = np.where(hit, rng_meas - np.where(hit, t_hit, 0.0), 0.0)
    return r, N, hit, ans["primitive_ids"].numpy().astype(np.int64)


def _tensor(x: NDArray[np.float32] | NDArray[np.uint32]) -> Any:
    """An Open3D tensor of x (open3d imported lazily: heavy)."""
    import open3d as o3d

    return o3d.core.Tensor(x)  # type: ignore[call-overload]  # open3d's stub lacks Tensor(ndarray)
