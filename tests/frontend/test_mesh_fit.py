from __future__ import annotations

import re

import numpy as np
import pytest

from radcal.config import TargetDetectConfig
from radcal.frontend.fit_choice import fit_candidate
from radcal.frontend.rejection import GateFailure, Stage
from radcal.reflector import ReflectorModel, reflector_mesh, target_transform

pytestmark = pytest.mark.usefixtures("one_open3d_thread")  # reproducible fits (conftest)

A = 0.2
UP_PLANE = np.array([0.0, 0.0, 1.0, 0.0])  # the ground z = 0, normal up


def _cast_sighting(seed: int, range_noise_m: float, step_rad: float = 0.003, range_m: float = 6.0):
    """The declared default target (plates and the default foam) as a lidar `range_m` off sees it: rays
    on a grid `step_rad` apart in azimuth and elevation, each ending at the first surface it meets
    (Open3D ray casting) plus Gaussian range noise along the ray. (T_scene_target, points, origins)."""
    import open3d as o3d

    rng = np.random.default_rng(seed)
    T = target_transform(np.array([0.0, 0.0, 1.2]), rng.uniform(-np.pi, np.pi))
    v, t, _ = reflector_mesh(A)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor((v @ T[:3, :3].T + T[:3, 3]).astype(np.float32)), o3d.core.Tensor(t.astype(np.uint32)))
    az = rng.uniform(0, 2 * np.pi)
    s = np.array([range_m * np.cos(az), range_m * np.sin(az), 1.0])
    look = T[:3, 3] - s
    a0, e0 = np.arctan2(look[1], look[0]), np.arcsin(look[2] / np.linalg.norm(look))
    g = np.arange(-0.36, 0.36, step_rad * range_m) / range_m  # +-0.36 m about the target, step_rad apart
    A_, E_ = np.meshgrid(a0 + g, e0 + g)
    d = np.stack([np.cos(E_) * np.cos(A_), np.cos(E_) * np.sin(A_), np.sin(E_)], axis=-1).reshape(-1, 3)
    t_hit = scene.cast_rays(o3d.core.Tensor(np.c_[np.broadcast_to(s, d.shape), d].astype(np.float32)))["t_hit"].numpy()
    hit = np.isfinite(t_hit)
    pts = s + d[hit] * (t_hit[hit] + rng.normal(0.0, range_noise_m, hit.sum()))[:, None]
    return T, pts, np.broadcast_to(s, pts.shape).copy()


def _fit(pts, origins, config):
    empty = (np.zeros((0, 3)), np.zeros((0, 3)))
    return fit_candidate(pts, origins, empty, UP_PLANE, A, config, seed=0, model=ReflectorModel(circumradius_m=A))


def test_the_declared_target_under_4cm_of_range_noise_keeps_its_apex_or_is_refused_with_its_apex_error():
    """Issue 16's worst lidar noise (4 cm) on the declared default target (foam as declared), ~300
    rays a sighting, 6 sightings: the nearest-surface fit put every centre 19-29 mm off, 18-24 mm
    nearer the sensor (points pushed into a foam block lie nearer its other faces than the face their
    ray hit). Now each is within 8 mm (measured 1.5-6.6 mm) or refused by its apex standard error
    (one here sees only two of the plates' planes: its apex is not placed at all); at least 4 are
    fitted, their mean error towards the sensor under 3 mm (2.2 mm; 0.7 +- 1.0 mm over 12 sightings)."""
    config = TargetDetectConfig(fit_model="mesh")
    errors, towards_sensor = [], []
    for seed in range(6):
        T, pts, origins = _cast_sighting(seed, 0.04)
        fit = _fit(pts, origins, config)
        if isinstance(fit, GateFailure):
            assert fit.message.startswith("declared model's apex standard error ") and "over max_apex_sigma_m 0.005" in fit.message
            continue
        e = fit[0][:3, 3] - T[:3, 3]
        los = (T[:3, 3] - origins[0]) / np.linalg.norm(T[:3, 3] - origins[0])
        errors.append(np.linalg.norm(e))
        towards_sensor.append(-e @ los)
    assert len(errors) >= 4 and max(errors) < 0.008, errors
    assert abs(np.mean(towards_sensor)) < 0.003, towards_sensor


def test_the_kept_pose_carries_its_own_fits_stated_centre_error_and_names_that_fit():
    """fit_candidate's KeptFit: the ray refit's apex standard error for the declared model's pose (that of
    ray_polish on the same pose), the plate fit's for a plate pose, none without the sensor origins."""
    from radcal.frontend.mesh_fit import ray_polish
    from radcal.frontend.plate_fit import apex_sigma_m, fit_plates

    T, pts, origins = _cast_sighting(0, 0.02)
    mesh = _fit(pts, origins, TargetDetectConfig(fit_model="mesh"))
    assert not isinstance(mesh, GateFailure) and (mesh.fit, mesh.declared_model) == ("ray", True)
    assert 0.0005 < mesh.apex_sigma_m < 0.005 and np.linalg.norm(mesh.T_scene_target[:3, 3] - T[:3, 3]) < 0.01
    again = ray_polish(mesh.T_scene_target, pts, origins, UP_PLANE[:3], A, ReflectorModel(circumradius_m=A))
    assert again is not None and abs(again.apex_sigma_m - mesh.apex_sigma_m) < 0.2 * mesh.apex_sigma_m
    no_origins = _fit(pts, np.full_like(origins, np.nan), TargetDetectConfig(fit_model="mesh"))
    assert not isinstance(no_origins, GateFailure) and no_origins.fit == "mesh" and np.isnan(no_origins.apex_sigma_m)
    config = TargetDetectConfig(fit_model="plates", max_apex_sigma_m=0.05)  # the foam in the plates' band: 5.5 mm, over the gate
    plates = _fit(pts, origins, config)
    assert not isinstance(plates, GateFailure) and (plates.fit, plates.declared_model) == ("plates", False)
    own = fit_plates(pts, UP_PLANE[:3], A, config, origins_scene=origins, passing=(np.zeros((0, 3)), np.zeros((0, 3))))
    assert plates.apex_sigma_m == apex_sigma_m(own) and 0 < plates.apex_sigma_m <= config.max_apex_sigma_m


def test_a_sighting_too_sparse_for_the_centre_aim_under_4cm_noise_is_refused_with_its_apex_error():
    """The same target 2.5x as far (53 rays): its apex cannot be placed to the 1 cm aim under 4 cm of
    range noise (standard error 7.4 mm), and the declared model's pose is refused by max_apex_sigma_m
    with the figure, not returned (before: returned, 37 mm off; under fit_model `both` the plate pose
    was refused by its own apex gate, and is still)."""
    T, pts, origins = _cast_sighting(1, 0.04, range_m=15.0)
    fit = _fit(pts, origins, TargetDetectConfig(fit_model="mesh"))
    assert isinstance(fit, GateFailure), np.linalg.norm(fit[0][:3, 3] - T[:3, 3])
    assert fit.message.startswith("declared model's apex standard error ") and "over max_apex_sigma_m 0.005" in fit.message
    assert (fit.gate, fit.stage) == ("max_apex_sigma_m", Stage.APEX)


def test_a_refusal_by_the_apex_gate_says_how_many_times_the_points_would_pass_and_that_many_do():
    """The sparse sighting above (15 m, 4 cm noise, 53 rays), 6 noise draws: each is refused with its apex
    error and the factor of points from the same views that would bring it under max_apex_sigma_m,
    (figure / limit)^2 at the noise measured (2.2-5.1x here) and at that noise two standard errors up
    (on 53 rays it is known to 16 %). Seen that upper many times over (static sweeps of the same stop, the
    noise drawn anew each), every one passes the gate with its stated error under the limit (measured
    3.3-4.5 mm), and 5 of the 6 centres are within 1 cm (1.3-8.7 mm; one 13.9 mm off at a stated 4.0 mm:
    one sparse view, the known limit of docs/target.md)."""
    T, clean, origins = _cast_sighting(1, 0.0, range_m=15.0)
    along = (clean - origins) / np.linalg.norm(clean - origins, axis=1)[:, None]
    config = TargetDetectConfig(fit_model="mesh")
    errors = []
    for draw in range(6):
        rng = np.random.default_rng(draw)

        def sweeps(n: int, rng: np.random.Generator = rng) -> tuple[np.ndarray, np.ndarray]:  # n static sweeps: the same rays, new 4 cm noise
            return np.concatenate([clean + along * rng.normal(0.0, 0.04, (len(clean), 1)) for _ in range(n)]), np.concatenate([origins] * n)

        refused = _fit(*sweeps(1), config)
        assert isinstance(refused, GateFailure) and refused.gate == "max_apex_sigma_m"
        factor = (refused.figure / refused.limit) ** 2
        m = re.search(r"; (\d+\.\d)x its points from the same views would bring it under the limit, (\d+\.\d)x at two standard errors "
                      r"of its noise \(more static sweeps per stop\)$", refused.message)  # fmt: skip
        assert m is not None, refused.message
        assert float(m[1]) == round(factor, 1) and 1.0 < factor < float(m[2]) < 2.0 * factor
        kept = _fit(*sweeps(int(np.ceil(float(m[2])))), config)
        assert not isinstance(kept, GateFailure), kept.message
        assert kept.apex_sigma_m < config.max_apex_sigma_m
        errors.append(float(np.linalg.norm(kept.T_scene_target[:3, 3] - T[:3, 3])))
    assert sum(e < 0.01 for e in errors) >= 5, errors


def test_only_the_apex_gate_is_given_a_factor_of_points():
    """The factor's arithmetic, and other gates or an apex not placed at all (figure over 1 m: the rays
    meet too few faces) returned as they are: more of the same views would not pass them."""
    from radcal.frontend.rejection import MAD_REL_SE, with_points_needed

    rmse = GateFailure("max_mesh_rmse_m", 0.03, 0.025, Stage.RESIDUAL, "reflector-and-foam RMSE 0.030 m over max_mesh_rmse_m 0.025")
    unplaced = GateFailure("max_apex_sigma_m", 3.0, 0.005, Stage.APEX, "declared model's apex standard error over 1 m")
    assert with_points_needed(rmse, 50, MAD_REL_SE) is rmse and with_points_needed(unplaced, 50, MAD_REL_SE) is unplaced
    near = with_points_needed(GateFailure("max_apex_sigma_m", 0.0055, 0.005, Stage.APEX, "x"), 100, MAD_REL_SE)  # 1.21, 1.21 x 1.2332^2
    assert near.message == "x; 1.2x its points from the same views would bring it under the limit, 1.8x at two standard errors of its noise (more static sweeps per stop)"  # noqa: E501
    assert (near.gate, near.figure, near.limit, near.stage) == ("max_apex_sigma_m", 0.0055, 0.005, Stage.APEX)


def test_the_rays_are_explained_unless_their_noise_is_over_the_noise_behind_the_metal_beyond_its_spread():
    """RayFit.explains_rays compares the rays' range noise with the noise behind the metal, measured on
    10-40 points. 3 cm of noise on both, 16 points behind, 2000 seeded draws: the old rule (1.5x the
    estimate) set 9 % of such sightings aside by chance (dev `three_small`: 3 of 29, whose ray fits were
    2.4-3.4 mm off and the poses kept 2.4-11.1 mm); now at most 3 %. Rays with 100 mm of noise (foam not
    as declared) are still set aside on at least 98 % of draws, with 40 points behind on all."""
    from radcal.frontend.mesh_fit import RayFit

    rng = np.random.default_rng(0)

    def behind(n: int, sigma_m: float = 0.03) -> float:
        return float(np.median(np.abs(rng.normal(0.0, sigma_m, n))) / 0.674)

    def explained(range_sigma_m: float, n: int) -> bool:
        return RayFit(np.eye(4), range_sigma_m, 0.003, 200, behind(n), n).explains_rays()

    same = [explained(0.03, 16) for _ in range(2000)]
    old_rule = [0.03 > 1.5 * behind(16) for _ in range(2000)]
    assert np.mean(old_rule) > 0.07 and 1.0 - np.mean(same) < 0.03, (np.mean(old_rule), np.mean(same))
    assert np.mean([explained(0.10, 16) for _ in range(2000)]) < 0.02
    assert not any(explained(0.10, 40) for _ in range(500))
    assert RayFit(np.eye(4), 0.10, 0.003, 200).explains_rays()  # nothing measured behind the metal: no evidence
