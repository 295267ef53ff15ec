"""calib.energy.elevation_pattern_file through the CLI: a bad file is one line and exit code 2."""

from __future__ import annotations

import hashlib
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "calib"))
from problem_factory import make_problem  # noqa: E402

from radcal.cli import main
from radcal.io.problem import write_problem


def test_a_bad_elevation_pattern_file_exits_2_with_one_line_naming_it(tmp_path, capsys):
    write_problem(make_problem(3, num_observations=12, with_samples=False), tmp_path / "p")
    beam = tmp_path / "beam.csv"
    beam.write_text("elevation_deg,two_way_gain_db\n-2,-10\n-1,-3\n-1,0\n1,-3\n2,-10\n")
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(f"calib:\n  energy:\n    elevation_pattern_file: {beam}\n")
    code = main(["calibrate", str(tmp_path / "p"), "--out", str(tmp_path / "out"), "--config", str(cfg)])
    err = capsys.readouterr().err
    assert code == 2
    assert err == f"radcal: error: {beam}: line 4: elevation_deg must increase (-1 after -1)\n"
    assert not (tmp_path / "out" / "result.json").exists()


def test_a_learnt_pattern_exported_is_the_results_and_calibrates_the_next_problem(tmp_path, capsys):
    from energy_factory import make_energy_problem

    from radcal.calib import calibrate
    from radcal.config import CalibConfig
    from radcal.io.elevation_pattern import read_elevation_pattern
    from radcal.io.result import write_result

    problem = make_energy_problem(2, "asymmetric", scenes=3)
    config = CalibConfig(loss="energy")
    first = calibrate(problem, config)
    write_result(first, tmp_path / "cal", exports=False)
    learnt = first.extras["elevation_pattern"]
    beam = tmp_path / "beam.csv"
    assert main(["export-pattern", str(tmp_path / "cal"), "-o", str(beam)]) == 0
    pattern = read_elevation_pattern(beam)
    np.testing.assert_allclose(pattern.elevation_deg, learnt["elevation_deg"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(pattern.gain_db, np.asarray(learnt["gain_db"]) - max(learnt["gain_db"]), atol=1e-12)
    capsys.readouterr()
    assert main(["export-pattern", str(tmp_path / "cal"), "-o", str(beam)]) == 2  # no overwrite without --force
    assert capsys.readouterr().err == f"radcal: error: {beam}: elevation pattern file already exists; pass --force to overwrite it\n"
    result_json = tmp_path / "cal" / "result.json"
    before = hashlib.sha256(result_json.read_bytes()).hexdigest()
    assert main(["export-pattern", str(tmp_path / "cal"), "-o", str(result_json), "--force"]) == 2  # its own input
    assert capsys.readouterr().err == (f"radcal: error: {result_json}: the output is the result {result_json}: radcal "
                                       "never writes into, over or above its input; choose another output\n")
    assert hashlib.sha256(result_json.read_bytes()).hexdigest() == before
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(f"calib:\n  energy:\n    elevation_pattern_file: {beam}\n")
    problem_dir = tmp_path / "p"
    write_problem(problem, problem_dir)
    assert main(["calibrate", str(problem_dir), "--out", str(tmp_path / "cal2"), "--config", str(cfg)]) == 0
    assert f"energy: elevation pattern given: {beam}, held fixed\n" in capsys.readouterr().out
    assert main(["export-pattern", str(tmp_path / "cal"), str(tmp_path / "cal2"), "-o", str(tmp_path / "b2.csv")]) == 2
    assert capsys.readouterr().err == (f"radcal: error: {tmp_path / 'cal2'}: this result's elevation pattern was not learnt "
                                       f"(given: {beam}, held fixed)\n")


def test_a_pattern_learnt_on_two_datasets_of_one_radar_and_reused_recovers_z_on_a_third(tmp_path):
    """The intended workflow: calibrate two datasets, `radcal export-pattern` both, calibrate a
    third with the file. Measured (asymmetric beam, 5 scenes, learnt on seeds 3 and 4): z 0.31 cm
    off on seed 2 with the reused pattern against 2.68 cm learnt (seeds 5, 6: 0.54 / 0.29 and
    0.33 / 1.66); the learnt patterns are 1.1-1.3 dB RMS off the truth in its top 10 dB."""
    from energy_factory import make_energy_problem

    from radcal.calib import calibrate
    from radcal.config import CalibConfig
    from radcal.io.elevation_pattern import learnt_pattern, mean_pattern, read_elevation_pattern
    from radcal.io.result import write_result

    learnt_on = []
    for seed in (3, 4):
        result = calibrate(make_energy_problem(seed, "asymmetric"), CalibConfig(loss="energy"))
        write_result(result, tmp_path / f"cal{seed}", exports=False)
        learnt_on.append(learnt_pattern(result.extras["elevation_pattern"]))
    beam = tmp_path / "beam.csv"
    assert main(["export-pattern", str(tmp_path / "cal3"), str(tmp_path / "cal4"), "-o", str(beam)]) == 0
    exported, mean = read_elevation_pattern(beam), mean_pattern(learnt_on)
    np.testing.assert_allclose(exported.gain_db, mean.gain_db, atol=1e-12)  # the mean of the two, in dB
    problem = make_energy_problem(2, "asymmetric")
    config = CalibConfig(loss="energy")
    learnt = calibrate(problem, config)
    config.energy = config.energy.model_copy(update={"elevation_pattern_file": beam})
    reused = calibrate(problem, config)
    assert reused.extras["energy"]["elevation_pattern"] == f"given: {beam}, held fixed"
    assert not reused.extras["energy"]["pattern_check"]["refused"]
    z_true = problem.T_radar_lidar_true[2, 3]
    z_learnt, z_reused = abs(learnt.parameters[5] - z_true), abs(reused.parameters[5] - z_true)
    assert z_reused < 0.005, z_reused  # issue 17's z aim; measured 0.0031
    assert z_reused < 0.5 * z_learnt, (z_reused, z_learnt)  # measured 0.11 times
