"""The one JSON (and YAML) sanitiser of radcal, and the JSON reading and writing of its artefacts."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from radcal.errors import PipelineError
from radcal.io.atomic import write_text_atomic
from radcal.types import PARAMETER_NAMES, Uncertainty


def plain(value: Any, *, nonfinite_as_none: bool = True) -> Any:
    """JSON-safe builtins: arrays to lists, numpy scalars to Python ones, dataclasses to dicts
    (an Uncertainty by parameter name), paths to strings, NaN/inf to None.

    nonfinite_as_none=False keeps NaN/inf as floats (YAML writes them as .nan / .inf).
    """
    if isinstance(value, Uncertainty):
        return uncertainty_to_dict(value)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: plain(getattr(value, f.name), nonfinite_as_none=nonfinite_as_none) for f in dataclasses.fields(value)}
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, dict):
        return {str(k): plain(v, nonfinite_as_none=nonfinite_as_none) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v, nonfinite_as_none=nonfinite_as_none) for v in value]
    if isinstance(value, np.ndarray):
        return plain(value.tolist(), nonfinite_as_none=nonfinite_as_none)
    if isinstance(value, np.generic):
        return plain(value.item(), nonfinite_as_none=nonfinite_as_none)
    if nonfinite_as_none and isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def uncertainty_to_dict(u: Uncertainty) -> dict[str, object]:
    """An Uncertainty as result.json holds it: each 6-vector by parameter name."""
    return plain({
        "source": u.source,
        "std": dict(zip(PARAMETER_NAMES, u.std)),
        "ci95_low": dict(zip(PARAMETER_NAMES, u.ci95_low)),
        "ci95_high": dict(zip(PARAMETER_NAMES, u.ci95_high)),
        "covariance": u.covariance,
        "poorly_constrained": list(u.poorly_constrained),
        "units": "deg for roll, pitch, yaw; m for x, y, z",
    })  # fmt: skip


def dump_json(path: Path, doc: object) -> None:
    """An artefact's JSON (indent 1, no trailing newline), atomically."""
    write_text_atomic(path, json.dumps(doc, indent=1))


def load_json(path: Path) -> Any:
    """An artefact's JSON; an unreadable one is a PipelineError naming it (re-run the stage)."""
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise PipelineError(f"cannot read artefact ({exc.__class__.__name__}: {exc}); re-run with --from", path) from None
