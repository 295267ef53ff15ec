"""The fixed sets of values CLI options take, as Enums: typer shows them as choices, completes them,
and rejects a wrong one (exit 2, one line) before any data is read.

They are spelt out here rather than imported so that `radcal --help` stays fast (the library's
tuples pull numpy in); tests/test_cli.py checks that each equals the library's own tuple.
"""

from __future__ import annotations

from enum import Enum


class Loss(str, Enum):
    rep = "rep"
    mlp = "mlp"
    mlp_ray = "mlp+ray"
    rep_ray = "rep+ray"
    energy = "energy"


class Preset(str, Enum):
    quick = "quick"
    paper = "paper"


class Stage(str, Enum):
    stops = "stops"
    map = "map"
    targets = "targets"
    radar = "radar"
    calibrate = "calibrate"
    evaluate = "evaluate"


class Layout(str, Enum):
    oxford = "oxford"
    radiate = "radiate"


class DemoPath(str, Enum):
    auto = "auto"
    full = "full"
    problem = "problem"


class Parent(str, Enum):
    radar = "radar"
    lidar = "lidar"


class AzimuthDirection(str, Enum):
    cw = "cw"
    ccw = "ccw"


class DatasetKind(str, Enum):
    boreas = "boreas"
    oxford = "oxford"
    radiate = "radiate"
    ouster = "ouster"


class OxfordLidar(str, Enum):
    velodyne_left = "velodyne_left"
    velodyne_right = "velodyne_right"


class ConfigSection(str, Enum):
    stops = "stops"
    map = "map"
    targets = "targets"
    radar = "radar"
    calib = "calib"
    monte_carlo = "monte_carlo"
    report = "report"


def value(choice: Enum | None) -> str | None:
    """The string an Enum option stands for (None stays None)."""
    return None if choice is None else str(choice.value)
