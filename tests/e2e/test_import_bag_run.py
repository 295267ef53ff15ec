"""A simulated dataset written to ROS bags and imported back gives the same frames, and `radcal run`
on it the same calibration as on the original folder, bit for bit (issue 8's equivalence check)."""

from __future__ import annotations

import filecmp
from pathlib import Path

import numpy as np
import pytest

from radcal.cli import main
from radcal.io.dataset import open_dataset
from radcal.io.outputs import MANIFEST

# Artefacts of a run that depend only on the data and the config (run.yaml, problem.yaml and the
# stage.json files also hold the dataset's path or the elapsed time).
RUN_ARTEFACTS = (
    "stops/stops.json",
    "map/maps.json",
    "map/scene_00.npy",
    "map/scene_01.npy",
    "targets/targets.json",
    "radar/detections.json",
    "problem/observations.csv",
    "problem/samples.csv",
    "calibrate/T_radar_lidar.txt",
)


def _import(bags: list[Path], original: Path, out: Path) -> Path:
    resolution = open_dataset(original).config.radar.range_resolution_m
    assert main(["import-bag", *map(str, bags), "--out", str(out), "--range-resolution", repr(resolution),
                 "--dataset-config", str(original / "dataset.yaml")]) == 0  # fmt: skip
    return out


def _assert_same_files(original: Path, imported: Path) -> None:
    """Every file of the imported folder is byte-identical to the original's (ground_truth.yaml
    aside, which a bag does not carry, and radcal's manifest of what it wrote, which lists it):
    same frames, same points, same power, same IMU."""
    not_data = ("ground_truth.yaml", MANIFEST)
    files = sorted(p.relative_to(original) for p in original.rglob("*") if p.is_file() and p.name not in not_data)
    assert sorted(p.relative_to(imported) for p in imported.rglob("*") if p.is_file() and p.name != MANIFEST) == files
    _, mismatch, errors = filecmp.cmpfiles(original, imported, [str(f) for f in files], shallow=False)
    assert not mismatch and not errors
    a, b = open_dataset(original), open_dataset(imported)
    assert a.scenes == b.scenes and a.config == b.config


@pytest.mark.slow
def test_imported_bags_give_a_byte_identical_dataset_and_the_same_calibration(tmp_path: Path) -> None:
    """ROS 1 and ROS 2 (.db3) bags import to the original's bytes; `radcal run` on the ROS 1 import
    and on the original folder gives the same artefacts and T_radar_lidar, compared exactly.

    Exact, not within a tolerance: the run is bit-reproducible (MapConfig.num_threads = 1, see
    radcal.frontend.registration) and both inputs are the same bytes, so any difference at all
    means something nondeterministic or path-dependent entered the pipeline.
    """
    from radcal.io.result import read_results_json
    from radcal.io.rosbag_write import write_dataset_bags
    from radcal.sim import simulate_dataset

    original = simulate_dataset(tmp_path / "sim", preset="quick", seed=0)
    imported = _import(write_dataset_bags(original, tmp_path / "bags1", "ros1"), original, tmp_path / "imported1")
    _assert_same_files(original, imported)
    _assert_same_files(original, _import(write_dataset_bags(original, tmp_path / "bags2", "db3"), original, tmp_path / "imported2"))

    runs = {}
    for name, dataset in (("original", original), ("imported", imported)):
        runs[name] = tmp_path / f"run_{name}"
        assert main(["run", str(dataset), "--out", str(runs[name]), "--to", "calibrate"]) == 0
    for rel in RUN_ARTEFACTS:
        assert (runs["original"] / rel).read_bytes() == (runs["imported"] / rel).read_bytes(), rel
    a, b = (next(iter(read_results_json(runs[n] / "calibrate" / "result.json").values())) for n in ("original", "imported"))
    assert a.loss == b.loss
    np.testing.assert_array_equal(b.T_radar_lidar, a.T_radar_lidar)
    gt = open_dataset(original).ground_truth.T_radar_lidar
    assert np.linalg.norm(a.T_radar_lidar[:3, 3] - gt[:3, 3]) < 0.05  # and it is a calibration, not garbage
