"""Each fitted reflector's lidar points against the fitted plates, side and top views (issue 16).

Every plot function takes the axes first. The views are centred on the fitted apex (the radar's
phase centre) so that a fit off the plates shows as points beside the drawn plate outlines; points
within the plate fit's inlier distance of a plate are dark, the rest (foam, mast, clutter) grey.
"""

from __future__ import annotations

import base64
import html
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from radcal.frontend.plate_fit import plate_residuals  # noqa: E402
from radcal.geometry import invert_transform, transform_points  # noqa: E402
from radcal.reflector import ReflectorKind, trihedral_plate_mesh  # noqa: E402

FloatArray = NDArray[np.float64]
# The square outline of each plate in the target frame (plate k in the plane coordinate _AXES[k][2] = 0).
_AXES = ((0, 1, 2), (1, 2, 0), (0, 2, 1))


@dataclass(frozen=True)
class TargetFitView:
    """One fitted target to draw: its pose, its points (scene frame), the plates' circumradius and
    the declared kind (whose plates are drawn)."""

    label: str
    T_scene_target: FloatArray
    points_scene: FloatArray
    circumradius_m: float
    kind: ReflectorKind = "octahedral"


def plate_outlines(T_scene_target: FloatArray, circumradius_m: float, kind: ReflectorKind = "octahedral") -> list[FloatArray]:
    """Three closed outlines in the scene frame: octahedral, the plates' squares (5, 3) (vertices at
    +-a on their axes); trihedral, its three triangles (4, 3) (the apex and a on two axes)."""
    out = []
    if kind == "trihedral":
        v, tris = trihedral_plate_mesh(circumradius_m)
        return [transform_points(np.asarray(T_scene_target, float), v[np.r_[tri, tri[0]]]) for tri in tris]
    for i, j, _ in _AXES:
        corners = np.zeros((5, 3))
        for c, (si, sj) in enumerate(((1, 0), (0, 1), (-1, 0), (0, -1), (1, 0))):
            corners[c, i], corners[c, j] = si * circumradius_m, sj * circumradius_m
        out.append(transform_points(np.asarray(T_scene_target, float), corners))
    return out


def plot_target_view(ax: Axes, view: TargetFitView, axes_xy: tuple[int, int], inlier_m: float = 0.05,
                     title: str | None = None) -> None:  # fmt: skip
    """One projection (scene axes axes_xy, e.g. (0, 2) side, (0, 1) top) of the points and plates,
    centred on the fitted apex (mm would be too fine: cm)."""
    T = np.asarray(view.T_scene_target, float)
    apex = T[:3, 3]
    p = np.asarray(view.points_scene, float)
    if len(p):
        r, _, valid = plate_residuals(transform_points(invert_transform(T), p), view.circumradius_m, 0.5 * inlier_m, view.kind)
        on = valid & (np.abs(r) < inlier_m)
        d = (p - apex) * 100
        ax.scatter(d[~on, axes_xy[0]], d[~on, axes_xy[1]], s=2, color="0.7", label="other points")
        ax.scatter(d[on, axes_xy[0]], d[on, axes_xy[1]], s=3, color="tab:blue", label="on the plates")
    for outline in plate_outlines(T, view.circumradius_m, view.kind):
        o = (outline - apex) * 100
        ax.plot(o[:, axes_xy[0]], o[:, axes_xy[1]], color="tab:red", lw=1)
    ax.plot([0], [0], marker="+", color="tab:red", markersize=10, mew=2)
    ax.set_aspect("equal")
    names = "xyz"
    ax.set_xlabel(f"{names[axes_xy[0]]} - apex (cm)")
    ax.set_ylabel(f"{names[axes_xy[1]]} - apex (cm)")
    ax.set_title(title or view.label, fontsize=9)


def target_fits_figure(views: Sequence[TargetFitView], inlier_m: float = 0.05, max_targets: int = 12) -> Figure:
    """A figure of up to max_targets targets, two columns each: side (x, z) and top (x, y) view."""
    shown = list(views)[:max_targets]
    cols = 4  # two targets per row
    rows = max(1, (len(shown) + 1) // 2)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 3.0 * rows), squeeze=False)
    for k, ax in enumerate(axes.ravel()):
        t, view = divmod(k, 2)
        if t >= len(shown):
            ax.set_axis_off()
            continue
        plot_target_view(ax, shown[t], (0, 2) if view == 0 else (0, 1), inlier_m,
                         title=f"{shown[t].label}: {'side' if view == 0 else 'top'}")  # fmt: skip
    return fig


def save_target_fits(path: str | Path, views: Sequence[TargetFitView], inlier_m: float = 0.05, dpi: int = 90) -> Path:
    """target_fits_figure written to a PNG file, atomically."""
    from radcal.evaluate.plots import figure_png
    from radcal.io.atomic import write_bytes_atomic

    return write_bytes_atomic(Path(path), figure_png(target_fits_figure(views, inlier_m), dpi=dpi))


def run_target_views(run_dir: str | Path) -> tuple[list[TargetFitView], float]:
    """(a view of every fitted target of a run folder, the plate fit's inlier distance)."""
    from radcal.frontend.target_check import load_run_targets, target_points

    run = load_run_targets(run_dir)
    views = [TargetFitView(f"{scene} #{t.target_id}", t.T_scene_target, target_points(run, scene, t.T_scene_target), run.circumradius_m, run.kind)
             for scene, st in run.targets.items() for t in st.targets]  # fmt: skip
    return views, run.config.plate_inlier_m


def targets_section_html(run_dir: str | Path) -> str:
    """The report's section body: the figure, or one line saying why there is none (a run folder
    without a targets stage, e.g. `radcal calibrate` on a problem file)."""
    from radcal.errors import RadcalError
    from radcal.evaluate.plots import figure_png

    try:
        views, inlier_m = run_target_views(run_dir)
    except (RadcalError, OSError, KeyError, ValueError) as exc:
        return f"<p>No target fits to show: {html.escape(str(exc))}</p>"
    if not views:
        return "<p>No target was fitted in this run.</p>"
    png = base64.b64encode(figure_png(target_fits_figure(views, inlier_m))).decode("ascii")
    return ("<p>Each fitted reflector's lidar points (all its stops) against the fitted plates (red), centred on the "
            "fitted apex: blue points lie on a plate, grey ones (foam, mast) do not. Good: the blue points follow "
            "the outlines in both views.</p>"
            f'<img class="figure" id="img-target-fits" alt="target fits, side and top views" src="data:image/png;base64,{png}">')  # fmt: skip
