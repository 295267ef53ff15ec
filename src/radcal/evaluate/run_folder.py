"""Gather what a report needs from a run folder: every result.json under it, the problem, ground truth.

A run folder is what `radcal run` (radcal.pipeline), `radcal calibrate` or `radcal demo` wrote.
Rather than hard-wire one layout, the loader looks for the artefacts by name (a few levels deep),
so the report works on a pipeline run, on a bare `radcal calibrate --out DIR`, and on a demo:

- ``**/result.json``: one CalibrationResult each (its ``loss`` names the configuration), or a
  mapping ``{"results": {name: result, ...}}`` of several;
- ``**/problem.yaml``: the problem (problem format v1) the results were computed on;
- ground truth: the problem's ``ground_truth`` entry, else a ``ground_truth.yaml`` in the run
  folder or in the dataset that a ``run.yaml``/``run.json`` names as ``dataset``.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from radcal.errors import PipelineError, RadcalError
from radcal.evaluate.report import OverlayScene, ReportInput
from radcal.io.result import result_to_dict  # noqa: F401  (the one writer; radcal.pipeline imports it from here)
from radcal.geometry import transform_from_xyz_rpy
from radcal.types import CalibrationProblem, CalibrationResult, Uncertainty

MAX_DEPTH = 4


def _find(run_dir: Path, name: str) -> list[Path]:
    """Files called `name` under run_dir, at most MAX_DEPTH deep, shallowest first, hidden folders skipped."""
    found = []
    for path in run_dir.rglob(name):
        rel = path.relative_to(run_dir)
        if len(rel.parts) <= MAX_DEPTH and not any(p.startswith(".") for p in rel.parts):
            found.append(path)
    return sorted(found, key=lambda p: (len(p.relative_to(run_dir).parts), str(p)))


def _matrix(value: Any, what: str, path: Path) -> np.ndarray:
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
    from radcal.types import PARAMETER_NAMES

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
            T_radar_lidar=_matrix(d["T_radar_lidar"], "T_radar_lidar", path),
            T_radar_lidar_initial=_matrix(d["T_radar_lidar_initial"], "T_radar_lidar_initial", path),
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


def load_results(run_dir: Path) -> tuple[dict[str, CalibrationResult], dict[str, str]]:
    """Every result under run_dir by configuration name.

    A name seen twice keeps the file with Monte Carlo runs, else the shallower one (a pipeline's
    calibrate/result.json beside a demo's fuller run of the same configuration).
    """
    results: dict[str, CalibrationResult] = {}
    files: dict[str, str] = {}
    for path in _find(run_dir, "result.json"):
        for name, res in read_results_json(path).items():
            if name not in results or (results[name].monte_carlo is None and res.monte_carlo is not None):
                results[name] = res
                files[name] = str(path.relative_to(run_dir))
    return results, files


def load_overlay_scene(run_dir: Path, problem: CalibrationProblem | None) -> OverlayScene | None:
    """The lidar map of the scene with the most observations, from a pipeline's map/maps.json and <scene>.npy."""
    maps = _find(run_dir, "maps.json")
    if not maps or problem is None or problem.num_observations == 0:
        return None
    folder = maps[0].parent
    try:
        doc = json.loads(maps[0].read_text(encoding="utf-8"))
        scenes, counts = np.unique(np.asarray(problem.scene), return_counts=True)
        for scene in scenes[np.argsort(-counts, kind="stable")]:
            d = doc.get(str(scene))
            if d is None or not (folder / f"{scene}.npy").is_file():
                continue
            T = np.asarray(d["T_scene_lidar"], dtype=float).reshape(-1, 4, 4)
            points = np.load(folder / f"{scene}.npy")
            return OverlayScene(scene=str(scene), map_xyz=np.asarray(points, dtype=float)[:, :3],
                                T_scene_lidar={int(i): T[k] for k, i in enumerate(d["stop_index"])})
    except (OSError, ValueError, KeyError, TypeError) as exc:  # the overlay is a picture: draw it without the map
        import logging

        logging.getLogger(__name__).warning("%s: lidar map not usable for the overlay (%s)", maps[0], exc)
    return None


def _ground_truth_from_yaml(path: Path) -> np.ndarray | None:
    from radcal.config import read_yaml

    doc = read_yaml(path)
    if isinstance(doc, Mapping) and "T_radar_lidar" in doc:
        return _matrix(doc["T_radar_lidar"], "T_radar_lidar", path)
    return None


def _dataset_of_run(run_dir: Path) -> Path | None:
    from radcal.config import read_yaml

    for name in ("run.yaml", "run.json", "manifest.yaml", "manifest.json"):
        path = run_dir / name
        if path.is_file():
            doc = json.loads(path.read_text()) if name.endswith(".json") else read_yaml(path)
            if isinstance(doc, Mapping) and doc.get("dataset"):
                ds = Path(str(doc["dataset"]))
                return ds if ds.is_absolute() else (run_dir / ds)
    return None


def load_run(run_dir: str | Path, *, title: str = "radcal calibration report", primary: str | None = None) -> ReportInput:
    """A ReportInput from a run folder; a folder without any result.json is a PipelineError naming it."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise PipelineError("run folder not found", run_dir)
    results, files = load_results(run_dir)
    if not results:
        raise PipelineError("no result.json in this run folder: run `radcal calibrate` or `radcal run` first", run_dir)
    problem: CalibrationProblem | None = None
    notes: list[str] = []
    problems = _find(run_dir, "problem.yaml")
    if problems:
        from radcal.io.problem import read_problem

        problem = read_problem(problems[0].parent)
        notes.append(f"problem: {problems[0].parent.relative_to(run_dir) or '.'} "
                     f"({problem.num_observations} observations, "
                     f"{0 if problem.sample_energy is None else len(problem.sample_energy)} energy samples)")
    else:
        notes.append("no problem folder in this run: figures that need the observations are not available")
    truth = None if problem is None else problem.T_radar_lidar_true
    if truth is None:
        candidates = [run_dir / "ground_truth.yaml"]
        ds = _dataset_of_run(run_dir)
        if ds is not None:
            candidates.append(ds / "ground_truth.yaml")
        for c in candidates:
            if c.is_file():
                truth = _ground_truth_from_yaml(c)
                if truth is not None:
                    notes.append(f"ground truth from {c}")
                    break
    overlay = load_overlay_scene(run_dir, problem)
    return ReportInput(results=results, problem=problem, T_radar_lidar_true=truth, primary=primary,
                       title=title, source=str(run_dir), notes=notes, result_files=files, overlay_scene=overlay)

