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
pose while its plates fit about as well as the plate fit's (radcal.frontend.fit_choice): on the simulator no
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
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from radcal.config import TargetDetectConfig
from radcal.frontend.fit_choice import KeptFit, fit_candidate
from radcal.frontend.mesh_fit import (  # noqa: F401  (public here before the split)
    RayFit,
    candidate_rotations,
    fit_target,
    fit_target_hung,
    mesh_rmse,
    ray_polish,
    target_model_points,
)
from radcal.frontend.rejection import GateFailure, Stage, likeliest_rejections
from radcal.frontend.target_template import Sighting
from radcal.reflector import ReflectorModel
from radcal.types import (
    SceneTargets,  # defined in radcal.types since issue 21 (io reads it back)
    TargetPose,
)

if TYPE_CHECKING:
    from scipy.spatial import cKDTree

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

STAND_NECK_M = 0.3
"""How far under the head the raw points measure a trihedral's mast (_on_the_stand). Not the shape
gates' neck_height_m: that was cut to 0.15 m for low tripods (session 28), and measuring the mast on
half as many points moved held-out trihedral fits (fresh_trihedral_post worst 8.0 -> 14.0 mm)."""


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
    if len(neck) and not _is_a_mast(head, neck, config.max_mast_radius_m, g.mast_offset_m):
        return None
    return TargetCandidate(head.mean(axis=0), float(bottom), extent, len(head))


def _is_a_mast(head: FloatArray, neck: FloatArray, max_radius_m: float, offset_m: float) -> bool:
    """Whether what lies just under the head is a mast: thin about the head's vertical axis, or about
    its own (the neck's median) with that axis under the head's middle. Only the neck is tested, so that a tripod's legs,
    splayed lower down, pass; a bush does not.

    Why its own axis: the head's mean is pulled off the mast by a body on one side (dev `fresh_cup_post`:
    1.6-5.2 cm), and the neck's spread about it added that pull to the mast's radius (an 8 cm post at
    2.5-3.5 cm noise: 0.101-0.124 m about the head's mean against 0.065-0.087 m about its own axis:
    three true targets lost at full resolution, BENCHMARKS.md, session 34). Each part keeps the old
    single bound, max_radius_m plus offset_m (the declared apex's offset from the plates' middle): the
    radius (90 % of the neck within it) and the axis's distance from the head's mean.
    """
    limit = max_radius_m + offset_m
    centre_xy = head[:, :2].mean(axis=0)
    if np.quantile(np.linalg.norm(neck[:, :2] - centre_xy, axis=1), 0.9) <= limit:
        return True  # the old test: never refuse what it passed (a median of 3-8 points can spread more than about the mean)
    axis_xy = np.median(neck[:, :2], axis=0)
    radius = float(np.quantile(np.linalg.norm(neck[:, :2] - axis_xy, axis=1), 0.9))
    return radius <= limit and float(np.linalg.norm(axis_xy - centre_xy)) <= limit


def detect_candidates(
    map_points: FloatArray, circumradius_m: float, config: TargetDetectConfig, model: ReflectorModel | None = None,
) -> tuple[list[TargetCandidate], FloatArray]:
    """Candidates (heads that pass the shape gates of the declared `model`; None, the default
    octahedral target) and the ground plane."""
    gates = head_gates(model or ReflectorModel(circumradius_m=circumradius_m), config)
    above, plane = remove_ground(np.asarray(map_points, dtype=np.float64), config.ground_distance_m)
    height = above @ plane[:3] + plane[3]
    over = above[(height >= config.max_target_height_m) & (height < config.max_target_height_m + config.cluster_eps_m)]
    over_tree = _tree(over)
    above = above[height < config.max_target_height_m]
    out = []
    for c in cluster(above, config.cluster_eps_m, config.dbscan_min_points):
        if over_tree is not None and _cut_by_the_height_limit(c, over_tree, plane, config):
            continue
        cand = head_of(c, plane, circumradius_m, config, gates)
        if cand is not None:
            out.append(cand)
    return out, plane


def _tree(points: FloatArray) -> cKDTree | None:
    """A KD-tree of the points (scipy), None for none."""
    from scipy.spatial import cKDTree

    return cKDTree(points) if len(points) else None


def _cut_by_the_height_limit(cluster_points: FloatArray, over: cKDTree, plane: FloatArray, config: TargetDetectConfig) -> bool:
    """Whether the cluster goes on above max_target_height_m: map points just over the limit lie within
    cluster_eps_m of its top (DBSCAN would have joined them). over: a tree of the map's points up to
    cluster_eps_m over the limit, built once for all clusters.

    Why: a reflector's head is the top of its object; a post, lamp post or trunk cut by the limit has a
    flat top at the cut and a thin neck under it, passes the shape gates, and its plate fit passed every
    gate (tuned `specular`, `small_offset` and dev `fresh_cup_post`: a pole 2.5-3.2 m up, 6-19 m from the
    targets, kept over a true target or in its place; BENCHMARKS.md, session 35).
    """
    height = cluster_points @ plane[:3] + plane[3]
    top = cluster_points[height >= config.max_target_height_m - config.cluster_eps_m]
    if not len(top):
        return False
    distance, _ = over.query(top, distance_upper_bound=config.cluster_eps_m)
    return bool(np.isfinite(distance).any())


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
    fits: list[tuple[KeptFit, int, Sighting]] = []  # (the kept fit, its points, what it was fitted on)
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
        fit = fit_candidate(pts, origins, (got.passing_points, got.passing_origins), plane, circumradius_m, config, seed=k, model=model)
        if isinstance(fit, GateFailure):
            rejected.append((len(pts), fit, f"{where}: {fit.message}"))
            continue
        sighting = Sighting(fit.T_scene_target, pts, origins, got.passing_points, got.passing_origins, plane, fit.declared_model)
        fits.append((fit, len(pts), sighting))
    fits.sort(key=lambda f: _rank_cost(config, f[0].rmse_m, f[1]))  # one measure for every candidate, whichever fit it kept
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
    fits.sort(key=lambda f: (round(float(f[0].T_scene_target[0, 3]), 1), float(f[0].T_scene_target[1, 3])))
    targets = tuple(TargetPose(scene, i, kept.T_scene_target, kept.rmse_m, n, kept.apex_sigma_m, kept.fit) for i, (kept, n, _) in enumerate(fits))
    for w in warnings:  # info, not warning: they travel in the result, and the CLI prints them once
        log.info(w)
    found = SceneTargets(scene, targets, expected, len(cands), tuple(warnings), tuple(why for _, _, why in rejected))
    return found, tuple(f[2] for f in fits)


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

