"""What the optimiser fits: the extrinsic T_radar_lidar and the paper's energy MLP, batched over runs.

Everything carries a leading run dimension B, so that one optimisation fits B independent
problems at once (the Monte Carlo); a single calibration is B = 1. Runs never mix: every
parameter tensor is (B, ...), every loss is summed over runs, and Adam is element-wise, so run b
follows exactly the path it would follow alone.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
from torch import nn

from radcal.calib import so3


def positional_encoding(x: torch.Tensor, num_frequencies: int) -> torch.Tensor:
    """The paper's Eq. 3 on each coordinate: (..., D) -> (..., D * 2L).

    P(x, 2i) = sin(2^i pi x), P(x, 2i + 1) = cos(2^i pi x), i = 0 .. L-1; per coordinate the
    2L values are laid out as sin, cos of frequency 0, then of frequency 1, and so on.

    Positions come divided by the sample radius (0.6 m), so x is in about [-1, 1] and frequency
    0 spans the sample disk once. The number of frequencies (CalibConfig.num_frequencies, default
    1) was chosen by measurement (problem_factory seeds 1 and 2, mlp, 150 joint iterations, 16
    samples per observation): roll/pitch error (norm of both) for L = 1, 2, 4, 6, 8 was
    0.12, 0.19, 0.33, 1.00, 3.02 deg and 0.14, 0.25, 0.60, 0.82, 0.14 deg, while the energy fit
    improved with L (L1 4.5 -> 0.5 raw units). More frequencies let the network explain each
    observation's energy by its own position, which is exactly the mismatch the extrinsic should
    be moved to remove; the NeRF reason for high frequencies (sharp image detail) does not apply
    to a smooth beam pattern.
    """
    freqs = (2.0 ** torch.arange(num_frequencies, dtype=x.dtype, device=x.device)) * math.pi
    angles = x[..., :, None] * freqs  # (..., D, L)
    enc = torch.stack([torch.sin(angles), torch.cos(angles)], -1)  # (..., D, L, 2)
    return enc.reshape(*x.shape[:-1], -1)


class BatchedExtrinsic(nn.Module):
    """B copies of T_radar_lidar as axis-angle w (B, 3) and translation t (B, 3), plus an optional
    radar range offset (B,) (real radars carry one; it otherwise leaks into the translation)."""

    def __init__(self, T_initial: np.ndarray, runs: int, estimate_range_offset: bool = False) -> None:
        super().__init__()
        T0 = torch.as_tensor(np.asarray(T_initial), dtype=torch.float64)
        w0 = so3.matrix_to_axis_angle(T0[:3, :3])
        self.rotation = nn.Parameter(w0.expand(runs, 3).clone())
        self.translation = nn.Parameter(T0[:3, 3].expand(runs, 3).clone())
        self.range_offset = nn.Parameter(torch.zeros(runs, dtype=torch.float64), requires_grad=estimate_range_offset)

    def rotation_matrix(self) -> torch.Tensor:
        """(B, 3, 3) R_radar_lidar."""
        return so3.axis_angle_to_matrix(self.rotation)

    def matrices(self) -> np.ndarray:
        """(B, 4, 4) T_radar_lidar as numpy."""
        with torch.no_grad():
            B = self.rotation.shape[0]
            T = torch.eye(4, dtype=torch.float64).repeat(B, 1, 1)
            T[:, :3, :3] = self.rotation_matrix()
            T[:, :3, 3] = self.translation
        return T.numpy()


class BatchedMLP(nn.Module):
    """B independent MLPs (the paper: four linear layers, hidden size 128, ReLU), evaluated with
    batched matmuls: x (B, M, in) -> (B, M).

    Run b's weights are drawn from its own seed with torch.nn.Linear's default initialisation,
    so that a batch of runs starts exactly where each run would start alone.
    """

    def __init__(self, in_features: int, hidden: int, num_layers: int, seeds: Sequence[int]) -> None:
        super().__init__()
        sizes = [in_features] + [hidden] * (num_layers - 1) + [1]
        weights: list[list[torch.Tensor]] = [[] for _ in range(num_layers)]
        biases: list[list[torch.Tensor]] = [[] for _ in range(num_layers)]
        for seed in seeds:
            g = torch.Generator().manual_seed(int(seed))
            for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:])):
                bound = 1.0 / math.sqrt(n_in)  # nn.Linear: kaiming_uniform(a=sqrt 5) and its bias rule
                weights[i].append((torch.rand(n_in, n_out, generator=g) * 2 - 1) * bound)
                biases[i].append((torch.rand(1, n_out, generator=g) * 2 - 1) * bound)
        self.weights = nn.ParameterList([nn.Parameter(torch.stack(w)) for w in weights])
        self.biases = nn.ParameterList([nn.Parameter(torch.stack(b)) for b in biases])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = x
        last = len(self.weights) - 1
        for i, (W, b) in enumerate(zip(self.weights, self.biases)):
            h = torch.baddbmm(b, h, W)
            if i < last:
                h = torch.relu(h)
        return h[..., 0]


def mlp_input_features(num_frequencies: int) -> int:
    """Width of the MLP's input: position and direction, 3 coordinates each, 2L values each."""
    return 2 * 3 * 2 * num_frequencies
