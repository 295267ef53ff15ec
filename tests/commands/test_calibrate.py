"""`radcal calibrate` end to end on small simulated problems."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "calib"))
from problem_factory import make_problem  # noqa: E402

from radcal.cli import main
from radcal.io.problem import write_problem

FAST = "calib:\n  iterations: 40\n  rep_warmup_iterations: 20\n  network_warmup_iterations: 10\n  max_samples_per_observation: 8\n"


@pytest.fixture
def fast_config(tmp_path) -> Path:
    path = tmp_path / "fast.yaml"
    path.write_text(FAST)
    return path


def test_calibrate_writes_result_and_exports_and_refuses_to_overwrite(tmp_path, fast_config, capsys):
    write_problem(make_problem(2, num_observations=20), tmp_path / "p")
    out = tmp_path / "out"
    argv = ["calibrate", str(tmp_path / "p"), "--out", str(out), "--loss", "rep+ray", "--config", str(fast_config),
            "--monte-carlo", "3"]
    assert main(argv) == 0
    doc = json.loads((out / "result.json").read_text())
    assert doc["loss"] == "rep+ray"
    assert set(doc["parameters"]) == {"roll", "pitch", "yaw", "x", "y", "z"}
    assert doc["uncertainty"]["source"] == "monte_carlo"
    assert set(doc["uncertainties"]) == {"curvature", "monte_carlo"}
    assert len(doc["monte_carlo"]["runs"]) == 3
    assert (out / "calibration.yaml").exists()
    assert "truth" in capsys.readouterr().out
    assert main(argv) == 2
    assert "--force" in capsys.readouterr().err
    assert main(argv + ["--force"]) == 0


def test_without_samples_all_losses_runs_rep_and_rep_ray_and_mlp_is_refused(tmp_path, fast_config, capsys):
    write_problem(make_problem(2, num_observations=15, with_samples=False), tmp_path / "p")
    out = tmp_path / "out"
    assert main(["calibrate", str(tmp_path / "p"), "--out", str(out), "--all-losses", "--config", str(fast_config)]) == 0
    assert sorted(p.name for p in out.iterdir() if p.is_dir()) == ["rep", "rep_ray"]
    assert "mlp, mlp+ray skipped" in capsys.readouterr().err
    code = main(["calibrate", str(tmp_path / "p"), "--out", str(tmp_path / "o2"), "--loss", "mlp"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.strip().splitlines() == [
        "radcal: error: loss 'mlp' needs the radar samples around each target (samples.csv), and this problem "
        "has none; use --loss rep or --loss rep+ray"
    ]
    assert not (tmp_path / "o2").exists()


def test_unknown_loss_is_one_line_before_the_problem_is_read(tmp_path, capsys):
    # the problem folder does not exist: the choice is refused before anything is read
    assert main(["calibrate", str(tmp_path / "p"), "--out", str(tmp_path / "o"), "--loss", "nerf"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert "Invalid value for '--loss': 'nerf' is not one of 'rep', 'mlp', 'mlp+ray', 'rep+ray', 'energy'" in err
    assert not (tmp_path / "o").exists()


def test_loss_is_case_insensitive_and_frames_reach_every_export(tmp_path, fast_config, capsys):
    import xml.etree.ElementTree as ET

    import yaml

    from radcal.io.exports import read_transform

    write_problem(make_problem(2, num_observations=12, with_samples=False), tmp_path / "p")
    out = tmp_path / "out"
    argv = ["calibrate", str(tmp_path / "p"), "-o", str(out), "--loss", "REP", "--config", str(fast_config),
            "--radar-frame", "navtech", "--lidar-frame", "os_sensor", "--json"]
    assert main(argv) == 0
    captured = capsys.readouterr()
    doc = json.loads(captured.out)  # the whole of stdout is one JSON object
    assert doc["results"]["rep"]["loss"] == "rep"
    assert set(doc["results"]["rep"]["parameters"]) == {"roll", "pitch", "yaw", "x", "y", "z"}
    joint = ET.parse(out / "urdf_joint.xml").getroot()
    assert joint.find("parent").get("link") == "navtech" and joint.find("child").get("link") == "os_sensor"
    ros2 = (out / "static_transform_ros2.sh").read_text()
    assert "--frame-id navtech --child-frame-id os_sensor" in ros2
    assert ros2.rstrip().endswith("--frame-id navtech --child-frame-id os_sensor")
    assert "tf2_ros static_transform_publisher" in (out / "static_transform_ros1.sh").read_text()
    assert (out / "static_transform_ros1.sh").read_text().rstrip().endswith(" navtech os_sensor")
    cal = yaml.safe_load((out / "calibration.yaml").read_text())
    assert cal["frames"] == {"radar": "navtech", "lidar": "os_sensor", "parent": "navtech", "child": "os_sensor"}
    T = np.asarray(doc["results"]["rep"]["T_radar_lidar"])
    np.testing.assert_array_equal(read_transform(out / "calibration.yaml"), T)


def test_a_bad_frame_name_is_refused_before_any_work(tmp_path, capsys):
    assert main(["calibrate", str(tmp_path / "p"), "-o", str(tmp_path / "o"), "--lidar-frame", "os sensor"]) == 2
    err = capsys.readouterr().err
    assert err.strip() == "radcal: error: --lidar-frame 'os sensor' must be non-empty, without spaces, quotes or shell characters"
