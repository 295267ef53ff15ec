"""Independent tasks over spawned worker processes, which an interrupt ends cleanly.

Used by the stages' per-scene work (radcal.pipeline.scene_pool) and the Monte Carlo of the
configurations with a solver of their own (radcal.calib.montecarlo). Workers start by spawn (no
fork of a process that may hold Open3D/BLAS/torch threads) with one BLAS thread each: the workers,
not the threads, fill the cores, and the figures do not depend on a thread count. A Ctrl-C or
SIGTERM ends every worker at once, whatever it is doing (starting, working, exiting), so the
command's own last line is the last line: no worker traceback, no resource tracker warning.
A main process killed outright (SIGKILL, the OOM killer) takes its workers with it (_end_with_parent).
"""

from __future__ import annotations

import logging
import os
import signal
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any, TypeVar

from radcal.errors import PipelineError

R = TypeVar("R")

_STOP_SIGNALS = {signal.SIGINT, signal.SIGTERM}  # held while workers start or stop (_signals_held)


def _worker_start(initializer: Callable[..., None] | None, initargs: tuple[Any, ...]) -> None:
    from threadpoolctl import threadpool_limits

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the main process's to handle: it ends the workers
    if hasattr(signal, "pthread_sigmask"):  # started with them held (_signals_held): a pending SIGTERM ends it here
        signal.pthread_sigmask(signal.SIG_UNBLOCK, _STOP_SIGNALS)
    _end_with_parent()
    threadpool_limits(limits=1)
    if initializer is not None:
        initializer(*initargs)


def _end_with_parent() -> None:
    """The worker ends within moments of the main process, however that ends.

    Why: a SIGKILLed main process cannot stop its pool, and a worker waiting for its next task
    reads the call queue, whose write end it holds itself: it waited for good, and so did the
    resource tracker, which ends (unlinking the pool's semaphores) once no process holds its pipe.
    """
    from multiprocessing import parent_process

    parent = parent_process()
    if parent is None:  # the main process: nothing to watch
        return
    if not _parent_death_signal():
        _exit_with_parent_thread(parent.sentinel)
    if os.getppid() != parent.pid:  # it died before the watch began
        os._exit(1)


def _parent_death_signal() -> bool:
    """Linux: the kernel sends this process SIGKILL when its parent ends; False where it cannot.

    The kernel's signal rather than a thread: it lands even while the worker is in C code that
    holds the GIL. It is sent when the thread that started the worker ends: run_in_pool's caller,
    which outlives the pool.
    """
    if not sys.platform.startswith("linux"):
        return False
    import ctypes

    pr_set_pdeathsig = 1  # <linux/prctl.h>
    try:
        return ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):  # no prctl in this C library
        return False


def _exit_with_parent_thread(parent_sentinel: int) -> None:
    """Elsewhere, a daemon thread ends this process once the parent's sentinel (multiprocessing's
    pipe from the parent, whose end there closes as the parent dies, or as the pool lets go of
    the worker's Process, which it does only once the worker has ended) is ready."""
    import threading
    from multiprocessing.connection import wait

    def watch() -> None:
        wait([parent_sentinel])
        os._exit(1)

    threading.Thread(target=watch, name="radcal-parent-watch", daemon=True).start()


@contextmanager
def _signals_held() -> Iterator[None]:
    """Workers started or stopped whole: an interrupt that comes meanwhile is raised after.

    Why: a Ctrl-C or SIGTERM that interrupts the main process while it writes a worker's start-up
    data cuts the data short, and that worker prints an EOFError or UnpicklingError traceback. In
    the main process the CLI's handler defers the signal (interrupts.deferred); SIGINT and SIGTERM
    are also masked (POSIX) here, as the workers inherit the mask: a terminal's Ctrl-C reaches a
    worker still importing, which lifts the mask in _worker_start once it ignores SIGINT.
    """
    from radcal.interrupts import deferred

    if not hasattr(signal, "pthread_sigmask"):
        with deferred():
            yield
        return
    with deferred():
        previous = signal.pthread_sigmask(signal.SIG_BLOCK, _STOP_SIGNALS)
        try:
            yield
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def run_in_pool(work: Callable[..., R], tasks: Sequence[tuple[Any, ...]], jobs: int,
                on_start: Callable[[int], None] = lambda i: None, *, initializer: Callable[..., None] | None = None,
                initargs: tuple[Any, ...] = (), broken_hint: str = "") -> list[R]:  # fmt: skip
    """[work(*task) for task in tasks] over `jobs` spawned workers (work and initializer must be
    module-level functions, the tasks and initargs picklable), in the tasks' order. on_start(i) is
    called in this process, in order, as task i is waited for. initializer(*initargs) runs once in
    each worker after its start-up. A RadcalError raised in a worker is raised here as it is;
    the radcal log records a task emitted are handled here after its result. broken_hint ends the
    error when a worker dies without a result (how to run without workers)."""
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool
    from multiprocessing import get_context

    level = logging.getLogger("radcal").getEffectiveLevel()
    with _signals_held():  # the pool makes its queues' semaphores: registered and their clean-up with them
        pool = ProcessPoolExecutor(jobs, mp_context=get_context("spawn"), initializer=_worker_start,
                                   initargs=(initializer, initargs))
    try:
        with _signals_held():  # submit starts the workers
            futures = [pool.submit(_logged, work, level, task) for task in tasks]
        out = []
        for i, future in enumerate(futures):
            on_start(i)
            result, records = future.result()
            for record in records:  # as if the task had run here: the CLI's handlers (--verbose) see them
                logging.getLogger(record.name).handle(record)
            out.append(result)
        pool.shutdown()  # here too an interrupt must end the workers: one may still be starting
    except BrokenProcessPool as e:  # a worker killed (out of memory, a signal): no result of it to show
        _stop(pool)
        raise PipelineError(f"a worker process ended without a result ({e}){broken_hint}") from None
    except BaseException:  # a RadcalError from a worker, or an interrupt: end the rest now, not after their tasks
        _stop(pool)
        raise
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
    They are handed back in the main process after the task's result, in order.
    """
    logger, handler = logging.getLogger("radcal"), _Collect()
    logger.addHandler(handler)
    logger.setLevel(level)
    try:
        return work(*task), handler.records
    finally:
        logger.removeHandler(handler)


def _stop(pool: Any) -> None:
    """End the pool's workers now, with a second Ctrl-C held until they are gone.

    Why SIGKILL: a worker still starting holds SIGINT and SIGTERM (_signals_held) until
    _worker_start, so a terminate() waits out its start-up, and a main process that exits first
    unlinks the queues' semaphores under it: the worker then printed a FileNotFoundError
    traceback, or the resource tracker a leaked-semaphore warning, after the command's last line.
    A worker keeps nothing a kill could lose: its results come back only through the queue.
    """
    with _signals_held():
        processes = list((pool._processes or {}).values())  # shutdown() forgets them
        for process in processes:
            process.kill()
        # then wait for the pool's thread to see them gone: left to the exit, it races the exit's
        # own wake-up call on a closed pipe ("Exception ignored ... Bad file descriptor")
        pool.shutdown(wait=True, cancel_futures=True)
        for process in processes:
            process.join()
