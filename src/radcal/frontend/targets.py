"""Targets: find each reflector in a scene map and fit its model to get T_scene_target.

Detection runs on the dense (voxelised) map: ground removal (RANSAC plane), DBSCAN clustering,
and gates on the cluster's shape: a reflector is a compact head of about two circumradii on a
thin mast (or on nothing), unlike poles (thin and tall), bushes (wide down to the ground),
walls and vehicles (large). The fit runs on the raw points of every stop's sweep near the head,
so the map's voxel size does not limit the accuracy.

Two fits (TargetDetectConfig.fit_model). `mesh`: the reflector as dataset.yaml describes it
(radcal.reflector.ReflectorModel: kind, circumradius, foam; by default the paper's two foam
blocks) by point-to-plane ICP from many starting orientations, scored by the truncated
data-to-model distance; the foam makes the orientation unique, and a reflector whose foam differs
from the declared one fails it (issue 16). Where the sensor origins are known, that pose is refitted
on the rays' range residuals and refused where they cannot place its apex to max_apex_sigma_m
(radcal.frontend.mesh_fit.ray_polish: the nearest-surface score is biased under range noise).
`plates`: the plates alone, robust to whatever else is on the target (radcal.frontend.plate_fit).
`both` (the default): each, and the declared model's
pose while its plates fit about as well as the plate fit's (_fit_candidate): on the simulator no
worse than `mesh` where the foam is as declared, far better where it is not (BENCHMARKS.md,
sessions 25-26).
A candidate that is not fitted is named in the warnings with the gate and the figure (where targets
are missing, the likeliest refused targets first: radcal.frontend.rejection).
After all scenes, the plate poses are refitted without the body learnt from every target's
sightings (radcal.frontend.target_template; find_targets_with_inputs returns what it needs).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from radcal.config import TargetDetectConfig
from radcal.frontend.mesh_fit import (  # noqa: F401  (public here before the split)
    RayFit,
    candidate_rotations,
    fit_target,
    fit_target_hung,
    mesh_rmse,
    ray_polish,
    target_model_points,
)
from radcal.frontend.plate_fit import PlateFit, fit_plates, gate_failure, plate_cost
from radcal.frontend.rejection import GateFailure, Stage, likeliest_rejections
from radcal.frontend.target_template import Sighting
from radcal.reflector import ReflectorModel
from radcal.types import (
    SceneTargets,  # defined in radcal.types since issue 21 (io reads it back)
    TargetPose,
)

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

MESH_PLATE_COST_RATIO = 1.5
"""fit_model `both`: the mesh fit's pose is kept while its plate cost is at most this times the plate
fit's. Why not the lower cost: next to foam the plate cost is flat (foam faces are planes at right
angles too), so where the foam is as declared the plate fit finds poses 2-8 cm off at a cost 0-30 %
under the true pose's, and the mesh fit, which the foam pins, is right (measured on the tuned
`default` and `specular` builds: the mesh pose's cost at most 1.33 times the plate fit's). Where the
foam is not as declared, the mesh pose is 7-13 cm off and its plate cost 2.5-6 times the plate fit's
(the dev build `issue16`). BENCHMARKS.md, session 24."""

STAND_NECK_M = 0.3
"""How far under the head the raw points measure a trihedral's mast (_on_the_stand). Not the shape
gates' neck_height_m: that was cut to 0.15 m for low tripods (session 28), and measuring the mast on
half as many points moved held-out trihedral fits (fresh_trihedral_post worst 8.0 -> 14.0 mm)."""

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


@dataclass(frozen=True)
class TargetCandidate:
    """A cluster that passed the shape gates: the centre of its head and the head's size."""

    centre: FloatArray  # (3,) scene frame
    bottom_height_m: float  # height above the ground plane of the head's lowest point
    extent: FloatArray  # (3,) axis-aligned size of the head
    num_points: int


def remove_ground(points: FloatArray, distance_m: float, seed: int = 0) -> tuple[FloatArray, FloatArray]:
    """(points above the ground plane, plane (a, b, c, d) with n up) by RANSAC (Open3D)."""
    import open3d as o3d

    o3d.utility.random.seed(seed)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64)))
    plane, _ = pcd.segment_plane(distance_m, 3, 1000)
    plane = np.asarray(plane, dtype=float)
    if plane[2] < 0:
        plane = -plane
    height = points @ plane[:3] + plane[3]
    return points[height > distance_m], plane


def cluster(points: FloatArray, eps_m: float, min_points: int) -> list[FloatArray]:
    """DBSCAN clusters (Open3D), largest first; noise dropped."""
    import open3d as o3d

    if len(points) == 0:
        return []
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64)))
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        labels = np.asarray(pcd.cluster_dbscan(eps_m, min_points))
    out = [points[labels == k] for k in range(labels.max() + 1)] if labels.size else []
    return sorted(out, key=len, reverse=True)


@dataclass(frozen=True)
class HeadGates:
    """The shape gates of a candidate's head, in metres, for the declared target (head_gates)."""

    height_m: float  # the head: the top of a cluster, this tall
    min_size_m: float  # its horizontal size (max of the x and y extents) at least this
    max_size_m: float  # and at most this
    mast_offset_m: float  # the mast (under the apex) lies up to this farther off the head's middle


def head_gates(model: ReflectorModel, config: TargetDetectConfig) -> HeadGates:
    """The head gates scaled from the octahedral reflector with the default foam, on which the
    factors were set (in its circumradii), to the declared target by its geometry
    (radcal.reflector): the head's height by the mounted height of plates and body, the least
    horizontal size by the plates' smallest footprint from above (plate_footprint: a trihedral's is
    0.63 of the octahedral one's). The largest size stays in circumradii: it only keeps out big
    clutter. The mast test allows the apex's offset from the plates' middle (ReflectorModel.apex_offset_m:
    0 for the octahedral). For the default target the gates are exactly as before."""
    a = model.circumradius_m
    reference = ReflectorModel(circumradius_m=a)
    height_ratio = model.mounted_height_m() / reference.mounted_height_m()
    footprint_ratio = model.plate_footprint_m() / reference.plate_footprint_m()
    return HeadGates(
        config.head_height_factor * a * height_ratio, config.min_size_factor * a * footprint_ratio, config.max_size_factor * a,
        model.apex_offset_m(),
    )


def head_of(
    cluster_points: FloatArray, plane: FloatArray, circumradius_m: float, config: TargetDetectConfig,
    gates: HeadGates | None = None,
) -> TargetCandidate | None:
    """The cluster's head if it looks like a reflector on a mast, else None (see module docstring).
    gates: head_gates of the declared target; None, those of the default octahedral target."""
    g = gates or head_gates(ReflectorModel(circumradius_m=circumradius_m), config)
    height = cluster_points @ plane[:3] + plane[3]
    top = height.max()
    bottom = top - g.height_m
    head = cluster_points[height >= bottom]
    neck = cluster_points[(height < bottom) & (height >= bottom - config.neck_height_m)]
    lo, hi = head.min(axis=0), head.max(axis=0)
    extent = hi - lo
    horizontal = float(max(extent[0], extent[1]))
    if not (g.min_size_m <= horizontal <= g.max_size_m):
        return None
    if np.linalg.norm(extent) > 2 * g.max_size_m:
        return None
    if len(neck):
        # What lies just under the head must be a mast: thin around the head's vertical axis. Only
        # the neck is tested, so that a tripod's legs, splayed lower down, pass; a bush does not.
        centre_xy = head[:, :2].mean(axis=0)
        spread = np.linalg.norm(neck[:, :2] - centre_xy, axis=1)
        if np.quantile(spread, 0.9) > config.max_mast_radius_m + g.mast_offset_m:
            return None
    return TargetCandidate(head.mean(axis=0), float(bottom), extent, len(head))


def detect_candidates(
    map_points: FloatArray, circumradius_m: float, config: TargetDetectConfig, model: ReflectorModel | None = None,
) -> tuple[list[TargetCandidate], FloatArray]:
    """Candidates (heads that pass the shape gates of the declared `model`; None, the default
    octahedral target) and the ground plane."""
    gates = head_gates(model or ReflectorModel(circumradius_m=circumradius_m), config)
    above, plane = remove_ground(np.asarray(map_points, dtype=np.float64), config.ground_distance_m)
    height = above @ plane[:3] + plane[3]
    above = above[height < config.max_target_height_m]
    out = []
    for c in cluster(above, config.cluster_eps_m, config.dbscan_min_points):
        cand = head_of(c, plane, circumradius_m, config, gates)
        if cand is not None:
            out.append(cand)
    return out, plane


Sweep = FloatArray | tuple[FloatArray, FloatArray]
"""One stop's points in the scene frame (N, 3), optionally with the sensor's origin (3,) in the scene frame."""


@dataclass(frozen=True)
class GatheredPoints:
    """A candidate's raw points from all sweeps, each point's sensor origin (NaN where unknown), and
    the rays that passed by it: they ended more than the gather radius beyond it (free space)."""

    points: FloatArray
    origins: FloatArray
    passing_points: FloatArray
    passing_origins: FloatArray


def gather_points(sweeps_scene: Iterable[Sweep], centres: FloatArray, radius_m: float, max_passing: int = 3000) -> list[GatheredPoints]:
    """For each centre, the points of all sweeps (already in the scene frame) within radius_m of it,
    with their origins, and up to max_passing rays passing within radius_m of it (sweeps with origins)."""
    parts: list[list[tuple[FloatArray, FloatArray, FloatArray, FloatArray]]] = [[] for _ in range(len(centres))]
    for sweep in sweeps_scene:
        if len(centres) == 0:
            break
        xyz, origin = sweep if isinstance(sweep, tuple) else (sweep, np.full(3, np.nan))
        o = np.asarray(origin, float)
        for k, c in enumerate(centres):
            near = np.linalg.norm(xyz - c, axis=1) < radius_m
            passing = np.zeros(len(xyz), dtype=bool)
            if np.isfinite(o).all():
                ray = xyz - o
                length = np.linalg.norm(ray, axis=1)
                t = ray @ (c - o) / np.maximum(length, 1e-9)  # along each ray to the centre's foot
                perp2 = np.sum((c - o) ** 2) - t**2
                passing = (t > 0) & (perp2 < radius_m**2) & (length > t + radius_m)
            parts[k].append((xyz[near], np.broadcast_to(o, (int(near.sum()), 3)), xyz[passing], np.broadcast_to(o, (int(passing.sum()), 3))))
    out = []
    for k, p in enumerate(parts):
        cat = [np.concatenate([x[i] for x in p]) if p else np.zeros((0, 3)) for i in range(4)]
        if len(cat[2]) > max_passing:
            pick = np.random.default_rng(k).choice(len(cat[2]), max_passing, replace=False)
            cat[2], cat[3] = cat[2][pick], cat[3][pick]
        out.append(GatheredPoints(*cat))
    return out


def _fit_candidate(
    pts: FloatArray, origins: FloatArray, passing: tuple[FloatArray, FloatArray], plane: FloatArray,
    circumradius_m: float, config: TargetDetectConfig, seed: int, model: ReflectorModel | None = None,
) -> tuple[FloatArray, float, bool] | GateFailure:
    """(T_scene_target, fit RMSE, whether the pose is the declared model's (the mesh fit's)) of one
    candidate, or why it is not a reflector (gate and figure).

    `both`: the mesh fit and the plate fit; the mesh pose is kept while its plate cost (radcal.frontend.plate_fit:
    it knows nothing of the foam) is within MESH_PLATE_COST_RATIO of the plate fit's, else the plate
    fit's pose; the winner passes its own fit's gates (a plate pose also max_apex_sigma_m: sparse
    clutter fits plates closely but cannot place their apex; radcal.frontend.plate_fit.apex_sigma_m).
    A plate pose refused by that gate alone gives way to the mesh pose where the declared model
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
    if mesh is not None:
        ray = ray_polish(mesh[0], pts, origins, up, circumradius_m, model)
        ray = ray if ray is not None and ray.explains_rays() else None  # foam not as declared: the rays say nothing exact
        if ray is not None:
            mesh = (ray.T_scene_target, mesh_rmse(ray.T_scene_target, pts, circumradius_m, config, model))
    declared = None  # the mesh pose set aside for the plate pose
    if mesh is not None and plates is not None:
        cost_mesh = plate_cost(mesh[0], pts, origins, passing, circumradius_m, config, kind)
        cost_plates = plate_cost(plates.T_scene_target, pts, origins, passing, circumradius_m, config, kind)
        if cost_mesh <= MESH_PLATE_COST_RATIO * cost_plates or (_plates_alone(model) and _apart_from_the_rays(plates, ray, config)):
            plates = None
        else:
            mesh, declared = None, mesh
    if mesh is not None:
        return _mesh_gate_failure(mesh[1], ray, config) or (mesh[0], mesh[1], True)
    assert plates is not None
    failure = gate_failure(plates, config)
    if failure is not None and declared is not None and _declared_model_explains_better(declared[1], len(pts), plates, config):
        return _mesh_gate_failure(declared[1], ray, config) or (declared[0], declared[1], True)
    return failure if failure is not None else (plates.T_scene_target, plates.plate_rmse_m, False)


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
        return GateFailure("max_apex_sigma_m", ray.apex_sigma_m, config.max_apex_sigma_m, Stage.APEX,
                           f"declared model's apex standard error {sigma} over max_apex_sigma_m {config.max_apex_sigma_m} "
                           f"({ray.num_rays} rays on the model, range noise {1000 * ray.range_sigma_m:.0f} mm)")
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


def _rank_cost(config: TargetDetectConfig, fit_rmse_m: float, num_points: int) -> float:
    """What find_targets ranks candidates by (lower first) when more pass than are expected.

    `mesh`: the mesh fit's truncated RMSE (every candidate fitted alike). Where a plate fit ran
    (`plates`, `both`): minus the number of points fitted (after the fit's own gates passed). Why:
    `both` keeps a mesh pose for some candidates and a plate pose for others, and their RMSEs do not
    compare (a plate fit's counts its inliers, a mesh fit's all points truncated): sparse clutter
    that the mesh fitted (35 points, 0.013 m) ranked over a true target fitted by the plates (441
    points, 0.021 m) and was kept in its place (dev `issue16`). One residual for every pose does
    not do either: the plate cost of the chosen pose weighs the declared foam as unexplained, and
    ranked by it `both` kept 4-8 clutter objects over true targets on the tuned `default`,
    `tripod` and `specular` builds; any residual rewards sparse clutter, which a model with many
    starts fits closely. The points count is the same for any fit, and on every tuned build it
    kept what the RMSE did (BENCHMARKS.md, session 25).
    """
    return fit_rmse_m if config.fit_model == "mesh" else -float(num_points)


def find_targets(
    scene: str,
    map_points: FloatArray,
    sweeps_scene: Iterable[Sweep],
    circumradius_m: float,
    expected: int,
    config: TargetDetectConfig,
    model: ReflectorModel | None = None,
) -> SceneTargets:
    """Detect and fit the reflectors of one scene; `sweeps_scene` yields each stop's raw points in the
    scene frame, best with the sensor's origin (xyz, origin): the fit then knows that the lidar does
    not see through the plates (radcal.frontend.plate_fit). model: the target as declared
    (radcal.frontend.target_model); None, the octahedral reflector with the default foam.

    Keeps the `expected` best fits when more candidates pass (the rest are clutter that happened
    to pass the gates); says so when fewer are found.
    """
    return find_targets_with_inputs(scene, map_points, sweeps_scene, circumradius_m, expected, config, model)[0]


def find_targets_with_inputs(
    scene: str,
    map_points: FloatArray,
    sweeps_scene: Iterable[Sweep],
    circumradius_m: float,
    expected: int,
    config: TargetDetectConfig,
    model: ReflectorModel | None = None,
) -> tuple[SceneTargets, tuple[Sighting, ...]]:
    """find_targets, and what each kept target was fitted on (one Sighting per target, in target_id
    order): the template pass over all scenes refits them (radcal.frontend.target_template)."""
    if model is None:
        model = ReflectorModel(circumradius_m=circumradius_m)
    cands, plane = detect_candidates(map_points, circumradius_m, config, model)
    centres = np.array([c.centre for c in cands]).reshape(-1, 3)
    near = gather_points(sweeps_scene, centres, config.gather_radius_factor * circumradius_m)
    # The fit's points reach down from the head's top by the declared target's height (plus the
    # truncation distance), not the shape gates' head_height_factor: what lies lower is mast, and a
    # trihedral (a quarter of the octahedral's plate area) drowns in it (BENCHMARKS.md, session 23).
    head_m = head_gates(model, config).height_m
    fit_depth_m = min(head_m, model.mounted_height_m() + config.fit_truncate_m) if config.mounting == "catch_rain" else head_m
    fits: list[tuple[float, FloatArray, int, Sighting]] = []
    warnings: list[str] = []
    rejected: list[tuple[int, GateFailure, str]] = []  # (points, why, line): named only when targets are missing
    for k, (cand, got) in enumerate(zip(cands, near)):
        pts, origins = got.points, got.origins
        h = pts @ plane[:3] + plane[3]
        # The mast (and the ground) below the head would pull the fit down.
        above = (h > config.ground_distance_m) & (h >= cand.bottom_height_m + head_m - fit_depth_m)
        above &= ~_on_the_stand(pts, h, cand, model, config)
        pts, origins = pts[above], origins[above]
        where = f"{scene}: candidate at ({cand.centre[0]:.2f}, {cand.centre[1]:.2f}, {cand.centre[2]:.2f}) not fitted"
        if len(pts) < config.min_points:
            few = GateFailure("min_points", len(pts), config.min_points, Stage.POINTS, f"{len(pts)} points, under min_points {config.min_points}")
            rejected.append((len(pts), few, f"{where}: {few.message}"))
            continue
        fit = _fit_candidate(pts, origins, (got.passing_points, got.passing_origins), plane, circumradius_m, config, seed=k, model=model)
        if isinstance(fit, GateFailure):
            rejected.append((len(pts), fit, f"{where}: {fit.message}"))
            continue
        fits.append((fit[1], fit[0], len(pts), Sighting(fit[0], pts, origins, got.passing_points, got.passing_origins, plane, fit[2])))
    fits.sort(key=lambda f: _rank_cost(config, f[0], f[2]))  # one measure for every candidate, whichever fit it kept
    if len(fits) > expected:
        warnings.append(f"{scene}: {len(fits)} reflector-like objects found, kept the {expected} best fits")
        fits = fits[:expected]
    if len(fits) < expected:
        warnings += likeliest_rejections(rejected, expected - len(fits))
        warnings.append(f"{scene}: found {len(fits)} of {expected} targets ({len(cands)} candidates passed the shape gates)")
    else:
        for _, _, why in rejected:  # clutter that passed the shape gates: not worth a warning
            log.debug(why)
    # Stable ids: order by position (x, then y) so the id does not depend on fit order.
    fits.sort(key=lambda f: (round(float(f[1][0, 3]), 1), float(f[1][1, 3])))
    targets = tuple(TargetPose(scene, i, T, rmse, n) for i, (rmse, T, n, _) in enumerate(fits))
    for w in warnings:  # info, not warning: they travel in the result, and the CLI prints them once
        log.info(w)
    found = SceneTargets(scene, targets, expected, len(cands), tuple(warnings), tuple(why for _, _, why in rejected))
    return found, tuple(f[3] for f in fits)


def _on_the_stand(pts: FloatArray, h: FloatArray, cand: TargetCandidate, model: ReflectorModel, config: TargetDetectConfig) -> NDArray[np.bool_]:
    """(N,) True for the raw points on the mast that carries the target, up to the plates.

    The mast is measured where the shape gates found it, STAND_NECK_M under the head (its axis: the
    median of those points, its radius: their 90 % spread, range noise included), and followed up
    to the declared target's lowest point (the raw points' top less its mounted height): a level
    trihedral's mast reaches its lower corners (0.41 of its edge under the apex), 5 cm of it lies
    within the fit's depth (mounted height plus fit_truncate_m), and those points pulled fits 4-13 cm
    off (BENCHMARKS.md, session 23 b). No neck, or one wider than max_mast_radius_m: nothing.
    Only for a target whose apex is off its plates' middle (ReflectorModel.apex_offset_m > 0, the
    trihedral): an octahedral reflector's mast ends under it, out of the fit's depth, and there the
    removal only changed which clutter fits (the tuned default build, BENCHMARKS.md).
    """
    out = np.zeros(len(pts), dtype=bool)
    if model.apex_offset_m() <= 0.0:
        return out
    centre_xy = cand.centre[:2]
    neck = (h < cand.bottom_height_m) & (h >= cand.bottom_height_m - STAND_NECK_M) & (h > config.ground_distance_m)
    neck &= np.linalg.norm(pts[:, :2] - centre_xy, axis=1) < config.max_mast_radius_m + model.apex_offset_m()
    if neck.sum() < 5 or len(h) == 0:
        return out
    axis_xy = np.median(pts[neck, :2], axis=0)
    radius = float(np.quantile(np.linalg.norm(pts[neck, :2] - axis_xy, axis=1), 0.9))
    if radius > config.max_mast_radius_m:
        return out
    lowest_h = float(h.max()) - model.mounted_height_m()
    return (np.linalg.norm(pts[:, :2] - axis_xy, axis=1) < radius) & (h < lowest_h)

