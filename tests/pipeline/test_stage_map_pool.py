"""The map and stops stages over worker processes find what they find one scene after another, bit
for bit and in the same order, call the progress per scene in this process, and a worker's error
is the same one-line RadcalError."""

from __future__ import annotations

import dataclasses

import pytest
from exact import bits, missing_sweep_error, same_error_with_1_and_2_workers

from radcal.config import RunConfig, validate_config
from radcal.errors import ConfigError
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


@pytest.mark.slow
def test_two_workers_build_the_maps_of_one_bit_for_bit(quick_stops):
    one, progress_one = _maps(quick_stops, 1)
    two, progress_two = _maps(quick_stops, 2)
    scenes = list(quick_stops[1])
    assert len(scenes) == 2 and all(len(m.stop_index) == 3 and len(m.points) > 1000 for m in one.values())  # two real maps: both workers busy
    assert list(two) == list(one) == scenes
    assert bits(two, layout=True) == bits(one, layout=True)  # every pose, fitness, edge and map point, to the bit (and the arrays' layout)
    assert progress_two == progress_one == [("map", s) for s in scenes]


def test_a_scene_without_a_stop_gets_no_map(quick_stops):
    _, stops = quick_stops
    none = {s: dataclasses.replace(r, stops=()) for s, r in stops.items()}
    assert _maps(quick_stops, 2, none) == ({}, [])  # nothing to build: no worker started, no progress


@pytest.mark.slow
def test_an_error_in_a_worker_is_the_same_one_line_error(quick_stops):
    _, stops = quick_stops
    missing_sweep_error(lambda jobs, s: _maps(quick_stops, jobs, s), stops)  # the first scene: nothing is done before it fails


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
    assert bits(two, layout=True) == bits(one, layout=True)  # every window, stop, sweep time and note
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
    assert str(imu) in same_error_with_1_and_2_workers(lambda jobs: _stops(broken, jobs))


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
