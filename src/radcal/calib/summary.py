"""summary.json of `radcal calibrate --all-losses`: one line per configuration, beside its folder."""

from __future__ import annotations

import json
from pathlib import Path

from radcal.io.atomic import write_text_atomic
from radcal.io.result import plain
from radcal.types import PARAMETER_NAMES, CalibrationResult

SUMMARY_FORMAT = "radcal-calibrate-summary/1"


def result_folder_name(loss: str) -> str:
    """The sub-folder of one configuration's result ("mlp+ray" -> "mlp_ray")."""
    return loss.replace("+", "_")


def write_calibration_summary(out: Path, problem_dir: Path, results: dict[str, CalibrationResult]) -> Path:
    """Write out/summary.json (atomically): per configuration its folder, parameters (deg, m),
    whether it converged and how long it took. Returns its path."""
    summary = {"format": SUMMARY_FORMAT, "problem": str(problem_dir),
               "results": {n: {"folder": result_folder_name(n), "parameters": dict(zip(PARAMETER_NAMES, r.parameters)),
                               "converged": r.converged, "elapsed_s": r.elapsed_s} for n, r in results.items()}}
    path = Path(out) / "summary.json"
    write_text_atomic(path, json.dumps(plain(summary), indent=1) + "\n")
    return path
