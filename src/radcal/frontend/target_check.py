"""The reflector-centre check of a run folder (`radcal check-targets RUN`, issue 16).

Per scene and fitted target: the fit on the plates (RMSE, share of points on them), the spread
of the centre across the stops that saw it, and the centre standard error the run's fit stated. Why per-stop: the run fits each target once on every
stop's points together, so its residual alone cannot tell a sound apex from one that a few stops
pull; the apex refitted on each stop's points alone (radcal.frontend.plate_fit.refine_plates, from
the joint pose) scatters by the lidar's noise when the fit is sound, and by centimetres when it
sits on foam or clutter. Rejected candidates are read back from the targets stage's warnings, which
name the gate and its figure (radcal.frontend.targets).
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from radcal.config import TargetDetectConfig
from radcal.errors import PipelineError
from radcal.frontend.plate_fit import plate_figures, refine_plates
from radcal.frontend.rejection import MORE_REJECTED_NOTE, OLD_MORE_REJECTED_NOTES
from radcal.io.jsonio import plain
from radcal.reflector import ReflectorKind, mounting_rotation
from radcal.types import SceneTargets, TargetFit

FloatArray = NDArray[np.float64]
MIN_STOP_POINTS = 15  # a stop with fewer points on the target says nothing about its apex
# The gates a rejected candidate can fail, as the targets stage names them in its warnings.
GATES = ("min_points", "max_mesh_rmse_m", "max_fit_rmse_m", "min_plate_inlier_fraction", "min_plate_points", "max_apex_sigma_m")
_REJECTED = re.compile(r"^(?P<scene>[^:]+): candidate at \((?P<xyz>[^)]*)\) not fitted: (?P<why>.*)$")


@dataclass(frozen=True)
class StopApex:
    """One stop's own apex of a target: its offset from the joint fit's apex (scene frame)."""

    stop_index: int
    num_points: int
    offset_m: FloatArray  # (3,)


@dataclass(frozen=True)
class TargetCheck:
    scene: str
    target_id: int
    centre_scene: FloatArray  # (3,) the joint fit's apex
    fit_rmse_m: float  # the run's figure (targets.json)
    plate_rmse_m: float  # the plates' RMSE of the joint pose on all the points gathered now
    inlier_fraction: float
    num_points: int
    stops: tuple[StopApex, ...]  # the stops with at least MIN_STOP_POINTS on the target
    apex_sigma_m: float = float("nan")  # the run's stated centre standard error (targets.json; NaN: none)
    fit: TargetFit = ""  # the fit that kept the pose (targets.json; "": not recorded)

    @property
    def centre_spread_mm(self) -> float:
        """RMS distance of the per-stop apexes from their mean (mm; NaN with fewer than two stops)."""
        if len(self.stops) < 2:
            return float("nan")
        off = np.array([s.offset_m for s in self.stops])
        return float(1000 * np.sqrt(np.mean(np.sum((off - off.mean(axis=0)) ** 2, axis=1))))


@dataclass(frozen=True)
class RejectedCandidate:
    scene: str
    centre_scene: FloatArray  # (3,) as the warning gives it (cm)
    gate: str  # one of GATES, or "unknown"
    reason: str  # the stage's own line: gate and figure


@dataclass(frozen=True)
class TargetsCheck:
    run_dir: Path
    targets: tuple[TargetCheck, ...]
    rejected: tuple[RejectedCandidate, ...] = field(default_factory=tuple)
    notes: tuple[str, ...] = ()  # the stage's other warnings (fewer found than expected, ...)

    def to_json(self) -> dict[str, object]:
        return {
            "run_dir": str(self.run_dir),
            "targets": [
                {"scene": t.scene, "target_id": t.target_id, "centre_m": [round(float(x), 4) for x in t.centre_scene],
                 "fit_rmse_m": t.fit_rmse_m, "plate_rmse_m": t.plate_rmse_m, "inlier_fraction": t.inlier_fraction,
                 "num_points": t.num_points, "stops_seen": len(t.stops), "centre_spread_mm": _finite_or_none(t.centre_spread_mm),
                 "apex_sigma_m": plain(t.apex_sigma_m), "fit": t.fit,
                 "per_stop_offset_mm": {str(s.stop_index): [round(1000 * float(x), 2) for x in s.offset_m] for s in t.stops}}
                for t in self.targets
            ],
            "rejected": [{"scene": r.scene, "centre_m": [float(x) for x in r.centre_scene], "gate": r.gate, "reason": r.reason}
                         for r in self.rejected],
            "notes": list(self.notes),
        }  # fmt: skip


def _finite_or_none(x: float) -> float | None:
    return round(x, 3) if np.isfinite(x) else None


def parse_rejected(warnings: Iterable[str]) -> tuple[list[RejectedCandidate], list[str]]:
    """(the candidates the targets stage did not fit, the other warnings)."""
    rejected, other = [], []
    for w in warnings:
        m = _REJECTED.match(w)
        if m is None:
            other.append(w)
            continue
        gate = next((g for g in GATES if g in m["why"]), "unknown")
        xyz = np.array([float(v) for v in m["xyz"].split(",")])
        rejected.append(RejectedCandidate(m["scene"], xyz, gate, m["why"]))
    return rejected, other


def check_target(
    scene: str, target_id: int, T_scene_target: FloatArray, fit_rmse_m: float,
    stop_points: Iterable[tuple[int, FloatArray, FloatArray]], circumradius_m: float, config: TargetDetectConfig,
    kind: ReflectorKind = "octahedral", apex_sigma_m: float = float("nan"), fit: TargetFit = "",
) -> TargetCheck:
    """The check of one fitted target from each stop's points in the scene frame and the sensor
    origin, (stop index, points (N, 3), origin (3,)): only points near the target are used.
    apex_sigma_m, fit: what the run stated of the target (TargetPose), carried to the table."""
    T = np.asarray(T_scene_target, float)
    apex = T[:3, 3]
    up = T[:3, :3] @ mounting_rotation(kind).T @ np.array([0.0, 0.0, 1.0]) if config.mounting == "catch_rain" else None
    per_stop: list[tuple[int, FloatArray, FloatArray]] = []
    for index, xyz, origin in stop_points:
        near = _near(xyz, T, circumradius_m, config, kind)
        per_stop.append((index, near, np.broadcast_to(np.asarray(origin, float), near.shape)))
    pts = np.concatenate([p for _, p, _ in per_stop]) if per_stop else np.zeros((0, 3))
    figures = plate_figures(T, pts, circumradius_m, config, kind) if len(pts) else None
    stops = []
    for index, p, o in per_stop:
        if len(p) < MIN_STOP_POINTS:
            continue
        own = refine_plates(T, p, o, up, circumradius_m, config, kind)
        stops.append(StopApex(index, len(p), own.T_scene_target[:3, 3] - apex))
    return TargetCheck(
        scene, target_id, apex, float(fit_rmse_m),
        figures.plate_rmse_m if figures else float("nan"), figures.inlier_fraction if figures else float("nan"),
        len(pts), tuple(stops), float(apex_sigma_m), fit,
    )


@dataclass(frozen=True)
class RunTargets:
    """What a run folder says of its targets, with each stop's raw points (scene frame) per scene."""

    run_dir: Path
    config: TargetDetectConfig
    circumradius_m: float
    targets: dict[str, SceneTargets]
    stop_points: dict[str, list[tuple[int, FloatArray, FloatArray]]]  # scene -> (stop index, points, origin)
    kind: ReflectorKind = "octahedral"


def load_run_targets(run_dir: str | Path) -> RunTargets:
    """The targets stage's output of a run folder and the raw lidar frames of the scenes that have a
    target (from the dataset that run.yaml names), each stop's frames in the scene frame."""
    from radcal.config import RunConfig, read_yaml
    from radcal.geometry import transform_points
    from radcal.io.dataset import open_dataset
    from radcal.io.run_artefacts import RUN_YAML, TARGETS_JSON, load_maps, load_stops, load_targets

    run = Path(run_dir)
    if not (run / "targets" / TARGETS_JSON).is_file():
        raise PipelineError(f"no targets/{TARGETS_JSON}: not a run folder whose targets stage is done (radcal run DATASET --to targets)", run)
    doc = read_yaml(run / RUN_YAML) or {}
    if not doc.get("dataset"):
        raise PipelineError(f"{RUN_YAML} names no dataset", run)
    config = RunConfig.model_validate(doc.get("config") or {}).targets
    dataset = open_dataset(doc["dataset"])
    targets, maps, stops = load_targets(run / "targets"), load_maps(run / "map"), load_stops(run / "stops")
    stop_points: dict[str, list[tuple[int, FloatArray, FloatArray]]] = {}
    for scene, st in targets.items():
        if not st.targets:
            continue
        m, by_index = maps[scene], {s.index: s for s in stops[scene].stops}
        stop_points[scene] = []
        for i, T in zip(m.stop_index, m.T_scene_lidar):
            xyz = np.concatenate([dataset.load_lidar(scene, t).xyz for t in by_index[i].lidar_timestamps_us])
            stop_points[scene].append((int(i), transform_points(T, xyz), T[:3, 3]))
    return RunTargets(run, config, float(dataset.config.targets.circumradius_m), targets, stop_points, dataset.config.targets.kind)


def target_points(run: RunTargets, scene: str, T_scene_target: FloatArray) -> FloatArray:
    """(N, 3) the points of all the scene's stops near a target (as check_target gathers them)."""
    parts = [_near(xyz, np.asarray(T_scene_target, float), run.circumradius_m, run.config, run.kind) for _, xyz, _ in run.stop_points.get(scene, [])]
    return np.concatenate(parts) if parts else np.zeros((0, 3))


def _near(xyz: FloatArray, T: FloatArray, a: float, config: TargetDetectConfig, kind: ReflectorKind = "octahedral") -> FloatArray:
    """The points within the gather radius of the target's apex, the mast below its head left out."""
    apex = T[:3, 3]
    near = xyz[np.linalg.norm(xyz - apex, axis=1) < config.gather_radius_factor * a]
    if config.mounting == "catch_rain":  # the head: down to head_height_factor a under its top (as the targets stage)
        up = T[:3, :3] @ mounting_rotation(kind).T @ np.array([0.0, 0.0, 1.0])
        near = near[(near - apex) @ up > -(config.head_height_factor - 0.6) * a]
    return near


def scene_rejections(st: SceneTargets) -> tuple[list[RejectedCandidate], list[str]]:
    """(every rejected candidate of one scene, the stage's other warnings). The stage's warnings
    name only the likeliest rejected and count the rest ("N more candidates not fitted"); beside
    the full list that count says nothing new, so it is dropped. A run from before the full list
    was kept (`rejected` empty) has only the named ones, and keeps the count."""
    named, other = parse_rejected(st.warnings)
    if not st.rejected:
        return named, other
    return parse_rejected(st.rejected)[0], [w for w in other if not _is_more_rejected_note(w)]


def _is_more_rejected_note(warning: str) -> bool:
    head, _, tail = warning.partition(" ")
    return head.isdigit() and f" {tail}" in (MORE_REJECTED_NOTE, *OLD_MORE_REJECTED_NOTES)


def check_run_targets(run_dir: str | Path, progress: Callable[[str], None] | None = None) -> TargetsCheck:
    """The check of every target of a run folder (its targets stage done): reads the dataset that
    run.yaml names for the stops' raw lidar frames."""
    run = load_run_targets(run_dir)
    checks, rejected, notes = [], [], []
    for scene, st in run.targets.items():
        r, other = scene_rejections(st)
        rejected += r
        notes += other
        for t in st.targets:
            if progress is not None:
                progress(f"{scene} target {t.target_id}")
            checks.append(check_target(scene, t.target_id, t.T_scene_target, t.fit_rmse_m, run.stop_points[scene],
                                       run.circumradius_m, run.config, run.kind, t.apex_sigma_m, t.fit))
    return TargetsCheck(run.run_dir, tuple(checks), tuple(rejected), tuple(notes))
