"""The loss terms of the paper (section III-C) and the registry of loss configurations.

A term maps the current state of B runs to a (B,) tensor, each run's own mean over its own
observations or samples. A configuration is a tuple of term names; its total is
sum(w_<term> * term). The paper's four configurations are LOSS_CONFIGS' first four entries,
exactly as the paper defines them; further configurations (issue 11's structured energy model,
for one) add a term to LOSS_TERMS and a name to LOSS_CONFIGS beside them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from radcal.calib.model import BatchedExtrinsic, BatchedMLP, positional_encoding
from radcal.calib.solvers import SOLVERS


@dataclass
class LossInputs:
    """Constant tensors of one batch of B runs over a problem of N observations.

    Observation tensors are shared by every run (obs_mask selects each run's rows); samples are
    gathered per run and padded (sample_mask marks the real ones).
    """

    p_lidar: torch.Tensor  # (N, 3) float64 target centres in the lidar frame
    R_lidar_target: torch.Tensor  # (N, 3, 3) float64
    range_m: torch.Tensor  # (N,) measured target-centre range
    azimuth_rad: torch.Tensor  # (N,) measured target-centre azimuth
    obs_mask: torch.Tensor  # (B, N) float64, 1 where the observation belongs to the run
    circumradius_m: float
    sample_xyz_radar: torch.Tensor | None = None  # (B, S, 3) float64
    sample_obs: torch.Tensor | None = None  # (B, S) int64 observation row of each sample
    sample_energy: torch.Tensor | None = None  # (B, S) float32, already divided by energy_scale
    sample_mask: torch.Tensor | None = None  # (B, S) float32
    sample_radius_m: float = 0.6
    num_frequencies: int = 4
    w_range: float = 1.0
    w_azimuth: float = 1.0


@dataclass
class LossState:
    """The parameters being fitted; `mlp` is None for configurations without the regression."""

    extrinsic: BatchedExtrinsic
    mlp: BatchedMLP | None = None
    # The MLP's input while the extrinsic is held (the network-only stage): computed once, since
    # recomputing the sample geometry costs ~10% of an MLP pass for nothing.
    frozen_features: torch.Tensor | None = None


def wrap_angle(a: torch.Tensor) -> torch.Tensor:
    """Wrap to (-pi, pi] through atan2 (smooth, and differentiable everywhere but at pi)."""
    return torch.atan2(torch.sin(a), torch.cos(a))


def _masked_mean(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    return (values * mask).sum(-1) / mask.sum(-1).clamp_min(1.0)


def predicted_centres(state: LossState, inputs: LossInputs) -> torch.Tensor:
    """(B, N, 3) lidar target centres in the radar frame: R p + t (the paper's Eq. 1)."""
    ext = state.extrinsic
    R = ext.rotation_matrix()
    return torch.einsum("bij,nj->bni", R, inputs.p_lidar) + ext.translation[:, None, :]


def reprojection_residuals(state: LossState, inputs: LossInputs) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, N) measured minus predicted range (m) and azimuth (rad, wrapped to (-pi, pi])."""
    p = predicted_centres(state, inputs)
    range_pred = torch.linalg.norm(p, dim=-1) + state.extrinsic.range_offset[:, None]
    az_pred = torch.atan2(p[..., 1], p[..., 0])
    return inputs.range_m - range_pred, wrap_angle(inputs.azimuth_rad - az_pred)


def rep_loss(state: LossState, inputs: LossInputs) -> torch.Tensor:
    """w_r L1(range) + w_theta L1(azimuth) (the paper's Eq. 2), per run."""
    dr, daz = reprojection_residuals(state, inputs)
    per_obs = inputs.w_range * dr.abs() + inputs.w_azimuth * daz.abs()
    return _masked_mean(per_obs, inputs.obs_mask)


def ray_distance(state: LossState, inputs: LossInputs) -> torch.Tensor:
    """(B, N) distance d from the target centre to the radar ray through the measured centre, in
    the target frame: the radar origin and the ray direction go through inv(T_radar_lidar) and
    inv(T_lidar_target); the target centre is the target frame's origin. The ray is a half-line
    from the radar, so a target behind the radar is measured to the radar origin."""
    ext = state.extrinsic
    R = ext.rotation_matrix()  # (B, 3, 3)
    origin_lidar = -torch.einsum("bji,bj->bi", R, ext.translation)  # R^T (0 - t)
    u_radar = torch.stack(
        [torch.cos(inputs.azimuth_rad), torch.sin(inputs.azimuth_rad), torch.zeros_like(inputs.azimuth_rad)], -1
    )  # (N, 3)
    u_lidar = torch.einsum("bji,nj->bni", R, u_radar)
    Rlt = inputs.R_lidar_target
    origin_t = torch.einsum("nji,bnj->bni", Rlt, origin_lidar[:, None, :] - inputs.p_lidar[None])
    u_t = torch.einsum("nji,bnj->bni", Rlt, u_lidar)
    s = (-(origin_t * u_t).sum(-1)).clamp_min(0.0)
    closest = origin_t + s[..., None] * u_t
    return torch.linalg.norm(closest, dim=-1)


def ray_loss(state: LossState, inputs: LossInputs) -> torch.Tensor:
    """max(0, d - r) with r the target's circumradius (the paper's Eq. 6), per run."""
    d = ray_distance(state, inputs)
    return _masked_mean(torch.relu(d - inputs.circumradius_m), inputs.obs_mask)


def samples_in_target_frame(state: LossState, inputs: LossInputs) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, S, 3) sample positions and (B, S, 3) ray directions in their target's frame:
    x_target = inv(T_lidar_target) inv(T_radar_lidar) x_radar (docs/formats.md, problem format v1)."""
    assert inputs.sample_xyz_radar is not None and inputs.sample_obs is not None
    ext = state.extrinsic
    R = ext.rotation_matrix()
    x_r = inputs.sample_xyz_radar
    norm = torch.linalg.norm(x_r, dim=-1, keepdim=True)
    d_r = x_r / norm
    if ext.range_offset.requires_grad:  # a cell read at range rho truly lies at rho - offset
        x_r = d_r * (norm - ext.range_offset[:, None, None])
    x_l = torch.einsum("bji,bsj->bsi", R, x_r - ext.translation[:, None, :])
    d_l = torch.einsum("bji,bsj->bsi", R, d_r)
    Rlt = inputs.R_lidar_target[inputs.sample_obs]  # (B, S, 3, 3)
    p = inputs.p_lidar[inputs.sample_obs]
    x_t = torch.einsum("bsji,bsj->bsi", Rlt, x_l - p)
    d_t = torch.einsum("bsji,bsj->bsi", Rlt, d_l)
    return x_t, d_t


def mlp_features(state: LossState, inputs: LossInputs) -> torch.Tensor:
    """(B, S, 12 L) float32: P(x_target / sample_radius) and P(d_target), the MLP's input."""
    x_t, d_t = samples_in_target_frame(state, inputs)
    x_n = (x_t / inputs.sample_radius_m).float()
    return torch.cat(
        [positional_encoding(x_n, inputs.num_frequencies), positional_encoding(d_t.float(), inputs.num_frequencies)],
        -1,
    )


def mlp_loss(state: LossState, inputs: LossInputs) -> torch.Tensor:
    """L1 between the MLP's predicted energy and the measured energy (the paper's Eq. 5), per run."""
    assert state.mlp is not None and inputs.sample_energy is not None and inputs.sample_mask is not None
    features = state.frozen_features if state.frozen_features is not None else mlp_features(state, inputs)
    pred = state.mlp(features)
    err = (pred - inputs.sample_energy).abs()
    return _masked_mean(err, inputs.sample_mask).double()


LossTerm = Callable[[LossState, LossInputs], torch.Tensor]

LOSS_TERMS: dict[str, LossTerm] = {"rep": rep_loss, "mlp": mlp_loss, "ray": ray_loss}
"""Term name -> function; its weight is CalibConfig.w_<name>."""

LOSS_CONFIGS: dict[str, tuple[str, ...]] = {
    "rep": ("rep",),
    "mlp": ("rep", "mlp"),
    "mlp+ray": ("rep", "mlp", "ray"),
    "rep+ray": ("rep", "ray"),
}
"""Configuration name -> its loss terms. The first four are the paper's, as the paper defines them."""

TERMS_NEEDING_SAMPLES = {"mlp"}
TERMS_NEEDING_NETWORK = {"mlp"}


def needs_samples(loss: str) -> bool:
    if loss in SOLVERS:
        return False  # energy falls back to reprojection, with a warning, without samples
    return any(t in TERMS_NEEDING_SAMPLES for t in LOSS_CONFIGS[loss])


