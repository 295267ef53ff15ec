"""How like a real Navtech scan is a simulated one? Compares with the Oxford Radar RobotCar scan.

Measures, for both: the power histogram of empty cells (noise floor and speckle), the range and
azimuth correlation of that noise, the width (-3 dB) of point-like returns in range and
azimuth, and the fraction of cells above thresholds. Prints JSON; with --figure writes the
side-by-side figure (docs/simulator_vs_oxford.png). Needs ../shared/realdata/.
Usage: `.venv/bin/python benchmarks/sim_realism.py [--figure docs/simulator_vs_oxford.png]`.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from _common import REAL_SCAN_ARTEFACTS

REALDATA = Path(__file__).resolve().parents[1].parent / "shared" / "realdata"
OXFORD = "oxford_radar_1547131046353776.png"
THRESHOLDS = (20, 40, 60, 80, 100, 120)


def noise_stats(values: np.ndarray) -> dict[str, float]:
    """Statistics of uint8 values of empty cells (A, B)."""
    v = values.astype(float)
    x = v - v.mean()
    corr = lambda axis, lag: float((x * np.roll(x, lag, axis)).mean() / x.var())  # noqa: E731
    hist = np.bincount(values.astype(int).ravel(), minlength=256) / values.size
    return {
        "mean": round(float(v.mean()), 2),
        "std": round(float(v.std()), 2),
        "fraction_zero": round(float(hist[0]), 3),
        "p50": float(np.percentile(v, 50)),
        "p90": float(np.percentile(v, 90)),
        "p99": float(np.percentile(v, 99)),
        "range_corr_lag1": round(corr(1, 1), 3),
        "range_corr_lag3": round(corr(1, 3), 3),
        "azimuth_corr_lag1": round(corr(0, 1), 3),
        "azimuth_corr_lag2": round(corr(0, 2), 3),
    }


def point_widths(power: np.ndarray, min_value: float, max_count: int = 40, exclude_bins: int = 60) -> dict[str, float]:
    """Median -3 dB (6 counts) widths in bins and rows of isolated local maxima >= min_value."""
    from scipy.ndimage import maximum_filter

    p = power.astype(float)
    peaks = (p == maximum_filter(p, size=(7, 31), mode="wrap")) & (p >= min_value)
    peaks[:, :exclude_bins] = False  # skip the transmitter leakage at short range
    rows, bins = np.nonzero(peaks)
    order = np.argsort(-p[rows, bins])[:max_count]
    wr, wa = [], []
    for a, b in zip(rows[order], bins[order]):
        level = p[a, b] - 6.0  # half power: 3 dB = 6 half-dB steps
        line = p[a]
        lo, hi = b, b
        while lo > 0 and line[lo - 1] >= level:
            lo -= 1
        while hi < len(line) - 1 and line[hi + 1] >= level:
            hi += 1
        col = p[:, b]
        up, down = 0, 0
        while up < 20 and col[(a - up - 1) % len(col)] >= level:
            up += 1
        while down < 20 and col[(a + down + 1) % len(col)] >= level:
            down += 1
        wr.append(hi - lo + 1)
        wa.append(up + down + 1)
    return {"count": len(wr), "range_bins_median": float(np.median(wr)) if wr else float("nan"),
            "azimuth_rows_median": float(np.median(wa)) if wa else float("nan")}  # fmt: skip


def above(power: np.ndarray) -> dict[str, float]:
    return {f">{t}": round(float((power > t).mean()), 5) for t in THRESHOLDS}


TEXTURE_DB = REAL_SCAN_ARTEFACTS["noise_texture_db"]  # 2-5 dB tried: p99 rises 28 -> 34 while p90 passes Oxford's (BENCHMARKS.md)
ARTEFACTS = {"radar": {"artefacts": dict(REAL_SCAN_ARTEFACTS)}}  # at the levels read off the Oxford scan below


def simulated(seed: int = 0, overrides: dict | None = None):
    """A paper-preset scan at a stop and the (A, B) mask of its empty cells."""
    from radcal.geometry import invert_transform
    from radcal.sim import make_config
    from radcal.sim.generate import true_extrinsic
    from radcal.sim.radar import RadarSimulator
    from radcal.sim.scene import build_scene

    cfg = make_config("paper", overrides)
    scene = build_scene(cfg, "scene_00", np.random.default_rng(seed))
    radar = RadarSimulator(scene, cfg.radar, invert_transform(true_extrinsic(cfg)))
    t = float(scene.trajectory.stops_s[0, 0] + 0.2)
    scan = radar.scan(t, np.random.default_rng(seed + 1))
    T_rows = radar.row_poses(t)
    coherent = np.abs(radar.accumulate(radar.point_returns(T_rows))) ** 2
    mean = radar.mean_clutter_power(T_rows)
    empty = (coherent < 0.05 * cfg.radar.noise_mean_counts) & (mean < 1.1 * cfg.radar.noise_mean_counts)
    return scan, empty


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--figure", type=Path, default=None)
    parser.add_argument("--artefacts", action="store_true", help="also a scan with the real-scan artefacts on (ARTEFACTS)")
    parser.add_argument("--po-figure", type=Path, default=None,
                        help="also draw the physical-optics RCS of the catch-rain reflector against azimuth and elevation")
    args = parser.parse_args()
    if args.po_figure:
        po_figure(args.po_figure)
    from radcal.io.radar_png import decode_radar_png

    real = decode_radar_png(REALDATA / OXFORD, range_resolution_m=0.0438)
    real_empty = real.power[:, 3000:3700]  # 131-162 m: the emptiest part of the urban scan
    sim, empty = simulated()
    sim_empty_values = sim.power[empty]
    # reshape-free stats for the simulated mask: correlations need a rectangle, take the far bins
    far = sim.power[:, -150:]
    result = {
        "oxford": {"noise": noise_stats(real_empty), "points": point_widths(real.power, 90), "above": above(real.power)},
        "simulator": {
            "noise": {**noise_stats(far), "fraction_zero_all_empty_cells": round(float((sim_empty_values == 0).mean()), 3)},
            "points": point_widths(sim.power, 90),
            "above": above(sim.power),
        },
        "max": {"oxford": float(real.power.max()), "simulator": float(sim.power.max())},
        "note": "Oxford: urban street, 3768 bins (165 m); simulator: paper yard, 800 bins (35 m).",
    }
    if args.artefacts:
        art, art_empty = simulated(overrides=ARTEFACTS)
        result["simulator_artefacts"] = {
            "settings": ARTEFACTS,
            "noise": {**noise_stats(art.power[:, -150:]), "fraction_zero_all_empty_cells": round(float((art.power[art_empty] == 0).mean()), 3)},
            "points": point_widths(art.power, 90),
            "above": above(art.power),
            "max": float(art.power.max()),
        }  # fmt: skip
    print(json.dumps(result, indent=2))
    if args.figure:
        figure(real, real_empty, sim, sim_empty_values, args.figure)


def po_figure(path: Path) -> None:
    """RCS (dBsm, horizontal polarisation) of the catch-rain reflector, radcal.sim.rcs_po, with the
    home model's (radcal.sim.targets) beside it, over the elevations the radar sees a target at."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from radcal.io.atomic import write_with_atomic
    from radcal.sim.rcs_po import reflector_rcs_po_m2
    from radcal.sim.targets import SPEED_OF_LIGHT_M_S, catch_rain_rotation, reflector_rcs_m2

    az, el = np.meshgrid(np.radians(np.arange(0.0, 120.0, 0.1)), np.radians(np.arange(-10.0, 10.01, 0.05)))
    v = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], -1).reshape(-1, 3)
    e = np.stack([-np.sin(az), np.cos(az), 0 * az], -1).reshape(-1, 3)
    R = catch_rain_rotation()
    po = reflector_rcs_po_m2(v @ R, 0.2, SPEED_OF_LIGHT_M_S / 76.5e9, e @ R).reshape(az.shape)
    home = reflector_rcs_m2(v @ R, 0.2, 76.5e9).reshape(az.shape)
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.5), sharey=True)
    for ax, rcs, title in ((axes[0], po, "physical optics (rcs_po, HH)"), (axes[1], home, "home model (eight lobes + floor)")):
        im = ax.imshow(10 * np.log10(rcs), origin="lower", aspect="auto", extent=(0, 120, -10, 10), vmin=0, vmax=35, cmap="viridis")
        ax.set_title(title)
        ax.set_xlabel("azimuth (deg; repeats every 120)")
    fig.suptitle("RCS of the catch-rain octahedral reflector, a = 0.2 m, 76.5 GHz")
    axes[0].set_ylabel("view elevation (deg)")
    fig.colorbar(im, ax=axes, label="RCS (dBsm)")
    path.parent.mkdir(parents=True, exist_ok=True)
    write_with_atomic(path, lambda tmp: fig.savefig(tmp, dpi=80, format="png"))


def figure(real, real_empty, sim, sim_empty_values, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from radcal.io.atomic import write_with_atomic

    fig, axes = plt.subplots(2, 2, figsize=(13, 8))
    n = sim.num_bins
    axes[0, 0].imshow(real.power[:, :n], aspect="auto", cmap="gray", vmin=0, vmax=120, interpolation="nearest")
    axes[0, 0].set_title(f"Oxford CTS350-X scan, first {n} bins (35 m)")
    axes[0, 1].imshow(sim.power, aspect="auto", cmap="gray", vmin=0, vmax=120, interpolation="nearest")
    axes[0, 1].set_title("simulated scan (paper preset, at a stop)")
    for ax in axes[0]:
        ax.set_xlabel("range bin (0.0438 m)")
        ax.set_ylabel("azimuth row")
    bins = np.arange(0, 81)
    axes[1, 0].hist(real_empty.ravel(), bins=bins, density=True, alpha=0.6, label="Oxford, bins 3000-3700")
    axes[1, 0].hist(sim_empty_values, bins=bins, density=True, alpha=0.6, label="simulator, empty cells")
    axes[1, 0].set_yscale("log")
    axes[1, 0].set_xlabel("uint8 power (half dB)")
    axes[1, 0].set_title("empty cells: noise floor and speckle")
    axes[1, 0].legend()
    thr = np.arange(0, 160, 5)
    axes[1, 1].semilogy(thr, [(real.power > t).mean() for t in thr], label="Oxford (urban, 165 m)")
    axes[1, 1].semilogy(thr, [(sim.power > t).mean() for t in thr], label="simulator (yard, 35 m)")
    axes[1, 1].set_xlabel("threshold (uint8)")
    axes[1, 1].set_ylabel("fraction of cells above")
    axes[1, 1].legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    write_with_atomic(path, lambda tmp: fig.savefig(tmp, dpi=80, format="png"))


if __name__ == "__main__":
    main()
