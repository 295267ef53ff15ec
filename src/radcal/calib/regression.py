"""The MLP's energy regression as the report shows it (Figs. 9 and 10): run 0's predicted and
measured energy, and the error of a second network fitted without positional encoding."""

from __future__ import annotations

import math

import numpy as np
import torch

from radcal.calib.losses import LossInputs, LossState, mlp_features, samples_in_target_frame
from radcal.calib.model import BatchedMLP
from radcal.config import CalibConfig
from radcal.types import CalibrationProblem


def cosine_scale(i: int, n: int, final_fraction: float) -> float:
    """Learning-rate factor after iteration i of n: a cosine decay from 1 to final_fraction."""
    return final_fraction + (1.0 - final_fraction) * 0.5 * (1.0 + math.cos(math.pi * i / max(n, 1)))


def regression_summary(
    state: LossState, inputs: LossInputs, problem: CalibrationProblem, config: CalibConfig, max_examples: int = 4
) -> dict:
    """Run 0's predicted and measured energy (raw units): the examples of the observations with the most
    samples, and the prediction error of every sample, so that a user can see what the MLP learnt."""
    assert state.mlp is not None and inputs.sample_mask is not None and inputs.sample_energy is not None
    assert inputs.sample_obs is not None and inputs.sample_xyz_radar is not None
    keep = inputs.sample_mask[0].numpy() > 0
    predicted = state.mlp(mlp_features(state, inputs))[0].numpy()[keep] * config.energy_scale
    measured = inputs.sample_energy[0].numpy()[keep] * config.energy_scale
    obs = inputs.sample_obs[0].numpy()[keep]
    centre = np.stack([problem.radar_range_m * np.cos(problem.radar_azimuth_rad),
                       problem.radar_range_m * np.sin(problem.radar_azimuth_rad)], 1)
    distance = np.linalg.norm(inputs.sample_xyz_radar[0].numpy()[keep][:, :2] - centre[obs], axis=1)
    counts = np.bincount(obs, minlength=problem.num_observations)
    examples = [
        {"obs_id": int(problem.obs_id[k]), "distance_m": distance[obs == k].tolist(),
         "measured": measured[obs == k].tolist(), "predicted": predicted[obs == k].tolist()}
        for k in np.argsort(-counts, kind="stable")[:max_examples] if counts[k] > 0
    ]
    return {"examples": examples, "error_with_pe": (predicted - measured).tolist()}


WITHOUT_PE_ITERATIONS = 60
"""Adam iterations of the Fig. 10 comparison network (no positional encoding), set by cost: about
10% of an mlp run (measured in docs/method.md, "The regression figure's comparison network")."""


def regression_error_without_encoding(state: LossState, inputs: LossInputs, config: CalibConfig, seed: int,
                                      iterations: int = WITHOUT_PE_ITERATIONS) -> list[float]:
    """Run 0's regression error (predicted minus measured, raw energy units, per selected sample) of a
    second MLP of the same size fitted without positional encoding (the paper's Fig. 10).

    Its input is the raw target-frame position (divided by sample_radius_m, as the encoding's input
    is) and direction of each sample, with the extrinsic held at the final estimate, so the two
    networks see the same samples at the same place and differ only in the encoding. Network only,
    Adam at lr_network with the same cosine decay; the features are computed once.
    """
    assert inputs.sample_mask is not None and inputs.sample_energy is not None
    with torch.no_grad():
        x_t, d_t = samples_in_target_frame(state, inputs)
        features = torch.cat([x_t[:1] / inputs.sample_radius_m, d_t[:1]], -1).float()  # (1, S, 6)
    energy, mask = inputs.sample_energy[:1], inputs.sample_mask[:1]
    mlp = BatchedMLP(features.shape[-1], config.hidden_size, config.num_layers, [seed])
    opt = torch.optim.Adam(mlp.parameters(), lr=config.lr_network)
    for i in range(iterations):
        opt.zero_grad(set_to_none=True)
        loss = ((mlp(features) - energy).abs() * mask).sum() / mask.sum().clamp_min(1.0)
        loss.backward()
        opt.step()
        for g in opt.param_groups:
            g["lr"] = config.lr_network * cosine_scale(i + 1, iterations, config.lr_final_fraction)
    with torch.no_grad():
        keep = mask[0] > 0
        error = (mlp(features)[0] - energy[0])[keep] * config.energy_scale
    return error.numpy().astype(np.float64).tolist()
