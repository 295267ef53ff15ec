"""Ouster captures (.pcap with its metadata .json, or .osf) -> LidarFrame, through ouster-sdk.

ouster-sdk is the optional extra `radcal[ouster]` (pip install 'radcal[ouster]'); it is imported
only here, when a capture is read. Note that every ouster-sdk release pins rosbags==0.9.23;
radcal.io.rosbag works with that version as with 0.10+, only MCAP *writing* needs rosbags 0.10+.

Each frame keeps the sensor's structure in LidarFrame terms: ring = beam row (0 = top), per-point
time = the column's timestamp after the frame's first valid column, and points without a return
(range 0) are dropped. Intensity is the SIGNAL channel, or REFLECTIVITY in profiles without it
(the low-bandwidth profile). Coordinates are ouster-sdk's XYZLut output, in metres, in the
sensor frame.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from radcal.errors import MissingDependencyError, SensorFileError
from radcal.types import LidarFrame

log = logging.getLogger(__name__)

INSTALL_HINT = "reading Ouster captures needs ouster-sdk: pip install 'radcal[ouster]' (or pip install ouster-sdk)"
_EPOCH_NS = 10**17  # 1973: a column timestamp below this is the sensor's own clock, not UTC


def _sdk() -> tuple[Any, Any]:
    """(open_source, core) of ouster-sdk, whichever release is installed (0.11+ or 1.x)."""
    try:
        from ouster.sdk import open_source
    except ImportError:
        raise MissingDependencyError(INSTALL_HINT) from None
    try:
        from ouster.sdk import core
    except ImportError:  # ouster-sdk < 0.14 kept these in ouster.sdk.client
        from ouster.sdk import client as core
    return open_source, core


def find_metadata(pcap: Path) -> Path:
    """The sensor metadata .json of a .pcap: same stem, else the only .json beside it."""
    same = pcap.with_suffix(".json")
    if same.is_file():
        return same
    candidates = sorted(pcap.parent.glob("*.json"))
    if len(candidates) == 1:
        return candidates[0]
    listed = ", ".join(c.name for c in candidates) or "none"
    raise SensorFileError(f"no sensor metadata for this capture; give it with --meta (JSON files here: {listed})", pcap)


@dataclass
class OusterCapture:
    """An opened Ouster capture: rows (beams) x columns per frame, and its frames on iteration."""

    path: Path
    metadata: Path | None
    rows: int
    columns: int
    _source: Any
    _core: Any

    def __iter__(self) -> Iterator[LidarFrame]:
        for item in self._source:
            scan = _single_scan(item)
            if scan is None:
                continue
            yield scan_to_frame(scan, self._xyz, self._core, f"{self.path} frame {getattr(scan, 'frame_id', '?')}")

    def __post_init__(self) -> None:
        self._xyz = self._core.XYZLut(self._info)

    @property
    def _info(self) -> Any:
        info = getattr(self._source, "sensor_info", None)
        if isinstance(info, (list, tuple)):
            return info[0]
        return info if info is not None else self._source.metadata

    def close(self) -> None:
        close = getattr(self._source, "close", None)
        if callable(close):
            close()


def _single_scan(item: Any) -> Any:
    """ouster-sdk 1.x yields a FrameSet (one scan per sensor), older releases a LidarScan."""
    if hasattr(item, "h") and hasattr(item, "w"):
        return item
    try:
        scans = [s for s in item if s is not None]
    except TypeError:
        return None
    return scans[0] if scans else None


def open_ouster(path: str | Path, metadata: str | Path | None = None) -> OusterCapture:
    """Open a .pcap (with its metadata .json) or .osf capture; SensorFileError when unreadable."""
    path = Path(path)
    if not path.is_file():
        raise SensorFileError("Ouster capture not found" if not path.exists() else "not a file", path)
    suffix = path.suffix.lower()
    if suffix not in (".pcap", ".osf"):
        raise SensorFileError(f"not an Ouster capture (suffix '{suffix}'; expected .pcap or .osf)", path)
    open_source, core = _sdk()
    meta = None
    if suffix == ".pcap":
        meta = Path(metadata) if metadata is not None else find_metadata(path)
        if not meta.is_file():
            raise SensorFileError("sensor metadata file not found", meta)
    try:
        kwargs: dict[str, Any] = {"meta": [str(meta)]} if meta is not None else {}
        source = open_source(str(path), **kwargs)
    except Exception as exc:  # noqa: BLE001 - ouster-sdk raises RuntimeError, ValueError, its own kinds
        raise SensorFileError(f"ouster-sdk cannot open the capture ({exc.__class__.__name__}: {exc})", path) from None
    info = getattr(source, "sensor_info", None)
    info = info[0] if isinstance(info, (list, tuple)) else (info if info is not None else source.metadata)
    fmt = info.format
    return OusterCapture(path, meta, int(fmt.pixels_per_column), int(fmt.columns_per_frame), source, core)


def _channel(scan: Any, core: Any, *names: str) -> np.ndarray | None:
    fields = set(scan.fields)
    for name in names:
        if name in fields:
            return np.asarray(scan.field(name))
        attr = getattr(getattr(core, "ChanField", None), name, None)
        if attr is not None and str(attr) in fields:
            return np.asarray(scan.field(attr))
    return None


def scan_to_frame(scan: Any, xyz_lut: Any, core: Any, source: str = "Ouster scan") -> LidarFrame:
    """One ouster-sdk LidarScan (rows x columns) -> LidarFrame of its returns."""
    range_mm = _channel(scan, core, "RANGE")
    if range_mm is None:
        raise SensorFileError(f"{source}: scan has no RANGE channel")
    xyz = np.asarray(xyz_lut(range_mm), dtype=np.float64)  # (rows, columns, 3)
    rows, columns = range_mm.shape
    column_ns = np.asarray(scan.timestamp, dtype=np.int64)
    valid_columns = np.asarray(scan.status, dtype=np.int64) & 1 if hasattr(scan, "status") else np.ones(columns, np.int64)
    if not np.any(valid_columns):
        raise SensorFileError(f"{source}: scan has no valid column")
    first = int(np.flatnonzero(valid_columns)[0])
    t0_ns = int(column_ns[first])
    if t0_ns < _EPOCH_NS:  # sensor clock (time since boot): use the capture's packet time instead
        packet_ns = getattr(scan, "get_first_valid_packet_timestamp", None)
        frame_ns = int(packet_ns()) if callable(packet_ns) else t0_ns
    else:
        frame_ns = t0_ns
    keep = (range_mm > 0) & (valid_columns[None, :] > 0)
    intensity = _channel(scan, core, "SIGNAL", "REFLECTIVITY")
    ring = np.broadcast_to(np.arange(rows)[:, None], (rows, columns))
    time_s = np.broadcast_to(((column_ns - t0_ns) * 1e-9)[None, :], (rows, columns))
    return LidarFrame(
        timestamp_us=frame_ns // 1000,
        xyz=xyz[keep],
        intensity=None if intensity is None else intensity[keep].astype(np.float64),
        ring=ring[keep].astype(np.int64),
        time_s=time_s[keep].astype(np.float64),
    )


def read_ouster(path: str | Path, metadata: str | Path | None = None) -> tuple[list[LidarFrame], tuple[int, int]]:
    """Every frame of a capture, and its (rows, columns) per frame."""
    capture = open_ouster(path, metadata)
    try:
        frames = list(capture)
    finally:
        capture.close()
    if not frames:
        raise SensorFileError("capture holds no complete frame", path)
    return frames, (capture.rows, capture.columns)
