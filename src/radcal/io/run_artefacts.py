"""The run folder's stage artefacts (docs/formats.md, "Run folder"): written and read back here only.

    RUN/stops/stops.json          per scene: static windows, stops (radar and lidar timestamps)
    RUN/map/maps.json, <scene>.npy  T_scene_lidar, fitness, RMSE per stop; dense map points
    RUN/targets/targets.json      T_scene_target, fit RMSE, stated centre error per scene and target
    RUN/radar/detections.json     per stop and target: detection or the reason for none
    RUN/<stage>/stage.json        the stage's summary, config hash and elapsed time (written last)
    RUN/run.yaml                  the dataset and the RunConfig of the run

Matrices are written unrounded: JSON floats read back exactly, so a resumed run's later stages see
the same bits as the run that wrote them (rounded to 12 decimals, the radar stage's predictions
moved by 1e-13 and the calibration after them by more).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from radcal.io.atomic import write_text_atomic, write_with_atomic
from radcal.io.jsonio import dump_json, load_json, plain
from radcal.types import SceneMap, SceneTargets, Stop, StopsResult, TargetPose

STAGE_FILE = "stage.json"
RUN_YAML = "run.yaml"
STOPS_JSON = "stops.json"
MAPS_JSON = "maps.json"
TARGETS_JSON = "targets.json"
DETECTIONS_JSON = "detections.json"

Detection = dict[str, Any]  # one row of detections.json (see radcal.pipeline's radar stage)


def _mat(T: Any) -> list[list[float]]:
    return np.asarray(T, dtype=float).tolist()


def save_stops(folder: Path, stops: dict[str, StopsResult]) -> None:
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
    dump_json(folder / STOPS_JSON, doc)


def load_stops(folder: Path) -> dict[str, StopsResult]:
    doc = load_json(folder / STOPS_JSON)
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


def save_maps(folder: Path, maps: dict[str, SceneMap]) -> None:
    doc = {}
    for scene, m in maps.items():
        write_with_atomic(folder / f"{scene}.npy", lambda tmp, m=m: _save_npy(tmp, m.points))  # type: ignore[misc]  # mypy cannot infer a lambda with a default argument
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
    dump_json(folder / MAPS_JSON, doc)


def _scene_map(folder: Path, scene: str, d: dict[str, Any]) -> SceneMap:
    points = np.load(folder / f"{scene}.npy")
    T = np.asarray(d["T_scene_lidar"], dtype=float).reshape(-1, 4, 4)
    return SceneMap(scene, tuple(d["stop_index"]), T, np.asarray(d["fitness"]), np.asarray(d["rmse_m"]),
                    points, tuple(d["dropped"]), (), d.get("icp_backend", ""))  # fmt: skip


def load_maps(folder: Path, scenes: list[str] | None = None) -> dict[str, SceneMap]:
    """The maps of maps.json (edges are not read back: only the report of the run that made them
    uses them); `scenes` limits them to those scenes (a missing one is left out)."""
    doc = load_json(folder / MAPS_JSON)
    names = list(doc) if scenes is None else [s for s in scenes if s in doc]
    return {scene: _scene_map(folder, scene, doc[scene]) for scene in names}


def save_targets(folder: Path, targets: dict[str, SceneTargets]) -> None:
    doc = {
        scene: {
            "expected": st.expected,
            "candidates": st.candidates,
            "warnings": list(st.warnings),
            "rejected": list(st.rejected),
            "targets": [
                {"target_id": t.target_id, "T_scene_target": _mat(t.T_scene_target), "fit_rmse_m": t.fit_rmse_m, "num_points": t.num_points,
                 "apex_sigma_m": plain(t.apex_sigma_m), "fit": t.fit}
                for t in st.targets
            ],
        }
        for scene, st in targets.items()
    }
    dump_json(folder / TARGETS_JSON, doc)


def load_targets(folder: Path) -> dict[str, SceneTargets]:
    doc = load_json(folder / TARGETS_JSON)
    return {
        scene: SceneTargets(
            scene,
            tuple(_target_pose(scene, t) for t in d["targets"]),
            d["expected"],
            d["candidates"],
            tuple(d["warnings"]),
            tuple(d.get("rejected", ())),  # absent before the targets stage kept it
        )
        for scene, d in doc.items()
    }


def _target_pose(scene: str, t: dict[str, Any]) -> TargetPose:
    # apex_sigma_m: null where the fit states none; it and fit are absent from a targets.json written before session 31
    sigma = t.get("apex_sigma_m")
    return TargetPose(scene, t["target_id"], np.asarray(t["T_scene_target"]), t["fit_rmse_m"], t["num_points"],
                      float("nan") if sigma is None else float(sigma), t.get("fit", ""))


def save_detections(folder: Path, detections: list[Detection]) -> None:
    dump_json(folder / DETECTIONS_JSON, detections)


def load_detections(folder: Path) -> list[Detection]:
    return load_json(folder / DETECTIONS_JSON)


def stage_done(folder: Path) -> bool:
    """Whether a stage folder holds its stage.json (the stage finished; its config may have changed since)."""
    return (folder / STAGE_FILE).is_file()


def write_stage_file(folder: Path, doc: Mapping[str, object]) -> None:
    dump_json(folder / STAGE_FILE, doc)


def read_stage_file(folder: Path) -> dict[str, Any]:
    return load_json(folder / STAGE_FILE)


def stage_config_hash(folder: Path) -> str | None:
    """The config_hash a finished stage recorded in its stage.json; None when missing or unreadable
    (the stage then runs again)."""
    path = folder / STAGE_FILE
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text()).get("config_hash")
    except (OSError, json.JSONDecodeError):
        return None


def write_run_yaml(run_dir: Path, dataset_root: Path, config_doc: Mapping[str, object]) -> None:
    """RUN/run.yaml: the dataset's absolute path and the RunConfig used (as JSON-mode builtins)."""
    import yaml

    doc = {"dataset": str(dataset_root.resolve()), "config": json.loads(json.dumps(config_doc))}
    write_text_atomic(run_dir / RUN_YAML, yaml.safe_dump(doc, sort_keys=False))


def run_dataset(run_dir: Path) -> str | None:
    """The dataset a run folder's run.yaml names (None when it names none)."""
    from radcal.config import read_yaml

    earlier = read_yaml(run_dir / RUN_YAML) or {}
    return earlier.get("dataset")
