from __future__ import annotations

import numpy as np

from radcal.config import StopsConfig
from radcal.frontend.stops import find_stops, static_windows_imu, static_windows_lidar

TRUE_WINDOWS_S = [(2.0, 5.0), (9.0, 11.5), (15.0, 18.0)]


def test_imu_windows_cover_true_stops_and_stay_inside(make_imu):
    imu = make_imu(TRUE_WINDOWS_S, 20.0)
    found = static_windows_imu(imu, StopsConfig())
    assert len(found) == 3
    for (a, b), (fa, fb) in zip(TRUE_WINDOWS_S, found):
        assert a * 1e6 <= fa and fb <= b * 1e6  # never a moving sample
        assert (fb - fa) >= 0.8 * (b - a) * 1e6


def test_imu_ignores_too_short_rest(make_imu):
    imu = make_imu([(2.0, 2.6)], 6.0)
    assert static_windows_imu(imu, StopsConfig(min_duration_s=1.0)) == []


def _lidar_trajectory(make_frame, pose, times_s, windows_s):
    """Sweeps at times_s: at rest inside windows, moving 1 m/s forward elsewhere."""
    frames = {}
    x = 0.0
    prev = times_s[0]
    for i, t in enumerate(times_s):
        if not any(a <= t <= b for a, b in windows_s) or not any(a <= prev <= b for a, b in windows_s):
            x += 1.0 * (t - prev)
        prev = t
        frames[int(t * 1e6)] = make_frame(pose([x, 0.2 * x, 0], [0, 0, 2 * x]), seed=i, t_us=int(t * 1e6))
    return frames


def test_stops_from_lidar_only(make_frame, pose):
    times = np.arange(0, 8.0, 0.5)
    windows = [(1.0, 3.0), (5.0, 7.5)]
    frames = _lidar_trajectory(make_frame, pose, times, windows)
    found = static_windows_lidar(list(frames), frames.__getitem__, StopsConfig(min_duration_s=1.0))
    assert found == [(1_000_000, 3_000_000), (5_000_000, 7_500_000)]


def test_find_stops_keeps_only_whole_scans(make_imu, make_frame, pose):
    imu = make_imu([(2.0, 5.0)], 8.0)
    frame = make_frame(pose([0, 0, 0], [0, 0, 0]))
    radar_t = [int(t * 1e6) for t in np.arange(0.0, 8.0, 0.25)]
    lidar_t = [int(t * 1e6) for t in np.arange(0.0, 8.0, 0.1)]
    result = find_stops(
        "s", imu, radar_t, lambda t: (t, t + 249_000), lidar_t, lambda t: frame, StopsConfig()
    )
    assert result.method == "imu+lidar" and len(result.stops) == 1
    stop = result.stops[0]
    assert all(stop.start_us <= t and t + 249_000 <= stop.end_us for t in stop.radar_timestamps_us)
    assert all(2_000_000 <= t and t + 100_000 <= 5_000_000 for t in stop.lidar_timestamps_us)
    assert len(stop.radar_timestamps_us) >= 9


def test_find_stops_rejects_imu_rest_while_lidar_moves(make_imu, make_frame, pose):
    imu = make_imu([(1.0, 4.0)], 5.0)  # IMU sees rest: constant velocity
    frames = {int(t * 1e6): make_frame(pose([0.5 * t, 0, 0], [0, 0, 0]), seed=i) for i, t in enumerate(np.arange(0, 5, 0.1))}
    radar_t = [int(t * 1e6) for t in np.arange(0.0, 5.0, 0.25)]
    result = find_stops("s", imu, radar_t, lambda t: (t, t + 249_000), list(frames), frames.__getitem__, StopsConfig())
    assert result.stops == ()
    assert "the lidar moved" in result.rejected[0]
