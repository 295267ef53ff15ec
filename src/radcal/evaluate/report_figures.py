"""The report's figures as PNG bytes: the paper's Figs 6-10, the learnt pattern, loss curves, the overlay."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from radcal.evaluate import metrics
from radcal.evaluate.applicable import learnt_pattern, mlp_with
from radcal.evaluate.report_input import (
    ReportInput,
    _initial_T,
    _ordered_names,
)
from radcal.types import PARAMETER_NAMES, FloatArray

# --- figures ----------------------------------------------------------------------------------


def _figures(inp: ReportInput, primary: str) -> dict[str, bytes]:
    names = _ordered_names(inp.results)
    init_T = _initial_T(inp)
    figs = {**_fig6(inp, names, init_T), **_fig7(inp, names, init_T), **_fig8(inp, names),
            **_mlp_figures(inp, primary), **_pattern_figure(inp, primary), **_loss_figure(inp, names)}
    figs["overlay"] = _overlay_figure(inp, primary, init_T)  # initial guess against the primary configuration
    return figs


def _fig6(inp: ReportInput, names: list[str], init_T: FloatArray) -> dict[str, bytes]:
    """Fig. 6: reprojection error histograms."""
    from radcal.evaluate import plots

    figs: dict[str, bytes] = {}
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

    return figs


def _fig7(inp: ReportInput, names: list[str], init_T: FloatArray) -> dict[str, bytes]:
    """Fig. 7: the initial guess and every configuration against the elevation bounds."""
    from radcal.evaluate import plots

    figs: dict[str, bytes] = {}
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

    return figs


def _fig8(inp: ReportInput, names: list[str]) -> dict[str, bytes]:
    """Fig. 8: Monte Carlo boxplots."""
    from radcal.evaluate import plots

    figs: dict[str, bytes] = {}
    # Fig. 8
    fig, axes = plots.new_figure(2, 3, 4.4, 3.4)
    runs = {n: inp.results[n].monte_carlo for n in names}
    truth = metrics.parameters_of(inp.T_radar_lidar_true) if inp.T_radar_lidar_true is not None else None
    for i, p in enumerate(PARAMETER_NAMES):
        # the initial guess is left out: 6 cm or 3 degrees away, it would squash the boxes flat
        plots.plot_monte_carlo_boxplot(axes.flat[i], runs, p, None if truth is None else float(truth[i]))
    figs["fig-8"] = plots.figure_png(fig)

    return figs


def _mlp_figures(inp: ReportInput, primary: str) -> dict[str, bytes]:
    """Figs 9 and 10 from the MLP configurations' extras."""
    from radcal.evaluate import plots

    figs: dict[str, bytes] = {}
    # Fig. 9 and 10 from the MLP configurations' extras
    mlp_name = mlp_with(inp, primary, "regression_examples")
    fig, ax = plots.new_figure(1, 1, 8.0, 4.0)
    plots.plot_regression_examples(ax[0, 0], inp.results[mlp_name].extras["regression_examples"] if mlp_name else None)
    if mlp_name:
        ax[0, 0].set_title(ax[0, 0].get_title() + f" [{mlp_name}]", fontsize=10)
    figs["fig-9"] = plots.figure_png(fig)
    err_name = mlp_with(inp, primary, "regression_error")
    fig, ax = plots.new_figure(1, 1, 7.5, 4.0)
    plots.plot_regression_error_histograms(ax[0, 0], inp.results[err_name].extras["regression_error"] if err_name else None,
                                           iterations=inp.results[err_name].extras.get("regression_iterations") if err_name else None)
    if err_name:
        ax[0, 0].set_title(ax[0, 0].get_title() + f" [{err_name}]", fontsize=10)
    figs["fig-10"] = plots.figure_png(fig)

    return figs


def _pattern_figure(inp: ReportInput, primary: str) -> dict[str, bytes]:
    """The energy configuration's learnt elevation pattern (the true one where simulated)."""
    from radcal.evaluate import plots

    figs: dict[str, bytes] = {}
    # the energy configuration's learnt elevation pattern (the true one where the problem is simulated)
    pat_name, why_not = learnt_pattern(inp, primary)
    fig, ax = plots.new_figure(1, 1, 7.5, 4.0)
    if why_not is not None or pat_name is None:
        plots.not_available(ax[0, 0], "Radar elevation pattern: learnt vs true", why_not or "not available for this run")
    else:
        plots.plot_elevation_pattern(ax[0, 0], inp.results[pat_name].extras["elevation_pattern"],
                                     title=f"Radar elevation pattern: learnt vs true [{pat_name}]")
    figs["elevation-pattern"] = plots.figure_png(fig)

    return figs


def _loss_figure(inp: ReportInput, names: list[str]) -> dict[str, bytes]:
    """Loss curves."""
    from radcal.evaluate import plots

    figs: dict[str, bytes] = {}
    # loss curves
    ncols = 2
    nrows = max(1, math.ceil(len(names) / ncols))
    fig, axes = plots.new_figure(nrows, ncols, 5.4, 3.3)
    for i, n in enumerate(names):
        plots.plot_loss_curves(axes.flat[i], inp.results[n].loss_curves, title=n)
    for j in range(len(names), nrows * ncols):
        axes.flat[j].set_visible(False)
    figs["loss-curves"] = plots.figure_png(fig)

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
