"""ROS 1 (.bag) and ROS 2 (.db3, .mcap, bag folder) recordings -> radar scans, lidar frames, IMU.

Read with rosbags (pure Python, no ROS install), with rosbags 0.9.23 (what ouster-sdk pins) as
with 0.10/0.11: only the API both share is used (rosbag1.Reader, rosbag2.Reader, a Typestore from
get_typestore/get_types_from_msg, deserialize_ros1/deserialize_cdr).

Messages understood:

- radar: `sensor_msgs/Image` mono8 in the Oxford layout (one row per azimuth; cols 0-7 int64 LE
  timestamp in us, cols 8-9 uint16 LE encoder counter, col 10 valid flag, then power; the UTIAS
  Navtech driver publishes this), or `navtech_msgs/RadarBScanMsg` (`b_scan_img` holds power only,
  `encoder_values` and `timestamps` one per row). When a bag does not carry the navtech_msgs
  definitions (a ROS 2 .db3 before Jazzy), they are registered from NAVTECH_MSG_DEFINITIONS.
- radar configuration: `navtech_msgs/RadarConfigurationMsg` (bin_size, range_offset,
  encoder_size), read for the range resolution when present.
- lidar: `sensor_msgs/PointCloud2` with any field layout, read at the offsets the message declares
  (Ouster: x y z intensity t reflectivity ring ambient range; Velodyne: x y z intensity ring time;
  Hesai, Livox alike); per-point time kept (LidarFrame.time_s, seconds after the header stamp).
- `sensor_msgs/Imu` -> ImuData; `nav_msgs/Odometry` -> OdometryData (twist, for velocity).

Time stamps are the messages' header stamps (the sensors' clocks), not the recorder's.

This module reads a whole bag and imports it into dataset format v1; it re-exports the pieces:
radcal.io.rosbag_read (opening a bag, the typestore, BagReader), radcal.io.rosbag_decode (one
message -> a radcal type) and radcal.io.rosbag_topics (which topic is which sensor).
"""

from __future__ import annotations

import logging
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from radcal.errors import SensorFileError
from radcal.io.rosbag_decode import (  # noqa: F401  (re-exported: radcal.io.rosbag is the bag API)
    BAG_HINTS,
    POINTFIELD_DTYPES,
    OdometryData,
    RadarConfig,
    imu_sample,
    lidar_frame_from_pointcloud2,
    odometry_sample,
    per_point_time_s,
    pointcloud2_dtype,
    pointcloud2_to_array,
    radar_config_from_msg,
    radar_scan_from_bscan,
    radar_scan_from_image,
)
from radcal.io.rosbag_read import (  # noqa: F401  (re-exported: radcal.io.rosbag is the bag API)
    IMAGE,
    IMU,
    NAVTECH_MSG_DEFINITIONS,
    ODOMETRY,
    POINTCLOUD2,
    RADAR_BSCAN,
    RADAR_CONFIG,
    RADAR_TOPIC_HINTS,
    RADAR_TYPES,
    BagReader,
    TopicInfo,
    bag_kind,
    build_typestore,
    normalize_msgtype,
    stamp_to_us,
)
from radcal.io.rosbag_topics import (  # noqa: F401  (re-exported: radcal.io.rosbag is the bag API)
    BagTopics,
    select_topics,
)
from radcal.types import ImuData, LidarFrame, RadarScan

if TYPE_CHECKING:
    from radcal.config import DatasetConfig

log = logging.getLogger(__name__)


# --- reading a whole bag ----------------------------------------------------------------------


@dataclass(frozen=True)
class BagReadOptions:
    """How to read a bag: topic overrides, radar geometry not in the bag, scene splitting."""

    radar_topic: str | None = None
    lidar_topic: str | None = None
    imu_topic: str | None = None
    odometry_topic: str | None = None
    range_resolution_m: float | None = None  # wins over the driver's configuration message
    range_offset_m: float | None = None
    encoder_size: int | None = None
    azimuth_direction: str = "cw"
    scene_gap_s: float | None = None  # split where radar and lidar both pause this long


@dataclass
class BagRecord:
    """One item of a bag in time order: a radar scan, a lidar frame, or the start of a new scene."""

    kind: str  # "radar", "lidar", "imu", "odometry", "scene"
    scene_index: int
    radar: RadarScan | None = None
    lidar: LidarFrame | None = None
    sample: tuple[int, tuple[float, float, float], tuple[float, float, float]] | None = None


@dataclass
class BagPlan:
    """What reading a bag will do, before reading it: topics and radar geometry (with its source)."""

    path: Path
    topics: BagTopics
    range_resolution_m: float
    range_offset_m: float
    encoder_size: int
    resolution_source: str  # "option" or "configuration message <topic>"
    all_topics: dict[str, TopicInfo] = field(default_factory=dict)

    @property
    def num_frames(self) -> int:
        return self.topics.radar.count + self.topics.lidar.count


def plan_bag(reader: BagReader, options: BagReadOptions) -> BagPlan:
    """Choose topics and radar geometry for a bag (reads only the configuration message)."""
    topics = reader.topics
    chosen = select_topics(
        topics,
        reader.path,
        radar_topic=options.radar_topic,
        lidar_topic=options.lidar_topic,
        imu_topic=options.imu_topic,
        odometry_topic=options.odometry_topic,
    )
    reader.check_readable(chosen.radar.topic)
    reader.check_readable(chosen.lidar.topic)
    config: RadarConfig | None = None
    if chosen.radar_config is not None:
        try:
            reader.check_readable(chosen.radar_config.topic)
            for _, _, msg in reader.messages([chosen.radar_config.topic]):
                config = radar_config_from_msg(msg, f"{reader.path}: {chosen.radar_config.topic}")
                break
        except SensorFileError as exc:
            log.warning("ignoring the radar configuration: %s", exc)
    if options.range_resolution_m is not None:
        resolution, source = float(options.range_resolution_m), "option"
        if config is not None and abs(config.range_resolution_m - resolution) > 0.01 * resolution:
            log.warning(
                "%s: --range-resolution %.6g m overrides the configuration message's %.6g m",
                reader.path, resolution, config.range_resolution_m,
            )
    elif config is not None:
        resolution = config.range_resolution_m
        source = f"configuration message {chosen.radar_config.topic}"  # type: ignore[union-attr]
    else:
        raise SensorFileError(
            "the bag has no radar configuration message (navtech_msgs/msg/RadarConfigurationMsg), so the"
            " range resolution is unknown; give it with --range-resolution METRES (CTS350-X: 0.0438)",
            reader.path,
        )
    offset = options.range_offset_m if options.range_offset_m is not None else (config.range_offset_m if config else 0.0)
    encoder_size = options.encoder_size or (config.encoder_size if config and config.encoder_size else 5600)
    return BagPlan(reader.path, chosen, resolution, float(offset), int(encoder_size), source, topics)


def iter_bag(reader: BagReader, plan: BagPlan, options: BagReadOptions) -> Iterator[BagRecord]:
    """The bag's radar scans, lidar frames, IMU and odometry samples in recorder-time order.

    With options.scene_gap_s, a pause longer than that in both radar and lidar starts a new scene
    (a "scene" record, then scene_index grows); IMU and odometry samples belong to the scene
    they fall in (a gap's samples to the scene before it).
    """
    t = plan.topics
    names = [t.radar.topic, t.lidar.topic] + [x.topic for x in (t.imu, t.odometry) if x is not None]
    scene = 0
    last_frame_ns: int | None = None
    gap_ns = None if options.scene_gap_s is None else int(options.scene_gap_s * 1e9)
    for topic, t_ns, msg in reader.messages(names):
        where = f"{reader.path}: {topic} at {t_ns} ns"
        if topic in (t.radar.topic, t.lidar.topic):
            if gap_ns is not None and last_frame_ns is not None and t_ns - last_frame_ns > gap_ns:
                scene += 1
                yield BagRecord("scene", scene)
            last_frame_ns = t_ns
        if topic == t.radar.topic:
            geometry = dict(
                range_resolution_m=plan.range_resolution_m,
                range_offset_m=plan.range_offset_m,
                encoder_size=plan.encoder_size,
                azimuth_direction=options.azimuth_direction,
                source=where,
            )
            if t.radar.msgtype == RADAR_BSCAN:
                scan = radar_scan_from_bscan(msg, **geometry)  # type: ignore[arg-type]
            else:
                scan = radar_scan_from_image(msg, **geometry)  # type: ignore[arg-type]
            yield BagRecord("radar", scene, radar=scan)
        elif topic == t.lidar.topic:
            yield BagRecord("lidar", scene, lidar=lidar_frame_from_pointcloud2(msg, where))
        elif t.imu is not None and topic == t.imu.topic:
            yield BagRecord("imu", scene, sample=imu_sample(msg))
        elif t.odometry is not None and topic == t.odometry.topic:
            yield BagRecord("odometry", scene, sample=odometry_sample(msg))


def imu_from_samples(samples: Sequence[tuple[int, tuple[float, ...], tuple[float, ...]]]) -> ImuData:
    """ImuData of (t_us, gyro, accel) samples, sorted by time, repeated times dropped."""
    ordered = sorted(samples, key=lambda s: s[0])
    kept = [s for i, s in enumerate(ordered) if i == 0 or s[0] != ordered[i - 1][0]]
    return ImuData(
        t_us=np.array([s[0] for s in kept], dtype=np.int64),
        gyro=np.array([s[1] for s in kept], dtype=np.float64).reshape(-1, 3),
        accel=np.array([s[2] for s in kept], dtype=np.float64).reshape(-1, 3),
    )


def odometry_from_samples(samples: Sequence[tuple[int, tuple[float, ...], tuple[float, ...]]]) -> OdometryData:
    imu = imu_from_samples(samples)
    return OdometryData(t_us=imu.t_us, linear=imu.gyro, angular=imu.accel)


def odometry_to_csv(odometry: OdometryData) -> str:
    """odometry.csv text: t_us,vx,vy,vz,wx,wy,wz (the twist of nav_msgs/Odometry)."""
    lines = ["t_us,vx,vy,vz,wx,wy,wz"]
    values = np.concatenate([odometry.linear, odometry.angular], axis=1)
    lines += [f"{t}," + ",".join(repr(float(v)) for v in row) for t, row in zip(odometry.t_us.tolist(), values)]
    return "\n".join(lines) + "\n"


# --- import into dataset format v1 ------------------------------------------------------------


@dataclass
class ImportSummary:
    """What an import wrote: per scene the number of radar scans, lidar frames and IMU samples."""

    root: Path
    scenes: dict[str, dict[str, int]] = field(default_factory=dict)
    sources: dict[str, str] = field(default_factory=dict)  # scene -> where it came from
    notes: list[str] = field(default_factory=list)

    def count(self, scene: str, kind: str, n: int = 1) -> None:
        entry = self.scenes.setdefault(scene, {"radar": 0, "lidar": 0, "imu": 0, "odometry": 0, "skipped": 0})
        entry[kind] = entry.get(kind, 0) + n


ProgressFn = Any  # callable(advance: int, description: str, total: int) -> None


def _lidar_fields(frame: LidarFrame) -> list[str]:
    names = ["x", "y", "z"]
    names += [n for n, v in (("intensity", frame.intensity), ("ring", frame.ring), ("time", frame.time_s)) if v is not None]
    return names


def _first_lidar_frame(reader: BagReader, plan: BagPlan) -> LidarFrame:
    for topic, t_ns, msg in reader.messages([plan.topics.lidar.topic]):
        return lidar_frame_from_pointcloud2(msg, f"{reader.path}: {topic} at {t_ns} ns")
    raise SensorFileError(f"lidar topic {plan.topics.lidar.topic} holds no message", reader.path)


def _dataset_config(plans: list[BagPlan], fields: list[str] | None, options: BagReadOptions,
                    dataset_overrides: dict[str, Any] | None) -> DatasetConfig:  # fmt: skip
    """dataset.yaml of the import: the bags' common radar geometry and lidar fields, then the overrides."""
    from radcal.config import DatasetConfig, ImuSpec, validate_config

    first = plans[0]
    for plan in plans[1:]:
        if (plan.range_resolution_m, plan.range_offset_m, plan.encoder_size) != (
            first.range_resolution_m, first.range_offset_m, first.encoder_size
        ):
            raise SensorFileError(
                f"radar geometry differs from {first.path}'s ({plan.range_resolution_m} m bins, offset"
                f" {plan.range_offset_m} m, encoder {plan.encoder_size} vs {first.range_resolution_m},"
                f" {first.range_offset_m}, {first.encoder_size}): import the bags into separate datasets",
                plan.path,
            )
    has_imu = any(p.topics.imu is not None for p in plans)
    doc: dict[str, Any] = {
        "radar": {
            "range_resolution_m": first.range_resolution_m,
            "range_offset_m": first.range_offset_m,
            "encoder_size": first.encoder_size,
            "azimuth_direction": options.azimuth_direction,
        },
        "lidar": {"fields": fields},
        "imu": ImuSpec().model_dump() if has_imu else None,
    }
    for key, value in (dataset_overrides or {}).items():  # one level deep: radar beamwidths keep the bag's bins
        if isinstance(value, dict) and isinstance(doc.get(key), dict):
            doc[key] = {**doc[key], **value}
        else:
            doc[key] = value
    return validate_config(DatasetConfig, doc, "dataset settings")


def import_bags(
    bags: Sequence[str | Path],
    out: str | Path,
    options: BagReadOptions | None = None,
    *,
    force: bool = False,
    dataset_overrides: dict[str, Any] | None = None,
    progress: ProgressFn | None = None,
) -> ImportSummary:
    """Import ROS bags into a dataset folder (format v1): one scene per bag, or more with scene_gap_s.

    Every bag is checked (topics, radar geometry, lidar fields) before anything is written, so a
    bag that cannot be imported fails fast with one SensorFileError naming it. Scenes are named
    scene_00, scene_01, ... in the order of the bags (and of the gaps inside them).
    dataset_overrides: extra dataset.yaml keys (e.g. initial_guess, targets).
    """
    from radcal.io.dataset import DatasetWriter

    options = options or BagReadOptions()
    if not bags:
        raise SensorFileError("no bag given")
    plans: list[BagPlan] = []
    fields: list[str] | None = None
    for bag in bags:
        with BagReader(bag) as reader:
            plan = plan_bag(reader, options)
            frame_fields = _lidar_fields(_first_lidar_frame(reader, plan))
        fields = frame_fields if fields is None else [f for f in fields if f in frame_fields]
        plans.append(plan)
    config = _dataset_config(plans, fields, options, dataset_overrides)
    summary = ImportSummary(Path(out))
    writer = DatasetWriter(out, config, force=force)
    total = sum(p.num_frames for p in plans)
    scene_offset = 0
    for plan in plans:
        with BagReader(plan.path) as reader:
            scene_offset = _import_one(reader, plan, options, writer, summary, scene_offset, progress, total)
    writer.close()
    return summary


def _import_one(
    reader: BagReader,
    plan: BagPlan,
    options: BagReadOptions,
    writer: Any,
    summary: ImportSummary,
    scene_offset: int,
    progress: ProgressFn | None,
    total: int,
) -> int:
    """Write one bag's records; returns the scene number after its last scene."""
    from radcal.io.atomic import write_text_atomic

    imu: dict[int, list[Any]] = {}
    odometry: dict[int, list[Any]] = {}
    seen: set[tuple[str, str, int]] = set()
    last_scene = 0

    def scene_name(index: int) -> str:
        return f"scene_{scene_offset + index:02d}"

    summary.sources[scene_name(0)] = str(plan.path)
    for record in iter_bag(reader, plan, options):
        last_scene = record.scene_index
        name = scene_name(record.scene_index)
        if record.kind == "scene":
            summary.sources[name] = f"{plan.path} (after a gap of more than {options.scene_gap_s} s)"
            continue
        if record.kind in ("imu", "odometry"):
            (imu if record.kind == "imu" else odometry).setdefault(record.scene_index, []).append(record.sample)
            continue
        t_us = record.radar.timestamp_us if record.radar is not None else record.lidar.timestamp_us  # type: ignore[union-attr]
        key = (name, record.kind, t_us)
        if key in seen:  # a driver that republishes a frame: keep the first
            summary.count(name, "skipped")
            continue
        seen.add(key)
        if record.radar is not None:
            writer.add_radar(name, record.radar)
        else:
            writer.add_lidar(name, record.lidar)
        summary.count(name, record.kind)
        if progress is not None:
            progress(1, f"{plan.path.name} -> {name}", total)
    for index, samples in imu.items():
        if scene_name(index) in summary.scenes:
            data = imu_from_samples(samples)
            writer.write_imu(scene_name(index), data)
            summary.count(scene_name(index), "imu", len(data.t_us))
    for index, samples in odometry.items():
        if scene_name(index) in summary.scenes:
            data = odometry_from_samples(samples)  # type: ignore[assignment]  # data reused for the odometry
            write_text_atomic(writer.root / scene_name(index) / "odometry.csv", odometry_to_csv(data))  # type: ignore[arg-type]  # OdometryData (line above)
            summary.count(scene_name(index), "odometry", len(data.t_us))
    return scene_offset + last_scene + 1
