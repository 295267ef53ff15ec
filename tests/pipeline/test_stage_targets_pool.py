"""The targets stage over worker processes finds what it finds one scene after another, bit for
bit and in the same order, calls the progress per scene in this process, and a worker's error is
the same one-line RadcalError."""

from __future__ import annotations

import logging

import pytest
from exact import bits, missing_sweep_error

from radcal.config import RunConfig, validate_config
from radcal.io.dataset import open_dataset
from radcal.pipeline.scene_pool import scene_jobs
from radcal.pipeline.stages import stage_map, stage_stops, stage_targets


@pytest.fixture(scope="module")
def quick_stages(tmp_path_factory):
    from radcal.sim import simulate_dataset

    dataset = open_dataset(simulate_dataset(tmp_path_factory.mktemp("sim") / "quick", preset="quick", seed=0))
    config = RunConfig()
    stops = stage_stops(dataset, config)
    return dataset, stops, stage_map(dataset, stops, config)


def _targets(quick_stages, jobs: int, stops=None):
    dataset, found_stops, maps = quick_stages
    config = validate_config(RunConfig, {"targets": {"jobs": jobs}})
    seen: list[tuple[str, str]] = []
    out = stage_targets(dataset, stops or found_stops, maps, config, lambda stage, text: seen.append((stage, text)))
    return out, seen


@pytest.mark.slow
def test_two_workers_find_the_targets_of_one_bit_for_bit(quick_stages, caplog):
    caplog.set_level(logging.DEBUG, logger="radcal")
    one, progress_one = _targets(quick_stages, 1)
    notes_one = [(r.name, r.levelno, r.getMessage()) for r in caplog.records if r.name.startswith("radcal.frontend")]
    caplog.clear()
    two, progress_two = _targets(quick_stages, 2)
    notes_two = [(r.name, r.levelno, r.getMessage()) for r in caplog.records if r.name.startswith("radcal.frontend")]
    # what the scenes log reaches this process (`--verbose`) from the workers too, in the same order
    assert notes_two == notes_one and any("not fitted" in m for _, _, m in notes_one), notes_one
    scenes = list(quick_stages[2])
    assert len(scenes) == 2 and all(t.targets for t in one.values())  # two scenes, targets in both: a real test
    assert list(two) == list(one) == scenes
    assert bits(two) == bits(one)  # every pose, residual and note, to the bit
    assert progress_two == progress_one == [("targets", s) for s in scenes]


@pytest.mark.slow
def test_an_error_in_a_worker_is_the_same_one_line_error(quick_stages):
    _, stops, _ = quick_stages
    missing_sweep_error(lambda jobs, s: _targets(quick_stages, jobs, s), stops)  # the first scene: nothing is done before it fails


def test_jobs_automatic_is_one_per_core_at_most_two_and_never_more_than_the_scenes(monkeypatch):
    import radcal.pipeline.scene_pool as pool

    monkeypatch.setattr(pool, "available_cores", lambda: 8)
    assert [scene_jobs(0, n) for n in (1, 2, 5)] == [1, 2, 2]
    assert scene_jobs(3, 5) == 3 and scene_jobs(3, 2) == 2 and scene_jobs(1, 5) == 1
    monkeypatch.setattr(pool, "available_cores", lambda: 1)
    assert scene_jobs(0, 5) == 1  # one core: the scenes one after another, in this process


def test_the_number_of_jobs_leaves_the_stage_hashes_alone():
    from radcal.pipeline.table import config_hash

    plain, two = RunConfig(), validate_config(RunConfig, {"targets": {"jobs": 2}})
    gate = validate_config(RunConfig, {"targets": {"max_fit_rmse_m": 0.03}})
    assert all(config_hash(two, s) == config_hash(plain, s) for s in ("targets", "radar", "calibrate", "evaluate"))
    assert config_hash(gate, "targets") != config_hash(plain, "targets")  # a setting that changes the targets still counts
