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
        writer.add_lidar("scene_00", LidarFrame(t0, rng.normal(size=(2000, 3)) * [10, 10, 1], rng.random(2000)))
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
    out = " ".join("".join(capsys.readouterr()).split())  # results on stdout, the warning on stderr (issue 20)
    assert "warning: scene_00 stop 1: dropped, it does not register to any earlier stop (best fitness" in out
    assert "map: scene_00 1 registered" in out


# --- implausible inputs (issue 19): one line, exit 2, no input file changed, nothing written ---


def _hashes(folder: Path) -> dict[str, str]:
    import hashlib

    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def _edit_yaml(path: Path, section: str | None, key: str, value) -> None:
    import yaml

    doc = yaml.safe_load(path.read_text())
    block = doc if section is None else doc[section]
    if value is _DELETE:
        del block[key]
    else:
        block[key] = value
    path.write_text(yaml.safe_dump(doc, sort_keys=False))


_DELETE = object()


def _refused(argv: list[str], inputs: Path, out: Path, capsys) -> str:
    """Run the CLI on a bad input: exit 2, one line, the input unchanged, no output folder."""
    before = _hashes(inputs)
    assert main(argv) == 2
    line = _one_error_line(capsys)
    assert _hashes(inputs) == before
    assert not out.exists()
    return line


@pytest.mark.parametrize("section, key, value, problem", [
    ("initial_guess", "rpy_deg", [float("nan"), 4.0, -0.2], "'initial_guess.rpy_deg[0]' is nan: every number must be finite"),
    ("initial_guess", "xyz_m", [0.5, float("inf"), 0.0], "'initial_guess.xyz_m[1]' is inf: every number must be finite"),
    ("radar", "range_resolution_m", float("inf"), "'radar.range_resolution_m' is inf: every number must be finite"),
    ("radar", "range_resolution_m", 0.0, "'radar.range_resolution_m': Input should be greater than 0"),
    ("targets", "circumradius_m", -0.2, "'targets.circumradius_m': Input should be greater than 0"),
    ("targets", "circumradius_m", float("nan"), "'targets.circumradius_m' is nan: every number must be finite"),
    ("radar", "elevation_beamwidth_deg", 0.0, "'radar.elevation_beamwidth_deg': Input should be greater than 0"),
    ("radar", "azimuth_beamwidth_deg", float("-inf"), "'radar.azimuth_beamwidth_deg' is -inf: every number must be finite"),
    ("initial_guess", "xyz_m", [1e9, 0.0, 0.0], "'initial_guess.xyz_m' puts the lidar 1e+09 m from the radar: metres are "
                                                "expected, and a rig's lever arm within 100 m"),
    ("initial_guess", "rpy_deg", [0.0, 400.0, 0.0], "'initial_guess.rpy_deg[1]' is 400: degrees within one turn [-360, 360] "
                                                    "are expected"),
    ("ground_truth", "xyz_m", [0.0, 1e300, 0.0], "'ground_truth.xyz_m' puts the lidar 1e+300 m from the radar: metres are "
                                                 "expected, and a rig's lever arm within 100 m"),
    (None, "format", _DELETE, "missing required key 'format' (the first line must be format: radcal-problem/1)"),
])
def test_implausible_problem_yaml(problem_dir, tmp_path, capsys, section, key, value, problem):
    path = problem_dir / "problem.yaml"
    _edit_yaml(path, section, key, value)
    line = _refused(["calibrate", str(problem_dir), "--out", str(tmp_path / "out"), "--loss", "rep"],
                    problem_dir, tmp_path / "out", capsys)
    assert line == f"radcal: error: {path}: {problem}"


@pytest.mark.parametrize("column, value, problem", [
    ("radar_range_m", "1e9", "radar_range_m 1e+09 is beyond 2870.48 m, the most a radar of range_resolution_m 0.0438 "
                             "reaches in 65536 bins (problem.yaml declares no maximum range)"),
    ("radar_range_m", "-3.0", "radar_range_m must be positive, got -3.0"),
    ("radar_azimuth_rad", "45.0", "radar_azimuth_rad 45 is outside one turn [-2 pi, 2 pi]: azimuths are radians, not degrees"),
    ("radar_azimuth_rad", "inf", "column radar_azimuth_rad is inf (NaN or infinite)"),
    ("lidar_x", "nan", "column lidar_x is nan (NaN or infinite)"),
    ("lidar_y", "1e150", "the target is 1e+150 m from the lidar (lidar_x, lidar_y, lidar_z), beyond 2970.48 m: the radar's "
                         "reach (65536 bins of range_resolution_m) plus 100 m"),
])
def test_implausible_observation(problem_dir, tmp_path, capsys, column, value, problem):
    path = problem_dir / "observations.csv"
    edit_csv_cell(path, 6, column, value)
    line = _refused(["calibrate", str(problem_dir), "--out", str(tmp_path / "out"), "--loss", "rep"],
                    problem_dir, tmp_path / "out", capsys)
    assert line == f"radcal: error: {path}: line 6: {problem}"


@pytest.mark.parametrize("value, problem", [
    ("nan", "column x is nan (NaN or infinite)"),
    ("1e300", "the sample (x, y, z) is 1e+300 m from the radar, beyond its reach 2870.48 m (65536 bins of range_resolution_m)"),
])
def test_an_implausible_sample(tmp_path, capsys, value, problem):
    write_problem(make_problem(3, num_observations=12), tmp_path / "p")
    edit_csv_cell(tmp_path / "p" / "samples.csv", 4, "x", value)
    line = _refused(["calibrate", str(tmp_path / "p"), "--out", str(tmp_path / "out")], tmp_path / "p", tmp_path / "out", capsys)
    assert line == f"radcal: error: {tmp_path / 'p' / 'samples.csv'}: line 4: {problem}"


def test_azimuths_in_degrees_are_refused_at_the_first_row_outside_one_turn(tmp_path, capsys):
    p = make_problem(0, num_observations=30, with_samples=False)
    write_problem(type(p)(**{**p.__dict__, "radar_azimuth_rad": np.degrees(p.radar_azimuth_rad)}), tmp_path / "p")
    first = int(np.flatnonzero(np.abs(np.degrees(p.radar_azimuth_rad)) > 2 * np.pi)[0]) + 2
    line = _refused(["calibrate", str(tmp_path / "p"), "--out", str(tmp_path / "out"), "--loss", "rep"],
                    tmp_path / "p", tmp_path / "out", capsys)
    assert line.startswith(f"radcal: error: {tmp_path / 'p' / 'observations.csv'}: line {first}: radar_azimuth_rad ")
    assert line.endswith("is outside one turn [-2 pi, 2 pi]: azimuths are radians, not degrees")


def test_azimuths_in_zero_to_two_pi_warn_and_calibrate_as_in_minus_pi_to_pi(tmp_path, capsys, caplog):
    """A warning and a correct continuation: [0, 2 pi) is a convention the losses wrap, so the result
    is the [-pi, pi] problem's to 1e-6; the user still hears that they might be degrees."""
    import json

    p = make_problem(0, num_observations=30, with_samples=False)
    write_problem(p, tmp_path / "a")
    write_problem(type(p)(**{**p.__dict__, "radar_azimuth_rad": np.mod(p.radar_azimuth_rad, 2 * np.pi)}), tmp_path / "b")
    for name in ("a", "b"):
        assert main(["calibrate", str(tmp_path / name), "--out", str(tmp_path / f"out_{name}"), "--loss", "rep"]) == 0
    warned = [r.getMessage() for r in caplog.records if r.levelname == "WARNING" and "outside [-pi, pi]" in r.getMessage()]
    assert warned == [f"{tmp_path / 'b' / 'observations.csv'}: radar_azimuth_rad reaches "
                      f"{np.max(np.mod(p.radar_azimuth_rad, 2 * np.pi)):.3f}, outside [-pi, pi] but within one turn: "
                      "fine if the azimuths are in [0, 2 pi), wrong if they are degrees (radcal reads radians)"]
    a, b = (json.loads((tmp_path / f"out_{n}" / "result.json").read_text()) for n in ("a", "b"))
    assert a["parameters"].keys() == b["parameters"].keys()
    np.testing.assert_allclose(list(a["parameters"].values()), list(b["parameters"].values()), atol=1e-6)


def test_azimuths_the_initial_guess_does_not_predict_warn(tmp_path, caplog):
    """Yaw of the guess 40 deg off: the measured azimuths are a median 40 deg from the predicted ones."""
    p = make_problem(0, num_observations=30, with_samples=False)
    off = p.T_radar_lidar_initial @ transform_from_xyz_rpy([0, 0, 0], [0, 0, 40])
    write_problem(type(p)(**{**p.__dict__, "T_radar_lidar_initial": off}), tmp_path / "p")
    from radcal.io.problem import read_problem

    read_problem(tmp_path / "p")
    warned = [r.getMessage() for r in caplog.records if "median" in r.getMessage()]
    assert len(warned) == 1 and warned[0].startswith(f"{tmp_path / 'p' / 'observations.csv'}: the measured azimuths are a median ")
    assert 35 < float(warned[0].split("a median ")[1].split(" deg")[0]) < 42  # 40 deg of guess yaw less the true 1.05
    assert warned[0].endswith("deg from where the initial guess puts the lidar's targets (more than 20 deg): check "
                              "initial_guess (yaw, the direction T_radar_lidar) and that radar_azimuth_rad is radians, "
                              "counter-clockwise seen from above")
    caplog.clear()
    write_problem(p, tmp_path / "good")
    read_problem(tmp_path / "good")
    assert not [r for r in caplog.records if r.levelname == "WARNING"]


@pytest.mark.parametrize("section, key, value, problem", [
    ("initial_guess", "rpy_deg", [float("nan"), 4.0, -0.2], "'initial_guess.rpy_deg[0]' is nan: every number must be finite"),
    ("initial_guess", "xyz_m", [0.5, -0.25, float("inf")], "'initial_guess.xyz_m[2]' is inf: every number must be finite"),
    ("radar", "range_offset_m", float("nan"), "'radar.range_offset_m' is nan: every number must be finite"),
    ("radar", "range_resolution_m", float("inf"), "'radar.range_resolution_m' is inf: every number must be finite"),
    ("radar", "range_resolution_m", -0.04, "'radar.range_resolution_m': Input should be greater than 0"),
    ("radar", "elevation_beamwidth_deg", float("nan"), "'radar.elevation_beamwidth_deg' is nan: every number must be finite"),
    ("targets", "circumradius_m", 0.0, "'targets.circumradius_m': Input should be greater than 0"),
    ("targets", "count", 0, "'targets.count': Input should be greater than or equal to 1"),
    ("initial_guess", "xyz_m", [0.0, 0.0, 500.0], "'initial_guess.xyz_m' puts the lidar 500 m from the radar: metres are "
                                                  "expected, and a rig's lever arm within 100 m"),
    ("initial_guess", "rpy_deg", [0.0, 0.0, -720.0], "'initial_guess.rpy_deg[2]' is -720: degrees within one turn "
                                                     "[-360, 360] are expected"),
    (None, "format", _DELETE, "missing required key 'format' (the first line must be format: radcal-dataset/1)"),
])
def test_implausible_dataset_yaml(tmp_path, capsys, section, key, value, problem):
    root = _tiny_dataset(tmp_path / "ds", np.random.default_rng(0), imu=True)
    _edit_yaml(root / "dataset.yaml", section, key, value)
    line = _refused(["run", str(root), "--out", str(tmp_path / "run"), "--to", "stops"], root, tmp_path / "run", capsys)
    assert line == f"radcal: error: {root / 'dataset.yaml'}: {problem}"


def test_a_three_float_lidar_bin_read_with_the_default_four_fields(tmp_path, capsys):
    """3 float32 a point, 2000 points (divisible by 4): read as x, y, z, intensity it would give z
    of tens of metres and negative intensities; refused, with the fields assumed and how to set them."""
    rng = np.random.default_rng(0)
    (tmp_path / "in").mkdir()
    path = tmp_path / "in" / "1600000000000000.bin"
    np.c_[rng.uniform(-40, 40, (2000, 2)), rng.uniform(-1.8, 2.0, 2000)].astype("<f4").tofile(path)
    before = _hashes(tmp_path / "in")
    assert main(["inspect", str(path)]) == 2
    line = _one_error_line(capsys)
    assert line.startswith(f"radcal: error: {path}: read as float32 records of 4 fields (x, y, z, intensity) the "
                           "points look wrong: ")
    assert line.endswith("% of the intensities are negative or NaN; declare the file's fields (dataset.yaml "
                         "lidar.fields, e.g. [x, y, z] for 3 float32 a point; radcal inspect --fields), or set "
                         "lidar.check_plausibility: false in dataset.yaml if the data are right")
    assert _hashes(tmp_path / "in") == before
    assert main(["inspect", str(path), "--fields", "x,y,z"]) == 0
