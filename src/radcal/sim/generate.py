"""simulate_dataset (dataset format v1 + ground_truth.yaml) and simulate_problem (problem format v1).

Recording layout. A real bag is continuous, but full-rate lidar over ~100 stops would take far
longer than the 3-minute budget and gigabytes of disk, and the calibration only uses the stops.
So each stop is recorded in a short window: `approach_s` before it, the stop itself
(`stop_duration_s`), and `depart_s` after it. Inside the window the radar runs continuously at
4 Hz (every scan wholly inside the window is written; with the default 1.5 s stop at least five
are wholly inside the stop), the lidar keeps `moving_lidar_frames` frames before and after the
stop (taken while the robot brakes or pulls away, so they are distorted) and
`static_lidar_frames` inside it; the IMU is continuous over the whole scene (it is cheap). All
sensors share one clock (file times are `EPOCH_US` + scene time) and a scene's frames lie on
each sensor's own fixed grid, so they look like a bag with gaps.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from radcal.config import DatasetConfig, InitialGuess, LidarSpec, RadarSpec, TargetSpec
from radcal.geometry import invert_transform, transform_from_xyz_rpy
from radcal.sim.presets import SimConfig, make_config
from radcal.sim.problem_observations import Observations, StopView, observe_stop
from radcal.sim.scene import Scene, build_scene
from radcal.sim.targets import TARGET_BUILDS
from radcal.types import CalibrationProblem, GroundTruth

if TYPE_CHECKING:  # the writer is imported lazily, where it runs
    from radcal.io.dataset import DatasetWriter

log = logging.getLogger(__name__)

EPOCH_US = 1_700_000_000_000_000
"""File timestamps are this plus scene time: a plausible Unix time in microseconds."""

SCENE_GAP_US = 1_000_000_000
"""Scene k starts k * SCENE_GAP_US after EPOCH_US, so scenes never share a timestamp."""

Progress = Callable[[str, int, int], None]
"""progress(what, done, total): called as work advances (the CLI draws a bar from it)."""


def _rngs(seed: int, scene_index: int, n: int) -> list[np.random.Generator]:
    """Independent generators for one scene, the same for dataset and problem of the same seed."""
    return [np.random.default_rng(s) for s in np.random.SeedSequence([seed, scene_index]).spawn(n)]


def _static_seed(seed: int, scene_index: int) -> int:
    """Seed of a scene's clutter speckle (drawn per radar pose, so a stop's scans share it)."""
    return int(np.random.SeedSequence([seed, scene_index, 77]).generate_state(1)[0])


def true_extrinsic(cfg: SimConfig) -> np.ndarray:
    return transform_from_xyz_rpy(cfg.mount.xyz_m, cfg.mount.rpy_deg)


def initial_guess(cfg: SimConfig, seed: int) -> InitialGuess:
    """The true mount perturbed by the configured error on every axis, with seeded random signs."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 999_999]))
    signs = rng.choice([-1.0, 1.0], size=6)
    m = cfg.mount
    rpy = tuple(round(float(v + s * m.guess_error_deg), 9) for v, s in zip(m.rpy_deg, signs[:3]))
    xyz = tuple(round(float(v + s * m.guess_error_m), 9) for v, s in zip(m.xyz_m, signs[3:]))
    return InitialGuess(xyz_m=xyz, rpy_deg=rpy)


def dataset_config(cfg: SimConfig, seed: int) -> DatasetConfig:
    r = cfg.radar
    return DatasetConfig(
        radar=RadarSpec(
            range_resolution_m=r.range_resolution_m, range_offset_m=0.0, encoder_size=r.encoder_size,
            azimuth_direction="cw", elevation_beamwidth_deg=r.elevation_pattern.beamwidth_deg,
            azimuth_beamwidth_deg=r.azimuth_pattern.beamwidth_deg,
        ),
        lidar=LidarSpec(fields=["x", "y", "z", "intensity"]),
        targets=TargetSpec(kind=TARGET_BUILDS[cfg.targets.build].kind, count=cfg.scene.targets, circumradius_m=cfg.scene.circumradius_m),
        initial_guess=initial_guess(cfg, seed),
    )  # fmt: skip


def scene_names(cfg: SimConfig) -> list[str]:
    return [f"scene_{k:02d}" for k in range(cfg.scene.scenes)]


# --- recording layout ---------------------------------------------------------------------------


def radar_scan_times(scene: Scene, cfg: SimConfig, phase_s: float) -> list[float]:
    """Start times (scene s) of the scans wholly inside any stop's recording window."""
    m, period = cfg.motion, cfg.radar.rotation_period_s
    times: set[float] = set()
    for s, e in scene.trajectory.stops_s:
        ws, we = s - m.approach_s, e + m.depart_s
        k0 = int(np.ceil((ws - phase_s) / period))
        k1 = int(np.floor((we - period - phase_s) / period))
        times.update(round(phase_s + k * period, 6) for k in range(k0, k1 + 1))
    return sorted(t for t in times if t >= 0)


def lidar_frame_times(scene: Scene, cfg: SimConfig, phase_s: float) -> list[tuple[float, bool]]:
    """(start time, static) of the lidar frames kept around each stop."""
    m, period = cfg.motion, cfg.lidar.frame_period_s
    out: set[tuple[float, bool]] = set()
    grid = lambda k: round(phase_s + k * period, 6)  # noqa: E731
    margin = 0.15  # moving frames end (start) this far from the stop: the robot is really moving
    for s, e in scene.trajectory.stops_s:
        inside = [grid(k) for k in range(int(np.ceil((s - phase_s) / period)), int(np.floor((e - period - phase_s) / period)) + 1)]
        if inside:
            mid = len(inside) // 2
            pick = sorted(inside, key=lambda t: abs(inside.index(t) - mid))[: m.static_lidar_frames]
            out.update((t, True) for t in pick)
        before = [grid(k) for k in range(int(np.ceil((s - m.approach_s - phase_s) / period)), int(np.floor((s - margin - period - phase_s) / period)) + 1)]  # noqa: E501
        after = [grid(k) for k in range(int(np.ceil((e + margin - phase_s) / period)), int(np.floor((e + m.depart_s - period - phase_s) / period)) + 1)]  # noqa: E501
        out.update((t, False) for t in before[::-1][: m.moving_lidar_frames] if t >= 0)
        out.update((t, False) for t in after[: m.moving_lidar_frames])
    return sorted(out)


# --- the dataset ---------------------------------------------------------------------------------


class _ScenePlan(NamedTuple):
    """One scene's geometry, its recording times and the generators its sensors draw from."""

    scene: Scene
    radar_times: list[float]
    lidar_times: list[tuple[float, bool]]
    r_radar: np.random.Generator
    r_lidar: np.random.Generator
    r_imu: np.random.Generator


def _plan_scenes(cfg: SimConfig, seed: int) -> list[_ScenePlan]:
    """Every scene built and its sensor phases drawn before any recording (the progress total needs them)."""
    plans = []
    for k, name in enumerate(scene_names(cfg)):
        r_scene, r_radar, r_lidar, r_imu, r_phase = _rngs(seed, k, 5)
        scene = build_scene(cfg, name, r_scene)
        radar_phase = float(r_phase.uniform(0, cfg.radar.rotation_period_s))
        lidar_phase = float(r_phase.uniform(0, cfg.lidar.frame_period_s))
        radar_times, lidar_times = radar_scan_times(scene, cfg, radar_phase), lidar_frame_times(scene, cfg, lidar_phase)
        plans.append(_ScenePlan(scene, radar_times, lidar_times, r_radar, r_lidar, r_imu))
    return plans


def _record_scene(
    writer: DatasetWriter, plan: _ScenePlan, k: int, cfg: SimConfig, seed: int, T_lidar_radar: np.ndarray, tick: Callable[[str], None]
) -> dict[int, np.ndarray]:
    """Write scene k's radar scans, lidar frames and IMU; returns its true T_scene_lidar by frame time (us)."""
    from radcal.sim.imu import simulate_imu
    from radcal.sim.lidar import LidarSimulator
    from radcal.sim.radar import RadarSimulator

    scene, name = plan.scene, plan.scene.name
    epoch = EPOCH_US + k * SCENE_GAP_US
    radar = RadarSimulator(scene, cfg.radar, T_lidar_radar, static_seed=_static_seed(seed, k))
    for t in plan.radar_times:
        writer.add_radar(name, radar.scan(t, plan.r_radar, epoch_us=epoch))
        tick(name)
    lidar = LidarSimulator(scene, cfg.lidar)
    T_scene_lidar: dict[int, np.ndarray] = {}
    for t, _static in plan.lidar_times:
        t_us = epoch + int(round(t * 1e6))
        T_cols = scene.trajectory.T_scene_lidar(t + lidar.column_time_s)
        writer.add_lidar(name, lidar.frame(T_cols, t_us, plan.r_lidar))
        T_scene_lidar[t_us] = T_cols[0]
        tick(name)
    imu = simulate_imu(scene.trajectory, cfg.imu, plan.r_imu)
    writer.write_imu(name, type(imu)(t_us=imu.t_us + epoch, gyro=imu.gyro, accel=imu.accel))
    return T_scene_lidar


def simulate_dataset(
    out: str | Path,
    preset: str = "paper",
    seed: int = 0,
    *,
    force: bool = False,
    progress: Progress | None = None,
    **overrides: Any,
) -> Path:
    """Write a simulated dataset (format v1) with ground_truth.yaml into `out`; returns its root.

    overrides are nested sections of SimConfig, e.g. scene={"stops": 5}, radar={"multipath": True}.
    Same preset, seed and overrides give the same bytes.
    """
    from radcal.io.dataset import DatasetWriter

    cfg = make_config(preset, overrides)
    T_radar_lidar = true_extrinsic(cfg)
    T_lidar_radar = invert_transform(T_radar_lidar)
    writer = DatasetWriter(out, dataset_config(cfg, seed), force=force)
    gt_targets: dict[str, dict[int, np.ndarray]] = {}
    gt_lidar: dict[str, dict[int, np.ndarray]] = {}
    gt_static: dict[str, list[tuple[int, int]]] = {}
    plans = _plan_scenes(cfg, seed)
    total = sum(len(p.radar_times) + len(p.lidar_times) for p in plans)
    done = 0

    def tick(name: str) -> None:
        nonlocal done
        done += 1
        if progress:
            progress(name, done, total)

    for k, plan in enumerate(plans):
        scene, name = plan.scene, plan.scene.name
        epoch = EPOCH_US + k * SCENE_GAP_US
        gt_lidar[name] = _record_scene(writer, plan, k, cfg, seed, T_lidar_radar, tick)
        gt_targets[name] = {i: T for i, T in enumerate(scene.T_scene_target)}
        gt_static[name] = [(epoch + int(round(s * 1e6)), epoch + int(round(e * 1e6))) for s, e in scene.trajectory.stops_s]
    T_lidar_imu = np.eye(4)
    T_lidar_imu[:3, 3] = cfg.imu.xyz_in_lidar_m
    truth = GroundTruth(
        T_radar_lidar=T_radar_lidar, T_scene_target=gt_targets, T_scene_lidar=gt_lidar,
        static_windows_us=gt_static, T_lidar_imu=T_lidar_imu,
    )  # fmt: skip
    return writer.close(truth)


# --- the calibration problem ---------------------------------------------------------------------


def _assemble_problem(obs: Observations, cfg: SimConfig, preset: str, seed: int, T_radar_lidar: np.ndarray) -> CalibrationProblem:
    K = len(obs.scene)
    return CalibrationProblem(
        obs_id=np.arange(K, dtype=np.int64), scene=tuple(obs.scene),
        stop=np.asarray(obs.stop, dtype=np.int64), target=np.asarray(obs.target, dtype=np.int64),
        T_lidar_target=np.asarray(obs.T).reshape(K, 4, 4), radar_range_m=np.asarray(obs.range_m, dtype=float),
        radar_azimuth_rad=np.asarray(obs.azimuth_rad, dtype=float),
        T_radar_lidar_initial=initial_guess(cfg, seed).as_matrix(),
        circumradius_m=cfg.scene.circumradius_m,
        elevation_beamwidth_deg=cfg.radar.elevation_pattern.beamwidth_deg,
        azimuth_beamwidth_deg=cfg.radar.azimuth_pattern.beamwidth_deg,
        range_resolution_m=cfg.radar.range_resolution_m, azimuths_per_turn=int(cfg.radar.num_azimuths),
        sample_obs_index=np.concatenate(obs.samples_obs).astype(np.int64) if obs.samples_obs else None,
        sample_xyz_radar=np.concatenate(obs.samples_xyz) if obs.samples_xyz else None,
        sample_energy=np.concatenate(obs.samples_e) if obs.samples_e else None,
        T_radar_lidar_true=T_radar_lidar,
        metadata={"simulator": {
            "preset": preset, "seed": seed, "elevation_pattern": cfg.radar.elevation_pattern.model_dump(mode="json"),
            "clutter_peaks": obs.clutter_peaks, "clutter_peaks_policy": cfg.problem.clutter_peaks,
        }},
    )  # fmt: skip


def simulate_problem(
    out: str | Path | None = None,
    preset: str = "paper",
    seed: int = 0,
    *,
    force: bool = False,
    progress: Progress | None = None,
    **overrides: Any,
) -> CalibrationProblem:
    """A calibration problem straight from the geometry of the same scenes simulate_dataset makes.

    Per stop and visible target: T_lidar_target with lidar-fit noise (problem.target_*_noise), the
    radar centre from the peak of a simulated scan (the same radar model) near where the true
    extrinsic puts the target, refined by parabolas in range and azimuth, and the scan's cells
    within problem.sample_radius_m of that centre as energy samples. Targets occluded for the
    lidar, outside its field of view, or weaker than problem.min_peak_snr_db are left out.
    Written as problem format v1 to `out` when given.
    """
    from radcal.sim.lidar import LidarSimulator
    from radcal.sim.radar import RadarSimulator, navtech_encode

    cfg = make_config(preset, overrides)
    T_radar_lidar = true_extrinsic(cfg)
    T_lidar_radar = invert_transform(T_radar_lidar)
    max_target_range = cfg.scene.target_range_m[1] + 2.0
    radar_spec = cfg.radar.model_copy(update={"num_bins": int(min(cfg.radar.num_bins, np.ceil(max_target_range / cfg.radar.range_resolution_m)))})
    obs = Observations()
    for k, name in enumerate(scene_names(cfg)):
        r_scene, r_radar, _r_lidar, _r_imu, _r_phase, r_noise = _rngs(seed, k, 6)
        scene = build_scene(cfg, name, r_scene)
        radar = RadarSimulator(scene, radar_spec, T_lidar_radar, static_speckle=False)  # one scan per stop
        lidar = LidarSimulator(scene, cfg.lidar.model_copy(update={"columns": 8, "beam_stride": 64}))
        for stop_index, (s, _e) in enumerate(scene.trajectory.stops_s):
            T_scene_lidar = scene.trajectory.T_scene_lidar(np.array([s + 0.1]))[0]
            T_rows = np.broadcast_to(T_scene_lidar @ T_lidar_radar, (radar_spec.num_azimuths, 4, 4)).copy()
            scan = navtech_encode(radar.power_counts(T_rows, r_radar))
            observe_stop(StopView(cfg, radar, lidar, scene, T_scene_lidar, scan, T_radar_lidar), name, stop_index, r_noise, obs)
            if progress:
                progress(name, stop_index + 1, len(scene.trajectory.stops_s))
    problem = _assemble_problem(obs, cfg, preset, seed, T_radar_lidar)
    if out is not None:
        from radcal.io.problem import write_problem

        write_problem(problem, out, force=force)
    return problem
