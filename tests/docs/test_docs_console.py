"""Docs that cannot drift: every ```console block of README.md and docs/*.md that quotes radcal's output
is checked against a fresh run (tests/docs/console_blocks.py says how a block is read and masked).

All blocks share one workspace and one cache of command runs, so the quick dataset and its run are
made once and every block that quotes them reuses them; a block first replays (from the cache) the
commands of the blocks before it, so it can be run alone. Blocks on the paper preset are marked slow.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from console_blocks import Block, console_blocks, mismatch, normalise, parse_block  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
BLOCKS = [b for doc in DOCS for b in console_blocks(doc)]
QUOTING = [b for b in BLOCKS if any(c.quoted for c in b.commands) or b.loose_lines]
CHECKED = [b for b in QUOTING if b.marker in (None, "slow")]


class Workspace:
    """One folder where the docs' commands run (../shared/realdata resolves as from the project root)."""

    def __init__(self, root: Path) -> None:
        self.cwd = root / "work"
        self.cwd.mkdir(parents=True)
        shared = ROOT.parent / "shared"
        if shared.exists():
            (root / "shared").symlink_to(shared)
        self.runs: dict[str, subprocess.CompletedProcess[str]] = {}
        self.env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=str(ROOT / "src"),
                        PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
        self.env.pop("FORCE_COLOR", None)

    def run(self, line: str) -> subprocess.CompletedProcess[str]:
        if line not in self.runs:
            self.runs[line] = subprocess.run(["bash", "-c", line], cwd=self.cwd, env=self.env, capture_output=True,
                                             text=True, timeout=900)
        return self.runs[line]

    def replay_before(self, block: Block, slow: bool) -> None:
        for earlier in CHECKED[: CHECKED.index(block)]:
            if earlier.marker == "slow" and not slow:
                continue
            for command in earlier.commands:
                self.run(command.line)


@pytest.fixture(scope="module")
def workspace(tmp_path_factory: pytest.TempPathFactory) -> Workspace:
    return Workspace(tmp_path_factory.mktemp("docs_console"))


def _check(block: Block, workspace: Workspace, slow: bool) -> None:
    if "../shared/realdata" in " ".join(c.line for c in block.commands) and not (ROOT.parent / "shared" / "realdata").exists():
        pytest.skip("needs ../shared/realdata")
    workspace.replay_before(block, slow)
    problems = []
    for command in block.commands:
        proc = workspace.run(command.line)
        if not command.quoted:
            continue
        quoted_error = any(line.startswith("radcal: error:") for line in command.stderr)
        if (proc.returncode != 0) != quoted_error:
            problems.append(f"$ {command.line}\n  exited {proc.returncode}\n  stderr: {proc.stderr[-2000:]}")
            continue
        for stream, quoted, actual in (("stdout", command.stdout, proc.stdout), ("stderr", command.stderr, proc.stderr)):
            why = mismatch(quoted, actual.splitlines())
            if why is not None:
                problems.append(f"$ {command.line}\n  {stream}: {why}\n  --- actual {stream}:\n{actual}")
    assert not problems, f"{block.id} no longer matches a fresh run:\n" + "\n".join(problems)


@pytest.mark.slow
@pytest.mark.parametrize("block", [b for b in CHECKED if b.marker is None], ids=lambda b: b.id)
def test_console_block_matches_a_fresh_run(block: Block, workspace: Workspace) -> None:
    _check(block, workspace, slow=False)


@pytest.mark.slow
@pytest.mark.parametrize("block", [b for b in CHECKED if b.marker == "slow"], ids=lambda b: b.id)
def test_slow_console_block_matches_a_fresh_run(block: Block, workspace: Workspace) -> None:
    if not os.environ.get("RADCAL_DOCS_SLOW"):
        pytest.skip("a paper-preset block: set RADCAL_DOCS_SLOW=1 to check it (minutes)")
    _check(block, workspace, slow=True)


# --- fast: the blocks say what they are, and the checker catches a change -----------------------


@pytest.mark.parametrize("block", QUOTING, ids=lambda b: b.id)
def test_every_quoting_block_is_checked_or_says_why_not(block: Block) -> None:
    if block.marker == "skip":
        assert block.marker_arg, f"{block.id}: a skipped block must say why (<!-- docs-test: skip REASON -->)"
        return
    if block.marker == "excerpt":
        source = (ROOT / block.marker_arg).read_text(encoding="utf-8")
        for line in block.loose_lines:
            assert line in source, f"{block.id}: '{line}' is not in {block.marker_arg}"
        return
    assert not block.loose_lines, f"{block.id}: output before any `$ radcal` line (mark it an excerpt)"
    for command in block.commands:
        assert command.line.startswith("radcal "), f"{block.id}: '{command.line}' is not radcal (mark the block skip)"


def test_the_checker_masks_timings_and_catches_a_changed_figure() -> None:
    commands, _ = parse_block(
        "$ radcal run data/quick --out runs/quick \\\n    --to radar\n"
        "  radar: 15 observations of 15 target sightings, 4883 samples  [0.2 s]\n"
        "radcal: warning: scene_01: found 2 of 3 targets\n"
        "run runs/quick: ran radar in 13.3 s\n")
    (command,) = commands
    assert command.line == "radcal run data/quick --out runs/quick --to radar"
    assert command.stderr == ["radcal: warning: scene_01: found 2 of 3 targets"]
    fresh = ["  radar: 15 observations of 15 target sightings, 4883 samples  [cached]", "run runs/quick: ran radar in 2.0 s"]
    assert mismatch(command.stdout, fresh) is None
    changed = ["  radar: 16 observations of 15 target sightings, 4883 samples  [0.3 s]", fresh[1]]
    assert "16 observations" not in (mismatch(command.stdout, changed) or "") and mismatch(command.stdout, changed)
    assert mismatch(["a", "...", "d"], ["a", "b", "c", "d"]) is None
    (elided,), _ = parse_block("$ radcal run x\nradcal: warning: one\n...\nradcal: warning: three\n  stops: 3\n")
    assert elided.stderr == ["radcal: warning: one", "...", "radcal: warning: three"] and elided.stdout == ["  stops: 3"]
    assert normalise(" ─────── ") == normalise("─────────")
    assert mismatch(["a", "d"], ["a", "b", "d"]) is not None
    assert normalise(" rep  -1.409  5.166   5.9    yes ") == "rep -1.409 5.166 T yes"
    assert normalise("report: /work/main/runs/demo/report.html") == "report: /.../runs/demo/report.html"
