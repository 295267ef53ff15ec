"""What the report is built from (ReportInput, OverlayScene), what it is (Report), and which
configuration it speaks of (choose_primary)."""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from radcal.evaluate import metrics
from radcal.io.jsonio import plain
from radcal.types import LOSS_NAMES, CalibrationProblem, CalibrationResult, FloatArray

SECTION_IDS = (
    "summary", "table-1", "verdict", "fig-6", "fig-7", "fig-8", "fig-9", "fig-10",
    "elevation-pattern", "loss-curves", "overlay", "target-fits", "residuals", "provenance",
)  # fmt: skip

PRIMARY_PREFERENCE = ("energy", "mlp+ray", "mlp", "rep+ray", "rep")
"""Which configuration the verdict and residual table speak of when none is named: `energy`, the
most accurate on the simulator (docs/method.md), then the paper's full method. A result whose
extras say ``{"recommended": True}`` comes first."""

WORST_ROWS = 15


@dataclass
class OverlayScene:
    """A lidar map to draw radar returns on: map points in the scene frame, T_scene_lidar per stop."""

    scene: str
    map_xyz: FloatArray  # (N, 3) in the scene frame
    T_scene_lidar: dict[int, FloatArray]  # stop index -> (4, 4)


@dataclass
class ReportInput:
    """Everything a report is made of. Results keep their order; the paper's four come first in tables."""

    results: dict[str, CalibrationResult]
    problem: CalibrationProblem | None = None
    T_radar_lidar_true: FloatArray | None = None
    primary: str | None = None
    title: str = "radcal calibration report"
    source: str = ""
    notes: list[str] = field(default_factory=list)
    overlay_scene: OverlayScene | None = None
    result_files: dict[str, str] = field(default_factory=dict)
    problem_folder: Path | None = None  # where the problem was read (the report never writes there)


@dataclass
class Report:
    html: str
    tables: dict[str, Any]
    figures: dict[str, bytes]
    csv_text: str

    @property
    def json_text(self) -> str:
        return json.dumps(plain(self.tables), indent=2, allow_nan=True)


# --- tables -----------------------------------------------------------------------------------


def _ordered_names(results: Mapping[str, CalibrationResult]) -> list[str]:
    paper = [n for n in LOSS_NAMES if n in results]
    return paper + [n for n in results if n not in paper]


def choose_primary(results: Mapping[str, CalibrationResult], primary: str | None = None) -> str:
    """The configuration the verdict speaks of: the named one, a 'recommended' one, else by PRIMARY_PREFERENCE."""
    if primary is not None:
        if primary not in results:
            raise KeyError(f"configuration {primary!r} is not among the results ({', '.join(results)})")
        return primary
    for name, res in results.items():
        if res.extras.get("recommended"):
            return name
    for name in PRIMARY_PREFERENCE:
        if name in results:
            return name
    return next(iter(results))


def _initial_T(inp: ReportInput) -> FloatArray:
    if inp.results:
        return np.asarray(next(iter(inp.results.values())).T_radar_lidar_initial, dtype=float)
    assert inp.problem is not None
    return np.asarray(inp.problem.T_radar_lidar_initial, dtype=float)


def _std_of(result: CalibrationResult) -> tuple[FloatArray | None, FloatArray | None, FloatArray | None, str]:
    """(std, ci95_low, ci95_high, source) of a result: its Uncertainty, else its Monte Carlo runs."""
    if result.uncertainty is not None:
        u = result.uncertainty
        return np.asarray(u.std, float), np.asarray(u.ci95_low, float), np.asarray(u.ci95_high, float), u.source
    if result.monte_carlo is not None and len(result.monte_carlo) > 1:
        s = metrics.monte_carlo_spread(result.monte_carlo)
        return s["std"], s["ci95_low"], s["ci95_high"], "monte_carlo (from runs)"
    return None, None, None, ""
