"""The value checks of problem format v1 (io.problem reads, these judge): numbers that parse and
are finite, a unit quaternion, a radar range and azimuth the declared radar can measure, a lidar
target and a radar sample within its reach, and the warnings about azimuths of another convention.
Each refusal is a one-line ProblemError naming the file and the line."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from radcal.errors import ProblemError
from radcal.io.plausibility import MAX_LEVER_ARM_M, non_finite_key

if TYPE_CHECKING:  # problem.py imports this module; only the annotation needs its model
    from radcal.io.problem import ProblemRadar

QUATERNION_TOL = 1e-3
MAX_RANGE_BINS = 65536
"""problem.yaml declares no maximum range: a radar measures at most this many bins of its declared
range_resolution_m (Navtech CTS350-X: 3768, Boreas 3360, RADIATE 576: this bound is generous)."""
AZIMUTH_MISMATCH_WARN_DEG = 20.0


def to_float(text: str, column: str, line: int, path: Path) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ProblemError(f"line {line}: column {column} is not a number ({text!r})", path) from None
    if not math.isfinite(value):
        raise ProblemError(f"line {line}: column {column} is {text} (NaN or infinite)", path)
    return value


def to_int(text: str, column: str, line: int, path: Path) -> int:
    try:
        return int(text)
    except ValueError:
        raise ProblemError(f"line {line}: column {column} is not an integer ({text!r})", path) from None


def quaternion_matrix(q: np.ndarray, line: int, path: Path) -> np.ndarray:
    with np.errstate(over="ignore"):  # a huge component gives an infinite norm: not unit, refused below
        norm = float(np.linalg.norm(q))  # numpy's norm, not math.hypot: the same bits as before the check
    if abs(norm - 1.0) > QUATERNION_TOL:
        raise ProblemError(
            f"line {line}: lidar quaternion (qx,qy,qz,qw) = {np.round(q, 6).tolist()} is not unit "
            f"(norm {norm:.6f})",
            path,
        )
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(q / norm).as_matrix()


def check_finite(doc: Any, path: Path) -> None:
    bad = non_finite_key(doc)
    if bad is not None:
        raise ProblemError(f"'{bad[0]}' is {bad[1]}: every number must be finite", path)


def max_range_m(radar: ProblemRadar) -> float:
    """The farthest range a radar of the declared bin size can report (MAX_RANGE_BINS bins)."""
    return radar.range_resolution_m * MAX_RANGE_BINS


def check_radar_measurement(range_m: float, azimuth_rad: float, line: int, path: Path, radar: ProblemRadar) -> None:
    """A range within (0, the radar's reach] and an azimuth within one turn, or a ProblemError."""
    if range_m <= 0:
        raise ProblemError(f"line {line}: radar_range_m must be positive, got {range_m!r}", path)
    reach = max_range_m(radar)
    if range_m > reach:
        raise ProblemError(
            f"line {line}: radar_range_m {range_m:g} is beyond {reach:g} m, the most a radar of range_resolution_m "
            f"{radar.range_resolution_m:g} reaches in {MAX_RANGE_BINS} bins (problem.yaml declares no maximum range)",
            path,
        )
    if abs(azimuth_rad) > 2 * math.pi:
        raise ProblemError(
            f"line {line}: radar_azimuth_rad {azimuth_rad:g} is outside one turn [-2 pi, 2 pi]: azimuths are radians, "
            "not degrees",
            path,
        )


def reach_m(radar: ProblemRadar) -> float:
    """How far from either sensor a target the radar measures can be: its reach plus a lever arm."""
    return max_range_m(radar) + MAX_LEVER_ARM_M


def check_lidar_position(xyz: list[float], line: int, path: Path, radar: ProblemRadar) -> None:
    distance = math.hypot(*xyz)
    if distance > reach_m(radar):
        raise ProblemError(
            f"line {line}: the target is {distance:g} m from the lidar (lidar_x, lidar_y, lidar_z), beyond "
            f"{reach_m(radar):g} m: the radar's reach ({MAX_RANGE_BINS} bins of range_resolution_m) plus "
            f"{MAX_LEVER_ARM_M:g} m",
            path,
        )


def check_sample_reach(xyz: np.ndarray, line: int, path: Path, radar: ProblemRadar) -> None:
    """A sample no farther from the radar than its reach, or a ProblemError."""
    if math.hypot(*xyz) > max_range_m(radar):
        raise ProblemError(
            f"line {line}: the sample (x, y, z) is {math.hypot(*xyz):g} m from the radar, beyond "
            f"its reach {max_range_m(radar):g} m ({MAX_RANGE_BINS} bins of range_resolution_m)",
            path,
        )


def azimuth_warnings(obs: dict[str, Any], T_radar_lidar_initial: np.ndarray) -> list[str]:
    """Warnings about azimuths that read as radians but may not be: outside [-pi, pi] (degrees, or a
    [0, 2 pi) convention, which is fine), or a median AZIMUTH_MISMATCH_WARN_DEG away from where the
    initial guess puts the targets seen by the lidar."""
    from radcal.geometry import transform_points, wrap_angle

    az = obs["radar_azimuth_rad"]
    warnings = []
    peak = float(np.max(np.abs(az)))
    if peak > math.pi:
        warnings.append(
            f"radar_azimuth_rad reaches {peak:.3f}, outside [-pi, pi] but within one turn: fine if the azimuths are "
            "in [0, 2 pi), wrong if they are degrees (radcal reads radians)"
        )
    p_radar = transform_points(T_radar_lidar_initial, obs["T_lidar_target"][:, :3, 3])
    predicted = np.arctan2(p_radar[:, 1], p_radar[:, 0])
    off_deg = float(np.degrees(np.median(np.abs(wrap_angle(az - predicted)))))
    if off_deg > AZIMUTH_MISMATCH_WARN_DEG:
        warnings.append(
            f"the measured azimuths are a median {off_deg:.1f} deg from where the initial guess puts the lidar's "
            f"targets (more than {AZIMUTH_MISMATCH_WARN_DEG:g} deg): check initial_guess (yaw, the direction "
            "T_radar_lidar) and that radar_azimuth_rad is radians, counter-clockwise seen from above"
        )
    return warnings
