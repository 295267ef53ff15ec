"""The docs cannot rot: every ```bash runnable block of docs/*.md and README.md runs, exit 0.

Blocks of one file run in order in one temporary folder (a later block may use what an earlier
one wrote), with `radcal` resolved to this venv's entry point through PATH. Runnable examples
are kept small (the `quick` preset) so the whole file stays well under two minutes.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOC_FILES = sorted((ROOT / "docs").glob("*.md")) + [ROOT / "README.md"]
BLOCK = re.compile(r"^```bash runnable[ \t]*\n(.*?)^```[ \t]*$", re.S | re.M)


def runnable_blocks(text: str) -> list[str]:
    """The bodies of the ```bash runnable fences of a markdown text, in order."""
    return [m.group(1) for m in BLOCK.finditer(text)]


def test_runnable_blocks_are_found() -> None:
    text = "a\n```bash runnable\nradcal --help\n```\n```bash\nnot this\n```\n```bash runnable\necho 2\n```\n"
    assert runnable_blocks(text) == ["radcal --help\n", "echo 2\n"]


FILES_WITH_BLOCKS = [p for p in DOC_FILES if p.exists() and runnable_blocks(p.read_text(encoding="utf-8"))]


def test_docs_have_runnable_blocks() -> None:
    assert any(p.parent.name == "docs" for p in FILES_WITH_BLOCKS), "no runnable block in docs/*.md"


@pytest.mark.slow
@pytest.mark.parametrize("doc", FILES_WITH_BLOCKS, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_runnable_blocks_exit_zero(doc: Path, tmp_path: Path) -> None:
    env = dict(os.environ, OMP_NUM_THREADS="1", PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
    for i, block in enumerate(runnable_blocks(doc.read_text(encoding="utf-8"))):
        proc = subprocess.run(["bash", "-e", "-o", "pipefail", "-c", block], cwd=tmp_path, env=env,
                              capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, (
            f"{doc.name} runnable block {i + 1} exited {proc.returncode}:\n{block}\n"
            f"--- stdout\n{proc.stdout[-3000:]}\n--- stderr\n{proc.stderr[-3000:]}")


PYTHON_BLOCK = re.compile(r"^```python[ \t]*\n(.*?)^```[ \t]*$", re.S | re.M)


@pytest.mark.slow
def test_python_api_example_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The five-line API example of docs/running.md, on the quick problem it reads ("qp")."""
    from radcal.sim import simulate_problem

    blocks = PYTHON_BLOCK.findall((ROOT / "docs" / "running.md").read_text(encoding="utf-8"))
    assert blocks and len(blocks[0].strip().splitlines()) <= 5
    monkeypatch.chdir(tmp_path)
    simulate_problem(tmp_path / "qp", "quick", 0)
    namespace: dict = {}
    exec(compile(blocks[0], "docs/running.md", "exec"), namespace)  # noqa: S102 - our own docs
    T = namespace["result"].T_radar_lidar
    assert abs(T[0, 3] - 0.5) < 0.05 and abs(T[1, 3] + 0.25) < 0.05  # x, y of the quick truth
