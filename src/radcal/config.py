"""Configuration: one strict pydantic model per stage, a root RunConfig, and dataset.yaml's model.

Strict means an unknown or misspelt key is an error that names the key and suggests the nearest
valid one (a silently ignored `sample_radius: 0.3` would give a silently wrong calibration).
"""

from __future__ import annotations

import difflib
from pathlib import Path
from typing import Any, Literal, TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from radcal.errors import ConfigError
from radcal.io.text import read_user_text

M = TypeVar("M", bound="StrictModel")


class StrictModel(BaseModel):
    """Base of every config model: unknown keys are errors, values are validated on assignment."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True, frozen=False)


def _nearest_key(model: type[BaseModel], loc: tuple[Any, ...]) -> str:
    """Suggest the nearest valid key for an unknown key at `loc` inside `model`."""
    current: Any = model
    for part in loc[:-1]:
        if isinstance(part, int):
            continue
        info = getattr(current, "model_fields", {}).get(part)
        if info is None:
            return ""
        annotation = info.annotation
        current = annotation if isinstance(annotation, type) and issubclass(annotation, BaseModel) else None
        if current is None:
            return ""
    valid = list(getattr(current, "model_fields", {}).keys())
    close = difflib.get_close_matches(str(loc[-1]), valid, n=1, cutoff=0.5)
    return f" (did you mean '{close[0]}'?)" if close else f" (valid keys: {', '.join(valid)})"


def format_validation_error(model: type[BaseModel], exc: ValidationError) -> str:
    """One line per problem: the dotted key, what is wrong, and a suggestion for unknown keys."""
    parts = []
    for err in exc.errors():
        loc = tuple(err["loc"])
        key = ".".join(str(p) for p in loc) or "(root)"
        if err["type"] == "extra_forbidden":
            parts.append(f"unknown key '{key}'{_nearest_key(model, loc)}")
        elif err["type"] == "missing":
            parts.append(f"missing required key '{key}'")
        else:
            parts.append(f"'{key}': {err['msg']}")
    return "; ".join(parts)


def validate_config(model: type[M], data: object, source: str | Path | None = None) -> M:
    """Validate a mapping against `model`, raising ConfigError with a readable one-line message."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"expected a mapping of keys, got {type(data).__name__}", source)
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(model, exc), source) from None


def read_yaml(path: str | Path) -> Any:
    """Read a YAML file; a missing or malformed file is a ConfigError naming it."""
    path = Path(path)
    text = read_user_text(path)
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"not valid YAML{where}: {getattr(exc, 'problem', exc)}", path) from None


def load_config(model: type[M], path: str | Path) -> M:
    """Read and validate a YAML file into `model`."""
    return validate_config(model, read_yaml(path), path)


def dump_config(config: BaseModel) -> str:
    """YAML text of a config, in field order, that load_config reads back equal."""
    return yaml.safe_dump(config.model_dump(mode="json"), sort_keys=False)


# --- dataset.yaml -----------------------------------------------------------------------------


class RadarSpec(StrictModel):
    """The radar as dataset.yaml and problem.yaml declare it."""

    range_resolution_m: float = Field(0.0438, gt=0, description='Metres per range bin (Navtech CTS350-X: 0.0438; Boreas before 2021-09-21: 0.0596).')
    range_offset_m: float = Field(0.0, description="Added to every bin's range: range of bin i = (i + 0.5) * range_resolution_m + this.")
    encoder_size: int = Field(5600, gt=0, description='Encoder counts per turn.')
    azimuth_direction: Literal["cw", "ccw"] = Field("cw", description='Spin seen from above: cw (Navtech) gives theta = -2 pi counter / encoder_size.')
    elevation_beamwidth_deg: float = Field(1.8, gt=0, lt=90, description='Vertical -3 dB beamwidth of the antenna (Navtech: 1.8).')
    azimuth_beamwidth_deg: float = Field(1.8, gt=0, lt=90, description='Horizontal -3 dB beamwidth of the antenna (Navtech: 1.8).')
    layout: Literal["oxford", "radiate"] = Field("oxford", description='Polar PNG layout: oxford (Oxford/Boreas, metadata columns) or radiate.')
    num_azimuths: int = Field(400, gt=0)  # RADIATE layout only: no encoder metadata


class LidarSpec(StrictModel):
    fields: list[str] = Field(default_factory=lambda: ["x", "y", "z", "intensity"], description="Columns of the float32 records of lidar .bin files (Boreas: x, y, z, intensity, ring, time).")
    check_plausibility: bool = Field(True, description="Refuse a .bin, header-less .csv or .npy frame that the declared fields make implausible (1% negative or NaN intensities, 1% of the points beyond 1 km, or over 10 m above or below the sensor: 8% of them without an intensity field, most with one); false if your data are right.")

    @field_validator("fields")
    @classmethod
    def _has_xyz(cls, v: list[str]) -> list[str]:
        missing = [n for n in ("x", "y", "z") if n not in v]
        if missing:
            raise ValueError(f"lidar fields must include x, y and z (missing {', '.join(missing)})")
        if len(set(v)) != len(v):
            raise ValueError("lidar fields must be unique")
        return v


class ImuSpec(StrictModel):
    file: str = Field("imu.csv", description='IMU file in each scene folder: t_us,wx,wy,wz,ax,ay,az (rad/s, m/s^2).')


class TargetBox(StrictModel):
    """A foam block (or any other lidar-visible body part) as a box in the reflector's frame."""

    centre_m: tuple[float, float, float] = Field(..., description="Box centre in the reflector's frame (origin at the plates' apex, axes along the plates' edges; docs/target.md).")
    size_m: tuple[float, float, float] = Field(..., description='Box size along the frame axes (m, each > 0).')

    @field_validator("size_m")
    @classmethod
    def _positive(cls, v: tuple[float, float, float]) -> tuple[float, float, float]:
        if min(v) <= 0:
            raise ValueError(f"every size must be > 0, got {list(v)}")
        return v


class TargetBodyMesh(StrictModel):
    """The target's body (foam, brackets) as a mesh file, its axes those of the reflector's frame."""

    file: str = Field(..., description='PLY, OBJ or STL file, relative to the dataset folder; read with Open3D.')
    radar_centre_m: tuple[float, float, float] = Field(..., description="The plates' apex (the radar phase centre) in the file's coordinates.")
    unit_scale: float = Field(1.0, gt=0, description='Metres per file unit (0.001 for a CAD file in mm).')


TARGET_KINDS = ("octahedral", "trihedral")
LEGACY_TARGET_TYPES = {"octahedral_reflector": "octahedral"}
"""dataset.yaml before `kind` (radcal-dataset/1 as first written): `type: octahedral_reflector`."""


class TargetSpec(StrictModel):
    """The target as the user built it (docs/target.md). Only kind and circumradius describe the
    reflector; the rest is optional. Every dataset written before `kind` was octahedral, hence its default."""

    kind: Literal["octahedral", "trihedral"] = Field("octahedral", description='Reflector: octahedral (three square plates through one centre) or trihedral (three triangular plates, one corner).')
    count: int = Field(3, ge=1, description='Targets in each scene.')
    circumradius_m: float = Field(0.2, gt=0, lt=5, description='Apex-to-tip distance: octahedral, plate edge / sqrt 2; trihedral, the length of its three orthogonal edges.')
    mounting: Literal["mast", "tripod", "hung", "other"] = Field("mast", description='What carries it; descriptive (the fit does not read it: run config targets.mounting sets the orientation the fit assumes).')
    foam_boxes: list[TargetBox] | None = Field(None, description="Foam blocks as boxes in the reflector's frame; the mesh fit fits them with the plates (default: octahedral, the paper's two blocks; trihedral, none).")
    body_mesh: TargetBodyMesh | None = Field(None, description='Foam or body as a mesh file with the radar centre marked; fitted like foam_boxes (both may be given).')

    @model_validator(mode="before")
    @classmethod
    def _legacy_type(cls, data: Any) -> Any:
        """Read `type: octahedral_reflector` (the key before `kind`) as kind octahedral."""
        if not isinstance(data, dict) or "type" not in data:
            return data
        data = dict(data)
        legacy = data.pop("type")
        if legacy not in LEGACY_TARGET_TYPES:
            raise ValueError(f"unknown targets.type {legacy!r} (write kind: {' or '.join(TARGET_KINDS)})")
        kind = LEGACY_TARGET_TYPES[legacy]
        if data.setdefault("kind", kind) != kind:
            raise ValueError(f"targets.type {legacy!r} contradicts kind {data['kind']!r} (drop type)")
        return data


class InitialGuess(StrictModel):
    """T_radar_lidar as a translation (m) and roll, pitch, yaw (deg, R = Rz Ry Rx)."""

    xyz_m: tuple[float, float, float] = Field((0.5, -0.25, 0.05), description='Translation of T_radar_lidar: the lidar origin in the radar frame (m).')
    rpy_deg: tuple[float, float, float] = Field((0.0, 0.0, 0.0), description='Roll, pitch, yaw of T_radar_lidar (deg, R = Rz(yaw) Ry(pitch) Rx(roll)).')

    def as_matrix(self):  # -> (4, 4) ndarray
        from radcal.geometry import transform_from_xyz_rpy

        return transform_from_xyz_rpy(self.xyz_m, self.rpy_deg)


class DatasetConfig(StrictModel):
    """dataset.yaml of dataset format v1."""

    format: Literal["radcal-dataset/1"] = Field("radcal-dataset/1", description='Format tag; must be radcal-dataset/1.')
    radar: RadarSpec = Field(default_factory=RadarSpec)
    lidar: LidarSpec = Field(default_factory=LidarSpec)
    imu: ImuSpec | None = Field(default_factory=ImuSpec)
    targets: TargetSpec = Field(default_factory=TargetSpec)
    initial_guess: InitialGuess = Field(default_factory=InitialGuess)
    scenes: list[str] | None = None  # default: every scene folder


# --- stages -----------------------------------------------------------------------------------
# Each stage owns one model; the factory that builds a stage's component unpacks it.


class StopsConfig(StrictModel):
    max_angular_rate_rad_s: float = Field(0.02, gt=0, description='A stop: gyro rate below this (IMU).')
    max_accel_deviation_m_s2: float = Field(0.15, gt=0, description='A stop: accelerometer within this of steady and of gravity (IMU).')
    min_duration_s: float = Field(0.5, gt=0)  # two radar turns; the simulator's stops last 1-1.5 s
    lidar_motion_threshold_m: float = Field(0.02, gt=0)  # used when there is no IMU
    lidar_motion_threshold_deg: float = Field(0.1, gt=0, description='Rotation limit of the lidar motion check between sweeps.')
    lidar_voxel_m: float = Field(0.25, gt=0)  # downsampling for the lidar motion check (GICP stays at mm level)
    smoothing_s: float = Field(0.1, gt=0)  # IMU smoothing; windows are shrunk by it at each end
    verify_with_lidar: bool = True  # an IMU cannot tell rest from constant velocity
    jobs: int = Field(0, ge=0, description="Worker processes finding the scenes' stops side by side (0: one per core, at most 2; 1: one scene after another); the stops are the same for any number.")


class MapConfig(StrictModel):
    voxel_size_m: float = Field(0.4, gt=0)  # FPFH scale: 0.2 m failed on 32-beam sweeps 10 m apart, 0.4 m did not
    icp_backend: Literal["small_gicp", "open3d"] = Field("small_gicp", description='Library of the ICP refinement.')
    min_fitness: float = Field(0.6, ge=0, le=1)  # off-ground points with a partner: right poses 0.85-0.99, wrong ones 0.55 (quick preset)
    max_rmse_m: float = Field(0.2, gt=0)  # inlier RMSE within icp_max_correspondence_m; sparse sweeps reach 0.17 when right
    icp_voxel_m: float = Field(0.2, gt=0)  # ICP and dense map (paper preset: 0.1 m gives 1 mm, 0.2 m 2 mm, at half the time)
    ground_distance_m: float = Field(0.1, gt=0)  # RANSAC ground plane of each sweep
    ground_range_m: float = Field(12.0, gt=0)  # ground kept for ICP within this (beyond: rings only)
    map_voxel_m: float = Field(0.1, gt=0)  # voxel of the saved dense map (of the ICP points)
    min_range_m: float = Field(1.0, ge=0)  # the rig itself
    max_range_m: float = Field(80.0, gt=0, description='Lidar points farther than this are left out of registration.')
    icp_max_correspondence_m: float = Field(0.3, gt=0, description='ICP: largest point-to-partner distance that counts.')
    icp_max_iterations: int = Field(30, ge=1, description='ICP iterations per pair of stops.')
    ransac_max_iterations: int = Field(100000, ge=1, description='RANSAC iterations of the FPFH global registration.')
    max_parent_tries: int = Field(3, ge=1)  # earlier stops a stop is tried against
    loop_closure_radius_m: float = Field(20.0, gt=0, description='Stops closer than this are tried as extra pose-graph edges.')
    max_loop_closures: int = Field(2, ge=0)  # extra pose-graph edges per stop, to its nearest earlier stops
    num_threads: int = Field(1, ge=1, description='Threads of Open3D and small_gicp in the map and targets stages; more than 1 is not bit-reproducible run to run.')
    jobs: int = Field(0, ge=0, description='Worker processes building the scene maps side by side (0: one per core, at most 2; 1: one scene after another); the maps are the same for any number.')


class TargetDetectConfig(StrictModel):
    ground_distance_m: float = Field(0.15, gt=0, description='RANSAC ground plane of the map: points within this are ground.')
    cluster_eps_m: float = Field(0.25, gt=0, description='DBSCAN neighbour distance of the off-ground clusters.')
    min_points: int = Field(30, ge=3)  # raw points on a target for a fit
    dbscan_min_points: int = Field(5, ge=1)  # on the voxelised map
    max_target_height_m: float = Field(3.0, gt=0)  # points higher than this above ground are ignored; a cluster that goes on above it is no candidate
    head_height_factor: float = Field(2.2, gt=0)  # head = top of a cluster, this many circumradii tall (octahedral with default foam; scaled by the declared target's height)
    min_size_factor: float = Field(1.0, gt=0)  # head's least horizontal size, in circumradii (octahedral; scaled by the declared kind's plate footprint)
    max_size_factor: float = Field(3.5, gt=0, description='Largest horizontal size of a head, in circumradii.')
    max_mast_radius_m: float = Field(0.1, gt=0)  # what is just under the head must be this thin
    neck_height_m: float = Field(0.15, gt=0)  # the mast test looks this far under the head: a low tripod's legs splay from 0.2 m under it (0.3 lost them)
    gather_radius_factor: float = Field(2.0, gt=0)  # raw points within this many circumradii are fitted
    model_spacing_m: float = Field(0.01, gt=0, description='Point spacing of the reflector model that is fitted.')
    fit_truncate_m: float = Field(0.05, gt=0, description='Fit: point-to-model distances are truncated at this (robust).')
    num_yaw_starts: int = Field(24, ge=1, description='Fit: yaw angles tried as starting orientations.')
    num_icp_starts: int = Field(8, ge=1, description='Fit: best-scoring starts refined by ICP.')
    # mesh: the plates and the default foam blocks (radcal.reflector.reflector_mesh) by ICP; plates:
    # the plates alone, robust to unmodelled foam and stands (radcal.frontend.plate_fit; issue 16);
    # both (the default since session 26): each, the mesh pose unless its plate cost is over MESH_PLATE_COST_RATIO
    # times the plate fit's (radcal.frontend.targets); no worse than mesh on every tuned build, far better where
    # the foam is not as declared, about 4x its CPU (BENCHMARKS.md, sessions 25-26).
    fit_model: Literal["mesh", "plates", "both"] = Field(
        "both", description='Target model fitted: the plates with the declared foam (mesh), the plates alone, or both, the declared pose kept while its plates fit about as well.'
    )
    template_refit: bool = Field(
        True, description="fit_model plates/both: refit every target without the body (foam) learnt from all targets' sightings pooled in the target frame (radcal.frontend.target_template)."
    )
    max_mesh_rmse_m: float = Field(0.025, gt=0)  # mesh gate: true targets fit to 0.010-0.022 m, clutter that passed the gates 0.027-0.04 m
    # The plate fit (radcal.frontend.plate_fit): gates measured on the plates only.
    plate_inlier_m: float = Field(0.05, gt=0, description='Plate fit: points farther than this from every plate (foam, stands) weigh nothing.')
    max_fit_points: int = Field(800, ge=10)  # the fit subsamples a target's points to this many (a paper-preset target has up to ~8000)
    max_fit_rmse_m: float = Field(0.025, gt=0, description='Gate: RMS distance of the points on the plates to the fitted plates (raised by its sampling spread for few points).')
    min_plate_inlier_fraction: float = Field(0.3, ge=0, le=1, description="Gate: share of a target's points on the fitted plates.")
    min_plate_points: int = Field(10, ge=1)  # gate: points on each plate (or a tenth of the target's plate points, if fewer)
    max_apex_sigma_m: float = Field(0.005, gt=0, description="Gate: standard error of the fitted apex (half the 1 cm worst centre aim, a 2-sigma bound): a plate pose's from each plate's inliers and the plate RMSE, the declared model's from the range noise measured on its rays and their geometry (where the sensor origins are known).")
    num_plate_starts: int = Field(72, ge=1)  # plate fit: best cells of the yaw/apex grid descended (radcal.frontend.plate_fit)
    num_triple_starts: int = Field(6, ge=0)  # plate fit: starts at corners of orthogonal plane triples
    num_polish: int = Field(3, ge=1)  # plate fit: best descents refined on more points, the best of them kept
    jobs: int = Field(0, ge=0, description='Worker processes fitting the scenes side by side (0: one per core, at most 2; 1: one scene after another); the targets are the same for any number.')
    mounting: Literal["catch_rain", "any"] = "catch_rain"  # catch_rain: the kind's standard mounting (octahedral a body diagonal vertical, trihedral axis level; radcal.reflector.mounting_rotation), only yaw free


class RadarDetectConfig(StrictModel):
    method: Literal["cfar", "fixed"] = Field("cfar", description='Detection threshold: CA-CFAR (smallest-of) or a fixed power value.')
    fixed_threshold: float = Field(80.0, ge=0, description='Power threshold (raw scan units) when method is fixed.')
    cfar_guard_bins: int = Field(10, ge=0)  # wider than the return itself (the simulated Navtech point is 8 bins wide)
    cfar_train_bins: int = Field(16, ge=1, description='CFAR training cells on each side, beyond the guard cells.')
    cfar_scale_db: float = Field(12.0, ge=0, description='CFAR: a cell is a detection this many dB above the local noise.')
    search_window_m: float = Field(1.0, gt=0, description="Search for a target's return within this range of where the current guess puts it.")
    search_window_deg: float = Field(4.0, gt=0, description='Search within this azimuth of where the current guess puts it.')
    sample_radius_m: float = Field(0.6, gt=0, description="Radar cells within this of the return's centre become samples.csv.")
    saturation_value: float = Field(255.0, gt=0)  # a peak at this value is clipped: rejected
    ambiguity_db: float = Field(6.0, ge=0)  # a second return this close to the peak: rejected
    ambiguity_guard_bins: int = Field(8, ge=1)  # the main return's own lobe, excluded from that test
    ambiguity_guard_rows: int = Field(3, ge=1, description='Azimuth rows of the main return excluded from the ambiguity test.')
    # Sub-bin centre (radcal.frontend.radar_detect), by measurement on the simulator (quick preset):
    # range centroid 5 mm vs parabola 32 mm median; azimuth parabola 0.014 deg vs centroid 0.067 deg.
    range_refine: Literal["centroid", "parabola"] = Field("centroid", description='Sub-bin range of the peak.')
    azimuth_refine: Literal["centroid", "parabola"] = Field("parabola", description='Sub-row azimuth of the peak.')
    centroid_drop_db: float = Field(3.0, gt=0, description='Centroid over the cells within this of the peak.')


class EnergyConfig(StrictModel):
    """The structured energy model of the `energy` configuration (radcal.calib.energy explains
    each choice and the measurement behind it)."""

    db_per_unit: float = Field(0.5, gt=0)  # sample energy -> dB (Navtech uint8: half-dB steps)
    saturation_units: float = Field(255.0, gt=0)  # a peak at or above this is clipped: left out
    range_exponent: float = Field(4.0, gt=0)  # received power ~ r^-exponent (radar equation)
    beam_half_width_deg: float = Field(8.0, gt=0)  # the learnt elevation pattern spans +- this
    beam_knot_spacing_deg: float = Field(0.3, gt=0, description='Knot spacing of the learnt elevation pattern (P-spline).')
    beam_smoothness: float = Field(3.0, gt=0)  # prior std (dB) of the knots' third differences outside the main lobe (sidelobes, nulls)
    beam_mainlobe_smoothness: float = Field(0.3, gt=0)  # the same over the main lobe, and everywhere in the first joint pass
    beam_stiff_halfwidths: float = Field(3.0, ge=0)  # the main lobe for that prior: |el| within this many half-beams
    rcs_order: int = Field(6, ge=0)  # Fourier order of the reflector's RCS against aspect azimuth
    rcs_prior_db: float = Field(1.5, gt=0)  # prior std of each RCS Fourier coefficient
    rcs_elevation_order: int = Field(0, ge=0)  # polynomial order of the RCS in the view's elevation (issue 17)
    rcs_elevation_aspect_order: int = Field(0, ge=0)  # Fourier order in aspect of its slope in that elevation
    rcs_elevation_prior_db: float = Field(3.0, gt=0)  # prior std of each of its coefficients (dB per 10 deg^n)
    robust_scale: float = Field(2.5, gt=0)  # Cauchy scale of the energy residuals, in their std
    rep_robust_scale: float = Field(1.5, gt=0)  # Cauchy scale of range/azimuth residuals (wrong peaks; measured)
    beam_ray: bool = True  # beam-aware ray hinge on observations the energy puts in the main lobe
    mainlobe_db: float = Field(6.0, gt=0)  # main lobe: within this of the beam's peak (two-way)
    rep_outside_beam_db: float = Field(0.0, ge=0, description="After the first joint pass, leave out of the range/azimuth and energy terms the observations whose target centre the learnt two-way elevation pattern puts more than this many dB below its peak (the peak there is likely the reflector's stand's, not the reflector's; result.json extras.outside_beam lists them). 0 (the default): off; 20 was measured (docs/method.md, BENCHMARKS.md): x better, z and some weak geometries worse.")
    min_mainlobe_observations: int = Field(8, ge=1)  # guard: fewer -> reprojection only
    max_energy_std_db: float = Field(6.0, gt=0)  # guard: a worse fit -> reprojection only
    max_consistency_chi2: float = Field(200.0, gt=0)  # guard: a gross contradiction of rep (its own model errors reach ~50)
    min_information_gain: float = Field(1.2, ge=1)  # guard: roll/pitch/z std must shrink this much (radcal.calib.energy)
    passes: int = Field(2, ge=1)  # refits with the noise levels re-estimated from the residuals
    # parts that can be switched off, for the ablation (each True/as set is the measured best)
    beam_shape: Literal["spline", "gaussian"] = "spline"  # learnt shape, or a Gaussian of learnt width
    elevation_pattern_file: Path | None = Field(None, description="A CSV of the radar's elevation pattern (docs/formats.md, \"Elevation pattern\"; relative to the working directory): the fit uses it instead of learning the pattern (amplitudes, RCS and the extrinsic still learnt; calib.energy.elevation_pattern_correction_db). None (the default): the pattern is learnt from the problem. `radcal export-pattern` writes a result's learnt pattern as such a file.")
    elevation_pattern_max_disagreement: float = Field(3.0, ge=0, description="With elevation_pattern_file: the fit with the pattern learnt is run too, and where the given pattern's roll, pitch or z differs from it by more than this many of its std, the given pattern is refused (a wrong width moved pitch 0.2-0.3 deg at 6-15 of its own std on the development variants) and the learnt fit returned, with a warning; 0: no check.")
    elevation_pattern_correction_db: float = Field(0.0, ge=0, description="With elevation_pattern_file: 0 (the default) holds the given pattern fixed; above 0, the fit learns a smooth correction to it with this prior std (dB) at each knot (radcal.calib.energy.given_pattern says which was measured better).")
    beam_floor: bool = True  # the sidelobe floor of the elevation pattern
    robust: bool = True  # Cauchy on the energy residuals (False: least squares)
    rep_first: bool = True  # staging: reprojection alone first, then the joint fit
    stiff_first_pass: bool = True  # the first joint pass holds the whole pattern at beam_mainlobe_smoothness
    free_start: bool = Field(False, description="From a cold start with a learnt pattern: also run the joint passes without the stiff first pass (radcal.calib.energy.starts): the objective has local minima in the pattern 3-9 mm apart in z on tuned tripod (BENCHMARKS.md, sessions 32-33), and each start's curvature sees only its own. Both ends are combined by start_choice and the stated std covers both; the energy fit takes about twice as long. Off by default: a pattern learnt this way on two datasets and reused on a third put z 2.4 cm off (0.3 cm staged alone; session 33). False: the staged start alone.")
    start_choice: Literal["mean", "lower_cost"] = Field("mean", description="With free_start: what the fit returns of the two starts' ends. mean: the lower-cost end's pattern with the extrinsic halfway between the two ends; lower_cost: the end whose robust cost is lower under both fits' noise levels (else the staged one). Either way each axis's std is at least both ends' curvature std, widened by the spread between them (docs/method.md).")
    start_disagreement_std: float = Field(1.0, gt=0, description="With free_start: the two starts' ends further apart than this many of their larger std on some axis are reported in a warning (result.warnings; extras.energy.start.disagree).")
    beam_from_data: bool = True  # initialise the beam's centre and width from the data
    guard: bool = True  # fall back to reprojection where the energy is uninformative
    reject_outliers_std: float = Field(6.0, ge=0)  # refit without observations whose range/azimuth residual exceeds this many robust std (0: off; radcal.calib.outliers)
    max_rejected_fraction: float = Field(0.3, gt=0, le=1)  # more than this over the threshold: reject none, warn
    range_offset: Literal["auto", "off"] = Field("off", description="auto: estimate the radar's range offset jointly when the targets' geometry separates it from the translation (radcal.calib.range_offset; result.json extras.range_offset says whether and why); off (the default, docs/method.md says why): only when calib.estimate_range_offset is set.")
    @field_validator("range_offset", mode="before")
    @classmethod
    def _offset_off(cls, v: object) -> object:
        return "off" if v is False else v  # YAML reads a bare `off` as false

    range_offset_max_std_inflation: float = Field(1.5, ge=1, description="auto: estimate the range offset only when doing so widens no extrinsic std (reprojection's curvature) by more than this factor.")


class CalibConfig(StrictModel):
    """The paper's optimiser (section III-C); defaults are the paper's."""

    # energy is the default because BENCHMARKS.md (bench_accuracy, paper preset, 5 seeds) measured it
    # 9-150x closer than every paper configuration in roll and pitch, 3-30x in z, and on par in x, y, yaw.
    loss: str = Field("energy", description="Loss configuration: energy (radcal's, the default) or the paper's rep, mlp, mlp+ray, rep+ray.")
    iterations: int = Field(400, ge=1)  # of the final (joint) stage; radcal.calib.optimize says why
    w_rep: float = Field(1000.0, ge=0, description='Weight of the reprojection loss (paper: 1000).')
    w_mlp: float = Field(1000.0, ge=0, description='Weight of the MLP energy-regression loss (paper: 1000).')
    w_ray: float = Field(100.0, ge=0, description='Weight of the ray-pass loss (paper: 100).')
    w_range: float = Field(1.0, ge=0, description='Within reprojection: weight of the range residual (m).')
    w_azimuth: float = Field(1.0, ge=0, description='Within reprojection: weight of the azimuth residual.')
    lr_network: float = Field(0.005, gt=0, description='Adam learning rate of the MLP (paper: 0.005).')
    lr_rotation: float = Field(0.005, gt=0, description='Adam learning rate of the axis-angle rotation (paper: 0.005).')
    lr_translation: float = Field(0.001, gt=0, description='Adam learning rate of the translation (paper: 0.001).')
    hidden_size: int = Field(128, ge=1, description='MLP width (paper: 128).')
    num_layers: int = Field(4, ge=2, description='MLP depth (paper: 4).')
    num_frequencies: int = Field(1, ge=0)  # measured: radcal.calib.model says why
    estimate_range_offset: bool = Field(False, description='Fit a radar range offset jointly with the extrinsic.')
    beam_constraint: bool = Field(True, description="energy: keep every target the radar sees through its main lobe within the declared elevation half-beam plus its angular radius of the radar plane (all targets when the problem has no usable samples); docs/method.md.")
    seed: int = Field(0, description='Seed of the MLP initialisation and sample draws.')
    # Where the paper is silent (radcal.calib.optimize explains each choice and its measurement):
    rep_warmup_iterations: int = Field(300, ge=0)  # energy configs: reprojection alone first
    network_warmup_iterations: int = Field(100, ge=0)  # then the MLP alone, extrinsic held
    joint_iterations: int = Field(200, ge=1)  # MLP configs' final joint stage: min(iterations, this)
    lr_final_fraction: float = Field(0.01, gt=0, le=1)  # cosine decay of every learning rate
    max_samples_per_observation: int = Field(8, ge=0)  # 0: all of them
    sample_radius_m: float = Field(0.6, gt=0)  # positions are divided by it before the encoding
    energy_scale: float = Field(255.0, gt=0)  # energies are divided by it (Navtech raw full scale)
    weak_angle_std_deg: float = Field(0.5, gt=0)  # warn when a parameter's std exceeds these
    weak_translation_std_m: float = Field(0.05, gt=0, description="Warn when a translation's std exceeds this.")
    energy: EnergyConfig = Field(default_factory=EnergyConfig)  # the `energy` configuration


class MonteCarloConfig(StrictModel):
    runs: int = Field(100, ge=0, description='Monte Carlo runs on random subsamples (paper: 100; 0: none).')
    fraction: float = Field(0.5, gt=0, le=1, description='Share of the observations each run keeps.')
    chunk_size: int = Field(25, ge=1)  # runs optimised together in one batch
    seed: int = Field(0, description='Seed of the subsample draws.')
    max_evaluations: int = Field(30, ge=1, description="energy: each least-squares solve of a Monte Carlo run stops after this many evaluations (calibrate's and the jackknife's refits: 200). The figure is the runs' spread, which 30 was measured to keep on a tuning and two held-out problems (15 did not: one held-out run ended in another valley), at about 0.65x the CPU time: BENCHMARKS.md \"The energy Monte Carlo's own solve budget\".")
    tol: float = Field(1e-10, gt=0, description="energy: each solve's xtol, ftol and gtol in a Monte Carlo run (calibrate's and the jackknife's: 1e-10).")
    warm_refit: bool = Field(True, description="energy: a Monte Carlo run's outlier refit starts from the run's own first fit (its pattern, RCS, amplitudes and noise levels) and runs the last joint pass only, instead of the whole staged fit from the initial guess (calibrate's and the jackknife's refits: cold). BENCHMARKS.md \"Warm-started outlier refits of the energy Monte Carlo\".")


class ReportConfig(StrictModel):
    title: str = Field("radcal calibration report", description='Title of report.html.')


class RunConfig(StrictModel):
    """The root config of `radcal run`: one section per stage."""

    stops: StopsConfig = Field(default_factory=StopsConfig)
    map: MapConfig = Field(default_factory=MapConfig)
    targets: TargetDetectConfig = Field(default_factory=TargetDetectConfig)
    radar: RadarDetectConfig = Field(default_factory=RadarDetectConfig)
    calib: CalibConfig = Field(default_factory=CalibConfig)
    monte_carlo: MonteCarloConfig = Field(default_factory=MonteCarloConfig)
    report: ReportConfig = Field(default_factory=ReportConfig)
