"""A `radcal run` killed (SIGKILL) in the middle of a stage and started again with the same
command resumes and reaches the same result as an uninterrupted run, and leaves nothing
half-written (issue 9: never lose work), nor any of its processes running."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import process_group

TO_STAGE = "radar"  # the problem: what the calibration reads (the later stages are the same machinery)


def _cmd(dataset: Path, run: Path) -> list[str]:
    return [sys.executable, "-m", "radcal.cli", "run", str(dataset), "--out", str(run), "--to", TO_STAGE]


def _env() -> dict[str, str]:
    return {**os.environ, "OMP_NUM_THREADS": "1", "COLUMNS": "200"}  # rich: one line per message


def _artefacts(run: Path) -> dict[str, bytes]:
    """Every artefact of the run (stage.json carries timings, run.yaml paths: compared apart)."""
    return {str(p.relative_to(run)): p.read_bytes() for p in sorted(run.rglob("*"))
            if p.is_file() and p.name not in ("stage.json", "run.yaml")}


@pytest.fixture(scope="module")
def quick_dataset(tmp_path_factory):
    from radcal.sim import simulate_dataset

    return simulate_dataset(tmp_path_factory.mktemp("sim") / "quick", preset="quick", seed=0)


@pytest.fixture(scope="module")
def four_declared(quick_dataset, tmp_path_factory) -> Path:
    """The quick dataset with 4 targets declared where its scenes hold 3."""
    import shutil

    dataset = tmp_path_factory.mktemp("four") / "four"
    shutil.copytree(quick_dataset, dataset)
    yml = dataset / "dataset.yaml"
    yml.write_text(yml.read_text().replace("count: 3", "count: 4"))
    return dataset


@pytest.fixture(scope="module")
def reference_run(four_declared, tmp_path_factory) -> tuple[Path, subprocess.CompletedProcess[str]]:
    """An uninterrupted run of `four_declared` and its output: one run serves as the resume test's
    reference and as the warning test's subject (a run to the radar stage is this file's costliest step)."""
    run = tmp_path_factory.mktemp("reference") / "run"
    return run, subprocess.run(_cmd(four_declared, run), env=_env(), check=True, capture_output=True, text=True)


@pytest.mark.slow
def test_a_run_killed_in_a_stage_resumes_to_the_same_result(four_declared, reference_run, tmp_path):
    reference, _ = reference_run
    run = tmp_path / "killed"
    proc = subprocess.Popen(_cmd(four_declared, run), env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)  # its workers in its process group: found after it died
    try:
        first = run / "stops" / "stage.json"
        deadline = time.monotonic() + 120
        while not first.exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert proc.poll() is None, "the run ended before it could be killed"
        proc.send_signal(signal.SIGKILL)  # in the map stage: the first stage's artefact has just appeared
        proc.wait(timeout=30)
        assert proc.returncode == -signal.SIGKILL
        if process_group.HAS_PROC:  # the map stage's workers and the resource tracker end with it
            assert not process_group.left_after(proc.pid, 5), "processes outlived the killed run"
    finally:
        proc.kill()
        process_group.end(proc.pid)
    assert not (run / "map" / "stage.json").exists() and not (run / "radar" / "stage.json").exists()
    (run / "map").mkdir(exist_ok=True)
    (run / "map" / ".maps.json.k1ll3d.tmp").write_text('{"half": ')  # what a kill inside a write leaves

    again = subprocess.run(_cmd(four_declared, run), env=_env(), capture_output=True, text=True)
    assert again.returncode == 0, again.stderr
    assert "ran map, targets, radar" in again.stdout  # stops loaded, the killed stage and the rest run
    assert _artefacts(run) == _artefacts(reference)
    assert not [p for p in run.rglob("*") if p.name.endswith(".tmp")], "temporary files left behind"
    for path in run.rglob("*.json"):
        json.loads(path.read_text())  # every artefact whole


@pytest.mark.slow
def test_fewer_targets_found_than_declared_is_a_warning_naming_the_scene(reference_run):
    err = reference_run[1].stderr
    found = re.findall(r"warning: (scene_0[01]): found (\d) of 4 targets \(\d+ candidates passed the shape gates\)", err)
    assert [s for s, _ in found] == ["scene_00", "scene_01"] and all(int(n) <= 3 for _, n in found)


# --- Ctrl-C and SIGTERM (issue 19): exit 130 and one line that says what is kept ------------------


def _hashes(folder: Path) -> dict[str, str]:
    import hashlib

    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def _interrupt_when(proc: subprocess.Popen, ready, sig: int, timeout_s: float = 120) -> tuple[str, str]:
    """Send `sig` once ready() holds (polled), then collect the output; fails rather than hangs."""
    deadline = time.monotonic() + timeout_s
    while not ready() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    assert proc.poll() is None, "the command ended before it could be interrupted"
    assert ready(), "the command never got to the point to interrupt"
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=60)
    return out, err


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_an_interrupted_run_exits_130_saying_the_finished_stages_are_saved(quick_dataset, tmp_path, sig):
    from radcal.io.outputs import read_manifest

    run = tmp_path / "run"
    before = _hashes(quick_dataset)
    proc = subprocess.Popen(_cmd(quick_dataset, run), env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _, err = _interrupt_when(proc, (run / "stops" / "stage.json").exists, sig)
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1] == "radcal: interrupted; finished stages are saved"
    assert "Traceback" not in err
    assert (run / "stops" / "stage.json").is_file() and not (run / "radar" / "stage.json").exists()
    assert "stops/stage.json" in read_manifest(run)["files"]  # the next --force knows the stage is radcal's
    assert _hashes(quick_dataset) == before


def _stderr_shows(proc: subprocess.Popen, text: str):
    """A ready() that reads the child's stderr (where progress goes) without blocking until `text` has appeared."""
    os.set_blocking(proc.stderr.fileno(), False)
    seen = []

    def ready() -> bool:
        chunk = proc.stderr.read()  # bytes, or None while nothing is there
        if chunk:
            seen.append(chunk)
        return text.encode() in b"".join(seen)

    return ready


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_an_interrupted_calibrate_exits_130_having_written_nothing(tmp_path, sig):
    from radcal.io.problem import write_problem
    from radcal.sim import simulate_problem

    problem = tmp_path / "p"
    write_problem(simulate_problem(None, "quick", 0), problem)
    before = _hashes(problem)
    out = tmp_path / "cal"
    # TTY_COMPATIBLE: rich draws its progress bar (stderr) into the pipe, the line to wait for
    env = {**_env(), "TTY_COMPATIBLE": "1"}
    cmd = [sys.executable, "-m", "radcal.cli", "calibrate", str(problem), "--out", str(out), "--loss", "rep",
           "--monte-carlo", "5000"]  # minutes of work: the signal lands in it
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    _, err_bytes = _interrupt_when(proc, _stderr_shows(proc, "rep: "), sig)
    err = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", err_bytes.decode())  # the progress bar's erasure
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert [line for line in err.splitlines() if line.strip()][-1] == "radcal: interrupted; nothing written"
    assert not out.exists()
    assert _hashes(problem) == before


@pytest.mark.slow
def test_run_force_recomputes_and_keeps_the_users_notes(quick_dataset, tmp_path):
    from radcal.io.outputs import read_manifest

    run = tmp_path / "run"
    cmd = [sys.executable, "-m", "radcal.cli", "run", str(quick_dataset), "--out", str(run), "--to", "stops"]
    subprocess.run(cmd, env=_env(), check=True, capture_output=True)
    (run / "notes.txt").write_text("my notes\n")
    (run / "stops" / "mine.csv").write_text("1,2\n")
    before = _hashes(quick_dataset)
    again = subprocess.run([*cmd, "--force"], env=_env(), capture_output=True, text=True)
    assert again.returncode == 0, again.stderr
    assert "ran stops" in again.stdout  # --force recomputes, it does not load the cache
    assert (run / "notes.txt").read_text() == "my notes\n" and (run / "stops" / "mine.csv").read_text() == "1,2\n"
    assert "notes.txt" not in read_manifest(run)["files"] and "stops/stops.json" in read_manifest(run)["files"]
    assert _hashes(quick_dataset) == before
