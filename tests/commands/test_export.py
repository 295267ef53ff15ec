"""`radcal export`: a result's exports with the robot's frame names, every file naming them (issue 20)."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import yaml

from radcal.cli import main
from radcal.geometry import invert_transform, quaternion_to_matrix, transform_from_xyz_rpy
from radcal.io.exports import read_transform
from radcal.io.result import write_result
from radcal.types import CalibrationResult

T_TRUE = transform_from_xyz_rpy([0.5, -0.25, 0.05], [0.4, 3.0, 0.8])


@pytest.fixture
def result_dir(tmp_path):
    empty = np.zeros(0)
    result = CalibrationResult(loss="rep", T_radar_lidar=T_TRUE, T_radar_lidar_initial=np.eye(4), final_losses={"rep": 1.0},
                               loss_curves={}, residual_range_m=empty, residual_azimuth_rad=empty,
                               obs_id=np.zeros(0, dtype=int), iterations=3, converged=True, elapsed_s=0.5)
    write_result(result, tmp_path / "cal")
    return tmp_path / "cal"


def _tf_args(script: str) -> list[str]:
    return script.strip().splitlines()[-1].split()


@pytest.mark.parametrize("parent", ["radar", "lidar"])
def test_export_names_the_frames_in_every_file(result_dir, tmp_path, capsys, parent):
    out = tmp_path / "ros"
    assert main(["export", str(result_dir), "-o", str(out), "--radar-frame", "navtech", "--lidar-frame", "os_sensor",
                 "--parent", parent]) == 0
    parent_frame, child_frame = ("navtech", "os_sensor") if parent == "radar" else ("os_sensor", "navtech")
    assert capsys.readouterr().out.strip().endswith(f"({parent_frame} -> {child_frame})")
    T_parent_child = T_TRUE if parent == "radar" else invert_transform(T_TRUE)

    joint = ET.parse(out / "urdf_joint.xml").getroot()  # URDF as XML
    assert joint.tag == "joint" and joint.get("type") == "fixed"
    assert joint.find("parent").get("link") == parent_frame and joint.find("child").get("link") == child_frame
    origin = joint.find("origin")
    xyz = [float(v) for v in origin.get("xyz").split()]
    rpy = [float(v) for v in origin.get("rpy").split()]
    np.testing.assert_allclose(transform_from_xyz_rpy(xyz, np.degrees(rpy)), T_parent_child, atol=1e-12)

    ros1 = _tf_args((out / "static_transform_ros1.sh").read_text())  # x y z qx qy qz qw parent child
    assert ros1[-2:] == [parent_frame, child_frame]
    q = [float(v) for v in ros1[-6:-2]]
    np.testing.assert_allclose(quaternion_to_matrix(q), T_parent_child[:3, :3], atol=1e-12)
    ros2 = _tf_args((out / "static_transform_ros2.sh").read_text())
    assert ros2[ros2.index("--frame-id") + 1] == parent_frame and ros2[ros2.index("--child-frame-id") + 1] == child_frame
    assert float(ros2[ros2.index("--x") + 1]) == pytest.approx(T_parent_child[0, 3], abs=1e-15)

    doc = yaml.safe_load((out / "calibration.yaml").read_text())  # YAML round trip
    assert doc["frames"] == {"radar": "navtech", "lidar": "os_sensor", "parent": parent_frame, "child": child_frame}
    np.testing.assert_array_equal(read_transform(out / "calibration.yaml"), T_TRUE)
    assert json.loads((out / "calibration.json").read_text())["frames"] == doc["frames"]


def test_export_refuses_to_overwrite_and_a_missing_result_is_one_line(result_dir, tmp_path, capsys):
    assert main(["export", str(result_dir / "result.json"), "-o", str(tmp_path / "ros")]) == 0
    capsys.readouterr()
    assert main(["export", str(result_dir), "-o", str(tmp_path / "ros")]) == 2
    assert "pass --force" in capsys.readouterr().err
    assert main(["export", str(tmp_path), "-o", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no result.json here" in err
