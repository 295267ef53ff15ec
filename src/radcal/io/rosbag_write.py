"""Write radar scans, lidar frames and IMU data as a ROS 1 or ROS 2 bag (rosbags, no ROS).

The inverse of radcal.io.rosbag, for round-trip tests and for users who want their simulated
data in a bag: radar as sensor_msgs/Image in the Oxford layout (what the UTIAS Navtech driver
publishes) or navtech_msgs/RadarBScanMsg, lidar as sensor_msgs/PointCloud2 in the Ouster or
Velodyne driver's layout, IMU as sensor_msgs/Imu. Works with rosbags 0.9.23 and 0.10+ (MCAP
output needs 0.10+).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from radcal.errors import MissingDependencyError, OutputExistsError
from radcal.io.radar_png import radar_scan_to_pixels
from radcal.io.rosbag_decode import RadarConfig
from radcal.io.rosbag_read import (
    IMAGE,
    IMU,
    NAVTECH_MSG_DEFINITIONS,
    POINTCLOUD2,
    RADAR_BSCAN,
    RADAR_CONFIG,
    _rosbags,
)
from radcal.types import ImuData, LidarFrame, RadarScan

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

BagFormat = Literal["ros1", "db3", "mcap"]

# (name, numpy type, offset) of each driver's PointCloud2 point, and its point_step.
OUSTER_LAYOUT = (
    (("x", "<f4", 0), ("y", "<f4", 4), ("z", "<f4", 8), ("intensity", "<f4", 16), ("t", "<u4", 20),
     ("reflectivity", "<u2", 24), ("ring", "<u2", 26), ("ambient", "<u2", 28), ("range", "<u4", 32)),
    48,
)
VELODYNE_LAYOUT = (
    (("x", "<f4", 0), ("y", "<f4", 4), ("z", "<f4", 8), ("intensity", "<f4", 12), ("ring", "<u2", 16),
     ("time", "<f4", 18)),
    22,
)
_DATATYPE = {"<i1": 1, "<u1": 2, "<i2": 3, "<u2": 4, "<i4": 5, "<u4": 6, "<f4": 7, "<f8": 8}


def _typestore(ros2: bool) -> Any:
    _rosbags()
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE if ros2 else Stores.ROS1_NOETIC)
    for msgtype, text in NAVTECH_MSG_DEFINITIONS.items():
        store.register(get_types_from_msg(text, msgtype))
    return store


def _header(store: Typestore, t_us: int, frame_id: str, ros2: bool) -> Any:
    Time = store.types["builtin_interfaces/msg/Time"]
    Header = store.types["std_msgs/msg/Header"]
    stamp = Time(sec=int(t_us // 1_000_000), nanosec=int(t_us % 1_000_000) * 1000)
    return Header(stamp=stamp, frame_id=frame_id) if ros2 else Header(seq=0, stamp=stamp, frame_id=frame_id)


def _image(store: Typestore, header: Any, pixels: np.ndarray) -> Any:
    return store.types[IMAGE](
        header=header, height=pixels.shape[0], width=pixels.shape[1], encoding="mono8", is_bigendian=0,
        step=pixels.shape[1], data=np.ascontiguousarray(pixels, dtype=np.uint8).reshape(-1),
    )


def radar_image_msg(store: Typestore, scan: RadarScan, ros2: bool, frame_id: str = "radar") -> Any:
    """sensor_msgs/Image (mono8, Oxford layout) of a scan."""
    return _image(store, _header(store, scan.timestamp_us, frame_id, ros2), radar_scan_to_pixels(scan))


def radar_bscan_msg(store: Typestore, scan: RadarScan, ros2: bool, frame_id: str = "radar", stamp_unit: str = "ns") -> Any:
    """navtech_msgs/RadarBScanMsg of a scan (azimuth timestamps in ns or us)."""
    power = radar_scan_to_pixels(scan)[:, 11:]
    scale = 1000 if stamp_unit == "ns" else 1
    return store.types[RADAR_BSCAN](
        b_scan_img=_image(store, _header(store, scan.timestamp_us, frame_id, ros2), power),
        encoder_values=np.asarray(scan.encoder, dtype=np.uint16),
        timestamps=np.asarray(scan.timestamps_us, dtype=np.uint64) * np.uint64(scale),
    )


def radar_config_msg(store: Typestore, config: RadarConfig, t_us: int, ros2: bool) -> Any:
    return store.types[RADAR_CONFIG](
        header=_header(store, t_us, "radar", ros2), azimuth_samples=config.azimuth_samples or 400,
        encoder_size=config.encoder_size or 5600, azimuth_offset=0, bin_size=float(config.range_resolution_m),
        range_in_bins=0, expected_rotation_rate=4, range_gain=1.0, range_offset=float(config.range_offset_m),
    )


def pointcloud2_msg(store: Typestore, frame: LidarFrame, ros2: bool, layout: str = "ouster", frame_id: str = "lidar") -> Any:
    """sensor_msgs/PointCloud2 of a frame in the Ouster or Velodyne driver's field layout (one row)."""
    fields: tuple[tuple[str, str, int], ...]
    fields, point_step = OUSTER_LAYOUT if layout == "ouster" else VELODYNE_LAYOUT
    # Only the fields the frame has (the driver's offsets kept): a zero ring or time column would
    # read back as data. Ouster's reflectivity and ambient go with intensity.
    absent = set()
    if frame.intensity is None:
        absent |= {"intensity", "reflectivity", "ambient"}
    if frame.ring is None:
        absent.add("ring")
    if frame.time_s is None:
        absent |= {"t", "time"}
    elif layout == "ouster" and np.min(frame.time_s, initial=0.0) < 0:
        raise ValueError("Ouster's t field is unsigned: per-point times before the stamp need layout 'velodyne'")
    fields = tuple(f for f in fields if f[0] not in absent)
    n = frame.num_points
    dtype = np.dtype({"names": [f[0] for f in fields], "formats": [f[1] for f in fields],
                      "offsets": [f[2] for f in fields], "itemsize": point_step})
    points = np.zeros(n, dtype=dtype)
    for axis, name in enumerate("xyz"):
        points[name] = frame.xyz[:, axis]
    if frame.intensity is not None:
        points["intensity"] = frame.intensity
    if frame.ring is not None:
        points["ring"] = frame.ring
    if frame.time_s is not None:
        if layout == "ouster":
            points["t"] = np.rint(np.asarray(frame.time_s) * 1e9).astype(np.uint32)
        else:
            points["time"] = frame.time_s
    if layout == "ouster":
        points["range"] = np.rint(np.linalg.norm(frame.xyz, axis=1) * 1000).astype(np.uint32)
    PointField = store.types["sensor_msgs/msg/PointField"]
    return store.types[POINTCLOUD2](
        header=_header(store, frame.timestamp_us, frame_id, ros2), height=1, width=n,
        fields=[PointField(name=f[0], offset=f[2], datatype=_DATATYPE[f[1]], count=1) for f in fields],
        is_bigendian=False, point_step=point_step, row_step=point_step * n,
        data=np.frombuffer(points.tobytes(), dtype=np.uint8), is_dense=True,
    )


def imu_msgs(store: Typestore, imu: ImuData, ros2: bool, frame_id: str = "imu") -> list[tuple[int, Any]]:
    Vector3 = store.types["geometry_msgs/msg/Vector3"]
    Quaternion = store.types["geometry_msgs/msg/Quaternion"]
    out = []
    cov = np.zeros(9, dtype=np.float64)
    for t, w, a in zip(imu.t_us.tolist(), imu.gyro, imu.accel):
        msg = store.types[IMU](
            header=_header(store, t, frame_id, ros2), orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
            orientation_covariance=cov, angular_velocity=Vector3(x=float(w[0]), y=float(w[1]), z=float(w[2])),
            angular_velocity_covariance=cov, linear_acceleration=Vector3(x=float(a[0]), y=float(a[1]), z=float(a[2])),
            linear_acceleration_covariance=cov,
        )
        out.append((t, msg))
    return out


def _open_writer(path: Path, fmt: BagFormat) -> Any:
    if fmt == "ros1":
        from rosbags.rosbag1 import Writer

        return Writer(path)
    from rosbags.rosbag2 import Writer  # type: ignore[assignment]  # rosbag1's or rosbag2's Writer, one per branch

    try:
        from rosbags.rosbag2 import StoragePlugin  # type: ignore[attr-defined, unused-ignore]  # rosbags >= 0.10
    except ImportError:
        if fmt == "mcap":
            raise MissingDependencyError("writing MCAP bags needs rosbags >= 0.10: pip install 'rosbags>=0.10'") from None
        return Writer(path)
    plugin = StoragePlugin.MCAP if fmt == "mcap" else StoragePlugin.SQLITE3
    return Writer(path, version=9, storage_plugin=plugin)  # type: ignore[call-arg, unused-ignore]  # rosbags >= 0.10 only


def write_bag(
    path: str | Path,
    fmt: BagFormat,
    *,
    radar: Sequence[RadarScan] = (),
    lidar: Sequence[LidarFrame] = (),
    imu: ImuData | None = None,
    radar_config: RadarConfig | None = None,
    radar_message: Literal["image", "bscan"] = "image",
    lidar_layout: Literal["ouster", "velodyne"] = "ouster",
    radar_topic: str = "/talker1/Navtech/Polar",
    lidar_topic: str = "/ouster/points",
    imu_topic: str = "/imu/data",
    config_topic: str = "/radar_data/configuration_data",
    extra: Sequence[tuple[str, str, int, Any]] = (),
) -> Path:
    """Write a bag (ROS 1 .bag, or a ROS 2 folder in sqlite3 or MCAP storage) of the given data.

    Recorder time of each message is its header stamp. `extra` adds (topic, msgtype, t_us, msg)
    messages built with the same typestore (see `typestore_for`). Refuses an existing path.
    """
    path = Path(path)
    if path.exists():
        raise OutputExistsError("bag already exists", path)
    ros2 = fmt != "ros1"
    store = _typestore(ros2)
    items: list[tuple[str, str, int, Any]] = []
    if radar_config is not None:
        t0 = min((s.timestamp_us for s in radar), default=0)
        items.append((config_topic, RADAR_CONFIG, t0, radar_config_msg(store, radar_config, t0, ros2)))
    for scan in radar:
        msg = radar_image_msg(store, scan, ros2) if radar_message == "image" else radar_bscan_msg(store, scan, ros2)
        items.append((radar_topic, IMAGE if radar_message == "image" else RADAR_BSCAN, scan.timestamp_us, msg))
    for frame in lidar:
        items.append((lidar_topic, POINTCLOUD2, frame.timestamp_us, pointcloud2_msg(store, frame, ros2, lidar_layout)))
    if imu is not None:
        items += [(imu_topic, IMU, t, m) for t, m in imu_msgs(store, imu, ros2)]
    items += list(extra)
    items.sort(key=lambda x: x[2])
    with _open_writer(path, fmt) as writer:
        connections: dict[str, Any] = {}
        for topic, msgtype, t_us, msg in items:
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, msgtype, typestore=store)
            raw = store.serialize_cdr(msg, msgtype) if ros2 else store.serialize_ros1(msg, msgtype)
            writer.write(connections[topic], int(t_us) * 1000, raw)
    return path


def write_dataset_bags(dataset: str | Path, folder: str | Path, fmt: BagFormat = "ros1", **kwargs: Any) -> list[Path]:
    """One bag per scene of a dataset folder (radar as Oxford Images, lidar, IMU): the inverse of
    radcal.io.rosbag.import_bags, for checking that an import changes nothing."""
    from radcal.io.dataset import open_dataset

    ds = open_dataset(dataset)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    bags = []
    for scene in ds.scenes:
        radar = [ds.load_radar(scene, int(t)) for t in ds.radar_timestamps(scene)]
        lidar = [ds.load_lidar(scene, int(t)) for t in ds.lidar_timestamps(scene)]
        path = folder / (f"{scene}.bag" if fmt == "ros1" else scene)
        bags.append(write_bag(path, fmt, radar=radar, lidar=lidar, imu=ds.load_imu(scene), **kwargs))
    return bags


def typestore_for(fmt: BagFormat) -> Typestore:
    """The typestore write_bag uses for `fmt`, to build `extra` messages."""
    return _typestore(fmt != "ros1")
