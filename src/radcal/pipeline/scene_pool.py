"""Independent per-scene work of a stage over worker processes, or one scene after another.

Each scene's result is a deterministic function of its inputs (every RANSAC, DBSCAN and
subsample is seeded per call), so a worker computes what the main process would, bit for bit;
the results come back in the scenes' order. The workers are radcal.workers' (spawned, one BLAS
thread each, ended at once by an interrupt).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

R = TypeVar("R")

MAX_AUTO_JOBS = 2  # each worker holds a scene's sweeps and map (~0.4 GB at full resolution)


def available_cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def scene_jobs(setting: int, num_scenes: int) -> int:
    """Worker processes for `num_scenes` scenes: `setting` (0: automatic, one per core up to
    MAX_AUTO_JOBS), never more than there are scenes; 1 runs them in this process."""
    wanted = setting if setting > 0 else min(MAX_AUTO_JOBS, available_cores())
    return max(1, min(wanted, num_scenes))


def run_per_scene(work: Callable[..., R], tasks: Sequence[tuple[Any, ...]], jobs: int,
                  on_start: Callable[[int], None]) -> list[R]:  # fmt: skip
    """[work(*task) for task in tasks], over `jobs` spawned workers when jobs > 1 (work must be a
    module-level function and the tasks picklable). on_start(i) is called in this process, in
    order, as task i is begun (sequential) or waited for (pool). A RadcalError raised in a worker
    is raised here as it is."""
    if jobs <= 1:
        from threadpoolctl import threadpool_limits

        out = []
        with threadpool_limits(limits=1):  # as in a worker: the same figures either way
            for i, task in enumerate(tasks):
                on_start(i)
                out.append(work(*task))
        return out
    from radcal.workers import run_in_pool

    return run_in_pool(work, tasks, jobs, on_start, broken_hint="; with jobs: 1 the stage runs in one process")
