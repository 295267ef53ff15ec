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
narrowed to the range noise seen behind the plates (noise_band_polish).

Residual of a point q (target frame): its signed distance to the nearest plate whose square
footprint (|u| + |v| <= a in the plate's plane) contains q's projection; a point over no plate is
an outlier. Gates are measured on the plates only (see PlateFit). A trihedral (Plates.one_octant)
is the same fit with each plate's footprint the first quadrant's triangle (u, v >= 0, u + v <= a):
its apex is the radar phase centre as well, and its plates repeat only under three turns.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from radcal.config import TargetDetectConfig
from radcal.geometry import invert_transform, make_transform
from radcal.reflector import ReflectorKind, mounting_rotation, yaw_matrix

FloatArray = NDArray[np.float64]

# Plate k lies in the plane coordinate _NORMAL_AXIS[k] = 0 (the order of radcal.reflector.PLATE_NORMALS).
_NORMAL_AXIS = np.array([2, 0, 1])
_IN_PLANE = np.array([[0, 1], [1, 2], [0, 2]])
_U, _V = _IN_PLANE[:, 0], _IN_PLANE[:, 1]  # plate k's in-plane coordinates are q[_U[k]], q[_V[k]]
BEHIND_CAP = 3.0  # x cap: the truncation of residuals behind a plate (as its sensor sees it)
BEHIND_NOISE = 0.6  # x cap: behind a plate by less than this is range noise, costed as in front
BEHIND_WEIGHT = 2.0  # beyond that, the cost grows this much faster: the metal cannot be seen through
SEEN_THROUGH_COST = 9.0  # x cap^2: a passing ray (it ended far beyond the target) that crosses a plate
NOISE_BAND = 2.0  # the final polish's inlier band, in sigmas of the range noise seen behind the plates


@dataclass(frozen=True)
class Plates:
    """The plates fitted: circumradius (or trihedral edge) a, and whether they are one octant's
    triangles (a trihedral) rather than the octahedral reflector's three squares."""

    a: float
    one_octant: bool = False

    @property
    def kind(self) -> ReflectorKind:
        return "trihedral" if self.one_octant else "octahedral"

    def footprint(self, u: FloatArray, v: FloatArray, margin_m: float) -> NDArray[np.bool_]:
        """Whether in-plane coordinates (u, v) lie on a plate (widened by margin_m)."""
        if self.one_octant:
            return (u >= -margin_m) & (v >= -margin_m) & (u + v <= self.a + margin_m)
        return np.abs(u) + np.abs(v) <= self.a + margin_m


def as_plates(circumradius_m: float | Plates, kind: ReflectorKind = "octahedral") -> Plates:
    return circumradius_m if isinstance(circumradius_m, Plates) else Plates(float(circumradius_m), kind == "trihedral")


@dataclass(frozen=True)
class PlateFit:
    """The fitted T_scene_target and its figures on the plates: the RMS of the inlier residuals,
    the share of points on a plate (within the inlier distance), and the inliers per plate."""

    T_scene_target: FloatArray
    plate_rmse_m: float
    inlier_fraction: float
    plate_inliers: tuple[int, int, int]
    num_points: int


def plate_residuals(
    q: FloatArray, circumradius_m: float | Plates, margin_m: float, kind: ReflectorKind = "octahedral",
) -> tuple[FloatArray, NDArray[np.int64], NDArray[np.bool_]]:
    """(signed residual (N,), plate index (N,), valid (N,)) of target-frame points q (N, 3)."""
    plates = as_plates(circumradius_m, kind)
    w = q[:, _NORMAL_AXIS]  # (N, 3): signed distance to each plate's plane
    on = plates.footprint(q[:, _U], q[:, _V], margin_m)  # (N, 3)
    d = np.where(on, np.abs(w), np.inf)
    k = np.argmin(d, axis=1)
    i = np.arange(len(q))
    return w[i, k], k, np.isfinite(d[i, k])


def seen_through(q: FloatArray, s: FloatArray, circumradius_m: float | Plates, margin_m: float) -> NDArray[np.bool_]:
    """(...,) True where the point q lies more than margin_m beyond the first plate that the ray from
    its sensor origin s crosses (target frame, (..., 3) each): the lidar cannot see through metal.
    False where s is NaN (origin unknown)."""
    d = q - s
    rho = np.sqrt(np.add.reduce(d * d, axis=-1))  # np.linalg.norm's own sum, without its call overhead
    d = d / np.maximum(rho, 1e-12)[..., None]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -s[..., _NORMAL_AXIS] / d[..., _NORMAL_AXIS]  # (..., 3): ray parameter at each plate's plane
        u = s[..., _U] + t * d[..., _U]  # the crossing's in-plane coordinates, plate by plate
        v = s[..., _V] + t * d[..., _V]
        first = np.where((t > 0) & as_plates(circumradius_m).footprint(u, v, 0.0), t, np.inf).min(axis=-1)
        return rho > first + margin_m


def _pose_cost(T_ts: FloatArray, rays: _Rays, a: Plates, cap_m: float, front_m: float | None = None) -> float:
    """_truncated_cost of the rays' points at T_target_scene, plus SEEN_THROUGH_COST cap^2 for every
    passing ray (one that ended far beyond the target) that crosses a plate, per target point."""
    return float(_pose_costs([T_ts], rays, a, cap_m, front_m)[0])


def _pose_costs(Ts: list[FloatArray], rays: _Rays, a: Plates, cap_m: float, front_m: float | None = None) -> FloatArray:
    """(S,) _pose_cost of S poses T_target_scene in one batch, equal to S calls bit for bit: each pose
    moves the points by its own matrix product as one call would, and the rest is elementwise or a
    per-row mean (the same pairwise sum as one row's)."""

    def local(x: FloatArray) -> FloatArray:
        return _moved(x, Ts)

    s = None if rays.origins is None else local(rays.origins)
    total = _truncated_cost(local(rays.points), s, a, cap_m, front_m) * len(rays.points)
    if len(rays.passing_points):
        crossed = seen_through(local(rays.passing_points), local(rays.passing_origins), a, 0.0).sum(axis=-1)
        total = total + SEEN_THROUGH_COST * (cap_m if front_m is None else front_m) ** 2 * crossed.astype(float)
    return total / max(len(rays.points), 1)


@dataclass(frozen=True)
class _Rays:
    points: FloatArray
    origins: FloatArray | None
    passing_points: FloatArray
    passing_origins: FloatArray

    def subsample(self, n: int, m: int, seed: int) -> _Rays:
        rng = np.random.default_rng(seed)
        i = rng.choice(len(self.points), min(len(self.points), n), replace=False)
        j = rng.choice(len(self.passing_points), min(len(self.passing_points), m), replace=False)
        return _Rays(self.points[i], None if self.origins is None else self.origins[i], self.passing_points[j], self.passing_origins[j])


def sided_residuals(q: FloatArray, s: FloatArray | None, a: Plates, margin_m: float) -> tuple[FloatArray, NDArray[np.int64], NDArray[np.bool_]]:
    """plate_residuals signed by what the sensor can see: where the ray from a point's sensor s to
    it (target frame) crosses a plate first, the point lies behind metal, which hides everything:
    its residual is minus its distance from that plate's plane, and that plate is its plate. Every
    other point gets its unsigned distance to the nearest plate. Points with unknown s (NaN rows,
    or s None) are unsigned."""
    r, k, valid = plate_residuals(q, a, margin_m)
    r = np.abs(r)
    if s is None:
        return r, k, valid
    with np.errstate(divide="ignore", invalid="ignore"):
        sm, qm = s[:, _NORMAL_AXIS], q[:, _NORMAL_AXIS]  # (N, 3)
        f = sm / (sm - qm)  # where the ray crosses each plate's plane, as a fraction of the way to q
        d = q - s
        on = a.footprint(s[:, _U] + f * d[:, _U], s[:, _V] + f * d[:, _V], 0.0)  # (N, 3) at the crossing
        crossed = (f > 0) & (f < 1) & on
    first = np.argmin(np.where(crossed, f, np.inf), axis=1)
    blocked = crossed.any(axis=1)  # the first crossing is a crossing wherever there is one
    r = np.where(blocked, -np.abs(qm[np.arange(len(q)), first]), r)
    return r, np.where(blocked, first, k), valid | blocked


def _point_costs(q: FloatArray, s: FloatArray | None, a: Plates, cap_m: float, front_m: float | None = None) -> FloatArray:
    """(N,) cost of target-frame points q (N, 3) seen from s (sided_residuals): in front of the
    plates min(r^2, cap^2) (foam and stands stand in front of the metal, so they weigh no more than
    cap^2), behind a plate min(r^2, (BEHIND_CAP cap)^2), over no plate cap^2. front_m (default
    cap_m): the band in front of the plates alone (behind them only noise lies, never foam)."""
    f = cap_m if front_m is None else front_m
    r, _, valid = sided_residuals(q, s, a, 0.5 * cap_m)
    r2, f2 = r * r, f * f
    near = r2 if front_m is None else np.minimum(r2, f2)  # a narrowed band: noise alike on both sides
    excess = np.maximum(-r - BEHIND_NOISE * cap_m, 0.0)
    behind = near + BEHIND_WEIGHT * (excess * excess)
    c = np.where(r >= 0, np.minimum(r2, f2), np.minimum(behind, _behind_max(cap_m)))
    return np.where(valid, c, f2)


def _behind_max(cap_m: float) -> float:
    """The most a point behind a plate costs (at BEHIND_CAP cap behind it)."""
    return float(BEHIND_CAP**2 + BEHIND_WEIGHT * (BEHIND_CAP - BEHIND_NOISE) ** 2) * cap_m**2


def _truncated_cost(q: FloatArray, s: FloatArray | None, a: Plates, cap_m: float, front_m: float | None = None) -> FloatArray:
    """Mean of _point_costs over the last-but-one axis of q (..., N, 3) (s alike, or None)."""
    flat = _point_costs(q.reshape(-1, 3), None if s is None else s.reshape(-1, 3), a, cap_m, front_m)
    return flat.reshape(q.shape[:-1]).mean(axis=-1)


def _descend(
    rays: _Rays, T_ts: FloatArray, a: Plates, cap_m: float, up_scene: FloatArray | None, iterations: int = 40, front_m: float | None = None,
) -> FloatArray:
    """Minimise _pose_cost from T_target_scene (_descend_all of one start)."""
    return _descend_all(rays, [T_ts], a, cap_m, up_scene, iterations, front_m)[0]


def _descend_all(
    rays: _Rays, starts: list[FloatArray], a: Plates, cap_m: float, up_scene: FloatArray | None, iterations: int = 40,
    front_m: float | None = None,
) -> list[FloatArray]:
    """Minimise _pose_cost from each T_target_scene start: Gauss-Newton steps with the weights of
    _point_costs (Tukey in front of the plates, steeper behind them), each accepted only where the
    cost falls (halved up to six times): the sided residuals switch plates as the pose moves, which
    plain Gauss-Newton overshoots. up_scene: only the yaw about it and the apex are free (catch-rain).

    Why in lockstep: each start keeps its own steps, acceptance and stop, but the residuals and the
    line search's costs of all starts still moving are one batched call each (a start's few hundred
    points cost numpy's per-call overhead more than flops); the poses equal one-at-a-time descents."""
    Ts = list(starts)
    cost = _pose_costs(Ts, rays, a, cap_m, front_m)
    active = list(range(len(Ts)))
    for _ in range(iterations):
        if not active:
            break
        steps = _gauss_newton_steps([Ts[i] for i in active], rays, a, cap_m, up_scene, front_m)
        pending = [(i, x, up_t) for i, (x, up_t) in zip(active, steps) if x is not None]
        moved: list[tuple[int, FloatArray, float]] = []
        for scale in 0.5 ** np.arange(7):
            if not pending:
                break
            T_new = _stepped([Ts[i] for i, _, _ in pending], scale, [(x, up_t) for _, x, up_t in pending])
            c_new = _pose_costs(T_new, rays, a, cap_m, front_m)
            still = []
            for (i, x, up_t), T, c in zip(pending, T_new, c_new):
                if c < cost[i]:
                    Ts[i], cost[i] = T, c
                    omega = scale * (x[0] * up_t if up_t is not None else x[:3])
                    moved.append((i, scale * x[-3:], omega))
                else:
                    still.append((i, x, up_t))
            pending = still
        active = [i for i, dt, omega in moved if not (np.linalg.norm(dt) < 1e-5 and np.linalg.norm(omega) < 1e-5)]
        active.sort()
    return Ts


def _moved(x: FloatArray, Ts: list[FloatArray]) -> FloatArray:
    """(S, N, 3): points x (N, 3) moved by each of S poses, as x @ R.T + t would one pose at a time
    (a stacked matrix product makes the same BLAS call per pose)."""
    Ts_stack = np.stack(Ts)
    return np.matmul(x[None], np.stack([T[:3, :3].T for T in Ts])) + Ts_stack[:, None, :3, 3]


def _stepped(Ts: list[FloatArray], scale: float, steps: list[tuple[FloatArray, FloatArray | None]]) -> list[FloatArray]:
    """Each T_ts moved by its step x (rotation vector about up_target or free, then translation) times scale."""
    omega = np.stack([scale * (x[0] * up_t if up_t is not None else x[:3]) for x, up_t in steps])
    M = np.zeros((len(Ts), 4, 4))
    M[:, :3, :3] = Rotation.from_rotvec(omega).as_matrix()
    M[:, :3, 3] = [scale * x[-3:] for x, _ in steps]
    M[:, 3, 3] = 1.0
    return list(M @ np.stack(Ts))


def _gauss_newton_steps(
    Ts: list[FloatArray], rays: _Rays, a: Plates, cap_m: float, up_scene: FloatArray | None, front_m: float | None,
) -> list[tuple[FloatArray | None, FloatArray | None]]:
    """(step, up in the target frame) of each pose: one IRLS Gauss-Newton step on the sided residuals
    (of all poses in one call); step None where under 10 points are kept (the descent stops)."""
    f = cap_m if front_m is None else front_m
    q_all = _moved(rays.points, Ts)
    s_all = None if rays.origins is None else _moved(rays.origins, Ts).reshape(-1, 3)
    rs_all, k_all, valid_all = (x.reshape(len(Ts), -1) for x in sided_residuals(q_all.reshape(-1, 3), s_all, a, 0.5 * cap_m))
    out: list[tuple[FloatArray | None, FloatArray | None]] = []
    for T_ts, q, rs, k, valid in zip(Ts, q_all, rs_all, k_all, valid_all):
        up_target = None if up_scene is None else T_ts[:3, :3] @ up_scene
        keep = valid & (rs < f) & (rs > -BEHIND_CAP * cap_m)
        if keep.sum() < 10:
            out.append((None, up_target))
            continue
        q, rs, axis = q[keep], rs[keep], _NORMAL_AXIS[k[keep]]
        r, n = q[np.arange(len(q)), axis], np.eye(3)[axis]  # the signed coordinate along the plate's normal
        excess = np.maximum(-rs - BEHIND_NOISE * cap_m, 0.0)  # behind: the IRLS weight of r^2 + W (|r| - m)^2
        tukey = np.maximum(1.0 - (rs / f) ** 2, 0.0) ** 2
        w = np.where(rs >= 0, tukey, (1.0 if front_m is None else tukey) + BEHIND_WEIGHT * excess / np.maximum(-rs, 1e-9))
        qxn = np.cross(q, n)
        J = np.c_[qxn @ up_target, n] if up_target is not None else np.c_[qxn, n]
        out.append((-np.linalg.solve(J.T @ (J * w[:, None]) + 1e-9 * np.eye(J.shape[1]), J.T @ (w * r)), up_target))
    return out


def rotation_z_to(up: FloatArray) -> FloatArray:
    """The smallest rotation taking +z onto the unit vector `up`."""
    up = np.asarray(up, float) / np.linalg.norm(up)
    axis = np.cross([0.0, 0.0, 1.0], up)
    angle = np.arctan2(np.linalg.norm(axis), up[2])
    if np.linalg.norm(axis) < 1e-12:
        return np.eye(3)
    return Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle).as_matrix()


def _costs(R: FloatArray, t: FloatArray, rays: _Rays, a: Plates, cap_m: float, front_m: float | None = None) -> FloatArray:
    """_pose_cost of C poses at once: R (C, 3, 3) R_scene_target, t (C, 3) apex in the scene frame."""
    cost = _point_part(R, t, rays, a, cap_m, front_m)
    return cost + _passing_part(R, t, rays, cap_m, front_m, a) if len(rays.passing_points) else cost


def _local(x: FloatArray, R: FloatArray, t: FloatArray) -> FloatArray:
    return np.einsum("cnj,cjk->cnk", x[None] - t[:, None], R)


def _point_part(R: FloatArray, t: FloatArray, rays: _Rays, a: Plates, cap_m: float, front_m: float | None) -> FloatArray:
    s = None if rays.origins is None else _local(rays.origins, R, t)
    return _truncated_cost(_local(rays.points, R, t), s, a, cap_m, front_m)


def _passing_part(R: FloatArray, t: FloatArray, rays: _Rays, cap_m: float, front_m: float | None, a: Plates) -> FloatArray:
    """_costs' share of the passing rays that cross a plate (never negative)."""
    crossed = seen_through(_local(rays.passing_points, R, t), _local(rays.passing_origins, R, t), a, 0.0).sum(axis=-1)
    return SEEN_THROUGH_COST * (cap_m if front_m is None else front_m) ** 2 * crossed / max(len(rays.points), 1)


def _lowest_costs(R: FloatArray, t: FloatArray, rays: _Rays, a: Plates, cap_m: float, keep: int) -> tuple[NDArray[np.int64], FloatArray]:
    """(np.argsort(cost)[:keep], cost) of cost = _costs(R, t, ...), where cost holds the true cost of
    every cell that can be among the `keep` lowest and a lower bound elsewhere.

    Why: the passing rays' share is most of the cost's work and never negative, so it is computed
    only for the cells (cheapest points' share first) whose points' share is under the keep-th
    lowest cost found so far. Where the keep + 1 lowest are not all distinct (a tie, whose order
    np.argsort leaves to the other cells' values), every cell is costed, so the answer is always
    that of _costs."""
    cost = _point_part(R, t, rays, a, cap_m, None)
    if not len(rays.passing_points):
        return np.argsort(cost)[:keep], cost
    order, done, pos = np.argsort(cost, kind="stable"), np.zeros(len(cost), bool), 0
    while pos < len(order):
        i = order[pos : pos + 16]
        cost[i] = cost[i] + _passing_part(R[i], t[i], rays, cap_m, None, a)
        done[i], pos = True, pos + 16
        if done.sum() >= keep and pos < len(order) and cost[order[pos]] > np.sort(cost[done])[keep - 1]:
            break
    lowest = np.sort(cost)[: keep + 1]
    if not (np.isfinite(lowest).all() and (np.diff(lowest) > 0).all()):
        rest = order[pos:]
        cost[rest] = cost[rest] + _passing_part(R[rest], t[rest], rays, cap_m, None, a)
    return np.argsort(cost)[:keep], cost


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
    scored: list[tuple[float, FloatArray]] = []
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
                for R_k in _mounted_like(R, R_up, C, cube, a.one_octant):
                    T = invert_transform(make_transform(R_k, corner))
                    scored.append((_pose_cost(T, rays.subsample(400, 600, seed=0), a, 2 * cap_m), T))
    scored.sort(key=lambda s: s[0])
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
    best = polished[int(np.argmin(_pose_costs(polished, final, a, cap)))]
    return _figures(pts, noise_band_polish(final, best, a, cap, up), a, cap)


def noise_band(rays: _Rays, T_ts: FloatArray, a: Plates, cap_m: float) -> float:
    """The inlier band (m) that the points' own range noise sets: NOISE_BAND sigma, at most cap_m.

    Why behind: a point whose ray crossed a plate before it ends can only be there by range noise
    (nothing is seen through metal), while in front of the plates foam and stands add their faces;
    so the residuals behind the plates are the noise alone, a half-normal whose median is 0.674 sigma.
    """
    if rays.origins is None:
        return cap_m
    q = rays.points @ T_ts[:3, :3].T + T_ts[:3, 3]
    r, _, valid = sided_residuals(q, rays.origins @ T_ts[:3, :3].T + T_ts[:3, 3], a, 0.5 * cap_m)
    behind = -r[valid & (r < 0) & (r > -cap_m)]
    if len(behind) < 20:
        return cap_m
    return float(min(cap_m, NOISE_BAND * np.median(behind) / 0.674))


def noise_band_polish(rays: _Rays, T_ts: FloatArray, a: Plates, cap_m: float, up_scene: FloatArray | None) -> FloatArray:
    """The pose refitted with the inlier band narrowed to the range noise (noise_band), from the
    best cell of a +-2 cm apex grid about T_ts (4 mm steps).

    Why: at the fit's band (plate_inlier_m, 5 cm) a foam face 5-8 cm in front of a plate, blurred by
    2 cm of range noise, still pulls the plate 1-2 cm towards it (the cost's minimum, not only the
    search, sits off the apex: BENCHMARKS.md, session 26); at two sigmas of the noise it does not.
    The band changes the cost's landscape, so the grid first finds the narrowed cost's valley.
    """
    band = noise_band(rays, T_ts, a, cap_m)
    if band >= cap_m:
        return T_ts
    R, apex = invert_transform(T_ts)[:3, :3], invert_transform(T_ts)[:3, 3]
    g = np.arange(-5, 6) * 0.004
    t = apex + np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    cost = np.concatenate([_costs(np.broadcast_to(R, (len(c), 3, 3)), c, rays, a, cap_m, band) for c in np.array_split(t, 8)])
    return _descend(rays, invert_transform(make_transform(R, t[int(np.argmin(cost))])), a, cap_m, up_scene, front_m=band)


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


def gate_failure(fit: PlateFit, config: TargetDetectConfig) -> str | None:
    """Why a plate fit is not a reflector (which gate, which figure), or None when it passes.

    Why the scaling: a sparse target (32 beams, far) has few points, so its RMSE is a noisy estimate
    and its plates hold few points each. The RMSE limit allows the estimate's two-sigma spread (the
    mean square of n residuals varies by sqrt(2/n) of itself), and the per-plate count asks for a
    tenth of the target's plate points (its measured density) when that is under min_plate_points.
    """
    n_in = int(sum(fit.plate_inliers))
    rmse_limit = config.max_fit_rmse_m * float(np.sqrt(1.0 + 2.0 * np.sqrt(2.0 / max(n_in, 1))))
    if fit.plate_rmse_m > rmse_limit:
        return f"plate RMSE {fit.plate_rmse_m:.3f} m over max_fit_rmse_m {config.max_fit_rmse_m} ({rmse_limit:.3f} m for {n_in} points)"
    if fit.inlier_fraction < config.min_plate_inlier_fraction:
        return f"{fit.inlier_fraction:.0%} of {fit.num_points} points on the plates, under min_plate_inlier_fraction {config.min_plate_inlier_fraction}"  # noqa: E501
    min_plate = min(config.min_plate_points, max(3, round(0.1 * n_in)))
    seen = sum(c >= min_plate for c in fit.plate_inliers)
    if seen < 3:
        return f"plates seen {seen} of 3 (inliers per plate {list(fit.plate_inliers)}, min_plate_points {config.min_plate_points}, {min_plate} at this density)"  # noqa: E501
    sigma = apex_sigma_m(fit)
    if sigma > config.max_apex_sigma_m:
        return f"apex standard error {1000 * sigma:.1f} mm over max_apex_sigma_m {config.max_apex_sigma_m} (inliers per plate {list(fit.plate_inliers)}, plate RMSE {fit.plate_rmse_m:.3f} m)"  # noqa: E501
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
