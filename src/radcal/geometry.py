"""SE(3) and SO(3) in numpy: the conventions of the whole package (no torch here).

`T_a_b` is a 4x4 homogeneous matrix that maps points in frame b into frame a,
`p_a = T_a_b @ p_b`, so `T_a_b @ T_b_c == T_a_c`. Euler angles for reporting follow
R = Rz(yaw) @ Ry(pitch) @ Rx(roll), given as (roll, pitch, yaw). Quaternions are (x, y, z, w).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from radcal.errors import RadcalError

FloatArray = NDArray[np.float64]

_EULER_ORDER = "ZYX"  # intrinsic z-y'-x'': R = Rz @ Ry @ Rx


def make_transform(rotation: ArrayLike, translation: ArrayLike) -> FloatArray:
    """Build T (4x4) from a 3x3 rotation and a 3-vector translation."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(rotation, dtype=float)
    T[:3, 3] = np.asarray(translation, dtype=float).reshape(3)
    return T


def invert_transform(T_a_b: ArrayLike) -> FloatArray:
    """T_b_a from T_a_b, using R^T rather than a general inverse. Works on (..., 4, 4)."""
    T = np.asarray(T_a_b, dtype=float)
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    out = np.zeros_like(T)
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, t)
    out[..., 3, 3] = 1.0
    return out


def compose(*transforms: ArrayLike) -> FloatArray:
    """T_a_b @ T_b_c @ ... in order."""
    out = np.eye(4)
    for T in transforms:
        out = out @ np.asarray(T, dtype=float)
    return out


def transform_points(T_a_b: ArrayLike, points_b: ArrayLike) -> FloatArray:
    """Map points (N, 3) in frame b into frame a."""
    T = np.asarray(T_a_b, dtype=float)
    p = np.asarray(points_b, dtype=float)
    return p @ T[:3, :3].T + T[:3, 3]


def is_proper_transform(T: ArrayLike, tol: float = 1e-6) -> bool:
    """True when T is a finite 4x4 with an orthonormal, right-handed rotation and [0 0 0 1] last row."""
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        return False
    R = T[:3, :3]
    return bool(
        np.allclose(R.T @ R, np.eye(3), atol=tol)
        and abs(np.linalg.det(R) - 1.0) < tol
        and np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=tol)
    )


def check_transform(T: ArrayLike, what: str = "transform", tol: float = 1e-6) -> FloatArray:
    """Return T as float array, or raise RadcalError saying why it is not a proper SE(3) matrix."""
    arr = np.asarray(T, dtype=float)
    if arr.shape != (4, 4):
        raise RadcalError(f"{what} must be 4x4, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise RadcalError(f"{what} has NaN or infinite entries")
    if not is_proper_transform(arr, tol):
        raise RadcalError(f"{what} is not a rigid transform (rotation not orthonormal with det +1, or last row not [0 0 0 1])")
    return arr


def euler_to_matrix(rpy_rad: ArrayLike) -> FloatArray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) from (roll, pitch, yaw) in radians; (..., 3) -> (..., 3, 3)."""
    rpy = np.asarray(rpy_rad, dtype=float)
    return Rotation.from_euler(_EULER_ORDER, rpy[..., ::-1]).as_matrix()


def matrix_to_euler(R: ArrayLike) -> FloatArray:
    """(roll, pitch, yaw) in radians with R = Rz Ry Rx; pitch in [-pi/2, pi/2]."""
    return Rotation.from_matrix(np.asarray(R, dtype=float)).as_euler(_EULER_ORDER)[..., ::-1]


def axis_angle_to_matrix(rotvec: ArrayLike) -> FloatArray:
    """Rodrigues: axis * angle (..., 3) -> (..., 3, 3). Stable at zero angle."""
    return Rotation.from_rotvec(np.asarray(rotvec, dtype=float)).as_matrix()


def matrix_to_axis_angle(R: ArrayLike) -> FloatArray:
    """(..., 3, 3) -> axis * angle (..., 3), angle in [0, pi]."""
    return Rotation.from_matrix(np.asarray(R, dtype=float)).as_rotvec()


def quaternion_to_matrix(quat_xyzw: ArrayLike) -> FloatArray:
    """Unit quaternion (x, y, z, w) -> rotation matrix. Raises when the quaternion is not unit."""
    q = np.asarray(quat_xyzw, dtype=float)
    norm = np.linalg.norm(q, axis=-1)
    if not np.all(np.isfinite(q)) or np.any(np.abs(norm - 1.0) > 1e-3):
        raise RadcalError(f"quaternion {np.round(q, 6).tolist()} is not a unit quaternion (norm {np.round(norm, 6).tolist()})")
    return Rotation.from_quat(q).as_matrix()


def matrix_to_quaternion(R: ArrayLike) -> FloatArray:
    """Rotation matrix -> unit quaternion (x, y, z, w) with w >= 0."""
    q = Rotation.from_matrix(np.asarray(R, dtype=float)).as_quat()
    return np.where(q[..., 3:4] < 0, -q, q)


def transform_from_xyz_rpy(xyz_m: ArrayLike, rpy_deg: ArrayLike) -> FloatArray:
    """T from a translation in metres and (roll, pitch, yaw) in degrees (R = Rz Ry Rx)."""
    return make_transform(euler_to_matrix(np.radians(np.asarray(rpy_deg, dtype=float))), xyz_m)


def transform_to_xyz_rpy(T: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """(xyz in metres, (roll, pitch, yaw) in degrees) of T."""
    T = np.asarray(T, dtype=float)
    return T[:3, 3].copy(), np.degrees(matrix_to_euler(T[:3, :3]))


def transform_to_parameters(T: ArrayLike) -> FloatArray:
    """(6,) (roll, pitch, yaw) in degrees then (x, y, z) in metres of T: the order of
    radcal.types.PARAMETER_NAMES and of CalibrationResult.parameters."""
    xyz, rpy = transform_to_xyz_rpy(T)
    return np.concatenate([rpy, xyz])


def wrap_parameter_angles(d: ArrayLike) -> FloatArray:
    """A copy of d (..., 6), differences of transform_to_parameters, with roll, pitch and yaw
    wrapped to [-180, 180) degrees; x, y, z as they are."""
    out = np.array(d, dtype=float)
    out[..., :3] = (out[..., :3] + 180.0) % 360.0 - 180.0
    return out


def rotation_angle_deg(R_a: ArrayLike, R_b: ArrayLike) -> float:
    """Geodesic angle between two rotations, in degrees."""
    R = np.asarray(R_a, dtype=float).T @ np.asarray(R_b, dtype=float)
    c = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    return float(np.degrees(np.arccos(c)))


def cartesian_to_polar(points_radar: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Radar-frame points (N, 3) -> (range_m, azimuth_rad in (-pi, pi], elevation_rad)."""
    p = np.asarray(points_radar, dtype=float)
    range_m = np.linalg.norm(p, axis=-1)
    azimuth_rad = np.arctan2(p[..., 1], p[..., 0])
    elevation_rad = np.arctan2(p[..., 2], np.linalg.norm(p[..., :2], axis=-1))
    return range_m, azimuth_rad, elevation_rad


def wrap_angle(angle_rad: ArrayLike) -> FloatArray:
    """Wrap to (-pi, pi]."""
    a = np.asarray(angle_rad, dtype=float)
    wrapped = np.mod(a + np.pi, 2.0 * np.pi) - np.pi
    return np.where(wrapped == -np.pi, np.pi, wrapped)
