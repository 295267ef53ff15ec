"""calib.energy.elevation_pattern_file through the CLI: a bad file is one line and exit code 2."""

from __future__ import annotations

import sys
from pathlib import Path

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
