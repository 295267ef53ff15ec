"""What each stage of the pipeline computes, from the artefacts before it (no files here: the
run folder's formats belong to radcal.io.run_artefacts, the order of the stages to radcal.pipeline.table)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from radcal.config import RunConfig
from radcal.errors import PipelineError
from radcal.types import (
    CalibrationProblem,
    CalibrationResult,
    RadarScan,
    RadarStageResult,
    SceneMap,
    SceneTargets,
    StopsResult,
)

if TYPE_CHECKING:
    from radcal.io.dataset import Dataset

Progress = Callable[[str, str], None]


def noop(stage: str, text: str) -> None:
    pass


def stage_stops(dataset: Dataset, config: RunConfig, progress: Progress = noop) -> dict[str, StopsResult]:
    """Static stops of every scene (radcal.frontend.stops).

    The scenes are independent: config.stops.jobs worker processes (0: one per core, up to 2) find
    them side by side, each reading its scene's IMU and sweeps, with the same stops as one after
    another (radcal.pipeline.scene_pool).
    """
    from radcal.pipeline.scene_pool import run_per_scene, scene_jobs

    scenes = list(dataset.scenes)
    tasks = [(dataset, s, config) for s in scenes]
    found = run_per_scene(_scene_stops, tasks, scene_jobs(config.stops.jobs, len(tasks)), lambda i: progress("stops", scenes[i]))
    out = dict(zip(scenes, found))
    if not any(r.stops for r in out.values()):
        if all(r.method == "lidar" for r in out.values()):  # no scene has an IMU: the lidar was the only motion information
            raise PipelineError("no static stop found in any scene: there is no IMU (imu.csv) and the lidar never stayed "
                                "still between sweeps (stops.lidar_motion_threshold_m, _deg); record an IMU or stop for longer",
                                dataset.root)
        raise PipelineError("no static stop found in any scene (check the IMU or the stops thresholds)", dataset.root)
    return out


def _scene_stops(dataset: Any, scene: str, config: RunConfig) -> StopsResult:
    """One scene's stops (in this process or a worker's)."""
    from radcal.frontend.stops import find_stops

    def span(t_us: int) -> tuple[int, int]:
        t = dataset.load_radar(scene, t_us).timestamps_us
        return int(t.min()), int(t.max())

    return find_stops(scene, dataset.load_imu(scene), dataset.radar_timestamps(scene), span, dataset.lidar_timestamps(scene),
                      lambda t: dataset.load_lidar(scene, t), config.stops)  # fmt: skip


def _middle(values: tuple[int, ...]) -> int:
    return values[len(values) // 2]


def stage_map(dataset: Dataset, stops: dict[str, StopsResult], config: RunConfig, progress: Progress = noop) -> dict[str, SceneMap]:
    """One registered map per scene (radcal.frontend.registration); each stop uses its middle sweep.

    The scenes are independent: config.map.jobs worker processes (0: one per core, up to 2) build
    them side by side, each loading its scene's sweeps, with the same maps as one after another
    (radcal.pipeline.scene_pool). Progress is per scene, as it is begun or waited for.
    """
    from radcal.pipeline.scene_pool import run_per_scene, scene_jobs

    scenes = [s for s, r in stops.items() if r.stops]
    # what a worker needs: the dataset to reopen (its folder and dataset.yaml, no sweep), each stop's middle sweep time
    tasks = [(dataset, s, {p.index: _middle(p.lidar_timestamps_us) for p in stops[s].stops}, config) for s in scenes]
    maps = run_per_scene(_scene_map, tasks, scene_jobs(config.map.jobs, len(tasks)), lambda i: progress("map", scenes[i]))
    return dict(zip(scenes, maps))


def _scene_map(dataset: Any, scene: str, sweep_times: dict[int, int], config: RunConfig) -> SceneMap:
    """One scene's map (in this process or a worker's): its stops' sweeps are read here, one at a time."""
    from radcal.frontend.registration import build_scene_map

    return build_scene_map(scene, list(sweep_times), lambda i: dataset.load_lidar(scene, sweep_times[i]).xyz, config.map)


def stage_targets(dataset: Dataset, stops: dict[str, StopsResult], maps: dict[str, SceneMap], config: RunConfig,
                  progress: Progress = noop) -> dict[str, SceneTargets]:  # fmt: skip
    """Reflectors of every scene (radcal.frontend.targets), fitted on all static sweeps of its stops.

    The scenes are independent: config.targets.jobs worker processes (0: one per core, up to 2)
    fit them side by side, each loading its scene's sweeps, with the same targets as one after
    another (radcal.pipeline.scene_pool). Open3D (ground RANSAC, DBSCAN, the fit's ICP) runs on
    config.map.num_threads threads, like the map: one (the default) makes the targets the same
    run after run (radcal.frontend.registration).
    """
    from radcal.frontend.registration import open3d_threads
    from radcal.frontend.target_model import reflector_model
    from radcal.frontend.target_template import refine_scene_targets
    from radcal.pipeline.scene_pool import run_per_scene, scene_jobs

    model = reflector_model(dataset.config.targets, dataset.root)  # a bad body mesh fails here, before any scene
    scenes = list(maps)
    # what a worker needs: the dataset to reopen (its folder and dataset.yaml, no sweep), the map, the stops' sweep times
    tasks = [(dataset, s, maps[s], {p.index: p.lidar_timestamps_us for p in stops[s].stops}, model, config) for s in scenes]
    found = run_per_scene(_scene_targets, tasks, scene_jobs(config.targets.jobs, len(tasks)),
                          lambda i: progress("targets", scenes[i]))
    # The template pass needs every scene's targets at once (radcal.frontend.target_template); the fit
    # inputs come back from the workers beside each SceneTargets and are not kept.
    with open3d_threads(config.map.num_threads):  # its plate fits segment planes as find_targets' do
        refined = refine_scene_targets([f[0] for f in found], [f[1] for f in found], dataset.config.targets.circumradius_m,
                                       config.targets, model.kind)  # fmt: skip
    out = dict(zip(scenes, refined))
    if not any(st.targets for st in out.values()):
        raise PipelineError("no target found in any scene map (check targets.circumradius_m and the targets gates)", dataset.root)
    return out


def _scene_targets(dataset: Any, scene: str, m: SceneMap, sweep_times: dict[int, tuple[int, ...]], model: Any,
                   config: RunConfig) -> tuple[SceneTargets, tuple[Any, ...]]:  # fmt: skip
    """One scene's targets (in this process or a worker's), with each target's fit inputs
    (radcal.frontend.target_template.Sighting; empty where no template pass runs): its sweeps are read
    here, one at a time."""
    from radcal.frontend.registration import open3d_threads
    from radcal.frontend.target_template import template_pass_runs
    from radcal.frontend.targets import find_targets_with_inputs
    from radcal.geometry import transform_points

    def sweeps() -> Iterator[tuple[np.ndarray, np.ndarray]]:
        for i, T in zip(m.stop_index, m.T_scene_lidar):
            for t_us in sweep_times[i]:
                yield transform_points(T, dataset.load_lidar(scene, t_us).xyz), T[:3, 3]  # points, sensor origin

    spec = dataset.config.targets
    with open3d_threads(config.map.num_threads):
        found, inputs = find_targets_with_inputs(scene, m.points.astype(np.float64), sweeps(), spec.circumradius_m, spec.count,
                                                 config.targets, model=model)  # fmt: skip
    return found, inputs if template_pass_runs(config.targets) else ()


class _Sightings:
    """What the radar stage gathers: a detections.json row per sighting, the observations, their samples."""

    def __init__(self) -> None:
        self.rows: list[dict[str, Any]] = []
        self.obs: list[dict[str, Any]] = []
        self.samples_xyz: list[np.ndarray] = []
        self.samples_e: list[np.ndarray] = []
        self.samples_obs: list[np.ndarray] = []
        self.azimuths_per_turn: int | None = None  # of the scans the samples come from


def stage_radar(dataset: Dataset, stops: dict[str, StopsResult], maps: dict[str, SceneMap], targets: dict[str, SceneTargets],
                config: RunConfig, progress: Progress = noop) -> RadarStageResult:  # fmt: skip
    """Per stop and target: the radar return near the predicted position, and the cells around it."""
    from radcal.geometry import invert_transform

    T_guess = dataset.config.initial_guess.as_matrix()
    seen = _Sightings()
    for scene, m in maps.items():
        by_index = {s.index: s for s in stops[scene].stops}
        for i, T_scene_lidar in zip(m.stop_index, m.T_scene_lidar):
            progress("radar", f"{scene} stop {i}")
            scans = [dataset.load_radar(scene, t) for t in by_index[i].radar_timestamps_us]
            T_lidar_scene = invert_transform(T_scene_lidar)
            for tgt in targets[scene].targets:
                _sight(seen, scene, i, tgt.target_id, T_lidar_scene @ tgt.T_scene_target, scans, T_guess, config,
                       np.radians(dataset.config.radar.azimuth_beamwidth_deg))  # fmt: skip
    if not seen.obs:
        raise PipelineError("no radar return found for any target (check initial_guess and the radar thresholds)", dataset.root)
    return RadarStageResult(_problem(dataset, seen, T_guess), seen.rows)


def _sight(seen: _Sightings, scene: str, stop: int, target: int, T_lidar_target: np.ndarray, scans: list[RadarScan],
           T_guess: np.ndarray, config: RunConfig, azimuth_beamwidth_rad: float) -> None:  # fmt: skip
    """One target at one stop: its detections.json row and, when the radar sees it, its observation and samples."""
    from radcal.frontend.radar_detect import RadarReturn, detect_in_scans, predict_polar
    from radcal.frontend.sampling import cells_near
    from radcal.io.scan_grid import scan_azimuths_per_turn

    r_pred, az_pred, el_pred = predict_polar(T_guess, T_lidar_target)
    found, agree, rejected = detect_in_scans(scans, r_pred, az_pred, config.radar, azimuth_beamwidth_rad)
    row = {"scene": scene, "stop": stop, "target": target, "predicted_range_m": r_pred,
           "predicted_azimuth_rad": az_pred, "predicted_elevation_rad": el_pred,
           "scans": len(scans), "scans_used": len(agree),
           "rejected": [f"{x.reason}: {x.detail}" for x in rejected]}  # fmt: skip
    if isinstance(found, RadarReturn):
        k = len(seen.obs)
        row.update(obs_id=k, range_m=found.range_m, azimuth_rad=found.azimuth_rad, snr_db=found.snr_db, peak_value=found.peak_value)
        seen.obs.append({"scene": scene, "stop": stop, "target": target, "T": T_lidar_target, "r": found.range_m, "az": found.azimuth_rad})
        # Samples from the strongest scan alone: scans of a stop are repeats, not new cells.
        scan = _scan_of(scans, max(agree, key=lambda f: f.snr_db))
        seen.azimuths_per_turn = seen.azimuths_per_turn or scan_azimuths_per_turn(scan.encoder, scan.encoder_size)
        xyz, e = cells_near(scan, found.range_m, found.azimuth_rad, config.radar.sample_radius_m)
        seen.samples_xyz.append(xyz)
        seen.samples_e.append(e)
        seen.samples_obs.append(np.full(len(e), k, dtype=np.int64))
    seen.rows.append(row)


def _problem(dataset: Any, seen: _Sightings, T_guess: np.ndarray) -> CalibrationProblem:
    dcfg, obs, gt = dataset.config, seen.obs, dataset.ground_truth
    return CalibrationProblem(
        obs_id=np.arange(len(obs), dtype=np.int64),
        scene=tuple(o["scene"] for o in obs),
        stop=np.array([o["stop"] for o in obs], dtype=np.int64),
        target=np.array([o["target"] for o in obs], dtype=np.int64),
        T_lidar_target=np.stack([o["T"] for o in obs]),
        radar_range_m=np.array([o["r"] for o in obs]),
        radar_azimuth_rad=np.array([o["az"] for o in obs]),
        T_radar_lidar_initial=T_guess,
        circumradius_m=dcfg.targets.circumradius_m,
        elevation_beamwidth_deg=dcfg.radar.elevation_beamwidth_deg,
        azimuth_beamwidth_deg=dcfg.radar.azimuth_beamwidth_deg,
        range_resolution_m=dcfg.radar.range_resolution_m,
        azimuths_per_turn=seen.azimuths_per_turn,
        sample_obs_index=np.concatenate(seen.samples_obs),
        sample_xyz_radar=np.concatenate(seen.samples_xyz),
        sample_energy=np.concatenate(seen.samples_e),
        T_radar_lidar_true=None if gt is None else gt.T_radar_lidar,
        metadata={"source": "radcal run", "dataset": str(dataset.root)},
    )


def unseen_targets(detections: list[dict[str, Any]]) -> list[str]:
    """A warning for every target the lidar found that the radar never sees (no usable return at
    any stop): its observations are missing, and the reason of its first rejection says where to look."""
    seen: dict[tuple[str, int], list[dict[str, Any]]] = {}
    for row in detections:
        seen.setdefault((row["scene"], int(row["target"])), []).append(row)
    out = []
    for (scene, target), rows in seen.items():
        if any("obs_id" in r for r in rows):
            continue
        why = next((r["rejected"][0] for r in rows if r.get("rejected")), "no return near the predicted position")
        out.append(f"radar: {scene} target {target} is never seen by the radar (no usable return at any of its "
                   f"{len(rows)} stops; first: {why}); check that it is inside the radar's range and elevation beam, "
                   "not hidden from the radar, and the initial guess")
    return out


def _scan_of(scans: list[RadarScan], ret: Any) -> RadarScan:
    """The scan a return came from: the one whose peak cell holds the return's peak value."""
    for s in scans:
        if float(s.power[ret.row, ret.bin]) == ret.peak_value:
            return s
    return scans[0]


def stage_calibrate(problem: CalibrationProblem, config: RunConfig, progress: Progress = noop) -> CalibrationResult:
    """The calibration of the problem (radcal.calib.calibrate with the run's calib section); when
    the run's config names a `monte_carlo` section, through calibrate_with_uncertainty, as `radcal
    calibrate` does (commands/calibrate.py's rule: RunConfig's default of 100 runs alone runs none,
    so a run without the section writes what it always did)."""
    from radcal.calib import calibrate, calibrate_with_uncertainty

    progress("calibrate", f"{config.calib.loss}, {problem.num_observations} observations")
    if "monte_carlo" in config.model_fields_set and config.monte_carlo.runs > 0:
        return calibrate_with_uncertainty(problem, config.calib, config.monte_carlo)
    return calibrate(problem, config.calib)


def stage_evaluate(run_dir: Path, config: RunConfig, progress: Progress = noop) -> Path:
    """The HTML report of the run (radcal.evaluate.report), with its CSV and JSON tables beside it."""
    from radcal.evaluate.report import build_report, write_report
    from radcal.evaluate.run_folder import load_run

    progress("evaluate", "report")
    inp = load_run(run_dir, title=config.report.title)
    return write_report(build_report(inp), run_dir / "report.html")["html"]
