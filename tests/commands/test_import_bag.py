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
GIVEN = ["--initial-xyz", "0.5", "-0.25", "0.05", "--initial-rpy", "0", "-1.5", "180", "--circumradius", "0.2"]
FLAGS = ("--initial-xyz X Y Z --initial-rpy ROLL PITCH YAW (T_radar_lidar in metres and degrees, tape measure or CAD)")
SIZE_FLAG = "--circumradius M (the reflector's centre-to-tip distance, docs/target.md)"


def _data(rng: np.random.Generator):
    scans = [make_radar_scan(T0 + k * 250_000 + np.arange(400) * 625, (np.arange(400) * 14) % 5600,
                             rng.integers(0, 256, (400, 120)), range_resolution_m=0.0438) for k in range(2)]
    frames = [LidarFrame(T0 + k * 100_000, rng.normal(0, 5, (300, 3)).astype(np.float32).astype(np.float64),
                         rng.uniform(0, 9, 300).astype(np.float32).astype(np.float64)) for k in range(4)]
    return scans, frames


def test_import_bag_writes_a_dataset_and_prints_scenes(tmp_path: Path, rng, capsys) -> None:
    scans, frames = _data(rng)
    bag = write_bag(tmp_path / "rec.bag", "ros1", radar=scans, lidar=frames)
    assert main(["import-bag", str(bag), "--out", str(tmp_path / "ds"), "--range-resolution", "0.0438", *GIVEN]) == 0
    out = capsys.readouterr().out
    assert "scene_00: 2 radar, 4 lidar" in out
    ds = open_dataset(tmp_path / "ds")
    np.testing.assert_array_equal(ds.load_radar("scene_00", scans[1].timestamp_us).power, scans[1].power)
    # A second import into the same folder refuses without --force.
    assert main(["import-bag", str(bag), "--out", str(tmp_path / "ds"), "--range-resolution", "0.0438", *GIVEN]) == 2
    assert "--force" in capsys.readouterr().err
    assert main(["import-bag", str(bag), "--list"]) == 0
    assert "/talker1/Navtech/Polar (sensor_msgs/msg/Image, 2 msgs)" in capsys.readouterr().out


def test_import_bag_failures_are_one_line_exit_2(tmp_path: Path, rng, capsys) -> None:
    scans, frames = _data(rng)
    no_radar = write_bag(tmp_path / "lidar_only.bag", "ros1", lidar=frames)
    assert main(["import-bag", str(no_radar), "--out", str(tmp_path / "a"), "--range-resolution", "0.0438", *GIVEN]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "no radar topic in the bag" in err and str(no_radar) in err

    bag = write_bag(tmp_path / "rec.bag", "ros1", radar=scans, lidar=frames)
    assert main(["import-bag", str(bag), "--out", str(tmp_path / "b"), "--radar-topic", "/ouster/points",
                 "--range-resolution", "0.0438", *GIVEN]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "unknown message type sensor_msgs/msg/PointCloud2 for the radar" in err

    cut = tmp_path / "cut.bag"
    cut.write_bytes(bag.read_bytes()[:5000])
    assert main(["import-bag", str(cut), "--out", str(tmp_path / "c"), "--range-resolution", "0.0438", *GIVEN]) == 2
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
            "--calib", str(realdata / "radiate_default-calib.yaml"), "--circumradius", "0.2"]
    assert main(args) == 0
    assert "scene_00: 1 radar, 1 lidar" in capsys.readouterr().out
    assert open_dataset(tmp_path / "ds").config.initial_guess.xyz_m[1] == pytest.approx(-0.6003)
    assert main(["import-dataset", "nuscenes", str(seq), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Invalid value for 'KIND': 'nuscenes' is not one of 'boreas', 'oxford', 'radiate', 'ouster'" in err


@pytest.mark.skipif(importlib.util.find_spec("ouster") is None, reason="ouster-sdk is not installed (pip install 'radcal[ouster]')")
def test_import_dataset_ouster(realdata: Path, tmp_path: Path, capsys) -> None:
    assert main(["import-dataset", "ouster", str(realdata / "ouster_OS-1-128_v2.3.0_1024x10_lb_n3.pcap"),
                 "--out", str(tmp_path / "ds"), *GIVEN]) == 0
    assert "3 frames of 128 x 1024" in capsys.readouterr().out


def _hashes(folder: Path) -> dict[str, str]:
    import hashlib

    return {str(f.relative_to(folder)): hashlib.sha256(f.read_bytes()).hexdigest() for f in sorted(folder.rglob("*")) if f.is_file()}


def _refused(argv: list[str], inputs: Path, out: Path, capsys) -> str:
    """Exit 2, one line on stderr, the inputs unchanged and nothing written."""
    before = _hashes(inputs)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("radcal: error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    assert _hashes(inputs) == before and not out.exists()
    return err.strip()


def test_import_bag_invents_no_initial_guess_or_target_size(tmp_path: Path, rng, capsys) -> None:
    scans, frames = _data(rng)
    (tmp_path / "in").mkdir()
    bag = write_bag(tmp_path / "in" / "rec.bag", "ros1", radar=scans, lidar=frames)
    base = ["import-bag", str(bag), "--out", str(tmp_path / "ds"), "--range-resolution", "0.0438"]
    assert _refused(base, tmp_path / "in", tmp_path / "ds", capsys) == (
        f"radcal: error: give an initial guess and the target size (no default is safe): pass {FLAGS} and {SIZE_FLAG}, "
        "or set initial_guess and targets.circumradius_m in --dataset-config FILE")
    assert _refused(base + GIVEN[:8], tmp_path / "in", tmp_path / "ds", capsys) == (
        f"radcal: error: give the target size (no default is safe): pass {SIZE_FLAG}, or set targets.circumradius_m in "
        "--dataset-config FILE")
    assert _refused(base + GIVEN[:4] + GIVEN[8:], tmp_path / "in", tmp_path / "ds", capsys) == (
        "radcal: error: give the initial guess whole: --initial-xyz X Y Z and --initial-rpy ROLL PITCH YAW together")
    # a --dataset-config file gives them as well; the flags win over it
    cfg = tmp_path / "mine.yaml"
    cfg.write_text("targets: {circumradius_m: 0.3}\ninitial_guess: {xyz_m: [0.4, 0, 0], rpy_deg: [0, 0, 90]}\n")
    assert main(base + ["--dataset-config", str(cfg), "--circumradius", "0.25"]) == 0
    config = open_dataset(tmp_path / "ds").config
    assert config.targets.circumradius_m == 0.25 and config.initial_guess.rpy_deg == (0, 0, 90)


@pytest.mark.parametrize("flags, message", [
    (["--scene-gap", "-5"], "--scene-gap must be a positive number of seconds, got -5"),
    (["--scene-gap", "0"], "--scene-gap must be a positive number of seconds, got 0"),
    (["--range-resolution", "nan"], "--range-resolution must be a positive number of metres, got nan"),
    (["--encoder-size", "0"], "--encoder-size must be a positive number of counts per turn, got 0"),
    (["--circumradius", "-0.2"], "--circumradius must be a positive number of metres, got -0.2"),
    (["--initial-rpy", "nan", "0", "0"], "--initial-rpy must be three finite numbers, got nan 0 0"),
    (["--range-offset", "inf"], "--range-offset must be a finite number, got inf"),
    (["--initial-xyz", "500", "0", "0"], "'initial_guess.xyz_m' puts the lidar 500 m from the radar: metres are "
                                         "expected, and a rig's lever arm within 100 m"),
])
def test_import_bag_refuses_non_positive_gaps_and_sizes(tmp_path: Path, rng, capsys, flags, message) -> None:
    scans, frames = _data(rng)
    (tmp_path / "in").mkdir()
    bag = write_bag(tmp_path / "in" / "rec.bag", "ros1", radar=scans, lidar=frames)
    argv = ["import-bag", str(bag), "--out", str(tmp_path / "ds"), "--range-resolution", "0.0438", *GIVEN, *flags]
    assert _refused(argv, tmp_path / "in", tmp_path / "ds", capsys) == f"radcal: error: {message}"


def test_import_bag_refuses_a_nan_in_its_dataset_config(tmp_path: Path, rng, capsys) -> None:
    scans, frames = _data(rng)
    (tmp_path / "in").mkdir()
    bag = write_bag(tmp_path / "in" / "rec.bag", "ros1", radar=scans, lidar=frames)
    cfg = tmp_path / "mine.yaml"
    cfg.write_text("targets: {circumradius_m: 0.2}\ninitial_guess: {xyz_m: [0.5, 0, 0], rpy_deg: [.nan, 4.0, -0.2]}\n")
    argv = ["import-bag", str(bag), "--out", str(tmp_path / "ds"), "--range-resolution", "0.0438", "--dataset-config", str(cfg)]
    assert _refused(argv, tmp_path / "in", tmp_path / "ds", capsys) == (
        f"radcal: error: {cfg}: 'initial_guess.rpy_deg[0]' is nan: every number must be finite")


@pytest.mark.skipif(importlib.util.find_spec("ouster") is None, reason="ouster-sdk is not installed (pip install 'radcal[ouster]')")
def test_import_dataset_ouster_invents_no_initial_guess_or_target_size(realdata: Path, tmp_path: Path, capsys) -> None:
    pcap = tmp_path / "in" / "capture.pcap"
    pcap.parent.mkdir()
    shutil.copy(realdata / "ouster_OS-1-128_v2.3.0_1024x10_lb_n3.pcap", pcap)
    shutil.copy(realdata / "ouster_OS-1-128_v2.3.0_1024x10.json", pcap.with_suffix(".json"))
    argv = ["import-dataset", "ouster", str(pcap), "--out", str(tmp_path / "ds")]
    assert _refused(argv, tmp_path / "in", tmp_path / "ds", capsys) == (
        f"radcal: error: {pcap}: give an initial guess and the target size (no default is safe): pass {FLAGS} and {SIZE_FLAG}")
    assert _refused(argv + GIVEN[:8], tmp_path / "in", tmp_path / "ds", capsys) == (
        f"radcal: error: {pcap}: give the target size (no default is safe): pass {SIZE_FLAG}")


def test_import_dataset_radiate_needs_the_target_size(realdata: Path, tmp_path: Path, capsys) -> None:
    seq = tmp_path / "seq"
    (seq / "Navtech_Polar").mkdir(parents=True)
    (seq / "velo_lidar").mkdir()
    shutil.copy(realdata / "radiate_navtech_polar_000001.png", seq / "Navtech_Polar" / "000001.png")
    shutil.copy(realdata / "radiate_velo_lidar_000018.csv", seq / "velo_lidar" / "000001.csv")
    (seq / "Navtech_Polar.txt").write_text("Frame: 000001 Time: 1574859771.744660\n")
    (seq / "velo_lidar.txt").write_text("Frame: 000001 Time: 1574859771.788660\n")
    argv = ["import-dataset", "radiate", str(seq), "--out", str(tmp_path / "ds"), "--calib", str(realdata / "radiate_default-calib.yaml")]
    assert _refused(argv, seq, tmp_path / "ds", capsys) == (
        f"radcal: error: {seq}: give the target size (no default is safe): pass {SIZE_FLAG}")
    assert _refused(argv + ["--circumradius", "inf"], seq, tmp_path / "ds", capsys) == (
        "radcal: error: --circumradius must be a positive number of metres, got inf")
    assert _refused(argv + ["--circumradius", "0.2", "--start", "nan"], seq, tmp_path / "ds", capsys) == (
        "radcal: error: --start must be a finite number, got nan")  # was a ValueError traceback
