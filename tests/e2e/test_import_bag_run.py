"""A simulated dataset written to ROS bags and imported back gives the same frames, and `radcal run`
on it the same calibration problem as on the original folder (issue 8's equivalence check)."""

from __future__ import annotations

import numpy as np
import pytest

from radcal.cli import main
from radcal.io.dataset import open_dataset


@pytest.mark.slow
def test_imported_bags_give_a_byte_identical_dataset_and_the_same_problem(tmp_path) -> None:
    from radcal.io.rosbag_write import write_dataset_bags
    from radcal.pipeline import run_pipeline
    from radcal.sim import simulate_dataset

    original = simulate_dataset(tmp_path / "sim", preset="quick", seed=0)
    bags = write_dataset_bags(original, tmp_path / "bags", "ros1")
    resolution = open_dataset(original).config.radar.range_resolution_m
    imported = tmp_path / "imported"
    assert main(["import-bag", *map(str, bags), "--out", str(imported), "--range-resolution", repr(resolution),
                 "--dataset-config", str(original / "dataset.yaml")]) == 0

    # Every file of the imported folder is byte-identical to the original's (ground_truth.yaml
    # aside, which a bag does not carry): same frames, same points, same power, same IMU.
    import filecmp

    files = sorted(p.relative_to(original) for p in original.rglob("*") if p.is_file() and p.name != "ground_truth.yaml")
    assert sorted(p.relative_to(imported) for p in imported.rglob("*") if p.is_file()) == files
    _, mismatch, errors = filecmp.cmpfiles(original, imported, [str(f) for f in files], shallow=False)
    assert not mismatch and not errors
    a, b = open_dataset(original), open_dataset(imported)
    assert a.scenes == b.scenes and a.config == b.config

    # So `radcal run` sees the same data. Its map stage is not reproducible run to run (measured
    # 2026-12-13: target orientations up to 0.005 apart between two runs), so the problems are
    # compared within 1 cm; the calibration, which amplifies that noise, is not compared here.
    from radcal.io.problem import read_problem

    run_pipeline(original, tmp_path / "run_a", to_stage="radar")
    run_pipeline(imported, tmp_path / "run_b", to_stage="radar")
    pa, pb = read_problem(tmp_path / "run_a" / "problem"), read_problem(tmp_path / "run_b" / "problem")
    assert pa.num_observations == pb.num_observations > 0
    assert pa.scene == pb.scene and np.array_equal(pa.stop, pb.stop) and np.array_equal(pa.target, pb.target)
    np.testing.assert_allclose(pb.T_lidar_target, pa.T_lidar_target, atol=1e-2)
    np.testing.assert_allclose(pb.radar_range_m, pa.radar_range_m, atol=1e-2)
    np.testing.assert_array_equal(pb.T_radar_lidar_initial, pa.T_radar_lidar_initial)
