"""Frozen dataclasses that cross stage boundaries.

Arrays are numpy; shapes are given in the field comments (N points, A azimuths, B range bins,
K observations, M samples). Frames and units follow docs/formats.md: metres, radians, seconds in
memory, integer microseconds for timestamps.
"""

# why: about 400 lines of plain data definitions kept in one module on purpose: every layer (io
# included, which may import only errors/config/geometry/types) finds all stage types in one place.

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, cast

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

LOSS_NAMES = ("rep", "mlp", "mlp+ray", "rep+ray")
"""The paper's four loss configurations, exactly as the paper defines them."""

PARAMETER_NAMES = ("roll", "pitch", "yaw", "x", "y", "z")
"""Reporting order of the six extrinsic parameters (angles in degrees, translation in metres)."""


@dataclass(frozen=True)
class RadarScan:
    """One Navtech turn in polar form.

    Azimuth of row a follows docs/formats.md: -2*pi*encoder/encoder_size for a clockwise radar (cw),
    +2*pi*encoder/encoder_size for ccw, wrapped to (-pi, pi]. Range of bin i is
    (i + 0.5) * range_resolution_m + range_offset_m.
    """

    timestamps_us: IntArray  # (A,) int64, time each azimuth was measured
    encoder: NDArray[np.int64]  # (A,) raw encoder counter
    valid: NDArray[np.bool_]  # (A,) the valid flag of each azimuth row
    azimuth_rad: FloatArray  # (A,)
    power: NDArray[np.float32]  # (A, B) raw power as read (Navtech: uint8, half-dB steps)
    range_resolution_m: float
    range_offset_m: float = 0.0
    encoder_size: int = 5600
    azimuth_direction: str = "cw"

    @property
    def num_azimuths(self) -> int:
        return int(self.power.shape[0])

    @property
    def num_bins(self) -> int:
        return int(self.power.shape[1])

    @property
    def range_m(self) -> FloatArray:
        """(B,) range of the centre of every bin."""
        return cast(FloatArray, (np.arange(self.num_bins) + 0.5) * self.range_resolution_m + self.range_offset_m)

    @property
    def max_range_m(self) -> float:
        return float(self.num_bins * self.range_resolution_m + self.range_offset_m)

    @property
    def timestamp_us(self) -> int:
        """Time stamp of the scan: the time of its first azimuth (the Oxford/Boreas file name)."""
        return int(self.timestamps_us[0])


@dataclass(frozen=True)
class LidarFrame:
    """One lidar sweep in the lidar frame."""

    timestamp_us: int
    xyz: FloatArray  # (N, 3)
    intensity: FloatArray | None = None  # (N,)
    ring: NDArray[np.int64] | None = None  # (N,) beam index
    time_s: FloatArray | None = None  # (N,) time of each point relative to timestamp_us, seconds

    @property
    def num_points(self) -> int:
        return int(self.xyz.shape[0])

    @property
    def fields(self) -> tuple[str, ...]:
        names = ["x", "y", "z"]
        names += [n for n in ("intensity", "ring", "time_s") if getattr(self, n) is not None]
        return tuple(names)


@dataclass(frozen=True)
class ImuData:
    """IMU samples of one scene: angular rate (rad/s) and specific force (m/s^2) in the IMU frame."""

    t_us: IntArray  # (S,)
    gyro: FloatArray  # (S, 3)
    accel: FloatArray  # (S, 3)


@dataclass(frozen=True)
class Stop:
    """A static window of one scene and the sensor data wholly inside it."""

    scene: str
    index: int
    start_us: int
    end_us: int
    radar_timestamps_us: tuple[int, ...]
    lidar_timestamps_us: tuple[int, ...]

    @property
    def name(self) -> str:
        return f"{self.scene}/stop_{self.index:03d}"


TargetFit = Literal["", "ray", "mesh", "plates", "template"]
"""Which fit kept a target's pose: the declared model refitted on the rays, the declared model alone,
the plate fit, the template pass's plate refit (radcal.frontend.target_template); "": not recorded."""


@dataclass(frozen=True)
class TargetPose:
    """A reflector found in a scene map: T_scene_target, its fit quality and its point count, the kept
    fit's own stated standard error of its centre (apex_sigma_m, m; NaN: no such figure, e.g. the sensor
    origins unknown) and which fit kept it (fit: "ray", "mesh", "plates", "template"; docs/formats.md)."""

    scene: str
    target_id: int
    T_scene_target: FloatArray  # (4, 4)
    fit_rmse_m: float = float("nan")
    num_points: int = 0
    apex_sigma_m: float = float("nan")
    fit: TargetFit = ""


Window = tuple[int, int]  # (start_us, end_us)


@dataclass(frozen=True)
class StopsResult:
    """Stops of one scene, how their windows were found, and what was set aside and why."""

    scene: str
    stops: tuple[Stop, ...]
    method: str  # "imu", "imu+lidar" or "lidar"
    windows_us: tuple[Window, ...]  # every static window found (before the sensor checks)
    warnings: tuple[str, ...] = ()
    rejected: tuple[str, ...] = field(default_factory=tuple)


@dataclass(frozen=True)
class PairRegistration:
    """T_target_source of one stop pair after ICP, with its overlap quality."""

    source: int
    target: int
    T_target_source: FloatArray  # (4, 4)
    fitness: float  # fraction of source points with a target point within the ICP distance
    rmse_m: float
    how: str  # "fpfh", "identity", "previous" or "pose" (the guess that won)


@dataclass(frozen=True)
class SceneMap:
    """Result of the map stage for one scene."""

    scene: str
    stop_index: tuple[int, ...]  # registered stops, in order
    T_scene_lidar: FloatArray  # (S, 4, 4), row s for stop_index[s]
    fitness: FloatArray  # (S,) best overlap with another stop after the pose graph
    rmse_m: FloatArray  # (S,)
    points: NDArray[np.float32]  # (N, 3) dense map in the scene frame, voxel-downsampled
    dropped: tuple[str, ...] = ()  # one line per stop that did not register: which and why
    edges: tuple[PairRegistration, ...] = ()
    icp_backend: str = "small_gicp"

    def pose_of(self, stop_index: int) -> FloatArray:
        return self.T_scene_lidar[self.stop_index.index(stop_index)]


@dataclass(frozen=True)
class SceneTargets:
    """Result of the targets stage for one scene: the fitted reflectors and how many were expected."""

    scene: str
    targets: tuple[TargetPose, ...]
    expected: int
    candidates: int
    warnings: tuple[str, ...] = ()
    rejected: tuple[str, ...] = ()  # every candidate not fitted, with its gate (radcal check-targets)


@dataclass(frozen=True)
class CalibrationProblem:
    """Problem format v1 in memory: K observations (one target seen at one stop), M samples.

    T_lidar_target[k] is the target pose in that stop's lidar frame; radar_range_m[k] and
    radar_azimuth_rad[k] are the radar's measured target centre. Samples are radar cells around
    observation sample_obs_index[m], at sample_xyz_radar[m] (z = 0 for a 2D radar), with
    sample_energy[m] as read from the scan. Ray directions are the normalised positions.
    """

    obs_id: IntArray  # (K,)
    scene: tuple[str, ...]  # (K,)
    stop: IntArray  # (K,)
    target: IntArray  # (K,)
    T_lidar_target: FloatArray  # (K, 4, 4)
    radar_range_m: FloatArray  # (K,)
    radar_azimuth_rad: FloatArray  # (K,)
    T_radar_lidar_initial: FloatArray  # (4, 4)
    circumradius_m: float = 0.2
    elevation_beamwidth_deg: float = 1.8
    azimuth_beamwidth_deg: float = 1.8
    range_resolution_m: float = 0.0438
    azimuths_per_turn: int | None = None  # rows per radar turn (None: inferred from the samples)
    sample_obs_index: IntArray | None = None  # (M,) row index into the observations (not obs_id)
    sample_xyz_radar: FloatArray | None = None  # (M, 3)
    sample_energy: FloatArray | None = None  # (M,)
    T_radar_lidar_true: FloatArray | None = None  # (4, 4) ground truth, simulated data only
    metadata: dict[str, Any] = field(default_factory=dict)

    @property
    def num_observations(self) -> int:
        return int(self.obs_id.shape[0])

    @property
    def has_samples(self) -> bool:
        return self.sample_xyz_radar is not None and len(self.sample_xyz_radar) > 0

    def subset(self, rows: NDArray[np.int64]) -> CalibrationProblem:
        """The problem restricted to observation rows `rows` (samples follow, re-indexed)."""
        rows = np.asarray(rows, dtype=np.int64)
        kw: dict[str, Any] = {}
        if self.has_samples:
            assert self.sample_obs_index is not None and self.sample_xyz_radar is not None
            assert self.sample_energy is not None
            remap = -np.ones(self.num_observations, dtype=np.int64)
            remap[rows] = np.arange(len(rows))
            keep = remap[self.sample_obs_index] >= 0
            kw = dict(
                sample_obs_index=remap[self.sample_obs_index[keep]],
                sample_xyz_radar=self.sample_xyz_radar[keep],
                sample_energy=self.sample_energy[keep],
            )
        return CalibrationProblem(
            obs_id=self.obs_id[rows],
            scene=tuple(self.scene[i] for i in rows),
            stop=self.stop[rows],
            target=self.target[rows],
            T_lidar_target=self.T_lidar_target[rows],
            radar_range_m=self.radar_range_m[rows],
            radar_azimuth_rad=self.radar_azimuth_rad[rows],
            T_radar_lidar_initial=self.T_radar_lidar_initial,
            circumradius_m=self.circumradius_m,
            elevation_beamwidth_deg=self.elevation_beamwidth_deg,
            azimuth_beamwidth_deg=self.azimuth_beamwidth_deg,
            range_resolution_m=self.range_resolution_m,
            azimuths_per_turn=self.azimuths_per_turn,
            T_radar_lidar_true=self.T_radar_lidar_true,
            metadata=dict(self.metadata),
            **kw,
        )


@dataclass(frozen=True)
class Uncertainty:
    """How far to trust each of the six parameters (PARAMETER_NAMES order; degrees and metres)."""

    std: FloatArray  # (6,)
    ci95_low: FloatArray  # (6,)
    ci95_high: FloatArray  # (6,)
    source: str  # "monte_carlo" or "curvature"
    covariance: FloatArray | None = None  # (6, 6) in the same units
    poorly_constrained: tuple[str, ...] = ()


@dataclass(frozen=True)
class CalibrationResult:
    """What one calibration run returns; library code returns it and never prints."""

    loss: str  # one of LOSS_NAMES or a further configuration name
    T_radar_lidar: FloatArray  # (4, 4)
    T_radar_lidar_initial: FloatArray  # (4, 4)
    final_losses: dict[str, float]
    loss_curves: dict[str, FloatArray]  # name -> (iterations,)
    residual_range_m: FloatArray  # (K,) measured minus predicted
    residual_azimuth_rad: FloatArray  # (K,)
    obs_id: IntArray  # (K,)
    iterations: int
    converged: bool
    elapsed_s: float = float("nan")
    uncertainty: Uncertainty | None = None
    monte_carlo: FloatArray | None = None  # (runs, 6) parameters of each run (degrees, metres)
    warnings: tuple[str, ...] = ()
    extras: dict[str, Any] = field(default_factory=dict)

    @property
    def T_lidar_radar(self) -> FloatArray:
        from radcal.geometry import invert_transform

        return invert_transform(self.T_radar_lidar)

    @property
    def parameters(self) -> FloatArray:
        """(roll, pitch, yaw) in degrees and (x, y, z) in metres of T_radar_lidar."""
        from radcal.geometry import transform_to_parameters

        return transform_to_parameters(self.T_radar_lidar)


@dataclass(frozen=True)
class GroundTruth:
    """ground_truth.yaml of a simulated dataset (scene names as keys; timestamps in us)."""

    T_radar_lidar: FloatArray  # (4, 4)
    T_scene_target: dict[str, dict[int, FloatArray]]  # scene -> target id -> (4, 4)
    T_scene_lidar: dict[str, dict[int, FloatArray]]  # scene -> lidar frame t_us -> (4, 4) at t_us
    static_windows_us: dict[str, list[tuple[int, int]]]  # scene -> [(start_us, end_us)] of true stops
    T_lidar_imu: FloatArray | None = None  # (4, 4) where the IMU sits on the rig


# --- what the pipeline's stages return (radcal.pipeline) ------------------------------------------


@dataclass
class RadarStageResult:
    """The radar stage's artefacts: the calibration problem and one detections.json row per stop and target."""

    problem: CalibrationProblem
    detections: list[dict[str, Any]] = field(default_factory=list)


class StageSummary:
    """What a stage reports in its stage.json: its fields in order, then elapsed_s (seconds, 3 decimals)."""

    elapsed_s: float

    def to_json(self) -> dict[str, object]:
        from dataclasses import fields

        return {f.name: getattr(self, f.name) for f in fields(self)}  # type: ignore[arg-type]

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> StageSummary:
        """From stage.json (its stage and config_hash keys belong to the run folder, not the summary)."""
        from dataclasses import fields

        return cls(**{f.name: doc[f.name] for f in fields(cls) if f.name in doc})  # type: ignore[arg-type]

    @property
    def stage_warnings(self) -> list[str]:
        return list(getattr(self, "warnings", ()))


@dataclass
class StopsSummary(StageSummary):
    stops: dict[str, int]  # scene -> stops found
    method: dict[str, str]  # scene -> "imu", "imu+lidar" or "lidar"
    warnings: list[str]
    elapsed_s: float = float("nan")


@dataclass
class MapSummary(StageSummary):
    registered: dict[str, int]  # scene -> stops registered into its map
    median_fitness: dict[str, float]
    warnings: list[str]
    elapsed_s: float = float("nan")


@dataclass
class TargetsSummary(StageSummary):
    found: dict[str, int]  # scene -> targets fitted
    expected: int  # targets per scene (dataset.yaml)
    warnings: list[str]
    elapsed_s: float = float("nan")


@dataclass
class RadarSummary(StageSummary):
    observations: int
    candidates: int  # target sightings (stop x target)
    samples: int  # energy samples
    warnings: list[str]
    elapsed_s: float = float("nan")


@dataclass
class CalibrateSummary(StageSummary):
    loss: str
    xyz_m: list[float]
    rpy_deg: list[float]
    warnings: list[str]
    elapsed_s: float = float("nan")


@dataclass
class EvaluateSummary(StageSummary):
    report: str  # path of report.html
    elapsed_s: float = float("nan")


@dataclass
class PipelineResult:
    """What run_pipeline did: the stages it ran and loaded, their summaries, every warning of the
    stages it ran, the calibration (when it reached that stage) and the report's path."""

    run_dir: Path
    ran: list[str]  # stages computed in this call
    loaded: list[str]  # stages loaded from the run folder
    summaries: dict[str, StageSummary]
    warnings: list[str]
    result: CalibrationResult | None = None
    report: Path | None = None
