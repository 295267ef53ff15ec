"""Simulator configuration: one strict pydantic model per part, and the `paper` and `quick` presets.

Every physical constant of the simulator is a field here with its unit in the name and a note on
where its default comes from; nothing is hard-wired in the models. `make_config(preset, **overrides)`
builds a preset and applies nested overrides (`{"radar": {"reference_level_db": 50}}`).
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field

from radcal.antenna import PatternSpec
from radcal.config import StrictModel, validate_config
from radcal.errors import ConfigError

PRESETS = ("paper", "quick")


class GroundSpec(StrictModel):
    """The ground under the targets (held-out physics, off by default): `two_ray` adds the
    ground-bounce image paths of each target with the Fresnel reflection coefficient of a smooth
    dielectric (relative permittivity eps' - j eps'') at the path's grazing angle, in the radar's
    polarisation, times the coherent loss exp(-g / 2), g = (2 k roughness sin grazing)^2."""

    kind: Literal["none", "two_ray"] = "none"
    permittivity: float = Field(3.2, ge=1)  # dry asphalt at 77 GHz is about 3 (grass, wet soil: 5-15)
    permittivity_imag: float = Field(0.2, ge=0)  # loss (eps''); asphalt about 0.1-0.3
    roughness_m: float = Field(0.0, ge=0)  # rms height; asphalt about 0.5-1 mm


class RadarArtefactsSpec(StrictModel):
    """What real Navtech scans have (issue 16, radcal.sim.radar_artefacts); all off by default."""

    occlusion_loss_db: float = Field(0.0, ge=0)  # walls and vehicles block the radar by this much (0: off)
    noise_texture_db: float = Field(0.0, ge=0)  # std of a log-normal texture of the noise power (0: off)
    interference_rows_per_scan: float = Field(0.0, ge=0)  # Poisson mean of rows hit by another radar
    interference_level_db: float = 8.0  # their extra noise power over the receiver noise (Oxford: 6-8 dB)
    saturation_db: float | None = None  # receiver compression towards this power (dB of counts; Oxford tops at 68)


class RadarModelSpec(StrictModel):
    """Navtech CIR/CTS-class FMCW scanning radar."""

    num_azimuths: int = Field(400, gt=0)  # rows per turn (Navtech CTS350-X / CIR)
    rotation_period_s: float = Field(0.25, gt=0)  # 4 Hz
    encoder_size: int = Field(5600, gt=0)
    range_resolution_m: float = Field(0.0438, gt=0)  # bin size (oversampled)
    num_bins: int = Field(800, gt=0)  # 800 bins = 35 m: the configured range (targets <= 25 m)
    # Range resolution c / 2B = 0.25 m. Measured on the Oxford CTS350-X scan (benchmarks/sim_realism.py):
    # point returns are 8 bins wide at -3 dB and the noise is correlated over ~3 bins, which a
    # Hann-windowed 0.6 GHz sweep reproduces; the nominal 1 GHz (0.15 m) gives 5 bins and less correlation.
    sweep_bandwidth_hz: float = Field(0.6e9, gt=0)
    window: Literal["hann", "rect"] = "hann"  # range window: Hann sidelobes -31 dB, width 1.44 c/2B
    psf_max_half_width_native: float = Field(40.0, gt=1)  # longest range sidelobe tail drawn
    frequency_hz: float = Field(76.5e9, gt=0)  # 76-77 GHz band
    azimuth_pattern: PatternSpec = Field(
        default_factory=lambda: PatternSpec(kind="gaussian_floor", beamwidth_deg=1.8, floor_db=-32.0)
    )
    elevation_pattern: PatternSpec = Field(default_factory=lambda: PatternSpec(kind="sinc", beamwidth_deg=1.8))
    azimuth_smear: bool = True  # the antenna turns one row step (0.9 deg) while a row is measured
    azimuth_window_deg: float = Field(15.0, gt=0)  # pattern evaluated within this of a scatterer
    reference_level_db: float = Field(48.0)  # received power (dB of output counts) of 1 m^2 at 10 m on boresight
    noise_mean_counts: float = Field(2.3, gt=0)  # mean receiver-noise power; fitted to Oxford's empty cells
    noise_azimuth_correlation: float = Field(0.7, ge=0, lt=1)  # AR(1) of noise amplitude row to row (Oxford: 0.49 lag-1 in uint8)
    near_field_counts: float = Field(150.0, ge=0)  # transmitter leakage power at zero range
    near_field_range_m: float = Field(1.6, gt=0)  # leakage falls off past this range
    ground_gamma_db: float = Field(-20.0)  # constant-gamma ground clutter: sigma0 = gamma sin(grazing)
    multipath: bool = False  # ground-bounce paths of the targets (coherent, lobing in elevation)
    ground_reflection_coeff: float = Field(0.3, ge=0, le=1)
    rcs_floor_db: float = Field(-20.0, le=0)  # reflector RCS between lobes, relative to peak
    # Held-out physics (radcal.sim.rcs_po, radcal.sim.target_returns), all off by default:
    rcs_model: Literal["lobes", "physical_optics"] = "lobes"  # lobes: targets.reflector_rcs_m2
    rcs_bounces: list[Literal[1, 2, 3]] = Field(default_factory=lambda: [1, 2, 3])  # type: ignore[arg-type]  # mypy reads [1, 2, 3] as list[int]; physical_optics: plates, dihedrals, cups
    polarisation: Literal["horizontal", "vertical"] = "horizontal"  # linear, fixed in the radar frame
    target_gain_spread_db: float = Field(0.0, ge=0)  # per-reflector gain offset, N(0, this) dB, per seed
    ground: GroundSpec = Field(default_factory=GroundSpec)
    artefacts: RadarArtefactsSpec = Field(default_factory=RadarArtefactsSpec)


class LidarModelSpec(StrictModel):
    """Ouster OS1-128-class spinning lidar."""

    columns: int = Field(2048, gt=0)  # 2048 or 1024 per turn
    beam_stride: int = Field(1, ge=1)  # keep every n-th of the 128 beams (quick preset)
    frame_period_s: float = Field(0.1, gt=0)  # 10 Hz
    min_range_m: float = Field(0.8, gt=0)
    max_range_m: float = Field(120.0, gt=0)
    range_noise_m: float = Field(0.015, ge=0)  # 1 sigma, strong returns
    range_noise_weak_m: float = Field(0.03, ge=0)  # 1 sigma, weakest returns
    dropout: float = Field(0.005, ge=0, lt=1)  # random missing returns
    weak_dropout: float = Field(0.05, ge=0, lt=1)  # extra missing returns at the weakest strength
    height_m: float = Field(1.0, gt=0)  # lidar origin above the ground


class ImuModelSpec(StrictModel):
    rate_hz: float = Field(200.0, ge=100)
    gyro_noise_rad_s: float = Field(0.002, ge=0)  # white, per sample
    accel_noise_m_s2: float = Field(0.02, ge=0)
    gyro_bias_rad_s: float = Field(0.001, ge=0)  # 1 sigma of the constant bias, per axis
    accel_bias_m_s2: float = Field(0.02, ge=0)
    xyz_in_lidar_m: tuple[float, float, float] = (0.006253, -0.011775, 0.007645)  # OS1 internal IMU


class MotionSpec(StrictModel):
    max_speed_m_s: float = Field(1.0, gt=0)
    max_yaw_rate_rad_s: float = Field(0.6, gt=0)
    ramp_s: float = Field(0.5, gt=0)  # accelerate and brake in this long (trapezoidal speed)
    stop_duration_s: float = Field(1.5, gt=0)
    approach_s: float = Field(0.4, ge=0)  # recorded before each stop
    depart_s: float = Field(0.4, ge=0)  # recorded after each stop
    static_lidar_frames: int = Field(2, ge=1)  # lidar frames kept inside each stop
    moving_lidar_frames: int = Field(1, ge=0)  # lidar frames kept before and after each stop


class SceneSpec(StrictModel):
    scenes: int = Field(5, ge=1)
    targets: int = Field(3, ge=1)
    stops: int = Field(20, ge=1)
    target_range_m: tuple[float, float] = (3.0, 25.0)  # robot-to-target distance at stops
    target_height_m: tuple[float, float] = (0.4, 1.7)  # reflector centre above ground
    target_spread_m: float = Field(8.0, gt=0)  # targets within this radius of the scene centre
    circumradius_m: float = Field(0.2, gt=0)
    foam: bool = True
    walls: int = Field(3, ge=0)
    poles: int = Field(8, ge=0)
    vehicles: int = Field(3, ge=0)
    bushes: int = Field(25, ge=0)
    ground_scatterers: int = Field(2500, ge=0)  # stones, tufts, ruts: discrete returns all over the yard
    ground_scatterer_rcs_m2: float = Field(0.03, ge=0)  # mean of an exponential distribution
    extent_m: float = Field(32.0, gt=0)  # clutter lies within this radius of the scene centre


class TargetBuildSpec(StrictModel):
    """How the reflectors are built (radcal.sim.targets.TARGET_BUILDS: foam blocks and mounting)."""

    build: Literal[
        "default", "no_foam", "foam_small_offset", "foam_one_large", "foam_two_other", "foam_three",
        "tripod", "foam_two_other_tripod", "foam_one_large_tripod", "trihedral", "trihedral_tripod",
        "foam_cup_post", "trihedral_post", "foam_collar_tripod", "trihedral_backed",
    ] = "default"  # fmt: skip
    specular_plates: bool = False  # polished metal: the lidar gets returns only near normal incidence


class MountSpec(StrictModel):
    """The true T_radar_lidar and how far the initial guess in dataset.yaml is from it."""

    xyz_m: tuple[float, float, float] = (0.5, -0.25, 0.05)
    rpy_deg: tuple[float, float, float] = (0.4, 3.0, 0.8)  # the paper's 3 degree wedge in pitch
    guess_error_deg: float = Field(1.0, ge=0)  # per axis, random sign
    guess_error_m: float = Field(0.05, ge=0)  # per axis, random sign


class ProblemSpec(StrictModel):
    """simulate_problem: measurement noise of the front end it stands in for."""

    target_position_noise_m: float = Field(0.01, ge=0)  # lidar target fit, per axis
    target_rotation_noise_deg: float = Field(1.0, ge=0)
    sample_radius_m: float = Field(0.6, gt=0)
    min_peak_snr_db: float = Field(10.0)  # a target weaker than this above the noise is not detected
    # A peak farther than this from where the truth puts the target is clutter: the target sits in a
    # null of the elevation pattern or under stronger clutter (about 6 % of the paper preset's).
    clutter_peak_range_m: float = Field(0.15, gt=0)
    clutter_peak_rows: float = Field(1.5, gt=0)
    clutter_peaks: Literal["drop", "keep"] = "drop"  # keep: a problem with realistic outliers


class SimConfig(StrictModel):
    preset: str = "paper"
    radar: RadarModelSpec = Field(default_factory=RadarModelSpec)
    lidar: LidarModelSpec = Field(default_factory=LidarModelSpec)
    imu: ImuModelSpec = Field(default_factory=ImuModelSpec)
    motion: MotionSpec = Field(default_factory=MotionSpec)
    scene: SceneSpec = Field(default_factory=SceneSpec)
    targets: TargetBuildSpec = Field(default_factory=TargetBuildSpec)
    mount: MountSpec = Field(default_factory=MountSpec)
    problem: ProblemSpec = Field(default_factory=ProblemSpec)


def _deep_merge(base: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in overrides.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _deep_merge(out[key], value)
        else:
            out[key] = value
    return out


def preset_dict(preset: str) -> dict[str, object]:
    """The preset's values that differ from the model defaults (which are the `paper` preset)."""
    if preset == "paper":
        return {"preset": "paper"}
    if preset == "quick":
        # Small enough to generate in a few seconds: 2 scenes of 3 stops, a 512-column lidar with
        # every 4th beam, 1 s stops, and a radar range cut to 17.5 m.
        return {
            "preset": "quick",
            "scene": {"scenes": 2, "stops": 3, "walls": 2, "poles": 4, "vehicles": 1, "bushes": 8, "ground_scatterers": 400,
                      "target_range_m": [3.0, 14.0], "target_spread_m": 5.0, "extent_m": 20.0},
            "lidar": {"columns": 512, "beam_stride": 4},
            "radar": {"num_bins": 400},
            "motion": {"stop_duration_s": 1.0, "approach_s": 0.4, "depart_s": 0.4},
        }  # fmt: skip
    raise ConfigError(f"unknown simulator preset '{preset}' (valid: {', '.join(PRESETS)})")


def make_config(preset: str = "paper", overrides: dict[str, Any] | None = None) -> SimConfig:
    """The preset's SimConfig with nested `overrides` applied (unknown keys are a ConfigError)."""
    data = _deep_merge(preset_dict(preset), overrides or {})
    return validate_config(SimConfig, data)
