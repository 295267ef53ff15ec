from __future__ import annotations

from radcal.cli import main
from radcal.io.dataset import open_dataset
from radcal.io.problem import read_problem


def test_simulate_writes_a_dataset_and_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "ds"
    args = ["simulate", str(out), "--preset", "quick", "--seed", "2", "--set", "scene.scenes=1", "--set", "scene.stops=1"]
    assert main(args) == 0
    assert "wrote dataset" in capsys.readouterr().out
    assert list(open_dataset(out).scenes) == ["scene_00"]
    assert main(args) == 2
    assert "already holds results; pass --force" in capsys.readouterr().err
    assert main([*args, "--force"]) == 0


def test_simulate_problem_and_bad_override(tmp_path, capsys):
    out = tmp_path / "pb"
    assert main(["simulate", str(out), "--preset", "quick", "--problem", "--set", "scene.stops=2"]) == 0
    assert "observations" in capsys.readouterr().out
    assert read_problem(out).T_radar_lidar_true is not None
    assert main(["simulate", str(tmp_path / "x"), "--preset", "quick", "--set", "radar.beam=2"]) == 2
    assert "unknown key 'radar.beam'" in capsys.readouterr().err
    assert main(["simulate", str(tmp_path / "x"), "--set", "nonsense"]) == 2


def test_simulate_without_a_preset_is_the_quick_one(tmp_path, capsys, monkeypatch):
    import radcal.sim

    asked = []
    monkeypatch.setattr(radcal.sim, "simulate_problem", lambda out, preset, seed, **kw: asked.append(preset) or
                        type("R", (), {"num_observations": 0, "sample_energy": None})())
    assert main(["simulate", str(tmp_path / "p"), "--problem"]) == 0
    assert asked == ["quick"] and "(quick, seed 0," in capsys.readouterr().out
    assert main(["simulate", str(tmp_path / "q"), "--problem", "--preset", "PAPER"]) == 0
    assert asked == ["quick", "paper"]
