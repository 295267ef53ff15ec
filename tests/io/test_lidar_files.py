from __future__ import annotations

import numpy as np
import pytest

from radcal.errors import SensorFileError
from radcal.io.lidar_files import BOREAS_BIN_FIELDS, read_lidar, write_lidar_bin
from radcal.types import LidarFrame


def _frame(rng: np.random.Generator, n: int = 500, t_us: int = 1_600_000_000_123_456) -> LidarFrame:
    return LidarFrame(
        timestamp_us=t_us,
        xyz=rng.normal(0, 10, (n, 3)).astype(np.float32).astype(np.float64),
        intensity=rng.integers(0, 255, n).astype(np.float64),
        ring=rng.integers(0, 64, n),
        time_s=(np.sort(rng.random(n)) * 0.1).astype(np.float32).astype(np.float64),
    )


def test_bin_round_trip_default_fields(tmp_path, rng):
    frame = _frame(rng)
    path = write_lidar_bin(tmp_path / f"{frame.timestamp_us}.bin", frame)
    back = read_lidar(path)
    assert back.timestamp_us == frame.timestamp_us  # from the file name
    np.testing.assert_array_equal(back.xyz, frame.xyz)
    np.testing.assert_array_equal(back.intensity, frame.intensity)
    assert back.ring is None and back.time_s is None
    assert back.fields == ("x", "y", "z", "intensity")


def test_bin_round_trip_boreas_fields(tmp_path, rng):
    frame = _frame(rng)
    path = write_lidar_bin(tmp_path / "scan.bin", frame, BOREAS_BIN_FIELDS)
    assert path.stat().st_size == frame.num_points * 6 * 4
    back = read_lidar(path, fields=BOREAS_BIN_FIELDS, timestamp_us=7)
    assert back.timestamp_us == 7
    np.testing.assert_array_equal(back.xyz, frame.xyz)
    np.testing.assert_array_equal(back.ring, frame.ring)
    np.testing.assert_array_equal(back.time_s, frame.time_s)


def test_nan_points_are_dropped(tmp_path, rng):
    frame = _frame(rng, n=10)
    xyz = frame.xyz.copy()
    xyz[[2, 5], 1] = np.nan
    xyz[7, 0] = np.inf
    write_lidar_bin(tmp_path / "a.bin", LidarFrame(0, xyz, frame.intensity))
    back = read_lidar(tmp_path / "a.bin")
    assert back.num_points == 7
    np.testing.assert_array_equal(back.xyz, np.delete(frame.xyz, [2, 5, 7], axis=0))


def test_bin_of_wrong_size_names_file_and_record(tmp_path):
    path = tmp_path / "odd.bin"
    path.write_bytes(b"\0" * 20)
    with pytest.raises(SensorFileError, match="size 20 bytes is not a multiple of the 16-byte record") as info:
        read_lidar(path)
    assert str(path) in str(info.value)


@pytest.mark.parametrize(
    "content, problem",
    [(b"", "empty"), (np.full(8, np.nan, "<f4").tobytes(), "no finite point")],
)
def test_bin_without_points(tmp_path, content, problem):
    path = tmp_path / "x.bin"
    path.write_bytes(content)
    with pytest.raises(SensorFileError, match=problem):
        read_lidar(path)


def test_write_refuses_missing_field(tmp_path, rng):
    frame = LidarFrame(0, rng.normal(size=(4, 3)))
    with pytest.raises(SensorFileError, match="has no 'intensity' to write"):
        write_lidar_bin(tmp_path / "a.bin", frame)
    assert not (tmp_path / "a.bin").exists()


def test_unknown_suffix_and_missing_file(tmp_path):
    with pytest.raises(SensorFileError, match="lidar file not found"):
        read_lidar(tmp_path / "nope.bin")
    (tmp_path / "a.las").write_bytes(b"x")
    with pytest.raises(SensorFileError, match="unknown lidar file type '.las'"):
        read_lidar(tmp_path / "a.las")
