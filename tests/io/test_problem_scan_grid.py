"""problem.yaml's radar.azimuths_per_turn (issue 17): written and read back; an old problem.yaml
without it (or without range_resolution_m) is read with the grid inferred from the samples and a
logged note."""

from __future__ import annotations

import logging
import re

import numpy as np
import pytest
import yaml

from radcal.errors import ProblemError
from radcal.io.problem import read_problem, write_problem
from radcal.sim import simulate_problem


@pytest.fixture(scope="module")
def problem():
    return simulate_problem(None, "quick", 0)


def _strip_radar_keys(folder, *keys):
    path = folder / "problem.yaml"
    doc = yaml.safe_load(path.read_text())
    for key in keys:
        del doc["radar"][key]
    path.write_text(yaml.safe_dump(doc, sort_keys=False))


def test_azimuths_per_turn_round_trips(tmp_path, problem):
    write_problem(problem, tmp_path / "p")
    assert "azimuths_per_turn: 400" in (tmp_path / "p" / "problem.yaml").read_text()
    assert read_problem(tmp_path / "p").azimuths_per_turn == 400


def test_an_old_problem_yaml_gets_its_grid_from_the_samples(tmp_path, problem, caplog):
    rounded = problem.__class__(**{**problem.__dict__, "sample_xyz_radar": np.round(problem.sample_xyz_radar, 4)})
    write_problem(rounded, tmp_path / "p")
    _strip_radar_keys(tmp_path / "p", "azimuths_per_turn", "range_resolution_m")
    with caplog.at_level(logging.INFO, logger="radcal.io.problem"):
        back = read_problem(tmp_path / "p")
    assert back.azimuths_per_turn == 400
    assert back.range_resolution_m == pytest.approx(problem.range_resolution_m, rel=1e-4)
    text = caplog.text
    assert "radar.azimuths_per_turn not declared; inferred 400 from the samples' azimuths" in text
    said = re.search(r"radar.range_resolution_m not declared; inferred ([0-9.]+) m from the samples' ranges", text)
    assert said and float(said.group(1)) == pytest.approx(0.0438, rel=1e-4)


def test_an_old_problem_yaml_without_samples_keeps_the_grid_unknown(tmp_path, problem):
    bare = problem.__class__(**{**problem.__dict__, "sample_xyz_radar": None, "sample_energy": None,
                                "sample_obs_index": None})
    write_problem(bare, tmp_path / "p")
    _strip_radar_keys(tmp_path / "p", "azimuths_per_turn")
    assert read_problem(tmp_path / "p").azimuths_per_turn is None


def test_a_bad_azimuths_per_turn_names_the_key(tmp_path, problem):
    write_problem(problem, tmp_path / "p")
    path = tmp_path / "p" / "problem.yaml"
    path.write_text(path.read_text().replace("azimuths_per_turn: 400", "azimuths_per_turn: 2"))
    with pytest.raises(ProblemError, match="azimuths_per_turn"):
        read_problem(tmp_path / "p")


def test_a_scans_azimuths_per_turn_comes_from_its_encoder_steps():
    from radcal.io.scan_grid import scan_azimuths_per_turn

    encoder = (np.arange(400) * 14 + 5000) % 5600  # a Navtech turn starting anywhere, wrapping
    assert scan_azimuths_per_turn(encoder, 5600) == 400
    assert scan_azimuths_per_turn(np.array([7]), 5600) is None
