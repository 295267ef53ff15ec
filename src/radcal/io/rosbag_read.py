"""Reading ROS 1 and ROS 2 bags (radcal.io.rosbag): the message type names, the typestore
(with the Navtech definitions a bag may lack) and BagReader, which lists topics and yields messages."""

from __future__ import annotations

import logging
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from radcal.errors import MissingDependencyError, RadcalError, SensorFileError

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

log = logging.getLogger(__name__)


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
    nanosec: Any = getattr(stamp, "nanosec", None)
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


def build_typestore(connections: Sequence[Any], ros2: bool) -> tuple[Typestore, dict[str, str]]:
    """A Typestore for a bag: the bag's own definitions first, then ROS's standard types, then
    navtech_msgs from NAVTECH_MSG_DEFINITIONS; and {msgtype: why it cannot be read} for types
    still unknown.
    """
    _rosbags()
    from rosbags.typesys import (
        Stores,
        TypesysError,
        get_types_from_idl,
        get_types_from_msg,
        get_typestore,
    )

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

    def __enter__(self) -> BagReader:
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


