"""The ```console blocks of the docs as data: commands (`$ ...`, with `\\` continuations) and the output
each quotes, the marker comment before a block, and the masks that hide volatile figures.

A block is checked against a fresh run unless the line before its fence says why not:
`<!-- docs-test: skip REASON -->` (needs what the test does not have: a ROS bag, a public dataset,
a tool that is not radcal), `<!-- docs-test: slow -->` (checked only by the slow test, e.g. the
paper preset), or `<!-- docs-test: excerpt FILE -->` (lines quoted from a block of FILE, checked to
be in it). In quoted output, `...` stands for any number of lines of the stream quoted just before it. Lines that start with
`radcal: warning:` or `radcal: error:` are stderr's; the rest stdout's, each in order.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

FENCE = re.compile(r"^```console[ \t]*\n(.*?)^```[ \t]*$", re.S | re.M)
MARKER = re.compile(r"<!--\s*docs-test:\s*(skip|slow|excerpt)\s*(.*?)\s*-->")
STDERR_PREFIXES = ("radcal: warning:", "radcal: error:")

# Volatile figures: timings (`9.5 s`, `[0.3 s]`, `[cached]`, the calibrate table's `s` column),
# absolute paths. Both sides are masked, then compared with runs of blanks as one blank.
MASKS: list[tuple[re.Pattern[str], str]] = [
    (re.compile(r"\[(\d+(\.\d+)? s|cached)\]"), "[T]"),
    (re.compile(r"\b\d+(\.\d+)? s\b"), "T s"),
    (re.compile(r"(?<=\s)\d+\.\d(?=\s+(yes|NO)\s*$)"), "T"),
    (re.compile(r"(?<![\w.])/\S*?(?=runs/)"), "/.../"),
    (re.compile(r"─+"), "─"),  # a table's rule is as wide as its columns, which the timing column sets
]


@dataclass
class Command:
    line: str  # as typed, continuations joined
    stdout: list[str] = field(default_factory=list)  # quoted lines, `...` included
    stderr: list[str] = field(default_factory=list)

    @property
    def quoted(self) -> bool:
        return bool(self.stdout or self.stderr)


@dataclass
class Block:
    doc: Path
    line_no: int
    commands: list[Command]
    marker: str | None  # skip / slow / excerpt
    marker_arg: str
    loose_lines: list[str]  # output lines before any `$` (an excerpt)

    @property
    def id(self) -> str:
        return f"{self.doc.name}:{self.line_no}"


def parse_block(body: str) -> tuple[list[Command], list[str]]:
    commands: list[Command] = []
    loose: list[str] = []
    lines = body.splitlines()
    last: list[str] | None = None
    i = 0
    while i < len(lines):
        line = lines[i]
        if line.startswith("$ "):
            text = line[2:]
            while text.endswith("\\") and i + 1 < len(lines):
                i += 1
                text = text[:-1].rstrip() + " " + lines[i].strip()
            commands.append(Command(text))
            last = None
        elif commands:
            if line.strip() == "...":  # elides lines of the stream quoted just before it
                target = last if last is not None else commands[-1].stdout
            else:
                target = commands[-1].stderr if line.startswith(STDERR_PREFIXES) else commands[-1].stdout
            target.append(line)
            last = target
        elif line.strip():
            loose.append(line)
        i += 1
    return commands, loose


def console_blocks(doc: Path) -> list[Block]:
    text = doc.read_text(encoding="utf-8")
    blocks = []
    for m in FENCE.finditer(text):
        before = text[: m.start()].rstrip("\n").splitlines()
        mark = MARKER.search(before[-1]) if before else None
        commands, loose = parse_block(m.group(1))
        blocks.append(Block(doc, text.count("\n", 0, m.start()) + 1, commands,
                            mark.group(1) if mark else None, mark.group(2) if mark else "", loose))
    return blocks


def normalise(line: str) -> str:
    for pattern, repl in MASKS:
        line = pattern.sub(repl, line)
    return " ".join(line.split())


def mismatch(quoted: list[str], actual: list[str]) -> str | None:
    """None when `actual` matches the quoted lines (`...` = any lines, figures masked), else why not."""
    want = [normalise(q) for q in quoted]
    have = [normalise(a) for a in actual if a.strip()]
    want = [w for w in want if w]

    def match(i: int, j: int) -> bool:
        if i == len(want):
            return j == len(have)
        if want[i] == "...":
            return any(match(i + 1, k) for k in range(j, len(have) + 1))
        return j < len(have) and want[i] == have[j] and match(i + 1, j + 1)

    if match(0, 0):
        return None
    missing = [w for w in want if w != "..." and w not in have]
    return "quoted lines not in the output: " + " | ".join(missing) if missing else "the lines are in another order"
