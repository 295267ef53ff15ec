"""Short summaries of a radar scan, a lidar frame and a dataset folder (what `radcal inspect` shows).

Library functions: they return result objects and never print.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from radcal.errors import SensorFileError
from radcal.io.dataset import Dataset, open_dataset
from radcal.io.lidar_files import LIDAR_SUFFIXES, read_lidar
from radcal.io.radar_png import decode_radar_png, read_radiate_png
from radcal.types import LidarFrame, RadarScan

PERCENTILES = (1, 50, 90, 99)
RADIATE_RANGE_RESOLUTION_M = 0.173611
OXFORD_RANGE_RESOLUTION_M = 0.0438


@dataclass(frozen=True)
class RadarSummary:
    path: Path
    layout: str
    num_azimuths: int
    num_valid: int
    num_bins: int
    range_resolution_m: float
    max_range_m: float
    encoder_min: int
    encoder_max: int
    encoder_size: int
    azimuth_direction: str
    first_timestamp_us: int
    last_timestamp_us: int
    power_percentiles: dict[int, float]
    power_max: float

    @property
    def sweep_s(self) -> float:
        return (self.last_timestamp_us - self.first_timestamp_us) * 1e-6


@dataclass(frozen=True)
class LidarSummary:
    path: Path
    num_points: int
    fields: tuple[str, ...]
    timestamp_us: int
    xyz_min: tuple[float, float, float]
    xyz_max: tuple[float, float, float]
    max_horizontal_range_m: float
    num_rings: int | None
    intensity_range: tuple[float, float] | None
    time_span_s: tuple[float, float] | None


@dataclass(frozen=True)
class SceneSummary:
    name: str
    num_radar: int
    num_lidar: int
    radar_span_us: tuple[int, int] | None
    lidar_span_us: tuple[int, int] | None
    lidar_formats: tuple[str, ...]
    imu_samples: int | None  # None: no IMU file


@dataclass(frozen=True)
class DatasetSummary:
    root: Path
    radar_layout: str
    range_resolution_m: float
    lidar_fields: tuple[str, ...]
    scenes: tuple[SceneSummary, ...]
    has_ground_truth: bool


def summarize_radar_scan(scan: RadarScan, path: str | Path, layout: str = "oxford") -> RadarSummary:
    power = np.asarray(scan.power, dtype=np.float64)
    pct = np.percentile(power, PERCENTILES)
    return RadarSummary(
        path=Path(path),
        layout=layout,
        num_azimuths=scan.num_azimuths,
        num_valid=int(np.count_nonzero(scan.valid)),
        num_bins=scan.num_bins,
        range_resolution_m=scan.range_resolution_m,
        max_range_m=scan.max_range_m,
        encoder_min=int(scan.encoder.min()),
        encoder_max=int(scan.encoder.max()),
        encoder_size=scan.encoder_size,
        azimuth_direction=scan.azimuth_direction,
        first_timestamp_us=int(scan.timestamps_us[0]),
        last_timestamp_us=int(scan.timestamps_us[-1]),
        power_percentiles={p: float(v) for p, v in zip(PERCENTILES, pct)},
        power_max=float(power.max()),
    )


def read_radar_file(
    path: str | Path,
    layout: str = "oxford",
    range_resolution_m: float | None = None,
    encoder_size: int = 5600,
    azimuth_direction: str = "cw",
) -> RadarScan:
    """A radar PNG in the given layout; range resolution defaults to the layout's sensor (Oxford
    CTS350-X 0.0438 m, RADIATE 0.173611 m)."""
    if layout == "radiate":
        res = RADIATE_RANGE_RESOLUTION_M if range_resolution_m is None else range_resolution_m
        return read_radiate_png(path, res, encoder_size=encoder_size, azimuth_direction=azimuth_direction)
    if layout != "oxford":
        raise SensorFileError(f"unknown radar layout '{layout}' (expected oxford or radiate)", path)
    res = OXFORD_RANGE_RESOLUTION_M if range_resolution_m is None else range_resolution_m
    return decode_radar_png(path, range_resolution_m=res, encoder_size=encoder_size, azimuth_direction=azimuth_direction)


def summarize_lidar_frame(frame: LidarFrame, path: str | Path) -> LidarSummary:
    xyz = frame.xyz
    return LidarSummary(
        path=Path(path),
        num_points=frame.num_points,
        fields=frame.fields,
        timestamp_us=frame.timestamp_us,
        xyz_min=tuple(float(v) for v in xyz.min(axis=0)),  # type: ignore[arg-type]
        xyz_max=tuple(float(v) for v in xyz.max(axis=0)),  # type: ignore[arg-type]
        max_horizontal_range_m=float(np.hypot(xyz[:, 0], xyz[:, 1]).max()),
        num_rings=None if frame.ring is None else int(np.unique(frame.ring).size),
        intensity_range=None if frame.intensity is None else (float(np.nanmin(frame.intensity)), float(np.nanmax(frame.intensity))),
        time_span_s=None if frame.time_s is None else (float(np.nanmin(frame.time_s)), float(np.nanmax(frame.time_s))),
    )


def _span(stamps: np.ndarray) -> tuple[int, int] | None:
    return (int(stamps[0]), int(stamps[-1])) if len(stamps) else None


def _count_data_lines(path: Path) -> int:
    with open(path, "rb") as fh:
        return max(sum(1 for line in fh if line.strip()) - 1, 0)


def summarize_dataset(dataset: Dataset | str | Path) -> DatasetSummary:
    """Scenes, frame counts and time spans from file names; IMU sample counts; no frame is decoded."""
    ds = dataset if isinstance(dataset, Dataset) else open_dataset(dataset)
    scenes = []
    for scene in ds.scenes:
        radar = ds.radar_timestamps(scene)
        lidar = ds.lidar_timestamps(scene)
        formats = sorted({ds.lidar_path(scene, int(t)).suffix for t in lidar})
        imu_path = ds.imu_path(scene)
        scenes.append(
            SceneSummary(
                name=scene,
                num_radar=len(radar),
                num_lidar=len(lidar),
                radar_span_us=_span(radar),
                lidar_span_us=_span(lidar),
                lidar_formats=tuple(formats),
                imu_samples=None if imu_path is None else _count_data_lines(imu_path),
            )
        )
    return DatasetSummary(
        root=ds.root,
        radar_layout=ds.config.radar.layout,
        range_resolution_m=ds.config.radar.range_resolution_m,
        lidar_fields=tuple(ds.config.lidar.fields),
        scenes=tuple(scenes),
        has_ground_truth=ds.has_ground_truth,
    )


def file_kind(path: str | Path) -> str:
    """'dataset', 'radar' or 'lidar' by what the path is; SensorFileError when none fits."""
    path = Path(path)
    if not path.exists():
        raise SensorFileError("no such file or folder", path)
    if path.is_dir():
        return "dataset"
    suffix = path.suffix.lower()
    if suffix == ".png":
        return "radar"
    if suffix in LIDAR_SUFFIXES:
        return "lidar"
    raise SensorFileError(
        f"cannot inspect a '{suffix or 'suffix-less'}' file (radar .png, lidar {' '.join(LIDAR_SUFFIXES)}, or a dataset folder)",
        path,
    )


__all__ = [
    "DatasetSummary",
    "LidarSummary",
    "RadarSummary",
    "SceneSummary",
    "file_kind",
    "read_lidar",
    "read_radar_file",
    "summarize_dataset",
    "summarize_lidar_frame",
    "summarize_radar_scan",
]
