"""`radcal calibrate` end to end on small simulated problems."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "calib"))
from problem_factory import make_problem  # noqa: E402

from radcal.cli import main
from radcal.io.problem import write_problem

FAST = "calib:\n  iterations: 40\n  rep_warmup_iterations: 20\n  network_warmup_iterations: 10\n  max_samples_per_observation: 8\n"


@pytest.fixture
def fast_config(tmp_path) -> Path:
    path = tmp_path / "fast.yaml"
    path.write_text(FAST)
    return path


def test_calibrate_writes_result_and_exports_and_refuses_to_overwrite(tmp_path, fast_config, capsys):
    write_problem(make_problem(2, num_observations=20), tmp_path / "p")
    out = tmp_path / "out"
    argv = ["calibrate", str(tmp_path / "p"), "--out", str(out), "--loss", "rep+ray", "--config", str(fast_config),
            "--monte-carlo", "3"]
    assert main(argv) == 0
    doc = json.loads((out / "result.json").read_text())
    assert doc["loss"] == "rep+ray"
    assert set(doc["parameters"]) == {"roll", "pitch", "yaw", "x", "y", "z"}
    assert doc["uncertainty"]["source"] == "monte_carlo"
    assert set(doc["uncertainties"]) == {"curvature", "monte_carlo"}
    assert len(doc["monte_carlo"]["runs"]) == 3
    assert (out / "calibration.yaml").exists()
    assert "truth" in capsys.readouterr().out
    assert main(argv) == 2
    assert "--force" in capsys.readouterr().err
    assert main(argv + ["--force"]) == 0


def test_without_samples_all_losses_runs_rep_and_rep_ray_and_mlp_is_refused(tmp_path, fast_config, capsys):
    write_problem(make_problem(2, num_observations=15, with_samples=False), tmp_path / "p")
    out = tmp_path / "out"
    assert main(["calibrate", str(tmp_path / "p"), "--out", str(out), "--all-losses", "--config", str(fast_config)]) == 0
    assert sorted(p.name for p in out.iterdir() if p.is_dir()) == ["rep", "rep_ray"]
    assert "mlp, mlp+ray skipped" in capsys.readouterr().err
    code = main(["calibrate", str(tmp_path / "p"), "--out", str(tmp_path / "o2"), "--loss", "mlp"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.strip().splitlines() == [
        "radcal: error: loss 'mlp' needs the radar samples around each target (samples.csv), and this problem "
        "has none; use --loss rep or --loss rep+ray"
    ]
    assert not (tmp_path / "o2").exists()


def test_unknown_loss_is_one_line(tmp_path, capsys):
    write_problem(make_problem(2, num_observations=6, with_samples=False), tmp_path / "p")
    assert main(["calibrate", str(tmp_path / "p"), "--out", str(tmp_path / "o"), "--loss", "nerf"]) == 2
    assert "unknown loss configuration 'nerf'" in capsys.readouterr().err
