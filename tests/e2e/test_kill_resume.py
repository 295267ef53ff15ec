"""A `radcal run` killed (SIGKILL) in the middle of a stage and started again with the same
command resumes and reaches the same result as an uninterrupted run, and leaves nothing
half-written (issue 9: never lose work)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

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


@pytest.mark.slow
def test_a_run_killed_in_a_stage_resumes_to_the_same_result(quick_dataset, tmp_path):
    reference = tmp_path / "reference"
    subprocess.run(_cmd(quick_dataset, reference), env=_env(), check=True, capture_output=True)

    run = tmp_path / "killed"
    proc = subprocess.Popen(_cmd(quick_dataset, run), env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    first = run / "stops" / "stage.json"
    deadline = time.monotonic() + 120
    while not first.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    assert proc.poll() is None, "the run ended before it could be killed"
    proc.send_signal(signal.SIGKILL)  # in the map stage: the first stage's artefact has just appeared
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    assert not (run / "map" / "stage.json").exists() and not (run / "radar" / "stage.json").exists()
    (run / "map").mkdir(exist_ok=True)
    (run / "map" / ".maps.json.k1ll3d.tmp").write_text('{"half": ')  # what a kill inside a write leaves

    again = subprocess.run(_cmd(quick_dataset, run), env=_env(), capture_output=True, text=True)
    assert again.returncode == 0, again.stderr
    assert "ran map, targets, radar" in again.stdout  # stops loaded, the killed stage and the rest run
    assert _artefacts(run) == _artefacts(reference)
    assert not [p for p in run.rglob("*") if p.name.endswith(".tmp")], "temporary files left behind"
    for path in run.rglob("*.json"):
        json.loads(path.read_text())  # every artefact whole


@pytest.mark.slow
def test_fewer_targets_found_than_declared_is_a_warning_naming_the_scene(quick_dataset, tmp_path):
    import re
    import shutil

    dataset = tmp_path / "four"
    shutil.copytree(quick_dataset, dataset)
    yml = dataset / "dataset.yaml"
    yml.write_text(yml.read_text().replace("count: 3", "count: 4"))  # the scenes hold 3
    out = subprocess.run([sys.executable, "-m", "radcal.cli", "run", str(dataset), "--out", str(tmp_path / "run"),
                          "--to", "targets"], env=_env(), capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    found = re.findall(r"warning: (scene_0[01]): found (\d) of 4 targets \(\d+ candidates passed the shape gates\)", out.stderr)
    assert [s for s, _ in found] == ["scene_00", "scene_01"] and all(int(n) <= 3 for _, n in found)
