"""The CLI reads like a tool: help with examples and no Python types, choices refused before any data
is read, output that a pipe gets whole (no wrapping, no ANSI), warnings on stderr (issue 20)."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from radcal.cli import app, main
from radcal.commands import COMMAND_MODULES, choices

sys.path.insert(0, str(Path(__file__).resolve().parent / "calib"))
from problem_factory import make_problem  # noqa: E402

# Every command of `radcal --help`, by its name on the command line.
COMMANDS = sorted(c.name or c.callback.__name__ for c in app.registered_commands)
# What typer prints for a parameter's Python type when no metavar replaces it.
PYTHON_TYPES = re.compile(r"<(bool|path|str|text|int|float|list\[[^>]*\]|int range|float range|[a-z|+]+)>|\[x[<>]=?")
ANSI = re.compile(r"\x1b\[")


def test_help_lists_every_command(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for name in COMMAND_MODULES:
        assert name.replace("_", "-") in out
    assert "--install-completion" in out


def test_unknown_command_is_a_usage_error_with_exit_2(capsys):
    assert main(["no-such-command"]) == 2
    assert "No such command 'no-such-command'" in capsys.readouterr().err


def test_every_command_is_listed():
    assert {"calibrate", "run", "simulate", "inspect", "config", "export", "report", "demo", "import-bag",
            "import-dataset", "stops", "map", "targets", "radar"} <= set(COMMANDS)


@pytest.mark.parametrize("command", COMMANDS)
def test_help_has_an_example_and_no_python_type_names(command, capsys):
    assert main([command, "--help"]) == 0
    out = capsys.readouterr().out
    assert "Examples:" in out and f"$ radcal {command}" in out, out
    assert not PYTHON_TYPES.search(out), PYTHON_TYPES.search(out).group(0)
    assert not ANSI.search(out)
    usage = next(line for line in out.splitlines() if "Usage:" in line)
    assert "{" not in usage and "<" not in usage, usage  # arguments upper case, like PROBLEM


def test_help_shows_choices_and_defaults(capsys):
    assert main(["simulate", "--help"]) == 0
    out = capsys.readouterr().out
    assert "quick|paper" in out and "[default: quick]" in out
    assert main(["calibrate", "--help"]) == 0
    out = capsys.readouterr().out
    assert "One of: rep, mlp, mlp+ray, rep+ray, energy." in out and "radar|lidar" in out


@pytest.mark.parametrize("argv, option, bad", [
    (["calibrate", "P", "-o", "O", "--loss", "nerf"], "--loss", "nerf"),
    (["calibrate", "P", "-o", "O", "--parent", "base_link"], "--parent", "base_link"),
    (["run", "DS", "-o", "R", "--from", "mapping"], "--from", "mapping"),
    (["run", "DS", "-o", "R", "--to", "report"], "--to", "report"),
    (["simulate", "S", "--preset", "huge"], "--preset", "huge"),
    (["inspect", "scan.png", "--layout", "boreas"], "--layout", "boreas"),
    (["demo", "-o", "D", "--path", "fast"], "--path", "fast"),
    (["import-bag", "x.bag", "-o", "D", "--azimuth-direction", "left"], "--azimuth-direction", "left"),
    (["import-dataset", "kitti", "seq", "-o", "D"], "KIND", "kitti"),
    (["config", "--section", "lidar"], "--section", "lidar"),
    (["export", "R", "-o", "D", "--parent", "imu"], "--parent", "imu"),
])
def test_an_invalid_choice_fails_before_any_data_is_read(argv, option, bad, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # none of the paths exists: a check of them would be a different error
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert f"Invalid value for '{option}'" in err and f"'{bad}' is not one of" in err, err
    assert list(tmp_path.iterdir()) == []


def test_choices_are_case_insensitive(tmp_path, capsys):
    assert main(["config", "--section", "CALIB"]) == 0
    assert capsys.readouterr().out.splitlines()[1] == "calib:"


def test_choices_match_the_library():
    from radcal.config import RunConfig
    from radcal.demo import DEMO_PATHS
    from radcal.pipeline import STAGES
    from radcal.sim import PRESETS
    from radcal.types import LOSS_NAMES

    assert [c.value for c in choices.Loss] == [*LOSS_NAMES, "energy"]
    assert sorted(c.value for c in choices.Preset) == sorted(PRESETS)
    assert tuple(c.value for c in choices.Stage) == STAGES
    assert tuple(c.value for c in choices.DemoPath) == DEMO_PATHS
    assert [c.value for c in choices.ConfigSection] == list(RunConfig.model_fields)


def test_completion_script_and_choices_complete():
    runner = CliRunner()
    script = runner.invoke(app, [], env={"_RADCAL_COMPLETE": "source_bash"}, prog_name="radcal")
    assert script.exit_code == 0 and "complete -o default -F _radcal_completion radcal" in script.output
    words = runner.invoke(app, [], prog_name="radcal", env={
        "_RADCAL_COMPLETE": "complete_bash", "COMP_WORDS": "radcal calibrate p --loss ", "COMP_CWORD": "4"})
    assert words.output.split() == ["rep", "mlp", "mlp+ray", "rep+ray", "energy"]


# --- output discipline ------------------------------------------------------------------------

FAST = "calib:\n  iterations: 40\n  rep_warmup_iterations: 20\n  network_warmup_iterations: 10\n  max_samples_per_observation: 8\n"


def _radcal(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    """radcal in a subprocess whose stdout and stderr are pipes, 40 columns 'wide'."""
    env = dict(os.environ, COLUMNS="40", OMP_NUM_THREADS="1", PYTHONPATH=str(Path(__file__).resolve().parents[1] / "src"))
    env.pop("FORCE_COLOR", None)
    return subprocess.run([sys.executable, "-m", "radcal.cli", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300)


def test_piped_output_is_whole_plain_and_warnings_go_to_stderr(tmp_path):
    from radcal.io.problem import write_problem

    write_problem(make_problem(2, num_observations=12, with_samples=False), tmp_path / "p")
    (tmp_path / "fast.yaml").write_text(FAST)
    proc = _radcal(["calibrate", "p", "-o", "a very long output folder name that needs more than forty columns",
                    "--loss", "rep", "--config", "fast.yaml", "--monte-carlo", "2"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert not ANSI.search(proc.stdout) and not ANSI.search(proc.stderr)
    wrote = [ln for ln in proc.stdout.splitlines() if ln.startswith("wrote ")]
    assert wrote == ["wrote a very long output folder name that needs more than forty columns/result.json"]
    assert "warning" not in proc.stdout
    for line in proc.stderr.splitlines():  # only whole warning lines: no progress bar, no spinner
        assert line.startswith("radcal: warning: "), line
    # the table is drawn whole too: every row has its nine cells on one line
    rows = [ln.split() for ln in proc.stdout.splitlines() if ln.strip().startswith("rep ")]
    assert len(rows) == 1 and len(rows[0]) == 9 and rows[0][-1] in ("yes", "NO")


def test_run_prints_warnings_to_stderr_and_results_to_stdout(tmp_path, capsys, monkeypatch):
    from radcal import pipeline, types

    def fake_run_pipeline(dataset, out, config, **kwargs):
        summary = types.RadarSummary(observations=5, candidates=6, samples=40, warnings=[], elapsed_s=1.25)
        return types.PipelineResult(run_dir=out, ran=["radar"], loaded=[], summaries={"radar": summary},
                                    warnings=["scene_01: found 2 of 3 targets"])

    monkeypatch.setattr(pipeline, "run_pipeline", fake_run_pipeline)
    assert main(["run", str(tmp_path / "ds"), "-o", str(tmp_path / "run"), "--to", "radar"]) == 0
    out, err = capsys.readouterr()
    assert err == "radcal: warning: scene_01: found 2 of 3 targets\n"
    assert "  radar: 5 observations of 6 target sightings, 40 samples  [1.2 s]" in out.splitlines()
    assert "radcal: warning" not in out
    assert main(["run", str(tmp_path / "ds"), "-o", str(tmp_path / "run"), "--json"]) == 0
    out, err = capsys.readouterr()
    doc = json.loads(out)
    assert doc["ran"] == ["radar"] and doc["warnings"] == ["scene_01: found 2 of 3 targets"]
    assert doc["stages"]["radar"] == "radar: 5 observations of 6 target sightings, 40 samples"


# --- radcal config ----------------------------------------------------------------------------


def test_config_prints_the_defaults_and_they_load_back(tmp_path, capsys):
    from radcal.config import RunConfig, load_config

    assert main(["config"]) == 0
    text = capsys.readouterr().out
    (tmp_path / "run.yaml").write_text(text)
    assert load_config(RunConfig, tmp_path / "run.yaml") == RunConfig()
    assert "# Library of the ICP refinement." in text  # descriptions as comments


def test_config_effective_and_section_round_trip(tmp_path, capsys):
    from radcal.config import RunConfig, load_config

    mine = tmp_path / "mine.yaml"
    mine.write_text("radar: {sample_radius_m: 0.4}\ncalib: {loss: rep, iterations: 77}\n")
    assert main(["config", "--effective", str(mine), "-o", str(tmp_path / "eff.yaml")]) == 0
    assert capsys.readouterr().out == f"wrote {tmp_path / 'eff.yaml'}\n"
    effective = load_config(RunConfig, tmp_path / "eff.yaml")
    assert effective == load_config(RunConfig, mine)
    assert effective.calib.iterations == 77 and effective.radar.sample_radius_m == 0.4
    assert main(["config", "--effective", str(mine), "--section", "calib"]) == 0
    text = capsys.readouterr().out
    (tmp_path / "calib.yaml").write_text(text)
    only = load_config(RunConfig, tmp_path / "calib.yaml")
    assert only.calib == effective.calib and only.radar == RunConfig().radar
    assert main(["config", "-o", str(tmp_path / "eff.yaml")]) == 2
    assert "pass --force" in capsys.readouterr().err


def test_config_of_a_bad_file_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("radar: {sample_radius: 0.4}\n")
    assert main(["config", "--effective", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown key 'radar.sample_radius'" in err


@pytest.mark.parametrize("args, first_line", [
    (["config", "--section", "calib"], "# radcal run configuration (docs/config.md); keep only the keys you change"),
    (["inspect", "{realdata}/oxford_radar_1547131046353776.png"], "radar scan: {realdata}/oxford_radar_1547131046353776.png"),
])
def test_piped_results_are_whole_lines_without_ansi(args, first_line, tmp_path, request):
    realdata = request.getfixturevalue("realdata") if any("{realdata}" in a for a in args) else None
    proc = _radcal([a.format(realdata=realdata) for a in args], tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == "" and not ANSI.search(proc.stdout)
    lines = proc.stdout.splitlines()
    assert lines[0] == first_line.format(realdata=realdata)  # longer than the 40 columns, and whole
    assert all(not line.endswith(" ") for line in lines)


def test_an_error_that_an_interrupt_caused_is_reported_as_the_interrupt(monkeypatch, capsys):
    """Ctrl-C during open3d's import surfaced as 'scene maps need open3d' (exit 2): an error raised
    after a signal is the signal's doing, so it exits 130 with the interrupted line."""
    import signal

    import radcal.cli as cli
    from radcal import interrupts
    from radcal.errors import MissingDependencyError

    def cut_short(*args, **kwargs):
        interrupts.SIGNALLED.append(signal.SIGINT)
        raise MissingDependencyError("scene maps need open3d: pip install open3d-cpu (Linux x86_64) or open3d")

    monkeypatch.setattr(cli, "app", cut_short)
    assert cli.main(["run", "data", "--out", "runs/x"]) == 130
    err = capsys.readouterr().err
    assert err.strip().splitlines() == ["radcal: interrupted; finished stages are saved"]


# --- an interrupt where a library hides it (issue 19's exit code 130, CI's flaky SIGINT) ------------

_INTERRUPTED_COMMAND = """
import os, signal, sys
signal.pthread_sigmask(signal.SIG_UNBLOCK, [signal.SIGINT])  # a blocked SIGINT would hide the exit by signal
from radcal import cli

@cli.app.command("interrupt-me")
def interrupt_me() -> None:
    {body}

sys.exit(cli.main(["interrupt-me"]))
"""


@pytest.mark.parametrize("body", [
    # dataclasses and namedtuples build their methods with exec: an interrupt inside marks CPython's
    # "unhandled KeyboardInterrupt", which made the process end by SIGINT (-2) after the line
    'exec("import os, signal; os.kill(os.getpid(), signal.SIGINT); sum(range(10))")',
    # a library's bare except swallows the interrupt: the next progress callback raises it
    'try:\n        os.kill(os.getpid(), signal.SIGINT); sum(range(10))\n    except BaseException:\n        pass\n'
    '    from radcal.interrupts import raise_if_interrupted; raise_if_interrupted()\n    raise SystemExit("the swallowed interrupt went unnoticed")',
], ids=["inside-exec", "swallowed"])
def test_an_interrupt_inside_library_code_still_exits_130_with_the_line(body, tmp_path):
    (tmp_path / "interrupt_me.py").write_text(_INTERRUPTED_COMMAND.format(body=body))
    src = Path(__file__).resolve().parents[1] / "src"
    env = dict(os.environ, PYTHONPATH=f"{src}{os.pathsep}{tmp_path}")
    # `python -m`, as the e2e tests run radcal: it is where CPython's mark turns into a kill by SIGINT
    proc = subprocess.run([sys.executable, "-m", "interrupt_me"], env=env, cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 130, proc.stderr
    assert proc.stderr.strip().splitlines()[-1] == "radcal: interrupted"
