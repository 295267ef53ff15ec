"""An interrupt at a random moment of a worker pool's life: is the command's line its last line?

    PYTHONPATH=src:benchmarks .venv/bin/python benchmarks/bench_interrupts.py --runs 150 [--seed 0] [--window 1 3]

Each run starts a driver process that installs the CLI's handler (radcal.interrupts.on_signal) and
runs a stage's pool (radcal.pipeline.scene_pool.run_per_scene) on 2 workers, over and over (start, 2 tiny tasks, shutdown), and
sends it SIGTERM after a seeded random delay in the window (seconds): the signal lands in whatever
part of a pool's life the driver is in. A run is clean when the driver exits 130 with its own
"driver: interrupted" as the last line of stderr and no traceback; otherwise its last line is
counted by kind (CI caught a resource tracker warning there). A run interrupted before the driver
installed its handler (exit -15, nothing printed) is not the pool's doing and is counted apart.
Prints one JSON object. The driver uses only what older versions had too, so the same script
measures a checkout from before the fix (--src).
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from _common import machine_info

DRIVER = """
import signal, sys
try:
    from radcal.interrupts import on_signal
except ImportError:  # before radcal.interrupts (fdf7a5b and older): the same handler, in the CLI
    from radcal.cli import _raise_interrupt as on_signal
from radcal.pipeline.scene_pool import run_per_scene
import tiny_work

if __name__ == "__main__":
    signal.signal(signal.SIGTERM, on_signal)
    print("driver: ready", file=sys.stderr, flush=True)
    try:
        while True:
            run_per_scene(tiny_work.double, [(1,), (2,)], 2, lambda i: None)
    except KeyboardInterrupt:
        print("driver: interrupted", file=sys.stderr)
        sys.exit(130)
"""


def one_run(folder: Path, delay_s: float, env: dict[str, str]) -> str:
    """'clean', 'before the handler', or the last stderr line of a run that was not clean."""
    proc = subprocess.Popen([sys.executable, str(folder / "driver.py")], env=env, stderr=subprocess.PIPE, text=True)
    time.sleep(delay_s)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    lines = err.strip().splitlines()
    if proc.returncode == -signal.SIGTERM and "driver: ready" not in lines:
        return "before the handler"
    if proc.returncode == 130 and lines and lines[-1] == "driver: interrupted" and "Traceback" not in err:
        return "clean"
    return f"exit {proc.returncode}: {lines[-1] if lines else ''}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=150)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--window", type=float, nargs=2, default=(1.0, 3.0), help="the SIGTERM's delay range, s")
    ap.add_argument("--src", type=Path, default=Path(__file__).resolve().parents[1] / "src", help="the radcal source to measure")
    args = ap.parse_args()
    info = machine_info()
    delays = np.random.default_rng(args.seed).uniform(*args.window, size=args.runs)
    counts: collections.Counter[str] = collections.Counter()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        (folder / "driver.py").write_text(DRIVER)
        (folder / "tiny_work.py").write_text("def double(x):\n    return 2 * x\n")
        env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": os.pathsep.join([str(args.src), str(folder)])}
        t0 = time.perf_counter()
        for delay in delays:
            counts[one_run(folder, float(delay), env)] += 1
    print(json.dumps({"machine": info, "runs": args.runs, "seed": args.seed, "window_s": list(args.window), "src": str(args.src),
                      "clean": counts.pop("clean", 0), "before_the_handler": counts.pop("before the handler", 0),
                      "not_clean": dict(counts), "wall_s": round(time.perf_counter() - t0, 1)}, indent=1))


if __name__ == "__main__":
    main()
