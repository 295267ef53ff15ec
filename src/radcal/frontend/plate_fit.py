"""Fit a corner reflector's plates, not its foam: the apex of three orthogonal plates (the radar phase centre).

Why this design: the radar sees only the metal, and the only part every reflector shares is its
three orthogonal square plates of known circumradius (radcal.reflector); foam blocks, masts,
tripods and tape differ from one build to the next. So the model is the plates alone, and
whatever the lidar sees off them (foam faces, stands) is an outlier by construction: a robust
point-to-plate fit (Tukey weights, so points beyond `plate_inlier_m` weigh nothing, not "a
little") over the target's points gathered from all its sightings. The plates' intersection is
the model's origin, so the fit returns the apex directly. The plates look the same under the 24
rotations of a cube (and so do the radar's eight trihedral lobes), so the orientation is found
up to that symmetry, which nothing downstream can tell apart.

Search: the best cells of a yaw x apex grid (num_plate_starts) and the corners of orthogonal
plane triples segmented from the points (num_triple_starts) are each descended, and the best few
polished on more points; the plate cost decides. Next to foam the cost's minimum sits 1-2 cm off
the apex, towards the foam and the sensor, at the plate_inlier_m band (BENCHMARKS.md, session 26):
the cost, not only the search, is the limit there, so the pose is last refitted with the band
narrowed to the range noise seen behind the plates (noise_band_polish). That band is in range
error along each point's ray (its residual over the cosine of its incidence on its plate): lidar
noise lies along the ray, so one band in plate-normal metres is too wide for a grazing point and
too narrow for a head-on one, and foam points inside it pulled the plate (BENCHMARKS.md, session 29).

The cost, its residuals and the descent (batched over starts): radcal.frontend.plate_descent.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from radcal.config import TargetDetectConfig
from radcal.frontend.plate_descent import (
    Plates,
    _costs,
    _descend,
    _descend_all,
    _lowest_costs,
    _pose_cost,
    _pose_costs,
    _Rays,
    as_plates,
    incidence_cos,
    plate_residuals,
    sided_residuals,
)
from radcal.frontend.rejection import PLATE_RMSE_REL_SE, GateFailure, Stage, with_points_needed
from radcal.geometry import invert_transform, make_transform
from radcal.reflector import ReflectorKind, mounting_rotation, yaw_matrix

FloatArray = NDArray[np.float64]

NOISE_BAND = 2.0  # the final polish's inlier band, in sigmas of the range noise seen behind the plates
MAX_BAND = 2.0  # x plate_inlier_m: the widest polish band (range error along the ray; past it noise is not measured)


@dataclass(frozen=True)
class PlateFit:
    """The fitted T_scene_target and its figures on the plates: the RMS of the inlier residuals,
    the share of points on a plate (within the inlier distance), and the inliers per plate."""

    T_scene_target: FloatArray
    plate_rmse_m: float
    inlier_fraction: float
    plate_inliers: tuple[int, int, int]
    num_points: int


def rotation_z_to(up: FloatArray) -> FloatArray:
    """The smallest rotation taking +z onto the unit vector `up`."""
    up = np.asarray(up, float) / np.linalg.norm(up)
    axis = np.cross([0.0, 0.0, 1.0], up)
    angle = np.arctan2(np.linalg.norm(axis), up[2])
    if np.linalg.norm(axis) < 1e-12:
        return np.eye(3)
    return Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle).as_matrix()


def _hung_starts(rays: _Rays, up_scene: FloatArray, a: Plates, cap_m: float, keep: int) -> list[FloatArray]:
    """Best T_target_scene starts of a reflector in its standard mounting (radcal.reflector.mounting_rotation):
    yaw every 5 deg of the 120 that the octahedral plates repeat in (a trihedral: all 360), the
    apex on a 7^3 grid (5 cm) around the points' centroid (foam pulls the centroid off the apex
    by up to ~15 cm)."""
    R_up = rotation_z_to(up_scene)
    C = mounting_rotation(a.kind)
    g = np.arange(-3, 4) * 0.05
    t = rays.points.mean(axis=0) + np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    sub = rays.subsample(400, 600, seed=0)
    scored = []
    for yaw in np.radians(np.arange(0.0, 360.0 if a.one_octant else 120.0, 5.0)):
        R = R_up @ yaw_matrix(yaw) @ C  # R_scene_target
        lowest, cost = _lowest_costs(np.broadcast_to(R, (len(t), 3, 3)), t, sub, a, 2 * cap_m, 3)
        for o in lowest:
            scored.append((float(cost[o]), invert_transform(make_transform(R, t[o]))))
    scored.sort(key=lambda s: s[0])
    return [T for _, T in scored[:keep]]


def segment_planes(points: FloatArray, distance_m: float, min_inliers: int, max_planes: int = 8) -> list[tuple[FloatArray, FloatArray]]:
    """Up to max_planes (unit normal, point on it) found one after another by RANSAC (Open3D
    segment_plane), each plane's inliers removed before the next; stops under min_inliers."""
    import open3d as o3d

    o3d.utility.random.seed(0)
    rest = np.asarray(points, float)
    planes: list[tuple[FloatArray, FloatArray]] = []
    while len(planes) < max_planes and len(rest) >= max(min_inliers, 3):
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(rest))
        model, idx = pcd.segment_plane(distance_m, 3, 1000)
        if len(idx) < min_inliers:
            break
        inl = rest[idx]
        _, _, Vt = np.linalg.svd(inl - inl.mean(axis=0), full_matrices=False)  # least squares on the inliers
        planes.append((Vt[2], inl.mean(axis=0)))
        rest = np.delete(rest, idx, axis=0)
    return planes


def _triple_starts(rays: _Rays, up_scene: FloatArray | None, a: Plates, cap_m: float, keep: int) -> list[FloatArray]:
    """T_target_scene starts at the corners of near-orthogonal plane triples segmented from the points.

    Why: next to a large foam block the yaw/apex grid's best cells sit on the foam's faces (also
    planes at right angles), and descent from there does not reach the plates' apex although the
    cost is lower at it. Every triple of orthogonal planes whose corner lies within 1.5 a of the
    points' centroid is a candidate apex (foam corners too); the plate cost decides among them.
    """
    planes = segment_planes(rays.points, 0.4 * cap_m, max(8, len(rays.points) // 40), max_planes=10)
    centroid = rays.points.mean(axis=0)
    cube = Rotation.create_group("O").as_matrix()
    C = mounting_rotation(a.kind)
    R_up = None if up_scene is None else rotation_z_to(up_scene)
    poses: list[FloatArray] = []
    for i in range(len(planes)):
        for j in range(i + 1, len(planes)):
            for k in range(j + 1, len(planes)):
                N = np.array([planes[i][0], planes[j][0], planes[k][0]])
                if np.abs(N @ N.T - np.eye(3)).max() > np.sin(np.radians(15)):
                    continue
                corner = np.linalg.solve(N, [N[m] @ planes[(i, j, k)[m]][1] for m in range(3)])
                if np.linalg.norm(corner - centroid) > 1.5 * a.a:
                    continue
                U, _, Vt = np.linalg.svd(N.T)  # the nearest rotation whose columns are the normals
                R = U @ Vt
                R = R if np.linalg.det(R) > 0 else R @ np.diag([1.0, 1.0, -1.0])
                poses += [invert_transform(make_transform(R_k, corner)) for R_k in _mounted_like(R, R_up, C, cube, a.one_octant)]
    if not poses:
        return []
    scored = sorted(zip(_pose_costs(poses, rays.subsample(400, 600, seed=0), a, 2 * cap_m).tolist(), poses), key=lambda s: s[0])
    return [T for _, T in scored[:keep]]


def _mounted_like(R: FloatArray, R_up: FloatArray | None, C: FloatArray, cube: FloatArray, one_octant: bool) -> list[FloatArray]:
    """R_scene_target candidates of a plane triple whose normals are R's columns: R itself for any
    mounting; for the standard mounting, the cube rotation of R nearest a pure yaw, then that yaw
    (a trihedral: every cube rotation within 12 deg of one, since which octant is the cup matters)."""
    if R_up is None:
        return [R]
    Y = [R_up.T @ R @ g @ C.T for g in cube]
    chosen = [y for y in Y if y[2, 2] > np.cos(np.radians(12))] if one_octant else [max(Y, key=lambda y: y[2, 2])]
    return [R_up @ yaw_matrix(float(np.arctan2(y[1, 0], y[0, 0]))) @ C for y in chosen]


def _free_starts(rays: _Rays, a: Plates, cap_m: float, keep: int) -> list[FloatArray]:
    """Starts for any mounting: 500 random orientations (the plates repeat under 24 of them, so
    that is ~12000 samples of the orientation group) about the centroid."""
    Rs = Rotation.random(500, random_state=0).as_matrix()
    t = np.broadcast_to(rays.points.mean(axis=0), (len(Rs), 3))
    cost = _costs(Rs, t, rays.subsample(150, 300, seed=0), a, 2 * cap_m)
    return [invert_transform(make_transform(Rs[c], t[c])) for c in np.argsort(cost)[:keep]]


def fit_plates(
    points_scene: FloatArray, up_scene: FloatArray | None, circumradius_m: float, config: TargetDetectConfig,
    origins_scene: FloatArray | None = None, passing: tuple[FloatArray, FloatArray] | None = None,
    kind: ReflectorKind = "octahedral",
) -> PlateFit:
    """Fit the three plates to a target's points: catch-rain (only yaw and apex free) when
    up_scene is given, else any orientation. origins_scene (N, 3): each point's sensor origin
    (NaN rows where unknown), and `passing` (points, origins): rays that ended far beyond the
    target; a pose putting a plate in front of a seen point, or across a passing ray, loses."""
    pts = np.asarray(points_scene, dtype=np.float64)
    origins = None if origins_scene is None or np.isnan(origins_scene).all() else np.asarray(origins_scene, float)
    pp, po = passing if passing is not None else (np.zeros((0, 3)), np.zeros((0, 3)))
    rays = _Rays(pts, origins, np.asarray(pp, float), np.asarray(po, float))
    a, cap = as_plates(circumradius_m, kind), config.plate_inlier_m
    up = None if up_scene is None else np.asarray(up_scene, float) / np.linalg.norm(up_scene)
    # Many starts, each descended: next to foam the coarse grid's best cells lie on the foam's faces,
    # and the plates' basin is reached only from a start within a few cm and degrees of it.
    n = config.num_plate_starts
    starts = _hung_starts(rays, up, a, cap, n) if up is not None else _free_starts(rays, a, cap, n)
    starts += _triple_starts(rays, up, a, cap, config.num_triple_starts)
    fit = rays.subsample(config.max_fit_points, 2 * config.max_fit_points, seed=1)
    ends = _descend_all(fit, starts, a, cap, up)
    descended = sorted(zip(_pose_costs(ends, fit, a, cap).tolist(), ends), key=lambda c: c[0])
    # The best few on more points (descent on the subsample stops short by a few mm), chosen on those.
    final = rays.subsample(4 * config.max_fit_points, 4 * config.max_fit_points, seed=2)
    polished = _descend_all(final, [T for _, T in descended[: config.num_polish]], a, cap, up)
    best = int(np.argmin(_pose_costs(polished, final, a, cap)))
    return _figures(pts, noise_band_polish(final, polished[best], a, cap, up, polished[:best] + polished[best + 1 :]), a, cap)


def noise_band(rays: _Rays, T_ts: FloatArray, a: Plates, cap_m: float) -> float:
    """The inlier band (m of range error along the ray) that the points' own range noise sets:
    NOISE_BAND sigma, at most MAX_BAND cap_m; cap_m where the noise is not measured (no origins, or
    under 20 points behind the plates).

    Why behind: a point whose ray crossed a plate before it ends can only be there by range noise
    (nothing is seen through metal), while in front of the plates foam and stands add their faces;
    so the residuals behind the plates are the noise alone, a half-normal whose median is 0.674 sigma.
    Why along the ray: a residual off the plate is the range error times the cosine of incidence
    (plate_descent.incidence_cos), so behind the plates the residuals over that cosine are one
    normal, the residuals themselves a mixture (BENCHMARKS.md, session 29).
    """
    if rays.origins is None:
        return cap_m
    q, s = rays.points @ T_ts[:3, :3].T + T_ts[:3, 3], rays.origins @ T_ts[:3, :3].T + T_ts[:3, 3]
    r, k, valid = sided_residuals(q, s, a, 0.5 * cap_m)
    r = r / incidence_cos(q, s, k)  # the range error along the ray (the polish's residual)
    behind = -r[valid & (r < 0) & (r > -cap_m)]
    if len(behind) < 20:
        return cap_m
    return float(min(MAX_BAND * cap_m, NOISE_BAND * np.median(behind) / 0.674))


def noise_band_polish(
    rays: _Rays, T_ts: FloatArray, a: Plates, cap_m: float, up_scene: FloatArray | None, others: Sequence[FloatArray] = (),
) -> FloatArray:
    """The pose refitted with the inlier band narrowed to the range noise (noise_band, measured at
    T_ts), from the best cell of a +-2 cm apex grid about T_ts and about each of `others` (4 mm
    steps); the lowest narrowed cost wins.

    Why: at the fit's band (plate_inlier_m, 5 cm) a foam face 5-8 cm in front of a plate, blurred by
    2 cm of range noise, still pulls the plate 1-2 cm towards it (the cost's minimum, not only the
    search, sits off the apex: BENCHMARKS.md, session 26); at two sigmas of each point's own noise
    (_point_costs: the range error along its ray) it does not. The band changes the cost's
    landscape, so the grid first finds the narrowed cost's valley, and the runner-up poses of the
    wide band (a few degrees apart) are refitted too: the narrowed cost tells them apart where the
    wide one, pulled by the foam, did not (session 29). Where noise_band has no measure (cap_m),
    the polish is that of the fit's own band: without origins the same cost as the fit's (nothing
    tells behind from in front), so only the grid and the runner-ups' descents are added.
    """
    band = noise_band(rays, T_ts, a, cap_m)
    if band >= MAX_BAND * cap_m:
        return T_ts
    g = np.arange(-5, 6) * 0.004
    grid = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    starts = []
    for T in [T_ts, *others]:
        R, apex = invert_transform(T)[:3, :3], invert_transform(T)[:3, 3]
        _, cost = _lowest_costs(np.broadcast_to(R, (len(grid), 3, 3)), apex + grid, rays, a, cap_m, 1, band)
        starts.append(invert_transform(make_transform(R, apex + grid[int(np.argmin(cost))])))
    ends = _descend_all(rays, starts, a, cap_m, up_scene, front_m=band)
    return ends[int(np.argmin(_pose_costs(ends, rays, a, cap_m, band)))]


def plate_cost(
    T_scene_target: FloatArray, points_scene: FloatArray, origins_scene: FloatArray | None,
    passing: tuple[FloatArray, FloatArray] | None, circumradius_m: float, config: TargetDetectConfig,
    kind: ReflectorKind = "octahedral",
) -> float:
    """The cost that fit_plates minimises, of a given pose (e.g. another fit's, to choose between them)."""
    origins = None if origins_scene is None or np.isnan(origins_scene).all() else np.asarray(origins_scene, float)
    pp, po = passing if passing is not None else (np.zeros((0, 3)), np.zeros((0, 3)))
    rays = _Rays(np.asarray(points_scene, float), origins, np.asarray(pp, float), np.asarray(po, float))
    final = rays.subsample(4 * config.max_fit_points, 4 * config.max_fit_points, seed=2)
    return _pose_cost(invert_transform(T_scene_target), final, as_plates(circumradius_m, kind), config.plate_inlier_m)


def plate_figures(
    T_scene_target: FloatArray, points_scene: FloatArray, circumradius_m: float, config: TargetDetectConfig,
    kind: ReflectorKind = "octahedral",
) -> PlateFit:
    """The plate figures (RMSE, inlier share, inliers per plate) of a given pose."""
    return _figures(np.asarray(points_scene, float), invert_transform(T_scene_target), as_plates(circumradius_m, kind), config.plate_inlier_m)


def _figures(pts: FloatArray, T_ts: FloatArray, a: Plates, cap: float) -> PlateFit:
    r, k, valid = plate_residuals(pts @ T_ts[:3, :3].T + T_ts[:3, 3], a, 0.5 * cap)
    inlier = valid & (np.abs(r) < cap)
    counts = np.bincount(k[inlier], minlength=3)
    rmse = float(np.sqrt(np.mean(r[inlier] ** 2))) if inlier.any() else float("inf")
    per_plate = (int(counts[0]), int(counts[1]), int(counts[2]))
    return PlateFit(invert_transform(T_ts), rmse, float(inlier.mean()), per_plate, len(pts))


def gate_failure(fit: PlateFit, config: TargetDetectConfig) -> GateFailure | None:
    """Why a plate fit is not a reflector (which gate, which figure), or None when it passes.

    Why the scaling: a sparse target (32 beams, far) has few points, so its RMSE is a noisy estimate
    and its plates hold few points each. The RMSE limit allows the estimate's two-sigma spread (the
    mean square of n residuals varies by sqrt(2/n) of itself), and the per-plate count asks for a
    tenth of the target's plate points (its measured density) when that is under min_plate_points.
    """
    n_in = int(sum(fit.plate_inliers))
    rmse_limit = config.max_fit_rmse_m * float(np.sqrt(1.0 + 2.0 * np.sqrt(2.0 / max(n_in, 1))))
    if fit.plate_rmse_m > rmse_limit:
        return GateFailure("max_fit_rmse_m", fit.plate_rmse_m, rmse_limit, Stage.RESIDUAL,
                           f"plate RMSE {fit.plate_rmse_m:.3f} m over max_fit_rmse_m {config.max_fit_rmse_m} ({rmse_limit:.3f} m for {n_in} points)")  # noqa: E501
    if fit.inlier_fraction < config.min_plate_inlier_fraction:
        return GateFailure("min_plate_inlier_fraction", fit.inlier_fraction, config.min_plate_inlier_fraction, Stage.ON_PLATES,
                           f"{fit.inlier_fraction:.0%} of {fit.num_points} points on the plates, under min_plate_inlier_fraction {config.min_plate_inlier_fraction}")  # noqa: E501
    min_plate = min(config.min_plate_points, max(3, round(0.1 * n_in)))
    seen = sum(c >= min_plate for c in fit.plate_inliers)
    if seen < 3:  # the figure: the sparsest plate's inliers (fewer than min_plate exactly when a plate is not seen)
        return GateFailure("min_plate_points", min(fit.plate_inliers), min_plate, Stage.PLATES_SEEN,
                           f"plates seen {seen} of 3 (inliers per plate {list(fit.plate_inliers)}, min_plate_points {config.min_plate_points}, {min_plate} at this density)")  # noqa: E501
    sigma = apex_sigma_m(fit)
    if sigma > config.max_apex_sigma_m:
        failure = GateFailure("max_apex_sigma_m", sigma, config.max_apex_sigma_m, Stage.APEX,
                              f"apex standard error {1000 * sigma:.1f} mm over max_apex_sigma_m {config.max_apex_sigma_m} (inliers per plate {list(fit.plate_inliers)}, plate RMSE {fit.plate_rmse_m:.3f} m)")  # noqa: E501
        return with_points_needed(failure, n_in, PLATE_RMSE_REL_SE)  # here, for every plate fit: pass 1's and the template pass's
    return None


def apex_sigma_m(fit: PlateFit) -> float:
    """Standard error (m) of the fitted apex from the points on the plates.

    Why: the apex is where the three plates' planes meet, and the planes are orthogonal, so the apex's
    error along each plate's normal is that plane's offset error alone, sigma / sqrt(n_k) for the
    n_k points on plate k with residual sigma (the plate RMSE): the apex's error is
    sigma * sqrt(sum 1 / n_k). Clutter that passes the other gates does so with a few points per
    "plate" (15-55 inliers in all), and its apex is then unknown to 8-17 mm; true plate poses
    measured 1.4-15 mm, and those over 5 mm were 7-54 mm off or on the specular offset build
    (BENCHMARKS.md, "a plate pose must place its apex"). A pose that cannot place its apex within the
    issue's centre aim is not a target whatever it fits.
    """
    counts = np.maximum(np.asarray(fit.plate_inliers, float), 1.0)
    return float(fit.plate_rmse_m * np.sqrt(np.sum(1.0 / counts)))


def refine_plates(
    T_scene_target: FloatArray, points_scene: FloatArray, origins_scene: FloatArray | None, up_scene: FloatArray | None,
    circumradius_m: float, config: TargetDetectConfig, kind: ReflectorKind = "octahedral",
) -> PlateFit:
    """fit_plates' descent from a given pose only (no start search), e.g. one stop's points from the
    pose fitted on all of them: what that stop alone says about the apex."""
    origins = None if origins_scene is None or np.isnan(origins_scene).all() else np.asarray(origins_scene, float)
    pts = np.asarray(points_scene, float)
    rays = _Rays(pts, origins, np.zeros((0, 3)), np.zeros((0, 3)))
    a, cap = as_plates(circumradius_m, kind), config.plate_inlier_m
    up = None if up_scene is None else np.asarray(up_scene, float) / np.linalg.norm(up_scene)
    fit = rays.subsample(4 * config.max_fit_points, 0, seed=2)
    return _figures(pts, _descend(fit, invert_transform(T_scene_target), a, cap, up), a, cap)
