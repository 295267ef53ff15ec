from __future__ import annotations

import json
import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import yaml

from radcal.errors import OutputExistsError, RadcalError
from radcal.geometry import euler_to_matrix, invert_transform, make_transform, quaternion_to_matrix, transform_from_xyz_rpy
from radcal.io.exports import read_transform, write_exports
from radcal.types import CalibrationResult, Uncertainty


@pytest.fixture
def T(rng):
    return transform_from_xyz_rpy(rng.normal(size=3), rng.uniform(-30, 30, 3))


def _from_tf_args(values: list[float]) -> np.ndarray:
    return make_transform(quaternion_to_matrix(values[3:7]), values[:3])


def test_yaml_json_txt_reread_equal(tmp_path, T):
    paths = write_exports(T, tmp_path)
    for kind in ("yaml", "json", "boreas"):
        np.testing.assert_allclose(read_transform(paths[kind]), T, rtol=0, atol=1e-12, err_msg=kind)
    doc = yaml.safe_load(paths["yaml"].read_text())
    np.testing.assert_allclose(np.array(doc["T_lidar_radar"]), invert_transform(T), atol=1e-12)
    np.testing.assert_allclose(doc["radar_lidar"]["translation_m"]["x"], T[0, 3], atol=1e-12)
    rpy = np.radians([doc["radar_lidar"]["euler_deg"][k] for k in ("roll", "pitch", "yaw")])
    np.testing.assert_allclose(euler_to_matrix(rpy), T[:3, :3], atol=1e-12)
    np.testing.assert_allclose(quaternion_to_matrix(doc["radar_lidar"]["quaternion_xyzw"]), T[:3, :3], atol=1e-12)
    assert "Rz(yaw) @ Ry(pitch) @ Rx(roll)" in doc["euler_convention"]
    assert json.loads(paths["json"].read_text())["frames"] == {"radar": "radar", "lidar": "lidar", "parent": "radar", "child": "lidar"}


@pytest.mark.parametrize("parent", ["radar", "lidar"])
def test_ros_and_urdf_give_pose_of_child_in_parent(tmp_path, T, parent):
    paths = write_exports(T, tmp_path, parent_frame="base_radar", child_frame="os_sensor", parent=parent)
    T_parent_child = T if parent == "radar" else invert_transform(T)
    ros1 = paths["ros1"].read_text().splitlines()[-1].split()
    assert ros1[:4] == ["exec", "rosrun", "tf2_ros", "static_transform_publisher"]
    assert ros1[-2:] == ["base_radar", "os_sensor"]  # frame_id (parent) then child_frame_id
    np.testing.assert_allclose(_from_tf_args([float(v) for v in ros1[4:11]]), T_parent_child, atol=1e-12)
    ros2 = paths["ros2"].read_text().splitlines()[-1]
    named = dict(re.findall(r"--([\w-]+) (\S+)", ros2))
    assert named["frame-id"] == "base_radar" and named["child-frame-id"] == "os_sensor"
    np.testing.assert_allclose(_from_tf_args([float(named[k]) for k in ("x", "y", "z", "qx", "qy", "qz", "qw")]), T_parent_child, atol=1e-12)
    joint = ET.fromstring(paths["urdf"].read_text().split("-->", 1)[1])
    assert joint.find("parent").get("link") == "base_radar" and joint.find("child").get("link") == "os_sensor"
    origin = joint.find("origin")
    xyz = [float(v) for v in origin.get("xyz").split()]
    rpy = [float(v) for v in origin.get("rpy").split()]
    np.testing.assert_allclose(make_transform(euler_to_matrix(rpy), xyz), T_parent_child, atol=1e-12)
    # whichever is parent, the YAML still says which frame is the radar's
    frames = yaml.safe_load(paths["yaml"].read_text())["frames"]
    assert frames["radar"] == ("base_radar" if parent == "radar" else "os_sensor")


def test_uncertainty_and_result(tmp_path, T):
    u = Uncertainty(std=np.arange(6) * 0.1, ci95_low=-np.ones(6), ci95_high=np.ones(6), source="monte_carlo",
                    covariance=np.eye(6), poorly_constrained=("z",))
    result = CalibrationResult(
        loss="rep", T_radar_lidar=T, T_radar_lidar_initial=np.eye(4), final_losses={"rep": 0.5}, loss_curves={},
        residual_range_m=np.zeros(1), residual_azimuth_rad=np.zeros(1), obs_id=np.zeros(1, np.int64),
        iterations=10, converged=True, uncertainty=u,
    )
    paths = write_exports(result, tmp_path)
    doc = yaml.safe_load(paths["yaml"].read_text())
    assert doc["uncertainty"]["std"]["pitch_deg"] == pytest.approx(0.1)
    assert doc["uncertainty"]["std"]["z_m"] == pytest.approx(0.5)
    assert doc["uncertainty"]["poorly_constrained"] == ["z"]
    assert doc["result"]["loss"] == "rep" and doc["result"]["converged"] is True
    np.testing.assert_allclose(read_transform(paths["json"]), T, atol=1e-12)


def test_no_overwrite_without_force(tmp_path, T):
    write_exports(T, tmp_path)
    with pytest.raises(OutputExistsError, match="--force"):
        write_exports(T, tmp_path)
    write_exports(np.eye(4), tmp_path, force=True)
    np.testing.assert_array_equal(read_transform(tmp_path / "T_radar_lidar.txt"), np.eye(4))


def test_bad_transforms_are_errors(tmp_path, T):
    bad = T.copy()
    bad[0, 0] = 3.0
    with pytest.raises(RadcalError, match="not a rigid transform"):
        write_exports(bad, tmp_path)
    (tmp_path / "t.txt").write_text("1 2 3\n")
    with pytest.raises(RadcalError, match="must be 4x4") as info:
        read_transform(tmp_path / "t.txt")
    assert str(tmp_path / "t.txt") in str(info.value)
    (tmp_path / "c.yaml").write_text("foo: 1\n")
    with pytest.raises(RadcalError, match="no T_radar_lidar"):
        read_transform(tmp_path / "c.yaml")
