"""Lidar frames from files: .bin (float32 records), .pcd, .ply, .npy, .csv -> LidarFrame.

Field names, per-point time and the frame built from named columns: radcal.io.lidar_columns.

Where the fields are declared rather than named by the file (.bin, header-less .csv, unstructured
.npy), a wrong declaration reads garbage silently (3 floats a point read as 4: z of +-27 m,
negative intensities), so the frame is checked for plausibility (check_plausible) and refused
with the fields assumed and how to set them, unless check_plausibility=False (dataset.yaml's
lidar.check_plausibility).

Points whose x, y or z is NaN or infinite are dropped (organised clouds - Ouster, PCL - mark a
missing return that way; they carry no information), and their count is logged. A file with no
finite point left is a SensorFileError: an empty frame is never a valid answer.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from radcal.errors import MissingDependencyError, SensorFileError
from radcal.io.atomic import write_bytes_atomic
from radcal.io.lidar_columns import (  # noqa: F401  (public here before the split)
    ABSOLUTE_TIME_THRESHOLD_S,
    BOREAS_BIN_FIELDS,
    DEFAULT_BIN_FIELDS,
    LIDAR_SUFFIXES,
    RADIATE_CSV_FIELDS,
    canonical_field,
    frame_from_columns,
)
from radcal.io.plausibility import check_plausible
from radcal.types import LidarFrame

# --- readers, one per format ----------------------------------------------------------------


def read_lidar_bin(
    path: str | Path, fields: Sequence[str] | None = None, timestamp_us: int | None = None,
    check_plausibility: bool = True,
) -> LidarFrame:
    """float32 records of len(fields) values each (default x, y, z, intensity; Boreas: BOREAS_BIN_FIELDS)."""
    path = Path(path)
    fields = tuple(fields or DEFAULT_BIN_FIELDS)
    record = 4 * len(fields)
    size = path.stat().st_size
    if size == 0:
        raise SensorFileError("lidar .bin file is empty (0 bytes)", path)
    if size % record:
        raise SensorFileError(
            f"size {size} bytes is not a multiple of the {record}-byte record of {len(fields)} float32 fields"
            f" ({', '.join(fields)}); are the declared lidar fields right?",
            path,
        )
    values = np.fromfile(path, dtype="<f4").reshape(-1, len(fields))
    frame = frame_from_columns({name: values[:, k] for k, name in enumerate(fields)}, path, timestamp_us)
    layout = f"float32 records of {len(fields)} fields"
    return check_plausible(frame, fields, path, layout) if check_plausibility else frame


def _pcd_header(path: Path) -> dict[str, list[str]]:
    """The PCD header's keys (upper case) and values, checked enough to give clear messages."""
    header: dict[str, list[str]] = {}
    with open(path, "rb") as fh:
        for _ in range(64):
            raw = fh.readline(4096)
            if not raw:
                break
            line = raw.decode("ascii", errors="replace").strip()
            if not line or line.startswith("#"):
                continue
            key, _, value = line.partition(" ")
            header[key.upper()] = value.split()
            if key.upper() == "DATA":
                break
    if "DATA" not in header:
        raise SensorFileError("not a PCD file: no DATA line in its header", path)
    for key in ("FIELDS", "SIZE", "TYPE"):
        if key not in header:
            raise SensorFileError(f"PCD header has no {key} line", path)
    encoding = (header["DATA"] or ["(none)"])[0].lower()
    if encoding not in ("ascii", "binary", "binary_compressed"):
        raise SensorFileError(
            f"unknown PCD encoding 'DATA {encoding}' (expected ascii, binary or binary_compressed)", path
        )
    fields, sizes, types = header["FIELDS"], header["SIZE"], header["TYPE"]
    counts = header.get("COUNT", ["1"] * len(fields))
    if not (len(fields) == len(sizes) == len(types) == len(counts)):
        raise SensorFileError(
            f"PCD header lists {len(fields)} FIELDS but {len(sizes)} SIZE, {len(types)} TYPE, {len(counts)} COUNT", path
        )
    valid_types = {("F", "4"), ("F", "8"), ("F", "2"), ("U", "1"), ("U", "2"), ("U", "4"), ("U", "8"),
                   ("I", "1"), ("I", "2"), ("I", "4"), ("I", "8")}  # fmt: skip
    for name, size, kind in zip(fields, sizes, types):
        if (kind.upper(), size) not in valid_types:
            raise SensorFileError(f"PCD field '{name}' has unknown type {kind} of size {size}", path)
    return header


def read_lidar_pcd(path: str | Path, timestamp_us: int | None = None) -> LidarFrame:
    """A PCD file (v0.5-0.7; ascii, binary or binary_compressed; any field set) through pypcd4."""
    path = Path(path)
    if path.stat().st_size == 0:
        raise SensorFileError("PCD file is empty (0 bytes)", path)
    header = _pcd_header(path)
    try:
        import pypcd4
    except ImportError:  # pragma: no cover - a dependency
        raise MissingDependencyError("reading .pcd needs pypcd4: pip install pypcd4", path) from None
    # pypcd4 raises what numpy, lzf and pydantic raise on a damaged file; each means "cannot decode".
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # numpy's "input contained no data": the count check below says it
            cloud = pypcd4.PointCloud.from_path(path)
        data = cloud.pc_data
        expected = int(cloud.metadata.points)
    except Exception as exc:  # noqa: BLE001
        reason = str(exc).splitlines()[0] if str(exc) else exc.__class__.__name__
        raise SensorFileError(f"cannot decode PCD ({header['DATA'][0]}): {reason}", path) from None
    if len(data) != expected:
        raise SensorFileError(f"PCD is truncated: header says {expected} points, data holds {len(data)}", path)
    names = data.dtype.names or ()
    return frame_from_columns({n: data[n] for n in names}, path, timestamp_us)


_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip


def _ply_header(fh, path: Path) -> tuple[str, list[tuple[str, int, list[tuple[str, str]]]]]:
    """(format, [(element name, count, [(property, numpy type)])]) of a PLY header."""
    if fh.readline().strip() != b"ply":
        raise SensorFileError("not a PLY file (it does not start with 'ply')", path)
    fmt = ""
    elements: list[tuple[str, int, list[tuple[str, str]]]] = []
    for _ in range(10_000):
        raw = fh.readline()
        if not raw:
            raise SensorFileError("PLY header has no end_header line", path)
        words = raw.decode("ascii", errors="replace").split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "end_header":
            break
        if words[0] == "format" and len(words) >= 2:
            fmt = words[1]
        elif words[0] == "element" and len(words) == 3 and words[2].isdigit():
            elements.append((words[1], int(words[2]), []))
        elif words[0] == "property" and elements:
            if words[1] == "list":
                raise SensorFileError(f"PLY element '{elements[-1][0]}' has a list property; only point clouds are read", path)
            if len(words) != 3 or words[1] not in _PLY_TYPES:
                raise SensorFileError(f"PLY property line '{' '.join(words)}' has an unknown type", path)
            elements[-1][2].append((words[2], _PLY_TYPES[words[1]]))
        else:
            raise SensorFileError(f"unexpected PLY header line '{' '.join(words)[:60]}'", path)
    else:
        raise SensorFileError("PLY header has no end_header line", path)
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise SensorFileError(f"unknown PLY format '{fmt}' (expected ascii, binary_little_endian or binary_big_endian)", path)
    return fmt, elements


def read_lidar_ply(path: str | Path, timestamp_us: int | None = None) -> LidarFrame:
    """A PLY point cloud: the `vertex` element's scalar properties (ascii or binary).

    Own reader rather than Open3D's: on a truncated file Open3D warns on stdout and returns
    uninitialised memory as points (measured), which would be a silently wrong answer.
    """
    path = Path(path)
    if path.stat().st_size == 0:
        raise SensorFileError("PLY file is empty (0 bytes)", path)
    with open(path, "rb") as fh:
        fmt, elements = _ply_header(fh, path)
        body = fh.read()
    names = [e[0] for e in elements]
    if "vertex" not in names:
        raise SensorFileError("PLY file has no vertex element", path)
    endian = ">" if fmt == "binary_big_endian" else "<"
    offset = 0
    lines = body.splitlines() if fmt == "ascii" else []
    for name, count, props in elements:
        if not props:
            raise SensorFileError(f"PLY element '{name}' has no properties", path)
        dtype = np.dtype([(p, endian + t) for p, t in props])
        if fmt == "ascii":
            rows = lines[offset : offset + count]
            offset += count
            if name != "vertex":
                continue
            if len(rows) != count:
                raise SensorFileError(f"PLY is truncated: header says {count} vertices, the file holds {len(rows)}", path)
            try:
                table = np.array([[float(v) for v in r.split()] for r in rows], dtype=np.float64).reshape(count, len(props))
            except ValueError:
                raise SensorFileError(f"PLY vertex lines do not hold {len(props)} numbers each", path) from None
            columns = {p: table[:, k] for k, (p, _) in enumerate(props)}
        else:
            size = dtype.itemsize * count
            if name != "vertex":
                offset += size
                continue
            if len(body) - offset < size:
                raise SensorFileError(
                    f"PLY is truncated: {count} vertices need {size} bytes, the file holds {max(len(body) - offset, 0)}", path
                )
            data = np.frombuffer(body, dtype=dtype, count=count, offset=offset)
            columns = {p: data[p] for p in dtype.names or ()}
        return frame_from_columns(columns, path, timestamp_us)
    raise AssertionError("unreachable")  # pragma: no cover


def _columns_from_matrix(values: NDArray, fields: Sequence[str] | None, path: Path, what: str) -> dict[str, NDArray]:
    if values.ndim != 2:
        raise SensorFileError(f"{what} must be a 2D array of points x fields, got shape {values.shape}", path)
    num_cols = values.shape[1]
    if fields is None:
        defaults = {3: ("x", "y", "z"), 4: DEFAULT_BIN_FIELDS, 5: RADIATE_CSV_FIELDS, 6: BOREAS_BIN_FIELDS}
        if num_cols not in defaults:
            raise SensorFileError(f"{what} has {num_cols} columns and no field names; declare the lidar fields", path)
        fields = defaults[num_cols]
    if len(fields) != num_cols:
        raise SensorFileError(f"{what} has {num_cols} columns but {len(fields)} fields are declared ({', '.join(fields)})", path)
    return {name: values[:, k] for k, name in enumerate(fields)}


def read_lidar_npy(
    path: str | Path, fields: Sequence[str] | None = None, timestamp_us: int | None = None,
    check_plausibility: bool = True,
) -> LidarFrame:
    """A .npy array: structured (field names from its dtype) or (N, k) with declared or default fields."""
    path = Path(path)
    try:
        values = np.load(path, allow_pickle=False)
    except Exception as exc:  # noqa: BLE001 - numpy raises ValueError/OSError/EOFError on damaged files
        raise SensorFileError(f"cannot read .npy ({exc})", path) from None
    if values.dtype.names:
        return frame_from_columns({n: values[n] for n in values.dtype.names}, path, timestamp_us)
    if not np.issubdtype(values.dtype, np.number):
        raise SensorFileError(f".npy array has non-numeric dtype {values.dtype}", path)
    columns = _columns_from_matrix(values, fields, path, ".npy array")
    frame = frame_from_columns(columns, path, timestamp_us)
    return check_plausible(frame, list(columns), path, f"{len(columns)} columns") if check_plausibility else frame


def read_lidar_csv(
    path: str | Path, fields: Sequence[str] | None = None, timestamp_us: int | None = None,
    check_plausibility: bool = True,
) -> LidarFrame:
    """A comma-separated file; a first line with names is the header, else fields as declared or by
    column count (5 columns: RADIATE's x, y, z, intensity, ring)."""
    path = Path(path)
    with open(path, encoding="utf-8", errors="replace") as fh:
        first = fh.readline()
    if not first.strip():
        raise SensorFileError("CSV file is empty", path)
    tokens = [t.strip() for t in first.split(",")]
    has_header = any(not _is_number(t) for t in tokens)
    try:
        values = np.loadtxt(path, delimiter=",", skiprows=1 if has_header else 0, ndmin=2, dtype=np.float64)
    except ValueError as exc:
        raise SensorFileError(f"cannot parse CSV as numbers ({exc})", path) from None
    if has_header:  # the file names its columns: nothing is assumed
        return frame_from_columns(_columns_from_matrix(values, tokens, path, "CSV"), path, timestamp_us)
    columns = _columns_from_matrix(values, fields, path, "CSV")
    frame = frame_from_columns(columns, path, timestamp_us)
    return check_plausible(frame, list(columns), path, f"{len(columns)} CSV columns") if check_plausibility else frame


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def read_lidar(
    path: str | Path, fields: Sequence[str] | None = None, timestamp_us: int | None = None,
    check_plausibility: bool = True,
) -> LidarFrame:
    """Read one lidar frame; the format follows the suffix (.bin .pcd .ply .npy .csv).

    fields: the column names of a .bin (required unless x, y, z, intensity), .npy or header-less
    .csv; PCD, PLY and structured .npy name their own fields. check_plausibility: refuse a frame
    whose declared fields make it implausible (check_plausible).
    """
    path = Path(path)
    if not path.is_file():
        raise SensorFileError("lidar file not found" if not path.exists() else "not a file", path)
    suffix = path.suffix.lower()
    if suffix == ".bin":
        return read_lidar_bin(path, fields, timestamp_us, check_plausibility)
    if suffix == ".pcd":
        return read_lidar_pcd(path, timestamp_us)
    if suffix == ".ply":
        return read_lidar_ply(path, timestamp_us)
    if suffix == ".npy":
        return read_lidar_npy(path, fields, timestamp_us, check_plausibility)
    if suffix == ".csv":
        return read_lidar_csv(path, fields, timestamp_us, check_plausibility)
    raise SensorFileError(f"unknown lidar file type '{suffix}' (expected one of {', '.join(LIDAR_SUFFIXES)})", path)


# --- writing ----------------------------------------------------------------------------------


def lidar_frame_to_records(frame: LidarFrame, fields: Sequence[str] = DEFAULT_BIN_FIELDS) -> NDArray[np.float32]:
    """(N, len(fields)) float32 of a frame, columns in `fields` order."""
    columns = []
    for name in fields:
        key = canonical_field(name)
        if key in ("x", "y", "z"):
            values: NDArray[np.generic] | None = frame.xyz[:, "xyz".index(key)]
        elif key == "intensity":
            values = frame.intensity
        elif key == "ring":
            values = frame.ring
        elif key == "time":
            values = frame.time_s
        else:
            raise SensorFileError(f"cannot write unknown lidar field '{name}' (known: x, y, z, intensity, ring, time)")
        if values is None:
            raise SensorFileError(f"lidar frame at {frame.timestamp_us} us has no '{name}' to write (its fields: {', '.join(frame.fields)})")
        columns.append(np.asarray(values, dtype=np.float32))
    return np.stack(columns, axis=1)


def write_lidar_bin(path: str | Path, frame: LidarFrame, fields: Sequence[str] = DEFAULT_BIN_FIELDS) -> Path:
    """Write a frame as float32 records of `fields` (atomically); read_lidar_bin reads it back.

    float32 keeps about 7 digits: exact for points given as float32, ~1e-6 m at 10 m otherwise.
    """
    records = np.ascontiguousarray(lidar_frame_to_records(frame, fields), dtype="<f4")
    return write_bytes_atomic(path, records.tobytes())
