"""Navtech polar scans as PNG: the Oxford/Boreas layout (read and write) and RADIATE's (read).

Oxford/Boreas layout: an 8-bit greyscale PNG with one row per azimuth; columns 0-7 hold the
azimuth's timestamp (int64 little-endian, microseconds), columns 8-9 its encoder counter
(uint16 little-endian), column 10 a valid flag (255 valid, 0 not), then one uint8 power per
range bin. Nothing in the file says the range resolution or the encoder size: the caller
(dataset.yaml) does.

RADIATE layout: range rows x azimuth columns (576 x 400 for the CTS350-X), power only.

Azimuths follow docs/formats.md: theta = -2 pi counter / encoder_size for a radar that spins clockwise
seen from above (`cw`, Navtech), +2 pi counter / encoder_size for `ccw`, wrapped to (-pi, pi].
"""

from __future__ import annotations

import io
from collections.abc import Callable
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from radcal.errors import SensorFileError
from radcal.geometry import wrap_angle
from radcal.types import RadarScan

METADATA_COLUMNS = 11
"""Columns before the first power bin in the Oxford/Boreas layout."""

AzimuthDirection = Literal["cw", "ccw"]

PathOrBytes = str | Path | bytes


def azimuth_from_encoder(
    encoder: ArrayLike, encoder_size: int = 5600, azimuth_direction: str = "cw"
) -> NDArray[np.float64]:
    """Azimuth (rad, counter-clockwise from x, wrapped to (-pi, pi]) of encoder counters (A,) -> (A,)."""
    if azimuth_direction not in ("cw", "ccw"):
        raise ValueError(f"azimuth_direction must be 'cw' or 'ccw', got {azimuth_direction!r}")
    sign = -1.0 if azimuth_direction == "cw" else 1.0
    counter = np.asarray(encoder, dtype=np.float64)
    # Divide first: counter / size is exact for the quarter and half turns, so -pi lands on +pi.
    return wrap_angle(sign * 2.0 * np.pi * (counter / float(encoder_size)))


def make_radar_scan(
    timestamps_us: ArrayLike,
    encoder: ArrayLike,
    power: ArrayLike,
    *,
    range_resolution_m: float,
    range_offset_m: float = 0.0,
    encoder_size: int = 5600,
    azimuth_direction: str = "cw",
    valid: ArrayLike | None = None,
) -> RadarScan:
    """A RadarScan whose azimuths are computed from its encoder counters (the simulator's entry point)."""
    encoder_arr = np.asarray(encoder, dtype=np.int64)
    power_arr = np.asarray(power, dtype=np.float32)
    return RadarScan(
        timestamps_us=np.asarray(timestamps_us, dtype=np.int64),
        encoder=encoder_arr,
        valid=np.ones(len(encoder_arr), dtype=bool) if valid is None else np.asarray(valid, dtype=bool),
        azimuth_rad=azimuth_from_encoder(encoder_arr, encoder_size, azimuth_direction),
        power=power_arr,
        range_resolution_m=float(range_resolution_m),
        range_offset_m=float(range_offset_m),
        encoder_size=int(encoder_size),
        azimuth_direction=azimuth_direction,
    )


# --- reading ----------------------------------------------------------------------------------


def _source_name(source: PathOrBytes) -> str | Path:
    return "<bytes>" if isinstance(source, (bytes, bytearray)) else Path(source)


def _read_grey_png(source: PathOrBytes) -> NDArray[np.uint8]:
    """Pixels of an 8-bit greyscale PNG (H, W); anything else is a SensorFileError naming the file."""
    from PIL import Image

    name = _source_name(source)
    if not isinstance(source, (bytes, bytearray)):
        path = Path(source)
        if not path.is_file():
            raise SensorFileError("radar PNG not found" if not path.exists() else "not a file", path)
        if path.stat().st_size == 0:
            raise SensorFileError("radar PNG is empty (0 bytes)", path)
        data = path.read_bytes()
    else:
        data = bytes(source)
        if not data:
            raise SensorFileError("radar PNG is empty (0 bytes)", name)
    # PIL raises a zoo of exceptions on damaged files (OSError, SyntaxError, ValueError, EOFError,
    # zlib and struct errors, DecompressionBombError); every one of them means "cannot decode".
    try:
        with Image.open(io.BytesIO(data)) as image:
            if image.format != "PNG":
                raise SensorFileError(f"not a PNG file (found {image.format or 'unknown'} data)", name)
            if image.mode != "L":
                raise SensorFileError(
                    f"expected an 8-bit greyscale PNG (mode L), got mode {image.mode}"
                    " (radar power must be one uint8 per pixel)",
                    name,
                )
            image.load()
            pixels = np.asarray(image, dtype=np.uint8)
    except SensorFileError:
        raise
    except Exception as exc:  # noqa: BLE001 - see above
        reason = str(exc) or exc.__class__.__name__
        raise SensorFileError(f"cannot decode PNG, the file is damaged or truncated ({reason})", name) from None
    if pixels.ndim != 2 or pixels.size == 0:
        raise SensorFileError(f"PNG has no pixels (shape {pixels.shape})", name)
    return pixels


def oxford_row_metadata(pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(timestamps_us int64, encoder int64, valid bool), each (A,), from the 11 metadata columns of
    Oxford-layout rows (A, 11 + B) uint8: int64 LE time, uint16 LE encoder counter, valid flag."""
    rows = pixels.shape[0]
    meta = np.ascontiguousarray(pixels[:, :METADATA_COLUMNS])
    timestamps_us = meta[:, 0:8].copy().view("<i8").reshape(rows).astype(np.int64)
    encoder = meta[:, 8:10].copy().view("<u2").reshape(rows).astype(np.int64)
    return timestamps_us, encoder, meta[:, 10] != 0


PNG_HINTS = (" (a RADIATE scan? use layout radiate)", "wrong radar.encoder_size")


def check_oxford_rows(timestamps_us: np.ndarray, encoder: np.ndarray, encoder_size: int, fail: Callable[[str], Exception],
                      hints: tuple[str, str] = PNG_HINTS) -> None:  # fmt: skip
    """The per-row checks of an Oxford-layout scan: timestamps never go backwards nor below 0, every
    encoder counter is below encoder_size. `fail(message)` makes the error; hints = (layout, encoder)."""
    layout_hint, encoder_hint = hints
    backwards = np.flatnonzero(np.diff(timestamps_us) < 0)
    if backwards.size:
        k = int(backwards[0]) + 1
        raise fail(
            f"azimuth timestamps go backwards at row {k} ({timestamps_us[k - 1]} then {timestamps_us[k]} us);"
            f" not an Oxford/Boreas polar scan{layout_hint} or a damaged one"
        )
    if timestamps_us[0] < 0:
        raise fail(f"negative azimuth timestamp {timestamps_us[0]} us in row 0")
    out_of_range = np.flatnonzero(encoder >= encoder_size)
    if out_of_range.size:
        k = int(out_of_range[0])
        raise fail(
            f"encoder counter {encoder[k]} in row {k} is not below the encoder size {encoder_size}"
            f" ({encoder_hint}, or not an Oxford/Boreas polar scan)"
        )


def decode_oxford_pixels(
    pixels: np.ndarray,
    fail: Callable[[str], Exception],
    *,
    range_resolution_m: float,
    range_offset_m: float = 0.0,
    encoder_size: int = 5600,
    azimuth_direction: str = "cw",
    what: str = "PNG",
    hints: tuple[str, str] = PNG_HINTS,
    timestamp_if_empty_us: Callable[[], int] | None = None,
) -> RadarScan:
    """The one decoder of Oxford-layout rows (a PNG's or a bag's sensor_msgs/Image): A rows of
    METADATA_COLUMNS metadata bytes then the power bins -> RadarScan. `fail(message)` makes the
    error (naming the file or message); timestamp_if_empty_us stands in for rows whose timestamps are all 0."""
    num_cols = pixels.shape[1]
    if num_cols <= METADATA_COLUMNS:
        raise fail(
            f"{what} is {num_cols} columns wide; an Oxford/Boreas radar {what} has {METADATA_COLUMNS} metadata"
            f" columns (timestamp, encoder, valid flag) and then at least one power bin{hints[0]}"
        )
    timestamps_us, encoder, valid = oxford_row_metadata(pixels)
    if timestamp_if_empty_us is not None and not np.any(timestamps_us):
        timestamps_us = np.full(pixels.shape[0], timestamp_if_empty_us(), dtype=np.int64)
    check_oxford_rows(timestamps_us, encoder, encoder_size, fail, hints)
    return make_radar_scan(
        timestamps_us,
        encoder,
        pixels[:, METADATA_COLUMNS:].astype(np.float32),
        range_resolution_m=range_resolution_m,
        range_offset_m=range_offset_m,
        encoder_size=encoder_size,
        azimuth_direction=azimuth_direction,
        valid=valid,
    )


def decode_radar_png(
    source: PathOrBytes,
    *,
    range_resolution_m: float,
    range_offset_m: float = 0.0,
    encoder_size: int = 5600,
    azimuth_direction: str = "cw",
) -> RadarScan:
    """Decode an Oxford/Boreas polar PNG (path or PNG bytes) into a RadarScan (A azimuths x B bins).

    Raises SensorFileError naming the file when it is not an 8-bit greyscale PNG, has no power
    columns, its timestamps go backwards, or an encoder counter is not below `encoder_size`.
    """
    name = _source_name(source)
    return decode_oxford_pixels(
        _read_grey_png(source), lambda message: SensorFileError(message, name),
        range_resolution_m=range_resolution_m, range_offset_m=range_offset_m, encoder_size=encoder_size,
        azimuth_direction=azimuth_direction,
    )  # fmt: skip


def read_radar_png(path: str | Path, **kwargs: object) -> RadarScan:
    """decode_radar_png for a path (kept for symmetry with read_radiate_png)."""
    return decode_radar_png(path, **kwargs)  # type: ignore[arg-type]


def read_radiate_png(
    source: PathOrBytes,
    range_resolution_m: float = 0.173611,
    *,
    timestamp_us: int = 0,
    range_offset_m: float = 0.0,
    encoder_size: int = 5600,
    azimuth_direction: str = "cw",
    azimuth_start_rad: float = 0.0,
) -> RadarScan:
    """Read a RADIATE polar PNG (B range rows x A azimuth columns, no metadata) into a RadarScan.

    RADIATE stores no per-azimuth metadata, so every azimuth gets `timestamp_us` and the columns
    are taken as evenly spaced: column a lies at encoder counter round(c0 + a * encoder_size / A),
    c0 the counter of `azimuth_start_rad`. Defaults: column 0 at azimuth 0 (the radar's x axis)
    and the sweep clockwise seen from above (`cw`), as RADIATE documents ("index 0 is 0 degrees,
    399 is 360") and as the Navtech encoder runs.

    Measured on the real scan and lidar in shared/realdata: RADIATE's lidar is in the Velodyne's
    native frame (x right, y forward) and its calibration translation is given in that frame.
    Placing the lidar with that translation and then a yaw of -90 deg (Velodyne y -> radar x), 29%
    of its points within 3-90 m land on the brightest 5% of radar cells with these defaults; the
    mirrored sweep (`ccw`) at its best start angle (180 deg) gives 23%, the other six
    direction/start combinations (quarter turns) 1-15%.
    """
    name = _source_name(source)
    pixels = _read_grey_png(source)
    num_bins, num_azimuths = pixels.shape
    if num_azimuths < 2 or num_bins < 1:
        raise SensorFileError(f"RADIATE polar PNG of shape {pixels.shape} has too few azimuth columns", name)
    sign = -1.0 if azimuth_direction == "cw" else 1.0
    c0 = sign * float(azimuth_start_rad) / (2.0 * np.pi) * encoder_size
    counters = c0 + np.arange(num_azimuths) * (encoder_size / num_azimuths)
    encoder = np.mod(np.round(counters), encoder_size).astype(np.int64)
    return make_radar_scan(
        np.full(num_azimuths, int(timestamp_us), dtype=np.int64),
        encoder,
        np.ascontiguousarray(pixels.T).astype(np.float32),
        range_resolution_m=range_resolution_m,
        range_offset_m=range_offset_m,
        encoder_size=encoder_size,
        azimuth_direction=azimuth_direction,
    )


# --- writing ----------------------------------------------------------------------------------


def _power_as_uint8(power: NDArray[np.floating], quantize: bool) -> NDArray[np.uint8]:
    p = np.asarray(power, dtype=np.float64)
    if not np.all(np.isfinite(p)):
        raise SensorFileError("radar power has NaN or infinite values; cannot encode it as a PNG")
    if quantize:
        return np.clip(np.rint(p), 0, 255).astype(np.uint8)
    if p.min(initial=0) < 0 or p.max(initial=0) > 255 or not np.array_equal(p, np.rint(p)):
        raise SensorFileError(
            "radar power must be whole numbers in 0..255 to be stored as a uint8 PNG"
            f" (range {p.min():.6g}..{p.max():.6g}); round it first or pass quantize=True"
        )
    return p.astype(np.uint8)


def radar_scan_to_pixels(scan: RadarScan, *, quantize: bool = False) -> NDArray[np.uint8]:
    """The Oxford/Boreas pixel array (A, 11 + B) of a scan."""
    num_azimuths = scan.num_azimuths
    timestamps = np.asarray(scan.timestamps_us, dtype=np.int64)
    encoder = np.asarray(scan.encoder, dtype=np.int64)
    if timestamps.shape != (num_azimuths,) or encoder.shape != (num_azimuths,):
        raise SensorFileError(
            f"scan has {num_azimuths} power rows but {timestamps.shape} timestamps and {encoder.shape} encoder values"
        )
    if encoder.min(initial=0) < 0 or encoder.max(initial=0) > 0xFFFF:
        raise SensorFileError("encoder counters must fit in uint16 (0..65535) to be stored in a radar PNG")
    pixels = np.empty((num_azimuths, METADATA_COLUMNS + scan.num_bins), dtype=np.uint8)
    pixels[:, 0:8] = timestamps.astype("<i8").view(np.uint8).reshape(num_azimuths, 8)
    pixels[:, 8:10] = encoder.astype("<u2").view(np.uint8).reshape(num_azimuths, 2)
    pixels[:, 10] = np.where(np.asarray(scan.valid, dtype=bool), 255, 0)
    pixels[:, METADATA_COLUMNS:] = _power_as_uint8(scan.power, quantize)
    return pixels


def encode_radar_png(scan: RadarScan, *, quantize: bool = False, compress_level: int = 3) -> bytes:
    """PNG bytes of a scan in the Oxford/Boreas layout; decode_radar_png gives the same arrays back.

    Power must already be whole numbers in 0..255 (what a Navtech gives) unless quantize=True,
    which rounds and clips. compress_level 3: on the real Oxford scan (400 x 3779) it encodes in
    0.22 s to 453 kB, against 0.58 s / 406 kB at zlib's default 6 and 0.19 s / 510 kB at 1.
    """
    from PIL import Image

    pixels = radar_scan_to_pixels(scan, quantize=quantize)
    buffer = io.BytesIO()
    Image.fromarray(pixels, mode="L").save(buffer, format="PNG", compress_level=compress_level)
    return buffer.getvalue()


def encode_radiate_png(scan: RadarScan, *, quantize: bool = False) -> bytes:
    """PNG bytes of a scan in the RADIATE layout (bins x azimuths, no metadata)."""
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(_power_as_uint8(scan.power, quantize).T), mode="L").save(buffer, format="PNG")
    return buffer.getvalue()


# --- display ----------------------------------------------------------------------------------


def polar_to_cartesian(scan: RadarScan, size_px: int = 512, max_range_m: float | None = None) -> NDArray[np.float32]:
    """Bilinear resampling of a polar scan onto a square bird's-eye image (size_px, size_px).

    Pixel (row, col) is centred at x = R (1 - 2 (row + 0.5) / size_px) forward and
    y = R (1 - 2 (col + 0.5) / size_px) left, R = max_range_m (default: the scan's max range):
    forward is up and left is left, as seen from above. Interpolation runs in (azimuth, bin)
    space, wrapping around the turn; pixels beyond the last bin or before the first are 0.
    For imshow use extent=(R, -R, -R, R) with y on the horizontal axis (y grows to the left).
    """
    if size_px < 1:
        raise ValueError("size_px must be positive")
    R = scan.max_range_m if max_range_m is None else float(max_range_m)
    centres = R * (1.0 - 2.0 * (np.arange(size_px) + 0.5) / size_px)
    x = centres[:, None]
    y = centres[None, :]
    range_m = np.hypot(x, y)
    theta = np.mod(np.arctan2(y, x), 2.0 * np.pi)

    # Fractional azimuth row of each pixel, from the scan's own (possibly uneven) azimuths.
    az = np.mod(np.asarray(scan.azimuth_rad, dtype=np.float64), 2.0 * np.pi)
    order = np.argsort(az, kind="stable")
    az_sorted = az[order]
    num_az = len(az_sorted)
    az_ext = np.concatenate([az_sorted[-1:] - 2.0 * np.pi, az_sorted, az_sorted[:1] + 2.0 * np.pi])
    idx_ext = np.arange(-1, num_az + 1, dtype=np.float64)
    frac_az = np.interp(theta, az_ext, idx_ext)
    a0 = np.floor(frac_az).astype(np.int64)
    wa = frac_az - a0
    row0 = order[np.mod(a0, num_az)]
    row1 = order[np.mod(a0 + 1, num_az)]

    frac_bin = (range_m - scan.range_offset_m) / scan.range_resolution_m - 0.5
    inside = (frac_bin >= -0.5) & (frac_bin <= scan.num_bins - 0.5)
    frac_bin = np.clip(frac_bin, 0.0, scan.num_bins - 1.0)
    b0 = np.floor(frac_bin).astype(np.int64)
    b1 = np.minimum(b0 + 1, scan.num_bins - 1)
    wb = frac_bin - b0

    power = np.asarray(scan.power, dtype=np.float32)
    top = (1 - wb) * power[row0, b0] + wb * power[row0, b1]
    bottom = (1 - wb) * power[row1, b0] + wb * power[row1, b1]
    image = (1 - wa) * top + wa * bottom
    return np.where(inside, image, 0.0).astype(np.float32)
