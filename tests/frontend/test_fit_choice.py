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
