"""The rules of fit_model `both`'s choice between the declared model's pose and the plate pose
(radcal.frontend.fit_choice), on fixed figures of dev-build candidates."""

from __future__ import annotations

import numpy as np

from radcal.config import TargetDetectConfig

A = 0.2


def test_fit_model_both_gives_a_plate_pose_refused_by_its_apex_back_to_the_declared_model_only_beyond_chance():
    """`both` keeps the mesh pose where the plate pose fails its apex gate alone, the mesh fit passes
    its gate, and the declared model fits all points more closely than the plates fit their inliers
    by an F-test at DECLARED_MODEL_LEVEL. The figures are three candidates of the simulator's dev
    builds (BENCHMARKS.md, session 26): a default_r015 target (mesh pose 7.9 mm off, the plate pose
    5.4 cm), a three_small target whose mesh pose was 3 cm off, and issue16 clutter 21 m from any
    target; then the first with another plate gate failing, and with the mesh RMSE over its gate."""
    from radcal.frontend.fit_choice import _declared_model_explains_better
    from radcal.frontend.plate_fit import PlateFit, gate_failure

    config = TargetDetectConfig(fit_model="both")
    r015 = PlateFit(np.eye(4), 0.02339, 0.633, (42, 55, 48), 229)
    assert gate_failure(r015, config).message.startswith("apex standard error 5.9 mm")
    assert _declared_model_explains_better(0.01128, 229, r015, config)  # p 4e-23
    assert not _declared_model_explains_better(0.01974, 139, PlateFit(np.eye(4), 0.02498, 0.597, (24, 28, 31), 139), config)  # p 0.007
    assert not _declared_model_explains_better(0.01617, 36, PlateFit(np.eye(4), 0.01736, 0.722, (10, 8, 8), 36), config)
    few_on_plates = PlateFit(np.eye(4), 0.02339, 0.25, (42, 55, 48), 229)
    assert gate_failure(few_on_plates, config).message.startswith("25% of 229 points on the plates")
    assert not _declared_model_explains_better(0.01128, 229, few_on_plates, config)
    assert not _declared_model_explains_better(0.026, 229, r015, config)


def test_fit_model_both_keeps_no_plate_pose_beyond_the_ray_fits_stated_apex_error():
    """A plate pose kept by its plate cost gives way to the declared model's ray fit where the two apexes
    lie more than RAY_APEX_SIGMAS of the ray fit's apex standard error apart (that error is the honest one).
    The figures are two dev `trihedral` candidates (BENCHMARKS.md, session 30): apexes 11.4 mm apart at a
    ray-fit error of 4.6 mm (the plate pose was 13.2 mm off, the ray pose 4.5 mm), and 4.9 mm apart at
    4.7 mm (kept); no ray fit, or one that cannot place its apex, sets no plate pose aside. Only where the
    declared model is the plates alone (a trihedral declared without foam), not the default octahedral's
    declared foam (dev `issue16` with the rule for every model: worst centre 97.6 mm)."""
    from radcal.config import TargetSpec
    from radcal.frontend.fit_choice import _apart_from_the_rays, _plates_alone
    from radcal.frontend.mesh_fit import RayFit
    from radcal.frontend.plate_fit import PlateFit
    from radcal.frontend.target_model import reflector_model

    assert _plates_alone(reflector_model(TargetSpec(kind="trihedral", circumradius_m=A)))
    assert not _plates_alone(reflector_model(TargetSpec(kind="octahedral", circumradius_m=A)))

    config = TargetDetectConfig(fit_model="both")

    def at(x_m: float) -> np.ndarray:
        T = np.eye(4)
        T[:3, 3] = [x_m, 0.0, 1.2]
        return T

    plates = PlateFit(at(0.0), 0.012, 0.8, (30, 28, 25), 88)
    assert _apart_from_the_rays(plates, RayFit(at(0.0114), 0.014, 0.0046, 83), config)
    assert not _apart_from_the_rays(plates, RayFit(at(0.0049), 0.014, 0.0047, 79), config)
    assert not _apart_from_the_rays(plates, RayFit(at(0.0300), 0.014, 0.0056, 59), config)  # over max_apex_sigma_m
    assert not _apart_from_the_rays(plates, None, config)


def test_fit_model_both_sets_the_declared_pose_aside_where_the_declared_model_is_not_the_target_as_built(monkeypatch):
    """The declared model's pose, kept by its plate cost (within MESH_PLATE_COST_RATIO of the plate fit's),
    gives way to the plate pose where the rays refute the declared model or its RMSE fails max_mesh_rmse_m,
    and the plate pose passes its gates. The figures are dev `fresh_cup_post` seed 3 scene_02's target at
    the issue's size (BENCHMARKS.md, session 34): declared pose 22.7 mm off, RMSE 0.0230 m, plate cost
    ratio 1.31, rays 90 mm of range noise against 30 mm behind the metal (450 points), plate pose 1.9 mm
    off, 2181 inliers. With the rays explained, or the plate pose failing a gate, the declared pose stays
    (the RMSE case: refused by its gate, as before)."""
    import radcal.frontend.fit_choice as fc
    from radcal.frontend.mesh_fit import RayFit
    from radcal.frontend.plate_fit import PlateFit

    def at(x_m: float) -> np.ndarray:
        T = np.eye(4)
        T[:3, 3] = [x_m, 0.0, 1.2]
        return T

    declared, truth = at(0.0227), at(0.0)
    config = TargetDetectConfig(fit_model="both")
    plane = np.array([0.0, 0.0, 1.0, 0.0])
    pts, origins = np.zeros((2989, 3)), np.zeros((2989, 3))
    passing = (np.zeros((0, 3)), np.zeros((0, 3)))

    def choose(mesh_rmse_m: float, range_sigma_m: float, plate_rmse_m: float) -> fc.KeptFit | fc.GateFailure:
        plates = PlateFit(at(0.0019), plate_rmse_m, 0.73, (928, 808, 445), 2989)
        ray = RayFit(at(0.0038), range_sigma_m, 0.0028, 1500, behind_sigma_m=0.030, num_behind=450)
        monkeypatch.setattr(fc, "fit_target_hung", lambda *a, **k: (declared, mesh_rmse_m))
        monkeypatch.setattr(fc, "ray_polish", lambda *a, **k: ray)
        monkeypatch.setattr(fc, "mesh_rmse", lambda *a, **k: mesh_rmse_m)
        monkeypatch.setattr(fc, "fit_plates", lambda *a, **k: plates)
        monkeypatch.setattr(fc, "plate_cost", lambda T, *a, **k: 1.309 if T is declared else 1.0)
        return fc.fit_candidate(pts, origins, passing, plane, A, config, seed=0)

    refuted = choose(0.0230, 0.090, 0.0164)
    assert isinstance(refuted, fc.KeptFit) and refuted.fit == "plates"
    assert np.linalg.norm(refuted.T_scene_target[:3, 3] - truth[:3, 3]) < 0.002
    over_rmse = choose(0.034, 0.090, 0.0164)
    assert isinstance(over_rmse, fc.KeptFit) and over_rmse.fit == "plates"
    explained = choose(0.0230, 0.030, 0.0164)  # the rays explained: the ray refit's pose
    assert isinstance(explained, fc.KeptFit) and explained.fit == "ray"
    assert explained.T_scene_target[0, 3] == 0.0038
    unexplained_plates_fail = choose(0.0230, 0.090, 0.060)  # the plate pose fails max_fit_rmse_m: the declared pose
    assert isinstance(unexplained_plates_fail, fc.KeptFit) and unexplained_plates_fail.fit == "mesh"
    refused = choose(0.034, 0.090, 0.060)
    assert isinstance(refused, fc.GateFailure) and refused.gate == "max_mesh_rmse_m"
