"""Front-end accuracy against a simulated dataset's ground truth (what issue 5 is checked by).

The map's scene frame is the first registered stop's lidar frame, not the simulator's scene
frame, so estimated poses are first aligned to the truth by one rigid transform per scene (the
mean of T_true @ inv(T_est) over the stops: rotation by the chordal mean, then translation),
and errors are measured after that. Radar centres are compared with the true projection of the
true target centre through the true extrinsic.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from radcal.geometry import invert_transform, make_transform, rotation_angle_deg, transform_points, wrap_angle
from radcal.reflector import ReflectorKind, symmetric_angle_deg
from radcal.types import GroundTruth

FloatArray = NDArray[np.float64]


def align_scene(T_est: FloatArray, T_true: FloatArray) -> FloatArray:
    """G (4, 4) with G @ T_est[i] ~ T_true[i] over the stops (rotation mean, then translation mean)."""
    G_all = np.einsum("nij,njk->nik", T_true, invert_transform(T_est))
    R = Rotation.from_matrix(G_all[:, :3, :3]).mean().as_matrix()
    t = np.mean(T_true[:, :3, 3] - np.einsum("ij,nj->ni", R, T_est[:, :3, 3]), axis=0)
    return make_transform(R, t)


@dataclass
class FrontendErrors:
    """Errors of every front-end artefact against truth; medians in `summary()`."""

    stops_true: int = 0
    stops_found: int = 0  # true windows holding at least one found stop
    moving_frames_used: int = 0  # lidar sweeps or radar scans of a stop not wholly inside a true window
    pose_err_m: list[float] = field(default_factory=list)
    pose_err_deg: list[float] = field(default_factory=list)
    targets_expected: int = 0
    targets_found: int = 0
    false_targets: int = 0  # found targets over 0.2 m from every true one
    target_err_m: list[float] = field(default_factory=list)
    target_err_deg: list[float] = field(default_factory=list)
    radar_err_range_m: list[float] = field(default_factory=list)
    radar_err_azimuth_deg: list[float] = field(default_factory=list)
    false_associations: int = 0
    observations: int = 0
    notes: list[str] = field(default_factory=list)

    def summary(self) -> dict[str, object]:
        def med(x: list[float]) -> float | None:
            return float(np.median(np.abs(x))) if x else None

        def worst(x: list[float]) -> float | None:
            return float(np.max(np.abs(x))) if x else None

        return {
            "stops_found_fraction": self.stops_found / max(self.stops_true, 1),
            "stops_true": self.stops_true,
            "moving_frames_used": self.moving_frames_used,
            "pose_median_m": med(self.pose_err_m),
            "pose_median_deg": med(self.pose_err_deg),
            "targets_found": self.targets_found,
            "targets_expected": self.targets_expected,
            "target_median_m": med(self.target_err_m),
            "target_median_deg": med(self.target_err_deg),
            "target_worst_m": worst(self.target_err_m),
            "target_worst_deg": worst(self.target_err_deg),
            "false_targets": self.false_targets,
            "radar_median_range_m": med(self.radar_err_range_m),
            "radar_median_azimuth_deg": med(self.radar_err_azimuth_deg),
            "false_association_fraction": self.false_associations / max(self.observations, 1),
            "observations": self.observations,
        }


def check_stops(stops: dict, gt: GroundTruth, out: FrontendErrors, radar_span_us: int = 250_000, lidar_span_us: int = 100_000) -> None:
    for scene, r in stops.items():
        true = gt.static_windows_us.get(scene, [])
        out.stops_true += len(true)
        out.stops_found += sum(any(a <= s.start_us and s.end_us <= b for s in r.stops) for a, b in true)
        for s in r.stops:
            frames = [(t, t + lidar_span_us) for t in s.lidar_timestamps_us] + [(t, t + radar_span_us - 1) for t in s.radar_timestamps_us]
            out.moving_frames_used += sum(not any(a <= f0 and f1 <= b for a, b in true) for f0, f1 in frames)


def _true_pose(gt: GroundTruth, scene: str, stop) -> FloatArray | None:
    poses = gt.T_scene_lidar.get(scene, {})
    for t in stop.lidar_timestamps_us:
        if t in poses:
            return np.asarray(poses[t])
    return None


def check_maps_and_targets(stops: dict, maps: dict, targets: dict | None, gt: GroundTruth, out: FrontendErrors,
                           kind: ReflectorKind = "octahedral") -> dict[str, FloatArray]:  # fmt: skip
    """Pose and target errors; returns the alignment G per scene (true scene <- estimated scene).
    A target's orientation error is taken modulo its plates' symmetries (radcal.reflector.symmetric_angle_deg
    of `kind`): a plate-only pose cannot tell them apart, and the radar sees them alike."""
    G_of: dict[str, FloatArray] = {}
    for scene, m in maps.items():
        by_index = {s.index: s for s in stops[scene].stops}
        est, true = [], []
        for i, T in zip(m.stop_index, m.T_scene_lidar):
            Tt = _true_pose(gt, scene, by_index[i])
            if Tt is not None:
                est.append(T)
                true.append(Tt)
        if not est:
            out.notes.append(f"{scene}: no true lidar pose for any stop")
            continue
        G = align_scene(np.array(est), np.array(true))
        G_of[scene] = G
        for Te, Tt in zip(est, true):
            Ta = G @ Te
            out.pose_err_m.append(float(np.linalg.norm(Ta[:3, 3] - Tt[:3, 3])))
            out.pose_err_deg.append(rotation_angle_deg(Ta[:3, :3], Tt[:3, :3]))
        if targets is None:
            continue
        truth = gt.T_scene_target.get(scene, {})
        out.targets_expected += len(truth)
        for tgt in targets[scene].targets:
            Ta = G @ tgt.T_scene_target
            k = min(truth, key=lambda j: np.linalg.norm(np.asarray(truth[j])[:3, 3] - Ta[:3, 3]))
            Tt = np.asarray(truth[k])
            err = float(np.linalg.norm(Tt[:3, 3] - Ta[:3, 3]))
            if err > 0.2:
                out.notes.append(f"{scene}: target {tgt.target_id} is {err:.2f} m from any true target (a false target)")
                out.false_targets += 1
                continue
            out.targets_found += 1
            out.target_err_m.append(err)
            out.target_err_deg.append(symmetric_angle_deg(Ta[:3, :3], Tt[:3, :3], kind))
    return G_of


def _true_sighting(scene: str, stop_index: int, target_id: int, stops: dict, targets: dict, gt: GroundTruth,
                   G_of: dict[str, FloatArray]) -> tuple[FloatArray, FloatArray, FloatArray] | None:  # fmt: skip
    """(true T_scene_lidar at the stop, the true centre (3,) of the true target nearest the found one
    in the true scene frame, that centre (3,) in the true radar frame), or None without a true pose."""
    stop = next(s for s in stops[scene].stops if s.index == stop_index)
    T_scene_lidar = _true_pose(gt, scene, stop)
    if T_scene_lidar is None or scene not in G_of:
        return None
    est = next(t for t in targets[scene].targets if t.target_id == target_id)
    truth = gt.T_scene_target[scene]
    found = (G_of[scene] @ est.T_scene_target)[:3, 3]
    centre = np.asarray(truth[min(truth, key=lambda q: np.linalg.norm(np.asarray(truth[q])[:3, 3] - found))])[:3, 3]
    p_radar = transform_points(gt.T_radar_lidar @ invert_transform(T_scene_lidar), centre[None])[0]
    return T_scene_lidar, centre, p_radar


def check_radar(problem, stops: dict, maps: dict, targets: dict, gt: GroundTruth, G_of: dict[str, FloatArray], out: FrontendErrors,
                false_range_m: float = 0.3, false_azimuth_deg: float = 1.0) -> None:
    """Radar centres vs the true projection of the true target through the true extrinsic."""
    for k in range(problem.num_observations):
        scene, i, tid = problem.scene[k], int(problem.stop[k]), int(problem.target[k])
        sighting = _true_sighting(scene, i, tid, stops, targets, gt, G_of)
        if sighting is None:
            continue
        _, _, p_radar = sighting
        r_true = float(np.linalg.norm(p_radar))
        az_true = float(np.arctan2(p_radar[1], p_radar[0]))
        dr = float(problem.radar_range_m[k] - r_true)
        daz = float(np.degrees(wrap_angle(problem.radar_azimuth_rad[k] - az_true)))
        out.observations += 1
        if abs(dr) > false_range_m or abs(daz) > false_azimuth_deg:
            out.false_associations += 1
            out.notes.append(f"{scene} stop {i} target {tid}: radar centre {dr:+.2f} m, {daz:+.2f} deg from the truth (false association)")
            continue
        out.radar_err_range_m.append(dr)
        out.radar_err_azimuth_deg.append(daz)


def check_run(run_dir, dataset) -> FrontendErrors:
    """Every front-end check on a run folder of `radcal run` over a simulated dataset."""
    from pathlib import Path

    from radcal.io import run_artefacts as art
    from radcal.io.problem import read_problem

    run_dir = Path(run_dir)
    gt = dataset.ground_truth
    out = FrontendErrors()
    stops = art.load_stops(run_dir / "stops")
    check_stops(stops, gt, out)
    if not art.stage_done(run_dir / "map"):
        return out
    maps = art.load_maps(run_dir / "map")
    targets = art.load_targets(run_dir / "targets") if art.stage_done(run_dir / "targets") else None
    G_of = check_maps_and_targets(stops, maps, targets, gt, out, dataset.config.targets.kind)
    if targets is not None and art.stage_done(run_dir / "radar"):
        check_radar(read_problem(run_dir / "problem"), stops, maps, targets, gt, G_of, out)
    return out


@dataclass
class SightingCheck:
    """The radar stage against the truth, per sighting (one stop and one target found in the map):
    whether the true target lies in the radar's beam and line of sight, and whether a return was found.
    `missed` names the in-beam, visible sightings without a return and the stage's reasons."""

    in_beam_visible: int = 0
    found_in_beam_visible: int = 0
    outside_beam: int = 0
    found_outside_beam: int = 0
    occluded: int = 0
    found_occluded: int = 0
    missed: list[str] = field(default_factory=list)

    def summary(self) -> dict[str, object]:
        return {"in_beam_visible": self.in_beam_visible, "found_in_beam_visible": self.found_in_beam_visible,
                "found_fraction_in_beam_visible": self.found_in_beam_visible / max(self.in_beam_visible, 1),
                "outside_beam": self.outside_beam, "found_outside_beam": self.found_outside_beam,
                "occluded": self.occluded, "found_occluded": self.found_occluded}  # fmt: skip


VisibleFn = Callable[[str, FloatArray, FloatArray], bool]  # (scene, radar origin, target centre) in the true scene frame


def check_sightings(detections: list[dict], stops: dict, targets: dict, gt: GroundTruth, G_of: dict[str, FloatArray],
                    half_beam_rad: float, visible: VisibleFn | None = None) -> SightingCheck:  # fmt: skip
    """Every detections.json row against the truth: the true target centre's elevation in the true
    radar frame against `half_beam_rad` (the declared half beam), and `visible` (the simulator's line
    of sight; None: nothing occludes)."""
    out = SightingCheck()
    for row in detections:
        scene, i, tid = row["scene"], int(row["stop"]), int(row["target"])
        sighting = _true_sighting(scene, i, tid, stops, targets, gt, G_of)
        if sighting is None:
            continue
        T_scene_lidar, centre, p_radar = sighting
        elevation = float(np.arctan2(p_radar[2], np.hypot(p_radar[0], p_radar[1])))
        origin = (T_scene_lidar @ invert_transform(gt.T_radar_lidar))[:3, 3]
        found = "obs_id" in row
        if visible is not None and not visible(scene, origin, centre):
            out.occluded += 1
            out.found_occluded += found
        elif abs(elevation) > half_beam_rad:
            out.outside_beam += 1
            out.found_outside_beam += found
        else:
            out.in_beam_visible += 1
            out.found_in_beam_visible += found
            if not found:
                out.missed.append(f"{scene} stop {i} target {tid}: elevation {np.degrees(elevation):+.2f} deg, range "
                                  f"{np.linalg.norm(p_radar):.1f} m; {'; '.join(row.get('rejected', [])) or 'no candidate'}")
    return out
