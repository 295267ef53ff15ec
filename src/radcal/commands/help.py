"""How radcal's help reads: metavars a person reads (FILE, DIR, N), choices as choices, flags without
a type, usage lines in one style, and examples under every command.

typer's rich help prints the Python type of every parameter (`<bool>`, `<path>`, `<list[str]>`,
`<int range> [x>=0]`); these classes replace it with the parameter's metavar, and every command
made through RadcalApp.command gets them.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import typer
from typer.core import TyperCommand, TyperGroup

try:
    from typer._click.exceptions import UsageError
except ImportError:  # a typer that uses click itself
    from click.exceptions import UsageError  # type: ignore[assignment]

# The fallback metavar by typer's type label, for a parameter declared without one.
_CHOICES_WIDTH = 16  # wider choices go into the help text, so the column never breaks one mid-word
_FALLBACK_METAVAR = {"path": "PATH", "int": "N", "float": "NUMBER", "str": "TEXT", "text": "TEXT"}


def examples(*lines: str) -> str:
    """An epilog of example command lines (`# comment` after two spaces is kept on the line)."""
    body = "\n\n".join(f"  $ {line}" for line in lines)
    return f"Examples:\n\n{body}"


def _readable_metavar(param: Any, ctx: Any) -> str:
    """FILE / DIR / N / a|b|c for a parameter that has none; '' for a flag (it takes no value)."""
    if getattr(param, "is_flag", False):
        return ""
    desc = getattr(param, "type_descriptor", None)
    if desc is not None and desc.is_choice:
        choices = [str(getattr(c, "value", c)) for c in desc.choices or ()]
        if len("|".join(choices)) <= _CHOICES_WIDTH:
            return "|".join(choices)
        param.help = f"{param.help or ''} One of: {', '.join(choices)}.".strip()  # too wide for the column
        return (param.name or "value").upper()
    label = param.display_type(ctx).strip("<>").split()[0]
    label = label.removeprefix("list[").removesuffix("]")
    return _FALLBACK_METAVAR.get(label, label.upper())


class _ReadableParams:
    """Sets a readable metavar on every parameter (and on --help) before help or usage is drawn."""

    def get_params(self, ctx: Any) -> list[Any]:
        params = super().get_params(ctx)  # type: ignore[misc]
        for param in params:
            if param.metavar is None and param.param_type_name == "option":
                param.metavar = _readable_metavar(param, ctx)
            if param.param_type_name == "argument":  # its name column already is its metavar
                param.display_type_rich = lambda ctx: None
            if hasattr(param, "min"):  # the range is said in the help text, not as `[x>=0]`
                param._get_number_range_help_str = lambda: None
        return params

    def parse_args(self, ctx: Any, args: list[str]) -> list[str]:
        """A usage error (bad choice, missing option) is one line that points to --help."""
        try:
            return super().parse_args(ctx, args)  # type: ignore[misc]
        except UsageError as exc:
            if exc.ctx is not None:
                exc.message = f"{exc.message.replace('Value error, ', '')} (see '{ctx.command_path} --help')"
                exc.ctx = None  # show() would print the usage line and a hint above the error
            raise

    def collect_usage_pieces(self, ctx: Any) -> list[str]:
        """`[OPTIONS] PROBLEM`, `[OPTIONS] BAG...`: arguments upper case, optional ones in brackets."""
        pieces = [self.options_metavar] if self.options_metavar else []  # type: ignore[attr-defined]
        for param in self.get_params(ctx):
            if param.param_type_name != "argument":
                continue
            name = (param.metavar or param.name).upper()
            name += "..." if param.nargs != 1 else ""
            pieces.append(name if param.required else f"[{name}]")
        return pieces


class RadcalCommand(_ReadableParams, TyperCommand):
    pass


class RadcalGroup(_ReadableParams, TyperGroup):
    def collect_usage_pieces(self, ctx: Any) -> list[str]:
        return [*super().collect_usage_pieces(ctx), self.subcommand_metavar]


class RadcalApp(typer.Typer):
    """typer.Typer whose commands are RadcalCommands and whose help shows defaults."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(cls=RadcalGroup, **kwargs)

    def command(self, name: str | None = None, **kwargs: Any) -> Callable[[Callable[..., Any]], Callable[..., Any]]:  # type: ignore[override]  # forwards every keyword
        kwargs.setdefault("cls", RadcalCommand)
        return super().command(name, **kwargs)
