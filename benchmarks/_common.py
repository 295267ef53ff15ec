"""What every benchmark records about the machine it ran on (scripts run as `python benchmarks/X.py`)."""

from __future__ import annotations

import os
import platform
import resource
import subprocess
import time

REAL_SCAN_ARTEFACTS = {"occlusion_loss_db": 30.0, "noise_texture_db": 3.0, "interference_rows_per_scan": 2.0,
                       "interference_level_db": 8.0, "saturation_db": 68.0}  # fmt: skip
"""radcal.sim.radar_artefacts switched on (issue 16) at the levels read off the Oxford scan (benchmarks/sim_realism.py,
BENCHMARKS.md): the radar config's `artefacts` of every benchmark that simulates real-scan artefacts."""


def machine_info() -> dict:
    """nproc, CPU model (lscpu "Model name"), UTC date and the 1-minute load average at the start."""
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=False).stdout
        cpu = next((ln.split(":", 1)[1].strip() for ln in out.splitlines() if ln.startswith("Model name")), "")
    except OSError:
        cpu = platform.processor()
    return {"nproc": os.cpu_count(), "cpu": cpu, "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
            "load_avg_start": round(os.getloadavg()[0], 1)}


def cpu_s_with_workers() -> float:
    """CPU seconds (user + system) of this process and of its ended worker processes (a process
    pool's runs count too)."""
    own, workers = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + workers.ru_utime + workers.ru_stime
