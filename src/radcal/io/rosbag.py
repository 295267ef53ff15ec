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
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from radcal.errors import MissingDependencyError, RadcalError, SensorFileError
from radcal.io.lidar_files import ABSOLUTE_TIME_THRESHOLD_S
from radcal.io.radar_png import check_oxford_rows, decode_oxford_pixels, make_radar_scan
from radcal.types import ImuData, LidarFrame, RadarScan

log = logging.getLogger(__name__)

# Hints for bag radar rows that fail the Oxford checks (radcal.io.radar_png.check_oxford_rows).
BAG_HINTS = (" (a radar image in another layout?)", "give --encoder-size")

IMAGE = "sensor_msgs/msg/Image"
POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
IMU = "sensor_msgs/msg/Imu"
ODOMETRY = "nav_msgs/msg/Odometry"
RADAR_BSCAN = "navtech_msgs/msg/RadarBScanMsg"
RADAR_CONFIG = "navtech_msgs/msg/RadarConfigurationMsg"

RADAR_TYPES = (RADAR_BSCAN, IMAGE)
RADAR_TOPIC_HINTS = ("radar", "navtech", "polar", "b_scan", "bscan")
"""An Image topic is taken for the radar only when its name says so (cameras publish Images too)."""

# Navtech's ROS 2 driver messages (navtech_msgs), as the driver defines them. A bag recorded with
# them carries its own definitions (ROS 1, MCAP, Jazzy .db3) and those win; these are for bags
# that carry none.
NAVTECH_MSG_DEFINITIONS = {
    RADAR_BSCAN: """\
# B scan of one rotation and its per-azimuth metadata
sensor_msgs/Image b_scan_img
uint16[] encoder_values
uint64[] timestamps
""",
    RADAR_CONFIG: """\
std_msgs/Header header
uint16 azimuth_samples
uint16 encoder_size
uint16 azimuth_offset
float32 bin_size
uint16 range_in_bins
uint16 expected_rotation_rate
float32 range_gain
float32 range_offset
""",
}

# sensor_msgs/PointField datatypes -> numpy scalar types.
POINTFIELD_DTYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
_INTENSITY_NAMES = ("intensity", "intensities", "i")
_INTENSITY_FALLBACK = ("reflectivity", "signal")
_RING_NAMES = ("ring", "channel", "laser_id", "ring_id", "line", "beam")
_TIME_NAMES = ("t", "time", "timestamp", "offset_time", "time_offset", "timeoffset", "time_stamp")


def _rosbags() -> Any:
    """The rosbags package, or MissingDependencyError with an install hint."""
    try:
        import rosbags  # noqa: F401
        import rosbags.rosbag1  # noqa: F401
        import rosbags.rosbag2  # noqa: F401
        import rosbags.typesys  # noqa: F401
    except ImportError:
        raise MissingDependencyError(
            "reading ROS bags needs the rosbags package: pip install 'rosbags>=0.9.23'"
        ) from None
    return rosbags


def normalize_msgtype(msgtype: str) -> str:
    """ROS 1 'pkg/Type' -> 'pkg/msg/Type' (rosbags' spelling for both ROS versions)."""
    parts = msgtype.strip().split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return msgtype.strip()


def stamp_to_us(stamp: Any) -> int:
    """A builtin_interfaces/Time (sec, nanosec) or ROS 1 time (sec, nsec) in integer microseconds."""
    nanosec = getattr(stamp, "nanosec", None)
    if nanosec is None:
        nanosec = getattr(stamp, "nsec", 0)
    return int(stamp.sec) * 1_000_000 + int(nanosec) // 1000


# --- records ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag: its name, message type (pkg/msg/Type) and message count."""

    topic: str
    msgtype: str
    count: int

    def __str__(self) -> str:
        return f"{self.topic} ({self.msgtype}, {self.count} msgs)"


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


# --- opening a bag ----------------------------------------------------------------------------


def bag_kind(path: Path) -> str:
    """'ros1' or 'ros2' for a path, or SensorFileError saying what a bag looks like."""
    if path.is_dir():
        if (path / "metadata.yaml").is_file():
            return "ros2"
        raise SensorFileError("not a ROS bag: a ROS 2 bag folder holds a metadata.yaml", path)
    if not path.exists():
        raise SensorFileError("bag not found", path)
    suffix = path.suffix.lower()
    if suffix == ".bag":
        return "ros1"
    if suffix in (".db3", ".mcap"):
        return "ros2"
    raise SensorFileError(
        f"not a ROS bag (suffix '{suffix}'; expected .bag, .db3, .mcap or a ROS 2 bag folder)", path
    )


def _msgdef_text(connection: Any) -> tuple[str, str]:
    """(format, text) of a connection's message definition: format 'msg', 'idl' or '' (none).

    rosbags 0.9 stores the definition as a str, 0.10+ as MessageDefinition(format, data).
    """
    msgdef = connection.msgdef
    if msgdef is None:
        return "", ""
    if isinstance(msgdef, str):
        text = msgdef
        fmt = "idl" if ("module " in text and "struct " in text) else "msg"
        return (fmt if text.strip() else ""), text
    data = getattr(msgdef, "data", "") or ""
    fmt_name = str(getattr(getattr(msgdef, "format", None), "name", "")).upper()
    if not data.strip() or fmt_name == "NONE":
        return "", ""
    return ("idl" if fmt_name == "IDL" else "msg"), data


def _fielddefs(store: Any) -> dict[str, Any]:
    """The type definitions a Typestore holds (FIELDDEFS in rosbags 0.9, fielddefs in 0.10+)."""
    defs = getattr(store, "fielddefs", None)
    if defs is None:
        defs = getattr(store, "FIELDDEFS", {})
    return dict(defs)


def build_typestore(connections: Sequence[Any], ros2: bool) -> tuple[Any, dict[str, str]]:
    """A Typestore for a bag: the bag's own definitions first, then ROS's standard types, then
    navtech_msgs from NAVTECH_MSG_DEFINITIONS; and {msgtype: why it cannot be read} for types
    still unknown.
    """
    _rosbags()
    from rosbags.typesys import Stores, TypesysError, get_types_from_idl, get_types_from_msg, get_typestore

    base = get_typestore(Stores.ROS2_HUMBLE if ros2 else Stores.ROS1_NOETIC)
    typs: dict[str, Any] = _fielddefs(base)
    from_bag: dict[str, Any] = {}
    problems: dict[str, str] = {}
    for connection in connections:
        fmt, text = _msgdef_text(connection)
        if not fmt:
            continue
        msgtype = normalize_msgtype(connection.msgtype)
        try:
            if fmt == "idl":
                parsed = {}
                sep = "=" * 80 + "\n"
                for chunk in text.split(sep) if text.startswith(sep) else [text]:
                    if chunk.startswith("IDL: "):
                        chunk = chunk.split("\n", 1)[1]
                    if chunk.strip():
                        parsed.update(get_types_from_idl(chunk))
            else:
                parsed = get_types_from_msg(text, msgtype)
        except Exception as exc:  # noqa: BLE001 - a broken definition only matters if we read it
            problems[msgtype] = f"its message definition in the bag cannot be parsed ({exc})"
            continue
        from_bag.update(parsed)
    navtech: dict[str, Any] = {}
    for msgtype, text in NAVTECH_MSG_DEFINITIONS.items():
        if msgtype not in typs and msgtype not in from_bag:
            navtech.update(get_types_from_msg(text, msgtype))
    try:  # fast: the standard store plus what the bag adds
        store = base
        store.register({**navtech, **from_bag})
    except TypesysError:  # the bag redefines a standard type: its definition wins
        typs.update(from_bag)
        typs.update({k: v for k, v in navtech.items() if k not in typs})
        store = get_typestore(Stores.EMPTY)
        store.register(typs)
    known = _fielddefs(store)
    for connection in connections:
        msgtype = normalize_msgtype(connection.msgtype)
        if msgtype not in known and msgtype not in problems:
            problems[msgtype] = "the bag carries no definition of it and it is not a standard ROS type"
    return store, problems


class BagReader:
    """One ROS 1 or ROS 2 bag, opened read-only: topics, and messages deserialised in time order.

    Use as a context manager. Every failure to read (missing, truncated or damaged file, a type
    without definition) is a SensorFileError naming the bag.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.kind = bag_kind(self.path)
        self._reader: Any = None
        self._store: Any = None
        self._problems: dict[str, str] = {}
        self._shadow: Path | None = None

    def _open_path(self) -> Path:
        """The path rosbags is given.

        rosbags 0.9 (what ouster-sdk pins) opens ROS 2 bags by folder only, and only up to
        metadata version 8; a version 9 bag (ROS 2 Jazzy on) differs in how QoS profiles are
        written, which reading ignores, so it is opened through a shadow folder whose
        metadata.yaml says version 8 (the storage files are linked, not copied).
        """
        if self.kind != "ros2":
            return self.path
        from rosbags.rosbag2 import Reader

        if "dir" in getattr(Reader, "STORAGE_PLUGINS", {}):  # rosbags >= 0.10 opens everything
            return self.path
        folder = self.path
        if self.path.is_file():
            if not (self.path.parent / "metadata.yaml").is_file():
                raise SensorFileError(
                    "this rosbags version opens ROS 2 bags by their folder (with metadata.yaml) only;"
                    " give the bag folder, or pip install 'rosbags>=0.10' to open a bare .db3/.mcap",
                    self.path,
                )
            folder = self.path.parent
        return self._shadow_if_newer(folder)

    def _shadow_if_newer(self, folder: Path) -> Path:
        import re
        import tempfile

        text = (folder / "metadata.yaml").read_text(encoding="utf-8")
        match = re.search(r"^(\s*)version:\s*(\d+)\s*$", text, flags=re.MULTILINE)
        if match is None or int(match.group(2)) <= 8:
            return folder
        shadow = Path(tempfile.mkdtemp(prefix="radcal-bag-"))
        self._shadow = shadow
        for entry in folder.iterdir():
            if entry.name != "metadata.yaml":
                (shadow / entry.name).symlink_to(entry.resolve())
        patched = text[: match.start()] + f"{match.group(1)}version: 8" + text[match.end() :]
        (shadow / "metadata.yaml").write_text(patched, encoding="utf-8")
        log.debug("%s: rosbag2 metadata version %s read as version 8 (rosbags < 0.10)", folder, match.group(2))
        return shadow

    def __enter__(self) -> "BagReader":
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def open(self) -> None:
        _rosbags()
        from rosbags.rosbag1 import Reader as Reader1
        from rosbags.rosbag2 import Reader as Reader2

        reader_cls = Reader1 if self.kind == "ros1" else Reader2
        try:
            reader = reader_cls(self._open_path())
            reader.open()
        except RadcalError:
            self.close()
            raise
        except Exception as exc:  # noqa: BLE001 - rosbags raises many kinds on a damaged file
            self.close()
            raise SensorFileError(f"cannot open ROS bag, it is truncated or damaged ({_reason(exc)})", self.path) from None
        self._reader = reader
        self._store, self._problems = build_typestore(reader.connections, ros2=self.kind == "ros2")

    def close(self) -> None:
        try:
            if self._reader is not None:
                self._reader.close()
        finally:
            self._reader = None
            if self._shadow is not None:
                import shutil

                shutil.rmtree(self._shadow, ignore_errors=True)
                self._shadow = None

    @property
    def topics(self) -> dict[str, TopicInfo]:
        """Every topic of the bag, by name."""
        counts: dict[str, int] = {}
        types: dict[str, str] = {}
        for connection in self._reader.connections:
            counts[connection.topic] = counts.get(connection.topic, 0) + int(connection.msgcount)
            types[connection.topic] = normalize_msgtype(connection.msgtype)
        return {t: TopicInfo(t, types[t], counts[t]) for t in sorted(counts)}

    def check_readable(self, topic: str) -> None:
        """SensorFileError when `topic`'s message type cannot be deserialised."""
        msgtype = self.topics[topic].msgtype
        if msgtype in self._problems:
            raise SensorFileError(f"cannot read topic {topic}: unknown message type {msgtype}: {self._problems[msgtype]}", self.path)

    def messages(self, topics: Sequence[str]) -> Iterator[tuple[str, int, Any]]:
        """(topic, recorder time ns, message) of `topics`, in recorder-time order."""
        wanted = set(topics)
        for topic in wanted:
            self.check_readable(topic)
        connections = [c for c in self._reader.connections if c.topic in wanted]
        if not connections:
            return
        deserialize = self._store.deserialize_ros1 if self.kind == "ros1" else self._store.deserialize_cdr
        try:
            for connection, t_ns, raw in self._reader.messages(connections=connections):
                msgtype = normalize_msgtype(connection.msgtype)
                try:
                    msg = deserialize(raw, msgtype)
                except Exception as exc:  # noqa: BLE001
                    raise SensorFileError(
                        f"cannot decode a {msgtype} message on {connection.topic} at {t_ns} ns ({_reason(exc)})", self.path
                    ) from None
                yield connection.topic, int(t_ns), msg
        except RadcalError:
            raise
        except Exception as exc:  # noqa: BLE001 - a chunk cut off mid-way, a damaged page, ...
            raise SensorFileError(f"cannot read ROS bag messages, the file is truncated or damaged ({_reason(exc)})", self.path) from None


def _reason(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{exc.__class__.__name__}: {text}" if text else exc.__class__.__name__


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


def pointcloud2_to_array(msg: Any, source: str = "point cloud") -> NDArray[Any]:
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


def per_point_time_s(values: NDArray[Any], frame_us: int) -> NDArray[np.float64]:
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
    xyz = np.stack([points[a].astype(np.float64) for a in axes], axis=1)  # type: ignore[index]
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


# --- topic choice -----------------------------------------------------------------------------


@dataclass(frozen=True)
class BagTopics:
    """The topics an import reads from one bag (None: the bag has none of that kind)."""

    radar: TopicInfo
    lidar: TopicInfo
    imu: TopicInfo | None = None
    odometry: TopicInfo | None = None
    radar_config: TopicInfo | None = None


def _listing(topics: dict[str, TopicInfo]) -> str:
    return "; ".join(str(t) for t in topics.values()) or "no topics"


def _pick(
    topics: dict[str, TopicInfo],
    kind: str,
    msgtypes: Sequence[str],
    override: str | None,
    option: str,
    path: Path,
    required: bool,
    hints: Sequence[str] = (),
) -> TopicInfo | None:
    if override is not None:
        if override not in topics:
            raise SensorFileError(f"{option} {override}: no such topic in the bag (it holds: {_listing(topics)})", path)
        info = topics[override]
        if info.msgtype not in msgtypes:
            raise SensorFileError(
                f"{option} {override} is of unknown message type {info.msgtype} for the {kind}"
                f" (radcal reads {', '.join(msgtypes)})",
                path,
            )
        return info
    candidates = []
    for msgtype in msgtypes:
        of_type = [t for t in topics.values() if t.msgtype == msgtype]
        if msgtype == IMAGE and hints:
            of_type = [t for t in of_type if any(h in t.topic.lower() for h in hints)]
        if of_type:
            candidates = of_type
            break
    if len(candidates) == 1:
        return candidates[0]
    if not candidates:
        if not required:
            return None
        looked = " or ".join(msgtypes) + (" (an Image topic named like " + "/".join(hints) + ")" if hints else "")
        raise SensorFileError(
            f"no {kind} topic in the bag (looked for {looked}); it holds: {_listing(topics)}; name one with {option}",
            path,
        )
    raise SensorFileError(
        f"several {kind} topics, choose one with {option}: {'; '.join(str(c) for c in candidates)}", path
    )


def select_topics(
    topics: dict[str, TopicInfo],
    path: str | Path,
    *,
    radar_topic: str | None = None,
    lidar_topic: str | None = None,
    imu_topic: str | None = None,
    odometry_topic: str | None = None,
) -> BagTopics:
    """Choose the radar, lidar, IMU and odometry topics by message type (overrides win).

    A missing radar or lidar, an override naming an absent topic or an unknown message type, and
    an ambiguous choice (two lidars) are each one SensorFileError that lists what the bag holds.
    """
    path = Path(path)
    radar = _pick(topics, "radar", RADAR_TYPES, radar_topic, "--radar-topic", path, True, RADAR_TOPIC_HINTS)
    lidar = _pick(topics, "lidar", (POINTCLOUD2,), lidar_topic, "--lidar-topic", path, True)
    imu = _pick(topics, "IMU", (IMU,), imu_topic, "--imu-topic", path, False)
    odometry = _pick(topics, "odometry", (ODOMETRY,), odometry_topic, "--odom-topic", path, False)
    configs = [t for t in topics.values() if t.msgtype == RADAR_CONFIG or t.msgtype.endswith("/RadarConfigurationMessage")]
    assert radar is not None and lidar is not None
    return BagTopics(radar=radar, lidar=lidar, imu=imu, odometry=odometry, radar_config=configs[0] if configs else None)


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
    from radcal.config import DatasetConfig, ImuSpec, validate_config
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
    config = validate_config(DatasetConfig, doc, "dataset settings")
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
            data = odometry_from_samples(samples)
            write_text_atomic(writer.root / scene_name(index) / "odometry.csv", odometry_to_csv(data))
            summary.count(scene_name(index), "odometry", len(data.t_us))
    return scene_offset + last_scene + 1
