"""The radcal command line: a typer app. Known errors map to one line and exit code 2 here, in one place.

Each command is a thin wrapper: it parses options, calls library functions (which never print),
shows progress with rich, and prints a short summary.
"""

from __future__ import annotations

import logging
import os
import sys

import typer
from rich.console import Console, ConsoleDimensions

from radcal import __version__
from radcal.commands.help import RadcalApp
from radcal.errors import RadcalError
from radcal.interrupts import SIGNALLED, on_signal

app = RadcalApp(
    name="radcal",
    help="Calibrate a spinning radar (Navtech polar scans) to a 3D lidar from corner reflectors.",
    epilog="Start with `radcal demo`; `radcal COMMAND --help` shows each command's examples. "
    "Tab completion: `radcal --install-completion` (bash, zsh, fish, PowerShell).",
    no_args_is_help=True,
    add_completion=True,
    pretty_exceptions_enable=False,
)


class _UnboundedWhenPiped(Console):
    """A piped stream has no width: rich's 80 (or $COLUMNS) columns would squeeze tables into '0…'."""

    @property
    def size(self) -> ConsoleDimensions:
        size: ConsoleDimensions = Console.size.fget(self)  # type: ignore[attr-defined]
        return size if self.is_terminal else ConsoleDimensions(10_000, size.height)

    @size.setter
    def size(self, new_size: tuple[int, int]) -> None:
        Console.size.fset(self, new_size)  # type: ignore[attr-defined]


# Results go to stdout, progress and warnings to stderr. soft_wrap: a line is never broken to fit
# the width when piped; rich itself drops colour and spinners when the stream is not a terminal.
console = _UnboundedWhenPiped(stderr=False, soft_wrap=True)
err_console = _UnboundedWhenPiped(stderr=True, soft_wrap=True)
if not sys.stdout.isatty() and not os.environ.get("TERMINAL_WIDTH"):
    import typer.rich_utils

    typer.rich_utils.MAX_WIDTH = 100  # piped help: 80 columns would cut the longest option names

EXIT_USER_ERROR = 2


def _version_callback(value: bool) -> None:
    if value:
        console.print(f"radcal {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Log debug messages."),
    version: bool | None = typer.Option(None, "--version", callback=_version_callback, is_eager=True,
                                         help="Print radcal's version and exit."),
) -> None:
    logging.basicConfig(
        level=logging.DEBUG if verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )


# --- commands ----------------------------------------------------------------------------------
# Each command lives in its own module under radcal/commands/ and registers itself on `app`.
# Keep the imports inside the commands' bodies light: `radcal --help` must stay fast.
from radcal import commands as _commands  # noqa: E402  (registers the commands)

_commands.register(app)


# What an interrupted command says: its results are atomic, so the line can say what is kept.
_STAGE_COMMANDS = ("run", "stops", "map", "targets", "radar")
INTERRUPTED = {**{c: "interrupted; finished stages are saved" for c in _STAGE_COMMANDS},
               "calibrate": "interrupted; nothing written"}
EXIT_INTERRUPTED = 130


def _command_of(argv: list[str]) -> str:
    """The command name in argv (the first word that is not an option), or ""."""
    return next((a for a in argv if not a.startswith("-")), "")


def _forget_unhandled_interrupt() -> None:
    """An interrupt raised inside code run from a string (exec/eval: dataclasses and namedtuples
    make their methods so, e.g. in a lazy import) marks CPython's 'unhandled KeyboardInterrupt'
    even when main() catches it, and `python -m` then ends by killing itself with SIGINT (exit -2)
    instead of returning 130. Running a string again clears the mark."""
    exec("None")


def _note_handler() -> logging.Handler:
    """Notes of radcal.io.outputs (a --force into a folder without manifest) as one 'radcal: note:' line."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("radcal: note: %(message)s"))
    return handler


def main(argv: list[str] | None = None) -> int:
    """Console-script entry point: run the app, mapping RadcalError to one line and exit code 2,
    and Ctrl-C (SIGINT) or SIGTERM to one line and exit code 130."""
    import signal

    from radcal.io.outputs import flush_manifests

    args = list(sys.argv[1:] if argv is None else argv)
    notes = logging.getLogger("radcal.io.outputs")
    handler = _note_handler()
    notes.addHandler(handler)
    notes.propagate = False
    SIGNALLED.clear()
    try:
        previous = signal.signal(signal.SIGTERM, on_signal)
        previous_int = signal.signal(signal.SIGINT, on_signal)
    except ValueError:  # not the main thread (an embedding program): leave the signals alone
        previous = previous_int = None
    interrupted = False
    try:
        code = _run(args)
    except KeyboardInterrupt:  # outside typer's invoke (typer turns it into exit code 130 inside)
        code = EXIT_INTERRUPTED
        interrupted = True
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
            signal.signal(signal.SIGINT, previous_int)
        notes.removeHandler(handler)
        notes.propagate = True
        flush_manifests()
        SIGNALLED.clear()  # raise_if_interrupted: a library caller after main() is not interrupted
    if code == EXIT_INTERRUPTED or interrupted:
        _forget_unhandled_interrupt()
        line = INTERRUPTED.get(_command_of(args), "interrupted")
        err_console.print(f"radcal: {line}", markup=False, highlight=False)
    return code


def _run(args: list[str]) -> int:
    try:
        code = app(args=args, prog_name="radcal", standalone_mode=False)  # usage lines name radcal, also under python -m
    except RadcalError as exc:
        if SIGNALLED:  # raised by what the interrupt broke (e.g. an import cut short), not by the input
            return EXIT_INTERRUPTED
        err_console.print(f"radcal: error: {exc}", markup=False, highlight=False, soft_wrap=True)
        return EXIT_USER_ERROR
    except typer.Exit as exc:
        return int(exc.exit_code or 0)
    except typer.Abort:  # end of input at a prompt (radcal has none): not an interrupt
        err_console.print("radcal: aborted", markup=False)
        return 1
    except Exception as exc:
        if _is_click_exception(exc):  # a usage error: unknown command, bad option, missing file
            exc.show()  # type: ignore[attr-defined]
            return EXIT_USER_ERROR
        if SIGNALLED:
            return EXIT_INTERRUPTED
        raise
    # typer returns an exit code (130 for a KeyboardInterrupt) instead of raising in this mode
    return code if isinstance(code, int) else 0


def _is_click_exception(exc: BaseException) -> bool:
    """Usage errors come from click, which newer typer vendors as typer._click."""
    return any(
        cls.__name__ == "ClickException" and cls.__module__.split(".")[-1] == "exceptions"
        for cls in type(exc).__mro__
    )


if __name__ == "__main__":
    sys.exit(main())
