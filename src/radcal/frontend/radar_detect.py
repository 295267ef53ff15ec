"""Radar target returns: find each target's return in a polar scan near where the guess puts it.

Per stop and target, the current extrinsic guess predicts range and azimuth. In a window around
that prediction the scan is thresholded (CA-CFAR along range, or a fixed level); the strongest
cell above threshold is the return, and its centre is refined to sub-bin accuracy (RadarDetectConfig.range_refine, azimuth_refine): the power centroid of the contiguous
cells within `centroid_drop_db` of the peak (default), or a parabola through the peak and its
two neighbours on the log-power values (exact for a Gaussian lobe, but it sticks to the first
cell of a flat top, which the half-dB encoding of a Navtech value makes common).

A return is rejected (with the reason) when it is too weak (no cell above threshold, or in no more
than half of a stop's scans: detect_in_scans), saturated
(the peak is clipped, so its shape and centre are wrong), on the window's edge (the true peak
may be outside it), or ambiguous (a second, separate return almost as strong in the window).
"""  # noqa: E501

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from radcal.config import RadarDetectConfig
from radcal.geometry import cartesian_to_polar, transform_points, wrap_angle
from radcal.types import RadarScan

FloatArray = NDArray[np.float64]
DEFAULT_AZIMUTH_BEAMWIDTH_RAD = float(np.radians(1.8))  # Navtech's, what dataset.yaml defaults to


@dataclass(frozen=True)
class RadarReturn:
    """One target's return in one scan: sub-bin centre and the peak's cell."""

    range_m: float
    azimuth_rad: float
    peak_value: float  # as read (Navtech: half-dB steps)
    snr_db: float  # peak over the CFAR noise estimate (or over the window median, fixed mode)
    row: int
    bin: int


@dataclass(frozen=True)
class Rejection:
    reason: str  # "weak", "saturated", "edge", "ambiguous", "outside"
    detail: str


def predict_polar(T_radar_lidar: FloatArray, T_lidar_target: FloatArray) -> tuple[float, float, float]:
    """(range_m, azimuth_rad, elevation_rad) of a target's centre in the radar frame."""
    p = transform_points(T_radar_lidar @ T_lidar_target, np.zeros((1, 3)))
    r, az, el = cartesian_to_polar(p)
    return float(r[0]), float(az[0]), float(el[0])


def _db(value: NDArray | float) -> FloatArray:
    """Power in dB of a Navtech value (20 log10 of power counts, so half-dB steps)."""
    return np.asarray(value, dtype=np.float64) / 2.0


def cfar_threshold_db(power_db: FloatArray, guard: int, train: int, scale_db: float) -> FloatArray:
    """Smallest-of cell-averaging CFAR along range, per row: (A, B) dB in, (A, B) dB threshold out.

    The noise estimate is the smaller of the mean linear power of the `train` cells before and
    after each cell (beyond `guard` cells), times `scale_db`. Smallest-of rather than plain
    averaging because a second reflector or a pole within the training span would otherwise
    raise the threshold over the target itself (measured: two returns 0.6 m apart both missed).
    """
    lin = 10.0 ** (power_db / 10.0)
    B = lin.shape[1]
    c = np.concatenate([np.zeros((lin.shape[0], 1)), np.cumsum(lin, axis=1)], axis=1)
    i = np.arange(B)

    def mean(lo: NDArray[np.int64], hi: NDArray[np.int64]) -> FloatArray:  # mean of bins [lo, hi)
        lo, hi = np.clip(lo, 0, B), np.clip(hi, 0, B)
        n = np.maximum(hi - lo, 1)
        out = (c[:, hi] - c[:, lo]) / n
        return np.where(hi - lo > 0, out, np.inf)

    before = mean(i - guard - train, i - guard)
    after = mean(i + guard + 1, i + guard + 1 + train)
    noise = np.minimum(before, after)
    noise = np.where(np.isfinite(noise), noise, np.nanmax(np.where(np.isfinite(before), before, 0)))
    return 10.0 * np.log10(np.maximum(noise, 1e-12)) + scale_db


def _parabola_offset(y_m: float, y_0: float, y_p: float) -> float:
    """Vertex offset in (-0.5, 0.5) steps of a parabola through (-1, y_m), (0, y_0), (1, y_p)."""
    den = y_m - 2.0 * y_0 + y_p
    if den >= 0:  # flat or not a maximum: no refinement
        return 0.0
    return float(np.clip(0.5 * (y_m - y_p) / den, -0.5, 0.5))


def _centroid_offset(values_db: FloatArray, i: int, drop_db: float, max_cells: int | None = None) -> float:
    """Offset (in cells) of the power centroid of the contiguous cells within drop_db of the peak at i.

    Half-dB encoding flattens a strong return's top over several range bins; a parabola through
    three of them sticks to the first, the centroid of the plateau does not.
    `max_cells` caps how far either side it looks (azimuth rows are few and wide).
    """
    level = float(values_db[i]) - drop_db
    n = len(values_db)
    reach = n if max_cells is None else max_cells
    lo = i
    while lo > 0 and i - lo < reach and values_db[lo - 1] >= level:
        lo -= 1
    hi = i
    while hi < n - 1 and hi - i < reach and values_db[hi + 1] >= level:
        hi += 1
    w = 10.0 ** (np.asarray(values_db[lo : hi + 1], dtype=float) / 10.0)
    return float(np.sum(w * np.arange(lo - i, hi - i + 1)) / np.sum(w))


def window_rows(scan: RadarScan, azimuth_rad: float, half_width_rad: float) -> NDArray[np.int64]:
    """Rows whose azimuth lies within half_width_rad of azimuth_rad, in angular order."""
    d = wrap_angle(scan.azimuth_rad - azimuth_rad)
    rows = np.flatnonzero(np.abs(d) <= half_width_rad)
    return rows[np.argsort(d[rows])]


def detect_return(
    scan: RadarScan, range_m: float, azimuth_rad: float, config: RadarDetectConfig,
    azimuth_beamwidth_rad: float = DEFAULT_AZIMUTH_BEAMWIDTH_RAD,
) -> RadarReturn | Rejection:
    """The target's return nearest (range_m, azimuth_rad), or why there is none (module docstring)."""
    rows = window_rows(scan, azimuth_rad, np.radians(config.search_window_deg))
    rng = scan.range_m
    lo = int(np.searchsorted(rng, range_m - config.search_window_m))
    hi = int(np.searchsorted(rng, range_m + config.search_window_m))
    if len(rows) < 3 or hi - lo < 3:
        return Rejection("outside", f"predicted at {range_m:.2f} m, outside the scan's {scan.max_range_m:.1f} m")
    pad = config.cfar_guard_bins + config.cfar_train_bins
    a, b = max(lo - pad, 0), min(hi + pad, scan.num_bins)
    # Pad the rows by one on each side so the azimuth parabola has neighbours at the window's edge.
    all_rows = _extend_rows(scan, rows)
    block_db = _db(scan.power[np.ix_(all_rows, np.arange(a, b))])
    if config.method == "cfar":
        threshold = cfar_threshold_db(block_db, config.cfar_guard_bins, config.cfar_train_bins, config.cfar_scale_db)
    else:
        threshold = np.full_like(block_db, _db(config.fixed_threshold))
    win = block_db[1:-1, lo - a : hi - a]
    above = win > threshold[1:-1, lo - a : hi - a]
    if not above.any():
        return Rejection("weak", f"no cell above the {config.method} threshold within the window (peak {win.max():.1f} dB)")
    masked = np.where(above, win, -np.inf)
    i0, j0 = np.unravel_index(int(np.argmax(masked)), masked.shape)
    i, j = int(i0), int(j0)
    peak_db = float(win[i, j])
    if scan.power[rows[i], lo + j] >= config.saturation_value:
        return Rejection("saturated", f"peak value {float(scan.power[rows[i], lo + j]):.0f} at the saturation level")
    top = _compressed_top(scan, rows, win, i, j, azimuth_beamwidth_rad, config.ambiguity_guard_bins)
    if top is not None:  # compressed: the flat top's centre, not its first cell; its spread lobe is its own
        i, j = top
        masked = np.where(_own_lobe(win, i, j, config.ambiguity_db), -np.inf, masked)
    if j == 0 or j == win.shape[1] - 1 or i == 0 or i == win.shape[0] - 1:
        return Rejection("edge", "strongest return on the search window's edge")
    second = _second_peak_db(masked, i, j, config)
    if second is not None and peak_db - second < config.ambiguity_db:
        return Rejection("ambiguous", f"a second return {peak_db - second:.1f} dB weaker lies in the window")
    # Sub-bin centre: parabolas in log power through the peak's neighbours.
    bi = i + 1  # row index into block_db (one padding row)
    bj = lo - a + j
    if config.range_refine == "centroid":
        dr = _centroid_offset(block_db[bi, :], bj, config.centroid_drop_db)
    else:
        dr = _parabola_offset(block_db[bi, bj - 1], block_db[bi, bj], block_db[bi, bj + 1])
    if top is not None:  # a flat top has no parabola: the centroid of its rows, as symmetric as the beam
        da = _centroid_offset(block_db[:, bj], bi, config.centroid_drop_db)
    elif config.azimuth_refine == "centroid":
        da = _centroid_offset(block_db[:, bj], bi, config.centroid_drop_db, max_cells=1)
    else:
        da = _parabola_offset(block_db[bi - 1, bj], block_db[bi, bj], block_db[bi + 1, bj])
    az_m, az_0, az_p = (scan.azimuth_rad[all_rows[bi + k]] for k in (-1, 0, 1))
    step = wrap_angle(az_p - az_m) / 2.0
    centre_az = float(wrap_angle(az_0 + da * step))
    centre_r = float(rng[lo + j] + dr * scan.range_resolution_m)
    noise_db = float(threshold[bi, bj] - (config.cfar_scale_db if config.method == "cfar" else 0.0))
    if config.method != "cfar":
        noise_db = float(np.median(block_db))
    return RadarReturn(centre_r, centre_az, float(scan.power[rows[i], lo + j]), peak_db - noise_db, int(rows[i]), int(lo + j))


def _compressed_top(scan: RadarScan, rows: NDArray[np.int64], win: FloatArray, i: int | np.integer, j: int | np.integer,
                    azimuth_beamwidth_rad: float, return_bins: int) -> tuple[int, int] | None:  # fmt: skip
    """(row, bin) of the centre of a compressed return's flat top (the cells within one encoding
    step of the peak joined to it), or None when the top is no wider in azimuth than an unclipped beam's
    (antenna.flat_top_limit_rad) and narrower in range than a whole return (`return_bins`, the
    ambiguity guard: measured, unclipped tops span <= 5 bins, compressed ones 8-14 on the simulator's
    compressing receiver): then the peak cell itself says where the return is."""
    from scipy import ndimage

    from radcal.antenna import flat_top_limit_rad

    top, _ = ndimage.label(win >= win[i, j] - float(_db(1.0)))  # one encoding step: a compressed top reads one value
    ti, tj = np.nonzero(top == top[i, j])
    span = float(np.ptp(np.unwrap(scan.azimuth_rad[rows[ti]])))
    wide = span > flat_top_limit_rad(azimuth_beamwidth_rad, 2 * np.pi / max(len(scan.azimuth_rad), 1))
    if not wide and np.ptp(tj) + 1 < return_bins:
        return None
    ci = int(np.rint(np.median(ti)))
    return ci, int(np.rint(np.median(tj[ti == ci] if np.any(ti == ci) else tj)))


def _own_lobe(win: FloatArray, i: int | np.integer, j: int | np.integer, depth_db: float) -> NDArray[np.bool_]:
    """The cells within depth_db of the peak (i, j) joined to it: no valley that deep parts them from
    the peak, so they are this return's own, however far a compressed receiver spread it."""
    from scipy import ndimage

    lobe, _ = ndimage.label(win >= win[i, j] - depth_db)
    return np.asarray(lobe == lobe[i, j])


def _extend_rows(scan: RadarScan, rows: NDArray[np.int64]) -> NDArray[np.int64]:
    """rows with one more row on each side (the azimuth neighbours, wrapping around the turn)."""
    order = np.argsort(scan.azimuth_rad)
    pos = {int(r): k for k, r in enumerate(order)}
    n = len(order)
    first, last = pos[int(rows[0])], pos[int(rows[-1])]
    return np.concatenate([[order[(first - 1) % n]], rows, [order[(last + 1) % n]]]).astype(np.int64)


def _second_peak_db(masked: FloatArray, i: int | np.integer, j: int | np.integer, config: RadarDetectConfig) -> float | None:
    """Strongest above-threshold cell outside the main return's own lobe (range and azimuth)."""
    m = masked.copy()
    gr = config.ambiguity_guard_bins
    ga = config.ambiguity_guard_rows
    m[max(i - ga, 0) : i + ga + 1, max(j - gr, 0) : j + gr + 1] = -np.inf
    best = float(m.max()) if m.size else -np.inf
    return None if not np.isfinite(best) else best


def detect_in_scans(
    scans: list[RadarScan], range_m: float, azimuth_rad: float, config: RadarDetectConfig,
    azimuth_beamwidth_rad: float = DEFAULT_AZIMUTH_BEAMWIDTH_RAD,
) -> tuple[RadarReturn | None, list[RadarReturn], list[Rejection]]:
    """Detect in every scan of a stop; the centre is the mean of the scans that agree.

    Scans of one stop see the same geometry, so their centres should agree to noise; one that
    differs by more than a range bin or a fifth of a beamwidth from the median is dropped. The
    centre needs more than half of the stop's scans: a static return that most repeats of the
    same view do not show is at the noise threshold, and its centre is the noise's (measured on
    tuned `tripod`: none inside the beam, |azimuth error| median 0.11-0.22 deg against 0.01-0.02).
    """
    found: list[RadarReturn] = []
    rejected: list[Rejection] = []
    for scan in scans:
        r = detect_return(scan, range_m, azimuth_rad, config, azimuth_beamwidth_rad)
        (found if isinstance(r, RadarReturn) else rejected).append(r)  # type: ignore[arg-type]  # the list is picked by r's type
    if not found:
        return None, found, rejected
    med_r = float(np.median([f.range_m for f in found]))
    med_a = float(np.median([f.azimuth_rad for f in found]))
    agree = [
        f
        for f in found
        if abs(f.range_m - med_r) <= 2 * scans[0].range_resolution_m and abs(wrap_angle(f.azimuth_rad - med_a)) <= np.radians(0.4)
    ]
    if not agree:  # two scans' detections far apart (a stripe, a ghost): the median lies between them
        spread = ", ".join(f"{f.range_m:.2f} m" for f in found)
        return None, [], [*rejected, Rejection("ambiguous", f"the stop's {len(found)} detections disagree ({spread})")]
    if 2 * len(agree) <= len(scans):  # not repeated by most of the stop's scans: a peak at the threshold
        return None, [], [*rejected, Rejection("weak", f"found in only {len(agree)} of the stop's {len(scans)} scans")]
    r = float(np.mean([f.range_m for f in agree]))  # type: ignore[assignment]  # r now the mean range (m)
    az = float(wrap_angle(med_a + np.mean([wrap_angle(f.azimuth_rad - med_a) for f in agree])))
    best = max(agree, key=lambda f: f.snr_db)
    return RadarReturn(r, az, best.peak_value, best.snr_db, best.row, best.bin), agree, rejected  # type: ignore[arg-type]  # r: the float above
