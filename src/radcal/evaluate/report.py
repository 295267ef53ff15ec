"""The calibration report: one self-contained HTML page (figures as base64 PNG) plus report.csv and report.json.

`build_report(ReportInput) -> Report` computes every table and figure from the results and the
problem; `write_report(report, html_path)` writes the three files atomically. `load_run(run_dir)`
gathers a ReportInput from a run folder (every result.json under it, its problem, ground truth).

Sections (their HTML ids are SECTION_IDS): summary, Table I (initial guess, every
configuration, ground truth and per-axis errors when known, uncertainty per parameter), the
verdict, Fig. 6 reprojection-error histograms, Fig. 7 elevation against range with both bounds,
Fig. 8 Monte Carlo boxplots, Fig. 9 and 10 (MLP regression, from the result's extras), the radar
elevation pattern the `energy` configuration learnt (against the simulator's true one), loss
curves, the radar-over-lidar overlay, and the per-observation residual ranking.
"""

from __future__ import annotations

import base64
import csv
import datetime as _dt
import html
import io
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from radcal.evaluate import metrics
from radcal.io.atomic import write_text_atomic
from radcal.io.jsonio import plain
from radcal.types import LOSS_NAMES, PARAMETER_NAMES, CalibrationProblem, CalibrationResult, FloatArray, Uncertainty

SECTION_IDS = (
    "summary", "table-1", "verdict", "fig-6", "fig-7", "fig-8", "fig-9", "fig-10",
    "elevation-pattern", "loss-curves", "overlay", "target-fits", "residuals", "provenance",
)  # fmt: skip

PRIMARY_PREFERENCE = ("energy", "mlp+ray", "mlp", "rep+ray", "rep")
"""Which configuration the verdict and residual table speak of when none is named. `energy` (the
calibration core's structured beam model) first: on the simulator's paper problem (seed 0, 275
observations) it was 0.01-0.06 deg and 0.4 cm off the truth where mlp+ray was 0.4-1.7 deg and 6 cm.
Then the paper's full method. A result whose extras say ``{"recommended": True}`` comes first."""

# A parameter whose 1-sigma exceeds the "poor" limit is called poorly constrained; below "good"
# well constrained. The limits are what matters for fusing radar with lidar at 20-50 m: 0.1 deg
# is 3.5-9 cm there, 0.5 deg is 17-44 cm, i.e. a different radar cell.
STD_GOOD = {"deg": 0.1, "m": 0.01}
STD_POOR = {"deg": 0.5, "m": 0.03}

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


# --- verdict ----------------------------------------------------------------------------------


def _unit(i: int) -> str:
    return metrics.PARAMETER_UNITS[i]


def _fmt_std(v: float, unit: str) -> str:
    return f"{v:.3f} deg" if unit == "deg" else f"{v * 100:.2f} cm"


def verdict(inp: ReportInput, name: str) -> dict[str, Any]:
    """Plain-language judgement of configuration `name`: which parameters to trust, what data to collect next."""
    res = inp.results[name]
    std, _, _, source = _std_of(res)
    flagged = set(res.uncertainty.poorly_constrained) if res.uncertainty else set()
    levels: dict[str, str] = {}
    lines: list[str] = []
    if std is None:
        lines.append(f"'{name}' carries no uncertainty (no Monte Carlo, no curvature), so this report cannot say "
                     "how far to trust it; run the Monte Carlo (monte_carlo.runs > 0).")
    else:
        for i, p in enumerate(PARAMETER_NAMES):
            u = _unit(i)
            if p in flagged or not np.isfinite(std[i]) or std[i] > STD_POOR[u]:
                levels[p] = "poor"
            elif std[i] <= STD_GOOD[u]:
                levels[p] = "good"
            else:
                levels[p] = "fair"
        good = [p for p in PARAMETER_NAMES if levels[p] == "good"]
        fair = [p for p in PARAMETER_NAMES if levels[p] == "fair"]
        poor = [p for p in PARAMETER_NAMES if levels[p] == "poor"]

        def listing(ps: list[str]) -> str:
            return ", ".join(f"{p} (1σ {_fmt_std(std[PARAMETER_NAMES.index(p)], _unit(PARAMETER_NAMES.index(p)))})"
                             for p in ps)

        if good:
            lines.append(f"Well constrained: {listing(good)}.")
        if fair:
            lines.append(f"Moderately constrained: {listing(fair)}.")
        if poor:
            lines.append(f"Poorly constrained, do not rely on them: {listing(poor)}.")
        lines.append(f"(Uncertainty from {source}; limits: well below {STD_GOOD['deg']} deg / "
                     f"{STD_GOOD['m'] * 100:.0f} cm, poorly above {STD_POOR['deg']} deg / {STD_POOR['m'] * 100:.0f} cm.)")
    if inp.T_radar_lidar_true is not None:
        e = metrics.parameter_errors(res.T_radar_lidar, inp.T_radar_lidar_true)
        lines.append("Against the ground truth: " + ", ".join(
            f"{p} {v:+.3f} {u}" for p, u, v in zip(PARAMETER_NAMES, metrics.ERROR_UNITS, e.per_axis)) + ".")
    advice = _data_advice(inp, res, levels)
    return {"config": name, "levels": levels, "lines": lines, "advice": advice,
            "warnings": list(res.warnings), "converged": bool(res.converged)}


def _data_advice(inp: ReportInput, res: CalibrationResult, levels: Mapping[str, str]) -> list[str]:
    """What data would tighten the weak parameters, from the geometry the problem actually has."""
    advice: list[str] = []
    if not res.converged:
        advice.append("The optimiser did not report convergence: raise calib.iterations or check the loss curves.")
    prob = inp.problem
    if prob is None:
        return advice
    check = metrics.elevation_check(prob, res.T_radar_lidar)
    rng = check.range_m
    az = np.asarray(prob.radar_azimuth_rad, dtype=float)
    sectors = np.unique(np.floor((az + np.pi) / (np.pi / 4)).astype(int) % 8)
    half_beam = prob.elevation_beamwidth_deg / 2.0
    weak = [p for p, lvl in levels.items() if lvl != "good"]
    if any(p in weak for p in ("roll", "pitch", "z")):
        spread = float(np.ptp(check.elevation_deg)) if len(check.elevation_deg) else 0.0
        near = int(np.sum(rng < 8.0))
        advice.append(
            "Roll, pitch and z live in the radar's missing elevation: range and azimuth barely change with them. "
            f"The target centres span {spread:.2f} deg of elevation against a {prob.elevation_beamwidth_deg:.1f} deg beam, "
            f"and {near} of {len(rng)} observations are closer than 8 m. Collect targets at several heights that step "
            f"through the beam (about ±{half_beam:.1f} deg, i.e. ±{np.tan(np.radians(half_beam)) * 5 * 100:.0f} cm at 5 m), "
            "at close range (3-8 m), all around the robot, and use a configuration that reads the energy (energy, mlp, mlp+ray)."
        )
        if not prob.has_samples:
            advice.append("This problem has no energy samples (samples.csv): without them only reprojection and "
                          "ray-pass losses can run, and roll, pitch and z stay weak.")
    if any(p in weak for p in ("yaw", "x", "y")) or len(sectors) < 6:
        advice.append(
            f"Targets were seen in {len(sectors)} of 8 azimuth sectors (45 deg each) at {rng.min():.1f}-{rng.max():.1f} m: "
            "yaw and x, y are best fixed by targets all around the robot and at a spread of ranges; "
            "add stops that put targets in the empty sectors."
        )
    if len(rng) < 60:
        advice.append(f"Only {len(rng)} observations: the paper used 104; more stops shrink every uncertainty "
                      "roughly as 1/sqrt(n).")
    if check.count_outside_beam:
        advice.append(f"{check.count_outside_beam} of {len(rng)} lidar target centres lie outside even the beam-aware "
                      "elevation bound after calibration: the main beam cannot reach them there, so the radar saw them "
                      "through its elevation sidelobes (close, strong reflectors), or the association or the pitch/roll "
                      "estimate is wrong. The paper's ray-pass loss pulls every one of them towards the radar plane; "
                      "targets placed within the main beam (heights near the radar's at long range) avoid that.")
    return advice


# --- figures ----------------------------------------------------------------------------------


def _figures(inp: ReportInput, primary: str) -> dict[str, bytes]:
    from radcal.evaluate import plots

    names = _ordered_names(inp.results)
    figs: dict[str, bytes] = {}
    init_T = _initial_T(inp)

    # Fig. 6
    fig, ax = plots.new_figure(1, 1, 7.5, 4.2)
    errors: dict[str, np.ndarray] = {}
    if inp.problem is not None:
        errors["initial"] = metrics.reprojection(inp.problem, init_T).error_m
        for n in names:
            r = inp.results[n]
            errors[n] = (metrics.result_reprojection_error_m(r, inp.problem) if len(r.obs_id)
                         else metrics.reprojection(inp.problem, r.T_radar_lidar).error_m)
    plots.plot_reprojection_histograms(ax[0, 0], errors)
    figs["fig-6"] = plots.figure_png(fig)

    # Fig. 7: initial guess and every configuration
    entries = [("initial", init_T)] + [(n, inp.results[n].T_radar_lidar) for n in names]
    ncols = 3 if len(entries) > 4 else 2
    nrows = math.ceil(len(entries) / ncols)
    fig, axes = plots.new_figure(nrows, ncols, 5.2, 3.6)
    for i, (n, T) in enumerate(entries):
        check = metrics.elevation_check(inp.problem, T) if inp.problem is not None else None
        plots.plot_elevation_vs_range(axes.flat[i], check, title=n, legend=i == 0)
    for j in range(len(entries), nrows * ncols):
        axes.flat[j].set_visible(False)
    figs["fig-7"] = plots.figure_png(fig)

    # Fig. 8
    fig, axes = plots.new_figure(2, 3, 4.4, 3.4)
    runs = {n: inp.results[n].monte_carlo for n in names}
    truth = metrics.parameters_of(inp.T_radar_lidar_true) if inp.T_radar_lidar_true is not None else None
    for i, p in enumerate(PARAMETER_NAMES):
        # the initial guess is left out: 6 cm or 3 degrees away, it would squash the boxes flat
        plots.plot_monte_carlo_boxplot(axes.flat[i], runs, p, None if truth is None else float(truth[i]))
    figs["fig-8"] = plots.figure_png(fig)

    # Fig. 9 and 10 from the MLP configurations' extras
    mlp_name = next((n for n in (primary, "mlp+ray", "mlp", *names)
                     if n in inp.results and inp.results[n].extras.get("regression_examples")), None)
    fig, ax = plots.new_figure(1, 1, 8.0, 4.0)
    plots.plot_regression_examples(ax[0, 0], inp.results[mlp_name].extras["regression_examples"] if mlp_name else None)
    if mlp_name:
        ax[0, 0].set_title(ax[0, 0].get_title() + f" [{mlp_name}]", fontsize=10)
    figs["fig-9"] = plots.figure_png(fig)
    err_name = next((n for n in (primary, "mlp+ray", "mlp", *names)
                     if n in inp.results and inp.results[n].extras.get("regression_error")), None)
    fig, ax = plots.new_figure(1, 1, 7.5, 4.0)
    plots.plot_regression_error_histograms(ax[0, 0], inp.results[err_name].extras["regression_error"] if err_name else None,
                                           iterations=inp.results[err_name].extras.get("regression_iterations") if err_name else None)
    if err_name:
        ax[0, 0].set_title(ax[0, 0].get_title() + f" [{err_name}]", fontsize=10)
    figs["fig-10"] = plots.figure_png(fig)

    # the energy configuration's learnt elevation pattern (the true one where the problem is simulated)
    pat_name = next((n for n in (primary, "energy", *names)
                     if n in inp.results and inp.results[n].extras.get("elevation_pattern")), None)
    fig, ax = plots.new_figure(1, 1, 7.5, 4.0)
    plots.plot_elevation_pattern(ax[0, 0], inp.results[pat_name].extras["elevation_pattern"] if pat_name else None,
                                 title=f"Radar elevation pattern: learnt vs true [{pat_name}]" if pat_name else "")
    figs["elevation-pattern"] = plots.figure_png(fig)

    # loss curves
    ncols = 2
    nrows = max(1, math.ceil(len(names) / ncols))
    fig, axes = plots.new_figure(nrows, ncols, 5.4, 3.3)
    for i, n in enumerate(names):
        plots.plot_loss_curves(axes.flat[i], inp.results[n].loss_curves, title=n)
    for j in range(len(names), nrows * ncols):
        axes.flat[j].set_visible(False)
    figs["loss-curves"] = plots.figure_png(fig)

    # overlay: initial guess against the primary configuration
    figs["overlay"] = _overlay_figure(inp, primary, init_T)
    return figs


def overlay_data(inp: ReportInput, T_radar_lidar: FloatArray) -> dict[str, Any]:
    """Radar returns and target centres in one lidar frame (or the scene map's frame) under an extrinsic.

    With a lidar map (OverlayScene) everything of that scene goes into the scene frame through
    each stop's T_scene_lidar. Without one, every observation is drawn in its own stop's lidar
    frame: the sensor is the same rigid rig at every stop, so targets and the returns that hit
    them still line up, which is what the picture must show.
    """
    from radcal.geometry import invert_transform, transform_points

    prob = inp.problem
    assert prob is not None
    T_lidar_radar = invert_transform(T_radar_lidar)
    rows = np.arange(prob.num_observations)
    T_frame_lidar = np.repeat(np.eye(4)[None], prob.num_observations, axis=0)
    lidar_xyz = None
    if inp.overlay_scene is not None:
        sc = inp.overlay_scene
        rows = np.array([k for k in rows if prob.scene[k] == sc.scene and int(prob.stop[k]) in sc.T_scene_lidar],
                        dtype=np.int64)
        for k in rows:
            T_frame_lidar[k] = sc.T_scene_lidar[int(prob.stop[k])]
        lidar_xyz = sc.map_xyz
    centres = np.stack([T_frame_lidar[k] @ prob.T_lidar_target[k][:, 3] for k in rows])[:, :3] if len(rows) else None
    r, a = prob.radar_range_m[rows], prob.radar_azimuth_rad[rows]
    measured = transform_points(T_lidar_radar, np.stack([r * np.cos(a), r * np.sin(a), np.zeros_like(r)], axis=1))
    measured = np.einsum("nij,nj->ni", T_frame_lidar[rows][:, :3, :3], measured) + T_frame_lidar[rows][:, :3, 3]
    if prob.has_samples:
        assert prob.sample_obs_index is not None and prob.sample_xyz_radar is not None
        keep = np.isin(prob.sample_obs_index, rows)
        idx = prob.sample_obs_index[keep]
        pts = transform_points(T_lidar_radar, prob.sample_xyz_radar[keep])
        pts = np.einsum("nij,nj->ni", T_frame_lidar[idx][:, :3, :3], pts) + T_frame_lidar[idx][:, :3, 3]
        energy = np.asarray(prob.sample_energy, dtype=float)[keep]
    else:
        pts, energy = measured, None
    return {"radar_xyz": pts, "radar_energy": energy, "radar_centres": measured, "target_centres": centres,
            "lidar_xyz": lidar_xyz}


def _overlay_figure(inp: ReportInput, primary: str, init_T: FloatArray) -> bytes:
    from radcal.evaluate import plots

    fig, axes = plots.new_figure(2, 2, 6.4, 4.6)
    if inp.problem is None:
        for ax in axes.flat:
            plots.not_available(ax, "Radar over lidar", "no problem (observations) in this run")
        return plots.figure_png(fig)
    frame = f"scene {inp.overlay_scene.scene} map frame" if inp.overlay_scene else "each stop's lidar frame"
    for col, (label, T) in enumerate([("initial guess", init_T), (primary, inp.results[primary].T_radar_lidar)]):
        d = overlay_data(inp, T)
        for row, view in enumerate(("bev", "side")):
            name = "bird's-eye view" if view == "bev" else "side view"
            plots.plot_overlay(axes[row, col], view, d["radar_xyz"], lidar_xyz=d["lidar_xyz"],
                               target_centres=d["target_centres"], circumradius_m=inp.problem.circumradius_m,
                               radar_energy=d["radar_energy"], radar_centres=d["radar_centres"],
                               title=f"{label}: {name} ({frame})")
    # the same limits on both sides, so the two columns compare point for point
    for row in range(2):
        a, b = axes[row, 0], axes[row, 1]
        xl = (min(a.get_xlim()[0], b.get_xlim()[0]), max(a.get_xlim()[1], b.get_xlim()[1]))
        yl = (min(a.get_ylim()[0], b.get_ylim()[0]), max(a.get_ylim()[1], b.get_ylim()[1]))
        for ax in (a, b):
            ax.set_xlim(xl)
            ax.set_ylim(yl)
    return plots.figure_png(fig)


# --- the page ---------------------------------------------------------------------------------

_CSS = """
body{font-family:-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:0 auto;max-width:1250px;padding:16px 28px;color:#222}
h1{margin-bottom:4px} h2{border-bottom:2px solid #e4e4e4;padding-bottom:4px;margin-top:34px}
table{border-collapse:collapse;margin:8px 0 16px;font-size:13px}
th,td{border:1px solid #d5d5d5;padding:3px 8px;text-align:right} th{background:#f3f5f8}
td.name,th.name{text-align:left;font-weight:600}
tr.truth td{background:#fff8e1} tr.initial td{color:#666}
.lvl-good{background:#e5f5e0} .lvl-fair{background:#fff5d6} .lvl-poor{background:#fde0dd}
img.figure{max-width:100%;border:1px solid #eee;margin:6px 0}
.headline{display:flex;gap:14px;flex-wrap:wrap}
.card{border:1px solid #ddd;border-radius:6px;padding:8px 14px;background:#fafbfc;min-width:120px}
.card .v{font-size:20px;font-weight:600} .card .k{font-size:12px;color:#666}
.muted{color:#666;font-size:13px} .warn{color:#a33}
ul.verdict li{margin:4px 0}
"""


def _num(v: float, digits: int) -> str:
    """A numeric table cell whose full-precision value is in data-value (what the tests compare)."""
    if v is None or not np.isfinite(v):
        return '<td data-value="nan">–</td>'
    return f'<td data-value="{float(v)!r}">{v:.{digits}f}</td>'


_DIGITS = {"deg": 3, "m": 4}


def _table_html(table_id: str, rows: list[dict[str, Any]], *, kind: str) -> str:
    units = metrics.PARAMETER_UNITS if kind != "errors" else metrics.ERROR_UNITS
    head = "".join(f"<th>{p} ({u})</th>" for p, u in zip(PARAMETER_NAMES, units))
    extra_head = ""
    if kind == "errors":
        extra_head = "<th>rotation (deg)</th><th>translation (cm)</th>"
    if kind == "uncertainty":
        extra_head = "<th>source</th>"
    lines = [f'<table id="{table_id}"><tr><th class="name">configuration</th>{head}{extra_head}</tr>']
    for r in rows:
        cls = {"ground truth": "truth", "initial": "initial"}.get(r["config"], "")
        cells = []
        for i, p in enumerate(PARAMETER_NAMES):
            digits = 3 if kind == "errors" else _DIGITS[metrics.PARAMETER_UNITS[i]]
            if kind == "uncertainty" and metrics.PARAMETER_UNITS[i] == "m":
                digits = 4
            cell = _num(r[p], digits)
            if kind == "uncertainty" and p in r.get("poorly_constrained", []):
                cell = cell.replace("<td ", '<td class="lvl-poor" ', 1)
            cells.append(cell)
        if kind == "errors":
            cells += [_num(r["rotation_deg"], 3), _num(r["translation_cm"], 2)]
        if kind == "uncertainty":
            cells.append(f'<td class="name">{html.escape(r["source"])}</td>')
        lines.append(f'<tr class="{cls}" data-config="{html.escape(r["config"])}">'
                     f'<td class="name">{html.escape(r["config"])}</td>{"".join(cells)}</tr>')
    lines.append("</table>")
    return "\n".join(lines)


def _generic_table(table_id: str, rows: list[dict[str, Any]], columns: list[tuple[str, str, int]]) -> str:
    head = "".join(f'<th class="{"name" if d < 0 else ""}">{html.escape(label)}</th>' for _, label, d in columns)
    out = [f'<table id="{table_id}"><tr>{head}</tr>']
    for r in rows:
        cells = []
        for key, _, digits in columns:
            v = r[key]
            if digits < 0 or isinstance(v, (str, bool)):
                cells.append(f'<td class="name">{html.escape(str(v))}</td>')
            elif isinstance(v, (int, np.integer)) and digits == 0:
                cells.append(f'<td data-value="{int(v)}">{int(v)}</td>')
            else:
                cells.append(_num(float(v), digits))
        out.append(f"<tr>{''.join(cells)}</tr>")
    out.append("</table>")
    return "\n".join(out)


def _img(figures: Mapping[str, bytes], key: str, alt: str) -> str:
    data = base64.b64encode(figures[key]).decode("ascii")
    return f'<img class="figure" id="img-{key}" alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'


def _section(sid: str, title: str, body: str) -> str:
    return f'<section id="{sid}">\n<h2>{html.escape(title)}</h2>\n{body}\n</section>'


def _headline(inp: ReportInput, primary: str, tables: Mapping[str, Any]) -> str:
    p = metrics.parameters_of(inp.results[primary].T_radar_lidar)
    cards = [(f"{n} ({u})", f"{v:.3f}" if u == "deg" else f"{v:.4f}")
             for n, u, v in zip(PARAMETER_NAMES, metrics.PARAMETER_UNITS, p)]
    if tables["errors"]:
        e = next(r for r in tables["errors"] if r["config"] == primary)
        cards.append(("rotation error vs truth", f"{e['rotation_deg']:.3f}°"))
        cards.append(("translation error vs truth", f"{e['translation_cm']:.2f} cm"))
    rep = next((r for r in tables["reprojection"] if r["config"] == primary), None)
    if rep is not None:
        cards.append(("median reprojection error", f"{rep['median_cm']:.2f} cm"))
    body = "".join(f'<div class="card"><div class="k">{html.escape(k)}</div><div class="v">{html.escape(v)}</div></div>'
                   for k, v in cards)
    return f'<p>T_radar_lidar of <b>{html.escape(primary)}</b> (maps lidar points into the radar frame):</p>' \
           f'<div class="headline">{body}</div>'


def build_report(inp: ReportInput) -> Report:
    """Every table and figure of the report, and the HTML page that holds them."""
    if not inp.results:
        raise ValueError("a report needs at least one calibration result")
    primary = choose_primary(inp.results, inp.primary)
    tables: dict[str, Any] = {"title": inp.title, "source": inp.source, "primary": primary,
                              "generated_utc": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M:%S"),
                              "notes": list(inp.notes), "result_files": dict(inp.result_files)}
    tables.update(table_one(inp))
    tables["reprojection"] = reprojection_table(inp)
    tables["residuals"] = residual_table(inp, primary)
    tables["rejected"] = rejected_table(inp, primary)
    tables["verdict"] = verdict(inp, primary)
    tables["runs"] = {n: {"iterations": int(r.iterations), "converged": bool(r.converged),
                          "elapsed_s": float(r.elapsed_s), "final_losses": dict(r.final_losses),
                          "monte_carlo_runs": 0 if r.monte_carlo is None else int(len(r.monte_carlo)),
                          "warnings": list(r.warnings)} for n, r in inp.results.items()}
    figures = _figures(inp, primary)
    page = _html(inp, primary, tables, figures)
    return Report(html=page, tables=tables, figures=figures, csv_text=_csv(tables))


def _html(inp: ReportInput, primary: str, t: Mapping[str, Any], figs: Mapping[str, bytes]) -> str:
    v = t["verdict"]
    parts = [f"<h1>{html.escape(inp.title)}</h1>",
             f'<p class="muted">{html.escape(inp.source)} · generated {t["generated_utc"]} UTC</p>']
    summary = _headline(inp, primary, t)
    if inp.notes:
        summary += "<ul>" + "".join(f"<li>{html.escape(n)}</li>" for n in inp.notes) + "</ul>"
    parts.append(_section("summary", "Summary", summary))

    tbl = "<p>Euler angles R = Rz(yaw) Ry(pitch) Rx(roll) in degrees, translation in metres, of T_radar_lidar " \
          "(the paper's Table I; θx = roll, θy = pitch, θz = yaw).</p>" + _table_html("table1-values", t["values"], kind="values")
    if t["errors"]:
        tbl += "<h3>Error against the ground truth (estimate minus truth; degrees and centimetres)</h3>"
        tbl += _table_html("table1-errors", t["errors"], kind="errors")
    else:
        tbl += '<p class="muted">No ground truth for this dataset, so no errors: judge by the uncertainty and the figures.</p>'
    if t["uncertainty"]:
        tbl += "<h3>Uncertainty: one standard deviation per parameter (degrees and metres)</h3>"
        tbl += _table_html("table1-uncertainty", t["uncertainty"], kind="uncertainty")
    else:
        tbl += '<p class="muted">No result carries an uncertainty (no Monte Carlo or curvature estimate).</p>'
    parts.append(_section("table-1", "Table I: calibration results", tbl))

    level_cells = "".join(f'<td class="lvl-{v["levels"][p]}">{p}: {v["levels"][p]}</td>'
                          for p in PARAMETER_NAMES if p in v["levels"])
    vb = f"<p>Configuration <b>{html.escape(v['config'])}</b>.</p>"
    if level_cells:
        vb += f'<table id="verdict-levels"><tr>{level_cells}</tr></table>'
    vb += '<ul class="verdict">' + "".join(f"<li>{html.escape(s)}</li>" for s in v["lines"]) + "</ul>"
    if v["advice"]:
        vb += "<h3>What data to collect next</h3><ul class=\"verdict\">" + \
              "".join(f"<li>{html.escape(s)}</li>" for s in v["advice"]) + "</ul>"
    if v["warnings"]:
        vb += '<ul class="warn">' + "".join(f"<li>{html.escape(s)}</li>" for s in v["warnings"]) + "</ul>"
    parts.append(_section("verdict", "Verdict: how far to trust this calibration", vb))

    rep_cols = [("config", "configuration", -1), ("count", "n", 0), ("mean_cm", "mean (cm)", 2),
                ("median_cm", "median (cm)", 2), ("rms_cm", "RMS (cm)", 2), ("p95_cm", "95% (cm)", 2),
                ("max_cm", "max (cm)", 2)]
    f6 = _img(figs, "fig-6", "Fig. 6 reprojection error histograms")
    if t["reprojection"]:
        f6 += _generic_table("reprojection-stats", t["reprojection"], rep_cols)
    parts.append(_section("fig-6", "Fig. 6: reprojection error in the radar frame", f6))

    f7 = ("<p>Lidar target centres taken into the radar frame by each extrinsic. The radar can only have seen a "
          "target whose sphere (circumradius r) the beam reaches: red dashed, the paper's bound for a zero-width ray, "
          "|elevation| ≤ asin(r/R); orange dotted, the beam-aware bound with half the elevation beamwidth added.</p>")
    f7 += _img(figs, "fig-7", "Fig. 7 elevation against range")
    if t["reprojection"]:
        f7 += _generic_table("elevation-counts", t["reprojection"],
                             [("config", "configuration", -1), ("count", "n", 0),
                              ("outside_ray_bound", "outside ray bound", 0),
                              ("outside_beam_bound", "outside beam-aware bound", 0)])
    parts.append(_section("fig-7", "Fig. 7: target centres against the elevation bounds", f7))
    parts.append(_section("fig-8", "Fig. 8: Monte Carlo over subsamples",
                          "<p>Each box: the parameter over the Monte Carlo runs of one configuration (random subsamples "
                          "of the observations, same initial guess); black line the ground truth where known.</p>"
                          + _img(figs, "fig-8", "Fig. 8 Monte Carlo boxplots")))
    parts.append(_section("fig-9", "Fig. 9: MLP regression of radar energy around the targets",
                          _img(figs, "fig-9", "Fig. 9 MLP regression examples")))
    parts.append(_section("fig-10", "Fig. 10: regression error with and without positional encoding",
                          "<p>Per energy sample the regression used, |predicted − measured| energy of the calibration's "
                          "MLP (the paper's positional encoding) and of a second MLP of the same size fitted to the same "
                          "samples on raw target-frame positions and directions, the extrinsic held at the estimate; "
                          "dashed lines their medians, the legend each network's iterations. With the default single "
                          "frequency a raw network given as many iterations fits as well (measured: "
                          "radcal.calib.optimize.WITHOUT_PE_ITERATIONS), so the gap shows how much faster the "
                          "encoding fits.</p>"
                          + _img(figs, "fig-10", "Fig. 10 regression error histograms")))
    parts.append(_section("elevation-pattern", "Radar elevation pattern: learnt vs true",
                          "<p>The two-way elevation pattern of the radar (dB, peak 0) that the <code>energy</code> "
                          "configuration fitted beside the extrinsic; dashed, the simulator's true pattern when the "
                          "problem is simulated; grey dots, each observation's peak energy corrected for range and "
                          "amplitude, placed at its elevation under the estimate. Good: the learnt curve follows the dots "
                          "and (simulated) the true curve in the main lobe.</p>"
                          + _img(figs, "elevation-pattern", "radar elevation pattern, learnt and true")))
    parts.append(_section("loss-curves", "Loss curves", _img(figs, "loss-curves", "loss curves")))
    parts.append(_section("overlay", "Radar over lidar: initial guess against the calibration",
                          "<p>Radar cells around every target (colour: energy) and the radar's target centres (red rings) "
                          "taken into the lidar frame, with the lidar target spheres (black). Bird's-eye view above, side view (horizontal distance "
                          "against height) below: with a good extrinsic the returns sit on the targets in both.</p>"
                          + _img(figs, "overlay", "radar over lidar overlay")))
    from radcal.evaluate.plots_targets import targets_section_html  # matplotlib: lazy, like the other figures

    parts.append(_section("target-fits", "Targets: lidar points against the fitted plates", targets_section_html(inp.source)))
    res_cols = [("rank", "#", 0), ("obs_id", "obs", 0), ("scene", "scene", -1), ("stop", "stop", 0),
                ("target", "target", 0), ("range_m", "range (m)", 2), ("azimuth_deg", "azimuth (deg)", 2),
                ("range_residual_cm", "range res. (cm)", 2), ("azimuth_residual_deg", "azimuth res. (deg)", 3),
                ("error_cm", "error (cm)", 2), ("elevation_deg", "elevation (deg)", 2),
                ("outside_beam_bound", "outside beam", -1), ("robust_z", "robust z", 1), ("rejected", "rejected", -1)]
    if t["residuals"]:
        rb = (f"<p>The {len(t['residuals'])} observations with the largest reprojection error under "
              f"<b>{html.escape(primary)}</b>; a robust z above 3.5 marks an observation worth checking.</p>"
              + _generic_table("residual-table", t["residuals"], res_cols))
    else:
        rb = '<p class="muted">not available for this run (no observations).</p>'
    if t.get("rejected"):
        rej_cols = [("obs_id", "obs", 0), ("scene", "scene", -1), ("stop", "stop", 0), ("target", "target", 0),
                    ("robust_z", "robust z", 1), ("reason", "why rejected", -1)]
        rb += (f'<h3>Rejected observations</h3><p class="warn">{len(t["rejected"])} observations were left out of '
               f"<b>{html.escape(primary)}</b>'s fit as outliers (the fit was repeated without them); check them "
               "for a wrong association, a multipath ghost or a target that moved.</p>"
               + _generic_table("rejected-table", t["rejected"], rej_cols))
    parts.append(_section("residuals", "Worst observations", rb))
    prov = "<ul>" + "".join(
        f"<li><b>{html.escape(n)}</b>: {r['iterations']} iterations, converged {r['converged']}, "
        f"{r['elapsed_s']:.1f} s, {r['monte_carlo_runs']} Monte Carlo runs"
        + (f", file {html.escape(t['result_files'].get(n, ''))}" if t["result_files"].get(n) else "") + "</li>"
        for n, r in t["runs"].items()) + "</ul>"
    parts.append(_section("provenance", "Runs", prov))
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{html.escape(inp.title)}</title><style>{_CSS}</style></head><body>\n"
            + "\n".join(parts) + "\n</body></html>\n")


def _csv(t: Mapping[str, Any]) -> str:
    """Table I as one long CSV: one row per (table, configuration), the six parameters as columns."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["table", "config", *PARAMETER_NAMES, "units"])
    for r in t["values"]:
        w.writerow(["value", r["config"], *[repr(r[p]) for p in PARAMETER_NAMES], "deg,deg,deg,m,m,m"])
    for r in t["errors"]:
        w.writerow(["error", r["config"], *[repr(r[p]) for p in PARAMETER_NAMES], "deg,deg,deg,cm,cm,cm"])
    for r in t["uncertainty"]:
        w.writerow(["std", r["config"], *[repr(r[p]) for p in PARAMETER_NAMES], "deg,deg,deg,m,m,m"])
        w.writerow(["ci95_low", r["config"], *[repr(r["ci95_low"][p]) for p in PARAMETER_NAMES], "deg,deg,deg,m,m,m"])
        w.writerow(["ci95_high", r["config"], *[repr(r["ci95_high"][p]) for p in PARAMETER_NAMES], "deg,deg,deg,m,m,m"])
    return buf.getvalue()


def write_report(report: Report, html_path: str | Path) -> dict[str, Path]:
    """Write the HTML page and, beside it, its tables as <stem>.csv and <stem>.json (each atomically).

    The HTML goes last, so a report.html next to its CSV and JSON means all three are complete.
    """
    html_path = Path(html_path)
    paths = {"html": html_path, "csv": html_path.with_suffix(".csv"), "json": html_path.with_suffix(".json")}
    write_text_atomic(paths["csv"], report.csv_text)
    write_text_atomic(paths["json"], report.json_text)
    write_text_atomic(paths["html"], report.html)
    return paths
