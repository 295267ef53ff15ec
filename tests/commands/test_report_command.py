from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "evaluate"))

from run_factory import fabricate_result, make_problem  # noqa: E402

from radcal.cli import main  # noqa: E402
from radcal.io.problem import write_problem  # noqa: E402
from radcal.io.result import write_result  # noqa: E402


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    problem = make_problem(seed=5, num_observations=24)
    root = tmp_path_factory.mktemp("run")
    write_problem(problem, root / "problem")
    for i, name in enumerate(("rep", "mlp")):
        res = fabricate_result(problem, name, seed=i)
        write_result(res, root / name, exports=False)
    return root


def test_report_writes_html_csv_json_and_refuses_to_overwrite(run_dir, capsys):
    assert main(["report", str(run_dir)]) == 0
    assert "report: " in capsys.readouterr().out
    for name in ("report.html", "report.csv", "report.json"):
        assert (run_dir / name).stat().st_size > 0
    assert json.loads((run_dir / "report.json").read_text())["primary"] == "mlp"
    assert main(["report", str(run_dir)]) == 2
    assert "report already exists; pass --force to overwrite it" in capsys.readouterr().err
    assert main(["report", str(run_dir), "--force", "--config", "rep"]) == 0
    assert json.loads((run_dir / "report.json").read_text())["primary"] == "rep"


def test_report_to_another_file_and_bad_config(run_dir, tmp_path, capsys):
    out = tmp_path / "x" / "mine.html"
    assert main(["report", str(run_dir), "--out", str(out)]) == 0
    assert out.exists() and (out.parent / "mine.csv").exists() and (out.parent / "mine.json").exists()
    assert main(["report", str(run_dir), "--out", str(tmp_path / "y.html"), "--config", "nope"]) == 2
    assert "--config nope: no such configuration in this run (have: " in capsys.readouterr().err


def test_report_of_an_empty_folder_is_one_line_exit_2(tmp_path, capsys):
    assert main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "no result.json in this run folder" in err and "Traceback" not in err
