"""An interrupt (Ctrl-C, SIGTERM) while the worker pool runs ends its workers at once, whatever each
is doing, and the command's last line is its own: no worker traceback and no resource tracker
warning after it (CI caught one: a worker still starting when the main process exited). A main
process killed outright (SIGKILL) leaves no worker, nor resource tracker, behind."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import process_group

# Worker 1 starts at once and does both tasks; worker 2 sleeps in its start-up (spawn imports the
# main script as __mp_main__), as a loaded machine importing radcal does. The interrupt comes 1 s
# after the last result: the pool's shutdown is waiting for worker 2.
DRIVER = textwrap.dedent("""
    import os, signal, sys, threading, time

    if __name__ == "__mp_main__":
        try:
            os.close(os.open(sys.argv[1], os.O_CREAT | os.O_EXCL))
        except FileExistsError:
            time.sleep(60)

    def work(x):
        return 2 * x

    def on_start(i):
        if i == 1:
            threading.Timer(1.0, os.kill, (os.getpid(), signal.SIGTERM)).start()

    if __name__ == "__main__":
        from radcal.interrupts import on_signal
        from radcal.workers import run_in_pool

        signal.signal(signal.SIGTERM, on_signal)
        try:
            run_in_pool(work, [(1,), (2,)], 2, on_start)
        except KeyboardInterrupt:
            print("driver: interrupted", file=sys.stderr)
            sys.exit(130)
        print("driver: not interrupted", file=sys.stderr)
""")


def _env_with_src() -> dict[str, str]:
    src = str(Path(__file__).parents[1] / "src")
    return {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": os.pathsep.join([src, os.environ.get("PYTHONPATH", "")])}


@pytest.mark.slow
def test_an_interrupt_while_a_worker_starts_ends_it_and_the_last_line_is_the_commands(tmp_path: Path):
    driver = tmp_path / "driver.py"
    driver.write_text(DRIVER)
    done = subprocess.run([sys.executable, str(driver), str(tmp_path / "first-worker")], env=_env_with_src(),
                          capture_output=True, text=True, timeout=40)  # worker 2 sleeps 60 s: waited for, this fails
    assert done.returncode == 130, done.stderr
    assert done.stderr.strip().splitlines()[-1] == "driver: interrupted", done.stderr
    assert "Traceback" not in done.stderr and "resource_tracker" not in done.stderr, done.stderr


# --- the main process killed (SIGKILL, the OOM killer): no worker outlives it ---------------------

# Task 0 keeps one worker busy; the other does task 1 and then waits for a task that never comes,
# blocked reading the call queue, whose write end it holds itself (before the fix it stayed for good).
KILLED_DRIVER = textwrap.dedent("""
    import os, sys, time
    from pathlib import Path

    def work(x):
        Path(sys.argv[1], f"worker-{os.getpid()}").touch()
        if x == 0:
            time.sleep(600)
        return x

    if __name__ == "__main__":
        from radcal.workers import run_in_pool

        run_in_pool(work, [(0,), (1,)], 2)
""")

# The fallback where prctl is not there: a spawned process that watches its parent's sentinel.
WATCHED_DRIVER = textwrap.dedent("""
    import os, sys, time
    from multiprocessing import get_context
    from pathlib import Path

    def child():
        from multiprocessing import parent_process
        from radcal.workers import _exit_with_parent_thread

        _exit_with_parent_thread(parent_process().sentinel)
        Path(sys.argv[1], f"worker-{os.getpid()}").touch()
        time.sleep(600)

    if __name__ == "__main__":
        get_context("spawn").Process(target=child).start()
        time.sleep(600)
""")


@pytest.mark.skipif(not process_group.HAS_PROC, reason="reads /proc (Linux)")
@pytest.mark.parametrize(("driver", "workers"), [(KILLED_DRIVER, 2), (WATCHED_DRIVER, 1)], ids=["pool", "thread-fallback"])
def test_workers_and_resource_tracker_end_soon_after_the_main_process_is_killed(tmp_path: Path, driver: str, workers: int):
    import time

    script = tmp_path / "driver.py"
    script.write_text(driver)
    proc = subprocess.Popen([sys.executable, str(script), str(tmp_path)], env=_env_with_src(), start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while len(list(tmp_path.glob("worker-*"))) < workers and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        time.sleep(0.3)  # the idle worker back in the call queue's read
        started = process_group.members(proc.pid)
        proc.kill()
        proc.wait(timeout=30)
        assert len(list(tmp_path.glob("worker-*"))) == workers, "the workers never started"
        assert len(started) == 1 + workers + 1  # the main process, its workers and the resource tracker
        left = process_group.left_after(proc.pid, 5)  # "promptly": a worker holds up to 1.2 GB at the paper's size
        assert not left, f"{len(left)} of the {len(started) - 1} processes it started outlived the killed main process"
    finally:
        proc.kill()
        process_group.end(proc.pid)
