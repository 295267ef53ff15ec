"""Boreas, Oxford and RADIATE folders -> dataset format v1; RADIATE's calibration checked on real data."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from radcal.errors import ConfigError, DatasetError
from radcal.geometry import transform_from_xyz_rpy, transform_points
from radcal.io.dataset import open_dataset
from radcal.io.importers import (
    BOREAS_RESOLUTION_AFTER_M,
    BOREAS_RESOLUTION_BEFORE_M,
    alignment_score,
    boreas_range_resolution,
    import_boreas,
    import_dataset,
    import_oxford,
    import_radiate,
    read_radiate_timestamps,
)
from radcal.io.radar_png import encode_radar_png, make_radar_scan

SIZE = {"targets": {"circumradius_m": 0.2}}  # the importers invent no target size
RADIATE_RADAR_S = "1574859771.744660"
RADIATE_LIDAR_S = "1574859771.788660"  # 44 ms later, as the pair in shared/realdata


def radiate_sequence(realdata: Path, folder: Path) -> Path:
    """A RADIATE-shaped sequence folder (in tmp) around the real scan pair."""
    (folder / "Navtech_Polar").mkdir(parents=True)
    (folder / "velo_lidar").mkdir()
    shutil.copy(realdata / "radiate_navtech_polar_000001.png", folder / "Navtech_Polar" / "000001.png")
    shutil.copy(realdata / "radiate_velo_lidar_000018.csv", folder / "velo_lidar" / "000018.csv")
    (folder / "Navtech_Polar.txt").write_text(f"Frame: 000001 Time: {RADIATE_RADAR_S}\n")
    (folder / "velo_lidar.txt").write_text(f"Frame: 000018 Time: {RADIATE_LIDAR_S}\n")
    return folder


def test_radiate_imports_with_its_calibration_and_lidar_lands_on_radar(realdata: Path, tmp_path: Path) -> None:
    seq = radiate_sequence(realdata, tmp_path / "fog_6_0")
    summary = import_radiate(seq, tmp_path / "ds", calib=realdata / "radiate_default-calib.yaml", dataset_keys=SIZE)
    assert summary.scenes["scene_00"]["radar"] == 1 and summary.scenes["scene_00"]["lidar"] == 1
    ds = open_dataset(tmp_path / "ds")
    assert ds.config.radar.range_resolution_m == pytest.approx(0.173611)
    scan = ds.load_radar("scene_00", int(ds.radar_timestamps("scene_00")[0]))
    lidar = ds.load_lidar("scene_00", int(ds.lidar_timestamps("scene_00")[0]))
    assert (scan.num_azimuths, scan.num_bins) == (400, 576) and lidar.num_points == 20265
    assert lidar.timestamp_us - scan.timestamp_us == 44_000
    T = ds.config.initial_guess.as_matrix()
    np.testing.assert_allclose(T[:3, 3], [-0.120102, -0.6003, 0.250012], atol=1e-3)  # Rz(-90) of RADIATE's T

    # Alignment score: median distance from lidar points within 0.5 m of the radar plane (3-50 m
    # away) to the nearest radar Cartesian pixel brighter than the 98th percentile.
    right = alignment_score(scan, lidar.xyz, T).median_distance_m
    wrong = {
        name: alignment_score(scan, lidar.xyz, W @ T).median_distance_m
        for name, W in {
            "RADIATE's T without the frame turn": transform_from_xyz_rpy([0, 0, 0], [0, 0, 90]),
            "turned 180 deg": transform_from_xyz_rpy([0, 0, 0], [0, 0, 180]),
            "turned -90 deg": transform_from_xyz_rpy([0, 0, 0], [0, 0, -90]),
            "mirrored y": np.diag([1.0, -1.0, 1.0, 1.0]),
        }.items()
    }
    print(f"alignment: right {right:.3f} m; wrong", {k: round(v, 3) for k, v in wrong.items()})
    assert right < 0.45, right  # measured 0.35 m
    for name, d in wrong.items():
        assert d > 2.5 * right, (name, d, right)  # measured 1.0-4.2 m


def test_radiate_timestamps_and_bad_line(tmp_path: Path) -> None:
    path = tmp_path / "t.txt"
    path.write_text("Frame: 000001 Time: 1574859771.744660\nFrame: 000002 Time: 1574859772.0\n")
    assert read_radiate_timestamps(path) == {1: 1574859771744660, 2: 1574859772000000}
    path.write_text("Frame 1 at noon\n")
    with pytest.raises(DatasetError, match="line 1 is not 'Frame: NNNNNN Time: SECONDS'"):
        read_radiate_timestamps(path)


def _bright_scan(t_us: int, resolution: float, encoder: int, bin_index: int) -> object:
    power = np.zeros((400, 300), dtype=np.float32)
    counters = (np.arange(400) * 14) % 5600
    row = int(np.argmin(np.abs(counters - encoder)))
    power[row, bin_index] = 250
    return make_radar_scan(t_us + np.arange(400) * 625, counters, power, range_resolution_m=resolution), counters[row]


def test_boreas_z_down_frame_and_resolution_change(tmp_path: Path) -> None:
    assert boreas_range_resolution(1_600_000_000_000_000) == BOREAS_RESOLUTION_BEFORE_M
    assert boreas_range_resolution(1_640_000_000_000_000) == BOREAS_RESOLUTION_AFTER_M
    seq = tmp_path / "boreas-2021-11-14-09-47"
    for sub in ("radar", "lidar", "calib"):
        (seq / sub).mkdir(parents=True)
    # Boreas radar frame: x forward, y right, z down; lidar 0.2 m above it, yawed 45 deg.
    yaw = np.radians(45.0)
    T_boreas = np.array([[np.cos(yaw), np.sin(yaw), 0, 0.1], [np.sin(yaw), -np.cos(yaw), 0, -0.05], [0, 0, -1, -0.2], [0, 0, 0, 1]])
    np.savetxt(seq / "calib" / "T_radar_lidar.txt", T_boreas)
    target_lidar = np.array([[12.0, -5.0, -0.2]])  # a reflector, in the lidar frame, on the radar plane
    p_b = transform_points(T_boreas, target_lidar)[0]
    az_boreas = np.mod(np.arctan2(p_b[1], p_b[0]), 2 * np.pi)  # Boreas: azimuth = encoder * pi / 2800
    t = 1_636_900_000_000_000
    scan, counter = _bright_scan(t, BOREAS_RESOLUTION_AFTER_M, int(round(az_boreas * 2800 / np.pi)), int(np.hypot(p_b[0], p_b[1]) / BOREAS_RESOLUTION_AFTER_M))  # noqa: E501
    (seq / "radar" / f"{t}.png").write_bytes(encode_radar_png(scan))
    points = np.c_[target_lidar, [[7.0, 3.0, 0.01]]].astype(np.float32)
    points.tofile(seq / "lidar" / f"{t + 50_000}.bin")
    import_boreas(seq, tmp_path / "ds", dataset_keys=SIZE)
    ds = open_dataset(tmp_path / "ds")
    assert ds.config.radar.range_resolution_m == BOREAS_RESOLUTION_AFTER_M
    assert ds.config.lidar.fields == ["x", "y", "z", "intensity", "ring", "time"]
    T = ds.config.initial_guess.as_matrix()
    np.testing.assert_allclose(T[:3, :3], transform_from_xyz_rpy([0, 0, 0], [0, 0, -45])[:3, :3], atol=1e-6)
    p = transform_points(T, target_lidar)[0]
    assert abs(p[2]) < 1e-9  # on the radar plane, z up
    loaded = ds.load_radar("scene_00", t)
    row, col = np.unravel_index(np.argmax(loaded.power), loaded.power.shape)
    assert np.degrees(abs(np.angle(np.exp(1j * (loaded.azimuth_rad[row] - np.arctan2(p[1], p[0])))))) < 0.5
    assert abs(loaded.range_m[col] - np.hypot(p[0], p[1])) < BOREAS_RESOLUTION_AFTER_M
    lidar = ds.load_lidar("scene_00", t + 50_000)
    np.testing.assert_allclose(lidar.time_s, [0.01], atol=1e-7)


def test_oxford_velodyne_4xN_and_extrinsics(tmp_path: Path, rng: np.random.Generator) -> None:
    seq = tmp_path / "2019-01-10-14-36-48"
    for sub in ("radar", "velodyne_left", "extrinsics"):
        (seq / sub).mkdir(parents=True)
    t = 1547131046353776
    scan = make_radar_scan(t + np.arange(400) * 625, (np.arange(400) * 14) % 5600, rng.integers(0, 256, (400, 100)), range_resolution_m=0.0438)
    (seq / "radar" / f"{t}.png").write_bytes(encode_radar_png(scan))
    xyzi = np.abs(rng.normal(size=(50, 4))).astype(np.float32)  # a reflectance is never negative
    xyzi.T.copy().tofile(seq / "velodyne_left" / f"{t + 10}.bin")  # stored as 4 x N
    (seq / "extrinsics" / "radar.txt").write_text("-0.71813 0.12 -0.54479 0 0.05 0\n")
    (seq / "extrinsics" / "velodyne_left.txt").write_text("-0.60072 -0.34077 -0.26837 -0.0053948 -0.041998 -3.1337\n")
    import_oxford(seq, tmp_path / "ds", dataset_keys=SIZE)
    ds = open_dataset(tmp_path / "ds")
    frame = ds.load_lidar("scene_00", t + 10)
    np.testing.assert_array_equal(frame.xyz, xyzi[:, :3].astype(np.float64))
    np.testing.assert_array_equal(ds.load_radar("scene_00", t).power, scan.power)
    T = ds.config.initial_guess.as_matrix()
    # Oxford's vehicle frame is z down: the left Velodyne sits 0.28 m below the radar and 0.46 m
    # to its left, i.e. z < 0 and y > 0 in radcal's z-up radar frame.
    assert T[2, 3] == pytest.approx(-(0.54479 - 0.26837), abs=0.01)
    assert T[1, 3] == pytest.approx(0.12 + 0.34077, abs=0.01)


def test_unknown_kind_and_missing_folder(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="unknown dataset kind 'nuscenes'"):
        import_dataset("nuscenes", tmp_path, tmp_path / "ds")
    with pytest.raises(DatasetError, match="no Boreas radar folder"):
        import_dataset("boreas", tmp_path, tmp_path / "ds")
    (tmp_path / "calib.yaml").write_text("lidar_calib: {T: [1, 2]}\n")
    from radcal.io.importers import read_radiate_calib

    with pytest.raises(ConfigError, match="lidar_calib T and R must have 3 values each"):
        read_radiate_calib(tmp_path / "calib.yaml")


def _hashes(folder: Path) -> dict[str, str]:
    import hashlib

    return {str(f.relative_to(folder)): hashlib.sha256(f.read_bytes()).hexdigest() for f in sorted(folder.rglob("*")) if f.is_file()}


def test_no_guess_and_no_size_are_invented(realdata: Path, tmp_path: Path) -> None:
    """Without its calibration a RADIATE sequence has no initial guess; without dataset_keys no target
    size: each is one ConfigError saying the exact flags, before anything is written."""
    seq = radiate_sequence(realdata, tmp_path / "seq")
    before = _hashes(seq)
    flags = ("--initial-xyz X Y Z --initial-rpy ROLL PITCH YAW (T_radar_lidar in metres and degrees, tape measure "
             "or CAD)")
    size = "--circumradius M (the reflector's centre-to-tip distance, docs/target.md)"
    with pytest.raises(ConfigError) as info:
        import_radiate(seq, tmp_path / "a")  # no *calib*.yaml beside it
    assert str(info.value) == f"{seq}: give an initial guess and the target size (no default is safe): pass {flags} and {size}"
    with pytest.raises(ConfigError) as info:
        import_radiate(seq, tmp_path / "a", dataset_keys=SIZE)
    assert str(info.value) == f"{seq}: give an initial guess (no default is safe): pass {flags}"
    with pytest.raises(ConfigError) as info:
        import_radiate(seq, tmp_path / "a", calib=realdata / "radiate_default-calib.yaml")
    assert str(info.value) == f"{seq}: give the target size (no default is safe): pass {size}"
    assert not (tmp_path / "a").exists() and _hashes(seq) == before
    guess = {"initial_guess": {"xyz_m": [0.1, -0.6, 0.25], "rpy_deg": [0.0, 1.0, -90.0]}}
    summary = import_radiate(seq, tmp_path / "b", dataset_keys={**guess, **SIZE})
    assert summary.notes[0] == "initial_guess = as given"
    config = open_dataset(tmp_path / "b").config
    assert config.initial_guess.rpy_deg == (0.0, 1.0, -90.0) and config.targets.circumradius_m == 0.2


def test_given_keys_are_validated(realdata: Path, tmp_path: Path) -> None:
    seq = radiate_sequence(realdata, tmp_path / "seq")
    nan_guess = {"initial_guess": {"xyz_m": [float("nan"), 0, 0], "rpy_deg": [0, 0, 0]}, **SIZE}
    with pytest.raises(ConfigError, match=r"^dataset settings: 'initial_guess.xyz_m\[0\]' is nan: every number must be finite$"):
        import_radiate(seq, tmp_path / "a", dataset_keys=nan_guess)
    with pytest.raises(ConfigError, match=r"^dataset settings: 'targets.circumradius_m': Input should be greater than 0$"):
        import_radiate(seq, tmp_path / "a", calib=realdata / "radiate_default-calib.yaml",
                       dataset_keys={"targets": {"circumradius_m": -0.2}})
    with pytest.raises(ConfigError, match=r"^dataset settings: 'initial_guess.rpy_deg\[2\]' is 540: degrees within one "
                                          r"turn \[-360, 360\] are expected$"):
        import_radiate(seq, tmp_path / "a", dataset_keys={"initial_guess": {"xyz_m": [0, 0, 0], "rpy_deg": [0, 0, 540]}, **SIZE})
    assert not (tmp_path / "a").exists()
