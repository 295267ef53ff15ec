from __future__ import annotations

import time

import numpy as np
import pytest

from radcal.config import DatasetConfig, LidarSpec
from radcal.errors import ConfigError, DatasetError, OutputExistsError, SensorFileError
from radcal.geometry import transform_from_xyz_rpy
from radcal.io.dataset import DatasetWriter, open_dataset, read_ground_truth, write_ground_truth
from radcal.io.radar_png import make_radar_scan
from radcal.types import GroundTruth, ImuData, LidarFrame


def _radar(rng, t0: int, num_azimuths: int = 40, num_bins: int = 30):
    return make_radar_scan(
        t0 + np.arange(num_azimuths) * 625,
        np.arange(num_azimuths) * (5600 // num_azimuths),
        rng.integers(0, 256, (num_azimuths, num_bins)),
        range_resolution_m=0.0438,
    )


def _lidar(rng, t_us: int, n: int = 100):
    return LidarFrame(
        t_us,
        rng.normal(0, 5, (n, 3)).astype(np.float32).astype(np.float64),
        intensity=rng.integers(0, 100, n).astype(np.float64),
    )


def _ground_truth(rng) -> GroundTruth:
    T = transform_from_xyz_rpy(rng.normal(size=3), rng.normal(size=3) * 10)
    return GroundTruth(
        T_radar_lidar=T,
        T_scene_target={"scene_00": {0: T, 1: np.eye(4)}, "scene_01": {}},
        T_scene_lidar={"scene_00": {1000: T @ T}, "scene_01": {2000: np.eye(4)}},
        static_windows_us={"scene_00": [(0, 2_000_000)], "scene_01": []},
        T_lidar_imu=np.linalg.inv(T),
    )


def _write(tmp_path, rng, **kw):
    root = tmp_path / "ds"
    writer = DatasetWriter(root, DatasetConfig(**kw))
    truth = _ground_truth(rng)
    scans, frames = {}, {}
    for s, scene in enumerate(("scene_00", "scene_01")):
        for k in range(3):
            scan = _radar(rng, 1_000_000 * (s + 1) + 250_000 * k)
            frame = _lidar(rng, 1_000_000 * (s + 1) + 100_000 * k + 7)
            writer.add_radar(scene, scan)
            writer.add_lidar(scene, frame)
            scans[scene, scan.timestamp_us] = scan
            frames[scene, frame.timestamp_us] = frame
    imu = ImuData(np.arange(5) * 10_000, rng.normal(size=(5, 3)), rng.normal(size=(5, 3)))
    writer.write_imu("scene_00", imu)
    writer.close(truth)
    return root, scans, frames, imu, truth


def test_dataset_write_read_equal(tmp_path, rng):
    root, scans, frames, imu, truth = _write(tmp_path, rng)
    ds = open_dataset(root)
    assert ds.scenes == ("scene_00", "scene_01")
    assert ds.config == DatasetConfig(scenes=["scene_00", "scene_01"])
    for (scene, t_us), scan in scans.items():
        assert t_us in ds.radar_timestamps(scene)
        back = ds.load_radar(scene, t_us)
        np.testing.assert_array_equal(back.power, scan.power)
        np.testing.assert_array_equal(back.timestamps_us, scan.timestamps_us)
        np.testing.assert_array_equal(back.azimuth_rad, scan.azimuth_rad)
    for (scene, t_us), frame in frames.items():
        back = ds.load_lidar(scene, t_us)
        assert back.timestamp_us == t_us
        np.testing.assert_array_equal(back.xyz, frame.xyz)
        np.testing.assert_array_equal(back.intensity, frame.intensity)
    assert ds.radar_timestamps("scene_01").dtype == np.int64
    assert list(ds.lidar_timestamps("scene_00")) == [1_000_007, 1_100_007, 1_200_007]
    back_imu = ds.load_imu("scene_00")
    np.testing.assert_array_equal(back_imu.t_us, imu.t_us)
    np.testing.assert_array_equal(back_imu.gyro, imu.gyro)
    np.testing.assert_array_equal(back_imu.accel, imu.accel)
    assert ds.load_imu("scene_01") is None
    gt = ds.ground_truth
    np.testing.assert_array_equal(gt.T_radar_lidar, truth.T_radar_lidar)
    np.testing.assert_array_equal(gt.T_lidar_imu, truth.T_lidar_imu)
    np.testing.assert_array_equal(gt.T_scene_target["scene_00"][0], truth.T_scene_target["scene_00"][0])
    np.testing.assert_array_equal(gt.T_scene_lidar["scene_00"][1000], truth.T_scene_lidar["scene_00"][1000])
    assert gt.static_windows_us == truth.static_windows_us
    assert gt.T_scene_target["scene_01"] == {}


def test_writer_refuses_to_overwrite_and_duplicate(tmp_path, rng):
    root, *_ = _write(tmp_path, rng)
    with pytest.raises(OutputExistsError, match="--force"):
        DatasetWriter(root, DatasetConfig())
    writer = DatasetWriter(root, DatasetConfig(), force=True)
    float_scan = _radar(rng, 9)
    float_scan.power[0, 0] = 0.5
    with pytest.raises(SensorFileError, match="whole numbers in 0..255") as info:
        writer.add_radar("a", float_scan)
    assert str(root / "a" / "radar" / "9.png") in str(info.value)
    writer.add_radar("a", float_scan, quantize=True)  # a failed write does not count as written
    writer.add_radar("a", _radar(rng, 5))
    with pytest.raises(DatasetError, match="already written"):
        writer.add_radar("a", _radar(rng, 5))


def test_missing_frame_suggests_the_nearest(tmp_path, rng):
    root, *_ = _write(tmp_path, rng)
    ds = open_dataset(root)
    with pytest.raises(DatasetError, match=r"no lidar frame at 1000000 us in scene 'scene_00' \(nearest: 1000007\)"):
        ds.load_lidar("scene_00", 1_000_000)
    with pytest.raises(DatasetError, match="did you mean 'scene_00'"):
        ds.radar_timestamps("scene_00x")


def test_open_is_lazy_and_fast(tmp_path, rng):
    root = tmp_path / "big"
    writer = DatasetWriter(root, DatasetConfig(lidar=LidarSpec(fields=["x", "y", "z"])))
    frame = LidarFrame(0, rng.normal(size=(20, 3)))
    for k in range(600):
        writer.add_lidar("s", LidarFrame(1000 + k, frame.xyz))
    writer.close()
    start = time.perf_counter()
    ds = open_dataset(root)
    stamps = ds.lidar_timestamps("s")
    elapsed = time.perf_counter() - start
    assert len(stamps) == 600 and ds.radar_timestamps("s").size == 0
    assert elapsed < 0.5


def test_missing_dataset_yaml(tmp_path):
    (tmp_path / "s" / "radar").mkdir(parents=True)
    with pytest.raises(DatasetError, match="no dataset.yaml here") as info:
        open_dataset(tmp_path)
    assert str(tmp_path) in str(info.value)
    with pytest.raises(DatasetError, match="dataset folder not found"):
        open_dataset(tmp_path / "nope")


def test_misspelt_key_in_dataset_yaml(tmp_path, rng):
    root, *_ = _write(tmp_path, rng)
    text = (root / "dataset.yaml").read_text().replace("range_resolution_m", "range_resolution")
    (root / "dataset.yaml").write_text(text)
    with pytest.raises(ConfigError, match=r"unknown key 'radar.range_resolution' \(did you mean 'range_resolution_m'\?\)") as info:
        open_dataset(root)
    assert str(root / "dataset.yaml") in str(info.value)


@pytest.mark.parametrize("section,key", [("radar", "range_resolution_m"), ("targets", "circumradius_m"),
                                         ("initial_guess", "xyz_m"), ("initial_guess", "rpy_deg")])
def test_a_required_key_missing_from_dataset_yaml(tmp_path, rng, section, key):
    import yaml

    root, *_ = _write(tmp_path, rng)
    doc = yaml.safe_load((root / "dataset.yaml").read_text())
    del doc[section][key]
    (root / "dataset.yaml").write_text(yaml.safe_dump(doc))
    with pytest.raises(ConfigError) as info:
        open_dataset(root)
    assert str(info.value).startswith(f"{root / 'dataset.yaml'}: missing required key '{section}.{key}' (")
    assert str(info.value).endswith("; no default is safe)")


def test_scene_without_lidar_folder(tmp_path, rng):
    root, *_ = _write(tmp_path, rng)
    for p in (root / "scene_01" / "lidar").iterdir():
        p.unlink()
    (root / "scene_01" / "lidar").rmdir()
    with pytest.raises(DatasetError, match="scene 'scene_01' has no lidar/ folder") as info:
        open_dataset(root)
    assert str(root / "scene_01") in str(info.value)


def test_stray_file_in_radar_folder(tmp_path, rng):
    root, *_ = _write(tmp_path, rng)
    (root / "scene_00" / "radar" / "notes.txt").write_text("x")
    ds = open_dataset(root)
    with pytest.raises(DatasetError, match="unexpected file in radar folder") as info:
        ds.radar_timestamps("scene_00")
    assert "notes.txt" in str(info.value)


def test_ground_truth_misspelt_key(tmp_path, rng):
    path = write_ground_truth(tmp_path / "ground_truth.yaml", _ground_truth(rng))
    path.write_text(path.read_text().replace("T_radar_lidar", "T_radar_lidr"))
    with pytest.raises(ConfigError, match="unknown key 'T_radar_lidr'") as info:
        read_ground_truth(path)
    assert str(path) in str(info.value)


def test_radiate_layout_dataset(tmp_path, rng):
    from radcal.config import RadarSpec
    from radcal.errors import SensorFileError
    from radcal.io.radar_png import read_radiate_png

    config = DatasetConfig(radar=RadarSpec(layout="radiate", range_resolution_m=0.173611, num_azimuths=40))
    scan = read_radiate_png(_radiate_bytes(rng, 40), 0.173611, timestamp_us=123)
    writer = DatasetWriter(tmp_path / "r", config)
    writer.add_radar("s", scan)
    writer.add_lidar("s", _lidar(rng, 124))
    ds = open_dataset(writer.close())
    back = ds.load_radar("s", 123)
    np.testing.assert_array_equal(back.power, scan.power)
    np.testing.assert_array_equal(back.azimuth_rad, scan.azimuth_rad)
    (tmp_path / "r" / "dataset.yaml").write_text((tmp_path / "r" / "dataset.yaml").read_text().replace("num_azimuths: 40", "num_azimuths: 400"))
    with pytest.raises(SensorFileError, match="40 azimuth columns, dataset.yaml radar.num_azimuths says 400"):
        open_dataset(tmp_path / "r").load_radar("s", 123)


def _radiate_bytes(rng, num_azimuths: int) -> bytes:
    import io

    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(rng.integers(0, 256, (30, num_azimuths)).astype(np.uint8)).save(buf, format="PNG")
    return buf.getvalue()
