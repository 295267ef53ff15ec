"""A template of the target learnt from all its sightings: where its body (foam, tape) lies off the plates.

Why: the plate fit (radcal.frontend.plate_fit) is robust to what else is on a target only beyond
its inlier band; a foam face 3-8 cm in front of a plate, blurred by 2 cm of lidar range noise, falls
inside the band and pulls the plate towards it (BENCHMARKS.md, session 26: the cost's minimum, not
the search, lies off the apex). One sighting (200-600 points) cannot tell such a face from plate
noise, but the targets of a dataset are usually built alike, and pooled over all sightings in the
target frame the body is a consistent surface off the plates while the noise is not.

How (learn_template_refits):
1. Each sighting's points are put in its target frame by its pass-1 pose; which of the plates'
   symmetries (those that keep the mounting: under catch-rain the three turns about the vertical)
   maps it onto the others is chosen by how many of its off-plate points land where the others' do.
2. The body is where, in the target frame, more points lie in front of a plate than plate noise
   puts there. Noise is measured, not assumed: a point seen behind a plate (its ray
   crossed the metal first) can only be there by range noise, and the noise is symmetric, so the
   behind points mirrored through their plate are what noise alone puts in front. A point is in the
   body where, within KERNEL_M of it, the front points exceed BODY_RATIO times the mirrored ones by
   BODY_MARGIN; each sighting's body is learnt from the others only (leave-one-out), so its own
   noise cannot select itself.
3. Each sighting is refitted by the plate fit on its points minus those in the body; the refit is
   kept only where it passes the plate fit's gates. Where a sighting's off-plate points are mostly
   not in the others' body (targets built differently), the template does not describe it and pass 1
   stays, with a note; where most sightings disagree, no template is used at all.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from radcal.config import TargetDetectConfig
from radcal.frontend.plate_descent import _NORMAL_AXIS, as_plates, sided_residuals
from radcal.frontend.plate_fit import apex_sigma_m, fit_plates, gate_failure, plate_cost
from radcal.geometry import invert_transform
from radcal.reflector import ReflectorKind, mounting_rotation, symmetry_rotations
from radcal.types import SceneTargets

FloatArray = NDArray[np.float64]
log = logging.getLogger(__name__)

VOXEL_M = 0.02
"""Voxel edge (m) of the symmetry choice's overlap count."""
OFF_PLATE_M = 0.03
"""A point this far in front of its plate is off the plates (symmetry choice, agreement test)."""
BODY_RATIO = 3.0
BODY_MARGIN = 3.0
"""Body where front > BODY_RATIO x mirrored-behind + BODY_MARGIN (counts over the other sightings, within KERNEL_M)."""
MIN_EXPLAINED = 0.5
"""A sighting agrees with the template where at least this share of its off-plate points lie in the body."""
MIN_REMOVED_FRACTION = 0.1
"""A sighting is refitted only where the body holds at least this share of its points: fewer do not pull
its plates by more than the refit's own spread (on bare plates the noise's few false body points did)."""
MIN_OFF_PLATE_POINTS = 10
"""A sighting with fewer off-plate points than this says nothing about the body (it agrees with any)."""


@dataclass(frozen=True)
class Sighting:
    """One fitted target in one scene, with what its fit ran on (radcal.frontend.targets.find_targets).

    T_scene_target (4, 4): pass-1 pose. points (N, 3), origins (N, 3): its raw points and each
    point's sensor origin (NaN where unknown), scene frame. passing_points, passing_origins (M, 3):
    rays that ended beyond it. plane (4,): the scene's ground plane (a, b, c, d), n up.
    declared_pose: the pose is the declared model's (fit_model `both`): it still teaches the template
    (its pose is the best there is where the foam is as declared) but is not refitted.
    """

    T_scene_target: FloatArray
    points: FloatArray
    origins: FloatArray
    passing_points: FloatArray
    passing_origins: FloatArray
    plane: FloatArray
    declared_pose: bool = False  # pass 1 kept the declared model's pose (the foam as declared pins it): not refitted


@dataclass(frozen=True)
class SightingRefit:
    """The template pass's answer for one sighting: its pose (refitted, or pass 1's), whether it was
    refitted, how many of its points the body removed, and why (a line); a refit's own stated apex
    standard error (plate_fit.apex_sigma_m; NaN where not refitted)."""

    T_scene_target: FloatArray
    refitted: bool
    removed_points: int
    plate_rmse_m: float | None
    note: str
    agrees: bool = True  # False: its off-plate points are mostly not where the others' body is
    apex_sigma_m: float = float("nan")


@dataclass(frozen=True)
class TemplateRefits:
    """learn_template_refits' result: one SightingRefit per sighting (in order), how many of all
    sightings' points lie in the body learnt from the others (0 where none was learnt: every pose the
    declared model's), and warnings (no template agreed on)."""

    refits: tuple[SightingRefit, ...]
    body_points: int
    warnings: tuple[str, ...]


def mounting_symmetries(kind: ReflectorKind, mounting: str) -> FloatArray:
    """(S, 3, 3) the plate symmetries a fit cannot tell apart under `mounting`: for catch_rain those
    that keep the mounting's vertical (octahedral: the three turns about its body diagonal;
    trihedral: none but the identity), for any mounting all of them."""
    G = symmetry_rotations(kind)
    if mounting != "catch_rain":
        return G
    up_target = mounting_rotation(kind).T @ np.array([0.0, 0.0, 1.0])
    return G[np.linalg.norm(G @ up_target - up_target, axis=1) < 1e-6]


@dataclass(frozen=True)
class _Frame:
    """A sighting's points in its target frame, and per point: front (in front of a plate, sensor side),
    mirrored behind points (noise's image in front), off-plate front points."""

    q: FloatArray  # (N, 3)
    front: NDArray[np.bool_]  # (N,)
    mirrored: FloatArray  # (B, 3) behind points mirrored through their plate
    off_plate: NDArray[np.bool_]  # (N,)


def _frame(s: Sighting, circumradius_m: float, kind: ReflectorKind, cap_m: float) -> _Frame:
    T_ts = invert_transform(s.T_scene_target)
    q = s.points @ T_ts[:3, :3].T + T_ts[:3, 3]
    origins = None if np.isnan(s.origins).all() else s.origins @ T_ts[:3, :3].T + T_ts[:3, 3]
    r, k, valid = sided_residuals(q, origins, as_plates(circumradius_m, kind), 0.5 * cap_m)
    front, behind = valid & (r >= 0), valid & (r < 0)
    mirrored = q[behind].copy()
    axis = _NORMAL_AXIS[k[behind]]
    mirrored[np.arange(len(mirrored)), axis] *= -1.0
    return _Frame(q, front, mirrored, front & (r > OFF_PLATE_M))


def _keys(x: FloatArray) -> NDArray[np.int64]:
    """(N,) one integer per VOXEL_M voxel of target-frame points x (N, 3) (|coordinates| < 5 m)."""
    i = np.floor(x / VOXEL_M).astype(np.int64) + 256
    return (i[:, 0] * 512 + i[:, 1]) * 512 + i[:, 2]


def _counts(keys: NDArray[np.int64]) -> dict[int, int]:
    u, c = np.unique(keys, return_counts=True)
    return dict(zip(u.tolist(), c.tolist()))


def _choose_symmetries(frames: Sequence[_Frame], G: FloatArray) -> list[int]:
    """Index into G per sighting: the rotation under which its off-plate points land in the most
    VOXEL_M voxels that the others' off-plate points fill; anchored on the sighting with the most
    off-plate points (each joins the pool as chosen), then one sweep of each against all the others."""
    off = [f.q[f.off_plate] for f in frames]
    choice = [0] * len(frames)
    if len(G) == 1 or len(frames) < 2:
        return choice
    order = sorted(range(len(frames)), key=lambda i: -len(off[i]))

    def score(i: int, pool: dict[int, int]) -> int:
        return int(np.argmax([sum(pool.get(key, 0) for key in _keys(off[i] @ g.T).tolist()) for g in G]))

    pool = _counts(_keys(off[order[0]]))
    for i in order[1:]:
        choice[i] = score(i, pool)
        for key in _keys(off[i] @ G[choice[i]].T).tolist():
            pool[key] = pool.get(key, 0) + 1
    for i in order:
        others = [_keys(off[j] @ G[choice[j]].T) for j in order if j != i]
        choice[i] = score(i, _counts(np.concatenate(others)))
    return choice


KERNEL_M = 0.02
"""Radius (m) within which the other sightings' front and mirrored points are counted about a point."""


def _in_body(aligned: Sequence[FloatArray], mirrored: Sequence[FloatArray], frames: Sequence[_Frame], i: int) -> NDArray[np.bool_]:
    """(N_i,) whether each point of sighting i lies in the body learnt from the others: within KERNEL_M
    of it, the others' points in front of the plates outnumber their mirrored behind points (noise's
    image) by BODY_RATIO and BODY_MARGIN."""
    from scipy.spatial import cKDTree

    front = np.concatenate([a[f.front] for j, (a, f) in enumerate(zip(aligned, frames)) if j != i] or [np.zeros((0, 3))])
    behind = np.concatenate([m for j, m in enumerate(mirrored) if j != i] or [np.zeros((0, 3))])
    q = aligned[i]
    n_front = np.array([len(x) for x in cKDTree(front).query_ball_point(q, KERNEL_M)]) if len(front) else np.zeros(len(q))
    n_behind = np.array([len(x) for x in cKDTree(behind).query_ball_point(q, KERNEL_M)]) if len(behind) else np.zeros(len(q))
    return np.asarray(n_front > BODY_RATIO * n_behind + BODY_MARGIN)


def learn_body(
    sightings: Sequence[Sighting], circumradius_m: float, config: TargetDetectConfig, kind: ReflectorKind = "octahedral",
) -> tuple[list[NDArray[np.bool_]], list[float]]:
    """Per sighting: (N_i,) whether each of its points lies in the body learnt from the other sightings
    (module docstring, steps 1-2), and the share of its off-plate points that do (1 where it has fewer
    than MIN_OFF_PLATE_POINTS: it says nothing about the body)."""
    frames = [_frame(s, circumradius_m, kind, config.plate_inlier_m) for s in sightings]
    G = mounting_symmetries(kind, config.mounting)
    choice = _choose_symmetries(frames, G)
    aligned = [f.q @ G[c].T for f, c in zip(frames, choice)]
    mirrored = [f.mirrored @ G[c].T for f, c in zip(frames, choice)]
    masks = [_in_body(aligned, mirrored, frames, i) for i in range(len(frames))]
    explained = [float(m[f.off_plate].mean()) if f.off_plate.sum() >= MIN_OFF_PLATE_POINTS else 1.0 for m, f in zip(masks, frames)]
    return masks, explained


def learn_template_refits(
    sightings: Sequence[Sighting], circumradius_m: float, config: TargetDetectConfig, kind: ReflectorKind = "octahedral",
) -> TemplateRefits:
    """Refit every sighting of a dataset's targets (all built alike) with the body learnt from the
    others removed (module docstring). Sightings the template does not describe keep pass 1."""
    if all(s.declared_pose for s in sightings):
        # Nothing would be refitted: no body is learnt, and whether the sightings agree is not worth a
        # line (the quick preset's six sparse sightings "disagreed" and printed seven lines).
        return TemplateRefits(tuple(_kept(s, "pass 1 kept: the declared model's pose (its foam fits as declared)") for s in sightings),
                              0, ())  # fmt: skip
    masks, explained = learn_body(sightings, circumradius_m, config, kind)
    agree = [e >= MIN_EXPLAINED for e in explained]
    body_points = int(sum(m.sum() for m in masks))
    if body_points and sum(agree) < 0.5 * len(agree):
        # Neutral on the cause: targets built differently, or a body seen too little to agree on (tuned
        # small_offset seed 0, built alike, half its poses the declared model's, BENCHMARKS.md session 28).
        warning = (
            f"target template: not used: {len(agree) - sum(agree)} of {len(agree)} sightings have most of their off-plate points "
            "outside the body the others share (targets built differently, or too little of the body seen): pass-1 poses kept"
        )
        kept = [_kept(s, f"pass 1 kept: the sightings do not agree on a template ({e:.0%} of its off-plate points in the others' body)", a)
                for s, e, a in zip(sightings, explained, agree)]  # fmt: skip
        return TemplateRefits(tuple(kept), body_points, (warning,))
    refits = [_refit(s, m, e, a, circumradius_m, config, kind) for s, m, e, a in zip(sightings, masks, explained, agree)]
    return TemplateRefits(tuple(refits), body_points, ())


def _refit(
    s: Sighting, in_body: NDArray[np.bool_], explained: float, agrees: bool, circumradius_m: float,
    config: TargetDetectConfig, kind: ReflectorKind,
) -> SightingRefit:
    """The plate fit of a sighting's points outside the body, kept where it passes the gates."""
    removed = int(in_body.sum())
    if not agrees:
        return _kept(s, f"pass 1 kept: {explained:.0%} of its off-plate points in the others' body (targets built differently?)", False)
    if s.declared_pose:
        return _kept(s, "pass 1 kept: the declared model's pose (its foam fits as declared)")
    if removed < MIN_REMOVED_FRACTION * len(s.points):
        return _kept(s, f"pass 1 kept: {removed} of its {len(s.points)} points in the learnt body")
    keep = ~in_body
    up = s.plane[:3] if config.mounting == "catch_rain" else None
    # A whole plate fit, not a descent from pass 1: without the body the pass-1 pose stays in its own
    # basin (descending from it left dev issue16 at 4.48 mm median centre error, pass 1 4.50; BENCHMARKS.md, session 28).
    fit = fit_plates(
        s.points[keep], up, circumradius_m, config, origins_scene=s.origins[keep], passing=(s.passing_points, s.passing_origins), kind=kind,
    )
    failure = gate_failure(fit, config)
    if failure is not None:
        return _kept(s, f"pass 1 kept: the refit without {removed} body points fails a gate: {failure.message}")
    kept_inputs = (s.points[keep], s.origins[keep], (s.passing_points, s.passing_origins), circumradius_m, config, kind)
    if plate_cost(fit.T_scene_target, *kept_inputs) > plate_cost(s.T_scene_target, *kept_inputs):
        return _kept(s, "pass 1 kept: it fits the points outside the body better than the refit (its search missed)")
    return SightingRefit(fit.T_scene_target, True, removed, fit.plate_rmse_m, f"refitted without {removed} body points",
                         apex_sigma_m=apex_sigma_m(fit))


def _kept(s: Sighting, note: str, agrees: bool = True) -> SightingRefit:
    return SightingRefit(s.T_scene_target, False, 0, None, note, agrees)


MIN_SIGHTINGS = 4
"""Fewer sightings than this learn no template (the leave-one-out body of two or three is mostly noise)."""


def template_pass_runs(config: TargetDetectConfig) -> bool:
    """Whether refine_scene_targets refits anything under `config`: not under fit_model `mesh` (its
    foam is the declared one), nor with `template_refit` off. The targets stage's workers send the
    fit inputs back only then."""
    return config.template_refit and config.fit_model != "mesh"


def refine_scene_targets(
    found: Sequence[SceneTargets], sightings: Sequence[Sequence[Sighting]], circumradius_m: float,
    config: TargetDetectConfig, kind: ReflectorKind = "octahedral",
) -> list[SceneTargets]:
    """Every scene's targets with their poses refitted by one template learnt from all of them
    (learn_template_refits); sightings[k] holds scene k's Sightings in target_id order. Unchanged
    under fit_model `mesh` (its foam is the declared one), with `template_refit` off, or with fewer
    than MIN_SIGHTINGS targets in all. A template the sightings do not agree on is named in the first
    scene's warnings (where each sighting stands: logged)."""
    flat = [(k, i, s) for k, ss in enumerate(sightings) for i, s in enumerate(ss)]
    if not template_pass_runs(config) or len(flat) < MIN_SIGHTINGS:
        return list(found)
    result = learn_template_refits([s for _, _, s in flat], circumradius_m, config, kind)
    poses = [list(st.targets) for st in found]
    notes: list[list[str]] = [[] for _ in found]
    for (k, i, _), r in zip(flat, result.refits):
        if r.refitted:
            poses[k][i] = replace(poses[k][i], T_scene_target=r.T_scene_target, fit_rmse_m=float(r.plate_rmse_m or np.nan),
                                  apex_sigma_m=r.apex_sigma_m, fit="template")
        if not r.agrees:  # logged, not a warning: one line says the template was not used; this says where
            log.info(f"{found[k].scene}: target {poses[k][i].target_id}: {r.note}")
    if result.warnings and found:
        notes[0] = [*result.warnings, *notes[0]]
    return [replace(st, targets=tuple(p), warnings=st.warnings + tuple(n)) for st, p, n in zip(found, poses, notes)]
