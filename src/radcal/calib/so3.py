"""Batched SO(3) in torch: exp and log maps of axis-angle vectors, and Euler angles for reporting.

Shapes are (..., 3) for axis-angle vectors and (..., 3, 3) for matrices; every function works in
any float dtype and keeps gradients finite at zero angle (the initial guess of the paper is the
identity rotation, so the optimiser starts exactly there). Euler angles follow docs/method.md
("Conventions"):
R = Rz(yaw) @ Ry(pitch) @ Rx(roll), returned as (roll, pitch, yaw).
"""

from __future__ import annotations

import torch

_SMALL_ANGLE2 = 1e-8  # below this squared angle the Taylor series is exact to float64 precision


def hat(v: torch.Tensor) -> torch.Tensor:
    """(..., 3) -> (..., 3, 3) skew-symmetric matrix with hat(a) @ b == cross(a, b)."""
    zero = torch.zeros_like(v[..., 0])
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    return torch.stack(
        [
            torch.stack([zero, -z, y], -1),
            torch.stack([z, zero, -x], -1),
            torch.stack([-y, x, zero], -1),
        ],
        -2,
    )


def axis_angle_to_matrix(rotvec: torch.Tensor) -> torch.Tensor:
    """Rodrigues' formula, (..., 3) -> (..., 3, 3): R = I + A K + B K^2 with K = hat(w).

    A = sin(t)/t and B = (1 - cos t)/t^2 switch to their Taylor series near t = 0 so that both
    the value and the gradient are exact there (a plain sqrt would give a NaN gradient at 0).
    """
    theta2 = (rotvec * rotvec).sum(-1)
    small = theta2 < _SMALL_ANGLE2
    safe2 = torch.where(small, torch.ones_like(theta2), theta2)
    theta = torch.sqrt(safe2)
    a = torch.where(small, 1.0 - theta2 / 6.0, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24.0, (1.0 - torch.cos(theta)) / safe2)
    K = hat(rotvec)
    eye = torch.eye(3, dtype=rotvec.dtype, device=rotvec.device).expand(K.shape)
    return eye + a[..., None, None] * K + b[..., None, None] * (K @ K)


def matrix_to_quaternion(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> unit quaternion (..., 4) as (x, y, z, w), w >= 0 (Shepperd's method).

    Each of the four candidate formulas is accurate where its pivot is largest; pick that one.
    """
    m = R
    trace = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    pivots = torch.stack([m[..., 0, 0], m[..., 1, 1], m[..., 2, 2], trace], -1)
    cands = torch.stack(
        [
            torch.stack([1 + 2 * m[..., 0, 0] - trace, m[..., 0, 1] + m[..., 1, 0],
                         m[..., 0, 2] + m[..., 2, 0], m[..., 2, 1] - m[..., 1, 2]], -1),
            torch.stack([m[..., 0, 1] + m[..., 1, 0], 1 + 2 * m[..., 1, 1] - trace,
                         m[..., 1, 2] + m[..., 2, 1], m[..., 0, 2] - m[..., 2, 0]], -1),
            torch.stack([m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1],
                         1 + 2 * m[..., 2, 2] - trace, m[..., 1, 0] - m[..., 0, 1]], -1),
            torch.stack([m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0],
                         m[..., 1, 0] - m[..., 0, 1], 1 + trace], -1),
        ],
        -2,
    )  # fmt: skip
    best = pivots.argmax(-1)
    q = torch.gather(cands, -2, best[..., None, None].expand(*best.shape, 1, 4)).squeeze(-2)
    q = q / torch.linalg.norm(q, dim=-1, keepdim=True)
    return torch.where(q[..., 3:4] < 0, -q, q)


def matrix_to_axis_angle(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> axis * angle (..., 3), angle in [0, pi]; through the quaternion, which is
    well conditioned everywhere (the trace formula loses all precision near 0 and pi)."""
    q = matrix_to_quaternion(R)
    v, w = q[..., :3], q[..., 3]
    s2 = (v * v).sum(-1)
    small = s2 < _SMALL_ANGLE2
    s = torch.sqrt(torch.where(small, torch.ones_like(s2), s2))
    # angle = 2 atan2(s, w); factor = angle / s, with its series 2/w (1 - s^2/(3 w^2)) near 0
    factor = torch.where(small, 2.0 / w * (1.0 - s2 / (3.0 * w * w)), 2.0 * torch.atan2(s, w) / s)
    return v * factor[..., None]


def matrix_to_euler(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (roll, pitch, yaw) (..., 3) in radians with R = Rz(yaw) Ry(pitch) Rx(roll).

    pitch = atan2(-R20, hypot(R00, R10)) rather than asin(-R20): accurate near +-90 degrees too.
    """
    roll = torch.atan2(R[..., 2, 1], R[..., 2, 2])
    pitch = torch.atan2(-R[..., 2, 0], torch.hypot(R[..., 0, 0], R[..., 1, 0]))
    yaw = torch.atan2(R[..., 1, 0], R[..., 0, 0])
    return torch.stack([roll, pitch, yaw], -1)


def euler_to_matrix(rpy: torch.Tensor) -> torch.Tensor:
    """(roll, pitch, yaw) (..., 3) in radians -> R = Rz Ry Rx (..., 3, 3)."""
    cr, sr = torch.cos(rpy[..., 0]), torch.sin(rpy[..., 0])
    cp, sp = torch.cos(rpy[..., 1]), torch.sin(rpy[..., 1])
    cy, sy = torch.cos(rpy[..., 2]), torch.sin(rpy[..., 2])
    return torch.stack(
        [
            torch.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], -1),
            torch.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], -1),
            torch.stack([-sp, cp * sr, cp * cr], -1),
        ],
        -2,
    )
