"""Problem format v1: the folder `radcal calibrate` reads and the front end (or a user) writes.

```
PROBLEM/
  problem.yaml       format: radcal-problem/1; initial_guess {xyz_m, rpy_deg};
                     targets {circumradius_m}; radar {elevation_beamwidth_deg,
                     azimuth_beamwidth_deg, range_resolution_m, azimuths_per_turn};
                     optional ground_truth
                     {xyz_m, rpy_deg} (simulated problems); optional metadata (free mapping)
  observations.csv   obs_id,scene,stop,target,lidar_x,lidar_y,lidar_z,
                     lidar_qx,lidar_qy,lidar_qz,lidar_qw,radar_range_m,radar_azimuth_rad
  samples.csv        optional: obs_id,x,y,z,energy
```

Validation is strict: an unknown or missing column, a duplicate obs_id, a NaN, a non-unit
quaternion, a radar range beyond what the declared radar can measure, an azimuth outside one turn
or a sample of an unknown obs_id is a ProblemError naming the file and the line; a missing format
tag or a NaN or infinite number in problem.yaml is one naming the key. Azimuths that look like
another convention, or that the initial guess does not predict, are logged as warnings.
"""

from __future__ import annotations

import csv
import logging
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from pydantic import Field

from radcal.config import InitialGuess, StrictModel, read_yaml, validate_config
from radcal.errors import ConfigError, ProblemError
from radcal.geometry import (
    make_transform,
    matrix_to_quaternion,
    transform_from_xyz_rpy,
    transform_to_xyz_rpy,
)
from radcal.io.atomic import prepare_output_dir, write_text_atomic
from radcal.io.jsonio import plain
from radcal.io.plausibility import extrinsic_problem
from radcal.io.problem_checks import (  # noqa: F401  # MAX_RANGE_BINS, max_range_m, AZIMUTH_MISMATCH_WARN_DEG: importable here as before
    AZIMUTH_MISMATCH_WARN_DEG,
    MAX_RANGE_BINS,
    azimuth_warnings,
    check_finite,
    check_lidar_position,
    check_radar_measurement,
    check_sample_reach,
    max_range_m,
    quaternion_matrix,
    to_float,
    to_int,
)
from radcal.io.scan_grid import (
    MAX_AZIMUTHS_PER_TURN,
    MIN_AZIMUTHS_PER_TURN,
    infer_azimuths_per_turn,
    infer_range_resolution,
)
from radcal.types import CalibrationProblem

log = logging.getLogger(__name__)

PROBLEM_FORMAT = "radcal-problem/1"
PROBLEM_YAML = "problem.yaml"
OBSERVATIONS_CSV = "observations.csv"
SAMPLES_CSV = "samples.csv"

OBSERVATION_COLUMNS = (
    "obs_id", "scene", "stop", "target",
    "lidar_x", "lidar_y", "lidar_z", "lidar_qx", "lidar_qy", "lidar_qz", "lidar_qw",
    "radar_range_m", "radar_azimuth_rad",
)  # fmt: skip
SAMPLE_COLUMNS = ("obs_id", "x", "y", "z", "energy")


class ProblemTargets(StrictModel):
    circumradius_m: float = Field(0.2, gt=0, lt=5)


class ProblemRadar(StrictModel):
    elevation_beamwidth_deg: float = Field(1.8, gt=0, lt=90)
    azimuth_beamwidth_deg: float = Field(1.8, gt=0, lt=90)
    range_resolution_m: float = Field(0.0438, gt=0)
    # rows per turn (encoder_size / encoder step); optional: an old problem.yaml lacks it
    azimuths_per_turn: int | None = Field(None, ge=MIN_AZIMUTHS_PER_TURN, le=MAX_AZIMUTHS_PER_TURN)


class ProblemGroundTruth(StrictModel):
    """T_radar_lidar of a simulated problem, as the initial guess is given."""

    xyz_m: tuple[float, float, float]
    rpy_deg: tuple[float, float, float]


class ProblemYaml(StrictModel):
    """problem.yaml of problem format v1."""

    format: str = PROBLEM_FORMAT
    initial_guess: InitialGuess = Field(default_factory=InitialGuess)
    targets: ProblemTargets = Field(default_factory=ProblemTargets)
    radar: ProblemRadar = Field(default_factory=ProblemRadar)
    ground_truth: ProblemGroundTruth | None = None
    metadata: dict[str, Any] = Field(default_factory=dict)


# --- writing -----------------------------------------------------------------------------------


def _fmt(value: float) -> str:
    """Shortest text that reads back as the same float64."""
    return repr(float(value))


def _xyz_rpy(T: np.ndarray) -> tuple[list[float], list[float]]:
    xyz, rpy = transform_to_xyz_rpy(T)
    return [float(v) for v in xyz], [float(v) for v in rpy]


def problem_yaml_text(problem: CalibrationProblem) -> str:
    xyz, rpy = _xyz_rpy(problem.T_radar_lidar_initial)
    doc: dict[str, Any] = {
        "format": PROBLEM_FORMAT,
        "initial_guess": {"xyz_m": xyz, "rpy_deg": rpy},
        "targets": {"circumradius_m": float(problem.circumradius_m)},
        "radar": {
            "elevation_beamwidth_deg": float(problem.elevation_beamwidth_deg),
            "azimuth_beamwidth_deg": float(problem.azimuth_beamwidth_deg),
            "range_resolution_m": float(problem.range_resolution_m),
        },
    }
    if problem.azimuths_per_turn is not None:
        doc["radar"]["azimuths_per_turn"] = int(problem.azimuths_per_turn)
    if problem.T_radar_lidar_true is not None:
        gxyz, grpy = _xyz_rpy(problem.T_radar_lidar_true)
        doc["ground_truth"] = {"xyz_m": gxyz, "rpy_deg": grpy}
    if problem.metadata:
        doc["metadata"] = plain(problem.metadata, nonfinite_as_none=False)  # YAML holds .nan
    return yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)


def observations_csv_text(problem: CalibrationProblem) -> str:
    quats = matrix_to_quaternion(problem.T_lidar_target[:, :3, :3])
    lines = [",".join(OBSERVATION_COLUMNS)]
    for k in range(problem.num_observations):
        p = problem.T_lidar_target[k, :3, 3]
        scene = problem.scene[k]
        if "," in scene or '"' in scene or "\n" in scene:
            raise ProblemError(f"scene name {scene!r} may not hold a comma, quote or newline")
        row = [str(int(problem.obs_id[k])), scene, str(int(problem.stop[k])), str(int(problem.target[k]))]
        row += [_fmt(v) for v in p] + [_fmt(v) for v in quats[k]]
        row += [_fmt(problem.radar_range_m[k]), _fmt(problem.radar_azimuth_rad[k])]
        lines.append(",".join(row))
    return "\n".join(lines) + "\n"


def samples_csv_text(problem: CalibrationProblem) -> str:
    assert problem.sample_obs_index is not None and problem.sample_xyz_radar is not None
    assert problem.sample_energy is not None
    ids = problem.obs_id[problem.sample_obs_index]
    lines = [",".join(SAMPLE_COLUMNS)]
    for i, xyz, e in zip(ids, problem.sample_xyz_radar, problem.sample_energy):
        lines.append(f"{int(i)},{_fmt(xyz[0])},{_fmt(xyz[1])},{_fmt(xyz[2])},{_fmt(e)}")
    return "\n".join(lines) + "\n"


def write_problem(problem: CalibrationProblem, folder: str | Path, force: bool = False) -> Path:
    """Write `problem` as problem format v1 into `folder` (refused when it holds files, unless force).

    Each file is written atomically; problem.yaml last, so a folder with problem.yaml is complete.
    """
    folder = prepare_output_dir(folder, force, what="problem folder")
    write_text_atomic(folder / OBSERVATIONS_CSV, observations_csv_text(problem))
    if problem.has_samples:
        write_text_atomic(folder / SAMPLES_CSV, samples_csv_text(problem))
    write_text_atomic(folder / PROBLEM_YAML, problem_yaml_text(problem))
    return folder


# --- reading -----------------------------------------------------------------------------------


def _read_csv(path: Path, columns: tuple[str, ...]) -> list[tuple[int, list[str]]]:
    """(line number, fields) of every data row; the header must be exactly `columns` (any order)."""
    try:
        fh = open(path, newline="", encoding="utf-8")
    except FileNotFoundError:
        raise ProblemError("file not found", path) from None
    except OSError as exc:
        raise ProblemError(f"cannot read file ({exc})", path) from None
    with fh:
        reader = csv.reader(fh)
        try:
            header = next(reader)
        except StopIteration:
            raise ProblemError(f"empty file; expected the header {','.join(columns)}", path) from None
        except (csv.Error, UnicodeDecodeError) as exc:
            raise ProblemError(f"not a CSV file ({exc})", path) from None
        header = [h.strip() for h in header]
        unknown = [h for h in header if h not in columns]
        if unknown:
            raise ProblemError(
                f"line 1: unknown column(s) {', '.join(unknown)}; expected {','.join(columns)}", path
            )
        missing = [c for c in columns if c not in header]
        if missing:
            raise ProblemError(f"line 1: missing column(s) {', '.join(missing)}", path)
        if len(set(header)) != len(header):
            raise ProblemError("line 1: a column appears twice", path)
        order = [header.index(c) for c in columns]
        rows = []
        try:
            for fields in reader:
                line = reader.line_num
                if not fields or all(not f.strip() for f in fields):
                    continue
                if len(fields) != len(header):
                    raise ProblemError(f"line {line}: {len(fields)} fields, expected {len(header)}", path)
                rows.append((line, [fields[i].strip() for i in order]))
        except (csv.Error, UnicodeDecodeError) as exc:
            raise ProblemError(f"line {reader.line_num}: not valid CSV ({exc})", path) from None
    return rows


def _read_yaml_doc(path: Path) -> ProblemYaml:
    try:
        doc = read_yaml(path)
    except ConfigError as exc:
        raise ProblemError(exc.reason, path) from None
    if isinstance(doc, dict) and "format" not in doc:
        raise ProblemError(f"missing required key 'format' (the first line must be format: {PROBLEM_FORMAT})", path)
    if isinstance(doc, dict) and doc.get("format") != PROBLEM_FORMAT:
        raise ProblemError(f"format is {doc.get('format')!r}, expected {PROBLEM_FORMAT!r}", path)
    # before the bounds (pydantic says a NaN circumradius "should be less than 5") and after (a "nan" string)
    check_finite({k: v for k, v in doc.items() if k != "metadata"} if isinstance(doc, dict) else None, path)
    try:
        problem_yaml = validate_config(ProblemYaml, doc, path)
    except ConfigError as exc:
        raise ProblemError(exc.reason, path) from None
    check_finite(problem_yaml.model_dump(exclude={"metadata"}), path)
    for name, pose in (("initial_guess", problem_yaml.initial_guess), ("ground_truth", problem_yaml.ground_truth)):
        problem = None if pose is None else extrinsic_problem(name, pose.xyz_m, pose.rpy_deg)
        if problem is not None:
            raise ProblemError(problem, path)
    return problem_yaml


def _read_observations(path: Path, radar: ProblemRadar) -> dict[str, Any]:
    rows = _read_csv(path, OBSERVATION_COLUMNS)
    if not rows:
        raise ProblemError("no observations (the file holds only its header)", path)
    obs_id, scene, stop, target, T, rng, az = [], [], [], [], [], [], []
    first_line: dict[int, int] = {}
    for line, f in rows:
        oid = to_int(f[0], "obs_id", line, path)
        if oid in first_line:
            raise ProblemError(f"line {line}: duplicate obs_id {oid} (first on line {first_line[oid]})", path)
        first_line[oid] = line
        if not f[1]:
            raise ProblemError(f"line {line}: column scene is empty", path)
        vals = [to_float(f[i], OBSERVATION_COLUMNS[i], line, path) for i in range(4, 13)]
        R = quaternion_matrix(np.array(vals[3:7]), line, path)
        check_radar_measurement(vals[7], vals[8], line, path, radar)
        check_lidar_position(vals[0:3], line, path, radar)
        obs_id.append(oid)
        scene.append(f[1])
        stop.append(to_int(f[2], "stop", line, path))
        target.append(to_int(f[3], "target", line, path))
        T.append(make_transform(R, vals[0:3]))
        rng.append(vals[7])
        az.append(vals[8])
    return dict(
        obs_id=np.array(obs_id, dtype=np.int64),
        scene=tuple(scene),
        stop=np.array(stop, dtype=np.int64),
        target=np.array(target, dtype=np.int64),
        T_lidar_target=np.stack(T),
        radar_range_m=np.array(rng, dtype=np.float64),
        radar_azimuth_rad=np.array(az, dtype=np.float64),
    )


def _read_samples(path: Path, obs_id: np.ndarray, radar: ProblemRadar) -> dict[str, Any]:
    rows = _read_csv(path, SAMPLE_COLUMNS)
    row_of = {int(o): k for k, o in enumerate(obs_id)}
    index = np.empty(len(rows), dtype=np.int64)
    values = np.empty((len(rows), 4), dtype=np.float64)
    for m, (line, f) in enumerate(rows):
        oid = to_int(f[0], "obs_id", line, path)
        k = row_of.get(oid)
        if k is None:
            raise ProblemError(f"line {line}: obs_id {oid} is not in {OBSERVATIONS_CSV}", path)
        index[m] = k
        for j, name in enumerate(SAMPLE_COLUMNS[1:]):
            values[m, j] = to_float(f[j + 1], name, line, path)
        check_sample_reach(values[m, :3], line, path, radar)
    return dict(sample_obs_index=index, sample_xyz_radar=values[:, :3], sample_energy=values[:, 3])


def read_problem(folder: str | Path) -> CalibrationProblem:
    """Read a problem format v1 folder; any invalid content is a ProblemError naming file and line."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ProblemError("problem folder not found (expected problem.yaml and observations.csv in it)", folder)
    doc = _read_yaml_doc(folder / PROBLEM_YAML)
    obs = _read_observations(folder / OBSERVATIONS_CSV, doc.radar)
    samples: dict[str, Any] = {}
    if (folder / SAMPLES_CSV).exists():
        samples = _read_samples(folder / SAMPLES_CSV, obs["obs_id"], doc.radar)
    truth = None
    if doc.ground_truth is not None:
        truth = transform_from_xyz_rpy(doc.ground_truth.xyz_m, doc.ground_truth.rpy_deg)
    for warning in azimuth_warnings(obs, doc.initial_guess.as_matrix()):
        log.warning("%s: %s", folder / OBSERVATIONS_CSV, warning)
    azimuths_per_turn, resolution = _scan_geometry(doc.radar, samples, folder / PROBLEM_YAML)
    return CalibrationProblem(
        **obs,
        T_radar_lidar_initial=doc.initial_guess.as_matrix(),
        circumradius_m=doc.targets.circumradius_m,
        elevation_beamwidth_deg=doc.radar.elevation_beamwidth_deg,
        azimuth_beamwidth_deg=doc.radar.azimuth_beamwidth_deg,
        range_resolution_m=resolution,
        azimuths_per_turn=azimuths_per_turn,
        T_radar_lidar_true=truth,
        metadata=dict(doc.metadata),
        **samples,
    )


def _scan_geometry(radar: ProblemRadar, samples: dict[str, Any], path: Path) -> tuple[int | None, float]:
    """(azimuths_per_turn, range_resolution_m): as declared, else (an old problem.yaml) inferred from
    the samples with a logged note; without samples an undeclared grid matters to nothing but the
    range check, which keeps the default bin size."""
    declared = radar.model_fields_set
    n, res = radar.azimuths_per_turn, radar.range_resolution_m
    if not samples or ("azimuths_per_turn" in declared and "range_resolution_m" in declared):
        return n, res
    xyz, obs = samples["sample_xyz_radar"], samples["sample_obs_index"]
    az = np.arctan2(xyz[:, 1], xyz[:, 0])
    if n is None:
        n = infer_azimuths_per_turn(az, obs)
        log.info("%s: radar.azimuths_per_turn not declared; %s from the samples' azimuths (declare it: "
                 "docs/formats.md)", path, "none could be inferred" if n is None else f"inferred {n}")
    if "range_resolution_m" not in declared:
        inferred = infer_range_resolution(np.linalg.norm(xyz[:, :2], axis=1), az, obs, n)
        if inferred is not None:
            res = inferred
        log.info("%s: radar.range_resolution_m not declared; %s (declare it: docs/formats.md)", path,
                 f"inferred {res:.6g} m from the samples' ranges" if inferred is not None
                 else f"the default {res:g} m (none could be inferred)")
    return n, res
