"""An interrupt (Ctrl-C, SIGTERM) while the worker pool runs ends its workers at once, whatever each
is doing, and the command's last line is its own: no worker traceback and no resource tracker
warning after it (CI caught one: a worker still starting when the main process exited)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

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


@pytest.mark.slow
def test_an_interrupt_while_a_worker_starts_ends_it_and_the_last_line_is_the_commands(tmp_path: Path):
    driver = tmp_path / "driver.py"
    driver.write_text(DRIVER)
    src = str(Path(__file__).parents[1] / "src")
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": os.pathsep.join([src, os.environ.get("PYTHONPATH", "")])}
    done = subprocess.run([sys.executable, str(driver), str(tmp_path / "first-worker")], env=env,
                          capture_output=True, text=True, timeout=40)  # worker 2 sleeps 60 s: waited for, this fails
    assert done.returncode == 130, done.stderr
    assert done.stderr.strip().splitlines()[-1] == "driver: interrupted", done.stderr
    assert "Traceback" not in done.stderr and "resource_tracker" not in done.stderr, done.stderr
