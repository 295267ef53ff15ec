from __future__ import annotations

import io

import numpy as np
import pytest
from PIL import Image

from radcal.errors import SensorFileError
from radcal.io.radar_png import (
    azimuth_from_encoder,
    decode_radar_png,
    encode_radar_png,
    make_radar_scan,
    polar_to_cartesian,
    radar_scan_to_pixels,
    read_radiate_png,
)

OXFORD = "oxford_radar_1547131046353776.png"


def _scan(rng: np.random.Generator, num_azimuths: int = 64, num_bins: int = 50):
    t0 = 1_600_000_000_000_000
    timestamps = t0 + np.cumsum(rng.integers(0, 1000, num_azimuths))
    encoder = np.sort(rng.choice(5600, num_azimuths, replace=False))
    power = rng.integers(0, 256, (num_azimuths, num_bins)).astype(np.float32)
    valid = rng.random(num_azimuths) > 0.1
    return make_radar_scan(timestamps, encoder, power, range_resolution_m=0.0438, valid=valid)


def _png(pixels: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(pixels).save(buf, format="PNG")
    return buf.getvalue()


def test_encode_decode_is_bit_exact(rng):
    scan = _scan(rng)
    back = decode_radar_png(encode_radar_png(scan), range_resolution_m=0.0438)
    for name in ("timestamps_us", "encoder", "valid", "azimuth_rad", "power"):
        np.testing.assert_array_equal(getattr(back, name), getattr(scan, name), err_msg=name)
        assert getattr(back, name).dtype == getattr(scan, name).dtype, name
    assert back.range_resolution_m == scan.range_resolution_m


def test_azimuth_convention_cw_and_ccw():
    enc = np.array([0, 1400, 2800, 4200])
    np.testing.assert_allclose(azimuth_from_encoder(enc, 5600, "cw"), [0, -np.pi / 2, np.pi, np.pi / 2], atol=1e-12)
    np.testing.assert_allclose(azimuth_from_encoder(enc, 5600, "ccw"), [0, np.pi / 2, np.pi, -np.pi / 2], atol=1e-12)


def test_oxford_scan_decodes(realdata):
    path = realdata / OXFORD
    scan = decode_radar_png(path, range_resolution_m=0.0438)
    assert (scan.num_azimuths, scan.num_bins) == (400, 3768)
    assert scan.timestamp_us == int(path.stem.split("_")[-1]) == 1547131046353776
    assert scan.valid.all()
    unwrapped = np.unwrap(scan.azimuth_rad)
    steps = np.diff(unwrapped)
    assert np.all(steps < 0)  # clockwise: azimuth decreases monotonically
    assert np.ptp(unwrapped) == pytest.approx(2 * np.pi * (5599 - 13) / 5600, abs=1e-9)  # one turn less one step
    assert np.all(scan.azimuth_rad > -np.pi) and np.all(scan.azimuth_rad <= np.pi)
    assert scan.max_range_m == pytest.approx(3768 * 0.0438)
    sweep_s = (scan.timestamps_us[-1] - scan.timestamps_us[0]) * 1e-6
    assert 0.24 < sweep_s < 0.26


def test_oxford_reencodes_to_the_same_pixels(realdata):
    path = realdata / OXFORD
    scan = decode_radar_png(path, range_resolution_m=0.0438)
    original = np.asarray(Image.open(path))
    np.testing.assert_array_equal(radar_scan_to_pixels(scan), original)
    again = decode_radar_png(encode_radar_png(scan), range_resolution_m=0.0438)
    np.testing.assert_array_equal(again.power, scan.power)


def test_radiate_scan_decodes(realdata):
    scan = read_radiate_png(realdata / "radiate_navtech_polar_000001.png", 0.173611, timestamp_us=42)
    assert (scan.num_azimuths, scan.num_bins) == (400, 576)
    assert scan.azimuth_rad[0] == 0.0
    np.testing.assert_allclose(np.diff(np.unwrap(scan.azimuth_rad)), -2 * np.pi / 400, atol=1e-12)
    assert np.all(scan.timestamps_us == 42)


def test_polar_to_cartesian_puts_a_return_where_it_is(rng):
    encoder = np.arange(400) * 14
    power = np.zeros((400, 100), np.float32)
    # A bright cell at azimuth +90 deg (left, y > 0): cw encoder 4200; bin 49 -> range 49.5 * 0.2
    row = int(np.flatnonzero(encoder == 4200)[0])
    power[row, 49] = 255
    scan = make_radar_scan(np.arange(400), encoder, power, range_resolution_m=0.2)
    image = polar_to_cartesian(scan, size_px=201, max_range_m=20.0)
    r, c = np.unravel_index(np.argmax(image), image.shape)
    pixel_m = 40.0 / 201
    x = 20.0 - (r + 0.5) * pixel_m
    y = 20.0 - (c + 0.5) * pixel_m
    assert abs(x) < 0.3 and y == pytest.approx(9.9, abs=0.3)
    assert image[0, 0] == 0.0  # beyond the last bin (corner at 28 m > 20 m max range)


def test_encode_rejects_power_not_uint8(rng):
    scan = _scan(rng)
    bad = make_radar_scan(scan.timestamps_us, scan.encoder, scan.power + 0.5, range_resolution_m=0.0438)
    with pytest.raises(SensorFileError, match="whole numbers in 0..255"):
        encode_radar_png(bad)
    back = decode_radar_png(encode_radar_png(bad, quantize=True), range_resolution_m=0.0438)
    assert back.power.max() <= 255


@pytest.mark.parametrize(
    "make, problem",
    [
        (lambda p: b"", "empty"),
        (lambda p: p.read_bytes()[:2000], "damaged or truncated"),
        (lambda p: _png(np.zeros((400, 10), np.uint8)), "10 columns wide"),
        (lambda p: _png(np.zeros((4, 30, 3), np.uint8)), "mode RGB"),
        (lambda p: _png(np.zeros((4, 30), np.uint16)), "16-bit|mode I"),
    ],
)
def test_malformed_png_names_file_and_problem(tmp_path, realdata, make, problem):
    bad = tmp_path / "bad.png"
    bad.write_bytes(make(realdata / OXFORD))
    with pytest.raises(SensorFileError, match=problem) as info:
        decode_radar_png(bad, range_resolution_m=0.0438)
    assert str(bad) in str(info.value)


def test_backwards_timestamps_and_bad_encoder(tmp_path, rng):
    pixels = radar_scan_to_pixels(_scan(rng))
    swapped = pixels.copy()
    swapped[[3, 4]] = swapped[[4, 3]]
    swapped[3, :8] = pixels[5, :8]  # row 3 later than row 4
    path = tmp_path / "backwards.png"
    path.write_bytes(_png(swapped))
    with pytest.raises(SensorFileError, match="timestamps go backwards at row 4") as info:
        decode_radar_png(path, range_resolution_m=0.0438)
    assert str(path) in str(info.value)
    big = pixels.copy()
    big[7, 8:10] = np.array([6000], "<u2").view(np.uint8)
    path.write_bytes(_png(big))
    with pytest.raises(SensorFileError, match="encoder counter 6000 in row 7 is not below the encoder size 5600"):
        decode_radar_png(path, range_resolution_m=0.0438)


def _fraction_on_bright_cells(scan, points_radar: np.ndarray) -> float:
    bright = scan.power > np.percentile(scan.power, 95)
    r = np.hypot(points_radar[:, 0], points_radar[:, 1])
    keep = (r > 3) & (r < 90) & (points_radar[:, 2] > -1.0)
    theta = np.arctan2(points_radar[keep, 1], points_radar[keep, 0])
    az = np.mod(scan.azimuth_rad, 2 * np.pi)
    order = np.argsort(az)
    step = 2 * np.pi / scan.num_azimuths  # evenly spaced: nearest row by rounding
    rows = order[np.mod(np.rint((np.mod(theta, 2 * np.pi) - az[order[0]]) / step).astype(int), scan.num_azimuths)]
    bins = np.clip(np.rint(r[keep] / scan.range_resolution_m - 0.5).astype(int), 0, scan.num_bins - 1)
    return float(bright[rows, bins].mean())


def test_radiate_azimuth_convention_matches_its_lidar(realdata):
    """The RADIATE lidar (Velodyne frame: y forward) placed by RADIATE's calibration lands on the
    radar's bright cells with the assumed convention, clearly better than with the mirrored one."""
    from radcal.geometry import transform_from_xyz_rpy, transform_points
    from radcal.io.lidar_files import read_lidar

    lidar = read_lidar(realdata / "radiate_velo_lidar_000018.csv")
    T_radar_lidar = transform_from_xyz_rpy([0, 0, 0], [0, 0, -90]) @ transform_from_xyz_rpy([0.6003, -0.120102, 0.250012], [0, 0, 0])
    points = transform_points(T_radar_lidar, lidar.xyz)
    png = realdata / "radiate_navtech_polar_000001.png"
    assumed = _fraction_on_bright_cells(read_radiate_png(png, 0.173611), points)
    others = [
        _fraction_on_bright_cells(read_radiate_png(png, 0.173611, azimuth_direction=d, azimuth_start_rad=np.radians(s)), points)
        for d, s in [("cw", 90), ("cw", 180), ("cw", 270), ("ccw", 0), ("ccw", 90), ("ccw", 180), ("ccw", 270)]
    ]
    assert assumed > 0.26  # measured 0.291; the best other convention gives 0.231
    assert assumed > max(others) + 0.04


def test_polar_to_cartesian_is_bilinear_on_a_ramp():
    """Power linear in range (the same on every azimuth): bilinear resampling must give the ramp exactly."""
    num_az, num_bins, res = 360, 80, 0.25
    encoder = np.round(np.arange(num_az) * 5600 / num_az).astype(int)
    bins = np.arange(num_bins, dtype=np.float32)
    power = np.broadcast_to(bins, (num_az, num_bins)).copy()
    scan = make_radar_scan(np.arange(num_az), encoder, power, range_resolution_m=res)
    image = polar_to_cartesian(scan, size_px=101, max_range_m=15.0)
    c = 15.0 * (1 - 2 * (np.arange(101) + 0.5) / 101)
    r = np.hypot(c[:, None], c[None, :])
    inside = (r > res) & (r < (num_bins - 1) * res)
    expected = r / res - 0.5
    np.testing.assert_allclose(image[inside], expected[inside], atol=1e-4)
