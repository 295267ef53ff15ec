"""Pictures of raw sensor data (matplotlib, Agg): every plot function takes the axes first.

Both bird's-eye views use the same axes, seen from above: x (forward) up, y (left) to the left,
so a radar image and a lidar cloud in the same frame overlay.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from radcal.io.atomic import write_with_atomic  # noqa: E402
from radcal.io.radar_png import polar_to_cartesian  # noqa: E402
from radcal.types import LidarFrame, RadarScan  # noqa: E402


def _bev_axes(ax: Axes, max_range_m: float) -> None:
    ax.set_xlim(max_range_m, -max_range_m)  # y grows to the left
    ax.set_ylim(-max_range_m, max_range_m)
    ax.set_aspect("equal")
    ax.set_xlabel("y (m, left)")
    ax.set_ylabel("x (m, forward)")


def plot_radar_cartesian(
    ax: Axes,
    scan: RadarScan,
    max_range_m: float | None = None,
    size_px: int = 800,
    cmap: str = "magma",
    title: str | None = None,
):
    """A polar scan resampled to a Cartesian bird's-eye image; returns the AxesImage."""
    R = scan.max_range_m if max_range_m is None else float(max_range_m)
    image = polar_to_cartesian(scan, size_px=size_px, max_range_m=R)
    vmax = max(float(np.percentile(scan.power, 99.9)), 1.0)
    artist = ax.imshow(image, extent=(R, -R, -R, R), origin="upper", cmap=cmap, vmin=0, vmax=vmax, interpolation="nearest")
    _bev_axes(ax, R)
    ax.plot([0], [0], marker="+", color="cyan", markersize=8)
    ax.set_title(title or f"radar scan at {scan.timestamp_us} us ({scan.num_azimuths} x {scan.num_bins})")
    return artist


def plot_lidar_bev(
    ax: Axes,
    frame: LidarFrame,
    max_range_m: float | None = None,
    point_size: float = 0.3,
    cmap: str = "viridis",
    title: str | None = None,
):
    """A lidar frame from above, coloured by height z (clipped to its 1-99th percentile); returns the PathCollection."""
    xyz = frame.xyz
    horizontal = np.hypot(xyz[:, 0], xyz[:, 1])
    R = float(np.percentile(horizontal, 99)) * 1.05 if max_range_m is None else float(max_range_m)
    R = max(R, 1e-3)
    z_lo, z_hi = np.percentile(xyz[:, 2], [1, 99])
    order = np.argsort(xyz[:, 2], kind="stable")  # high points drawn last, on top
    artist = ax.scatter(
        xyz[order, 1], xyz[order, 0], c=xyz[order, 2], s=point_size, cmap=cmap, vmin=z_lo, vmax=max(z_hi, z_lo + 1e-6), linewidths=0
    )
    _bev_axes(ax, R)
    ax.set_title(title or f"lidar frame at {frame.timestamp_us} us ({frame.num_points} points)")
    return artist


def plot_dataset_timeline(
    ax: Axes,
    scenes: Sequence[str],
    radar_us: Sequence[np.ndarray],
    lidar_us: Sequence[np.ndarray],
    imu_span_us: Sequence[tuple[int, int] | None] | None = None,
) -> None:
    """One row per scene: a tick per radar scan and per lidar frame, the IMU span as a bar, in seconds
    from the scene's first timestamp."""
    for k, _scene in enumerate(scenes):
        stamps = [s for s in (radar_us[k], lidar_us[k]) if len(s)]
        t0 = min(int(s[0]) for s in stamps) if stamps else 0
        if imu_span_us is not None and imu_span_us[k] is not None:
            a, b = imu_span_us[k]  # type: ignore[misc]  # not None (the line above); mypy does not narrow an index
            ax.plot([(a - t0) * 1e-6, (b - t0) * 1e-6], [k, k], color="0.8", linewidth=8, solid_capstyle="butt",
                    label="IMU" if k == 0 else None)
        ax.plot((np.asarray(radar_us[k]) - t0) * 1e-6, np.full(len(radar_us[k]), k + 0.15), "|", color="tab:red",
                markersize=8, label="radar" if k == 0 else None)
        ax.plot((np.asarray(lidar_us[k]) - t0) * 1e-6, np.full(len(lidar_us[k]), k - 0.15), "|", color="tab:blue",
                markersize=8, label="lidar" if k == 0 else None)
    ax.set_yticks(range(len(scenes)), list(scenes))
    ax.set_ylim(-0.7, len(scenes) - 0.3)
    ax.invert_yaxis()
    ax.set_xlabel("time since the scene's first frame (s)")
    ax.legend(loc="lower right", fontsize="small")


def new_figure(width_in: float = 7.0, height_in: float = 7.0) -> tuple[Figure, Axes]:
    fig, ax = plt.subplots(figsize=(width_in, height_in), constrained_layout=True)
    return fig, ax


def save_figure(fig: Figure, path: str | Path, dpi: int = 120) -> Path:
    """Save atomically (format from the suffix, default PNG) and close the figure."""
    path = Path(path)
    fmt = path.suffix.lstrip(".").lower() or "png"
    try:
        write_with_atomic(path, lambda tmp: fig.savefig(tmp, format=fmt, dpi=dpi))
    finally:
        plt.close(fig)
    return path
