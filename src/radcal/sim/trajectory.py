"""The robot's stop-and-go trajectory in a simulated scene: T_scene_lidar at any time.

The robot is planar (flat ground, lidar `height_m` above it), drives straight between stops with a
trapezoidal speed profile (ramp up, cruise, brake) and turns while it drives; at stops it is
exactly still.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from radcal.sim.presets import SimConfig

FloatArray = NDArray[np.float64]


@dataclass
class Trajectory:
    """Piecewise motion of the lidar frame: drive segments and stops, contiguous in time.

    Segment k runs from t0_s[k] for duration_s[k], from (xy0, yaw0) to (xy1, yaw1); a stop has
    equal ends. Times are seconds from the scene's start.
    """

    t0_s: FloatArray
    duration_s: FloatArray
    xy0: FloatArray  # (S, 2)
    xy1: FloatArray
    yaw0: FloatArray
    yaw1: FloatArray
    ramp_s: float
    height_m: float
    stops_s: FloatArray  # (P, 2) start, end of each stop

    @property
    def end_s(self) -> float:
        return float(self.t0_s[-1] + self.duration_s[-1])

    def _profile(self, t_s: NDArray[np.floating]) -> tuple[NDArray[np.int64], FloatArray, FloatArray, FloatArray]:
        """Segment index and normalised progress u, du/dt, d2u/dt2 at times t_s."""
        t = np.clip(np.asarray(t_s, dtype=float), 0.0, self.end_s)
        k = np.clip(np.searchsorted(self.t0_s, t, side="right") - 1, 0, len(self.t0_s) - 1)
        T = self.duration_s[k]
        tau = t - self.t0_s[k]
        r = np.minimum(self.ramp_s, T / 2.0)
        vp = 1.0 / (T - r)  # peak normalised speed: the trapezoid covers u = 0..1
        a = vp / r
        up = tau < r
        down = tau > T - r
        u = np.where(up, 0.5 * a * tau**2, vp * (tau - r / 2.0))
        u = np.where(down, 1.0 - 0.5 * a * (T - tau) ** 2, u)
        du = np.where(up, a * tau, np.where(down, a * (T - tau), vp))
        ddu = np.where(up, a, np.where(down, -a, 0.0))
        return k, np.clip(u, 0.0, 1.0), du, ddu

    def planar(self, t_s: NDArray[np.floating]) -> dict[str, FloatArray]:
        """xy (N, 2), yaw (N,), their first and second time derivatives at times t_s."""
        k, u, du, ddu = self._profile(t_s)
        dxy = self.xy1[k] - self.xy0[k]
        dyaw = self.yaw1[k] - self.yaw0[k]
        return {
            "xy": self.xy0[k] + u[:, None] * dxy,
            "yaw": self.yaw0[k] + u * dyaw,
            "vxy": du[:, None] * dxy,
            "yaw_rate": du * dyaw,
            "axy": ddu[:, None] * dxy,
            "yaw_acc": ddu * dyaw,
        }

    def T_scene_lidar(self, t_s: FloatArray) -> FloatArray:
        """(N, 4, 4) lidar poses at times t_s (seconds)."""
        p = self.planar(np.atleast_1d(t_s))
        n = len(p["yaw"])
        c, s = np.cos(p["yaw"]), np.sin(p["yaw"])
        T = np.zeros((n, 4, 4))
        T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = c, -s, s, c
        T[:, 2, 2] = 1.0
        T[:, 3, 3] = 1.0
        T[:, :2, 3] = p["xy"]
        T[:, 2, 3] = self.height_m
        return T

    def is_static(self, t_s: FloatArray) -> NDArray[np.bool_]:
        t = np.asarray(t_s, dtype=float)[..., None]
        return np.any((t >= self.stops_s[:, 0]) & (t <= self.stops_s[:, 1]), axis=-1)



def segment_duration(cfg: SimConfig, dist: float, dyaw: float) -> float:
    m = cfg.motion
    return max(dist / m.max_speed_m_s, abs(dyaw) / m.max_yaw_rate_rad_s, m.ramp_s) + m.ramp_s


def make_trajectory(cfg: SimConfig, stop_poses: FloatArray, rng: np.random.Generator) -> Trajectory:
    """Start 3-5 m before the first stop, visit every stop, leave 3-5 m after the last."""
    m = cfg.motion

    def offset(pose: FloatArray) -> FloatArray:
        a = rng.uniform(0, 2 * np.pi)
        d = rng.uniform(3.0, 5.0)
        return np.array([pose[0] + d * np.cos(a), pose[1] + d * np.sin(a), pose[2] + rng.uniform(-0.5, 0.5)])

    waypoints = [offset(stop_poses[0]), *stop_poses, offset(stop_poses[-1])]
    t0, dur, xy0, xy1, yaw0, yaw1, stops = [], [], [], [], [], [], []
    t = 0.0
    for i in range(len(waypoints) - 1):
        a, b = waypoints[i], waypoints[i + 1]
        dyaw = float(np.angle(np.exp(1j * (b[2] - a[2]))))  # turn the short way
        T = segment_duration(cfg, float(np.linalg.norm(b[:2] - a[:2])), dyaw)
        t0.append(t), dur.append(T), xy0.append(a[:2]), xy1.append(b[:2]), yaw0.append(a[2]), yaw1.append(a[2] + dyaw)  # type: ignore[func-returns-value]  # a row of appends
        waypoints[i + 1] = np.array([b[0], b[1], a[2] + dyaw])
        t += T
        if i < len(waypoints) - 2:  # a stop at waypoint i + 1
            p = waypoints[i + 1]
            t0.append(t), dur.append(m.stop_duration_s), xy0.append(p[:2]), xy1.append(p[:2]), yaw0.append(p[2]), yaw1.append(p[2])  # type: ignore[func-returns-value]  # a row of appends
            stops.append((t, t + m.stop_duration_s))
            t += m.stop_duration_s
    return Trajectory(
        t0_s=np.array(t0), duration_s=np.array(dur), xy0=np.array(xy0), xy1=np.array(xy1),
        yaw0=np.array(yaw0), yaw1=np.array(yaw1), ramp_s=m.ramp_s, height_m=cfg.lidar.height_m,
        stops_s=np.array(stops),
    )  # fmt: skip
