"""The map and stops stages over worker processes find what they find one scene after another, bit
for bit and in the same order, call the progress per scene in this process, and a worker's error
is the same one-line RadcalError."""

from __future__ import annotations

import dataclasses
import struct

import numpy as np
import pytest

from radcal.config import RunConfig, validate_config
from radcal.errors import ConfigError, DatasetError
from radcal.io.dataset import open_dataset
from radcal.pipeline.stages import stage_map, stage_stops

SMALL_RADAR = {"num_azimuths": 100, "num_bins": 200}  # the map reads no radar scan: a smaller one simulates in half the time


@pytest.fixture(scope="module")
def quick_stops(tmp_path_factory):
    from radcal.sim import simulate_dataset

    dataset = open_dataset(simulate_dataset(tmp_path_factory.mktemp("sim") / "quick", preset="quick", seed=0, radar=SMALL_RADAR))
    return dataset, stage_stops(dataset, RunConfig())


def _maps(quick_stops, jobs: int, stops=None):
    dataset, found_stops = quick_stops
    config = validate_config(RunConfig, {"map": {"jobs": jobs}})
    seen: list[tuple[str, str]] = []
    out = stage_map(dataset, stops or found_stops, config, lambda stage, text: seen.append((stage, text)))
    return out, seen


def _bits(x: object) -> object:
    """x with every float and array as its bytes (NaN == NaN, -0.0 != 0.0), for an exact comparison."""
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return type(x).__name__, tuple((f.name, _bits(getattr(x, f.name))) for f in dataclasses.fields(x))
    if isinstance(x, dict):
        return tuple((_bits(k), _bits(v)) for k, v in x.items())
    if isinstance(x, (list, tuple)):
        return tuple(_bits(v) for v in x)
    if isinstance(x, np.ndarray):
        return x.dtype.str, x.shape, x.strides, x.tobytes()
    if isinstance(x, (float, np.floating)):
        return struct.pack("<d", float(x))
    return x


@pytest.mark.slow
def test_two_workers_build_the_maps_of_one_bit_for_bit(quick_stops):
    one, progress_one = _maps(quick_stops, 1)
    two, progress_two = _maps(quick_stops, 2)
    scenes = list(quick_stops[1])
    assert len(scenes) == 2 and all(len(m.stop_index) == 3 and len(m.points) > 1000 for m in one.values())  # two real maps: both workers busy
    assert list(two) == list(one) == scenes
    assert _bits(two) == _bits(one)  # every pose, fitness, edge and map point, to the bit (and the arrays' layout)
    assert progress_two == progress_one == [("map", s) for s in scenes]


def test_a_scene_without_a_stop_gets_no_map(quick_stops):
    _, stops = quick_stops
    none = {s: dataclasses.replace(r, stops=()) for s, r in stops.items()}
    assert _maps(quick_stops, 2, none) == ({}, [])  # nothing to build: no worker started, no progress


@pytest.mark.slow
def test_an_error_in_a_worker_is_the_same_one_line_error(quick_stops):
    _, stops = quick_stops
    first = list(stops)[0]  # the first scene: one after another, nothing is built before it fails
    bad = stops[first].stops[0]
    broken = dict(stops)  # a stop whose sweep is not in the dataset: the worker of that scene fails reading it, at once
    broken[first] = dataclasses.replace(stops[first], stops=(dataclasses.replace(bad, lidar_timestamps_us=(123,)),) + stops[first].stops[1:])
    errors = []
    for jobs in (1, 2):
        with pytest.raises(DatasetError) as e:
            _maps(quick_stops, jobs, broken)
        errors.append(str(e.value))
    assert errors[0] == errors[1]
    assert f"no lidar frame at 123 us in scene '{first}'" in errors[0] and "\n" not in errors[0]


def _stops(dataset, jobs: int):
    seen: list[tuple[str, str]] = []
    out = stage_stops(dataset, validate_config(RunConfig, {"stops": {"jobs": jobs}}), lambda stage, text: seen.append((stage, text)))
    return out, seen


@pytest.mark.slow
def test_two_workers_find_the_stops_of_one_bit_for_bit(quick_stops):
    dataset, _ = quick_stops
    one, progress_one = _stops(dataset, 1)
    two, progress_two = _stops(dataset, 2)
    assert list(two) == list(one) == list(dataset.scenes) and all(len(r.stops) == 3 for r in one.values())
    assert _bits(two) == _bits(one)  # every window, stop, sweep time and note
    assert progress_two == progress_one == [("stops", s) for s in dataset.scenes]


@pytest.mark.slow
def test_an_error_in_a_stops_worker_is_the_same_one_line_error(quick_stops, tmp_path):
    from radcal.io.dataset import Dataset

    dataset, _ = quick_stops
    first = dataset.scenes[0]
    for scene in dataset.scenes:  # a copy of the dataset made of links, the first scene's IMU file broken
        for entry in (dataset.root / scene).iterdir():
            (tmp_path / scene).mkdir(exist_ok=True)
            (tmp_path / scene / entry.name).symlink_to(entry)
    imu = tmp_path / first / dataset.config.imu.file
    imu.unlink()
    imu.write_text("not an IMU file\n")
    broken = Dataset(tmp_path, dataset.config, dataset.scenes)
    errors = []
    for jobs in (1, 2):
        with pytest.raises(DatasetError) as e:
            _stops(broken, jobs)
        errors.append(str(e.value))
    assert errors[0] == errors[1]
    assert str(imu) in errors[0] and "\n" not in errors[0]


def test_the_number_of_stops_and_map_jobs_leaves_the_stage_hashes_alone():
    from radcal.pipeline.table import STAGE_NAMES, config_hash

    plain, two = RunConfig(), validate_config(RunConfig, {"stops": {"jobs": 2}, "map": {"jobs": 2}})
    voxel = validate_config(RunConfig, {"map": {"icp_voxel_m": 0.3}})
    later = STAGE_NAMES[STAGE_NAMES.index("map"):]
    assert all(config_hash(two, s) == config_hash(plain, s) for s in STAGE_NAMES)
    assert all(config_hash(voxel, s) != config_hash(plain, s) for s in later)  # a setting that changes the map still counts


@pytest.mark.parametrize("section", ["stops", "map"])
def test_jobs_is_a_count_of_processes(section):
    assert getattr(RunConfig(), section).jobs == 0  # automatic: one per core, at most scene_pool.MAX_AUTO_JOBS
    with pytest.raises(ConfigError) as e:
        validate_config(RunConfig, {section: {"jobs": -1}})
    assert f"{section}.jobs" in str(e.value) and "\n" not in str(e.value)
