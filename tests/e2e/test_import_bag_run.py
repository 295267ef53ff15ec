"""A simulated dataset written to ROS bags and imported back gives the same frames and the same
`radcal run` calibration as the original folder (issue 8's equivalence check)."""

from __future__ import annotations

import numpy as np
import pytest

from radcal.cli import main
from radcal.io.dataset import open_dataset


@pytest.mark.slow
def test_imported_bags_give_the_same_dataset_and_calibration(tmp_path) -> None:
    from radcal.io.rosbag_write import write_dataset_bags
    from radcal.pipeline import run_pipeline
    from radcal.sim import simulate_dataset

    original = simulate_dataset(tmp_path / "sim", preset="quick", seed=0)
    bags = write_dataset_bags(original, tmp_path / "bags", "ros1")
    resolution = open_dataset(original).config.radar.range_resolution_m
    imported = tmp_path / "imported"
    assert main(["import-bag", *map(str, bags), "--out", str(imported), "--range-resolution", repr(resolution),
                 "--dataset-config", str(original / "dataset.yaml")]) == 0

    a, b = open_dataset(original), open_dataset(imported)
    assert a.scenes == b.scenes and a.config == b.config
    for scene in a.scenes:
        np.testing.assert_array_equal(a.radar_timestamps(scene), b.radar_timestamps(scene))
        np.testing.assert_array_equal(a.lidar_timestamps(scene), b.lidar_timestamps(scene))
        for t in a.radar_timestamps(scene):
            np.testing.assert_array_equal(a.load_radar(scene, int(t)).power, b.load_radar(scene, int(t)).power)
        for t in a.lidar_timestamps(scene):
            fa, fb = a.load_lidar(scene, int(t)), b.load_lidar(scene, int(t))
            np.testing.assert_array_equal(fa.xyz, fb.xyz)
            np.testing.assert_array_equal(fa.intensity, fb.intensity)
        ia, ib = a.load_imu(scene), b.load_imu(scene)
        np.testing.assert_array_equal(ia.t_us, ib.t_us)
        np.testing.assert_array_equal(ia.gyro, ib.gyro)

    # The frames are bit-identical, so any difference is the pipeline's own: two runs on the SAME
    # folder differ too (map stage not reproducible, measured 0.14 mm and 0.004 deg apart on
    # 2026-12-13), so "same" is within 1 mm and 0.02 deg, far inside the calibration's accuracy.
    from radcal.geometry import rotation_angle_deg

    ra = run_pipeline(original, tmp_path / "run_a")
    rb = run_pipeline(imported, tmp_path / "run_b")
    Ta, Tb = ra.result.T_radar_lidar, rb.result.T_radar_lidar
    assert np.abs(Ta[:3, 3] - Tb[:3, 3]).max() < 1e-3
    assert rotation_angle_deg(Ta[:3, :3], Tb[:3, :3]) < 0.02
