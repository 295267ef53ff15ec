"""The processes a test's command started, found by process group in /proc (Linux): the command
runs with start_new_session=True, so it and everything it starts (workers, multiprocessing's
resource tracker) share its pid as group id, still after it died and they were handed to init."""

from __future__ import annotations

import contextlib
import os
import signal
import time
from pathlib import Path

HAS_PROC = Path("/proc/self/stat").exists()


def _stat(pid: int) -> list[str]:
    """/proc/PID/stat's fields after the command name: [state, ppid, pgrp, ...]; [] once it is gone."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return []


def members(pgid: int) -> list[int]:
    """The live processes of group `pgid` (a zombie is dead: where nothing reaps orphans, a
    container's pid 1, a dead child of a dead parent stays one)."""
    pids = [int(d.name) for d in Path("/proc").iterdir() if d.name.isdigit()]
    return [pid for pid in pids if (fields := _stat(pid))[2:3] == [str(pgid)] and fields[0] != "Z"]


def left_after(pgid: int, timeout_s: float) -> list[int]:
    """The group's processes still alive after up to timeout_s (polled)."""
    deadline = time.monotonic() + timeout_s
    while (left := members(pgid)) and time.monotonic() < deadline:
        time.sleep(0.05)
    return left


def end(pgid: int) -> None:
    """Kill what is left of the group, not to leave it to the next tests: the workers first, so
    that a resource tracker ends by itself and unlinks the pool's semaphores (killed, it leaves
    them in /dev/shm)."""
    for pid in members(pgid):
        with contextlib.suppress(OSError):
            if b"resource_tracker" not in Path(f"/proc/{pid}/cmdline").read_bytes():
                os.kill(pid, signal.SIGKILL)
    if left_after(pgid, 5):
        with contextlib.suppress(ProcessLookupError):
            os.killpg(pgid, signal.SIGKILL)
