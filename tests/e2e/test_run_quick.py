"""`radcal run` on the simulator's quick preset, against its ground truth (issue 5's checks)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from radcal.cli import main
from radcal.frontend.check import check_run
from radcal.io.dataset import open_dataset


@pytest.fixture(scope="module")
def quick_dataset(tmp_path_factory):
    from radcal.sim import simulate_dataset

    return simulate_dataset(tmp_path_factory.mktemp("sim") / "quick", preset="quick", seed=0)


@pytest.fixture(scope="module")
def frontend_run(quick_dataset, tmp_path_factory):
    run = tmp_path_factory.mktemp("run") / "run"
    assert main(["run", str(quick_dataset), "--out", str(run), "--to", "radar"]) == 0
    return run


@pytest.mark.slow
def test_frontend_meets_the_issue_checks_on_quick(quick_dataset, frontend_run):
    e = check_run(frontend_run, open_dataset(quick_dataset)).summary()
    assert e["stops_found_fraction"] >= 0.95 and e["moving_frames_used"] == 0
    assert e["pose_median_m"] < 0.02 and e["pose_median_deg"] < 0.1
    assert e["targets_found"] >= 0.8 * e["targets_expected"]
    assert e["target_median_m"] < 0.015
    assert e["radar_median_range_m"] < 0.02 and e["radar_median_azimuth_deg"] < 0.15
    assert e["false_association_fraction"] < 0.02


@pytest.mark.slow
def test_resume_uses_the_cache_and_a_config_change_reruns_from_its_stage(quick_dataset, frontend_run, tmp_path, capsys):
    assert main(["run", str(quick_dataset), "--out", str(frontend_run), "--to", "radar"]) == 0
    assert "ran nothing" in capsys.readouterr().out
    cfg = tmp_path / "run.yaml"
    cfg.write_text("radar:\n  sample_radius_m: 0.4\n")
    assert main(["run", str(quick_dataset), "--out", str(frontend_run), "--to", "radar", "--config", str(cfg)]) == 0
    assert "ran radar in" in capsys.readouterr().out
    assert main(["radar", str(quick_dataset), "--out", str(frontend_run), "--rerun"]) == 0  # back to the default config
    assert "ran radar in" in capsys.readouterr().out
    stage = json.loads((frontend_run / "stops" / "stage.json").read_text())
    assert stage["stage"] == "stops" and "config_hash" in stage


def test_bad_stage_and_foreign_folder_are_one_line_errors(quick_dataset, tmp_path, capsys):
    assert main(["run", str(quick_dataset), "--out", str(tmp_path / "r"), "--from", "mapp"]) == 2
    assert "--from mapp: no such stage" in capsys.readouterr().err
    other = tmp_path / "other"
    other.mkdir()
    (other / "x.txt").write_text("mine")
    assert main(["run", str(quick_dataset), "--out", str(other)]) == 2
    assert "no run.yaml: not a radcal run; pass --force" in capsys.readouterr().err
