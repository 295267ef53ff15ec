"""Decoding one bag message (radcal.io.rosbag): radar Image and b-scan, radar configuration,
PointCloud2, Imu and Odometry -> radcal types. Oxford-layout rows go through radcal.io.radar_png."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from radcal.errors import SensorFileError
from radcal.io.lidar_files import ABSOLUTE_TIME_THRESHOLD_S
from radcal.io.radar_png import check_oxford_rows, decode_oxford_pixels, make_radar_scan
from radcal.io.rosbag_read import stamp_to_us
from radcal.types import LidarFrame, RadarScan

# Hints for bag radar rows that fail the Oxford checks (radcal.io.radar_png.check_oxford_rows).
BAG_HINTS = (" (a radar image in another layout?)", "give --encoder-size")
POINTFIELD_DTYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
_INTENSITY_NAMES = ("intensity", "intensities", "i")
_INTENSITY_FALLBACK = ("reflectivity", "signal")
_RING_NAMES = ("ring", "channel", "laser_id", "ring_id", "line", "beam")
_TIME_NAMES = ("t", "time", "timestamp", "offset_time", "time_offset", "timeoffset", "time_stamp")


@dataclass(frozen=True)
class RadarConfig:
    """What the Navtech driver's configuration message says about the scans."""

    range_resolution_m: float
    range_offset_m: float = 0.0
    encoder_size: int | None = None
    azimuth_samples: int | None = None


@dataclass(frozen=True)
class OdometryData:
    """nav_msgs/Odometry samples of one scene: body-frame twist (m/s, rad/s) at t_us."""

    t_us: NDArray[np.int64]  # (S,)
    linear: NDArray[np.float64]  # (S, 3)
    angular: NDArray[np.float64]  # (S, 3)


# --- message conversion ------------------------------------------------------------------------


def _image_pixels(image: Any, source: str) -> NDArray[np.uint8]:
    """(height, width) uint8 pixels of a mono8 sensor_msgs/Image (row padding removed)."""
    encoding = str(image.encoding).lower()
    if encoding not in ("mono8", "8uc1", ""):
        raise SensorFileError(f"{source}: radar image encoding is '{image.encoding}', expected mono8 (one uint8 per cell)")
    height, width, step = int(image.height), int(image.width), int(image.step or image.width)
    data = np.frombuffer(np.asarray(image.data, dtype=np.uint8).tobytes(), dtype=np.uint8)
    if height == 0 or width == 0 or step < width or data.size < height * step:
        raise SensorFileError(
            f"{source}: radar image of {height} x {width} (step {step}) holds {data.size} bytes, expected {height * step}"
        )
    return data[: height * step].reshape(height, step)[:, :width]


def radar_scan_from_image(
    image: Any,
    *,
    range_resolution_m: float,
    range_offset_m: float = 0.0,
    encoder_size: int = 5600,
    azimuth_direction: str = "cw",
    source: str = "radar image",
) -> RadarScan:
    """A sensor_msgs/Image in the Oxford layout (A rows x (11 + B) columns) -> RadarScan.

    When every metadata timestamp is 0 (a driver that leaves them empty), the header stamp is
    used for all azimuths.
    """
    return decode_oxford_pixels(
        _image_pixels(image, source), _failing(source), range_resolution_m=range_resolution_m,
        range_offset_m=range_offset_m, encoder_size=encoder_size, azimuth_direction=azimuth_direction,
        what="radar image", hints=BAG_HINTS, timestamp_if_empty_us=lambda: stamp_to_us(image.header.stamp),
    )  # fmt: skip


def _failing(source: str) -> Callable[[str], SensorFileError]:
    return lambda message: SensorFileError(f"{source}: {message}")


def _azimuth_times_us(stamps: NDArray[np.uint64], header_us: int) -> NDArray[np.int64]:
    """RadarBScanMsg timestamps in us: drivers write ns or us; pick the unit nearest the header."""
    values = stamps.astype(np.float64)
    if header_us > 0:
        scales = (1e-3, 1.0, 1e3)  # ns, us, ms -> us
        scale = min(scales, key=lambda s: abs(values[0] * s - header_us))
    else:
        scale = 1e-3 if values[0] > 1e17 else 1.0
    return np.rint(values * scale).astype(np.int64)


def radar_scan_from_bscan(
    msg: Any,
    *,
    range_resolution_m: float,
    range_offset_m: float = 0.0,
    encoder_size: int = 5600,
    azimuth_direction: str = "cw",
    source: str = "radar b-scan",
) -> RadarScan:
    """A navtech_msgs/RadarBScanMsg (power rows + encoder_values + timestamps) -> RadarScan."""
    pixels = _image_pixels(msg.b_scan_img, source)
    rows = pixels.shape[0]
    encoder = np.asarray(msg.encoder_values, dtype=np.int64).reshape(-1)
    stamps = np.asarray(msg.timestamps, dtype=np.uint64).reshape(-1)
    if len(encoder) != rows or len(stamps) != rows:
        raise SensorFileError(
            f"{source}: b-scan has {rows} azimuth rows but {len(encoder)} encoder values and {len(stamps)} timestamps"
        )
    header_us = stamp_to_us(msg.b_scan_img.header.stamp)
    timestamps_us = _azimuth_times_us(stamps, header_us) if np.any(stamps) else np.full(rows, header_us, np.int64)
    check_oxford_rows(timestamps_us, encoder, encoder_size, _failing(source), BAG_HINTS)
    return make_radar_scan(
        timestamps_us,
        encoder,
        pixels.astype(np.float32),
        range_resolution_m=range_resolution_m,
        range_offset_m=range_offset_m,
        encoder_size=encoder_size,
        azimuth_direction=azimuth_direction,
    )


def _config_value(msg: Any, name: str, kind: str) -> float | None:
    """A field of a radar configuration message; legacy drivers pack values as network-order uint8[]."""
    value = getattr(msg, name, None)
    if value is None:
        return None
    if isinstance(value, (np.float32, float)) and kind == "float":
        return float(str(np.float32(value)))  # float32 fields: 0.0438, not 0.043800000101327896
    if isinstance(value, (int, float, np.integer, np.floating)):
        return float(value)
    raw = np.asarray(value, dtype=np.uint8).tobytes()
    if not raw:
        return None
    if len(raw) == 2:
        return float(np.frombuffer(raw, ">u2")[0])
    if len(raw) == 4:
        return float(np.frombuffer(raw, ">f4" if kind == "float" else ">u4")[0])
    if len(raw) == 8:
        return float(np.frombuffer(raw, ">f8" if kind == "float" else ">u8")[0])
    return None


def radar_config_from_msg(msg: Any, source: str = "radar configuration") -> RadarConfig:
    """navtech_msgs/RadarConfigurationMsg -> RadarConfig.

    bin_size is metres in the IA SDK's ROS 2 messages; the Colossus protocol (and some drivers
    that copy it) give it in tenths of a millimetre (438 for 4.38 cm). A value above 1 can only
    be the latter: no Navtech bin is a metre long.
    """
    bin_size = _config_value(msg, "bin_size", "float")
    if bin_size is None or not np.isfinite(bin_size) or bin_size <= 0:
        raise SensorFileError(f"{source}: configuration message has no usable bin_size ({bin_size})")
    resolution = bin_size / 10_000.0 if bin_size > 1.0 else bin_size
    offset = _config_value(msg, "range_offset", "float") or 0.0
    encoder_size = _config_value(msg, "encoder_size", "int")
    azimuths = _config_value(msg, "azimuth_samples", "int")
    return RadarConfig(
        range_resolution_m=float(resolution),
        range_offset_m=float(offset) if np.isfinite(offset) else 0.0,
        encoder_size=int(encoder_size) if encoder_size else None,
        azimuth_samples=int(azimuths) if azimuths else None,
    )


def pointcloud2_dtype(msg: Any, source: str = "point cloud") -> np.dtype:
    """The numpy structured dtype of one point of a PointCloud2 (fields at their real offsets)."""
    names, formats, offsets = [], [], []
    endian = ">" if bool(msg.is_bigendian) else "<"
    for f in msg.fields:
        code = POINTFIELD_DTYPES.get(int(f.datatype))
        if code is None:
            raise SensorFileError(f"{source}: field '{f.name}' has unknown PointField datatype {f.datatype}")
        if f.name in names or not f.name:
            continue  # PCL pads with unnamed '_' fields; a repeated name is unreadable: keep the first
        count = max(int(f.count), 1)
        names.append(f.name)
        formats.append((endian + code, (count,)) if count > 1 else endian + code)
        offsets.append(int(f.offset))
    point_step = int(msg.point_step)
    try:
        return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": point_step})
    except ValueError as exc:
        raise SensorFileError(f"{source}: fields do not fit in point_step {point_step} ({exc})") from None


def pointcloud2_to_array(msg: Any, source: str = "point cloud") -> NDArray[np.void]:
    """(height * width,) structured array of a PointCloud2's points (row padding removed)."""
    dtype = pointcloud2_dtype(msg, source)
    height, width = int(msg.height), int(msg.width)
    point_step, row_step = int(msg.point_step), int(msg.row_step or msg.point_step * msg.width)
    data = np.frombuffer(np.asarray(msg.data, dtype=np.uint8).tobytes(), dtype=np.uint8)
    if height * width == 0:
        return np.zeros(0, dtype=dtype)
    need = (height - 1) * row_step + width * point_step
    if data.size < need or row_step < width * point_step:
        raise SensorFileError(
            f"{source}: cloud of {height} x {width} points (point_step {point_step}, row_step {row_step})"
            f" needs {need} bytes, the message holds {data.size}"
        )
    if row_step == width * point_step:
        return np.frombuffer(data[: height * row_step].tobytes(), dtype=dtype)
    # Rows padded beyond width * point_step: view each row, then join them.
    rows = [data[r * row_step : r * row_step + width * point_step] for r in range(height)]
    return np.frombuffer(np.concatenate(rows).tobytes(), dtype=dtype)


def _first_field(names: Sequence[str], candidates: Sequence[str]) -> str | None:
    lower = {n.lower(): n for n in names}
    for c in candidates:
        if c in lower:
            return lower[c]
    return None


def per_point_time_s(values: NDArray[np.generic], frame_us: int) -> NDArray[np.float64]:
    """A per-point time field -> seconds after the frame's stamp.

    Integer fields are nanoseconds (Ouster `t`, Livox `offset_time`), float fields seconds
    (Velodyne `time`, Hesai `timestamp`); either may be absolute (epoch) or relative: values
    beyond a day (lidar_files.ABSOLUTE_TIME_THRESHOLD_S) are absolute. Float values beyond 1e12
    can only be epoch nanoseconds (Livox's float64 `timestamp`).
    """
    t = values.astype(np.float64)
    if np.issubdtype(values.dtype, np.integer):
        t = t * 1e-9
    elif t.size and np.nanmax(np.abs(t)) > 1e12:
        t = t * 1e-9
    if t.size and np.nanmax(np.abs(t)) > ABSOLUTE_TIME_THRESHOLD_S:
        t = t - frame_us * 1e-6
    return t


def lidar_frame_from_pointcloud2(msg: Any, source: str = "point cloud") -> LidarFrame:
    """A PointCloud2 of any field layout -> LidarFrame (xyz, intensity, ring, per-point time).

    Points with a non-finite coordinate, and Ouster's (0, 0, 0) no-return points, are dropped.
    """
    points = pointcloud2_to_array(msg, source)
    names = points.dtype.names or ()
    axes = [_first_field(names, (a,)) for a in ("x", "y", "z")]
    if None in axes:
        raise SensorFileError(f"{source}: point cloud has no x, y, z fields (fields: {', '.join(names) or 'none'})")
    xyz = np.stack([points[a].astype(np.float64) for a in axes], axis=1)
    keep = np.all(np.isfinite(xyz), axis=1) & np.any(xyz != 0.0, axis=1)
    if not np.any(keep):
        raise SensorFileError(f"{source}: point cloud holds no valid point ({len(xyz)} points, all NaN or zero)")
    frame_us = stamp_to_us(msg.header.stamp)
    intensity_name = _first_field(names, _INTENSITY_NAMES) or _first_field(names, _INTENSITY_FALLBACK)
    ring_name = _first_field(names, _RING_NAMES)
    time_name = _first_field(names, _TIME_NAMES)
    kept = points[keep]
    return LidarFrame(
        timestamp_us=frame_us,
        xyz=xyz[keep],
        intensity=None if intensity_name is None else kept[intensity_name].astype(np.float64).reshape(-1),
        ring=None if ring_name is None else kept[ring_name].astype(np.int64).reshape(-1),
        time_s=None if time_name is None else per_point_time_s(kept[time_name].reshape(-1), frame_us),
    )


def imu_sample(msg: Any) -> tuple[int, tuple[float, float, float], tuple[float, float, float]]:
    """(t_us, angular velocity rad/s, linear acceleration m/s^2) of a sensor_msgs/Imu."""
    w, a = msg.angular_velocity, msg.linear_acceleration
    return stamp_to_us(msg.header.stamp), (float(w.x), float(w.y), float(w.z)), (float(a.x), float(a.y), float(a.z))


def odometry_sample(msg: Any) -> tuple[int, tuple[float, float, float], tuple[float, float, float]]:
    """(t_us, linear velocity m/s, angular velocity rad/s) of a nav_msgs/Odometry's twist."""
    v, w = msg.twist.twist.linear, msg.twist.twist.angular
    return stamp_to_us(msg.header.stamp), (float(v.x), float(v.y), float(v.z)), (float(w.x), float(w.y), float(w.z))


