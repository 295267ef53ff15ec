"""Static stops: the windows in which the rig stood still, and the sensor data wholly inside them.

Only data taken at rest is undistorted (a Navtech turn takes 0.25 s, a lidar sweep 0.1 s), so a
stop keeps only the radar scans whose first and last azimuth lie inside the window and the lidar
sweeps that start and end inside it. Windows come from the IMU (angular rate and the change of the
specific-force vector); without an IMU, from the lidar motion between consecutive sweeps.
An accelerometer cannot tell rest from constant velocity, so IMU windows are verified with the
lidar (first and last sweep of the window registered to each other) when `verify_with_lidar`.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import uniform_filter1d

from radcal.config import StopsConfig
from radcal.geometry import rotation_angle_deg
from radcal.types import ImuData, LidarFrame, Stop, StopsResult, Window  # noqa: F401  (StopsResult, Window: in radcal.types since issue 21)

log = logging.getLogger(__name__)

def _runs(mask: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """(first, last) index of every run of True in mask."""
    padded = np.concatenate([[False], mask, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    return [(int(a), int(b) - 1) for a, b in zip(edges[::2], edges[1::2])]


def _trailing_and_leading_means(x: NDArray[np.float64], n: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Means of x over the n samples ending at and starting at each sample (shorter at the ends)."""
    c = np.concatenate([np.zeros((1, x.shape[1])), np.cumsum(x, axis=0)])
    i = np.arange(len(x))
    lo = np.maximum(i - n + 1, 0)
    hi = np.minimum(i + n, len(x))
    before = (c[i + 1] - c[lo]) / (i + 1 - lo)[:, None]
    after = (c[hi] - c[i]) / (hi - i)[:, None]
    return before, after


def static_mask_imu(imu: ImuData, config: StopsConfig) -> NDArray[np.bool_]:
    """(S,) True where the IMU is at rest: small smoothed angular rate and a steady specific force.

    Smoothing over `smoothing_s` keeps white sensor noise from splitting a window; the specific
    force is compared with its own smoothed value over a longer span, so a robot braking or
    accelerating shows up whatever the (unknown) mounting of the IMU and the local gravity.
    """
    t_s = (imu.t_us - imu.t_us[0]) * 1e-6
    if len(t_s) < 3:
        return np.zeros(len(t_s), dtype=bool)
    dt = float(np.median(np.diff(t_s)))
    if not dt > 0:
        return np.zeros(len(t_s), dtype=bool)
    n_short = max(1, int(round(config.smoothing_s / dt)))
    n_long = max(n_short, int(round(config.min_duration_s / dt)))
    gyro = uniform_filter1d(imu.gyro.astype(float), n_short, axis=0, mode="nearest")
    accel = uniform_filter1d(imu.accel.astype(float), n_short, axis=0, mode="nearest")
    gravity = float(np.median(np.linalg.norm(imu.accel, axis=1)))
    rate_ok = np.linalg.norm(gyro, axis=1) < config.max_angular_rate_rad_s
    # Steady against the mean of the span before or the span after each sample: a centred mean
    # would mix in the motion next to a window's ends and eat half a span off every stop.
    before, after = _trailing_and_leading_means(imu.accel.astype(float), n_long)
    dev = np.minimum(np.linalg.norm(accel - before, axis=1), np.linalg.norm(accel - after, axis=1))
    steady = dev < config.max_accel_deviation_m_s2
    magnitude_ok = np.abs(np.linalg.norm(accel, axis=1) - gravity) < config.max_accel_deviation_m_s2
    return rate_ok & steady & magnitude_ok


def windows_from_mask(
    t_us: NDArray[np.int64], mask: NDArray[np.bool_], min_duration_s: float, margin_us: int = 0
) -> list[Window]:
    """Windows of consecutive True samples at least min_duration_s long, then shrunk by margin_us at each end."""
    out: list[Window] = []
    for a, b in _runs(mask):
        start, end = int(t_us[a]), int(t_us[b])
        if end - start >= min_duration_s * 1e6 and end - start > 2 * margin_us:
            out.append((start + margin_us, end - margin_us))
    return out


def static_windows_imu(imu: ImuData, config: StopsConfig) -> list[Window]:
    """Static windows from the IMU; each end is pulled in by the smoothing span (the filter blurs edges)."""
    mask = static_mask_imu(imu, config)
    margin = int(config.smoothing_s * 1e6)
    return windows_from_mask(imu.t_us, mask, config.min_duration_s, margin)


def lidar_motion(
    xyz_a: NDArray[np.float64], xyz_b: NDArray[np.float64], voxel_m: float, num_threads: int = 1
) -> tuple[float, float]:
    """(translation in metres, rotation in degrees) of sweep b relative to sweep a (small_gicp GICP)."""
    import small_gicp

    result = small_gicp.align(
        np.asarray(xyz_a, dtype=np.float64),
        np.asarray(xyz_b, dtype=np.float64),
        registration_type="GICP",
        downsampling_resolution=voxel_m,
        max_correspondence_distance=5 * voxel_m,
        num_threads=num_threads,
        max_iterations=30,
    )
    T = np.asarray(result.T_target_source)
    return float(np.linalg.norm(T[:3, 3])), rotation_angle_deg(np.eye(3), T[:3, :3])


def _is_still(motion: tuple[float, float], config: StopsConfig) -> bool:
    return motion[0] < config.lidar_motion_threshold_m and motion[1] < config.lidar_motion_threshold_deg


def static_windows_lidar(
    lidar_t_us: Sequence[int], load_lidar: Callable[[int], LidarFrame], config: StopsConfig
) -> list[Window]:
    """Static windows from lidar motion between consecutive sweeps (no IMU).

    Sweeps are loaded one pair at a time (streaming); a window spans the first to the last
    timestamp of a run of sweeps that did not move relative to their predecessor.
    """
    t = np.asarray(sorted(int(x) for x in lidar_t_us), dtype=np.int64)
    if len(t) < 2:
        return []
    still = np.zeros(len(t) - 1, dtype=bool)
    prev = load_lidar(int(t[0])).xyz
    for i in range(1, len(t)):
        cur = load_lidar(int(t[i])).xyz
        still[i - 1] = _is_still(lidar_motion(prev, cur, config.lidar_voxel_m), config)
        prev = cur
    out: list[Window] = []
    for a, b in _runs(still):  # pair a..b still: sweeps a..b+1 at rest
        start, end = int(t[a]), int(t[b + 1])
        if end - start >= config.min_duration_s * 1e6:
            out.append((start, end))
    return out


def frame_period_us(timestamps_us: Sequence[int], default_us: int) -> int:
    """Smallest spacing of consecutive timestamps: the duration of one sweep/turn.

    Not the median: a recording may keep only the frames around its stops (the simulator does).
    """
    d = np.diff(np.unique(np.asarray(timestamps_us, dtype=np.int64)))
    return int(d.min()) if len(d) else default_us


def sensor_data_in_window(
    window: Window,
    radar_spans_us: Sequence[tuple[int, int]],
    lidar_t_us: Sequence[int],
    lidar_period_us: int,
) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """Radar scans (by first-azimuth timestamp) and lidar sweeps lying wholly inside the window."""
    start, end = window
    radar = tuple(int(a) for a, b in radar_spans_us if a >= start and b <= end)
    lidar = tuple(int(t) for t in lidar_t_us if t >= start and t + lidar_period_us <= end)
    return radar, lidar


def find_stops(
    scene: str,
    imu: ImuData | None,
    radar_t_us: Sequence[int] | NDArray[np.int64],
    radar_span: Callable[[int], tuple[int, int]],
    lidar_t_us: Sequence[int] | NDArray[np.int64],
    load_lidar: Callable[[int], LidarFrame],
    config: StopsConfig,
) -> StopsResult:
    """Stops of one scene: static windows, verified, each with its radar scans and lidar sweeps.

    `radar_span(t_us)` gives the (first, last) azimuth timestamps of the scan named t_us; it is
    only asked for scans that start inside a window. A window without a whole radar scan and a
    whole lidar sweep gives no stop (said in `rejected`).
    """
    warnings: list[str] = []
    rejected: list[str] = []
    lidar_t = sorted(int(x) for x in lidar_t_us)
    radar_t = sorted(int(x) for x in radar_t_us)
    lidar_period = frame_period_us(lidar_t, 100_000)
    if imu is not None and len(imu.t_us) > 2:
        windows = static_windows_imu(imu, config)
        method = "imu+lidar" if config.verify_with_lidar else "imu"
    else:
        windows = static_windows_lidar(lidar_t, load_lidar, config)
        method = "lidar"
    stops: list[Stop] = []
    for start, end in windows:
        candidates = [t for t in radar_t if start <= t <= end]
        spans = [radar_span(t) for t in candidates]
        radar, lidar = sensor_data_in_window((start, end), spans, lidar_t, lidar_period)
        what = f"{scene}: static window {start}-{end} us"
        if not radar or not lidar:
            rejected.append(f"{what}: no {'radar scan' if not radar else 'lidar sweep'} wholly inside it")
            continue
        if method == "imu+lidar" and len(lidar) >= 2:
            motion = lidar_motion(load_lidar(lidar[0]).xyz, load_lidar(lidar[-1]).xyz, config.lidar_voxel_m)
            if not _is_still(motion, config):
                rejected.append(
                    f"{what}: the lidar moved {motion[0] * 100:.1f} cm / {motion[1]:.2f} deg within it "
                    "(IMU at rest but the rig was moving)"
                )
                continue
        stops.append(Stop(scene, len(stops), start, end, radar, lidar))
    for r in rejected:  # info: they travel in the result ("moved" ones as warnings), and the CLI prints them once
        log.info(r)
    if not stops:
        warnings.append(f"{scene}: no stop found ({len(windows)} static windows by {method})")
    return StopsResult(scene, tuple(stops), method, tuple(windows), tuple(warnings), tuple(rejected))
