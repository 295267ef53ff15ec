"""Draw docs/img/conventions.png: radcal's frames, T_radar_lidar, azimuth and elevation.

    .venv/bin/python docs/gen_conventions_figure.py
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Arc, FancyArrowPatch

OUT = Path(__file__).with_name("img") / "conventions.png"


def _axes(ax, origin, yaw_deg, label, color, length=1.0) -> None:
    o = np.asarray(origin, float)
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    for d, name in (((c, s), "x"), ((-s, c), "y")):
        ax.add_patch(FancyArrowPatch(o, o + length * np.asarray(d), arrowstyle="-|>", mutation_scale=14,
                                     color=color, lw=2))
        ax.text(*(o + 1.12 * length * np.asarray(d)), f"{name}$_{{{label}}}$", color=color, ha="center",
                va="center", fontsize=11)
    ax.plot(*o, "o", color=color)
    ax.text(o[0] - 0.15, o[1] - 0.25, f"z$_{{{label}}}$ up (out of page)", color=color, fontsize=8, ha="right")


def top_view(ax) -> None:
    _axes(ax, (0, 0), 0, "radar", "tab:red", 1.4)
    _axes(ax, (1.9, -1.3), 8, "lidar", "tab:blue", 0.8)
    ax.add_patch(FancyArrowPatch((0.05, -0.04), (1.85, -1.27), arrowstyle="-|>", mutation_scale=12,
                                 color="0.3", ls="--"))
    ax.text(0.3, -2.05, "translation of T_radar_lidar:\nlidar origin in the radar frame", fontsize=8, color="0.3")
    # a target and its azimuth
    tgt = np.array([2.6, 2.0])
    ax.plot(*tgt, "*", ms=16, color="k")
    ax.text(tgt[0] + 0.1, tgt[1] + 0.12, "target (r, θ)", fontsize=9)
    ax.plot([0, tgt[0]], [0, tgt[1]], color="k", lw=0.8)
    theta = np.degrees(np.arctan2(tgt[1], tgt[0]))
    ax.add_patch(Arc((0, 0), 1.6, 1.6, theta1=0, theta2=theta, color="k"))
    ax.text(0.95, 0.35, "θ (counter-clockwise)", fontsize=9)
    ax.add_patch(Arc((0, 0), 3.6, 3.6, theta1=200, theta2=250, color="tab:red", lw=1.5))
    ax.annotate("", xy=(-1.18, -1.38), xytext=(-1.6, -0.8),
                arrowprops=dict(arrowstyle="-|>", color="tab:red"))
    ax.text(-2.3, -1.75, "Navtech spins clockwise:\nθ = -2π counter / encoder_size", fontsize=8, color="tab:red")
    ax.set_title("top view (REP-103: x forward, y left, z up)", fontsize=10)
    ax.set_xlim(-2.5, 3.6)
    ax.set_ylim(-2.2, 2.8)
    ax.set_aspect("equal")
    ax.axis("off")


def side_view(ax) -> None:
    r = np.linspace(0, 10, 50)
    half = np.radians(0.9)
    scale = 8.0  # exaggerate the elevation so the 1.8 deg beam is visible
    ax.fill_between(r, -np.tan(half) * r * scale, np.tan(half) * r * scale, color="tab:red", alpha=0.15)
    ax.plot(r, np.tan(half) * r * scale, color="tab:red", lw=1)
    ax.plot(r, -np.tan(half) * r * scale, color="tab:red", lw=1)
    ax.text(6.2, 1.05, "vertical beam ±0.9° (drawn 8× taller)", color="tab:red", fontsize=8)
    ax.plot(0, 0, "o", color="tab:red")
    ax.annotate("", xy=(1.5, 0), xytext=(0, 0), arrowprops=dict(arrowstyle="-|>", color="tab:red", lw=2))
    ax.annotate("", xy=(0, 1.0), xytext=(0, 0), arrowprops=dict(arrowstyle="-|>", color="tab:red", lw=2))
    ax.text(1.55, -0.15, "x$_{radar}$", color="tab:red")
    ax.text(0.08, 1.0, "z$_{radar}$", color="tab:red")
    ax.plot(7.0, 0.55, "*", ms=14, color="k")
    ax.text(7.2, 0.6, "target, slightly above the radar's plane", fontsize=8)
    ax.plot(7.03, 0.0, "o", ms=8, mfc="none", color="k")
    ax.plot([7.0, 7.03], [0.5, 0.05], color="k", lw=0.7, ls=":")
    ax.text(7.2, -0.3, "where the radar puts its bin: (r cos θ, r sin θ, 0);\nelevation is not measured, only the power\nsays how far off the beam centre it is", fontsize=8)  # noqa: E501
    ax.axhline(0, color="0.6", lw=0.6)
    ax.text(0.2, -1.55, "Euler angles of T_radar_lidar: R = Rz(yaw) · Ry(pitch) · Rx(roll),\n"
            "roll about x, pitch about y (positive: x tips down), yaw about z", fontsize=8)
    ax.set_title("side view", fontsize=10)
    ax.set_xlim(-0.5, 12.5)
    ax.set_ylim(-1.8, 1.8)
    ax.axis("off")


def main() -> None:
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.4), gridspec_kw={"width_ratios": [1, 1.2]})
    top_view(axes[0])
    side_view(axes[1])
    fig.suptitle("p_radar = T_radar_lidar @ p_lidar   (T_a_b maps points in frame b into frame a)", fontsize=11)
    fig.tight_layout()
    OUT.parent.mkdir(exist_ok=True)
    fig.savefig(OUT, dpi=110)
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
