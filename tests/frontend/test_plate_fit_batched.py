"""The plate fit's batched paths (lockstep descent, batched costs, pruned start grid) against naive
one-pose-at-a-time references written as the fit was before batching: equal bit for bit."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from radcal.frontend.plate_descent import (
    BEHIND_CAP,
    BEHIND_NOISE,
    BEHIND_WEIGHT,
    SEEN_THROUGH_COST,
    Plates,
    _costs,
    _descend_all,
    _lowest_costs,
    _pose_costs,
    _Rays,
    _truncated_cost,
    incidence_cos,
    seen_through,
    sided_residuals,
)
from radcal.geometry import invert_transform, make_transform, transform_points
from radcal.reflector import plate_mesh, sample_mesh_surface, target_transform

A, CAP = Plates(0.2), 0.05


def _naive_cost(T_ts, rays, a, cap_m, front_m=None):
    R, t = T_ts[:3, :3], T_ts[:3, 3]
    s = None if rays.origins is None else rays.origins @ R.T + t
    total = float(_truncated_cost(rays.points @ R.T + t, s, a, cap_m, front_m)) * len(rays.points)
    if len(rays.passing_points):
        crossed = seen_through(rays.passing_points @ R.T + t, rays.passing_origins @ R.T + t, a, 0.0)
        total += SEEN_THROUGH_COST * (cap_m if front_m is None else front_m) ** 2 * float(crossed.sum())
    return total / max(len(rays.points), 1)


def _naive_descend(rays, T_ts, a, cap_m, up_scene, iterations=40, front_m=None):
    f = cap_m if front_m is None else front_m
    cost = _naive_cost(T_ts, rays, a, cap_m, front_m)
    for _ in range(iterations):
        up_target = None if up_scene is None else T_ts[:3, :3] @ up_scene
        q = rays.points @ T_ts[:3, :3].T + T_ts[:3, 3]
        s = None if rays.origins is None else rays.origins @ T_ts[:3, :3].T + T_ts[:3, 3]
        rs, k, valid = sided_residuals(q, s, a, 0.5 * cap_m)
        keep = valid & (rs < f) & (rs > -BEHIND_CAP * cap_m)
        if keep.sum() < 10:
            break
        q, rs, axis = q[keep], rs[keep], np.array([2, 0, 1])[k[keep]]
        r, n = q[np.arange(len(q)), axis], np.eye(3)[axis]
        excess = np.maximum(-rs - BEHIND_NOISE * cap_m, 0.0)
        if front_m is None:
            tukey = np.maximum(1.0 - (rs / f) ** 2, 0.0) ** 2
            w = np.where(rs >= 0, tukey, 1.0 + BEHIND_WEIGHT * excess / np.maximum(-rs, 1e-9))
        else:  # the polish: Tukey on the range error along the ray (residual / cos of incidence)
            cos = incidence_cos(q, None if s is None else s[keep], k[keep])
            tukey = np.maximum(1.0 - (rs / (cos * f)) ** 2, 0.0) ** 2 / cos**2
            w = np.where(rs >= 0, tukey, tukey + BEHIND_WEIGHT * excess / np.maximum(-rs, 1e-9))
        qxn = np.cross(q, n)
        J = np.c_[qxn @ up_target, n] if up_target is not None else np.c_[qxn, n]
        x = -np.linalg.solve(J.T @ (J * w[:, None]) + 1e-9 * np.eye(J.shape[1]), J.T @ (w * r))
        for scale in 0.5 ** np.arange(7):
            omega = scale * (x[0] * up_target if up_target is not None else x[:3])
            T_new = make_transform(Rotation.from_rotvec(omega).as_matrix(), scale * x[-3:]) @ T_ts
            c_new = _naive_cost(T_new, rays, a, cap_m, front_m)
            if c_new < cost:
                break
        else:
            break
        T_ts, cost = T_new, c_new
        if np.linalg.norm(scale * x[-3:]) < 1e-5 and np.linalg.norm(omega) < 1e-5:
            break
    return T_ts


def _problem(seed: int) -> tuple[_Rays, np.ndarray]:
    """A target's plate points seen from a sensor 5 m away (1 cm noise, some clutter), and rays
    passing it to far beyond; T_scene_target true."""
    rng = np.random.default_rng(seed)
    T = target_transform(np.array([5.0, 0.5, 1.0]), rng.uniform(-np.pi, np.pi))
    v, t = plate_mesh(A.a)
    p, _, _ = sample_mesh_surface(v, t, 0.01, seed=seed)
    sensor = transform_points(invert_transform(T), np.zeros((1, 3)))
    p = p[~seen_through(p, np.broadcast_to(sensor, p.shape), A, 0.001)]  # the plates' faces the sensor sees
    pts = transform_points(T, p[rng.choice(len(p), 300)]) + rng.normal(0, 0.01, (300, 3))
    pts = np.r_[pts, T[:3, 3] + rng.uniform(-0.3, 0.3, (40, 3))]  # clutter about the target
    origins = np.zeros_like(pts)
    origins[::7] = np.nan  # some origins unknown
    off = rng.normal(size=(200, 3))
    off *= rng.uniform(0.15, 0.5, (200, 1)) / np.linalg.norm(off, axis=1, keepdims=True)
    far = 3.0 * (T[:3, 3] + off)  # rays that pass near the target and end far beyond
    far = far[~seen_through(transform_points(invert_transform(T), far), np.broadcast_to(sensor, far.shape), A, 0.0)]
    return _Rays(pts, origins, far, np.zeros_like(far)), T


def _starts(T: np.ndarray, rng: np.random.Generator, n: int) -> list[np.ndarray]:
    out = []
    for _ in range(n):
        d = make_transform(Rotation.from_rotvec(rng.normal(0, 0.05, 3)).as_matrix(), rng.normal(0, 0.03, 3))
        out.append(invert_transform(T @ d))  # T_target_scene, a few degrees and cm about the apex
    return out


def test_lockstep_descent_equals_one_start_at_a_time(rng):
    up = np.array([0.0, 0.0, 1.0])
    for seed in (0, 1):
        rays, T = _problem(seed)
        starts = _starts(T, rng, 12)
        for up_scene, front_m in ((up, None), (None, None), (up, 0.02)):
            batched = _descend_all(rays, starts, A, CAP, up_scene, front_m=front_m)
            naive = [_naive_descend(rays, T0, A, CAP, up_scene, front_m=front_m) for T0 in starts]
            assert all(np.array_equal(b, n) for b, n in zip(batched, naive))
            moved = sum(not np.array_equal(b, T0) for b, T0 in zip(batched, starts))
            assert moved >= 10  # the starts did descend (a test of equal no-ops would prove nothing)


def test_batched_costs_equal_one_pose_at_a_time(rng):
    rays, T = _problem(2)
    poses = _starts(T, rng, 20)
    for front_m in (None, 0.02):
        batched = _pose_costs(poses, rays, A, CAP, front_m)
        assert np.array_equal(batched, [_naive_cost(P, rays, A, CAP, front_m) for P in poses])
    no_origins = _Rays(rays.points, None, rays.passing_points[:0], rays.passing_origins[:0])
    assert np.array_equal(_pose_costs(poses, no_origins, A, CAP), [_naive_cost(P, no_origins, A, CAP) for P in poses])


def test_pruned_grid_picks_what_the_full_grid_does():
    rays, T = _problem(3)
    R = T[:3, :3]  # R_scene_target
    g = np.arange(-3, 4) * 0.05
    t = T[:3, 3] + np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    Rs = np.broadcast_to(R, (len(t), 3, 3))
    full = _costs(Rs, t, rays, A, 2 * CAP)
    for keep in (1, 3, 5):
        lowest, cost = _lowest_costs(Rs, t, rays, A, 2 * CAP, keep)
        assert np.array_equal(lowest, np.argsort(full)[:keep]) and np.array_equal(cost[lowest], full[lowest])
    band = np.concatenate([_costs(Rs[:1].repeat(len(c), 0), c, rays, A, CAP, 0.02) for c in np.array_split(t, 8)])
    _, cost = _lowest_costs(Rs, t, rays, A, CAP, 1, 0.02)  # noise_band_polish's narrowed band, its grid's best cell
    assert int(np.argmin(cost)) == int(np.argmin(band)) and cost.min() == band.min()
    # Far from any point every cell costs the same (no point on a plate): a tie, resolved as np.argsort does.
    t_far = t + 50.0
    full = _costs(Rs, t_far, rays, A, 2 * CAP)
    lowest, cost = _lowest_costs(Rs, t_far, rays, A, 2 * CAP, 3)
    assert len(np.unique(full)) < len(full) and np.array_equal(lowest, np.argsort(full)[:3])
