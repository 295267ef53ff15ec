"""The report's tables: Table I, reprojection statistics, the worst observations, the rejected ones."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from radcal.evaluate import metrics
from radcal.evaluate.report_input import (
    WORST_ROWS,
    ReportInput,
    _initial_T,
    _ordered_names,
    _std_of,
)
from radcal.types import PARAMETER_NAMES, Uncertainty


def table_one(inp: ReportInput) -> dict[str, list[dict[str, Any]]]:
    """The paper's Table I and its companions: values, errors against truth, uncertainty."""
    names = _ordered_names(inp.results)
    values = [{"config": "initial", **_param_dict(metrics.parameters_of(_initial_T(inp)))}]
    for n in names:
        values.append({"config": n, **_param_dict(metrics.parameters_of(inp.results[n].T_radar_lidar))})
    errors: list[dict[str, Any]] = []
    if inp.T_radar_lidar_true is not None:
        values.append({"config": "ground truth", **_param_dict(metrics.parameters_of(inp.T_radar_lidar_true))})
        rows = [("initial", _initial_T(inp))] + [(n, inp.results[n].T_radar_lidar) for n in names]
        for n, T in rows:
            e = metrics.parameter_errors(T, inp.T_radar_lidar_true)
            errors.append({"config": n, **_param_dict(e.per_axis),
                           "rotation_deg": e.rotation_deg, "translation_cm": e.translation_cm})
    uncertainty = []
    for n in names:
        std, lo, hi, source = _std_of(inp.results[n])
        if std is None:
            continue
        poorly = set(inp.results[n].uncertainty.poorly_constrained) if inp.results[n].uncertainty else set()  # type: ignore[union-attr]  # checked in the same line
        uncertainty.append({"config": n, "source": source, **_param_dict(std),
                            "ci95_low": _param_dict(lo), "ci95_high": _param_dict(hi),  # type: ignore[arg-type]  # lo and hi are set where std is
                            "poorly_constrained": sorted(poorly)})
        # the other estimates the result keeps (curvature beside Monte Carlo), so they can be compared
        for key, other in (inp.results[n].extras.get("uncertainties") or {}).items():
            if not isinstance(other, Uncertainty) or other.source == source:
                continue
            uncertainty.append({"config": f"{n} ({other.source or key})", "source": other.source or key,
                                **_param_dict(other.std), "ci95_low": _param_dict(other.ci95_low),
                                "ci95_high": _param_dict(other.ci95_high),
                                "poorly_constrained": sorted(other.poorly_constrained)})
    return {"values": values, "errors": errors, "uncertainty": uncertainty}


def _param_dict(v: Sequence[float] | np.ndarray) -> dict[str, float]:
    return {n: float(x) for n, x in zip(PARAMETER_NAMES, np.asarray(v, dtype=float))}


def reprojection_table(inp: ReportInput) -> list[dict[str, Any]]:
    """Per configuration: reprojection error statistics (cm) and the Fig. 7 counts outside the bounds."""
    if inp.problem is None:
        return []
    rows = []
    entries = [("initial", _initial_T(inp), None)] + [
        (n, inp.results[n].T_radar_lidar, inp.results[n]) for n in _ordered_names(inp.results)
    ]
    for name, T, res in entries:
        if res is not None and len(res.obs_id):
            err = metrics.result_reprojection_error_m(res, inp.problem)
        else:
            err = metrics.reprojection(inp.problem, T).error_m
        stats = metrics.error_stats(err * 100.0)
        check = metrics.elevation_check(inp.problem, T)
        rows.append({"config": name, **{f"{k}_cm" if k != "count" else k: v for k, v in stats.as_dict().items()},
                     "outside_ray_bound": check.count_outside_ray, "outside_beam_bound": check.count_outside_beam})
    return rows


def residual_table(inp: ReportInput, name: str, limit: int = WORST_ROWS) -> list[dict[str, Any]]:
    """The observations of configuration `name` ranked by reprojection error, worst first.

    `robust_z` is the error over 1.4826 times the median absolute deviation of all errors: above
    3.5 the observation is an outlier worth checking (a wrong association, a moved target).
    """
    res = inp.results[name]
    if inp.problem is None or len(res.obs_id) == 0:
        return []
    rows = metrics.rows_of(inp.problem, res.obs_id)
    err = metrics.result_reprojection_error_m(res, inp.problem)
    mad = 1.4826 * float(np.median(np.abs(err - np.median(err))))
    z = (err - np.median(err)) / mad if mad > 0 else np.zeros_like(err)
    check = metrics.elevation_check(inp.problem, res.T_radar_lidar)
    order = np.argsort(-err, kind="stable")[:limit]
    rejected = {int(r["obs_id"]) for r in rejected_table(inp, name)}
    out: list[dict[str, Any]] = []
    for j in order:
        k = int(rows[j])
        out.append({
            "rank": len(out) + 1,
            "obs_id": int(res.obs_id[j]),
            "scene": inp.problem.scene[k],
            "stop": int(inp.problem.stop[k]),
            "target": int(inp.problem.target[k]),
            "range_m": float(inp.problem.radar_range_m[k]),
            "azimuth_deg": float(np.degrees(inp.problem.radar_azimuth_rad[k])),
            "range_residual_cm": float(res.residual_range_m[j]) * 100.0,
            "azimuth_residual_deg": float(np.degrees(res.residual_azimuth_rad[j])),
            "error_cm": float(err[j]) * 100.0,
            "elevation_deg": float(check.elevation_deg[k]),
            "outside_beam_bound": bool(check.outside_beam[k]),
            "robust_z": float(z[j]),
            "rejected": int(res.obs_id[j]) in rejected,
        })
    return out


def rejected_table(inp: ReportInput, name: str) -> list[dict[str, Any]]:
    """The observations configuration `name` left out as outliers (its extras["rejected_observations"],
    radcal.calib.outliers), each with the reason."""
    rows = inp.results[name].extras.get("rejected_observations") or []
    return [{"obs_id": int(r["obs_id"]), "scene": str(r.get("scene", "")), "stop": int(r.get("stop", -1)),
             "target": int(r.get("target", -1)), "robust_z": float(r.get("robust_z", float("nan"))),
             "reason": str(r.get("reason", ""))} for r in rows]
