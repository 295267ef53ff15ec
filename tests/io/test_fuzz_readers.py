"""Fuzz the sensor readers: whatever the bytes, they return a valid object or raise RadcalError."""

from __future__ import annotations

import io

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image

from radcal.errors import RadcalError
from radcal.io.lidar_files import read_lidar
from radcal.io.radar_png import decode_radar_png, encode_radar_png, make_radar_scan, read_radiate_png

FUZZ = settings(max_examples=int(__import__("os").environ.get("RADCAL_FUZZ_EXAMPLES", 50)), deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])  # noqa: E501


def _valid_png() -> bytes:
    rng = np.random.default_rng(0)
    scan = make_radar_scan(np.arange(16) * 100, np.arange(16) * 350, rng.integers(0, 256, (16, 24)), range_resolution_m=0.1)
    return encode_radar_png(scan)


VALID_PNG = _valid_png()


def _mutate(data: bytes, edits: list[tuple[int, int]], cut: int | None) -> bytes:
    out = bytearray(data)
    for pos, value in edits:
        out[pos % len(out)] = value
    return bytes(out[:cut] if cut is not None else out)


edits = st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255)), max_size=8)
cuts = st.one_of(st.none(), st.integers(0, 4000))


@FUZZ
@given(edits=edits, cut=cuts)
def test_png_reader_on_mutated_png(edits, cut):
    data = _mutate(VALID_PNG, edits, cut)
    for read in (lambda: decode_radar_png(data, range_resolution_m=0.1), lambda: read_radiate_png(data, 0.1)):
        try:
            scan = read()
        except RadcalError:
            continue
        assert scan.power.ndim == 2 and scan.num_azimuths == len(scan.timestamps_us)


@FUZZ
@given(pixels=st.binary(min_size=0, max_size=600), width=st.integers(1, 40))
def test_png_reader_on_arbitrary_pixels(pixels, width):
    rows = len(pixels) // width
    if rows == 0:
        return
    buf = io.BytesIO()
    Image.fromarray(np.frombuffer(pixels[: rows * width], np.uint8).reshape(rows, width), mode="L").save(buf, format="PNG")
    try:
        scan = decode_radar_png(buf.getvalue(), range_resolution_m=0.1)
    except RadcalError:
        return
    assert np.all(np.diff(scan.timestamps_us) >= 0) and np.all(scan.encoder < 5600)


PCD_HEADERS = [
    b"VERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\nWIDTH 8\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 8\nDATA binary\n",  # noqa: E501
    b"VERSION 0.7\nFIELDS x y z ring\nSIZE 4 4 4 2\nTYPE F F F U\nCOUNT 1 1 1 1\nWIDTH 8\nHEIGHT 1\nPOINTS 8\nDATA binary_compressed\n",
    b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 8\nHEIGHT 1\nPOINTS 8\nDATA ascii\n",
]


@FUZZ
@given(header=st.sampled_from(PCD_HEADERS), body=st.binary(max_size=300), edits=edits)
def test_pcd_reader(tmp_path, header, body, edits):
    path = tmp_path / "f.pcd"
    path.write_bytes(_mutate(header, edits, None) + body)
    try:
        frame = read_lidar(path)
    except RadcalError:
        return
    assert frame.num_points > 0 and np.all(np.isfinite(frame.xyz))


@FUZZ
@given(body=st.binary(max_size=400), num_fields=st.integers(3, 7))
def test_bin_reader(tmp_path, body, num_fields):
    path = tmp_path / "f.bin"
    path.write_bytes(body)
    fields = ["x", "y", "z", "intensity", "ring", "time", "pad"][:num_fields]
    try:
        frame = read_lidar(path, fields=fields)
    except RadcalError:
        return
    assert frame.num_points > 0 and np.all(np.isfinite(frame.xyz))


PLY_HEADER = (b"ply\nformat binary_little_endian 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
              b"property float z\nproperty uchar intensity\nend_header\n")


@FUZZ
@given(ascii_format=st.booleans(), body=st.binary(max_size=200), edits=edits)
def test_ply_reader(tmp_path, ascii_format, body, edits):
    header = PLY_HEADER.replace(b"binary_little_endian", b"ascii") if ascii_format else PLY_HEADER
    path = tmp_path / "f.ply"
    path.write_bytes(_mutate(header, edits, None) + body)
    try:
        frame = read_lidar(path)
    except RadcalError:
        return
    assert frame.num_points > 0 and np.all(np.isfinite(frame.xyz))
