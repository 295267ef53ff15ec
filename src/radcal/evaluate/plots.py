"""The report's figures (matplotlib, Agg). Every plot function takes the axes to draw on first.

Figure numbers refer to the paper in ../shared/paper/: Fig. 6 reprojection-error histograms,
Fig. 7 elevation against range with the bounds of where the radar ray can hit a target, Fig. 8
Monte Carlo boxplots, Fig. 9 MLP predicted against measured energy, Fig. 10 regression-error
histograms with and without positional encoding. A plot whose data the run does not carry
draws a clear 'not available for this run' panel instead of failing.

What the MLP figures read from `CalibrationResult.extras` (written by the calibration core):

- ``extras["regression_examples"]``: list of ``{"obs_id": int, "measured": [M], "predicted": [M]}``
  (energies of the samples around one target; optional ``"elevation_deg": [M]`` or
  ``"distance_m": [M]`` for the abscissa, else the samples are drawn in order of measured energy);
- ``extras["regression_error"]``: ``{"with_pe": [N], "without_pe": [N]}`` (prediction minus
  measurement per sample, for a network with and without positional encoding), and
  ``extras["regression_iterations"]``: ``{"with_pe": int, "without_pe": int}`` (their training budgets).
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from numpy.typing import ArrayLike  # noqa: E402

from radcal.evaluate.metrics import ElevationCheck, elevation_bound_rad  # noqa: E402
from radcal.types import PARAMETER_NAMES  # noqa: E402

CONFIG_COLOURS = {
    "initial": "#7f7f7f",
    "rep": "#1f77b4",
    "mlp": "#2ca02c",
    "mlp+ray": "#d62728",
    "rep+ray": "#9467bd",
}
_EXTRA_COLOURS = ["#ff7f0e", "#8c564b", "#e377c2", "#17becf", "#bcbd22"]

PARAMETER_LABELS = {
    "roll": r"$\theta_x$ roll (deg)",
    "pitch": r"$\theta_y$ pitch (deg)",
    "yaw": r"$\theta_z$ yaw (deg)",
    "x": r"$t_x$ (m)",
    "y": r"$t_y$ (m)",
    "z": r"$t_z$ (m)",
}


def colour_of(name: str) -> str:
    """A stable colour per configuration name (the paper's four and 'initial' fixed, others cycled)."""
    if name in CONFIG_COLOURS:
        return CONFIG_COLOURS[name]
    return _EXTRA_COLOURS[sum(map(ord, name)) % len(_EXTRA_COLOURS)]


def not_available(ax: Axes, title: str, why: str = "not available for this run") -> Axes:
    """A panel that says plainly that this figure has no data in this run, and why."""
    ax.set_title(title)
    ax.text(0.5, 0.5, why, ha="center", va="center", wrap=True, fontsize=11, color="#555555",
            transform=ax.transAxes, bbox=dict(boxstyle="round", facecolor="#f3f3f3", edgecolor="#bbbbbb"))
    ax.set_xticks([])
    ax.set_yticks([])
    for spine in ax.spines.values():
        spine.set_color("#cccccc")
    return ax


# --- Fig. 6 -----------------------------------------------------------------------------------


def plot_reprojection_histograms(ax: Axes, errors_m: Mapping[str, ArrayLike], bins: int = 20) -> Axes:
    """Step histograms of reprojection error (cm) in the radar frame, one per configuration (Fig. 6)."""
    title = "Reprojection error in the radar frame"
    finite = {k: np.asarray(v, dtype=float) for k, v in errors_m.items()}
    finite = {k: v[np.isfinite(v)] * 100.0 for k, v in finite.items() if np.isfinite(v).any()}
    if not finite:
        return not_available(ax, title)
    hi = max(float(np.percentile(v, 99)) for v in finite.values())
    edges = np.linspace(0.0, max(hi, 1e-3) * 1.05, bins + 1)
    for name, e in finite.items():
        ax.hist(np.clip(e, 0, edges[-1]), bins=edges, histtype="step", linewidth=1.8, color=colour_of(name),  # type: ignore[arg-type]  # matplotlib's stub: bins may be any array of edges
                label=f"{name} (median {np.median(e):.1f} cm)")
    ax.set_xlabel("reprojection error (cm)")
    ax.set_ylabel("observations")
    ax.set_title(title)
    ax.legend(fontsize=8)
    return ax


# --- Fig. 7 -----------------------------------------------------------------------------------


def plot_elevation_vs_range(ax: Axes, check: ElevationCheck | None, title: str = "", legend: bool = True) -> Axes:
    """Elevation of the lidar target centres in the radar frame against range, with both bounds (Fig. 7).

    Red dashed: the paper's bound of a zero-width ray, |elevation| = asin(r / R). Orange dotted:
    the beam-aware bound with the half elevation beamwidth added. Points outside the ray bound
    are drawn hollow, those outside even the beam-aware bound in red.
    """
    if check is None or len(check.range_m) == 0:
        return not_available(ax, title or "Target centres: elevation against range")
    r_max = float(np.max(check.range_m)) * 1.08
    r_min = max(float(check.circumradius_m) * 1.02, 0.5)
    grid = np.linspace(r_min, max(r_max, r_min + 1.0), 200)
    ray = np.degrees(elevation_bound_rad(grid, check.circumradius_m))
    beam = np.degrees(elevation_bound_rad(grid, check.circumradius_m, np.radians(check.half_beam_deg)))
    ax.plot(grid, ray, "r--", lw=1.2, label=r"ray bound $\pm$asin(r/R)")
    ax.plot(grid, -ray, "r--", lw=1.2)
    ax.plot(grid, beam, ":", color="#ff7f0e", lw=1.6, label=f"beam-aware (+{check.half_beam_deg:.2f}°)")
    ax.plot(grid, -beam, ":", color="#ff7f0e", lw=1.6)
    inside = check.outside_ray == 0
    outside_ray_only = (check.outside_ray == 1) & (check.outside_beam == 0)
    outside_beam = check.outside_beam == 1
    ax.scatter(check.range_m[inside], check.elevation_deg[inside], s=14, c="#1f77b4", label="inside")
    ax.scatter(check.range_m[outside_ray_only], check.elevation_deg[outside_ray_only], s=16,
               facecolors="none", edgecolors="#1f77b4", label="outside ray bound")
    ax.scatter(check.range_m[outside_beam], check.elevation_deg[outside_beam], s=18, c="#d62728",
               marker="x", label="outside beam-aware bound")
    lim = max(float(np.max(np.abs(check.elevation_deg))) * 1.1, float(beam[len(beam) // 6]), 1.0)
    ax.set_ylim(-lim, lim)
    ax.set_xlim(0, grid[-1])
    ax.axhline(0, color="#999999", lw=0.6)
    ax.set_xlabel("range (m)")
    ax.set_ylabel("elevation (deg)")
    n = len(check.range_m)
    ax.set_title(f"{title}: outside {check.count_outside_ray}/{n} (ray), {check.count_outside_beam}/{n} (beam)",
                 fontsize=10)
    if legend:
        ax.legend(fontsize=7, loc="upper right", framealpha=0.7)
    return ax


# --- Fig. 8 -----------------------------------------------------------------------------------


def plot_monte_carlo_boxplot(ax: Axes, runs_by_config: Mapping[str, ArrayLike | None], parameter: str,
                             truth: float | None = None, initial: float | None = None) -> Axes:
    """Boxplot of one parameter over the Monte Carlo runs of each configuration (one panel of Fig. 8)."""
    i = PARAMETER_NAMES.index(parameter)
    names, data = [], []
    for name, runs in runs_by_config.items():
        if runs is None:
            continue
        a = np.asarray(runs, dtype=float)
        if a.ndim != 2 or a.shape[0] == 0:
            continue
        col = a[:, i]
        col = col[np.isfinite(col)]
        if col.size:
            names.append(name)
            data.append(col)
    label = PARAMETER_LABELS[parameter]
    if not data:
        return not_available(ax, label, "no Monte Carlo runs in this run")
    box = ax.boxplot(data, patch_artist=True, widths=0.6, showfliers=True)
    ax.set_xticks(range(1, len(names) + 1), names, fontsize=8)
    for patch, name in zip(box["boxes"], names):
        patch.set_facecolor(colour_of(name))
        patch.set_alpha(0.45)
    if truth is not None and np.isfinite(truth):
        ax.axhline(truth, color="k", lw=1.2, ls="-", label="ground truth")
    if initial is not None and np.isfinite(initial):
        ax.axhline(initial, color=colour_of("initial"), lw=1.0, ls="--", label="initial guess")
    ax.set_title(label, fontsize=10)
    if truth is not None or initial is not None:
        ax.legend(fontsize=7)
    return ax


# --- Fig. 9 and 10 ----------------------------------------------------------------------------


def plot_regression_examples(ax: Axes, examples: Sequence[Mapping[str, Any]] | None, max_examples: int = 4) -> Axes:
    """Measured (dots) and MLP-predicted (line) energy of the samples around a few targets (Fig. 9)."""
    title = "MLP regression: predicted vs measured energy"
    if not examples:
        return not_available(ax, title, "not available for this run\n(no MLP configuration, or no examples in its result)")
    offset = 0.0
    keys = set()
    for k, ex in enumerate(list(examples)[:max_examples]):
        measured = np.asarray(ex.get("measured", []), dtype=float)
        predicted = np.asarray(ex.get("predicted", []), dtype=float)
        if measured.size == 0 or measured.shape != predicted.shape:
            continue
        abscissa_key = next((key for key in ("elevation_deg", "distance_m") if key in ex), None)
        keys.add(abscissa_key)
        if abscissa_key is not None:
            x = np.asarray(ex[abscissa_key], dtype=float)
        else:
            x = np.arange(measured.size, dtype=float)
        order = np.argsort(x if abscissa_key is not None else measured)
        xs = (x[order] if abscissa_key is not None else np.arange(measured.size)) + offset
        colour = _EXTRA_COLOURS[k % len(_EXTRA_COLOURS)]
        ax.scatter(xs, measured[order], s=6, color=colour, alpha=0.5)
        ax.plot(xs, predicted[order], color=colour, lw=1.5, label=f"obs {ex.get('obs_id', k)}")
        offset = float(xs.max()) + (xs.max() - xs.min()) * 0.15 + 1.0
    what = {"distance_m": "distance from the radar's target centre (m)", "elevation_deg": "elevation (deg)"}
    ax.set_xlabel(f"{what[keys.pop()]}, one group per target" if len(keys) == 1 and None not in keys  # type: ignore[index]  # None not in keys (checked)
                  else "samples around each target (ordered)")
    ax.set_ylabel("energy")
    ax.set_title(title + "\n(dots measured, lines predicted)", fontsize=10)
    ax.legend(fontsize=7)
    return ax


def plot_regression_error_histograms(ax: Axes, errors: Mapping[str, ArrayLike] | None, bins: int = 40,
                                     iterations: Mapping[str, int] | None = None) -> Axes:
    """Overlaid histograms of the absolute regression error with and without positional encoding,
    each with its median as a dashed line (Fig. 10). `iterations` (the result's
    extras["regression_iterations"]) names each network's training budget in the legend."""
    title = "MLP regression error with / without positional encoding"
    if not errors:
        return not_available(ax, title, "not available for this run\n(the result carries no regression errors)")
    labels = {"with_pe": "with positional encoding", "without_pe": "without positional encoding"}
    colours = {"with_pe": "#2ca02c", "without_pe": "#d62728"}
    series = {k: np.abs(np.asarray(v, dtype=float)) for k, v in errors.items() if len(np.asarray(v))}
    series = {k: v[np.isfinite(v)] for k, v in series.items() if np.isfinite(v).any()}
    if not series:
        return not_available(ax, title)
    hi = max(max(float(np.percentile(v, 99)) for v in series.values()), 1e-6)
    edges = np.linspace(0.0, hi, bins + 1)
    for i, (k, v) in enumerate(series.items()):
        colour = colours.get(k, _EXTRA_COLOURS[i % len(_EXTRA_COLOURS)])
        budget = f", {iterations[k]} it." if iterations and k in iterations else ""
        median = float(np.median(v))
        ax.hist(np.clip(v, 0.0, hi), bins=edges, histtype="stepfilled", alpha=0.25, color=colour)  # type: ignore[arg-type]  # matplotlib's stub: bins may be any array of edges
        ax.hist(np.clip(v, 0.0, hi), bins=edges, histtype="step", lw=1.8, color=colour,  # type: ignore[arg-type]  # matplotlib's stub: bins may be any array of edges
                label=f"{labels.get(k, k)}{budget}: median {median:.2f}")
        ax.axvline(median, color=colour, ls="--", lw=1.4)
    ax.set_xlabel("|predicted minus measured energy| (raw units; dashed: medians)")
    ax.set_ylabel("samples")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)
    return ax


# --- the energy configuration's beam ---------------------------------------------------------


def plot_elevation_pattern(ax: Axes, pattern: Mapping[str, Any] | None, title: str = "") -> Axes:
    """The radar's two-way elevation pattern learnt by the `energy` configuration (dB, peak 0), the
    simulator's true one dashed where the result carries it (extras["elevation_pattern"]:
    elevation_deg, gain_db, optional true_gain_db, observation_elevation_deg / observation_gain_db),
    and each observation's peak energy, corrected for range and amplitude, as grey dots."""
    title = title or "Radar elevation pattern: learnt vs true"
    if not pattern or not len(pattern.get("elevation_deg", [])) or not len(pattern.get("gain_db", [])):
        return not_available(ax, title, "not available for this run\n(no energy configuration, or its fit fell back)")
    el = np.asarray(pattern["elevation_deg"], dtype=float)
    learnt = np.asarray(pattern["gain_db"], dtype=float)
    lo = float(np.nanmin(learnt))
    obs_el = np.asarray(pattern.get("observation_elevation_deg") or [], dtype=float)
    obs_db = np.asarray(pattern.get("observation_gain_db") or [], dtype=float)
    if obs_el.size and obs_el.shape == obs_db.shape:
        ax.scatter(obs_el, obs_db, s=7, c="#9a9a9a", alpha=0.6, linewidths=0, label="observations (peak energy)")
    true = pattern.get("true_gain_db")
    if true is not None and len(true) == el.size:
        true = np.asarray(true, dtype=float)
        lo = min(lo, float(np.nanmin(true)))
        ax.plot(el, true, "k--", lw=1.5, label="true (simulator)")
    source = str(pattern.get("source") or "learnt")
    given = not source.startswith("learnt")  # calib.energy.elevation_pattern_file, used as given
    ax.plot(el, learnt, color=colour_of("energy"), lw=2.0, label="given (energy)" if given else "learnt (energy)")
    if pattern.get("source"):
        ax.text(0.99, 0.02, f"pattern {source}", transform=ax.transAxes, ha="right", va="bottom", fontsize=7, wrap=True)
    ax.set_xlim(float(el.min()), float(el.max()))
    ax.set_ylim(max(lo, -60.0) - 3.0, 4.0)
    ax.axhline(-6.0, color="#bbbbbb", lw=0.8, ls=":")
    ax.set_xlabel("elevation in the radar frame (deg)")
    ax.set_ylabel("two-way gain (dB, peak 0; dotted: -6 dB)")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8, loc="upper left")
    return ax


# --- loss curves ------------------------------------------------------------------------------


def plot_loss_curves(ax: Axes, loss_curves: Mapping[str, ArrayLike] | None, title: str = "") -> Axes:
    """Every loss term of one configuration against iteration (log scale when all are positive)."""
    title = title or "Loss curves"
    curves = {k: np.asarray(v, dtype=float) for k, v in (loss_curves or {}).items() if len(np.asarray(v))}
    if not curves:
        return not_available(ax, title, "no loss curves in this result")
    positive = all(np.nanmin(v) > 0 for v in curves.values())
    for name, v in curves.items():
        ax.plot(np.arange(1, v.size + 1), v, lw=1.3, label=name)
    if positive:
        ax.set_yscale("log")
    ax.set_xlabel("iteration")
    ax.set_ylabel("loss")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7)
    return ax


# --- radar over lidar -------------------------------------------------------------------------


def plot_overlay(ax: Axes, view: str, radar_xyz: ArrayLike | None, *, lidar_xyz: ArrayLike | None = None,
                 target_centres: ArrayLike | None = None, circumradius_m: float = 0.2,
                 radar_energy: ArrayLike | None = None, radar_centres: ArrayLike | None = None,
                 title: str = "", max_lidar_points: int = 60000,
                 seed: int = 0) -> Axes:
    """Radar returns (coloured by energy) drawn over lidar points and target spheres, all in one lidar/scene frame.

    view "bev": x against y seen from above. view "side": horizontal distance from the origin
    against height, so a target and the returns that hit it line up whatever their azimuth;
    with a wrong pitch or roll the returns sit above or below the target circles.
    """
    if view not in ("bev", "side"):
        raise ValueError(f"view must be 'bev' or 'side', not {view!r}")
    if radar_xyz is None or len(np.asarray(radar_xyz)) == 0:
        return not_available(ax, title or "Radar over lidar", "no radar returns in this run")
    if lidar_xyz is not None and len(np.asarray(lidar_xyz)):
        pts = np.asarray(lidar_xyz, dtype=float)
        if len(pts) > max_lidar_points:  # a random subset draws the same picture at a fraction of the cost
            pts = pts[np.random.default_rng(seed).choice(len(pts), max_lidar_points, replace=False)]
        u, v = _overlay_project(pts, view)
        ax.scatter(u, v, s=0.3, c="#b0b0b0", alpha=0.5, linewidths=0, rasterized=True, label="lidar")
    if target_centres is not None and len(np.asarray(target_centres)):
        _draw_overlay_targets(ax, view, np.asarray(target_centres, dtype=float), circumradius_m)
    r = np.asarray(radar_xyz, dtype=float)
    u, v = _overlay_project(r, view)
    energy = None if radar_energy is None else np.asarray(radar_energy, dtype=float)
    order = np.argsort(energy) if energy is not None else slice(None)
    sc = ax.scatter(u[order], v[order], s=3, c=None if energy is None else energy[order],
                    cmap="viridis" if energy is not None else None, color=None if energy is not None else "#d62728",
                    linewidths=0, label="radar returns")
    if energy is not None:
        ax.figure.colorbar(sc, ax=ax, fraction=0.04, pad=0.01, label="radar energy")
    if radar_centres is not None and len(np.asarray(radar_centres)):
        uc, vc = _overlay_project(np.asarray(radar_centres, dtype=float), view)
        ax.scatter(uc, vc, s=14, facecolors="none", edgecolors="#d62728", linewidths=1.0,
                   label="radar target centres")
    _overlay_axes(ax, view, target_centres, v, circumradius_m)
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7, loc="upper right", markerscale=3)
    return ax


def _overlay_project(p: np.ndarray, view: str) -> tuple[np.ndarray, np.ndarray]:
    """Plot coordinates of points: (x, y) for "bev", (horizontal distance, z) for "side"."""
    if view == "bev":
        return p[:, 0], p[:, 1]
    return np.hypot(p[:, 0], p[:, 1]), p[:, 2]


def _draw_overlay_targets(ax: Axes, view: str, centres: np.ndarray, circumradius_m: float) -> None:
    u, v = _overlay_project(centres, view)
    if view == "bev":  # equal axes: the sphere's outline at its true size
        for ui, vi in zip(u, v):
            ax.add_patch(plt.Circle((ui, vi), circumradius_m, fill=False, color="k", lw=0.9))
    else:  # unequal axes: the sphere's vertical extent, which is what the beam must reach
        ax.vlines(u, v - circumradius_m, v + circumradius_m, color="k", lw=1.0)
    ax.scatter(u, v, s=10, c="k", marker="+", label="lidar target centres")


def _overlay_axes(ax: Axes, view: str, target_centres: ArrayLike | None, radar_v: np.ndarray, circumradius_m: float) -> None:
    """Labels and limits; the side view's height range spans the targets and the radar returns."""
    if view == "bev":
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    else:
        ax.set_xlabel("horizontal distance (m)")
        ax.set_ylabel("z (m)")
        if target_centres is not None and len(np.asarray(target_centres)):
            zc = np.asarray(target_centres, dtype=float)[:, 2]
            span = max(float(np.ptp(np.concatenate([zc, radar_v]))), 4 * circumradius_m)
            mid = 0.5 * (float(np.min(np.concatenate([zc, radar_v]))) + float(np.max(np.concatenate([zc, radar_v]))))
            ax.set_ylim(mid - 0.65 * span, mid + 0.65 * span)


# --- figure helpers ---------------------------------------------------------------------------


def new_figure(nrows: int = 1, ncols: int = 1, width: float = 6.4, height: float = 4.0, **kw: Any):
    """A figure and its axes, each panel `width` x `height` inches."""
    fig, axes = plt.subplots(nrows, ncols, figsize=(width * ncols, height * nrows), squeeze=False, **kw)
    return fig, axes


def figure_png(fig: Figure, dpi: int = 90) -> bytes:
    """PNG bytes of a figure, which is then closed (a report makes dozens; pyplot would keep them all)."""
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    return buf.getvalue()
