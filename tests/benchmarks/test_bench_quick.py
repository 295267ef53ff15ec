"""The benchmark harness and its scripts run (`run_all.py --quick`), and it rewrites only its own
sections of BENCHMARKS.md. The figures of a quick run mean nothing; what is checked is that every
script still runs against the current library and that the tables and sections come out."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
RUN_ALL = ROOT / "benchmarks" / "run_all.py"
FOREIGN = "## Simulator (someone else's section)\n\nhand-written figures that must survive\n"


def _load_run_all():
    spec = importlib.util.spec_from_file_location("run_all", RUN_ALL)
    module = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    sys.modules["run_all"] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def test_write_sections_replaces_only_its_own(tmp_path):
    run_all = _load_run_all()
    path = tmp_path / "BENCHMARKS.md"
    path.write_text("# Benchmarks\n\n" + FOREIGN)
    first = "<!-- run_all:x begin -->\nold figures\n<!-- run_all:x end -->"
    run_all.write_sections(path, {"x": first})
    run_all.write_sections(path, {"y": "<!-- run_all:y begin -->\ny figures\n<!-- run_all:y end -->"})
    run_all.write_sections(path, {"x": "<!-- run_all:x begin -->\nnew figures\n<!-- run_all:x end -->"})
    text = path.read_text()
    assert FOREIGN in text
    assert "old figures" not in text and text.count("new figures") == 1 and text.count("y figures") == 1
    assert text.index("new figures") < text.index("y figures")  # replaced in place, not appended again
    assert text.count("## Cross-cutting benchmarks") == 1


def test_number_format():
    f = _load_run_all()._f
    assert [f(0.12345), f(2.0), f(0.0004), f(None), f(float("nan")), f(7)] == ["0.123", "2", "0.0004", "-", "nan", "7"]


@pytest.mark.slow
def test_quick_harness_runs_every_benchmark(tmp_path):
    target = tmp_path / "BENCHMARKS.md"
    target.write_text("# Benchmarks\n\n" + FOREIGN)
    # stages: the quick preset's pipeline with one configuration and a 4-run Monte Carlo, to keep CI short
    stages = "stages=--preset quick --configs rep --mc rep:4 --set iterations=20"
    # accuracy: the quick set without the MLP configurations (a third of the test's time) and on one
    # variant; the harness and bench_accuracy's method table are the same for them, tests/calib runs
    # the configurations, and accuracy_variants runs the variant columns
    accuracy = ("accuracy=--preset quick --seeds 1 --variants paper --methods initial,rep,rep+ray,"
                "baseline-2d,baseline-persic --set iterations=40 --set rep_warmup_iterations=20")
    proc = subprocess.run(
        [sys.executable, str(RUN_ALL), "--quick", "--write", str(target), "--json-dir", str(tmp_path / "json"),
         "--args", stages, "--args", accuracy],
        capture_output=True, text=True, cwd=ROOT, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    text = target.read_text()
    assert FOREIGN in text
    for name in ("accuracy", "accuracy_variants", "stages", "registration", "throughput"):
        assert text.count(f"<!-- run_all:{name} begin") == 1, name
        assert (tmp_path / "json" / f"{name}.json").is_file()
    assert "$ .venv/bin/python benchmarks/bench_accuracy.py --preset quick" in text
    assert "Machine: `nproc`" in text and "**failed**" not in text and "could not be rendered" not in text
    for row in ("| `rep` |", "| `small_gicp_gicp` |", "| Monte Carlo chunk |", "| targets |", "| calibrate `rep` |"):
        assert row in text, row
