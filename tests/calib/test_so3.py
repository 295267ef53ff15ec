"""so3: against naive (scipy, series-free) versions, at and near zero angle, and by gradcheck."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from radcal.calib import so3
from radcal.geometry import euler_to_matrix as np_euler_to_matrix


def _rotvecs(n: int, seed: int = 0) -> torch.Tensor:
    g = np.random.default_rng(seed)
    axes = g.normal(size=(n, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([g.uniform(0, np.pi - 1e-3, n - 6), [0.0, 1e-12, 1e-7, 1e-4, np.pi - 1e-6, 3.0]])
    return torch.tensor(axes * angles[:, None], dtype=torch.float64)


def test_exp_matches_naive_rodrigues_and_scipy():
    w = _rotvecs(200)
    R = so3.axis_angle_to_matrix(w)
    np.testing.assert_allclose(R.numpy(), Rotation.from_rotvec(w.numpy()).as_matrix(), atol=1e-12)
    # naive Rodrigues with the exact sin/cos where the angle is not tiny
    big = w.norm(dim=-1) > 1e-3
    t = w[big].norm(dim=-1)[:, None, None]
    K = so3.hat(w[big] / t[..., 0])
    naive = torch.eye(3, dtype=torch.float64) + torch.sin(t) * K + (1 - torch.cos(t)) * K @ K
    np.testing.assert_allclose(R[big].numpy(), naive.numpy(), atol=1e-12)


def test_batched_shapes():
    w = torch.zeros(4, 5, 3, dtype=torch.float64)
    assert so3.axis_angle_to_matrix(w).shape == (4, 5, 3, 3)
    assert so3.matrix_to_axis_angle(so3.axis_angle_to_matrix(w)).shape == (4, 5, 3)
    assert so3.matrix_to_euler(so3.axis_angle_to_matrix(w)).shape == (4, 5, 3)


def test_log_inverts_exp_including_zero_and_near_pi():
    w = _rotvecs(200, seed=1)
    back = so3.matrix_to_axis_angle(so3.axis_angle_to_matrix(w))
    np.testing.assert_allclose(
        so3.axis_angle_to_matrix(back).numpy(), so3.axis_angle_to_matrix(w).numpy(), atol=1e-10
    )
    ok = w.norm(dim=-1) < np.pi - 1e-3  # axis sign is ambiguous only at pi
    np.testing.assert_allclose(back[ok].numpy(), w[ok].numpy(), atol=1e-9)
    np.testing.assert_allclose(
        back.numpy(), Rotation.from_matrix(so3.axis_angle_to_matrix(w).numpy()).as_rotvec(), atol=1e-6
    )


def test_euler_matches_geometry_convention():
    g = np.random.default_rng(2)
    rpy = np.stack([g.uniform(-3, 3, 100), g.uniform(-1.5, 1.5, 100), g.uniform(-3, 3, 100)], 1)
    R_np = np_euler_to_matrix(rpy)
    R_t = so3.euler_to_matrix(torch.tensor(rpy))
    np.testing.assert_allclose(R_t.numpy(), R_np, atol=1e-12)
    np.testing.assert_allclose(so3.matrix_to_euler(torch.tensor(R_np)).numpy(), rpy, atol=1e-9)


@pytest.mark.parametrize("scale", [0.0, 1e-6, 0.3, 2.0])
def test_exp_gradient_matches_finite_differences(scale):
    g = torch.Generator().manual_seed(3)
    w = (torch.randn(5, 3, generator=g, dtype=torch.float64) * scale).requires_grad_(True)
    assert torch.autograd.gradcheck(so3.axis_angle_to_matrix, (w,), eps=1e-7, atol=1e-6)


def test_exp_gradient_at_exactly_zero_is_the_hat_map():
    w = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    J = torch.autograd.functional.jacobian(so3.axis_angle_to_matrix, w)  # (3, 3, 3)
    for i in range(3):
        e = torch.zeros(3, dtype=torch.float64)
        e[i] = 1
        np.testing.assert_allclose(J[..., i].numpy(), so3.hat(e).numpy(), atol=1e-12)


@pytest.mark.parametrize("scale", [1e-6, 0.3, 2.0])
def test_log_and_euler_gradients_match_finite_differences(scale):
    g = torch.Generator().manual_seed(4)
    w = torch.randn(4, 3, generator=g, dtype=torch.float64) * scale
    R = so3.axis_angle_to_matrix(w)
    # perturb through the exp map so the input stays a rotation
    f_log = lambda d: so3.matrix_to_axis_angle(so3.axis_angle_to_matrix(d) @ R)  # noqa: E731
    f_eul = lambda d: so3.matrix_to_euler(so3.axis_angle_to_matrix(d) @ R)  # noqa: E731
    d = torch.full((4, 3), 1e-3, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(f_log, (d,), eps=1e-7, atol=1e-6)
    assert torch.autograd.gradcheck(f_eul, (d,), eps=1e-7, atol=1e-6)
