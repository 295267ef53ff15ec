"""The choice of fit_model `both` for one candidate (fit_candidate): the declared model's pose (radcal.frontend.mesh_fit,
refitted on the rays) or the plate fit's (radcal.frontend.plate_fit), and the gates the chosen pose passes.

Why a module of its own: the choice is a handful of rules, each measured on the target builds (BENCHMARKS.md,
sessions 24-30); radcal.frontend.targets finds the candidates and keeps the fits.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from radcal.config import TargetDetectConfig
from radcal.frontend.mesh_fit import RayFit, fit_target, fit_target_hung, mesh_rmse, ray_polish
from radcal.frontend.plate_fit import PlateFit, apex_sigma_m, fit_plates, gate_failure, plate_cost
from radcal.frontend.rejection import MAD_REL_SE, GateFailure, Stage, with_points_needed
from radcal.reflector import ReflectorModel
from radcal.types import TargetFit

FloatArray = NDArray[np.float64]

MESH_PLATE_COST_RATIO = 1.5
"""fit_model `both`: the mesh fit's pose is kept while its plate cost is at most this times the plate
fit's. Why not the lower cost: next to foam the plate cost is flat (foam faces are planes at right
angles too), so where the foam is as declared the plate fit finds poses 2-8 cm off at a cost 0-30 %
under the true pose's, and the mesh fit, which the foam pins, is right (measured on the tuned
`default` and `specular` builds: the mesh pose's cost at most 1.33 times the plate fit's). Where the
foam is not as declared, the mesh pose is 7-13 cm off and its plate cost 2.5-6 times the plate fit's
(the dev build `issue16`). BENCHMARKS.md, session 24."""

RAY_APEX_SIGMAS = 2.0
"""fit_model `both`: a plate pose farther than this many of the ray fit's apex standard errors from the ray
fit's apex is not kept over it (_apart_from_the_rays): two sigmas, the centre aim's own bound."""

DECLARED_MODEL_LEVEL = 0.001
"""fit_model `both`: where the plate pose is refused by its apex gate alone, the declared model's pose
is kept if its RMSE (all points) is under max_mesh_rmse_m and below the plate RMSE (the plates'
inliers) by an F-test of the two mean squares at this level. Why: a plate fit in a wrong minimum
next to declared foam can cost less on the plates than the right pose and not place its apex (dev
`default_r015`: plate pose 5.4 cm off, plate RMSE 0.023 m on 145 inliers; declared model 8 mm off,
0.011 m on 229 points: p 4e-23), while sparse clutter and foam not as declared fit the declared model
about as closely as the plates or worse (p 0.007 and over on every tuned and dev build). A test, not
a ratio: the ratio of two residuals of a few dozen points varies widely by chance. BENCHMARKS.md, session 26."""


class KeptFit(NamedTuple):
    """The pose fit_candidate keeps: T_scene_target (4, 4), its fit RMSE (m), whether it is the declared
    model's (the mesh fit's), and the kept fit's own stated apex standard error (m): the ray refit's
    (mesh_fit.RayFit.apex_sigma_m) or the plate fit's (plate_fit.apex_sigma_m); NaN for a declared-model
    pose not refitted on the rays (no sensor origins, or the rays not explained)."""

    T_scene_target: FloatArray
    rmse_m: float
    declared_model: bool
    apex_sigma_m: float

    @property
    def fit(self) -> TargetFit:
        """Which fit kept the pose: "ray" (the declared model refitted on the rays), "mesh" (the declared
        model, not refitted) or "plates" (radcal.types.TargetPose.fit)."""
        return ("ray" if np.isfinite(self.apex_sigma_m) else "mesh") if self.declared_model else "plates"


def fit_candidate(
    pts: FloatArray, origins: FloatArray, passing: tuple[FloatArray, FloatArray], plane: FloatArray,
    circumradius_m: float, config: TargetDetectConfig, seed: int, model: ReflectorModel | None = None,
) -> KeptFit | GateFailure:
    """The kept pose of one candidate (KeptFit: pose, fit RMSE, whether it is the declared model's, its
    stated apex standard error), or why it is not a reflector (gate and figure; a refusal by the apex
    gate also says how many times its points would pass it: rejection.with_points_needed).

    `both`: the mesh fit and the plate fit; the mesh pose is kept while its plate cost (radcal.frontend.plate_fit:
    it knows nothing of the foam) is within MESH_PLATE_COST_RATIO of the plate fit's, else the plate
    fit's pose; the winner passes its own fit's gates (a plate pose also max_apex_sigma_m: sparse
    clutter fits plates closely but cannot place their apex; radcal.frontend.plate_fit.apex_sigma_m).
    The mesh pose gives way to a plate pose that passes its gates where the declared model is not the
    target as built (_declared_model_set_aside: its RMSE gate fails, or the rays refute it). A plate pose
    refused by its apex gate alone gives way to the mesh pose where the declared model
    explains the points better (_declared_model_explains_better). Where the declared model is the plates
    alone, a plate pose whose apex is beyond the ray fit's stated error of it gives way to the ray fit's
    pose (_apart_from_the_rays).
    """
    up = plane[:3] if config.mounting == "catch_rain" else None
    kind = model.kind if model is not None else "octahedral"
    mesh: tuple[FloatArray, float] | None = None
    if config.fit_model in ("mesh", "both"):
        if up is not None:
            mesh = fit_target_hung(pts, up, circumradius_m, config, model)
        else:
            mesh = fit_target(pts, None, circumradius_m, config, seed=seed, model=model)
    plates = None
    if config.fit_model in ("plates", "both"):
        plates = fit_plates(pts, up, circumradius_m, config, origins_scene=origins, passing=passing, kind=kind)
    ray = None  # the mesh pose refitted on range residuals, with its apex standard error
    rays_refute = False  # the rays say the declared model is not the target as built
    if mesh is not None:
        ray = ray_polish(mesh[0], pts, origins, up, circumradius_m, model)
        rays_refute = ray is not None and not ray.explains_rays()
        ray = None if ray is None or rays_refute else ray  # foam not as declared: the rays say nothing exact
        if ray is not None:
            mesh = (ray.T_scene_target, mesh_rmse(ray.T_scene_target, pts, circumradius_m, config, model))
    declared = None  # the mesh pose set aside for the plate pose
    if mesh is not None and plates is not None:
        cost_mesh = plate_cost(mesh[0], pts, origins, passing, circumradius_m, config, kind)
        cost_plates = plate_cost(plates.T_scene_target, pts, origins, passing, circumradius_m, config, kind)
        keep_mesh = cost_mesh <= MESH_PLATE_COST_RATIO * cost_plates or (_plates_alone(model) and _apart_from_the_rays(plates, ray, config))
        if keep_mesh and not _declared_model_set_aside(mesh[1], rays_refute, plates, config):
            plates = None
        else:
            mesh, declared = None, mesh
    ray_sigma = ray.apex_sigma_m if ray is not None else float("nan")
    if mesh is not None:
        return _mesh_gate_failure(mesh[1], ray, config) or KeptFit(mesh[0], mesh[1], True, ray_sigma)
    assert plates is not None
    failure = gate_failure(plates, config)
    if failure is not None and declared is not None and _declared_model_explains_better(declared[1], len(pts), plates, config):
        return _mesh_gate_failure(declared[1], ray, config) or KeptFit(declared[0], declared[1], True, ray_sigma)
    return failure if failure is not None else KeptFit(plates.T_scene_target, plates.plate_rmse_m, False, apex_sigma_m(plates))


def _declared_model_set_aside(mesh_rmse_m: float, rays_refute: bool, plates: PlateFit, config: TargetDetectConfig) -> bool:
    """Whether `both` takes the plate pose although the declared model's plate cost is within
    MESH_PLATE_COST_RATIO: the points or the rays say the declared model is not the target as built (its
    RMSE over max_mesh_rmse_m, or RayFit.explains_rays false), and the plate pose passes all its gates.

    Why: the ratio keeps the declared pose because declared foam pins it where the plates alone do not;
    foam not as built pins nothing and can hold the declared model off the apex with the plates still
    near theirs (dev `fresh_cup_post`: declared pose 22.7 mm off at ratio 1.31, rays 90 mm of noise
    against 30 mm behind the metal, the plate pose 1.9 mm). Without a passing plate pose, as before.
    """
    if not (mesh_rmse_m > config.max_mesh_rmse_m or rays_refute):
        return False
    return gate_failure(plates, config) is None


def _plates_alone(model: ReflectorModel | None) -> bool:
    """Whether the declared model is the plates with no body (a trihedral declared without foam)."""
    return model is not None and not model.foam_blocks and len(model.body_triangles) == 0


def _apart_from_the_rays(plates: PlateFit, ray: RayFit | None, config: TargetDetectConfig) -> bool:
    """Whether the plate pose's apex lies more than RAY_APEX_SIGMAS of the ray fit's apex standard error
    from the ray fit's, where the declared model explains the rays and that error passes max_apex_sigma_m.

    Why: the ray fit's stated error is the honest one (dev `trihedral`: its errors 0.98 of it in median,
    at most 2.3x), the plate fit's is not (1.1 in median, 90th percentile 2.6x, at most 6.3x: a plate's
    RMSE is the range noise times the cosine of incidence, and the fit has wrong minima); such a plate
    pose kept by its plate cost was 13.2 mm off, the ray pose 4.5 mm (BENCHMARKS.md, session 30).
    Only where the declared model is the plates alone (_plates_alone): with a body, the ray fit's error is
    that of its own basin, and a body not quite as declared can hold it there while the rays' noise
    still looks right (dev `issue16` with this rule for every model: worst centre 97.6 mm, orientation 44 deg).
    """
    if ray is None or ray.apex_sigma_m > config.max_apex_sigma_m:
        return False
    return bool(np.linalg.norm(plates.T_scene_target[:3, 3] - ray.T_scene_target[:3, 3]) > RAY_APEX_SIGMAS * ray.apex_sigma_m)


def _mesh_gate_failure(mesh_rmse_m: float, ray: RayFit | None, config: TargetDetectConfig) -> GateFailure | None:
    """Why the declared model's pose is not a target (gate and figure), or None when it passes.

    max_apex_sigma_m as for a plate pose (radcal.frontend.plate_fit.apex_sigma_m): the apex standard
    error that the measured range noise and the rays' geometry give (mesh_fit.ray_polish). Why: a pose
    the points cannot place to the centre aim is not a target whatever it fits (under 4 cm of range
    noise a sparse sighting's centre is known to 5-6 mm, and its error is that size: BENCHMARKS.md,
    session 29). Without the rays' origins no such figure exists and only the RMSE gate applies.
    """
    if mesh_rmse_m > config.max_mesh_rmse_m:
        return GateFailure("max_mesh_rmse_m", mesh_rmse_m, config.max_mesh_rmse_m, Stage.RESIDUAL,
                           f"reflector-and-foam RMSE {mesh_rmse_m:.3f} m over max_mesh_rmse_m {config.max_mesh_rmse_m}")
    if ray is not None and ray.apex_sigma_m > config.max_apex_sigma_m:
        sigma = f"{1000 * ray.apex_sigma_m:.1f} mm" if ray.apex_sigma_m < 1.0 else "over 1 m (the rays meet too few of its faces)"
        failure = GateFailure("max_apex_sigma_m", ray.apex_sigma_m, config.max_apex_sigma_m, Stage.APEX,
                              f"declared model's apex standard error {sigma} over max_apex_sigma_m {config.max_apex_sigma_m} "
                              f"({ray.num_rays} rays on the model, range noise {1000 * ray.range_sigma_m:.0f} mm)")
        return with_points_needed(failure, ray.num_rays, MAD_REL_SE)
    return None


def _declared_model_explains_better(mesh_rmse_m: float, num_points: int, plates: PlateFit, config: TargetDetectConfig) -> bool:
    """Whether `both` keeps the declared model's pose where the plate pose is refused (DECLARED_MODEL_LEVEL):
    the plate fit fails its apex gate only, the mesh fit passes its gate, and the declared model fits all
    the points more closely than the plates fit their inliers, beyond chance."""
    from scipy.stats import f as f_distribution

    if mesh_rmse_m > config.max_mesh_rmse_m or gate_failure(plates, config.model_copy(update={"max_apex_sigma_m": np.inf})) is not None:
        return False
    variance_ratio = (plates.plate_rmse_m / max(mesh_rmse_m, 1e-9)) ** 2
    return float(f_distribution.sf(variance_ratio, sum(plates.plate_inliers), num_points)) < DECLARED_MODEL_LEVEL
