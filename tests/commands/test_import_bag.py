"""`radcal import-bag` and `radcal import-dataset` end to end: exit codes and one-line errors."""

from __future__ import annotations

import importlib.util
import shutil
from pathlib import Path

import numpy as np
import pytest

from radcal.cli import main
from radcal.io.dataset import open_dataset
from radcal.io.radar_png import make_radar_scan
from radcal.io.rosbag_write import write_bag
from radcal.types import LidarFrame

T0 = 1_700_000_000_000_000


def _data(rng: np.random.Generator):
    scans = [make_radar_scan(T0 + k * 250_000 + np.arange(400) * 625, (np.arange(400) * 14) % 5600,
                             rng.integers(0, 256, (400, 120)), range_resolution_m=0.0438) for k in range(2)]
    frames = [LidarFrame(T0 + k * 100_000, rng.normal(0, 5, (300, 3)).astype(np.float32).astype(np.float64),
                         rng.uniform(0, 9, 300).astype(np.float32).astype(np.float64)) for k in range(4)]
    return scans, frames


def test_import_bag_writes_a_dataset_and_prints_scenes(tmp_path: Path, rng, capsys) -> None:
    scans, frames = _data(rng)
    bag = write_bag(tmp_path / "rec.bag", "ros1", radar=scans, lidar=frames)
    assert main(["import-bag", str(bag), "--out", str(tmp_path / "ds"), "--range-resolution", "0.0438"]) == 0
    out = capsys.readouterr().out
    assert "scene_00: 2 radar, 4 lidar" in out
    ds = open_dataset(tmp_path / "ds")
    np.testing.assert_array_equal(ds.load_radar("scene_00", scans[1].timestamp_us).power, scans[1].power)
    # A second import into the same folder refuses without --force.
    assert main(["import-bag", str(bag), "--out", str(tmp_path / "ds"), "--range-resolution", "0.0438"]) == 2
    assert "--force" in capsys.readouterr().err
    assert main(["import-bag", str(bag), "--list"]) == 0
    assert "/talker1/Navtech/Polar (sensor_msgs/msg/Image, 2 msgs)" in capsys.readouterr().out


def test_import_bag_failures_are_one_line_exit_2(tmp_path: Path, rng, capsys) -> None:
    scans, frames = _data(rng)
    no_radar = write_bag(tmp_path / "lidar_only.bag", "ros1", lidar=frames)
    assert main(["import-bag", str(no_radar), "--out", str(tmp_path / "a"), "--range-resolution", "0.0438"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "no radar topic in the bag" in err and str(no_radar) in err

    bag = write_bag(tmp_path / "rec.bag", "ros1", radar=scans, lidar=frames)
    assert main(["import-bag", str(bag), "--out", str(tmp_path / "b"), "--radar-topic", "/ouster/points",
                 "--range-resolution", "0.0438"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "unknown message type sensor_msgs/msg/PointCloud2 for the radar" in err

    cut = tmp_path / "cut.bag"
    cut.write_bytes(bag.read_bytes()[:5000])
    assert main(["import-bag", str(cut), "--out", str(tmp_path / "c"), "--range-resolution", "0.0438"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "truncated or damaged" in err and str(cut) in err


def test_import_dataset_radiate_from_real_data(realdata: Path, tmp_path: Path, capsys) -> None:
    seq = tmp_path / "seq"
    (seq / "Navtech_Polar").mkdir(parents=True)
    (seq / "velo_lidar").mkdir()
    shutil.copy(realdata / "radiate_navtech_polar_000001.png", seq / "Navtech_Polar" / "000001.png")
    shutil.copy(realdata / "radiate_velo_lidar_000018.csv", seq / "velo_lidar" / "000001.csv")
    (seq / "Navtech_Polar.txt").write_text("Frame: 000001 Time: 1574859771.744660\n")
    (seq / "velo_lidar.txt").write_text("Frame: 000001 Time: 1574859771.788660\n")
    args = ["import-dataset", "radiate", str(seq), "--out", str(tmp_path / "ds"),
            "--calib", str(realdata / "radiate_default-calib.yaml")]
    assert main(args) == 0
    assert "scene_00: 1 radar, 1 lidar" in capsys.readouterr().out
    assert open_dataset(tmp_path / "ds").config.initial_guess.xyz_m[1] == pytest.approx(-0.6003)
    assert main(["import-dataset", "nuscenes", str(seq), "--out", str(tmp_path / "x")]) == 2
    assert "unknown dataset kind 'nuscenes'" in capsys.readouterr().err


@pytest.mark.skipif(importlib.util.find_spec("ouster") is None, reason="ouster-sdk is not installed (pip install 'radcal[ouster]')")
def test_import_dataset_ouster(realdata: Path, tmp_path: Path, capsys) -> None:
    assert main(["import-dataset", "ouster", str(realdata / "ouster_OS-1-128_v2.3.0_1024x10_lb_n3.pcap"),
                 "--out", str(tmp_path / "ds")]) == 0
    assert "3 frames of 128 x 1024" in capsys.readouterr().out
