"""The pipeline: dataset -> stops -> map -> targets -> radar (problem) -> calibrate -> evaluate.

Each stage is a function from the artefacts before it to its own, and each artefact is saved in
the run folder (atomically; a stage's `stage.json` is written last and marks it complete) and can
be loaded back, so a run resumes at the first stage that is missing or whose configuration (or
an upstream one) changed, and `--from STAGE` re-runs from there. Library code: no printing; a
`progress(stage, text)` callback reports what is going on.

Run folder:

    RUN/run.yaml                  dataset path and the RunConfig used
    RUN/stops/stops.json          per scene: static windows, stops (radar and lidar timestamps)
    RUN/map/maps.json, <scene>.npy  T_scene_lidar, fitness, RMSE per stop; dense map points
    RUN/targets/targets.json      T_scene_target per scene and target
    RUN/radar/detections.json     per stop and target: detection or the reason for none
    RUN/problem/                  problem format v1 (radcal calibrate reads it)
    RUN/calibrate/result.json     the CalibrationResult
    RUN/report.html               when radcal.evaluate.report is present
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from radcal.config import RunConfig, dump_config, read_yaml, validate_config
from radcal.errors import OutputExistsError, PipelineError
from radcal.io.atomic import write_text_atomic, write_with_atomic

log = logging.getLogger(__name__)

STAGES: tuple[str, ...] = ("stops", "map", "targets", "radar", "calibrate", "evaluate")
# The config sections each stage depends on (its own and every upstream one).
_SECTIONS: dict[str, tuple[str, ...]] = {
    "stops": ("stops",),
    "map": ("stops", "map"),
    "targets": ("stops", "map", "targets"),
    "radar": ("stops", "map", "targets", "radar"),
    "calibrate": ("stops", "map", "targets", "radar", "calib"),
    "evaluate": ("stops", "map", "targets", "radar", "calib", "report"),
}
STAGE_FILE = "stage.json"
RUN_YAML = "run.yaml"

Progress = Callable[[str, str], None]


def _noop(stage: str, text: str) -> None:
    pass


# --- artefacts -----------------------------------------------------------------------------------


def _mat(T: Any) -> list[list[float]]:
    # Unrounded: JSON floats read back exactly, so a resumed run's later stages see the same bits
    # as the run that wrote them (rounded to 12 decimals, the radar stage's predictions moved by
    # 1e-13 and the calibration after them by more).
    return np.asarray(T, dtype=float).tolist()


def _dump_json(path: Path, doc: Any) -> None:
    write_text_atomic(path, json.dumps(doc, indent=1))


def _load_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise PipelineError(f"cannot read artefact ({exc.__class__.__name__}: {exc}); re-run with --from", path) from None


def save_stops(folder: Path, stops: dict) -> None:
    from dataclasses import asdict

    doc = {
        scene: {
            "method": r.method,
            "windows_us": [list(w) for w in r.windows_us],
            "stops": [asdict(s) for s in r.stops],
            "warnings": list(r.warnings),
            "rejected": list(r.rejected),
        }
        for scene, r in stops.items()
    }
    _dump_json(folder / "stops.json", doc)


def load_stops(folder: Path) -> dict:
    from radcal.frontend.stops import StopsResult
    from radcal.types import Stop

    doc = _load_json(folder / "stops.json")
    out = {}
    for scene, d in doc.items():
        stops = tuple(
            Stop(s["scene"], s["index"], s["start_us"], s["end_us"], tuple(s["radar_timestamps_us"]), tuple(s["lidar_timestamps_us"]))
            for s in d["stops"]
        )
        out[scene] = StopsResult(scene, stops, d["method"], tuple(tuple(w) for w in d["windows_us"]), tuple(d["warnings"]), tuple(d["rejected"]))
    return out


def _save_npy(tmp: Path, array: np.ndarray) -> None:
    with open(tmp, "wb") as f:  # closed (flushed) before write_with_atomic moves it into place
        np.save(f, array)


def save_maps(folder: Path, maps: dict) -> None:
    doc = {}
    for scene, m in maps.items():
        write_with_atomic(folder / f"{scene}.npy", lambda tmp, m=m: _save_npy(tmp, m.points))
        doc[scene] = {
            "stop_index": list(m.stop_index),
            "T_scene_lidar": [_mat(T) for T in m.T_scene_lidar],
            "fitness": [float(x) for x in m.fitness],
            "rmse_m": [float(x) for x in m.rmse_m],
            "dropped": list(m.dropped),
            "icp_backend": m.icp_backend,
            "edges": [
                {"source": e.source, "target": e.target, "fitness": e.fitness, "rmse_m": e.rmse_m, "how": e.how}
                for e in m.edges
            ],
        }
    _dump_json(folder / "maps.json", doc)


def load_maps(folder: Path) -> dict:
    from radcal.frontend.registration import SceneMap

    doc = _load_json(folder / "maps.json")
    out = {}
    for scene, d in doc.items():
        points = np.load(folder / f"{scene}.npy")
        T = np.asarray(d["T_scene_lidar"], dtype=float).reshape(-1, 4, 4)
        out[scene] = SceneMap(scene, tuple(d["stop_index"]), T, np.asarray(d["fitness"]), np.asarray(d["rmse_m"]),
                              points, tuple(d["dropped"]), (), d.get("icp_backend", ""))
    return out


def save_targets(folder: Path, targets: dict) -> None:
    doc = {
        scene: {
            "expected": st.expected,
            "candidates": st.candidates,
            "warnings": list(st.warnings),
            "targets": [
                {"target_id": t.target_id, "T_scene_target": _mat(t.T_scene_target), "fit_rmse_m": t.fit_rmse_m, "num_points": t.num_points}
                for t in st.targets
            ],
        }
        for scene, st in targets.items()
    }
    _dump_json(folder / "targets.json", doc)


def load_targets(folder: Path) -> dict:
    from radcal.frontend.targets import SceneTargets
    from radcal.types import TargetPose

    doc = _load_json(folder / "targets.json")
    return {
        scene: SceneTargets(
            scene,
            tuple(TargetPose(scene, t["target_id"], np.asarray(t["T_scene_target"]), t["fit_rmse_m"], t["num_points"]) for t in d["targets"]),
            d["expected"],
            d["candidates"],
            tuple(d["warnings"]),
        )
        for scene, d in doc.items()
    }


# --- stages --------------------------------------------------------------------------------------


def stage_stops(dataset, config: RunConfig, progress: Progress = _noop) -> dict:
    """Static stops of every scene (radcal.frontend.stops)."""
    from radcal.frontend.stops import find_stops

    out = {}
    for scene in dataset.scenes:
        progress("stops", scene)

        def span(t_us: int, scene: str = scene) -> tuple[int, int]:
            t = dataset.load_radar(scene, t_us).timestamps_us
            return int(t.min()), int(t.max())

        out[scene] = find_stops(
            scene, dataset.load_imu(scene), dataset.radar_timestamps(scene), span,
            dataset.lidar_timestamps(scene), lambda t, scene=scene: dataset.load_lidar(scene, t), config.stops,
        )  # fmt: skip
    if not any(r.stops for r in out.values()):
        if all(r.method == "lidar" for r in out.values()):  # no scene has an IMU: the lidar was the only motion information
            raise PipelineError("no static stop found in any scene: there is no IMU (imu.csv) and the lidar never stayed "
                                "still between sweeps (stops.lidar_motion_threshold_m, _deg); record an IMU or stop for longer",
                                dataset.root)
        raise PipelineError("no static stop found in any scene (check the IMU or the stops thresholds)", dataset.root)
    return out


def _middle(values: tuple[int, ...]) -> int:
    return values[len(values) // 2]


def stage_map(dataset, stops: dict, config: RunConfig, progress: Progress = _noop) -> dict:
    """One registered map per scene (radcal.frontend.registration); each stop uses its middle sweep."""
    from radcal.frontend.registration import build_scene_map

    out = {}
    for scene, r in stops.items():
        if not r.stops:
            continue
        by_index = {s.index: s for s in r.stops}

        def load(i: int, scene: str = scene) -> np.ndarray:
            return dataset.load_lidar(scene, _middle(by_index[i].lidar_timestamps_us)).xyz

        out[scene] = build_scene_map(scene, list(by_index), load, config.map, progress=lambda text: progress("map", text))
    return out


def stage_targets(dataset, stops: dict, maps: dict, config: RunConfig, progress: Progress = _noop) -> dict:
    """Reflectors of every scene (radcal.frontend.targets), fitted on all static sweeps of its stops.

    Open3D (ground RANSAC, DBSCAN, the fit's ICP) runs on config.map.num_threads threads, like the
    map: one (the default) makes the targets the same run after run (radcal.frontend.registration).
    """
    from radcal.frontend.registration import open3d_threads

    with open3d_threads(config.map.num_threads):
        return _find_all_targets(dataset, maps, stops, config, progress)


def _find_all_targets(dataset, maps: dict, stops: dict, config: RunConfig, progress: Progress) -> dict:
    from radcal.frontend.targets import find_targets
    from radcal.geometry import transform_points

    spec = dataset.config.targets
    out = {}
    for scene, m in maps.items():
        progress("targets", scene)
        by_index = {s.index: s for s in stops[scene].stops}

        def sweeps(scene: str = scene, m=m, by_index=by_index):
            for i, T in zip(m.stop_index, m.T_scene_lidar):
                for t_us in by_index[i].lidar_timestamps_us:
                    yield transform_points(T, dataset.load_lidar(scene, t_us).xyz), T[:3, 3]  # points, sensor origin

        out[scene] = find_targets(scene, m.points.astype(np.float64), sweeps(), spec.circumradius_m, spec.count, config.targets)
    if not any(st.targets for st in out.values()):
        raise PipelineError("no target found in any scene map (check targets.circumradius_m and the targets gates)", dataset.root)
    return out


@dataclass
class RadarStageResult:
    problem: Any  # CalibrationProblem
    detections: list[dict[str, Any]] = field(default_factory=list)


def stage_radar(dataset, stops: dict, maps: dict, targets: dict, config: RunConfig, progress: Progress = _noop) -> RadarStageResult:
    """Per stop and target: the radar return near the predicted position, and the cells around it."""
    from radcal.frontend.radar_detect import RadarReturn, detect_in_scans, predict_polar
    from radcal.frontend.sampling import cells_near
    from radcal.geometry import invert_transform
    from radcal.types import CalibrationProblem

    dcfg = dataset.config
    T_guess = dcfg.initial_guess.as_matrix()
    rows: list[dict[str, Any]] = []
    obs: list[dict[str, Any]] = []
    samples_xyz, samples_e, samples_obs = [], [], []
    for scene, m in maps.items():
        by_index = {s.index: s for s in stops[scene].stops}
        for i, T_scene_lidar in zip(m.stop_index, m.T_scene_lidar):
            progress("radar", f"{scene} stop {i}")
            scans = [dataset.load_radar(scene, t) for t in by_index[i].radar_timestamps_us]
            T_lidar_scene = invert_transform(T_scene_lidar)
            for tgt in targets[scene].targets:
                T_lidar_target = T_lidar_scene @ tgt.T_scene_target
                r_pred, az_pred, el_pred = predict_polar(T_guess, T_lidar_target)
                found, agree, rejected = detect_in_scans(scans, r_pred, az_pred, config.radar)
                row = {"scene": scene, "stop": i, "target": tgt.target_id, "predicted_range_m": r_pred,
                       "predicted_azimuth_rad": az_pred, "predicted_elevation_rad": el_pred,
                       "scans": len(scans), "scans_used": len(agree),
                       "rejected": [f"{x.reason}: {x.detail}" for x in rejected]}  # fmt: skip
                if isinstance(found, RadarReturn):
                    k = len(obs)
                    row.update(obs_id=k, range_m=found.range_m, azimuth_rad=found.azimuth_rad, snr_db=found.snr_db, peak_value=found.peak_value)
                    obs.append({"scene": scene, "stop": i, "target": tgt.target_id, "T": T_lidar_target, "r": found.range_m, "az": found.azimuth_rad})
                    # Samples from the strongest scan alone: scans of a stop are repeats, not new cells.
                    scan = _scan_of(scans, max(agree, key=lambda f: f.snr_db))
                    xyz, e = cells_near(scan, found.range_m, found.azimuth_rad, config.radar.sample_radius_m)
                    samples_xyz.append(xyz)
                    samples_e.append(e)
                    samples_obs.append(np.full(len(e), k, dtype=np.int64))
                rows.append(row)
    if not obs:
        raise PipelineError("no radar return found for any target (check initial_guess and the radar thresholds)", dataset.root)
    gt = dataset.ground_truth
    problem = CalibrationProblem(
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
        sample_obs_index=np.concatenate(samples_obs),
        sample_xyz_radar=np.concatenate(samples_xyz),
        sample_energy=np.concatenate(samples_e),
        T_radar_lidar_true=None if gt is None else gt.T_radar_lidar,
        metadata={"source": "radcal run", "dataset": str(dataset.root)},
    )
    return RadarStageResult(problem, rows)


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


def _scan_of(scans: list, ret) -> Any:
    """The scan a return came from: the one whose peak cell holds the return's peak value."""
    for s in scans:
        if float(s.power[ret.row, ret.bin]) == ret.peak_value:
            return s
    return scans[0]


def stage_calibrate(problem, config: RunConfig, progress: Progress = _noop):
    import radcal.calib as calib

    calibrate = getattr(calib, "calibrate", None)
    if calibrate is None:
        from radcal.calib.optimize import calibrate
    progress("calibrate", f"{config.calib.loss}, {problem.num_observations} observations")
    return calibrate(problem, config.calib)


def save_result(folder: Path, result) -> None:
    try:
        from radcal.calib import write_result  # type: ignore[attr-defined]
    except ImportError:
        from radcal.evaluate.run_folder import result_to_dict

        _dump_json(folder / "result.json", result_to_dict(result))
        return
    write_result(result, folder)


def stage_evaluate(run_dir: Path, config: RunConfig, progress: Progress = _noop) -> Path | None:
    """The HTML report of the run (radcal.evaluate.report), when that module is present."""
    try:
        from radcal.evaluate.report import build_report, write_report
        from radcal.evaluate.run_folder import load_run
    except ImportError:
        log.info("radcal.evaluate.report is not in this build: no report")
        return None
    progress("evaluate", "report")
    inp = load_run(run_dir, title=config.report.title)
    return write_report(build_report(inp), run_dir / "report.html")["html"]


# --- the run -------------------------------------------------------------------------------------


def config_hash(config: RunConfig, stage: str) -> str:
    doc = config.model_dump(mode="json")
    part = {k: doc[k] for k in _SECTIONS[stage]}
    return hashlib.sha256(json.dumps(part, sort_keys=True).encode()).hexdigest()[:16]


def _done(run_dir: Path, stage: str, config: RunConfig) -> bool:
    path = run_dir / stage / STAGE_FILE
    if not path.is_file():
        return False
    try:
        return json.loads(path.read_text()).get("config_hash") == config_hash(config, stage)
    except (OSError, json.JSONDecodeError):
        return False


def _mark_done(run_dir: Path, stage: str, config: RunConfig, elapsed_s: float, summary: dict[str, Any]) -> None:
    _dump_json(run_dir / stage / STAGE_FILE, {**summary, "stage": stage, "config_hash": config_hash(config, stage), "elapsed_s": round(elapsed_s, 3)})


@dataclass
class PipelineResult:
    run_dir: Path
    ran: list[str]  # stages computed in this call
    loaded: list[str]  # stages loaded from the run folder
    summaries: dict[str, dict[str, Any]]
    warnings: list[str]
    result: Any = None  # CalibrationResult when the calibrate stage exists
    report: Path | None = None


def _prepare_run_dir(run_dir: Path, dataset_root: Path, config: RunConfig, force: bool) -> None:
    """A new run folder, or the same dataset's earlier run (resumed); any other folder is refused."""
    import shutil

    run_yaml = run_dir / RUN_YAML
    if run_dir.exists() and any(run_dir.iterdir()):
        if force:
            shutil.rmtree(run_dir)
        elif not run_yaml.is_file():
            raise OutputExistsError("folder holds files but no run.yaml: not a radcal run; pass --force to replace it", run_dir)
        else:
            earlier = read_yaml(run_yaml) or {}
            if Path(str(earlier.get("dataset", ""))).resolve() != dataset_root.resolve():
                raise OutputExistsError(
                    f"this run folder belongs to dataset {earlier.get('dataset')}; pass --force to replace it", run_dir
                )
    run_dir.mkdir(parents=True, exist_ok=True)
    doc = {"dataset": str(dataset_root.resolve()), "config": json.loads(json.dumps(config.model_dump(mode="json")))}
    import yaml

    write_text_atomic(run_yaml, yaml.safe_dump(doc, sort_keys=False))


def load_run_config(path: str | Path) -> RunConfig:
    """A RunConfig from a YAML file (unknown keys are errors naming the file)."""
    return validate_config(RunConfig, read_yaml(path), path)


def run_pipeline(
    dataset_root: str | Path,
    run_dir: str | Path,
    config: RunConfig | None = None,
    *,
    from_stage: str | None = None,
    to_stage: str | None = None,
    force: bool = False,
    progress: Progress | None = None,
    on_stage: Callable[[str, str], None] | None = None,
) -> PipelineResult:
    """Run the stages from the first missing (or `from_stage`) up to `to_stage` (default: all).

    on_stage(stage, "start" | "loaded" | "done") is called around every stage.
    """
    from radcal.io.dataset import open_dataset
    from radcal.io.problem import read_problem, write_problem

    config = config or RunConfig()
    progress = progress or _noop
    on_stage = on_stage or (lambda stage, what: None)
    for name, value in (("--from", from_stage), ("--to", to_stage)):
        if value is not None and value not in STAGES:
            raise PipelineError(f"{name} {value}: no such stage (stages: {', '.join(STAGES)})")
    run_dir = Path(run_dir)
    dataset_root = Path(dataset_root)
    dataset = open_dataset(dataset_root)
    _prepare_run_dir(run_dir, dataset_root, config, force)
    last = STAGES.index(to_stage) if to_stage else len(STAGES) - 1
    first_forced = STAGES.index(from_stage) if from_stage else len(STAGES)
    res = PipelineResult(run_dir, [], [], {}, [])
    art: dict[str, Any] = {}
    stale = False  # once a stage runs, every later stage runs too
    for k, stage in enumerate(STAGES[: last + 1]):
        folder = run_dir / stage
        if not stale and k < first_forced and _done(run_dir, stage, config):
            on_stage(stage, "loaded")
            art[stage] = _load_stage(stage, run_dir, read_problem)
            res.loaded.append(stage)
            res.summaries[stage] = _load_json(folder / STAGE_FILE)
            continue
        stale = True
        on_stage(stage, "start")
        t0 = time.perf_counter()
        (folder / STAGE_FILE).unlink(missing_ok=True)
        _remove_temporaries(folder)
        summary = _run_stage(stage, dataset, run_dir, art, config, progress, write_problem)
        if summary is None:  # the stage's module is not in this build
            on_stage(stage, "skipped")
            break
        summary["elapsed_s"] = round(time.perf_counter() - t0, 3)
        _mark_done(run_dir, stage, config, summary["elapsed_s"], summary)
        res.summaries[stage] = summary
        res.warnings += summary.get("warnings", [])
        res.ran.append(stage)
        on_stage(stage, "done")
    res.result = art.get("calibrate")
    res.report = art.get("evaluate")
    return res


def _remove_temporaries(folder: Path) -> None:
    """Temporary files of radcal.io.atomic that a killed run left in a stage folder (never renamed
    into place, so never an artefact): removed before the stage runs again."""
    if folder.is_dir():
        for tmp in folder.glob(".*.tmp"):
            tmp.unlink(missing_ok=True)


def _load_stage(stage: str, run_dir: Path, read_problem) -> Any:
    folder = run_dir / stage
    if stage == "stops":
        return load_stops(folder)
    if stage == "map":
        return load_maps(folder)
    if stage == "targets":
        return load_targets(folder)
    if stage == "radar":
        return RadarStageResult(read_problem(run_dir / "problem"), _load_json(folder / "detections.json"))
    if stage == "calibrate":
        from radcal.evaluate.run_folder import read_results_json

        return next(iter(read_results_json(folder / "result.json").values()))
    return run_dir / "report.html"


def _run_stage(stage: str, dataset, run_dir: Path, art: dict, config: RunConfig, progress: Progress, write_problem) -> dict | None:
    folder = run_dir / stage
    folder.mkdir(parents=True, exist_ok=True)
    if stage == "stops":
        art[stage] = r = stage_stops(dataset, config, progress)
        save_stops(folder, r)
        # Windows without a whole scan are routine (a recording keeps only the data around its stops).
        warnings = [w for x in r.values() for w in (*x.warnings, *(j for j in x.rejected if "moved" in j))]
        return {"stops": {s: len(x.stops) for s, x in r.items()}, "method": {s: x.method for s, x in r.items()}, "warnings": warnings}
    if stage == "map":
        art[stage] = m = stage_map(dataset, art["stops"], config, progress)
        save_maps(folder, m)
        return {
            "registered": {s: len(x.stop_index) for s, x in m.items()},
            "median_fitness": {s: float(np.nanmedian(x.fitness)) for s, x in m.items()},
            "warnings": [w for x in m.values() for w in x.dropped],
        }
    if stage == "targets":
        art[stage] = t = stage_targets(dataset, art["stops"], art["map"], config, progress)
        save_targets(folder, t)
        return {"found": {s: len(x.targets) for s, x in t.items()}, "expected": dataset.config.targets.count,
                "warnings": [w for x in t.values() for w in x.warnings]}  # fmt: skip
    if stage == "radar":
        art[stage] = r = stage_radar(dataset, art["stops"], art["map"], art["targets"], config, progress)
        write_problem(r.problem, run_dir / "problem", force=True)
        # Calibrate the problem as written, not the one in memory: the files carry T_lidar_target
        # as a quaternion and the initial guess as xyz/rpy, which read back a few ulps off, and a
        # resumed run (--from calibrate) or `radcal calibrate RUN/problem` starts from the files.
        # Measured on the quick preset: 4e-11 m between the two calibrations otherwise.
        from radcal.io.problem import read_problem

        r.problem = read_problem(run_dir / "problem")
        _dump_json(folder / "detections.json", r.detections)
        n = len(r.detections)
        return {"observations": r.problem.num_observations, "candidates": n, "samples": int(len(r.problem.sample_energy)),
                "warnings": ([f"radar: {n - r.problem.num_observations} of {n} target sightings without a usable return"]
                             if r.problem.num_observations < n else []) + unseen_targets(r.detections)}  # fmt: skip
    if stage == "calibrate":
        try:
            import radcal.calib.optimize  # noqa: F401
        except ImportError:
            return None
        art[stage] = result = stage_calibrate(art["radar"].problem, config, progress)
        save_result(folder, result)
        from radcal.geometry import transform_to_xyz_rpy

        xyz, rpy = transform_to_xyz_rpy(result.T_radar_lidar)
        return {"loss": result.loss, "xyz_m": xyz.tolist(), "rpy_deg": rpy.tolist(), "warnings": list(result.warnings)}
    if stage == "evaluate":
        try:
            import radcal.evaluate.report  # noqa: F401
        except ImportError:
            return None
        art[stage] = path = stage_evaluate(run_dir, config, progress)
        return {"report": str(path)}
    raise AssertionError(stage)
