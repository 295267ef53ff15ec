"""Problem format v1: write-then-read round trips and the exact errors of bad files."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "calib"))
from problem_factory import edit_csv_cell, make_problem  # noqa: E402

from radcal.errors import OutputExistsError, ProblemError
from radcal.io.problem import read_problem, write_problem


@pytest.fixture(scope="module")
def problem():
    return make_problem(seed=3, num_observations=12)


def test_round_trip_is_exact(tmp_path, problem):
    write_problem(problem, tmp_path / "p")
    back = read_problem(tmp_path / "p")
    np.testing.assert_array_equal(back.obs_id, problem.obs_id)
    assert back.scene == problem.scene
    np.testing.assert_array_equal(back.stop, problem.stop)
    np.testing.assert_array_equal(back.target, problem.target)
    np.testing.assert_allclose(back.T_lidar_target, problem.T_lidar_target, atol=1e-12)
    np.testing.assert_array_equal(back.radar_range_m, problem.radar_range_m)
    np.testing.assert_array_equal(back.radar_azimuth_rad, problem.radar_azimuth_rad)
    np.testing.assert_allclose(back.T_radar_lidar_initial, problem.T_radar_lidar_initial, atol=1e-12)
    np.testing.assert_allclose(back.T_radar_lidar_true, problem.T_radar_lidar_true, atol=1e-12)
    np.testing.assert_array_equal(back.sample_obs_index, problem.sample_obs_index)
    np.testing.assert_array_equal(back.sample_xyz_radar, problem.sample_xyz_radar)
    np.testing.assert_array_equal(back.sample_energy, problem.sample_energy)
    assert back.circumradius_m == problem.circumradius_m
    assert back.elevation_beamwidth_deg == problem.elevation_beamwidth_deg
    assert back.metadata["seed"] == 3


def test_problem_without_samples_reads_back_without_samples(tmp_path):
    p = make_problem(seed=1, num_observations=5, with_samples=False)
    write_problem(p, tmp_path / "p")
    assert not (tmp_path / "p" / "samples.csv").exists()
    assert not read_problem(tmp_path / "p").has_samples


def test_write_refuses_to_overwrite_without_force(tmp_path, problem):
    write_problem(problem, tmp_path / "p")
    with pytest.raises(OutputExistsError, match="--force"):
        write_problem(problem, tmp_path / "p")
    write_problem(problem, tmp_path / "p", force=True)


@pytest.mark.parametrize(
    ("name", "line", "column", "value", "message"),
    [
        ("observations.csv", 3, "obs_id", "100", "observations.csv: line 3: duplicate obs_id 100 (first on line 2)"),
        ("observations.csv", 4, "lidar_qw", "3.0", "observations.csv: line 4: lidar quaternion"),
        ("observations.csv", 5, "radar_range_m", "nan", "observations.csv: line 5: column radar_range_m is nan (NaN or infinite)"),
        ("observations.csv", 2, "stop", "x", "observations.csv: line 2: column stop is not an integer ('x')"),
        ("samples.csv", 7, "obs_id", "999", "samples.csv: line 7: obs_id 999 is not in observations.csv"),
        ("samples.csv", 9, "energy", "NaN", "samples.csv: line 9: column energy is NaN (NaN or infinite)"),
    ],
)
def test_bad_rows_name_the_file_and_the_line(tmp_path, problem, name, line, column, value, message):
    write_problem(problem, tmp_path / "p")
    edit_csv_cell(tmp_path / "p" / name, line, column, value)
    with pytest.raises(ProblemError) as info:
        read_problem(tmp_path / "p")
    assert message in str(info.value)


def test_unknown_column_is_an_error(tmp_path, problem):
    write_problem(problem, tmp_path / "p")
    path = tmp_path / "p" / "samples.csv"
    lines = path.read_text().splitlines()
    lines = [lines[0] + ",doppler"] + [ln + ",0" for ln in lines[1:]]
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ProblemError, match=r"samples.csv: line 1: unknown column\(s\) doppler"):
        read_problem(tmp_path / "p")


def test_unknown_yaml_key_and_wrong_format(tmp_path, problem):
    write_problem(problem, tmp_path / "p")
    yml = tmp_path / "p" / "problem.yaml"
    text = yml.read_text()
    yml.write_text(text.replace("circumradius_m", "circumradius"))
    with pytest.raises(ProblemError, match=r"problem.yaml: unknown key 'targets.circumradius' \(did you mean 'circumradius_m'\?\)"):
        read_problem(tmp_path / "p")
    yml.write_text(text.replace("radcal-problem/1", "radcal-problem/9"))
    with pytest.raises(ProblemError, match="expected 'radcal-problem/1'"):
        read_problem(tmp_path / "p")


def test_missing_folder(tmp_path):
    with pytest.raises(ProblemError, match="problem folder not found"):
        read_problem(tmp_path / "nope")
