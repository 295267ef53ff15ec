from __future__ import annotations

import numpy as np
import pytest

from radcal.errors import SensorFileError
from radcal.io.lidar_files import BOREAS_BIN_FIELDS, read_lidar, write_lidar_bin
from radcal.types import LidarFrame


def _frame(rng: np.random.Generator, n: int = 500, t_us: int = 1_600_000_000_123_456) -> LidarFrame:
    return LidarFrame(
        timestamp_us=t_us,
        xyz=(rng.normal(0, 10, (n, 3)) * [1, 1, 0.1]).astype(np.float32).astype(np.float64),  # plausible heights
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


# --- PCD, PLY, NPY, CSV ---------------------------------------------------------------------


def _pcd(tmp_path, rng, encoding: str, n: int = 300):
    import pypcd4

    xyz = rng.normal(0, 5, (n, 3)).astype(np.float32)
    data = np.zeros(n, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("intensity", "<f4"), ("ring", "<u2"), ("timestamp", "<f8")])
    data["x"], data["y"], data["z"] = xyz.T
    data["intensity"] = rng.integers(0, 255, n)
    data["ring"] = rng.integers(0, 64, n)
    data["timestamp"] = 1602494819.25 + np.sort(rng.random(n)) * 0.1
    cloud = pypcd4.PointCloud.from_points(
        [data[k] for k in data.dtype.names], data.dtype.names, [data.dtype[k].type for k in data.dtype.names]
    )
    path = tmp_path / f"cloud_{encoding}.pcd"
    cloud.save(path, encoding=pypcd4.Encoding(encoding))
    return path, data


@pytest.mark.parametrize("encoding", ["ascii", "binary", "binary_compressed"])
def test_pcd_encodings(tmp_path, rng, encoding):
    path, data = _pcd(tmp_path, rng, encoding)
    frame = read_lidar(path)
    np.testing.assert_allclose(frame.xyz[:, 0], data["x"], rtol=1e-6)
    np.testing.assert_array_equal(frame.ring, data["ring"])
    np.testing.assert_allclose(frame.intensity, data["intensity"])
    # absolute epoch times become relative to the frame time (the earliest point here)
    assert frame.timestamp_us == int(np.floor(data["timestamp"].min() * 1e6))
    np.testing.assert_allclose(frame.time_s, data["timestamp"] - data["timestamp"].min(), atol=2e-6)


def test_real_pjlab_pcd(realdata):
    frame = read_lidar(realdata / "pjlab_lidar.pcd")
    assert frame.num_points == 94_816
    assert np.all(np.isfinite(frame.xyz))
    assert frame.fields == ("x", "y", "z", "intensity", "ring", "time_s")
    assert np.unique(frame.ring).size == 64
    assert frame.timestamp_us == 1602494819390133
    assert 0.0 <= frame.time_s.min() < 1e-6 and frame.time_s.max() == pytest.approx(0.0999, abs=1e-3)


def test_pcd_with_unknown_encoding(tmp_path, rng):
    path, _ = _pcd(tmp_path, rng, "binary")
    path.write_bytes(path.read_bytes().replace(b"DATA binary", b"DATA binary_lz4", 1))
    with pytest.raises(SensorFileError, match="unknown PCD encoding 'DATA binary_lz4'") as info:
        read_lidar(path)
    assert str(path) in str(info.value)


def test_pcd_with_unknown_field_type(tmp_path, rng):
    path, _ = _pcd(tmp_path, rng, "binary")
    path.write_bytes(path.read_bytes().replace(b"SIZE 4 4 4 4 2 8", b"SIZE 4 4 4 3 2 8", 1))
    with pytest.raises(SensorFileError, match="PCD field 'intensity' has unknown type F of size 3"):
        read_lidar(path)


def test_truncated_pcd(tmp_path, rng):
    for encoding in ("binary", "binary_compressed", "ascii"):
        path, _ = _pcd(tmp_path, rng, encoding)
        path.write_bytes(path.read_bytes()[:-700])
        with pytest.raises(SensorFileError, match="PCD") as info:
            read_lidar(path)
        assert str(path) in str(info.value)


@pytest.mark.parametrize("ascii_format", [False, True])
def test_ply_round_trip_through_open3d(tmp_path, rng, ascii_format):
    import open3d as o3d

    xyz = rng.normal(size=(50, 3)).astype(np.float32)
    cloud = o3d.t.geometry.PointCloud()
    cloud.point.positions = o3d.core.Tensor(xyz)
    cloud.point.intensity = o3d.core.Tensor(np.arange(50, dtype=np.float32).reshape(-1, 1))
    path = tmp_path / "123.ply"
    o3d.t.io.write_point_cloud(str(path), cloud, write_ascii=ascii_format)
    frame = read_lidar(path)
    assert frame.timestamp_us == 123
    np.testing.assert_allclose(frame.xyz, xyz, rtol=0, atol=1e-5 if ascii_format else 0)  # Open3D ascii: 6 digits
    np.testing.assert_array_equal(frame.intensity, np.arange(50))


def _ply(fmt: str, body: bytes, n: int = 3) -> bytes:
    return (f"ply\nformat {fmt} 1.0\ncomment radcal\nelement vertex {n}\nproperty float x\nproperty float y\n"
            "property float z\nproperty ushort ring\nelement face 1\nproperty list uchar int vertex_indices\n"
            "end_header\n").encode() + body


def test_ply_big_endian_and_errors(tmp_path):
    records = np.zeros(3, dtype=[("x", ">f4"), ("y", ">f4"), ("z", ">f4"), ("ring", ">u2")])
    records["x"] = [1, 2, 3]
    records["ring"] = [7, 8, 9]
    path = tmp_path / "a.ply"
    path.write_bytes(_ply("binary_big_endian", records.tobytes()))
    with pytest.raises(SensorFileError, match="list property"):  # a mesh's faces come after its vertices
        read_lidar(path)
    header = _ply("binary_big_endian", b"").replace(b"element face 1\nproperty list uchar int vertex_indices\n", b"")
    path.write_bytes(header + records.tobytes())
    frame = read_lidar(path)
    assert frame.xyz[:, 0].tolist() == [1, 2, 3] and frame.ring.tolist() == [7, 8, 9]
    path.write_bytes(header + records.tobytes()[:-5])
    with pytest.raises(SensorFileError, match="PLY is truncated: 3 vertices need 42 bytes, the file holds 37") as info:
        read_lidar(path)
    assert str(path) in str(info.value)
    path.write_bytes(header.replace(b"binary_big_endian", b"binary_zip"))
    with pytest.raises(SensorFileError, match="unknown PLY format 'binary_zip'"):
        read_lidar(path)
    ascii_header = header.replace(b"binary_big_endian", b"ascii")
    path.write_bytes(ascii_header + b"1 2 3 4\n5 6 7 8\n")
    with pytest.raises(SensorFileError, match="header says 3 vertices, the file holds 2"):
        read_lidar(path)


def test_npy_plain_and_structured(tmp_path, rng):
    values = np.abs(rng.normal(size=(30, 4)))  # intensities are never negative
    np.save(tmp_path / "a.npy", values)
    frame = read_lidar(tmp_path / "a.npy")
    np.testing.assert_array_equal(frame.xyz, values[:, :3])
    np.testing.assert_array_equal(frame.intensity, values[:, 3])
    structured = np.zeros(5, dtype=[("x", "f8"), ("y", "f8"), ("z", "f8"), ("ring", "u2")])
    structured["ring"] = [1, 2, 3, 4, 5]
    np.save(tmp_path / "b.npy", structured)
    assert read_lidar(tmp_path / "b.npy").ring.tolist() == [1, 2, 3, 4, 5]
    np.save(tmp_path / "c.npy", values[:, :2])
    with pytest.raises(SensorFileError, match="2 columns and no field names"):
        read_lidar(tmp_path / "c.npy")


def test_csv_with_and_without_header(tmp_path):
    (tmp_path / "h.csv").write_text("x,y,z,ring\n1,2,3,4\n5,6,7,8\n")
    frame = read_lidar(tmp_path / "h.csv")
    assert frame.ring.tolist() == [4, 8] and frame.intensity is None
    (tmp_path / "bad.csv").write_text("1,2,3\n1,2,oops\n")
    with pytest.raises(SensorFileError, match="cannot parse CSV"):
        read_lidar(tmp_path / "bad.csv")


def test_real_radiate_csv(realdata):
    frame = read_lidar(realdata / "radiate_velo_lidar_000018.csv")
    assert frame.num_points == 20_265
    assert frame.fields == ("x", "y", "z", "intensity", "ring")
    assert frame.ring.min() >= 0 and frame.ring.max() <= 31  # HDL-32E


# --- plausibility of declared fields (issue 19) ---


def _three_float_file(tmp_path, rng, n: int = 2000):
    """A lidar seen from 1.8 m up: ground and walls within 40 m, stored as 3 float32 a point (no
    intensity); n divisible by 4, so x, y, z, intensity records fit the size."""
    xy = rng.uniform(-40, 40, (n, 2))
    xyz = np.c_[xy, rng.uniform(-1.8, 2.0, n)].astype("<f4")
    path = tmp_path / "1600000000000000.bin"
    xyz.tofile(path)
    return path, xyz


def test_three_floats_read_as_four_are_refused_with_the_fields_and_how_to_set_them(tmp_path, rng):
    path, xyz = _three_float_file(tmp_path, rng)
    with pytest.raises(SensorFileError) as info:
        read_lidar(path)
    message = str(info.value)
    assert message.startswith(f"{path}: read as float32 records of 4 fields (x, y, z, intensity) the points look wrong: ")
    assert "% of the intensities are negative or NaN" in message
    assert message.endswith("declare the file's fields (dataset.yaml lidar.fields, e.g. [x, y, z] for 3 float32 a "
                            "point; radcal inspect --fields), or set lidar.check_plausibility: false in dataset.yaml "
                            "if the data are right")
    np.testing.assert_array_equal(read_lidar(path, fields=["x", "y", "z"]).xyz, xyz.astype(np.float64))
    assert read_lidar(path, check_plausibility=False).num_points == len(xyz) * 3 // 4  # told: read as asked


def test_four_floats_read_as_three_are_refused_by_their_heights(tmp_path, rng):
    """No intensity to check: the 4th float (intensity 0-255) and x, y land in z."""
    n = 3000
    records = np.c_[rng.uniform(-40, 40, (n, 2)), rng.uniform(-1.8, 2.0, n), rng.integers(0, 256, n)].astype("<f4")
    path = tmp_path / "a.bin"
    records.tofile(path)
    with pytest.raises(SensorFileError, match=r"read as float32 records of 3 fields \(x, y, z\) the points look wrong: "
                                              r"\d+% of the points are over 10 m above or below the sensor; declare"):
        read_lidar(path, fields=["x", "y", "z"])
    assert read_lidar(path).num_points == n


def test_headerless_csv_and_npy_are_checked_a_named_header_is_not(tmp_path, rng):
    values = np.c_[rng.uniform(-20, 20, (50, 3)), -rng.random(50)]  # negative intensities
    np.savetxt(tmp_path / "a.csv", values, delimiter=",")
    with pytest.raises(SensorFileError, match=r"read as 4 CSV columns \(x, y, z, intensity\) the points look wrong: "
                                              r"100% of the intensities are negative or NaN"):
        read_lidar(tmp_path / "a.csv")
    np.save(tmp_path / "a.npy", values)
    with pytest.raises(SensorFileError, match=r"read as 4 columns \(x, y, z, intensity\) the points look wrong"):
        read_lidar(tmp_path / "a.npy")
    np.savetxt(tmp_path / "h.csv", values, delimiter=",", header="x,y,z,intensity", comments="")
    assert read_lidar(tmp_path / "h.csv").num_points == 50  # the file names its fields: nothing assumed


def test_a_dataset_can_turn_the_check_off(tmp_path, rng):
    from radcal.config import DatasetConfig, LidarSpec
    from radcal.io.dataset import open_dataset

    path, _ = _three_float_file(tmp_path, rng)
    for check in (True, False):
        root = tmp_path / f"ds_{check}"
        (root / "s" / "radar").mkdir(parents=True)
        (root / "s" / "lidar").mkdir()
        (root / "s" / "lidar" / path.name).write_bytes(path.read_bytes())
        doc = DatasetConfig(lidar=LidarSpec(check_plausibility=check)).model_dump(mode="json")
        import yaml

        (root / "dataset.yaml").write_text(yaml.safe_dump(doc))
        ds = open_dataset(root)
        if check:
            with pytest.raises(SensorFileError, match="lidar.check_plausibility: false"):
                ds.load_lidar("s", 1600000000000000)
        else:
            assert ds.load_lidar("s", 1600000000000000).num_points == 1500


def test_no_real_or_simulated_frame_trips_the_check(realdata, tmp_path):
    """False positives, measured on every real recording we have and on the simulator's output."""
    import importlib.util

    from radcal.io.plausibility import implausibilities
    from radcal.sim.generate import simulate_dataset

    frames = {"pjlab_lidar.pcd": read_lidar(realdata / "pjlab_lidar.pcd"),
              "radiate_velo_lidar_000018.csv": read_lidar(realdata / "radiate_velo_lidar_000018.csv")}
    if importlib.util.find_spec("ouster") is not None:
        from radcal.io.ouster import read_ouster

        ouster, _ = read_ouster(realdata / "ouster_OS-1-128_v2.3.0_1024x10_lb_n3.pcap", None)
        frames.update({f"ouster {k}": f for k, f in enumerate(ouster)})
    root = simulate_dataset(tmp_path / "sim", "quick", seed=1)
    from radcal.io.dataset import open_dataset

    ds = open_dataset(root)
    for scene in ds.scenes:
        for t in ds.lidar_timestamps(scene)[:3]:
            frames[f"sim {scene} {t}"] = ds.load_lidar(scene, int(t))
    assert {name: implausibilities(f) for name, f in frames.items()} == {name: [] for name in frames}
    assert len(frames) >= 4
