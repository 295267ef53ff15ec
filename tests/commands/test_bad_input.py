"""Bad input through the CLI (issue 9): one clear line on stderr and exit code 2, or a warning and a
correct continuation where that is the better answer. The cases the readers' own tests cover
(tests/io, tests/commands/test_inspect.py) are not repeated here."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "calib"))
from problem_factory import edit_csv_cell, make_problem  # noqa: E402

from radcal.cli import main
from radcal.config import DatasetConfig
from radcal.geometry import transform_from_xyz_rpy
from radcal.io.dataset import DatasetWriter
from radcal.io.problem import write_problem
from radcal.io.radar_png import make_radar_scan
from radcal.types import ImuData, LidarFrame


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.startswith("radcal: error: ") and err.count("\n") == 1, err
    assert "Traceback" not in err
    return err.strip()


@pytest.fixture
def problem_dir(tmp_path) -> Path:
    write_problem(make_problem(3, num_observations=12, with_samples=False), tmp_path / "p")
    return tmp_path / "p"


def _calibrate(problem_dir: Path, out: Path) -> int:
    return main(["calibrate", str(problem_dir), "--out", str(out), "--loss", "rep"])


def test_problem_with_an_unknown_column(problem_dir, tmp_path, capsys):
    path = problem_dir / "observations.csv"
    lines = path.read_text().splitlines()
    path.write_text("\n".join([lines[0] + ",doppler"] + [ln + ",0" for ln in lines[1:]]) + "\n")
    assert _calibrate(problem_dir, tmp_path / "out") == 2
    err = _one_error_line(capsys)
    assert err.startswith(f"radcal: error: {path}: line 1: unknown column(s) doppler; expected obs_id,scene,stop,")
    assert not (tmp_path / "out").exists()


def test_problem_with_a_duplicate_id(problem_dir, tmp_path, capsys):
    path = problem_dir / "observations.csv"
    first = path.read_text().splitlines()[1].split(",")[0]
    edit_csv_cell(path, 3, "obs_id", first)
    assert _calibrate(problem_dir, tmp_path / "out") == 2
    assert _one_error_line(capsys) == f"radcal: error: {path}: line 3: duplicate obs_id {first} (first on line 2)"


def test_problem_with_a_quaternion_that_is_not_unit(problem_dir, tmp_path, capsys):
    path = problem_dir / "observations.csv"
    edit_csv_cell(path, 4, "lidar_qw", "3.0")
    assert _calibrate(problem_dir, tmp_path / "out") == 2
    err = _one_error_line(capsys)
    assert err.startswith(f"radcal: error: {path}: line 4: lidar quaternion (qx,qy,qz,qw) = [")
    assert "is not unit" in err


def test_an_initial_guess_far_from_the_data_is_said_and_what_to_check(tmp_path, capsys):
    """A warning and a correct continuation: the core converges from 15 degrees of yaw off, but the
    front end paired the returns near the wrong guess, so the user must hear it."""
    p = make_problem(0, num_observations=60)
    p = type(p)(**{**p.__dict__, "T_radar_lidar_initial": p.T_radar_lidar_initial @ transform_from_xyz_rpy([0, 0, 0], [0, 0, 15])})
    write_problem(p, tmp_path / "p")
    assert main(["calibrate", str(tmp_path / "p"), "--out", str(tmp_path / "out")]) == 0
    err = " ".join(capsys.readouterr().err.split())  # rich wraps long lines
    line = err[err.index("radcal: warning: the calibrated extrinsic"):]
    assert line.startswith("radcal: warning: the calibrated extrinsic is 1")
    assert "(more than 10 deg or 0.5 m): check initial_guess (degrees and metres, the direction T_radar_lidar" in line
    assert "run the radar stage again: its returns were paired with targets near where the guess put them" in line


def test_a_guess_near_the_data_gives_no_such_warning(tmp_path, capsys):
    write_problem(make_problem(0, num_observations=60), tmp_path / "p")
    assert main(["calibrate", str(tmp_path / "p"), "--out", str(tmp_path / "out")]) == 0
    assert "from the initial guess" not in capsys.readouterr().err


def _tiny_dataset(root: Path, rng, imu: bool) -> Path:
    """Three radar scans and three lidar frames of random points (nothing stays still), with or
    without an IMU that never reads gravity."""
    writer = DatasetWriter(root, DatasetConfig())
    for k in range(3):
        writer.add_radar("scene_00", make_radar_scan(1_000_000 + 250_000 * k + np.arange(8) * 100, np.arange(8) * 700,
                                                     rng.integers(0, 255, (8, 20)), range_resolution_m=0.0438))
        writer.add_lidar("scene_00", LidarFrame(1_000_000 + 100_000 * k, rng.normal(size=(200, 3)) * 5, rng.random(200)))
    if imu:
        t = 900_000 + np.arange(300) * 5000
        writer.write_imu("scene_00", ImuData(t, np.zeros((300, 3)), np.zeros((300, 3))))
    return writer.close()


def test_no_static_stop(tmp_path, capsys):
    root = _tiny_dataset(tmp_path / "ds", np.random.default_rng(0), imu=True)
    assert main(["run", str(root), "--out", str(tmp_path / "run"), "--to", "stops"]) == 2
    assert _one_error_line(capsys) == (f"radcal: error: {root}: no static stop found in any scene "
                                       "(check the IMU or the stops thresholds)")


def test_no_imu_and_no_motion_information(tmp_path, capsys):
    root = _tiny_dataset(tmp_path / "ds", np.random.default_rng(0), imu=False)
    assert main(["run", str(root), "--out", str(tmp_path / "run"), "--to", "stops"]) == 2
    assert _one_error_line(capsys) == (
        f"radcal: error: {root}: no static stop found in any scene: there is no IMU (imu.csv) and the lidar "
        "never stayed still between sweeps (stops.lidar_motion_threshold_m, _deg); record an IMU or stop for "
        "longer")


def test_a_target_the_radar_never_sees_is_named():
    from radcal.pipeline import unseen_targets

    rows = [{"scene": "scene_00", "stop": s, "target": t, "rejected": [] if t == 0 else ["weak: no cell above 60"],
             **({"obs_id": s} if t == 0 else {})} for s in range(3) for t in (0, 1)]
    assert unseen_targets(rows) == [
        "radar: scene_00 target 1 is never seen by the radar (no usable return at any of its 3 stops; first: weak: "
        "no cell above 60); check that it is inside the radar's range and elevation beam, not hidden from the radar, "
        "and the initial guess"]
    assert unseen_targets([r for r in rows if r["target"] == 0]) == []


# --- sensor files and datasets through `radcal inspect` (the readers' own tests assert the library errors) ---


def _inspect_error(capsys, path: Path) -> str:
    assert main(["inspect", str(path)]) == 2
    err = " ".join(capsys.readouterr().err.split())
    assert err.startswith(f"radcal: error: {path}") and "Traceback" not in err
    return err


def _scan_pixels(rng) -> np.ndarray:
    from radcal.io.radar_png import radar_scan_to_pixels

    scan = make_radar_scan(1_000_000 + np.arange(8) * 100, np.arange(8) * 700, rng.integers(0, 255, (8, 20)),
                           range_resolution_m=0.0438)
    return radar_scan_to_pixels(scan)


def _png_bytes(pixels: np.ndarray) -> bytes:
    import io

    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(pixels).save(buf, format="PNG")
    return buf.getvalue()


def test_png_of_the_wrong_bit_depth(tmp_path, capsys):
    path = tmp_path / "deep.png"
    path.write_bytes(_png_bytes(np.zeros((4, 30), np.uint16)))
    err = _inspect_error(capsys, path)
    assert "16-bit" in err or "mode I" in err


def test_png_whose_timestamps_go_backwards(tmp_path, capsys):
    pixels = _scan_pixels(np.random.default_rng(0))
    pixels[3, :8] = pixels[5, :8]  # row 3 later than row 4
    path = tmp_path / "backwards.png"
    path.write_bytes(_png_bytes(pixels))
    assert "timestamps go backwards at row 4" in _inspect_error(capsys, path)


def test_png_whose_encoder_is_out_of_range(tmp_path, capsys):
    pixels = _scan_pixels(np.random.default_rng(0))
    pixels[7, 8:10] = np.array([6000], "<u2").view(np.uint8)
    path = tmp_path / "encoder.png"
    path.write_bytes(_png_bytes(pixels))
    assert "encoder counter 6000 in row 7 is not below the encoder size 5600" in _inspect_error(capsys, path)


@pytest.mark.parametrize("content, problem", [(b"", "empty"), (np.full(8, np.nan, "<f4").tobytes(), "no finite point")])
def test_an_empty_cloud_and_one_of_only_nan_points(tmp_path, capsys, content, problem):
    path = tmp_path / "x.bin"
    path.write_bytes(content)
    assert problem in _inspect_error(capsys, path)


def test_pcd_with_an_unknown_field_type(tmp_path, capsys):
    path = tmp_path / "x.pcd"
    path.write_bytes(b"VERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 3\nTYPE F F F F\nCOUNT 1 1 1 1\nWIDTH 1\n"
                     b"HEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 1\nDATA binary\n" + b"\0" * 15)
    assert "PCD field 'intensity' has unknown type F of size 3" in _inspect_error(capsys, path)


def test_dataset_yaml_without_a_required_key(tmp_path, capsys):
    import yaml

    root = _tiny_dataset(tmp_path / "ds", np.random.default_rng(0), imu=False)
    doc = yaml.safe_load((root / "dataset.yaml").read_text())
    del doc["radar"]["range_resolution_m"]
    (root / "dataset.yaml").write_text(yaml.safe_dump(doc))
    assert (f"{root / 'dataset.yaml'}: missing required key 'radar.range_resolution_m' (metres per range bin of "
            "your radar; no default is safe)") in _inspect_error(capsys, root)


def test_a_scene_folder_without_lidar_or_radar(tmp_path, capsys):
    rng = np.random.default_rng(0)
    import yaml

    root = _tiny_dataset(tmp_path / "ds", rng, imu=False)
    doc = yaml.safe_load((root / "dataset.yaml").read_text())
    doc["scenes"] = ["scene_00", "scene_01"]
    (root / "dataset.yaml").write_text(yaml.safe_dump(doc))
    (root / "scene_01" / "radar").mkdir(parents=True)
    assert "scene 'scene_01' has no lidar/ folder" in _inspect_error(capsys, root)
    (root / "scene_01" / "lidar").mkdir()
    (root / "scene_01" / "radar").rmdir()
    err = _inspect_error(capsys, root)
    assert "scene 'scene_01' has no radar/ folder" in err


def test_a_stop_whose_frames_do_not_register_is_dropped_with_a_warning(tmp_path, capsys):
    """A warning and a correct continuation: two IMU stops whose lidar sweeps are unrelated noise;
    the second cannot register to the first, so it is left out and said so (the run goes on)."""
    rng = np.random.default_rng(0)
    writer = DatasetWriter(tmp_path / "ds", DatasetConfig())
    for t0 in (1_100_000, 1_350_000, 2_200_000, 2_450_000):
        writer.add_radar("scene_00", make_radar_scan(t0 + np.arange(8) * 100, np.arange(8) * 700,
                                                     rng.integers(0, 255, (8, 20)), range_resolution_m=0.0438))
    for t0 in range(1_000_000, 2_800_000, 100_000):
        writer.add_lidar("scene_00", LidarFrame(t0, rng.normal(size=(2000, 3)) * 10, rng.random(2000)))
    t = 800_000 + np.arange(2200) * 1000
    moving = (t > 1_600_000) & (t < 2_000_000)  # one drive between two rests
    gyro = np.zeros((len(t), 3))
    gyro[moving, 2] = 0.5
    acc = np.zeros((len(t), 3))
    acc[:, 2] = 9.81
    acc[moving, 0] = 1.0
    writer.write_imu("scene_00", ImuData(t, gyro, acc))
    root = writer.close()
    cfg = tmp_path / "run.yaml"
    cfg.write_text("stops:\n  verify_with_lidar: false\n")  # random sweeps never look still
    assert main(["run", str(root), "--out", str(tmp_path / "run"), "--to", "map", "--config", str(cfg)]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "warning: scene_00 stop 1: dropped, it does not register to any earlier stop (best fitness" in out
    assert "map: scene_00 1 registered" in out
