"""The plate fit's cost and its Gauss-Newton descent (radcal.frontend.plate_fit searches the starts).

Residual of a point q (target frame): its signed distance to the nearest plate whose square
footprint (|u| + |v| <= a in the plate's plane) contains q's projection; a point over no plate is
an outlier. Gates are measured on the plates only (see PlateFit). A trihedral (Plates.one_octant)
is the same fit with each plate's footprint the first quadrant's triangle (u, v >= 0, u + v <= a):
its apex is the radar phase centre as well, and its plates repeat only under three turns.

Why batched: a target's fit descends ~80 starts on a few hundred points each, where numpy's
per-call overhead, not the flops, is the cost; so the descent runs every start in lockstep and the
costs of many poses are one call (_pose_costs, _costs), each equal to one pose at a time bit for
bit (tests/frontend/test_plate_fit_batched.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from radcal.reflector import ReflectorKind

FloatArray = NDArray[np.float64]

# Plate k lies in the plane coordinate _NORMAL_AXIS[k] = 0 (the order of radcal.reflector.PLATE_NORMALS).
_NORMAL_AXIS = np.array([2, 0, 1])
_IN_PLANE = np.array([[0, 1], [1, 2], [0, 2]])
_U, _V = _IN_PLANE[:, 0], _IN_PLANE[:, 1]  # plate k's in-plane coordinates are q[_U[k]], q[_V[k]]
BEHIND_CAP = 3.0  # x cap: the truncation of residuals behind a plate (as its sensor sees it)
BEHIND_NOISE = 0.6  # x cap: behind a plate by less than this is range noise, costed as in front
BEHIND_WEIGHT = 2.0  # beyond that, the cost grows this much faster: the metal cannot be seen through
SEEN_THROUGH_COST = 9.0  # x cap^2: a passing ray (it ended far beyond the target) that crosses a plate
MIN_INCIDENCE_COS = 0.1  # the polish's range-noise scaling: rays more grazing than this count as this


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


def plate_residuals(
    q: FloatArray, circumradius_m: float | Plates, margin_m: float, kind: ReflectorKind = "octahedral",
    s: FloatArray | None = None,
) -> tuple[FloatArray, NDArray[np.int64], NDArray[np.bool_]]:
    """(signed residual (N,), plate index (N,), valid (N,)) of target-frame points q (N, 3). s (N, 3),
    each point's sensor origin (target frame, NaN rows where unknown): a trihedral's plate then holds
    only the points its inner face can have been seen at (_ray_meets_plate)."""
    plates = as_plates(circumradius_m, kind)
    w = q[:, _NORMAL_AXIS]  # (N, 3): signed distance to each plate's plane
    on = plates.footprint(q[:, _U], q[:, _V], margin_m)  # (N, 3)
    if s is not None and plates.one_octant:
        on &= _ray_meets_plate(q, s, plates, margin_m)
    d = np.where(on, np.abs(w), np.inf)
    k = np.argmin(d, axis=1)
    i = np.arange(len(q))
    return w[i, k], k, np.isfinite(d[i, k])


def _ray_meets_plate(q: FloatArray, s: FloatArray, a: Plates, margin_m: float) -> NDArray[np.bool_]:
    """(N, 3) whether each point (target frame) can be a hit on each plate's inner face (a trihedral):
    its sensor s lies on the cup's side of the plate's plane, and the line of its ray meets that plane
    on the plate (footprint widened by margin_m; a ray grazing the plane, incidence cosine under
    MIN_INCIDENCE_COS, passes that part: its meeting point is ill-defined). True where s is unknown.

    Why: a lidar point on a plate is the plate's hit moved along its ray by range noise, so its ray
    meets the plate's plane on the plate whatever the noise, and the plates the fit knows are the
    cup's inner faces (the radar's side); behind them a build puts whatever holds it, which the fit
    does not know. Without this, a foam base under the bottom plate (dev `fresh_trihedral_backed`)
    was taken for it: seen from below and behind, its faces 4-8 cm under the plate and those seen
    under the plate's front edge lie within the inlier band, and the fit put the plate 37-40 mm
    low at a plate cost under the true pose's (BENCHMARKS.md, session 35). A bare trihedral's
    outer faces are lost to the fit; its points from in front are enough (dev `trihedral`, same session).
    """
    d = q - s
    with np.errstate(divide="ignore", invalid="ignore"):
        t, u, v = _plane_crossings(s, d)  # t: 0 at s, 1 at q
        meets = (t > 0) & a.footprint(u, v, margin_m)
        grazing = np.abs(d[:, _NORMAL_AXIS]) < MIN_INCIDENCE_COS * np.sqrt(np.add.reduce(d * d, axis=-1))[:, None]
    inner = s[:, _NORMAL_AXIS] > 0  # the sensor sees the plate's inner face
    known = np.isfinite(s).all(axis=1, keepdims=True)  # (N, 1)
    return np.asarray(inner & (meets | grazing) | ~known)


def _plane_crossings(s: FloatArray, d: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(t, u, v), each (..., 3): where the line s + t d (target frame, (..., 3) each) meets each plate's
    plane, t in units of d, and the in-plane coordinates there. Run under np.errstate(divide="ignore",
    invalid="ignore"): t is infinite or NaN where d runs along a plane."""
    t = -s[..., _NORMAL_AXIS] / d[..., _NORMAL_AXIS]
    return t, s[..., _U] + t * d[..., _U], s[..., _V] + t * d[..., _V]


def seen_through(q: FloatArray, s: FloatArray, circumradius_m: float | Plates, margin_m: float) -> NDArray[np.bool_]:
    """(...,) True where the point q lies more than margin_m beyond the first plate that the ray from
    its sensor origin s crosses (target frame, (..., 3) each): the lidar cannot see through metal.
    False where s is NaN (origin unknown)."""
    d = q - s
    rho = np.sqrt(np.add.reduce(d * d, axis=-1))  # np.linalg.norm's own sum, without its call overhead
    d = d / np.maximum(rho, 1e-12)[..., None]
    with np.errstate(divide="ignore", invalid="ignore"):
        t, u, v = _plane_crossings(s, d)  # t in metres along the ray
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
    s = None if rays.origins is None else _moved(rays.origins, Ts)
    total = _truncated_cost(_moved(rays.points, Ts), s, a, cap_m, front_m) * len(rays.points)
    if len(rays.passing_points):
        crossed = seen_through(_moved(rays.passing_points, Ts), _moved(rays.passing_origins, Ts), a, 0.0).sum(axis=-1)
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
    r, k, valid = plate_residuals(q, a, margin_m, s=s)
    r = np.abs(r)
    if s is None:
        return r, k, valid
    qm = q[:, _NORMAL_AXIS]  # (N, 3)
    with np.errstate(divide="ignore", invalid="ignore"):
        f, u, v = _plane_crossings(s, q - s)  # where the ray crosses each plate's plane, as a fraction of the way to q
        crossed = (f > 0) & (f < 1) & a.footprint(u, v, 0.0)
    first = np.argmin(np.where(crossed, f, np.inf), axis=1)
    blocked = crossed.any(axis=1)  # the first crossing is a crossing wherever there is one
    r = np.where(blocked, -np.abs(qm[np.arange(len(q)), first]), r)
    return r, np.where(blocked, first, k), valid | blocked


def incidence_cos(q: FloatArray, s: FloatArray | None, k: NDArray[np.int64]) -> FloatArray:
    """(N,) |cos| of the angle between each point's ray (from its sensor s to q, target frame) and
    its plate k's normal, at least MIN_INCIDENCE_COS; ones where s is None or a row of s is NaN.

    Why: lidar noise lies along the ray, so a plate point's residual (along the plate's normal) is
    its range error times this cosine: a point seen at a grazing angle places its plate far more
    closely than one seen head-on, and range noise sigma is sigma |cos| off the plate."""
    if s is None:
        return np.ones(len(q))
    d = q - s
    c = np.abs(d[np.arange(len(q)), _NORMAL_AXIS[k]]) / np.maximum(np.sqrt(np.add.reduce(d * d, axis=-1)), 1e-12)
    return np.where(np.isfinite(c), np.maximum(c, MIN_INCIDENCE_COS), 1.0)


def _point_costs(q: FloatArray, s: FloatArray | None, a: Plates, cap_m: float, front_m: float | None = None) -> FloatArray:
    """(N,) cost of target-frame points q (N, 3) seen from s (sided_residuals): in front of the
    plates min(r^2, cap^2) (foam and stands stand in front of the metal, so they weigh no more than
    cap^2), behind a plate min(r^2, (BEHIND_CAP cap)^2), over no plate cap^2. front_m (default
    cap_m): the polish's band, in range error along the ray (incidence_cos): each point's residual
    is divided by its cosine there, so the band is each point's own noise (behind the plates only
    noise lies, never foam)."""
    f = cap_m if front_m is None else front_m
    r, k, valid = sided_residuals(q, s, a, 0.5 * cap_m)
    if front_m is not None:
        r = r / incidence_cos(q, s, k)  # a range error: the band is each point's noise, head-on or grazing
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
    rs_flat, k_flat, valid_flat = sided_residuals(q_all.reshape(-1, 3), s_all, a, 0.5 * cap_m)
    rs_all, k_all, valid_all = rs_flat.reshape(len(Ts), -1), k_flat.reshape(len(Ts), -1), valid_flat.reshape(len(Ts), -1)
    out: list[tuple[FloatArray | None, FloatArray | None]] = []
    s_poses = [None] * len(Ts) if s_all is None else list(s_all.reshape(len(Ts), -1, 3))
    for T_ts, q, rs, k, valid, s_pose in zip(Ts, q_all, rs_all, k_all, valid_all, s_poses):
        up_target = None if up_scene is None else T_ts[:3, :3] @ up_scene
        keep = valid & (rs < f) & (rs > -BEHIND_CAP * cap_m)
        if keep.sum() < 10:
            out.append((None, up_target))
            continue
        q, rs, axis = q[keep], rs[keep], _NORMAL_AXIS[k[keep]]
        r, n = q[np.arange(len(q)), axis], np.eye(3)[axis]  # the signed coordinate along the plate's normal
        excess = np.maximum(-rs - BEHIND_NOISE * cap_m, 0.0)  # behind: the IRLS weight of r^2 + W (|r| - m)^2
        if front_m is None:
            tukey = np.maximum(1.0 - (rs / f) ** 2, 0.0) ** 2
            w = np.where(rs >= 0, tukey, 1.0 + BEHIND_WEIGHT * excess / np.maximum(-rs, 1e-9))
        else:  # the polish: Tukey on the range error r / cos (_point_costs), i.e. weight / cos^2 on r
            cos = incidence_cos(q, None if s_all is None else s_pose[keep], k[keep])
            tukey = np.maximum(1.0 - (rs / (cos * f)) ** 2, 0.0) ** 2 / cos**2
            w = np.where(rs >= 0, tukey, tukey + BEHIND_WEIGHT * excess / np.maximum(-rs, 1e-9))
        qxn = np.cross(q, n)
        J = np.c_[qxn @ up_target, n] if up_target is not None else np.c_[qxn, n]
        out.append((-np.linalg.solve(J.T @ (J * w[:, None]) + 1e-9 * np.eye(J.shape[1]), J.T @ (w * r)), up_target))
    return out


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


def _lowest_costs(
    R: FloatArray, t: FloatArray, rays: _Rays, a: Plates, cap_m: float, keep: int, front_m: float | None = None,
) -> tuple[NDArray[np.int64], FloatArray]:
    """(np.argsort(cost)[:keep], cost) of cost = _costs(R, t, ...), where cost holds the true cost of
    every cell that can be among the `keep` lowest and a lower bound elsewhere.

    Why: the passing rays' share is most of the cost's work and never negative, so it is computed
    only for the cells (cheapest points' share first) whose points' share is under the keep-th
    lowest cost found so far. Where the keep + 1 lowest are not all distinct (a tie, whose order
    np.argsort leaves to the other cells' values), every cell is costed, so the answer is always
    that of _costs (and np.argmin of the cost returned is that of _costs' too)."""
    cost = _point_part(R, t, rays, a, cap_m, front_m)
    if not len(rays.passing_points):
        return np.argsort(cost)[:keep], cost
    order, done, pos = np.argsort(cost, kind="stable"), np.zeros(len(cost), bool), 0
    while pos < len(order):
        i = order[pos : pos + 16]
        cost[i] = cost[i] + _passing_part(R[i], t[i], rays, cap_m, front_m, a)
        done[i], pos = True, pos + 16
        if done.sum() >= keep and pos < len(order) and cost[order[pos]] > np.sort(cost[done])[keep - 1]:
            break
    lowest = np.sort(cost)[: keep + 1]
    if not (np.isfinite(lowest).all() and (np.diff(lowest) > 0).all()):
        rest = order[pos:]
        cost[rest] = cost[rest] + _passing_part(R[rest], t[rest], rays, cap_m, front_m, a)
    return np.argsort(cost)[:keep], cost
