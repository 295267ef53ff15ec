"""Dataset format v1 (docs/formats.md): write a dataset folder, and open one lazily.

```
DATASET/
  dataset.yaml          format: radcal-dataset/1 (radcal.config.DatasetConfig)
  ground_truth.yaml     optional: format: radcal-ground-truth/1 (see GROUND_TRUTH_FORMAT)
  SCENE/radar/<t_us>.png, SCENE/lidar/<t_us>.bin (.pcd .ply .npy .csv), SCENE/imu.csv
```

Opening reads dataset.yaml and checks each scene's folders; the timestamps of a scene are
indexed from file names when first asked for, and frames load on demand, so a dataset of
hundreds of full-size frames opens at once. The writer writes every file atomically and
dataset.yaml last, so a folder with a dataset.yaml is a complete dataset.
"""

from __future__ import annotations

import difflib
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from radcal.config import (
    DatasetConfig,
    dump_config,
    read_yaml,
    validate_config,
)
from radcal.errors import ConfigError, DatasetError, SensorFileError
from radcal.io.atomic import prepare_output_dir, write_bytes_atomic, write_text_atomic
from radcal.io.ground_truth import (  # noqa: F401  (re-exported: the dataset's ground_truth.yaml)
    GROUND_TRUTH_FORMAT,
    GROUND_TRUTH_YAML,
    ground_truth_to_yaml,
    read_ground_truth,
    write_ground_truth,
)
from radcal.io.imu_csv import IMU_COLUMNS, imu_to_csv, read_imu_csv, write_imu_csv  # noqa: F401  (public here before the split)
from radcal.io.lidar_files import LIDAR_SUFFIXES, read_lidar, write_lidar_bin
from radcal.io.radar_png import (
    decode_radar_png,
    encode_radar_png,
    encode_radiate_png,
    read_radiate_png,
)
from radcal.types import GroundTruth, ImuData, LidarFrame, RadarScan

DATASET_YAML = "dataset.yaml"
_STAMP = re.compile(r"(\d+)")


# --- reading a dataset ------------------------------------------------------------------------


@dataclass
class _SceneIndex:
    radar: dict[int, Path] = field(default_factory=dict)
    lidar: dict[int, Path] = field(default_factory=dict)


def _index_folder(folder: Path, suffixes: tuple[str, ...], what: str) -> dict[int, Path]:
    """{t_us: path} of `<t_us>.<suffix>` files, from names alone (no file is opened)."""
    index: dict[int, Path] = {}
    with os.scandir(folder) as entries:
        for entry in entries:
            name = entry.name
            if name.startswith("."):  # hidden, or an atomic write in progress
                continue
            stem, dot, suffix = name.partition(".")
            if ("." + suffix.lower()) not in suffixes or not _STAMP.fullmatch(stem):
                raise DatasetError(
                    f"unexpected file in {what} folder; expected <timestamp_us>{'/'.join(suffixes)}", folder / name
                )
            t_us = int(stem)
            if t_us in index:
                raise DatasetError(f"two {what} files for timestamp {t_us}: {index[t_us].name} and {name}", folder)
            index[t_us] = folder / name
    return index


def _nearest_note(index: dict[int, Path], t_us: int) -> str:
    if not index:
        return " (there is none)"
    stamps = np.fromiter(index.keys(), dtype=np.int64)
    nearest = int(stamps[np.argmin(np.abs(stamps - t_us))])
    return f" (nearest: {nearest})"


class Dataset:
    """A dataset folder opened lazily. Use open_dataset(root)."""

    def __init__(self, root: Path, config: DatasetConfig, scenes: tuple[str, ...]) -> None:
        self.root = root
        self.config = config
        self.scenes = scenes
        self._index: dict[str, _SceneIndex] = {}
        self._ground_truth: GroundTruth | None = None
        self._ground_truth_read = False

    def __repr__(self) -> str:
        return f"Dataset({str(self.root)!r}, scenes={list(self.scenes)})"

    # -- index ---------------------------------------------------------------------------------

    def _scene(self, scene: str) -> _SceneIndex:
        if scene not in self.scenes:
            close = difflib.get_close_matches(scene, self.scenes, n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else f" (scenes: {', '.join(self.scenes)})"
            raise DatasetError(f"no scene '{scene}'{hint}", self.root)
        if scene not in self._index:
            folder = self.root / scene
            self._index[scene] = _SceneIndex(
                radar=_index_folder(folder / "radar", (".png",), "radar"),
                lidar=_index_folder(folder / "lidar", LIDAR_SUFFIXES, "lidar"),
            )
        return self._index[scene]

    def radar_timestamps(self, scene: str) -> NDArray[np.int64]:
        """(S,) sorted timestamps (us) of the scene's radar scans."""
        return np.array(sorted(self._scene(scene).radar), dtype=np.int64)

    def lidar_timestamps(self, scene: str) -> NDArray[np.int64]:
        """(S,) sorted timestamps (us) of the scene's lidar frames."""
        return np.array(sorted(self._scene(scene).lidar), dtype=np.int64)

    def radar_path(self, scene: str, t_us: int) -> Path:
        index = self._scene(scene).radar
        if int(t_us) not in index:
            raise DatasetError(f"no radar scan at {int(t_us)} us in scene '{scene}'{_nearest_note(index, int(t_us))}", self.root / scene / "radar")
        return index[int(t_us)]

    def lidar_path(self, scene: str, t_us: int) -> Path:
        index = self._scene(scene).lidar
        if int(t_us) not in index:
            raise DatasetError(f"no lidar frame at {int(t_us)} us in scene '{scene}'{_nearest_note(index, int(t_us))}", self.root / scene / "lidar")
        return index[int(t_us)]

    # -- loading -------------------------------------------------------------------------------

    def load_radar(self, scene: str, t_us: int) -> RadarScan:
        path = self.radar_path(scene, t_us)
        radar = self.config.radar
        if radar.layout == "radiate":
            scan = read_radiate_png(
                path,
                radar.range_resolution_m,
                timestamp_us=int(t_us),
                range_offset_m=radar.range_offset_m,
                encoder_size=radar.encoder_size,
                azimuth_direction=radar.azimuth_direction,
            )
            if scan.num_azimuths != radar.num_azimuths:
                raise SensorFileError(
                    f"RADIATE scan has {scan.num_azimuths} azimuth columns, dataset.yaml radar.num_azimuths says {radar.num_azimuths}",
                    path,
                )
            return scan
        return decode_radar_png(
            path,
            range_resolution_m=radar.range_resolution_m,
            range_offset_m=radar.range_offset_m,
            encoder_size=radar.encoder_size,
            azimuth_direction=radar.azimuth_direction,
        )

    def load_lidar(self, scene: str, t_us: int) -> LidarFrame:
        lidar = self.config.lidar
        return read_lidar(self.lidar_path(scene, t_us), fields=lidar.fields, timestamp_us=int(t_us),
                          check_plausibility=lidar.check_plausibility)

    def imu_path(self, scene: str) -> Path | None:
        self._scene(scene)
        if self.config.imu is None:
            return None
        path = self.root / scene / self.config.imu.file
        return path if path.is_file() else None

    def load_imu(self, scene: str) -> ImuData | None:
        """The scene's IMU samples, or None when the dataset has none for it."""
        path = self.imu_path(scene)
        return None if path is None else read_imu_csv(path)

    @property
    def ground_truth(self) -> GroundTruth | None:
        """ground_truth.yaml when present (simulated data), else None; read on first use."""
        if not self._ground_truth_read:
            path = self.root / GROUND_TRUTH_YAML
            self._ground_truth = read_ground_truth(path) if path.is_file() else None
            self._ground_truth_read = True
        return self._ground_truth

    @property
    def has_ground_truth(self) -> bool:
        return (self.root / GROUND_TRUTH_YAML).is_file()


REQUIRED_KEYS: dict[tuple[str, str], str] = {
    ("radar", "range_resolution_m"): "metres per range bin of your radar",
    ("targets", "circumradius_m"): "centre-to-tip distance of your reflector, docs/target.md",
    ("initial_guess", "xyz_m"): "T_radar_lidar's translation from a tape measure or CAD",
    ("initial_guess", "rpy_deg"): "T_radar_lidar's roll, pitch, yaw from a tape measure or CAD",
}
"""dataset.yaml keys without a safe default: the models give them values (the simulator's and a
Navtech CTS350-X's) for code that builds a config, but a user's dataset that left one out would be
calibrated silently wrong (a wrong bin size scales every range)."""


def _check_required_keys(raw: object, path: Path) -> None:
    doc = raw if isinstance(raw, dict) else {}
    if "format" not in doc:
        raise ConfigError("missing required key 'format' (the first line must be format: radcal-dataset/1)", path)
    for (section, key), what in REQUIRED_KEYS.items():
        block = doc.get(section)
        if not isinstance(block, dict) or key not in block:
            raise ConfigError(f"missing required key '{section}.{key}' ({what}; no default is safe)", path)


def check_finite_config(doc: object, path: str | Path | None) -> None:
    """A NaN or infinite number anywhere in dataset.yaml's keys is a ConfigError naming its key
    (pydantic lets NaN through every unbounded float: a NaN initial guess would fail 6 s later, misleadingly)."""
    from radcal.io.plausibility import non_finite_key

    bad = non_finite_key(doc)
    if bad is not None:
        raise ConfigError(f"'{bad[0]}' is {bad[1]}: every number must be finite", path)


def check_initial_guess(config: DatasetConfig, path: str | Path | None) -> None:
    """A lever arm beyond 100 m or an angle beyond one turn is a ConfigError (metres and degrees expected)."""
    from radcal.io.plausibility import extrinsic_problem

    problem = extrinsic_problem("initial_guess", config.initial_guess.xyz_m, config.initial_guess.rpy_deg)
    if problem is not None:
        raise ConfigError(problem, path)


def open_dataset(root: str | Path) -> Dataset:
    """Open a dataset folder of format v1: reads dataset.yaml and checks the scene folders only.

    Raises DatasetError (missing folder or dataset.yaml, a scene without radar/ or lidar/) or
    ConfigError (a misspelt or invalid key in dataset.yaml, or a missing required one), naming the file.
    """
    root = Path(root)
    if not root.exists():
        raise DatasetError("dataset folder not found", root)
    if not root.is_dir():
        raise DatasetError("not a dataset folder (it is a file)", root)
    config_path = root / DATASET_YAML
    if not config_path.is_file():
        raise DatasetError(f"no {DATASET_YAML} here: not a radcal dataset folder (format radcal-dataset/1)", root)
    raw = read_yaml(config_path)
    check_finite_config(raw, config_path)  # before the bounds: pydantic's words for a NaN mislead
    config = validate_config(DatasetConfig, raw, config_path)
    _check_required_keys(raw, config_path)
    check_finite_config(config.model_dump(), config_path)
    check_initial_guess(config, config_path)
    mesh = config.targets.body_mesh
    if mesh is not None and not (root / mesh.file).is_file():
        raise ConfigError(f"targets.body_mesh.file '{mesh.file}' not found in the dataset folder", config_path)
    if config.scenes is not None:
        scenes = tuple(config.scenes)
        for scene in scenes:
            if not (root / scene).is_dir():
                raise DatasetError(f"scene '{scene}' listed in {DATASET_YAML} has no folder", root / scene)
    else:
        scenes = tuple(sorted(e.name for e in os.scandir(root) if e.is_dir() and not e.name.startswith(".")))
    if not scenes:
        raise DatasetError("dataset has no scene folder", root)
    for scene in scenes:
        for sensor in ("radar", "lidar"):
            if not (root / scene / sensor).is_dir():
                raise DatasetError(f"scene '{scene}' has no {sensor}/ folder", root / scene)
    return Dataset(root, config, scenes)


# --- writing a dataset ------------------------------------------------------------------------


class DatasetWriter:
    """Write a dataset folder frame by frame; close() writes ground_truth.yaml then dataset.yaml.

    Refuses a non-empty `root` unless force. Frames are written atomically as they come, named
    by their timestamp (a radar scan by its first azimuth's time). Also a context manager that
    closes (without ground truth) when the block ends without error.
    """

    def __init__(self, root: str | Path, config: DatasetConfig, force: bool = False) -> None:
        self.root = prepare_output_dir(root, force, what="dataset folder")
        self.config = config
        self._scenes: list[str] = []
        self._written: dict[tuple[str, str], set[int]] = {}
        self._closed = False

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is None and not self._closed:
            self.close()

    def _target(self, scene: str, sensor: str, t_us: int, suffix: str) -> Path:
        if self._closed:
            raise DatasetError("dataset writer is closed", self.root)
        if not scene or "/" in scene or scene.startswith(".") or scene in (DATASET_YAML, GROUND_TRUTH_YAML):
            raise DatasetError(f"invalid scene name '{scene}'", self.root)
        if t_us < 0:
            raise DatasetError(f"negative {sensor} timestamp {t_us} us in scene '{scene}'", self.root)
        if scene not in self._scenes:
            self._scenes.append(scene)
            for s in ("radar", "lidar"):
                (self.root / scene / s).mkdir(parents=True, exist_ok=True)
        if t_us in self._written.setdefault((scene, sensor), set()):
            raise DatasetError(f"a {sensor} frame at {t_us} us was already written to scene '{scene}'", self.root / scene)
        return self.root / scene / sensor / f"{t_us}{suffix}"

    def _done(self, scene: str, sensor: str, path: Path) -> Path:
        self._written[(scene, sensor)].add(int(path.name.partition(".")[0]))
        return path

    def add_radar(self, scene: str, scan: RadarScan, *, quantize: bool = False) -> Path:
        """Write scene/radar/<t_us>.png in the layout dataset.yaml declares (power 0..255)."""
        path = self._target(scene, "radar", scan.timestamp_us, ".png")
        try:
            if self.config.radar.layout == "radiate":
                data = encode_radiate_png(scan, quantize=quantize)
            else:
                data = encode_radar_png(scan, quantize=quantize)
        except SensorFileError as exc:
            raise SensorFileError(exc.reason, path) from None
        return self._done(scene, "radar", write_bytes_atomic(path, data))

    def add_lidar(self, scene: str, frame: LidarFrame) -> Path:
        """Write scene/lidar/<t_us>.bin with dataset.yaml's lidar.fields."""
        path = self._target(scene, "lidar", int(frame.timestamp_us), ".bin")
        try:
            return self._done(scene, "lidar", write_lidar_bin(path, frame, self.config.lidar.fields))
        except SensorFileError as exc:
            raise SensorFileError(exc.reason, path) from None

    def write_imu(self, scene: str, imu: ImuData) -> Path:
        if self.config.imu is None:
            raise DatasetError("dataset.yaml declares no IMU (imu: null); cannot write IMU data", self.root)
        if scene not in self._scenes:
            self._target_scene_only(scene)
        return write_imu_csv(self.root / scene / self.config.imu.file, imu)

    def _target_scene_only(self, scene: str) -> None:
        if not scene or "/" in scene or scene.startswith("."):
            raise DatasetError(f"invalid scene name '{scene}'", self.root)
        self._scenes.append(scene)
        for s in ("radar", "lidar"):
            (self.root / scene / s).mkdir(parents=True, exist_ok=True)

    def close(self, ground_truth: GroundTruth | None = None) -> Path:
        """Write ground_truth.yaml (when given) and then dataset.yaml; returns the dataset root."""
        if self._closed:
            raise DatasetError("dataset writer is already closed", self.root)
        config = self.config
        if config.scenes is None:
            config = config.model_copy(update={"scenes": list(self._scenes)})
        if ground_truth is not None:
            write_ground_truth(self.root / GROUND_TRUTH_YAML, ground_truth)
        write_text_atomic(self.root / DATASET_YAML, dump_config(config))
        self._closed = True
        return self.root
