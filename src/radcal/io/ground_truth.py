"""ground_truth.yaml of a simulated dataset (dataset format v1, docs/formats.md): the true
T_radar_lidar, and per scene T_scene_target, T_scene_lidar and the static windows."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray
from pydantic import Field

from radcal.config import StrictModel, read_yaml, validate_config
from radcal.errors import ConfigError, DatasetError
from radcal.io.atomic import write_text_atomic
from radcal.types import GroundTruth

GROUND_TRUTH_YAML = "ground_truth.yaml"
GROUND_TRUTH_FORMAT = "radcal-ground-truth/1"


class _SceneTruth(StrictModel):
    T_scene_target: dict[int, list[list[float]]] = Field(default_factory=dict)
    T_scene_lidar: dict[int, list[list[float]]] = Field(default_factory=dict)
    static_windows_us: list[tuple[int, int]] = Field(default_factory=list)


class _GroundTruthFile(StrictModel):
    format: str = GROUND_TRUTH_FORMAT
    T_radar_lidar: list[list[float]]
    T_lidar_imu: list[list[float]] | None = None
    scenes: dict[str, _SceneTruth] = Field(default_factory=dict)


def _matrix(values: Any, what: str, path: Path) -> NDArray[np.float64]:
    T = np.asarray(values, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise DatasetError(f"{what} must be a finite 4x4 matrix, got shape {T.shape}", path)
    return T


def _rows(T: NDArray[np.float64]) -> list[list[float]]:
    return [[float(v) for v in row] for row in np.asarray(T, dtype=np.float64)]


def ground_truth_to_yaml(gt: GroundTruth) -> str:
    """YAML text of a GroundTruth; floats are written in full (repr) so reading gives them back exactly."""
    scenes: dict[str, Any] = {}
    names = sorted(set(gt.T_scene_target) | set(gt.T_scene_lidar) | set(gt.static_windows_us))
    for scene in names:
        scenes[scene] = {
            "T_scene_target": {int(k): _rows(v) for k, v in sorted(gt.T_scene_target.get(scene, {}).items())},
            "T_scene_lidar": {int(k): _rows(v) for k, v in sorted(gt.T_scene_lidar.get(scene, {}).items())},
            "static_windows_us": [[int(a), int(b)] for a, b in gt.static_windows_us.get(scene, [])],
        }
    doc: dict[str, Any] = {"format": GROUND_TRUTH_FORMAT, "T_radar_lidar": _rows(gt.T_radar_lidar)}
    if gt.T_lidar_imu is not None:
        doc["T_lidar_imu"] = _rows(gt.T_lidar_imu)
    doc["scenes"] = scenes
    return yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=200)


def write_ground_truth(path: str | Path, gt: GroundTruth) -> Path:
    return write_text_atomic(path, ground_truth_to_yaml(gt))


def read_ground_truth(path: str | Path) -> GroundTruth:
    """Read ground_truth.yaml; a misspelt key is a ConfigError, a bad matrix a DatasetError, naming the file."""
    path = Path(path)
    doc = validate_config(_GroundTruthFile, read_yaml(path), path)
    if doc.format != GROUND_TRUTH_FORMAT:
        raise ConfigError(f"format is '{doc.format}', expected '{GROUND_TRUTH_FORMAT}'", path)
    T_scene_target: dict[str, dict[int, NDArray[np.float64]]] = {}
    T_scene_lidar: dict[str, dict[int, NDArray[np.float64]]] = {}
    windows: dict[str, list[tuple[int, int]]] = {}
    for scene, truth in doc.scenes.items():
        T_scene_target[scene] = {k: _matrix(v, f"scenes.{scene}.T_scene_target.{k}", path) for k, v in truth.T_scene_target.items()}
        T_scene_lidar[scene] = {k: _matrix(v, f"scenes.{scene}.T_scene_lidar.{k}", path) for k, v in truth.T_scene_lidar.items()}
        windows[scene] = [(int(a), int(b)) for a, b in truth.static_windows_us]
    return GroundTruth(
        T_radar_lidar=_matrix(doc.T_radar_lidar, "T_radar_lidar", path),
        T_scene_target=T_scene_target,
        T_scene_lidar=T_scene_lidar,
        static_windows_us=windows,
        T_lidar_imu=None if doc.T_lidar_imu is None else _matrix(doc.T_lidar_imu, "T_lidar_imu", path),
    )
