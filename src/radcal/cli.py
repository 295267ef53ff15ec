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


def main(argv: list[str] | None = None) -> int:
    """Console-script entry point: run the app, mapping RadcalError to one line and exit code 2."""
    try:
        app(args=argv, standalone_mode=False)
    except RadcalError as exc:
        err_console.print(f"radcal: error: {exc}", markup=False, highlight=False, soft_wrap=True)
        return EXIT_USER_ERROR
    except typer.Exit as exc:
        return int(exc.exit_code or 0)
    except typer.Abort:
        err_console.print("radcal: aborted", markup=False)
        return 130
    except KeyboardInterrupt:
        err_console.print("radcal: interrupted; finished stages are saved, run again to resume", markup=False)
        return 130
    except Exception as exc:
        if _is_click_exception(exc):  # a usage error: unknown command, bad option, missing file
            exc.show()  # type: ignore[attr-defined]
            return EXIT_USER_ERROR
        raise
    return 0


def _is_click_exception(exc: BaseException) -> bool:
    """Usage errors come from click, which newer typer vendors as typer._click."""
    return any(
        cls.__name__ == "ClickException" and cls.__module__.split(".")[-1] == "exceptions"
        for cls in type(exc).__mro__
    )


if __name__ == "__main__":
    sys.exit(main())
