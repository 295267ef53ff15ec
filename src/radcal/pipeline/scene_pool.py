"""Independent per-scene work of a stage over worker processes, or one scene after another.

Each scene's result is a deterministic function of its inputs (every RANSAC, DBSCAN and
subsample is seeded per call), so a worker computes what the main process would, bit for bit;
the results come back in the scenes' order. Workers start by spawn (no fork of a process that
may hold Open3D/BLAS threads) with one BLAS thread each: the workers, not the threads, fill
the cores, and the figures do not depend on a thread count.
"""

from __future__ import annotations

import logging
import os
import signal
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any, TypeVar

from radcal.errors import PipelineError

R = TypeVar("R")

MAX_AUTO_JOBS = 2  # each worker holds a scene's sweeps and map (~0.4 GB at full resolution)
_STOP_SIGNALS = {signal.SIGINT, signal.SIGTERM}  # held while the workers start (_signals_held)


def available_cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def scene_jobs(setting: int, num_scenes: int) -> int:
    """Worker processes for `num_scenes` scenes: `setting` (0: automatic, one per core up to
    MAX_AUTO_JOBS), never more than there are scenes; 1 runs them in this process."""
    wanted = setting if setting > 0 else min(MAX_AUTO_JOBS, available_cores())
    return max(1, min(wanted, num_scenes))


def _worker_start() -> None:
    from threadpoolctl import threadpool_limits

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the main process's to handle: it ends the workers
    if hasattr(signal, "pthread_sigmask"):  # started with them held (_signals_held): a pending SIGTERM ends it here
        signal.pthread_sigmask(signal.SIG_UNBLOCK, _STOP_SIGNALS)
    threadpool_limits(limits=1)


@contextmanager
def _signals_held() -> Iterator[None]:
    """SIGINT and SIGTERM held back (POSIX) while the workers are started, then delivered.

    Why: a Ctrl-C or SIGTERM that interrupts the main process while it writes a worker's start-up
    data cuts the data short, and that worker prints an EOFError traceback (the interrupted-run
    test caught it when the map stage was pooled). Held, the signal arrives once the workers are
    whole, and the pool is stopped as on any interrupt. The workers inherit the mask and lift it
    in _worker_start.
    """
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, _STOP_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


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
    return _run_in_pool(work, tasks, jobs, on_start)


def _run_in_pool(work: Callable[..., R], tasks: Sequence[tuple[Any, ...]], jobs: int,
                 on_start: Callable[[int], None]) -> list[R]:  # fmt: skip
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool
    from multiprocessing import get_context

    level = logging.getLogger("radcal").getEffectiveLevel()
    pool = ProcessPoolExecutor(jobs, mp_context=get_context("spawn"), initializer=_worker_start)
    try:
        with _signals_held():  # submit starts the workers
            futures = [pool.submit(_logged, work, level, task) for task in tasks]
        out = []
        for i, future in enumerate(futures):
            on_start(i)
            result, records = future.result()
            for record in records:  # as if the scene had run here: the CLI's handlers (--verbose) see them
                logging.getLogger(record.name).handle(record)
            out.append(result)
    except BrokenProcessPool as e:  # a worker killed (out of memory, a signal): no result of it to show
        _stop(pool)
        raise PipelineError(f"a worker process ended without a result ({e}); with jobs: 1 the stage runs in one process") from None
    except BaseException:  # a RadcalError from a worker, or an interrupt: end the rest now, not after their scenes
        _stop(pool)
        raise
    pool.shutdown()
    return out


class _Collect(logging.Handler):
    """Keeps a worker's log records, made picklable (the message formatted, no traceback object)."""

    def __init__(self) -> None:
        super().__init__()
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        record.msg, record.args, record.exc_info = record.getMessage(), None, None
        self.records.append(record)


def _logged(work: Callable[..., R], level: int, task: tuple[Any, ...]) -> tuple[R, list[logging.LogRecord]]:
    """work(*task) in a worker, with the radcal log records it emitted at `level` or above.

    Why: a spawned worker has no logging set up, so without this the notes a scene logs (stops
    rejected, a stop's sweep not registered, candidates not fitted) were lost under `--verbose`.
    They are handed back in the main process after the scene's result, in order.
    """
    logger, handler = logging.getLogger("radcal"), _Collect()
    logger.addHandler(handler)
    logger.setLevel(level)
    try:
        return work(*task), handler.records
    finally:
        logger.removeHandler(handler)


def _stop(pool: Any) -> None:
    processes = list((pool._processes or {}).values())  # shutdown() forgets them
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        process.terminate()
        process.join(5)
