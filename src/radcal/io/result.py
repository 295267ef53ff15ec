"""result.json: a CalibrationResult as JSON (field names as in radcal.types), written atomically
and read back (result_to_dict and result_from_dict are each other's inverse; docs/formats.md).

Beside the fields of CalibrationResult it carries `parameters` by name (degrees and metres) and
`uncertainties` (curvature and, when run, Monte Carlo) so that a reader needs nothing else.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from radcal.errors import RadcalError
from radcal.geometry import transform_from_xyz_rpy
from radcal.io.atomic import write_text_atomic
from radcal.io.jsonio import plain, uncertainty_to_dict
from radcal.types import PARAMETER_NAMES, CalibrationResult, Uncertainty

__all__ = ["RESULT_FORMAT", "plain", "uncertainty_to_dict", "result_to_dict", "result_from_dict",
           "write_result", "read_result", "read_results_json", "matrix_from_json", "problem_folder_entry",
           "problem_folder_of"]

RESULT_FORMAT = "radcal-result/1"


def problem_folder_entry(problem_dir: str | Path, folder: str | Path) -> dict[str, str]:
    """result.json's "problem_folder": the problem folder relative to the result's folder where the two
    share a root (so the pair can move together), and absolute (a fallback when only the result moved)."""
    import os

    problem_abs, folder_abs = Path(problem_dir).resolve(), Path(folder).resolve()
    try:
        rel = os.path.relpath(problem_abs, folder_abs)
    except ValueError:  # another drive (Windows): no relative path
        rel = str(problem_abs)
    return {"path": Path(rel).as_posix(), "absolute": str(problem_abs)}


def problem_folder_of(doc: Mapping[str, Any], result_path: Path) -> Path | None:
    """The problem folder a result.json records, resolved against its own folder: the relative path
    if it still leads to a problem.yaml, else the absolute one if that does, else the relative one."""
    entry = doc.get("problem_folder")
    if isinstance(entry, str):
        entry = {"path": entry}
    if not isinstance(entry, Mapping) or not entry.get("path"):
        return None
    rel = Path(str(entry["path"]))
    candidates = [rel if rel.is_absolute() else result_path.parent / rel]
    if entry.get("absolute"):
        candidates.append(Path(str(entry["absolute"])))
    return next((c for c in candidates if (c / "problem.yaml").is_file()), candidates[0])


def result_to_dict(result: CalibrationResult, problem_dir: str | Path | None = None,
                   folder: str | Path | None = None) -> dict[str, object]:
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
        "problem_folder": None if problem_dir is None else problem_folder_entry(problem_dir, folder or "."),
    })


def write_result(result: CalibrationResult, folder: str | Path, *, exports: bool = True, force: bool = True,
                 problem_dir: str | Path | None = None) -> Path:
    """folder/result.json (atomically), and the exports of radcal.io.exports beside it; `problem_dir`
    (the problem the result was computed on) is recorded for `radcal report`."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    doc = result_to_dict(result, problem_dir, folder)
    path = write_text_atomic(folder / "result.json", json.dumps(doc, indent=1) + "\n")
    if exports:
        from radcal.io.exports import write_exports

        write_exports(result, folder, uncertainty=result.uncertainty, force=force)
    return path


def matrix_from_json(value: object, what: str, path: Path) -> np.ndarray:
    if isinstance(value, Mapping) and "xyz_m" in value and "rpy_deg" in value:
        return transform_from_xyz_rpy(value["xyz_m"], value["rpy_deg"])
    T = np.asarray(value, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise RadcalError(f"'{what}' is not a finite 4x4 matrix or {{xyz_m, rpy_deg}}", path)
    return T


def _array(value: Any, dtype: Any = float) -> np.ndarray:
    return np.asarray([] if value is None else value, dtype=dtype)


def _by_parameter(value: Any) -> np.ndarray:
    """A 6-vector given as a list or as a mapping by parameter name."""
    if isinstance(value, Mapping):
        return np.array([float(value[n]) for n in PARAMETER_NAMES])
    return _array(value)


def _uncertainty(u: Mapping[str, Any] | None) -> Uncertainty | None:
    if not u:
        return None
    cov = u.get("covariance")
    return Uncertainty(
        std=_by_parameter(u["std"]), ci95_low=_by_parameter(u["ci95_low"]),
        ci95_high=_by_parameter(u["ci95_high"]), source=str(u.get("source", "")),
        covariance=None if cov is None else _array(cov),
        poorly_constrained=tuple(u.get("poorly_constrained", ())),
    )


def result_from_dict(d: Mapping[str, Any], path: Path) -> CalibrationResult:
    """A CalibrationResult from result.json as radcal.io.result writes it (field names as in radcal.types)."""
    try:
        uncertainty = _uncertainty(d.get("uncertainty"))
        extras = dict(d.get("extras") or {})
        if d.get("uncertainties"):  # every estimate (curvature, Monte Carlo), as calibrate() keeps them
            extras["uncertainties"] = {str(k): _uncertainty(v) for k, v in d["uncertainties"].items() if v}
        residuals = d.get("residuals", {})
        mc = d.get("monte_carlo")
        if isinstance(mc, Mapping):
            mc = mc.get("runs", mc.get("parameters"))
        return CalibrationResult(
            loss=str(d["loss"]),
            T_radar_lidar=matrix_from_json(d["T_radar_lidar"], "T_radar_lidar", path),
            T_radar_lidar_initial=matrix_from_json(d["T_radar_lidar_initial"], "T_radar_lidar_initial", path),
            # NaN is written as null (a fallback's missing energy noise, say), and read back as NaN
            final_losses={str(k): float("nan") if v is None else float(v) for k, v in (d.get("final_losses") or {}).items()},
            loss_curves={str(k): _array(v) for k, v in (d.get("loss_curves") or {}).items()},
            residual_range_m=_array(d.get("residual_range_m", residuals.get("range_m"))),
            residual_azimuth_rad=_array(d.get("residual_azimuth_rad", residuals.get("azimuth_rad"))),
            obs_id=_array(d.get("obs_id", residuals.get("obs_id")), np.int64),
            iterations=int(d.get("iterations", 0)),
            converged=bool(d.get("converged", False)),
            elapsed_s=float(d.get("elapsed_s", float("nan")) or float("nan")),
            uncertainty=uncertainty,
            monte_carlo=None if mc is None or len(mc) == 0 else _array(mc).reshape(-1, 6),
            warnings=tuple(d.get("warnings", ())),
            extras=extras,
        )
    except (KeyError, TypeError, ValueError) as exc:
        what = f"missing key {exc}" if isinstance(exc, KeyError) else str(exc)
        raise RadcalError(f"not a radcal result ({what})", path) from None


def read_results_json(path: Path) -> dict[str, CalibrationResult]:
    """The result(s) of one result.json: a single result, or ``{"results": {name: result}}``."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RadcalError(f"cannot read result ({exc.__class__.__name__}: {exc})", path) from None
    if isinstance(doc, Mapping) and isinstance(doc.get("results"), Mapping):
        return {str(k): result_from_dict(v, path) for k, v in doc["results"].items()}
    if not isinstance(doc, Mapping):
        raise RadcalError("not a radcal result (expected a JSON object)", path)
    res = result_from_dict(doc, path)
    return {res.loss: res}


def read_result(path: str | Path) -> dict[str, CalibrationResult]:
    """{loss: CalibrationResult} of a result.json (one result, or several under "results")."""
    return read_results_json(Path(path))
