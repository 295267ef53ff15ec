"""simulate_problem's observations of one stop: which targets the lidar sees, the radar peak near
where the truth puts each and its sub-cell refinement, the lidar fit's noise, and the scan's cells
around the measured centre as energy samples."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from radcal.geometry import invert_transform
from radcal.sim.presets import ProblemSpec, SimConfig
from radcal.sim.scene import Scene

if TYPE_CHECKING:  # the simulators are imported lazily, where they run
    from radcal.sim.lidar import LidarSimulator
    from radcal.sim.radar import RadarSimulator


def _refine_peak(values: np.ndarray, i: int) -> float:
    """Sub-cell offset of the peak at index i: the power centroid of the contiguous cells within
    3 dB (6 half-dB steps) of it. The half-dB encoding makes a strong peak's top flat over several
    bins, where a parabola through three cells would stick to the first of them."""
    level = float(values[i]) - 6.0
    lo, hi = i, i
    while lo > 0 and values[lo - 1] >= level:
        lo -= 1
    while hi < len(values) - 1 and values[hi + 1] >= level:
        hi += 1
    w = 10.0 ** (np.asarray(values[lo : hi + 1], dtype=float) / 20.0)
    return float(np.sum(w * np.arange(lo - i, hi - i + 1)) / np.sum(w))


@dataclass
class Observations:
    """The problem's per-observation columns and energy samples as the stops add them."""

    scene: list[str] = field(default_factory=list)
    stop: list[int] = field(default_factory=list)
    target: list[int] = field(default_factory=list)
    T: list[np.ndarray] = field(default_factory=list)
    range_m: list[float] = field(default_factory=list)
    azimuth_rad: list[float] = field(default_factory=list)
    samples_obs: list[np.ndarray] = field(default_factory=list)
    samples_xyz: list[np.ndarray] = field(default_factory=list)
    samples_e: list[np.ndarray] = field(default_factory=list)
    clutter_peaks: int = 0


@dataclass(frozen=True)
class StopView:
    """What one stop's observations are made from: the scene's simulators, the stop's lidar pose and radar scan."""

    cfg: SimConfig
    radar: RadarSimulator
    lidar: LidarSimulator
    scene: Scene
    T_scene_lidar: np.ndarray
    scan: np.ndarray
    T_radar_lidar: np.ndarray

    @property
    def A(self) -> int:
        return self.radar.spec.num_azimuths


def _lidar_sees(view: StopView, c: np.ndarray, dist: float) -> bool:
    """The target centre c (lidar frame) is inside the lidar's beams and range, and nothing is in front of it."""
    from radcal.sim.lidar import OS1_128_BEAM_ALTITUDE_DEG

    alt_lo, alt_hi = np.radians(min(OS1_128_BEAM_ALTITUDE_DEG)), np.radians(max(OS1_128_BEAM_ALTITUDE_DEG))
    alt = np.arcsin(c[2] / dist)
    if not (alt_lo <= alt <= alt_hi) or dist > view.cfg.lidar.max_range_m:
        return False
    T_scene_lidar = view.T_scene_lidar
    t_hit, _, _ = view.lidar.cast(T_scene_lidar[None, :3, 3], (T_scene_lidar[:3, :3] @ (c / dist))[None])
    return not (np.isfinite(t_hit[0]) and t_hit[0] < dist - 1.5 * view.scene.circumradius_m)


def _radar_peak(view: StopView, p: np.ndarray, az_true: float) -> tuple[int, int] | None:
    """(row, bin) of the scan's strongest cell in a window around the true centre p (radar frame), or None below min_peak_snr_db."""
    scan, A, B = view.scan, view.A, view.radar.spec.num_bins
    res = view.radar.spec.range_resolution_m
    row0 = int(np.round(np.mod(-az_true / (2 * np.pi) * A, A)))
    bin0 = int(np.floor(np.linalg.norm(p) / res))
    win_rows = (row0 + np.arange(-3, 4)) % A
    win_bins = np.clip(bin0 + np.arange(-11, 12), 0, B - 1)
    win = scan[np.ix_(win_rows, win_bins)]
    i, j = np.unravel_index(int(np.argmax(win)), win.shape)
    noise_db = 10.0 * np.log10(view.cfg.radar.noise_mean_counts)
    if win[i, j] / 2.0 - noise_db < view.cfg.problem.min_peak_snr_db:
        return None
    return int(win_rows[i]), int(win_bins[j])


def _refined_centre(view: StopView, peak_row: int, peak_bin: int) -> tuple[float, float]:
    """(range_m, azimuth_rad) of the peak refined to sub-cell by _refine_peak in range and azimuth."""
    scan, A, res = view.scan, view.A, view.radar.spec.range_resolution_m
    d_bin = _refine_peak(scan[peak_row], peak_bin)
    col = scan[(peak_row + np.arange(-1, 2)) % A, peak_bin]
    d_row = _refine_peak(col, 1)
    range_m = (peak_bin + d_bin + 0.5) * res
    az_m = float(view.radar.row_azimuth[peak_row] - d_row * 2.0 * np.pi / A)  # rows run clockwise
    return range_m, az_m


def _noisy_pose(T_lt: np.ndarray, c: np.ndarray, r_noise: np.random.Generator, pspec: ProblemSpec) -> np.ndarray:
    """T_lidar_target with the lidar target fit's noise, in the lidar frame (rotation drawn first, then position)."""
    from scipy.spatial.transform import Rotation

    dR = Rotation.from_rotvec(np.radians(r_noise.normal(0.0, pspec.target_rotation_noise_deg, 3))).as_matrix()
    T_meas = T_lt.copy()
    T_meas[:3, :3] = T_lt[:3, :3] @ dR
    T_meas[:3, 3] = c + r_noise.normal(0.0, pspec.target_position_noise_m, 3)
    return T_meas


def _cells_near(view: StopView, peak_row: int, peak_bin: int, range_m: float, az_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(xyz in the radar frame, energy) of the scan's cells within sample_radius_m of the measured centre."""
    pspec, scan, A, B = view.cfg.problem, view.scan, view.A, view.radar.spec.num_bins
    res = view.radar.spec.range_resolution_m
    centre = np.array([range_m * np.cos(az_m), range_m * np.sin(az_m)])
    half_rows = int(np.ceil(pspec.sample_radius_m / max(range_m - pspec.sample_radius_m, 0.3) / (2 * np.pi / A))) + 1
    rr = (peak_row + np.arange(-half_rows, half_rows + 1)) % A
    hb = int(np.ceil(pspec.sample_radius_m / res)) + 1
    bb = np.arange(max(peak_bin - hb, 0), min(peak_bin + hb + 1, B))
    az_c = view.radar.row_azimuth[rr][:, None]
    r_c = ((bb + 0.5) * res)[None, :]
    x, y = r_c * np.cos(az_c), r_c * np.sin(az_c)
    near = np.hypot(x - centre[0], y - centre[1]) <= pspec.sample_radius_m
    e = scan[np.ix_(rr, bb)]
    return np.stack([x[near], y[near], np.zeros(int(near.sum()))], 1), e[near].astype(float)


def observe_stop(view: StopView, name: str, stop_index: int, r_noise: np.random.Generator, obs: Observations) -> None:
    """Add to obs every target of the stop that the lidar sees and the radar shows above min_peak_snr_db."""
    pspec, A, T_radar_lidar = view.cfg.problem, view.A, view.T_radar_lidar
    T_lidar_scene = invert_transform(view.T_scene_lidar)
    for t_index, T_scene_target in enumerate(view.scene.T_scene_target):
        T_lt = T_lidar_scene @ T_scene_target
        c = T_lt[:3, 3]
        dist = float(np.linalg.norm(c))
        if not _lidar_sees(view, c, dist):
            continue
        p = T_radar_lidar[:3, :3] @ c + T_radar_lidar[:3, 3]
        az_true = float(np.arctan2(p[1], p[0]))
        peak = _radar_peak(view, p, az_true)
        if peak is None:
            continue
        peak_row, peak_bin = peak
        range_m, az_m = _refined_centre(view, peak_row, peak_bin)
        off_rows = abs(float(np.angle(np.exp(1j * (az_m - az_true))))) / (2.0 * np.pi / A)
        if abs(range_m - np.linalg.norm(p)) > pspec.clutter_peak_range_m or off_rows > pspec.clutter_peak_rows:
            obs.clutter_peaks += 1
            if pspec.clutter_peaks == "drop":
                continue
        T_meas = _noisy_pose(T_lt, c, r_noise, pspec)
        obs_row = len(obs.scene)
        obs.scene.append(name)
        obs.stop.append(stop_index)
        obs.target.append(t_index)
        obs.T.append(T_meas)
        obs.range_m.append(range_m)
        obs.azimuth_rad.append(az_m)
        xyz, energy = _cells_near(view, peak_row, peak_bin, range_m, az_m)
        obs.samples_obs.append(np.full(len(energy), obs_row))
        obs.samples_xyz.append(xyz)
        obs.samples_e.append(energy)
