"""Public dataset folders and Ouster captures -> dataset format v1 (docs/formats.md).

- Boreas sequence (boreas-YYYY-MM-DD-HH-MM/): radar/<t_us>.png (Oxford layout; 0.0596 m bins
  before BOREAS_RESOLUTION_CHANGE_S, 0.04381 m after, as pyboreas decodes them), lidar/<t_us>.bin
  (x, y, z, intensity, ring, time: float32, time in s after the file name's stamp), and
  calib/T_radar_lidar.txt, given for Boreas's z-down radar frame (x forward, y right, z down)
  and converted here to radcal's z-up one (docs/formats.md). Range of bin i is (i + 0.5) * resolution,
  as pyboreas's polar-to-Cartesian code has it: range offset 0 in the formula of docs/formats.md.
- Oxford Radar RobotCar sequence: radar/<t_us>.png (0.0438 m), velodyne_left/<t_us>.bin (float32
  stored as 4 x N: all x, then all y, z, reflectance); extrinsics/*.txt (x y z roll pitch yaw of
  each sensor in the vehicle's z-down frame) give T_radar_lidar when present.
- RADIATE sequence: Navtech_Polar/NNNNNN.png (range rows x azimuth columns, 0.173611 m),
  Navtech_Polar.txt and velo_lidar.txt ("Frame: NNNNNN Time: <epoch s>"), velo_lidar/NNNNNN.csv
  (x, y, z, intensity, ring), and RADIATE's calibration YAML (lidar_calib T in metres, R in
  degrees), with the convention measured on shared/realdata (radcal.io.radar_png.read_radiate_png).
- Ouster .pcap (+ metadata .json) or .osf through ouster-sdk (radcal.io.ouster): lidar only.

A known extrinsic goes into dataset.yaml's initial_guess (T_radar_lidar); without one the caller
must give the initial guess, and the target size always (`dataset_keys`): no default is safe for
them, so none is invented (missing_keys_message() says how to give them). alignment_score() says in
metres how well a lidar frame placed by an extrinsic lies on the radar's bright cells.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from radcal.errors import ConfigError, DatasetError, SensorFileError
from radcal.geometry import transform_points
from radcal.io.calib_files import (  # noqa: F401  (public here before the split)
    BOREAS_RESOLUTION_AFTER_M,
    BOREAS_RESOLUTION_BEFORE_M,
    BOREAS_RESOLUTION_CHANGE_S,
    OXFORD_RANGE_RESOLUTION_M,
    RADIATE_LIDAR_TO_RADAR_YAW_DEG,
    RADIATE_NUM_AZIMUTHS,
    RADIATE_RANGE_RESOLUTION_M,
    Z_DOWN_TO_Z_UP,
    boreas_range_resolution,
    boreas_T_radar_lidar,
    initial_guess_of,
    read_matrix_txt,
    read_oxford_extrinsics,
    read_radiate_calib,
    read_radiate_timestamps,
)
from radcal.io.rosbag import ImportSummary
from radcal.types import LidarFrame, RadarScan

log = logging.getLogger(__name__)

KINDS = ("boreas", "oxford", "radiate", "ouster")
ProgressFn = Callable[[int, str, int], None]


# --- what the user must give ------------------------------------------------------------------

GUESS_FLAGS = "--initial-xyz X Y Z --initial-rpy ROLL PITCH YAW (T_radar_lidar in metres and degrees, tape measure or CAD)"
SIZE_FLAG = "--circumradius M (the reflector's centre-to-tip distance, docs/target.md)"


def missing_keys_message(needs_guess: bool, needs_size: bool, config_option: str | None = None) -> str | None:
    """One line saying which of the initial guess and the target size are missing and the exact flags
    that give them (or the keys of `config_option`'s file), or None when nothing is missing."""
    what = [w for w, missing in (("an initial guess", needs_guess), ("the target size", needs_size)) if missing]
    if not what:
        return None
    flags = [f for f, missing in ((GUESS_FLAGS, needs_guess), (SIZE_FLAG, needs_size)) if missing]
    keys = [k for k, missing in (("initial_guess", needs_guess), ("targets.circumradius_m", needs_size)) if missing]
    alternative = f", or set {' and '.join(keys)} in {config_option} FILE" if config_option else ""
    return f"give {' and '.join(what)} (no default is safe): pass {' and '.join(flags)}{alternative}"


def _has_key(keys: dict[str, Any], section: str, key: str) -> bool:
    block = keys.get(section)
    return isinstance(block, dict) and key in block


def require_given(
    dataset_keys: dict[str, Any] | None, has_own_calibration: bool, source: str | Path | None,
    config_option: str | None = None,
) -> None:
    """A ConfigError (before anything is written) when the initial guess or the target size is neither
    in `dataset_keys` nor, for the guess, the dataset's own calibration."""
    keys = dataset_keys or {}
    needs_guess = not has_own_calibration and not (
        _has_key(keys, "initial_guess", "xyz_m") and _has_key(keys, "initial_guess", "rpy_deg"))
    message = missing_keys_message(needs_guess, not _has_key(keys, "targets", "circumradius_m"), config_option)
    if message is not None:
        raise ConfigError(message, source)


# --- alignment score --------------------------------------------------------------------------


@dataclass(frozen=True)
class AlignmentScore:
    """How well a lidar frame placed by T_radar_lidar lies on the radar's bright cells.

    median_distance_m: median, over lidar points within `plane_band_m` of the radar plane and
    3 m to `max_range_m` away, of the distance to the nearest bright pixel of the radar's
    Cartesian image (pixels above the `bright_percentile` of those within that range). A right
    extrinsic puts walls and poles on their radar returns (RADIATE: 0.35 m); a wrong one does not.
    """

    median_distance_m: float
    num_points: int
    num_bright_pixels: int


def alignment_score(
    scan: RadarScan,
    lidar_xyz: NDArray[np.float64],
    T_radar_lidar: NDArray[np.float64],
    *,
    max_range_m: float = 50.0,
    pixel_m: float = 0.1,
    bright_percentile: float = 98.0,
    plane_band_m: float = 0.5,
) -> AlignmentScore:
    """See AlignmentScore. lidar_xyz (N, 3) in the lidar frame."""
    from scipy.spatial import cKDTree

    from radcal.io.radar_png import polar_to_cartesian

    size = int(round(2 * max_range_m / pixel_m))
    image = polar_to_cartesian(scan, size, max_range_m)
    centres = max_range_m * (1.0 - 2.0 * (np.arange(size) + 0.5) / size)
    x, y = np.meshgrid(centres, centres, indexing="ij")
    radius = np.hypot(x, y)
    ring = (radius > 3.0) & (radius < max_range_m)
    bright = ring & (image > np.percentile(image[ring], bright_percentile))
    points = transform_points(T_radar_lidar, np.asarray(lidar_xyz, dtype=np.float64))
    r = np.hypot(points[:, 0], points[:, 1])
    keep = (np.abs(points[:, 2]) < plane_band_m) & (r > 3.0) & (r < max_range_m)
    if not np.any(keep) or not np.any(bright):
        return AlignmentScore(float("inf"), int(keep.sum()), int(bright.sum()))
    distance, _ = cKDTree(np.stack([x[bright], y[bright]], axis=1)).query(points[keep, :2])
    return AlignmentScore(float(np.median(distance)), int(keep.sum()), int(bright.sum()))


# --- importers --------------------------------------------------------------------------------


def _stamped_files(folder: Path, suffix: str, what: str) -> list[tuple[int, Path]]:
    if not folder.is_dir():
        raise DatasetError(f"no {what} folder", folder)
    files = sorted((int(p.stem), p) for p in folder.iterdir() if p.suffix.lower() == suffix and p.stem.isdigit())
    if not files:
        raise DatasetError(f"no {what} files (<timestamp>{suffix}) in the folder", folder)
    return files


def _in_window(t_us: int, start_us: int | None, end_us: int | None) -> bool:
    return (start_us is None or t_us >= start_us) and (end_us is None or t_us <= end_us)


def _write(
    out: Path,
    radar: Sequence[tuple[int, Callable[[], RadarScan]]],
    lidar: Sequence[tuple[int, Callable[[], LidarFrame]]],
    radar_spec: dict[str, Any],
    lidar_fields: list[str],
    T_radar_lidar: NDArray[np.float64] | None,
    source: str,
    force: bool,
    progress: ProgressFn | None,
    extra: dict[str, Any] | None = None,
) -> ImportSummary:
    from radcal.config import DatasetConfig, validate_config
    from radcal.io.dataset import DatasetWriter, check_finite_config, check_initial_guess

    if not radar and not lidar:
        raise DatasetError("nothing to import in the time window", source)
    given = extra or {}
    require_given(given, T_radar_lidar is not None, source)
    own_calibration = T_radar_lidar is not None and "initial_guess" not in given
    doc: dict[str, Any] = {"radar": radar_spec, "lidar": {"fields": lidar_fields}, "imu": None}
    if T_radar_lidar is not None:
        doc["initial_guess"] = initial_guess_of(T_radar_lidar)
    for key, value in given.items():  # one level deep, as import_bags merges its overrides
        doc[key] = {**doc[key], **value} if isinstance(value, dict) and isinstance(doc.get(key), dict) else value
    check_finite_config(doc, "dataset settings")
    config = validate_config(DatasetConfig, doc, "dataset settings")
    check_initial_guess(config, "dataset settings")
    if not own_calibration:
        T_radar_lidar = config.initial_guess.as_matrix()  # the given guess: the alignment check scores it
    summary = ImportSummary(Path(out))
    if not radar and not radar_spec and "radar" not in given:  # a lidar-only import: nothing said the radar's settings
        r = config.radar
        summary.notes.append(
            f"radar: none imported, so dataset.yaml's radar section holds radcal's defaults (range_resolution_m "
            f"{r.range_resolution_m}, encoder_size {r.encoder_size}, azimuth_direction {r.azimuth_direction}, "
            f"elevation_beamwidth_deg {r.elevation_beamwidth_deg}): set them to your radar's before adding its scans")
    scene = "scene_00"
    summary.sources[scene] = source
    total = len(radar) + len(lidar)
    with DatasetWriter(out, config, force=force) as writer:
        for kind, items in (("radar", radar), ("lidar", lidar)):
            for _, load in items:
                if kind == "radar":
                    writer.add_radar(scene, load())  # type: ignore[arg-type]
                else:
                    writer.add_lidar(scene, load())  # type: ignore[arg-type]
                summary.count(scene, kind)
                if progress is not None:
                    progress(1, f"{kind} -> {scene}", total)
    if T_radar_lidar is not None:
        summary.notes.append("initial_guess = the dataset's own calibration (T_radar_lidar)" if own_calibration
                             else "initial_guess = as given")
        if radar and lidar:
            t_radar, load_radar = radar[0]
            _, load_lidar = min(lidar, key=lambda item: abs(item[0] - t_radar))
            score = alignment_score(load_radar(), load_lidar().xyz, T_radar_lidar)
            summary.notes.append(
                f"alignment check: placed by it, the lidar lies a median {score.median_distance_m:.2f} m from bright"
                " radar pixels (first scan; RADIATE's calibration gives 0.35 m, wrong axis conventions 1-4 m)"
            )
    return summary


def import_boreas(
    sequence: str | Path, out: str | Path, *, force: bool = False, start_us: int | None = None,
    end_us: int | None = None, progress: ProgressFn | None = None, dataset_keys: dict[str, Any] | None = None,
) -> ImportSummary:
    """A Boreas sequence folder -> dataset (one scene); calib/T_radar_lidar.txt -> initial_guess."""
    from radcal.io.lidar_files import BOREAS_BIN_FIELDS, read_lidar
    from radcal.io.radar_png import decode_radar_png

    seq = Path(sequence)
    radar_files = [(t, p) for t, p in _stamped_files(seq / "radar", ".png", "Boreas radar") if _in_window(t, start_us, end_us)]
    lidar_files = [(t, p) for t, p in _stamped_files(seq / "lidar", ".bin", "Boreas lidar") if _in_window(t, start_us, end_us)]
    resolutions = {boreas_range_resolution(t) for t, _ in radar_files}
    if len(resolutions) > 1:
        raise DatasetError("the time window spans the Boreas radar's resolution change (2021-09-21): import each side apart", seq)
    resolution = resolutions.pop() if resolutions else BOREAS_RESOLUTION_AFTER_M
    calib = seq / "calib" / "T_radar_lidar.txt"
    T = boreas_T_radar_lidar(calib) if calib.is_file() else None
    radar = [(t, lambda p=p: decode_radar_png(p, range_resolution_m=resolution)) for t, p in radar_files]
    lidar = [(t, lambda p=p: read_lidar(p, BOREAS_BIN_FIELDS)) for t, p in lidar_files]
    spec = {"range_resolution_m": resolution, "range_offset_m": 0.0, "encoder_size": 5600, "azimuth_direction": "cw"}
    return _write(Path(out), radar, lidar, spec, ["x", "y", "z", "intensity", "ring", "time"], T, str(seq), force, progress, dataset_keys)


def read_oxford_velodyne_bin(path: str | Path, timestamp_us: int | None = None) -> LidarFrame:
    """An Oxford Radar RobotCar Velodyne .bin: float32 stored as 4 x N (x, y, z, reflectance rows)."""
    from radcal.io.lidar_files import frame_from_columns

    path = Path(path)
    data = np.fromfile(path, dtype="<f4")
    if data.size == 0 or data.size % 4:
        raise SensorFileError(f"an Oxford Velodyne .bin holds 4 x N float32, this one {data.size} values", path)
    rows = data.reshape(4, -1)
    return frame_from_columns({"x": rows[0], "y": rows[1], "z": rows[2], "intensity": rows[3]}, path, timestamp_us)


def import_oxford(
    sequence: str | Path, out: str | Path, *, lidar: str = "velodyne_left", extrinsics: str | Path | None = None,
    force: bool = False, start_us: int | None = None, end_us: int | None = None, progress: ProgressFn | None = None,
    dataset_keys: dict[str, Any] | None = None,
) -> ImportSummary:
    """An Oxford Radar RobotCar sequence folder -> dataset (one scene)."""
    from radcal.io.radar_png import decode_radar_png

    seq = Path(sequence)
    radar_files = [(t, p) for t, p in _stamped_files(seq / "radar", ".png", "Oxford radar") if _in_window(t, start_us, end_us)]
    lidar_files = [(t, p) for t, p in _stamped_files(seq / lidar, ".bin", f"Oxford {lidar}") if _in_window(t, start_us, end_us)]
    folder = Path(extrinsics) if extrinsics is not None else next(
        (c for c in (seq / "extrinsics", seq.parent / "extrinsics") if (c / "radar.txt").is_file()), None
    )
    T = read_oxford_extrinsics(folder, lidar) if folder is not None else None
    radar = [(t, lambda p=p: decode_radar_png(p, range_resolution_m=OXFORD_RANGE_RESOLUTION_M)) for t, p in radar_files]
    frames = [(t, lambda p=p, t=t: read_oxford_velodyne_bin(p, t)) for t, p in lidar_files]
    spec = {"range_resolution_m": OXFORD_RANGE_RESOLUTION_M, "encoder_size": 5600, "azimuth_direction": "cw"}
    return _write(Path(out), radar, frames, spec, ["x", "y", "z", "intensity"], T, str(seq), force, progress, dataset_keys)


def import_radiate(
    sequence: str | Path, out: str | Path, *, calib: str | Path | None = None, force: bool = False,
    start_us: int | None = None, end_us: int | None = None, progress: ProgressFn | None = None,
    dataset_keys: dict[str, Any] | None = None,
) -> ImportSummary:
    """A RADIATE sequence folder -> dataset (one scene), in the Oxford layout; its calibration
    YAML (given, or default-calib.yaml / *calib*.yaml in or beside the folder) -> initial_guess."""
    from radcal.io.lidar_files import RADIATE_CSV_FIELDS, read_lidar
    from radcal.io.radar_png import read_radiate_png

    seq = Path(sequence)
    radar_times = read_radiate_timestamps(seq / "Navtech_Polar.txt")
    lidar_times = read_radiate_timestamps(seq / "velo_lidar.txt")
    radar = []
    for frame, t in sorted(radar_times.items()):
        png = seq / "Navtech_Polar" / f"{frame:06d}.png"
        if png.is_file() and _in_window(t, start_us, end_us):
            radar.append((t, lambda p=png, t=t: read_radiate_png(p, RADIATE_RANGE_RESOLUTION_M, timestamp_us=t)))
    lidar = []
    for frame, t in sorted(lidar_times.items()):
        csv = seq / "velo_lidar" / f"{frame:06d}.csv"
        if csv.is_file() and _in_window(t, start_us, end_us):
            lidar.append((t, lambda p=csv, t=t: read_lidar(p, RADIATE_CSV_FIELDS, timestamp_us=t)))
    if calib is None:
        found = [c for folder in (seq, seq.parent) for c in sorted(folder.glob("*calib*.yaml"))]
        calib = found[0] if found else None
    T = read_radiate_calib(calib) if calib is not None else None
    # Written in the Oxford layout: every azimuth row carries the scan's time and its encoder counter.
    spec = {"range_resolution_m": RADIATE_RANGE_RESOLUTION_M, "encoder_size": 5600, "azimuth_direction": "cw"}
    return _write(Path(out), radar, lidar, spec, ["x", "y", "z", "intensity", "ring"], T, str(seq), force, progress, dataset_keys)


def import_ouster(
    capture: str | Path, out: str | Path, *, metadata: str | Path | None = None, force: bool = False,
    progress: ProgressFn | None = None, dataset_keys: dict[str, Any] | None = None,
) -> ImportSummary:
    """An Ouster .pcap/.osf -> dataset of its lidar frames (scene_00/lidar; add the radar scans
    from a bag or folder of your own)."""
    from radcal.io.ouster import read_ouster

    require_given(dataset_keys, False, capture)  # before the capture is decoded
    frames, (rows, columns) = read_ouster(capture, metadata)
    summary = _write(
        Path(out), [], [(f.timestamp_us, lambda f=f: f) for f in frames], {}, ["x", "y", "z", "intensity", "ring", "time"],  # type: ignore[misc]  # mypy cannot infer a lambda with a default argument
        None, str(capture), force, progress, dataset_keys,
    )
    summary.notes.append(f"{len(frames)} frames of {rows} x {columns} (beams x columns)")
    return summary


def import_dataset(kind: str, path: str | Path, out: str | Path, **options: Any) -> ImportSummary:
    """Dispatch on `kind` (one of KINDS)."""
    importers: dict[str, Callable[..., ImportSummary]] = {
        "boreas": import_boreas, "oxford": import_oxford, "radiate": import_radiate, "ouster": import_ouster}
    if kind not in importers:
        raise DatasetError(f"unknown dataset kind '{kind}' (known: {', '.join(KINDS)})")
    if not Path(path).exists():
        raise DatasetError(f"{kind} input not found", path)
    return importers[kind](path, out, **options)
