"""Output folders through the CLI (issue 19): --force removes only what radcal wrote (its manifest),
no command writes into, over or above its input, an unwritable output is one line before any
work, and `radcal report` finds the problem a result records. Each case asserts the exit code,
the one line, and that no input file changed (sha256 before and after).

Unwritable outputs: the tests run as root, whom chmod does not stop, so the CLI cases use an
output whose parent is a regular FILE; the permission check itself is tested at library level
with os.access monkeypatched to deny."""

from __future__ import annotations

import hashlib
import json
import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "calib"))
from problem_factory import make_problem  # noqa: E402

from radcal.cli import main
from radcal.io.outputs import MANIFEST, OutputError, prepare_output_dir, read_manifest
from radcal.io.problem import write_problem


def _hashes(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.startswith("radcal: error: ") and err.count("\n") == 1, err
    assert "Traceback" not in err
    return err.strip()


@pytest.fixture
def problem_dir(tmp_path) -> Path:
    write_problem(make_problem(3, num_observations=12, with_samples=False), tmp_path / "p")
    return tmp_path / "p"


@pytest.fixture
def fake_dataset(tmp_path) -> Path:
    """A folder standing for a dataset: the refusals come before anything reads it."""
    ds = tmp_path / "ds"
    (ds / "scene_00" / "radar").mkdir(parents=True)
    (ds / "dataset.yaml").write_text("format: radcal-dataset/1\n")
    (ds / "scene_00" / "radar" / "1000.png").write_bytes(b"\x89PNG not really")
    return ds


def _calibrate(problem_dir: Path, out: Path, *extra: str) -> int:
    return main(["calibrate", str(problem_dir), "--out", str(out), "--loss", "rep", *extra])


# --- never into, over or above an input ---------------------------------------------------------


@pytest.mark.parametrize("where, relation", [("same", "is"), ("inside", "is inside"), ("above", "contains")])
def test_run_refuses_an_out_on_in_or_above_its_dataset(fake_dataset, capsys, where, relation):
    out = {"same": fake_dataset, "inside": fake_dataset / "run", "above": fake_dataset.parent}[where]
    before = _hashes(fake_dataset.parent)
    assert main(["run", str(fake_dataset), "--out", str(out), "--force"]) == 2
    line = _one_error_line(capsys)
    assert f"the output {relation} the dataset {fake_dataset}: radcal never writes into, over or above its input" in line
    assert _hashes(fake_dataset.parent) == before
    assert not (fake_dataset / "run").exists()


@pytest.mark.parametrize("where, relation", [("same", "is"), ("inside", "is inside"), ("above", "contains")])
def test_calibrate_refuses_an_out_on_in_or_above_its_problem(problem_dir, capsys, where, relation):
    out = {"same": problem_dir, "inside": problem_dir / "cal", "above": problem_dir.parent}[where]
    before = _hashes(problem_dir.parent)
    assert _calibrate(problem_dir, out, "--force") == 2
    line = _one_error_line(capsys)
    assert f"the output {relation} the problem folder {problem_dir}" in line
    assert _hashes(problem_dir.parent) == before


def test_import_bag_and_inspect_refuse_to_write_over_their_input(tmp_path, capsys):
    bag = tmp_path / "rec.bag"
    bag.write_bytes(b"#ROSBAG V2.0\n")
    before = _hashes(tmp_path)
    assert main(["import-bag", str(bag), "--out", str(bag), "--force"]) == 2
    assert f"the output is the bag {bag}" in _one_error_line(capsys)
    assert main(["inspect", str(bag), "--plot", str(bag), "--force"]) == 2
    assert f"the output is the input {bag}" in _one_error_line(capsys)
    assert _hashes(tmp_path) == before


def test_report_refuses_an_out_whose_tables_would_replace_result_json(problem_dir, tmp_path, capsys):
    out = tmp_path / "cal"
    assert _calibrate(problem_dir, out) == 0
    capsys.readouterr()
    before = _hashes(tmp_path)
    assert main(["report", str(out), "--out", str(out / "result.html"), "--force"]) == 2
    assert "the output is the result " in _one_error_line(capsys)
    assert _hashes(tmp_path) == before


# --- --force removes only radcal's files ----------------------------------------------------------


def test_force_keeps_the_users_files_and_removes_radcals_stale_ones(problem_dir, tmp_path, capsys):
    out = tmp_path / "cal"
    assert main(["calibrate", str(problem_dir), "--out", str(out), "--all-losses"]) == 0  # rep/, rep_ray/, summary.json
    (out / "notes.txt").write_text("my notes\n")
    (out / "rep" / "mine.txt").write_text("also mine\n")
    (out / "plots").mkdir()
    (out / "plots" / "a.png").write_bytes(b"user figure")
    users = {k: v for k, v in _hashes(out).items() if k in ("notes.txt", "rep/mine.txt", "plots/a.png")}
    inputs = _hashes(problem_dir)
    capsys.readouterr()
    assert _calibrate(problem_dir, out, "--force") == 0
    left = _hashes(out)
    assert {k: left[k] for k in users} == users
    assert "result.json" in left and "summary.json" not in left
    assert not (out / "rep_ray").exists()  # radcal made it and it is empty now
    assert sorted(p.name for p in (out / "rep").iterdir()) == ["mine.txt"]  # the user's file keeps the folder
    assert _hashes(problem_dir) == inputs
    manifest = read_manifest(out)
    assert manifest is not None and "result.json" in manifest["files"] and "notes.txt" not in manifest["files"]


def test_a_folder_without_manifest_is_refused_and_with_force_only_radcals_names_are_written(problem_dir, tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me\n")
    (out / "result.json").write_text('{"not": "radcal"}\n')  # an artefact's name: --force writes over it
    inputs = _hashes(problem_dir)
    assert _calibrate(problem_dir, out) == 2
    assert "already holds results; pass --force to overwrite it" in _one_error_line(capsys)
    assert (out / "notes.txt").read_text() == "keep me\n"
    assert _calibrate(problem_dir, out, "--force") == 0
    err = capsys.readouterr().err
    notes = [line for line in err.splitlines() if line.startswith("radcal: note:")]
    assert notes == [f"radcal: note: {out}: no radcal manifest in this calibration output folder, so --force "
                     "overwrites only radcal's own file names and leaves the 2 entries there in place"]
    assert (out / "notes.txt").read_text() == "keep me\n"
    assert json.loads((out / "result.json").read_text())["loss"] == "rep"
    assert _hashes(problem_dir) == inputs


def test_simulate_force_keeps_a_user_file(tmp_path, capsys):
    out = tmp_path / "sim"
    args = ["simulate", str(out), "--problem", "--preset", "quick", "--seed", "0"]
    assert main(args) == 0
    (out / "notes.txt").write_text("mine")
    assert main([*args, "--force"]) == 0
    assert (out / "notes.txt").read_text() == "mine"
    assert {"problem.yaml", "observations.csv"} <= set(read_manifest(out)["files"])


# --- unwritable outputs: one line, exit 2, before any work -----------------------------------------


@pytest.fixture
def file_parent(tmp_path) -> Path:
    f = tmp_path / "a_file"
    f.write_text("not a folder\n")
    return f


def _unwritable(argv: list[str], file_parent: Path, inputs: Path, capsys) -> str:
    before = _hashes(inputs)
    assert main(argv) == 2
    line = _one_error_line(capsys)
    assert f"{file_parent} is a file, not a folder" in line
    assert _hashes(inputs) == before
    return line


def test_calibrate_into_an_unwritable_folder_is_refused_before_computing(problem_dir, file_parent, monkeypatch, capsys):
    import radcal.calib

    def never(*args, **kwargs):
        raise AssertionError("calibrated although the output cannot be written")

    monkeypatch.setattr(radcal.calib, "calibrate_with_uncertainty", never)
    line = _unwritable(["calibrate", str(problem_dir), "--out", str(file_parent / "cal"), "--loss", "rep"],
                       file_parent, problem_dir, capsys)
    assert line.startswith(f"radcal: error: {file_parent / 'cal'}: cannot create the calibration output folder")


@pytest.mark.parametrize("command", ["simulate", "run", "demo", "import-bag", "import-dataset", "inspect"])
def test_every_command_refuses_an_output_it_cannot_create(command, tmp_path, fake_dataset, file_parent, capsys):
    out = file_parent / "out"
    argv = {
        "simulate": ["simulate", str(out), "--preset", "quick"],
        "run": ["run", str(fake_dataset), "--out", str(out)],
        "demo": ["demo", "--out", str(out)],
        "import-bag": ["import-bag", str(tmp_path / "rec.bag"), "--out", str(out)],
        "import-dataset": ["import-dataset", "boreas", str(tmp_path / "seq"), "--out", str(out)],
        "inspect": ["inspect", str(fake_dataset), "--plot", str(out / "plot.png")],
    }[command]
    _unwritable(argv, file_parent, tmp_path, capsys)


def test_report_into_an_unwritable_folder_is_refused(problem_dir, tmp_path, file_parent, capsys):
    assert _calibrate(problem_dir, tmp_path / "cal") == 0
    capsys.readouterr()
    _unwritable(["report", str(tmp_path / "cal"), "--out", str(file_parent / "r" / "report.html")], file_parent,
                tmp_path / "cal", capsys)


def test_a_folder_without_write_permission_is_one_line(tmp_path, monkeypatch):
    import os

    from radcal.io import outputs

    real_access = os.access
    monkeypatch.setattr(outputs.os, "access", lambda p, mode: False if Path(p) == tmp_path else real_access(p, mode))
    with pytest.raises(OutputError, match=r"cannot write the output folder: permission denied \(.* is not writable\)"):
        prepare_output_dir(tmp_path / "out", force=False)
    assert not (tmp_path / "out").exists()


# --- report on the README's calibrate example -------------------------------------------------------


@pytest.mark.slow
def test_report_on_the_readme_example_draws_every_figure_the_run_supports(tmp_path, capsys, monkeypatch):
    """README: simulate runs/p --problem --preset quick --seed 0; calibrate runs/p --out runs/cal --loss rep;
    report runs/cal. Every figure that needs the problem is drawn; the rest say why not."""
    monkeypatch.chdir(tmp_path)
    assert main(["simulate", "runs/p", "--problem", "--preset", "quick", "--seed", "0"]) == 0
    inputs = _hashes(Path("runs/p"))
    assert main(["calibrate", "runs/p", "--out", "runs/cal", "--loss", "rep"]) == 0
    assert json.loads(Path("runs/cal/result.json").read_text())["problem_folder"]["path"] == "../p"
    assert main(["report", "runs/cal"]) == 0
    figures = json.loads(Path("runs/cal/report.json").read_text())["figures"]
    assert figures == {
        "fig-6": "drawn", "fig-7": "drawn", "loss-curves": "drawn", "overlay": "drawn",
        "fig-8": "no Monte Carlo runs in this run (radcal calibrate --monte-carlo K)",
        "fig-9": "no MLP configuration (mlp, mlp+ray) in this run",
        "fig-10": "no MLP configuration (mlp, mlp+ray) in this run",
        "elevation-pattern": "not available for this run (no energy configuration in it)",
    }
    assert _hashes(Path("runs/p")) == inputs
    assert {"report.html", "report.csv", "report.json", "result.json"} <= set(read_manifest(Path("runs/cal"))["files"])

    # the problem moved: the report says so, and --problem points at it
    Path("runs/p").rename("runs/p_moved")
    capsys.readouterr()
    assert main(["report", "runs/cal", "--force"]) == 0
    notes = json.loads(Path("runs/cal/report.json").read_text())["notes"]
    assert any("pass --problem DIR" in n for n in notes), notes
    assert main(["report", "runs/cal", "--force", "--problem", "runs/p_moved"]) == 0
    assert json.loads(Path("runs/cal/report.json").read_text())["figures"]["fig-6"] == "drawn"
    assert main(["report", "runs/cal", "--force", "--problem", "runs/nowhere"]) == 2
    assert "--problem: no problem.yaml in this folder" in _one_error_line(capsys)


def test_the_manifest_is_hidden_from_the_report_and_never_lists_itself(problem_dir, tmp_path):
    out = tmp_path / "cal"
    assert _calibrate(problem_dir, out) == 0
    assert (out / MANIFEST).is_file() and MANIFEST not in read_manifest(out)["files"]


# --- interrupts, in-process (the subprocess cases are in tests/e2e/test_kill_resume.py) --------------


@pytest.mark.parametrize("how", ["KeyboardInterrupt", "SIGTERM"])
def test_an_interrupted_calibrate_is_exit_130_and_one_line(problem_dir, tmp_path, monkeypatch, capsys, how):
    import os
    import signal

    import radcal.calib

    def interrupted(*args, **kwargs):
        if how == "SIGTERM":
            os.kill(os.getpid(), signal.SIGTERM)  # cli.main's handler turns it into a KeyboardInterrupt
            time.sleep(5)
        raise KeyboardInterrupt

    monkeypatch.setattr(radcal.calib, "calibrate_with_uncertainty", interrupted)
    before = _hashes(problem_dir)
    assert _calibrate(problem_dir, tmp_path / "cal") == 130
    assert capsys.readouterr().err == "radcal: interrupted; nothing written\n"
    assert not (tmp_path / "cal").exists()
    assert _hashes(problem_dir) == before
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # the handler is the CLI's only while it runs
