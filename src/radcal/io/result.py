"""result.json: a CalibrationResult as JSON (field names as in radcal.types), written atomically.

Beside the fields of CalibrationResult it carries `parameters` by name (degrees and metres) and
`uncertainties` (curvature and, when run, Monte Carlo) so that a reader needs nothing else.
radcal.evaluate.run_folder reads it back (read_result below delegates to it).
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from radcal.io.atomic import write_text_atomic
from radcal.types import PARAMETER_NAMES, CalibrationResult, Uncertainty

RESULT_FORMAT = "radcal-result/1"


def plain(value: Any) -> Any:
    """JSON-safe builtins: arrays to lists, NaN/inf to None, dataclasses (Uncertainty) to dicts."""
    if isinstance(value, Uncertainty):
        return uncertainty_to_dict(value)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return plain(dataclasses.asdict(value))
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, np.generic):
        return plain(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def uncertainty_to_dict(u: Uncertainty) -> dict[str, Any]:
    return plain({
        "source": u.source,
        "std": dict(zip(PARAMETER_NAMES, u.std)),
        "ci95_low": dict(zip(PARAMETER_NAMES, u.ci95_low)),
        "ci95_high": dict(zip(PARAMETER_NAMES, u.ci95_high)),
        "covariance": u.covariance,
        "poorly_constrained": list(u.poorly_constrained),
        "units": "deg for roll, pitch, yaw; m for x, y, z",
    })


def result_to_dict(result: CalibrationResult) -> dict[str, Any]:
    extras = dict(result.extras)
    uncertainties = extras.pop("uncertainties", {})
    mc = extras.pop("monte_carlo_info", None)
    return plain({
        "format": RESULT_FORMAT,
        "loss": result.loss,
        "parameters": dict(zip(PARAMETER_NAMES, result.parameters)),
        "T_radar_lidar": result.T_radar_lidar,
        "T_radar_lidar_initial": result.T_radar_lidar_initial,
        "iterations": result.iterations,
        "converged": result.converged,
        "elapsed_s": result.elapsed_s,
        "final_losses": result.final_losses,
        "uncertainty": None if result.uncertainty is None else uncertainty_to_dict(result.uncertainty),
        "uncertainties": {k: uncertainty_to_dict(v) for k, v in uncertainties.items()},
        "warnings": list(result.warnings),
        "obs_id": result.obs_id,
        "residual_range_m": result.residual_range_m,
        "residual_azimuth_rad": result.residual_azimuth_rad,
        "monte_carlo": None if result.monte_carlo is None else {"runs": result.monte_carlo, **(mc or {})},
        "loss_curves": result.loss_curves,
        "extras": extras,
    })


def write_result(result: CalibrationResult, folder: str | Path, *, exports: bool = True, force: bool = True) -> Path:
    """folder/result.json (atomically), and the exports of radcal.io.exports beside it."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = write_text_atomic(folder / "result.json", json.dumps(result_to_dict(result), indent=1) + "\n")
    if exports:
        from radcal.io.exports import write_exports

        write_exports(result, folder, uncertainty=result.uncertainty, force=force)
    return path


def read_result(path: str | Path) -> dict[str, CalibrationResult]:
    """{loss: CalibrationResult} of a result.json (see radcal.evaluate.run_folder)."""
    from radcal.evaluate.run_folder import read_results_json

    return read_results_json(Path(path))
