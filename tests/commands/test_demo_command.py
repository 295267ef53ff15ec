"""radcal demo's orchestration, with the simulator and optimiser stood in by small fabricated ones.

The real end-to-end demo (simulate, calibrate, Monte Carlo, report) is what `make demo` runs and
what BENCHMARKS.md times; here we check what demo itself owns: the run folder it writes, the
report built from it, the no-overwrite rule and the summary it prints.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import types
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "evaluate"))

from run_factory import OFFSETS, fabricate_result, make_problem  # noqa: E402

import radcal.calib  # noqa: E402
import radcal.demo  # noqa: E402
import radcal.sim  # noqa: E402
from radcal.cli import main  # noqa: E402


@pytest.fixture
def stand_ins(monkeypatch):
    problem = make_problem(seed=1, num_observations=24)
    calls = {}

    def simulate_problem(out, preset, seed, **kw):
        calls["simulate"] = (preset, seed)
        return problem

    def calibrate_all(prob, config, progress=None):
        calls["calibrate"] = config.iterations
        return {n: fabricate_result(prob, n, seed=i, mc_runs=0) for i, n in enumerate(OFFSETS)}

    def calibrate(prob, config):
        calls.setdefault("calibrate_one", []).append(config.loss)
        return dataclasses.replace(fabricate_result(prob, "mlp+ray", seed=9, mc_runs=0), loss=config.loss)

    def monte_carlo(prob, config, mc):
        calls.setdefault("monte_carlo", []).append(config.loss)
        like = "mlp+ray" if config.loss == "energy" else config.loss
        fab = fabricate_result(prob, like, mc_runs=mc.runs)
        return types.SimpleNamespace(parameters=fab.monte_carlo, uncertainty=fab.uncertainty)

    monkeypatch.setattr(radcal.sim, "simulate_problem", simulate_problem)
    monkeypatch.setattr(radcal.calib, "calibrate_all", calibrate_all)
    monkeypatch.setattr(radcal.calib, "calibrate", calibrate)
    monkeypatch.setattr(radcal.calib.optimize, "calibrate", calibrate)  # the jackknife's refits
    monkeypatch.setitem(radcal.calib.solvers.REFITS, "energy", lambda prob, config: calibrate(prob, config).T_radar_lidar)
    monkeypatch.setattr(radcal.calib, "monte_carlo", monte_carlo)
    monkeypatch.setattr(radcal.demo, "DEMO_AUTO_PATH", "problem")
    return calls


@pytest.mark.slow
def test_demo_writes_run_and_report_and_prints_the_headline(stand_ins, tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--mc-runs", "5"]) == 0
    text = capsys.readouterr().out
    assert "radcal demo (problem path)" in text and "without the front end" in text
    assert "error vs ground truth:" in text and f"report: {(out / 'report.html').resolve()}" in text
    assert stand_ins["simulate"] == ("paper", 0)
    # energy once, then its jackknife over the targets (the verdict's uncertainty, issue 18): refits of energy only
    assert stand_ins["calibrate_one"][0] == "energy" and set(stand_ins["calibrate_one"]) == {"energy"}
    # every configuration gets the Monte Carlo
    assert sorted(stand_ins["monte_carlo"]) == ["energy", "mlp", "mlp+ray", "rep", "rep+ray"]
    for name in [*OFFSETS, "energy"]:
        doc = json.loads((out / "calibrate" / name.replace("+", "_") / "result.json").read_text())
        runs = (doc.get("monte_carlo") or {}).get("runs") or []
        assert len(runs) == 5, name
    tables = json.loads((out / "report.json").read_text())
    assert sorted(r["config"] for r in tables["values"]) == sorted(["initial", *OFFSETS, "energy", "ground truth"])
    assert tables["primary"] == "energy"
    assert (out / "problem" / "problem.yaml").exists()
    # a second demo into the same folder needs --force
    assert main(["demo", "--out", str(out)]) == 2
    assert "pass --force" in capsys.readouterr().err
    assert main(["demo", "--out", str(out), "--force", "--mc-runs", "0"]) == 0


def test_demo_rejects_an_unknown_path(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path / "d"), "--path", "fast"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Invalid value for '--path': 'fast' is not one of 'auto', 'full', 'problem'" in err
    assert not (tmp_path / "d").exists()
