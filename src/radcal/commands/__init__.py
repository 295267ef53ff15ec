"""CLI commands, one module each, so that work on one command never touches another's file.

A module defines `register(app)` that adds its command(s) to the typer app. Add the module's
name to COMMAND_MODULES to make it appear in `radcal --help`. help.py (how help reads), choices.py
(the options' fixed values) and outputs.py (frames, --json) are shared by the commands.
"""

from __future__ import annotations

import importlib

import typer

COMMAND_MODULES: tuple[str, ...] = (
    "report",
    "demo",
    "inspect",
    "simulate",
    "import_bag",
    "run",
    "calibrate",
    "export",
    "config",
    "targets",  # check-targets
    # "inspect", "simulate", "calibrate", ... : one line per command module
)


def register(app: typer.Typer) -> None:
    for name in COMMAND_MODULES:
        module = importlib.import_module(f"radcal.commands.{name}")
        module.register(app)
