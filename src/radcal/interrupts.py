"""Ctrl-C and SIGTERM while a command runs: the CLI's handler, and the sections that must not be cut.

The CLI installs on_signal for SIGINT and SIGTERM (radcal.cli.main). It raises KeyboardInterrupt
where the main thread is, except inside deferred(): there the signal is noted and raised when the
section ends. Why not a signal mask: pthread_sigmask holds a signal for one thread, and the kernel
hands a process's signal to any thread that does not hold it (BLAS, Open3D, the pool's own
threads), whose C handler then has the main thread run on_signal anyway.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

SIGNALLED: list[int] = []  # the signals received while radcal.cli.main() runs
_deferring: list[bool] = []  # one entry per deferred() section the main thread is in


def on_signal(signum: int, frame: object) -> None:
    """The CLI's SIGINT and SIGTERM handler: SIGTERM ends a command as Ctrl-C does."""
    SIGNALLED.append(signum)
    if not _deferring:
        raise KeyboardInterrupt


def raise_if_interrupted() -> None:
    """Raise KeyboardInterrupt if a signal came while main() runs. The commands' progress callbacks
    call it: an interrupt that lands in a library's bare `except:` (some imports have one) is
    swallowed there, and the command would run on to its end."""
    if SIGNALLED:
        raise KeyboardInterrupt


@contextmanager
def deferred() -> Iterator[None]:
    """A section an interrupt must not cut (starting or stopping worker processes): a signal that
    comes inside is raised as KeyboardInterrupt when the outermost section ends without an error."""
    before = len(SIGNALLED)
    _deferring.append(True)
    try:
        yield
    finally:
        _deferring.pop()
    if not _deferring and len(SIGNALLED) > before:
        raise KeyboardInterrupt
