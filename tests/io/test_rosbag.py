"""ROS 1 and ROS 2 bags written with rosbags from simulated-like data, imported, read back the same."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from radcal.errors import RadcalError, SensorFileError
from radcal.io.dataset import open_dataset
from radcal.io.radar_png import make_radar_scan
from radcal.io.rosbag import (
    BagReader,
    BagReadOptions,
    RadarConfig,
    TopicInfo,
    build_typestore,
    import_bags,
    lidar_frame_from_pointcloud2,
    per_point_time_s,
    select_topics,
)
from radcal.io.rosbag_write import pointcloud2_msg, typestore_for, write_bag
from radcal.types import ImuData, LidarFrame

T0_US = 1_700_000_000_000_000


def _has_mcap_writer() -> bool:
    try:
        from rosbags.rosbag2 import StoragePlugin  # noqa: F401
    except ImportError:
        return False
    return True


def make_data(rng: np.random.Generator, t0_us: int = T0_US, num_scans: int = 3, num_frames: int = 6,
              num_bins: int = 250, num_points: int = 700, num_imu: int = 80):
    """Radar scans (Navtech-like: 400 azimuths, 4 Hz), Ouster-like frames (10 Hz), IMU (100 Hz)."""
    scans = [
        make_radar_scan(
            t0_us + k * 250_000 + np.arange(400) * 625,
            (np.arange(400) * 14 + k) % 5600,
            rng.integers(0, 256, (400, num_bins)),
            range_resolution_m=0.0438,
        )
        for k in range(num_scans)
    ]
    frames = []
    for k in range(num_frames):
        n = num_points
        frames.append(
            LidarFrame(
                timestamp_us=t0_us + 3 + k * 100_000,
                xyz=rng.normal(0, 10, (n, 3)).astype(np.float32).astype(np.float64),
                intensity=rng.uniform(0, 500, n).astype(np.float32).astype(np.float64),
                ring=rng.integers(0, 128, n),
                time_s=np.rint(np.sort(rng.uniform(0, 0.1, n)) * 1e9) / 1e9,
            )
        )
    t = t0_us + np.arange(num_imu) * 10_000
    imu = ImuData(t_us=t, gyro=rng.normal(0, 0.01, (num_imu, 3)), accel=rng.normal([0, 0, 9.81], 0.05, (num_imu, 3)))
    return scans, frames, imu


MCAP_FIXTURE = Path(__file__).parent / "data" / "rosbag2_v9_mcap"


def mcap_fixture_data():
    """What tests/io/data/rosbag2_v9_mcap holds (written by rosbags 0.11 with write_bag)."""
    return make_data(np.random.default_rng(2024), num_scans=2, num_frames=2, num_bins=8, num_points=40, num_imu=5)


def test_committed_mcap_v9_bag_reads_with_any_rosbags(tmp_path: Path) -> None:
    """A ROS 2 MCAP bag of metadata version 9 (ROS 2 Jazzy on) imports with rosbags 0.9.23 as with 0.11.

    Regenerate (rosbags >= 0.10): cd tests/io && python -c "import test_rosbag; test_rosbag.write_mcap_fixture()".
    """
    summary = import_bags([MCAP_FIXTURE], tmp_path / "ds", BagReadOptions(range_resolution_m=0.0438))
    assert summary.scenes["scene_00"]["radar"] == 2
    assert_same_dataset(tmp_path / "ds", *mcap_fixture_data())
    mcap_file = next(MCAP_FIXTURE.glob("*.mcap"))
    summary = import_bags([mcap_file], tmp_path / "ds2", BagReadOptions(range_resolution_m=0.0438))
    assert summary.scenes["scene_00"]["lidar"] == 2


def write_mcap_fixture() -> None:
    import shutil

    shutil.rmtree(MCAP_FIXTURE, ignore_errors=True)
    scans, frames, imu = mcap_fixture_data()
    write_bag(MCAP_FIXTURE, "mcap", radar=scans, lidar=frames, imu=imu)


def assert_same_dataset(root: Path, scans, frames, imu, scene: str = "scene_00") -> None:
    ds = open_dataset(root)
    assert list(ds.radar_timestamps(scene)) == [s.timestamp_us for s in scans]
    assert list(ds.lidar_timestamps(scene)) == [f.timestamp_us for f in frames]
    for scan in scans:
        got = ds.load_radar(scene, scan.timestamp_us)
        np.testing.assert_array_equal(got.power, scan.power)
        np.testing.assert_array_equal(got.timestamps_us, scan.timestamps_us)
        np.testing.assert_array_equal(got.encoder, scan.encoder)
        np.testing.assert_allclose(got.azimuth_rad, scan.azimuth_rad, atol=1e-12)
        assert got.range_resolution_m == pytest.approx(0.0438)
    for frame in frames:
        got = ds.load_lidar(scene, frame.timestamp_us)
        np.testing.assert_array_equal(got.xyz, frame.xyz)
        np.testing.assert_array_equal(got.intensity, frame.intensity)
        np.testing.assert_array_equal(got.ring, frame.ring)
        np.testing.assert_allclose(got.time_s, frame.time_s, atol=1e-7)  # float32 on disk
    if imu is not None:
        got_imu = ds.load_imu(scene)
        np.testing.assert_array_equal(got_imu.t_us, imu.t_us)
        np.testing.assert_allclose(got_imu.gyro, imu.gyro, rtol=0, atol=1e-12)
        np.testing.assert_allclose(got_imu.accel, imu.accel, rtol=0, atol=1e-12)


@pytest.mark.parametrize("fmt", ["ros1", "db3", "mcap"])
def test_bag_round_trip_gives_the_same_dataset(tmp_path: Path, rng: np.random.Generator, fmt: str) -> None:
    if fmt == "mcap" and not _has_mcap_writer():
        pytest.skip("this rosbags version (< 0.10) cannot write MCAP")
    scans, frames, imu = make_data(rng)
    bag = write_bag(tmp_path / ("rec.bag" if fmt == "ros1" else "rec"), fmt, radar=scans, lidar=frames, imu=imu)
    summary = import_bags([bag], tmp_path / "ds", BagReadOptions(range_resolution_m=0.0438))
    assert summary.scenes["scene_00"]["radar"] == 3 and summary.scenes["scene_00"]["lidar"] == 6
    assert open_dataset(tmp_path / "ds").config.lidar.fields == ["x", "y", "z", "intensity", "ring", "time"]
    assert_same_dataset(tmp_path / "ds", scans, frames, imu)


def test_navtech_bscan_with_configuration_message(tmp_path: Path, rng: np.random.Generator) -> None:
    """RadarBScanMsg + RadarConfigurationMsg (ROS 2): resolution comes from the config message."""
    scans, frames, _ = make_data(rng)
    bag = write_bag(
        tmp_path / "navtech", "db3", radar=scans, lidar=frames, radar_message="bscan",
        radar_config=RadarConfig(range_resolution_m=0.0438, range_offset_m=0.0, encoder_size=5600),
        radar_topic="/radar_data/b_scan_msg",
    )
    import_bags([bag], tmp_path / "ds")
    assert_same_dataset(tmp_path / "ds", scans, frames, None)
    assert open_dataset(tmp_path / "ds").config.imu is None


def test_velodyne_layout_and_ros1_navtech_bscan(tmp_path: Path, rng: np.random.Generator) -> None:
    scans, frames, imu = make_data(rng)
    bag = write_bag(tmp_path / "v.bag", "ros1", radar=scans, lidar=frames, imu=imu, radar_message="bscan",
                    lidar_layout="velodyne", lidar_topic="/velodyne_points")
    import_bags([bag], tmp_path / "ds", BagReadOptions(range_resolution_m=0.0438))
    assert_same_dataset(tmp_path / "ds", scans, frames, imu)


def test_scene_gap_splits_a_long_bag_and_bags_number_on(tmp_path: Path, rng: np.random.Generator) -> None:
    a = make_data(rng)
    b = make_data(rng, t0_us=T0_US + 30_000_000)  # 30 s later: a pause while the targets moved
    bag = write_bag(tmp_path / "long.bag", "ros1", radar=a[0] + b[0], lidar=a[1] + b[1],
                    imu=ImuData(np.concatenate([a[2].t_us, b[2].t_us]), np.concatenate([a[2].gyro, b[2].gyro]),
                                np.concatenate([a[2].accel, b[2].accel])))
    c = make_data(rng, t0_us=T0_US + 90_000_000)
    bag2 = write_bag(tmp_path / "second.bag", "ros1", radar=c[0], lidar=c[1], imu=c[2])
    summary = import_bags([bag, bag2], tmp_path / "ds", BagReadOptions(range_resolution_m=0.0438, scene_gap_s=5.0))
    assert sorted(summary.scenes) == ["scene_00", "scene_01", "scene_02"]
    for scene, data in zip(["scene_00", "scene_01", "scene_02"], [a, b, c]):
        assert_same_dataset(tmp_path / "ds", *data, scene=scene)


def test_ouster_organised_cloud_drops_no_return_points_and_keeps_time(rng: np.random.Generator) -> None:
    store = typestore_for("db3")
    frame = LidarFrame(T0_US, np.array([[1.0, 2.0, 3.0], [0.0, 0.0, 0.0], [4.0, 5.0, 6.0]]),
                       np.array([1.0, 0.0, 2.0]), np.array([0, 1, 2]), np.array([0.0, 0.01, 0.02]))
    got = lidar_frame_from_pointcloud2(pointcloud2_msg(store, frame, True, "ouster"))
    np.testing.assert_array_equal(got.xyz, [[1, 2, 3], [4, 5, 6]])
    np.testing.assert_array_equal(got.ring, [0, 2])
    np.testing.assert_allclose(got.time_s, [0.0, 0.02], atol=1e-9)


def test_per_point_time_units() -> None:
    frame_us = 1_700_000_000_000_000
    np.testing.assert_allclose(per_point_time_s(np.array([0, 50_000_000], np.uint32), frame_us), [0, 0.05])
    np.testing.assert_allclose(per_point_time_s(np.array([0.0, 0.05], np.float32), frame_us), [0, 0.05], atol=1e-8)
    absolute = np.array([frame_us * 1e-6, frame_us * 1e-6 + 0.05])
    np.testing.assert_allclose(per_point_time_s(absolute, frame_us), [0, 0.05], atol=1e-6)
    np.testing.assert_allclose(per_point_time_s(absolute * 1e9, frame_us), [0, 0.05], atol=1e-6)


# --- failures: one clear line naming what is missing --------------------------------------------


def _topics(*items: tuple[str, str]) -> dict[str, TopicInfo]:
    return {t: TopicInfo(t, m, 10) for t, m in items}


def test_no_radar_topic_names_what_is_missing(tmp_path: Path, rng: np.random.Generator) -> None:
    _, frames, imu = make_data(rng)
    bag = write_bag(tmp_path / "nolidar.bag", "ros1", lidar=frames, imu=imu)
    with pytest.raises(SensorFileError) as err:
        import_bags([bag], tmp_path / "ds", BagReadOptions(range_resolution_m=0.0438))
    message = str(err.value)
    assert "\n" not in message and str(bag) in message
    assert "no radar topic in the bag" in message and "--radar-topic" in message and "/ouster/points" in message
    assert not (tmp_path / "ds").exists()


def test_camera_image_is_not_taken_for_radar_and_ambiguity_lists_topics() -> None:
    topics = _topics(("/camera/image_raw", "sensor_msgs/msg/Image"), ("/os/points", "sensor_msgs/msg/PointCloud2"))
    with pytest.raises(SensorFileError, match="no radar topic"):
        select_topics(topics, "b.bag")
    topics = _topics(("/navtech/polar", "sensor_msgs/msg/Image"), ("/a/points", "sensor_msgs/msg/PointCloud2"),
                     ("/b/points", "sensor_msgs/msg/PointCloud2"))
    with pytest.raises(SensorFileError, match=r"several lidar topics, choose one with --lidar-topic: /a/points .*/b/points"):
        select_topics(topics, "b.bag")
    chosen = select_topics(topics, "b.bag", lidar_topic="/b/points")
    assert chosen.radar.topic == "/navtech/polar" and chosen.lidar.topic == "/b/points"


def test_unknown_message_type_is_named(tmp_path: Path, rng: np.random.Generator) -> None:
    topics = _topics(("/radar", "std_msgs/msg/String"), ("/os/points", "sensor_msgs/msg/PointCloud2"))
    with pytest.raises(SensorFileError, match="--radar-topic /radar is of unknown message type std_msgs/msg/String"):
        select_topics(topics, "b.bag", radar_topic="/radar")

    class Conn:  # a ROS 2 .db3 connection without a definition of a custom type
        def __init__(self, topic: str, msgtype: str) -> None:
            self.topic, self.msgtype, self.msgdef, self.msgcount = topic, msgtype, "", 1

    _, problems = build_typestore([Conn("/r", "acme_msgs/msg/Radar"), Conn("/b", "navtech_msgs/msg/RadarBScanMsg")], True)
    assert "acme_msgs/msg/Radar" in problems and "navtech_msgs/msg/RadarBScanMsg" not in problems


def test_missing_range_resolution_says_which_option(tmp_path: Path, rng: np.random.Generator) -> None:
    scans, frames, _ = make_data(rng)
    bag = write_bag(tmp_path / "r.bag", "ros1", radar=scans, lidar=frames)
    with pytest.raises(SensorFileError, match="--range-resolution"):
        import_bags([bag], tmp_path / "ds")


@pytest.mark.parametrize("fmt", ["ros1", "db3"])
def test_truncated_bag_fails_with_one_line(tmp_path: Path, rng: np.random.Generator, fmt: str) -> None:
    scans, frames, imu = make_data(rng)
    bag = write_bag(tmp_path / ("t.bag" if fmt == "ros1" else "t"), fmt, radar=scans, lidar=frames, imu=imu)
    target = bag if fmt == "ros1" else next(bag.glob("*.db3"))
    data = target.read_bytes()
    target.write_bytes(data[: len(data) // 3])
    with pytest.raises(RadcalError) as err:
        import_bags([bag], tmp_path / "ds", BagReadOptions(range_resolution_m=0.0438))
    assert "\n" not in str(err.value) and "truncated or damaged" in str(err.value)


def test_not_a_bag(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(SensorFileError, match="not a ROS bag"):
        BagReader(tmp_path / "notes.txt")
    with pytest.raises(SensorFileError, match="bag not found"):
        BagReader(tmp_path / "missing.bag")


def test_a_bag_that_redefines_a_standard_type_wins() -> None:
    class Conn:
        topic, msgtype, msgcount = "/imu", "sensor_msgs/Imu", 1
        msgdef = "float64 only_this\n"

    store, problems = build_typestore([Conn()], ros2=False)
    assert not problems
    assert list(store.types["sensor_msgs/msg/Imu"].__dataclass_fields__)[:1] == ["only_this"]


def test_odometry_twist_is_written_beside_the_scene(tmp_path: Path, rng: np.random.Generator) -> None:
    scans, frames, _ = make_data(rng)
    store = typestore_for("ros1")
    from radcal.io.rosbag_write import _header

    Odometry = store.types["nav_msgs/msg/Odometry"]
    geo = {n: store.types[f"geometry_msgs/msg/{n}"] for n in ("Point", "Quaternion", "Pose", "PoseWithCovariance",
                                                                 "Vector3", "Twist", "TwistWithCovariance")}
    extra = []
    for k in range(3):
        t = T0_US + k * 50_000
        twist = geo["Twist"](linear=geo["Vector3"](x=0.5 * k, y=0.0, z=0.0), angular=geo["Vector3"](x=0.0, y=0.0, z=0.1))
        msg = Odometry(
            header=_header(store, t, "odom", False), child_frame_id="base",
            pose=geo["PoseWithCovariance"](pose=geo["Pose"](position=geo["Point"](x=0.0, y=0.0, z=0.0),
                                                            orientation=geo["Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)),
                                           covariance=np.zeros(36)),
            twist=geo["TwistWithCovariance"](twist=twist, covariance=np.zeros(36)),
        )
        extra.append(("/odom", "nav_msgs/msg/Odometry", t, msg))
    bag = write_bag(tmp_path / "o.bag", "ros1", radar=scans, lidar=frames, extra=extra)
    summary = import_bags([bag], tmp_path / "ds", BagReadOptions(range_resolution_m=0.0438))
    assert summary.scenes["scene_00"]["odometry"] == 3
    rows = (tmp_path / "ds" / "scene_00" / "odometry.csv").read_text().splitlines()
    assert rows[0] == "t_us,vx,vy,vz,wx,wy,wz"
    assert rows[3] == f"{T0_US + 100_000},1.0,0.0,0.0,0.0,0.0,0.1"


def test_real_oxford_scan_and_pjlab_cloud_survive_a_ros2_bag(realdata: Path, tmp_path: Path) -> None:
    from radcal.io.lidar_files import read_lidar
    from radcal.io.radar_png import decode_radar_png

    scan = decode_radar_png(realdata / "oxford_radar_1547131046353776.png", range_resolution_m=0.0438)
    cloud = read_lidar(realdata / "pjlab_lidar.pcd")
    frame = LidarFrame(scan.timestamp_us + 20_000, cloud.xyz.astype(np.float32).astype(np.float64),
                       cloud.intensity.astype(np.float32).astype(np.float64), cloud.ring, None)
    bag = write_bag(tmp_path / "real", "db3", radar=[scan], lidar=[frame], lidar_layout="velodyne")
    import_bags([bag], tmp_path / "ds", BagReadOptions(range_resolution_m=0.0438))
    ds = open_dataset(tmp_path / "ds")
    got = ds.load_radar("scene_00", scan.timestamp_us)
    np.testing.assert_array_equal(got.power, scan.power)
    np.testing.assert_array_equal(got.timestamps_us, scan.timestamps_us)
    np.testing.assert_array_equal(got.encoder, scan.encoder)
    points = ds.load_lidar("scene_00", frame.timestamp_us)
    assert points.num_points == 94_816
    np.testing.assert_array_equal(points.xyz, frame.xyz)
    np.testing.assert_array_equal(points.ring, frame.ring)
