from __future__ import annotations

import numpy as np
import pytest

from radcal.config import TargetDetectConfig
from radcal.frontend.plate_fit import fit_plates, gate_failure
from radcal.frontend.rejection import Stage
from radcal.frontend.targets import find_targets
from radcal.geometry import transform_points
from radcal.reflector import (
    plate_mesh,
    reflector_mesh,
    sample_mesh_surface,
    symmetric_angle_deg,
    target_transform,
)

pytestmark = pytest.mark.usefixtures("one_open3d_thread")  # reproducible fits (conftest)

A = 0.2


def _points(T, rng, foam=(), noise=0.01, n=2500):
    v, t, _ = reflector_mesh(A, foam)
    p, _, _ = sample_mesh_surface(v, t, 0.004, seed=1)
    p = p[rng.choice(len(p), n)]
    return transform_points(T, p) + rng.normal(0, noise, p.shape)


def test_plate_fit_finds_the_apex_of_plates_alone(rng):
    for _ in range(3):
        T = target_transform(np.array([rng.uniform(-5, 5), rng.uniform(-5, 5), 1.0]), rng.uniform(-np.pi, np.pi))
        fit = fit_plates(_points(T, rng), np.array([0.0, 0.0, 1.0]), A, TargetDetectConfig(fit_model="plates"))
        assert np.linalg.norm(fit.T_scene_target[:3, 3] - T[:3, 3]) < 0.004
        assert symmetric_angle_deg(fit.T_scene_target[:3, :3], T[:3, :3]) < 1.0
        assert gate_failure(fit, TargetDetectConfig()) is None and fit.plate_rmse_m < 0.012


def test_a_box_on_a_mast_is_named_with_the_gate_it_failed(rng):
    ground = np.column_stack([rng.uniform(-6, 6, 20000), rng.uniform(-6, 6, 20000), rng.normal(0, 0.01, 20000)])
    _, t = plate_mesh(A)
    box_v, box_t, _ = reflector_mesh(A, [((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0))])
    box, _, which = sample_mesh_surface(box_v, box_t, 0.01)
    box = box[which >= len(t)] + [2.0, 1.0, 1.2] + rng.normal(0, 0.005, (int((which >= len(t)).sum()), 3))
    mast = np.column_stack([np.full(40, 2.0), np.full(40, 1.0), np.linspace(0, 1.0, 40)])
    cloud = np.concatenate([ground, box, mast])
    found = find_targets("yard", cloud, [cloud], A, expected=1, config=TargetDetectConfig(fit_model="plates"))
    assert found.targets == ()
    assert any("candidate at (2.00, 1.00" in w and "not fitted" in w and ("min_plate_inlier_fraction" in w or "max_fit_rmse_m" in w or "plates seen" in w) for w in found.warnings)  # noqa: E501
    assert found.warnings[-1] == "yard: found 0 of 1 targets (1 candidates passed the shape gates)"


def test_gates_allow_for_few_points_but_not_for_many():
    from radcal.frontend.plate_fit import PlateFit

    cfg = TargetDetectConfig()
    T = np.eye(4)
    sparse = PlateFit(T, 0.026, 0.5, (9, 20, 15), 88)  # a 32-beam target: the quick preset's (4.12, -1.40) one
    assert gate_failure(sparse, cfg.model_copy(update={"max_apex_sigma_m": 1.0})) is None  # the RMSE limit allows for few points
    # ...but its apex is known to 0.026 * sqrt(1/9 + 1/20 + 1/15) = 12.4 mm only: not within the centre aim.
    apex = gate_failure(sparse, cfg)
    # and (12.41 / 5)^2 = 6.16 times its 44 plate points would place it, 6.16 x (1 + 2 x 0.7071 / sqrt(44))^2 = 9.07 at the upper noise
    assert apex is not None and apex.message == (
        "apex standard error 12.4 mm over max_apex_sigma_m 0.005 (inliers per plate [9, 20, 15], plate RMSE 0.026 m); 6.2x its points "
        "from the same views would bring it under the limit, 9.1x at two standard errors of its noise (more static sweeps per stop)")
    assert (apex.gate, apex.stage, apex.limit) == ("max_apex_sigma_m", Stage.APEX, 0.005)
    assert apex.shortfall == pytest.approx(0.0124 / 0.005, rel=0.01)
    dense = PlateFit(T, 0.026, 0.5, (900, 2000, 1500), 8800)
    rmse = gate_failure(dense, cfg)
    assert rmse is not None and rmse.message == "plate RMSE 0.026 m over max_fit_rmse_m 0.025 (0.026 m for 4400 points)"
    assert (rmse.gate, rmse.stage, rmse.figure) == ("max_fit_rmse_m", Stage.RESIDUAL, 0.026)
    assert 0.025 < rmse.limit < 0.026  # max_fit_rmse_m raised by the sampling spread of 4400 points
    one_plate_bare = PlateFit(T, 0.015, 0.5, (2, 20, 15), 74)
    bare = gate_failure(one_plate_bare, cfg)
    assert bare is not None and bare.message == "plates seen 2 of 3 (inliers per plate [2, 20, 15], min_plate_points 10, 4 at this density)"
    assert (bare.gate, bare.stage, bare.figure, bare.limit, bare.shortfall) == ("min_plate_points", Stage.PLATES_SEEN, 2, 4, 2.0)
    few = gate_failure(PlateFit(T, 0.015, 0.2, (20, 20, 15), 275), cfg)
    assert few is not None and (few.gate, few.stage, few.shortfall) == ("min_plate_inlier_fraction", Stage.ON_PLATES, pytest.approx(1.5))


def test_sparse_clutter_that_the_plates_fit_is_refused_by_its_apex_error():
    """A small box (30 cm) on a mast seen from one side, 40 points (1.5 cm noise): three faces at
    right angles meeting at a corner, which the plate fit fits (plate RMSE 0.021 m, 8-12 inliers a
    plate: every other gate passes, and without the apex gate it is a target). Its apex is known to
    11 mm only (plate_fit.apex_sigma_m), and it is named with that gate (the clutter that `both`
    kept on the simulator's dev builds had 15-55 plate inliers, apex errors 8-17 mm)."""
    rng = np.random.default_rng(4)
    face, uv = rng.integers(0, 3, 40), rng.uniform(0, 0.3, (40, 2))
    box = np.zeros((40, 3))
    for k in range(3):
        box[np.ix_(face == k, [i for i in range(3) if i != k])] = uv[face == k]
    box = box + [2.0, 1.0, 1.0] + rng.normal(0, 0.015, (40, 3))
    ground = np.column_stack([rng.uniform(-6, 6, 20000), rng.uniform(-6, 6, 20000), rng.normal(0, 0.01, 20000)])
    mast = np.column_stack([np.full(40, 2.05), np.full(40, 1.05), np.linspace(0.0, 1.0, 40)])
    cloud = np.concatenate([ground, box, mast])
    cfg = TargetDetectConfig(fit_model="plates")
    found = find_targets("yard", cloud, [cloud], A, expected=1, config=cfg)
    assert found.targets == ()
    assert found.warnings[0].startswith("yard: candidate at (2.11, 1.10, 1.06) not fitted: apex standard error 10.0 mm over max_apex_sigma_m 0.005")  # noqa: E501
    without = find_targets("yard", cloud, [cloud], A, expected=1, config=cfg.model_copy(update={"max_apex_sigma_m": 1.0}))
    assert len(without.targets) == 1  # what the plate gates let through before


def test_a_trihedral_is_fitted_to_its_apex_by_both_fits(rng):
    """A trihedral (kind declared) mounted axis level: the mesh fit of its plates finds the apex
    within 5 mm, the plate fit with triangular footprints within 8 mm (at 1 cm noise: a point near
    a seam goes to the nearer plate, and a trihedral's plates lie on one side of each seam only, so
    that does not cancel as it does on the octahedral's; measured 1.7-5.5 mm), the orientation
    within 1 deg (mesh) and 3 deg (plates, measured up to 2.4) modulo its three turns."""
    from radcal.frontend.mesh_fit import fit_target_hung
    from radcal.reflector import ReflectorModel

    def angle(R_fit, R_true):
        return symmetric_angle_deg(R_fit, R_true, "trihedral")

    up = np.array([0.0, 0.0, 1.0])
    v, t, _ = reflector_mesh(A, (), "trihedral")
    surface, _, _ = sample_mesh_surface(v, t, 0.004, seed=1)
    for _ in range(2):
        T = target_transform(np.array([rng.uniform(-5, 5), rng.uniform(-5, 5), 1.0]), rng.uniform(-np.pi, np.pi), "trihedral")
        pts = transform_points(T, surface[rng.choice(len(surface), 1500)]) + rng.normal(0, 0.01, (1500, 3))
        fit = fit_plates(pts, up, A, TargetDetectConfig(fit_model="plates"), kind="trihedral")
        assert np.linalg.norm(fit.T_scene_target[:3, 3] - T[:3, 3]) < 0.008
        assert angle(fit.T_scene_target[:3, :3], T[:3, :3]) < 3.0
        assert gate_failure(fit, TargetDetectConfig()) is None
        T_mesh, rmse = fit_target_hung(pts, up, A, TargetDetectConfig(), ReflectorModel("trihedral", A, ()))
        assert np.linalg.norm(T_mesh[:3, 3] - T[:3, 3]) < 0.005 and angle(T_mesh[:3, :3], T[:3, :3]) < 1.0 and rmse < 0.015


def _seen_from(rng, foam, range_noise_m, n=600, step_rad=0.002, stops=1):
    """A reflector (and its foam) as a lidar 6 m off sees it: the nearest surface along each ray (a
    step_rad grid; the plates inside the foam hidden), with range noise along the ray, and the rays'
    origin: (T_scene_target, points, origins). stops > 1: as many lidar positions (the first at a
    random bearing, the others within 90 deg of it), n points each."""
    T = target_transform(np.array([0.0, 0.0, 1.0]), rng.uniform(-np.pi, np.pi))
    v, t, _ = reflector_mesh(A, foam)
    p, _, _ = sample_mesh_surface(v, t, 0.004, seed=1)
    for lo, hi in foam:
        p = p[~np.all((p > np.array(lo) * A + 1e-6) & (p < np.array(hi) * A - 1e-6), axis=1)]
    p = transform_points(T, p)
    az0 = rng.uniform(0, 2 * np.pi)
    points, origins = [], []
    for stop in range(stops):
        az = az0 if stop == 0 else az0 + rng.uniform(-0.5 * np.pi, 0.5 * np.pi)
        s = np.array([6.0 * np.cos(az), 6.0 * np.sin(az), 1.3])
        rho = np.linalg.norm(p - s, axis=1)
        u = (p - s) / rho[:, None]
        ray = np.round(np.arctan2(u[:, 1], u[:, 0]) / step_rad).astype(int) * 100000 + np.round(np.arcsin(u[:, 2]) / step_rad).astype(int)
        order = np.lexsort((rho, ray))
        first = order[np.r_[True, ray[order][1:] != ray[order][:-1]]]
        first = rng.choice(first, min(n, len(first)), replace=False)
        points.append(s + u[first] * (rho[first] + rng.normal(0, range_noise_m, len(first)))[:, None])
        origins.append(np.broadcast_to(s, points[-1].shape))
    return T, np.concatenate(points), np.concatenate(origins).copy()


def test_the_noise_band_is_read_behind_the_plates_and_not_widened_by_foam_in_front():
    """plate_fit.noise_band at the true pose: two sigmas of the range errors (residual over the
    cosine of incidence) behind the plates, which only range noise puts there. It follows the
    lidar's range noise (x2 for twice the noise, to 15 %) and the foam face 6 cm in front of a plate
    (issue16's first block) does not widen it: the band is 1.8-2.6 range sigmas (measured 2.2-2.3)
    with the foam and without."""
    from radcal.frontend.plate_fit import Plates, _Rays, noise_band
    from radcal.geometry import invert_transform

    foam = (((0.0, -0.4, -0.3), (0.8, 0.4, 0.3)),)
    bands = {}
    for blocks in (foam, ()):
        for sigma in (0.01, 0.02):
            T, pts, origins = _seen_from(np.random.default_rng(1), blocks, sigma)
            rays = _Rays(pts, origins, np.zeros((0, 3)), np.zeros((0, 3)))
            bands[len(blocks), sigma] = noise_band(rays, invert_transform(T), Plates(A), 0.05)
    for (_, sigma), band in bands.items():
        assert 1.8 * sigma < band < 2.6 * sigma
    assert abs(bands[1, 0.02] / bands[1, 0.01] - 2.0) < 0.3
    assert abs(bands[1, 0.02] / bands[0, 0.02] - 1.0) < 0.15
    # without the rays' origins nothing tells behind from in front: the fit's own band stays
    assert noise_band(_Rays(pts, None, np.zeros((0, 3)), np.zeros((0, 3))), invert_transform(T), Plates(A), 0.05) == 0.05


def test_bare_plates_seen_from_their_sensor_keep_their_apex_through_the_noise_band_polish():
    """Bare plates as one lidar sees them (1 cm range noise, ~500 points, with the rays' origins, so
    the polish at the noise band runs; it must not cost a clean target its apex: the band is
    symmetric about the plates, measured 1.2-1.4 mm here, 0.9-1.0 mm without the polish): the apex
    within 3 mm, the orientation within 1.5 deg."""
    T, pts, origins = _seen_from(np.random.default_rng(0), (), 0.01)
    fit = fit_plates(pts, np.array([0.0, 0.0, 1.0]), A, TargetDetectConfig(fit_model="plates"), origins_scene=origins)
    assert np.linalg.norm(fit.T_scene_target[:3, 3] - T[:3, 3]) < 0.003
    assert symmetric_angle_deg(fit.T_scene_target[:3, :3], T[:3, :3]) < 1.5


def test_the_noise_band_polish_keeps_the_apex_next_to_foam_faces_touching_the_plates():
    """A foam block through two plates and on the third (issue16's first block, not declared), seen
    from six lidar stops with 2 cm range noise: the foam faces at right angles to the plates touch
    them, and their points near the contact line lie inside a band of two noise sigmas, always on the
    sensor's side. Polished from the true pose, the apex stays within 2 mm (median of six draws;
    measured 1.1 mm) because each point's band is its range noise along its ray (a foam point seen
    along a plate must be h / cos off in range to be on it); the band in plate-normal metres moved it
    2.0-3.9 mm (median 3.5), always off."""
    from radcal.frontend.plate_fit import Plates, _Rays, noise_band_polish
    from radcal.geometry import invert_transform

    foam = (((0.0, -0.4, -0.3), (0.8, 0.4, 0.3)),)
    errors = []
    for seed in range(6):
        T, pts, origins = _seen_from(np.random.default_rng(seed), foam, 0.02, n=400, stops=6)
        rays = _Rays(pts, origins, np.zeros((0, 3)), np.zeros((0, 3)))
        T_fit = invert_transform(noise_band_polish(rays, invert_transform(T), Plates(A), 0.05, np.array([0.0, 0.0, 1.0])))
        errors.append(np.linalg.norm(T_fit[:3, 3] - T[:3, 3]))
    assert np.median(errors) < 0.002
