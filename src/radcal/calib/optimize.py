"""The paper's optimiser (section III-C): Adam on T_radar_lidar (and the MLP) under a loss
configuration, for one run or a batch of independent runs at once.

Where the paper is silent, each choice is a CalibConfig field measured on simulated problems with
known truth: cosine-decayed learning rates (constant ones never settle under Adam on an L1 loss),
staged energy configurations (reprojection, then the network alone, then jointly: joint from the
initial guess the network learns the wrong extrinsic's field), energies divided by energy_scale,
a joint stage of min(iterations, joint_iterations) and at most max_samples_per_observation
samples. docs/method.md ("The optimiser") has the measurements.
"""

from __future__ import annotations

import itertools
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np
import torch

from radcal.calib.losses import (
    LOSS_CONFIGS,
    LOSS_TERMS,
    TERMS_NEEDING_NETWORK,
    LossInputs,
    LossState,
    mlp_features,
    needs_samples,
    predicted_centres,
    reprojection_residuals,
)
from radcal.calib.model import BatchedExtrinsic, BatchedMLP, mlp_input_features
from radcal.calib.regression import (  # noqa: F401  # WITHOUT_PE_ITERATIONS: the report's text names it here
    WITHOUT_PE_ITERATIONS,
    cosine_scale,
    regression_error_without_encoding,
    regression_summary,
)
from radcal.calib.solvers import SOLVERS, Progress
from radcal.config import CalibConfig
from radcal.errors import ConfigError, ProblemError
from radcal.types import LOSS_NAMES, CalibrationProblem, CalibrationResult

log = logging.getLogger(__name__)



def check_loss(problem: CalibrationProblem, loss: str) -> None:
    """Raise a one-line ProblemError when `loss` is unknown or needs samples the problem lacks."""
    if loss in SOLVERS:
        return
    if loss not in LOSS_CONFIGS:
        known = ", ".join([*LOSS_CONFIGS, *SOLVERS])
        raise ConfigError(f"unknown loss configuration '{loss}' (known: {known})")
    if needs_samples(loss) and not problem.has_samples:
        raise ProblemError(
            f"loss '{loss}' needs the radar samples around each target (samples.csv), and this problem has "
            f"none; use --loss rep or --loss rep+ray"
        )


def select_samples(problem: CalibrationProblem, max_per_observation: int) -> np.ndarray:
    """Indices of the samples the regression uses: per observation, all of them when there are at
    most max_per_observation, else the strongest half and an even spread of the others.

    The choice depends on each observation's own samples only, so a subset of the observations
    selects the same samples (the Monte Carlo relies on this)."""
    assert problem.sample_obs_index is not None and problem.sample_energy is not None
    order = np.argsort(problem.sample_obs_index, kind="stable")
    counts = np.bincount(problem.sample_obs_index, minlength=problem.num_observations)
    if max_per_observation <= 0 or counts.max(initial=0) <= max_per_observation:
        return np.arange(len(problem.sample_obs_index))
    keep = []
    start = 0
    n_strong = max_per_observation // 2
    for c in counts:
        idx = order[start : start + c]
        start += c
        if c <= max_per_observation:
            keep.append(idx)
            continue
        by_energy = np.argsort(-problem.sample_energy[idx], kind="stable")
        strong = by_energy[:n_strong]
        rest = np.sort(by_energy[n_strong:])
        spread = rest[np.linspace(0, len(rest) - 1, max_per_observation - n_strong).round().astype(int)]
        keep.append(idx[np.sort(np.concatenate([strong, spread]))])
    return np.sort(np.concatenate(keep))


def _build_inputs(
    problem: CalibrationProblem, config: CalibConfig, obs_masks: np.ndarray, with_samples: bool
) -> LossInputs:
    f64 = torch.float64
    inputs = LossInputs(
        p_lidar=torch.as_tensor(problem.T_lidar_target[:, :3, 3], dtype=f64),
        R_lidar_target=torch.as_tensor(problem.T_lidar_target[:, :3, :3], dtype=f64),
        range_m=torch.as_tensor(problem.radar_range_m, dtype=f64),
        azimuth_rad=torch.as_tensor(problem.radar_azimuth_rad, dtype=f64),
        obs_mask=torch.as_tensor(obs_masks, dtype=f64),
        circumradius_m=float(problem.circumradius_m),
        sample_radius_m=config.sample_radius_m,
        num_frequencies=config.num_frequencies,
        w_range=config.w_range,
        w_azimuth=config.w_azimuth,
    )
    if not with_samples:
        return inputs
    assert problem.sample_obs_index is not None and problem.sample_xyz_radar is not None
    assert problem.sample_energy is not None
    chosen = select_samples(problem, config.max_samples_per_observation)
    obs_of = problem.sample_obs_index[chosen]
    per_run = [chosen[obs_masks[b][obs_of]] for b in range(obs_masks.shape[0])]
    S = max(1, max(len(p) for p in per_run))
    B = len(per_run)
    idx = np.zeros((B, S), dtype=np.int64)
    mask = np.zeros((B, S), dtype=np.float32)
    for b, p in enumerate(per_run):
        idx[b, : len(p)] = p
        mask[b, : len(p)] = 1.0
    idx_t = torch.as_tensor(idx)
    inputs.sample_xyz_radar = torch.as_tensor(problem.sample_xyz_radar, dtype=f64)[idx_t]
    inputs.sample_obs = torch.as_tensor(problem.sample_obs_index, dtype=torch.int64)[idx_t]
    inputs.sample_energy = (torch.as_tensor(problem.sample_energy, dtype=torch.float32) / config.energy_scale)[idx_t]
    inputs.sample_mask = torch.as_tensor(mask)
    return inputs


@dataclass
class BatchFit:
    """What optimise_batch returns for B runs."""

    loss: str
    T_radar_lidar: np.ndarray  # (B, 4, 4)
    range_offset_m: np.ndarray  # (B,)
    loss_curves: dict[str, np.ndarray]  # term name and "total" -> (B, iterations)
    final_losses: dict[str, np.ndarray]  # -> (B,)
    residual_range_m: np.ndarray  # (B, N), NaN where the observation is not in the run
    residual_azimuth_rad: np.ndarray  # (B, N)
    iterations: int
    converged: np.ndarray  # (B,) bool
    elapsed_s: float
    num_samples: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))  # (B,)
    regression: dict | None = None  # run 0's MLP fit of the energy (the report's Figs. 9 and 10)


def stage_plan(loss: str, config: CalibConfig) -> list[tuple[str, tuple[str, ...], int]]:
    """(what is fitted, terms, iterations) of each stage of a configuration."""
    terms = LOSS_CONFIGS[loss]
    if not any(t in TERMS_NEEDING_NETWORK for t in terms):
        return [("extrinsic", terms, config.iterations)]
    geometric = tuple(t for t in terms if t not in TERMS_NEEDING_NETWORK)
    net_terms = tuple(t for t in terms if t in TERMS_NEEDING_NETWORK)
    plan = []
    if config.rep_warmup_iterations and geometric:
        plan.append(("extrinsic", geometric, config.rep_warmup_iterations))
    if config.network_warmup_iterations:
        plan.append(("network", net_terms, config.network_warmup_iterations))
    plan.append(("all", terms, min(config.iterations, config.joint_iterations)))
    return plan


class _Curves:
    def __init__(self) -> None:
        self.rows: dict[str, list[torch.Tensor]] = {}
        self.length = 0

    def add(self, values: dict[str, torch.Tensor], total: torch.Tensor) -> None:
        for name, v in list(values.items()) + [("total", total)]:
            rows = self.rows.setdefault(name, [])
            rows.extend([torch.full_like(total, float("nan"))] * (self.length - len(rows)))
            rows.append(v.detach())
        self.length += 1

    def arrays(self) -> dict[str, np.ndarray]:
        out = {}
        for name, rows in self.rows.items():
            rows = rows + [torch.full_like(rows[0], float("nan"))] * (self.length - len(rows))
            out[name] = torch.stack(rows, -1).numpy().astype(np.float64)
        return out


def _stage_optimizer(what: str, state: LossState, config: CalibConfig) -> torch.optim.Adam:
    """Adam over what the stage fits: "extrinsic", "network" or "all"."""
    extrinsic, mlp = state.extrinsic, state.mlp
    groups = []
    if what in ("extrinsic", "all"):
        groups.append({"params": [extrinsic.rotation], "lr": config.lr_rotation})
        groups.append({"params": [extrinsic.translation], "lr": config.lr_translation})
    if what in ("network", "all") and mlp is not None:
        groups.append({"params": list(mlp.parameters()), "lr": config.lr_network})
    return torch.optim.Adam(groups)


def _profile_range_offset(state: LossState, inputs: LossInputs) -> None:
    """Set each run's range offset to the median of its range residuals: the exact minimiser of
    the L1 range term for the current extrinsic. Adam moves a parameter about one learning rate a
    step, so an offset of decimetres took the whole budget (with a -0.2 m bias `rep` ended at
    -0.17 m and pitch 6.5 deg off, issue 17); profiled out, the extrinsic follows the profile."""
    ext = state.extrinsic
    with torch.no_grad():
        p = predicted_centres(state, inputs)
        dr = inputs.range_m - torch.linalg.norm(p, dim=-1)
        dr = torch.where(inputs.obs_mask > 0, dr, torch.full_like(dr, float("nan")))
        ext.range_offset.copy_(torch.nanmedian(dr, dim=-1).values)


def _run_stage(what: str, terms: Sequence[str], n_iter: int, state: LossState, inputs: LossInputs,
               config: CalibConfig, weights: dict[str, float], curves: _Curves,
               tick: Callable[[], None]) -> np.ndarray | None:
    """n_iter Adam iterations of one stage (learning rates on a cosine decay), tick() after each.
    Returns the (B, 6) extrinsic step over the last 10% (None for the network-only stage)."""
    extrinsic, mlp = state.extrinsic, state.mlp
    opt = _stage_optimizer(what, state, config)
    if what == "network" and mlp is not None:
        with torch.no_grad():
            state.frozen_features = mlp_features(state, inputs)
    base_lrs = [g["lr"] for g in opt.param_groups]
    snapshot = None
    profile = config.estimate_range_offset and what != "network"
    if profile:
        _profile_range_offset(state, inputs)
    for i in range(n_iter):
        if i == int(0.9 * n_iter):
            snapshot = _extrinsic_vector(extrinsic)
        opt.zero_grad(set_to_none=True)
        values = {t: LOSS_TERMS[t](state, inputs) for t in terms}
        total = cast(torch.Tensor, sum(weights[t] * values[t] for t in terms))
        total.sum().backward()
        opt.step()
        if profile:
            _profile_range_offset(state, inputs)
        scale = cosine_scale(i + 1, n_iter, config.lr_final_fraction)
        for g, lr0 in zip(opt.param_groups, base_lrs):
            g["lr"] = lr0 * scale
        curves.add(values, total)
        tick()
    state.frozen_features = None
    if what != "network" and snapshot is not None:
        return _extrinsic_vector(extrinsic) - snapshot
    return None


def _check_batch(problem: CalibrationProblem, config: CalibConfig, loss: str, obs_masks: np.ndarray) -> None:
    check_loss(problem, loss)
    if config.num_frequencies < 1 and needs_samples(loss):
        raise ConfigError("calib.num_frequencies must be at least 1 for the regression loss")
    if np.any(np.asarray(obs_masks, dtype=bool).sum(1) < 3):
        raise ProblemError("every run needs at least 3 observations to fix 6 parameters")


def _run_plan(plan: list[tuple[str, tuple[str, ...], int]], state: LossState, inputs: LossInputs, config: CalibConfig,
              weights: dict[str, float], curves: _Curves, progress: Progress | None) -> np.ndarray:
    """Every stage of the plan in turn; returns (B,) converged: the last extrinsic stage's step under 0.01 deg and 1 mm."""
    total_iters = sum(n for _, _, n in plan)
    counter = itertools.count(1)  # iterations done, over every stage
    converged = np.zeros(inputs.obs_mask.shape[0], dtype=bool)
    for what, terms, n_iter in plan:
        step = _run_stage(what, terms, n_iter, state, inputs, config, weights, curves,
                          lambda: None if progress is None else progress(next(counter), total_iters))
        if step is not None:
            converged = (np.degrees(np.abs(step[:, :3])).max(1) < 0.01) & (np.abs(step[:, 3:]).max(1) < 1e-3)
    return converged


def optimise_batch(
    problem: CalibrationProblem,
    config: CalibConfig,
    obs_masks: np.ndarray,
    seeds: Sequence[int],
    loss: str | None = None,
    progress: Progress | None = None,
    regression_without_pe: bool = False,
) -> BatchFit:
    """Fit B runs at once: run b uses the observations where obs_masks[b] is True and seed seeds[b].

    Every run starts from problem.T_radar_lidar_initial. Losses are per-run means summed over the
    runs, so each run's gradient, and with Adam each run's path, is that of the run alone.
    With regression_without_pe (calibrate() sets it; the Monte Carlo does not), an MLP result's
    regression also holds run 0's error without positional encoding (the report's Fig. 10).
    """
    loss = loss or config.loss
    _check_batch(problem, config, loss, obs_masks)
    t0 = time.perf_counter()
    obs_masks = np.asarray(obs_masks, dtype=bool)
    B = obs_masks.shape[0]
    with_samples = needs_samples(loss)
    inputs = _build_inputs(problem, config, obs_masks, with_samples)
    extrinsic = BatchedExtrinsic(problem.T_radar_lidar_initial, B, config.estimate_range_offset)
    mlp = None
    if with_samples:
        mlp = BatchedMLP(mlp_input_features(config.num_frequencies), config.hidden_size, config.num_layers, seeds)
    state = LossState(extrinsic=extrinsic, mlp=mlp)
    weights = {name: float(getattr(config, f"w_{name}")) for name in LOSS_CONFIGS[loss]}
    plan = stage_plan(loss, config)
    curves = _Curves()
    converged = _run_plan(plan, state, inputs, config, weights, curves, progress)

    with torch.no_grad():
        final = {t: LOSS_TERMS[t](state, inputs) for t in LOSS_CONFIGS[loss]}
        final_total = cast(torch.Tensor, sum(weights[t] * final[t] for t in LOSS_CONFIGS[loss]))
        dr, daz = reprojection_residuals(state, inputs)
        regression = regression_summary(state, inputs, problem, config) if mlp is not None else None
    if regression is not None and regression_without_pe:
        regression["error_without_pe"] = regression_error_without_encoding(state, inputs, config, int(seeds[0]))
    nan = np.where(obs_masks, 1.0, np.nan)
    final_np = {k: v.numpy().astype(np.float64) for k, v in final.items()}
    final_np["total"] = final_total.numpy().astype(np.float64)
    return BatchFit(
        loss=loss,
        T_radar_lidar=extrinsic.matrices(),
        range_offset_m=extrinsic.range_offset.detach().numpy().copy(),
        loss_curves=curves.arrays(),
        final_losses=final_np,
        residual_range_m=dr.numpy() * nan,
        residual_azimuth_rad=daz.numpy() * nan,
        iterations=sum(n for _, _, n in plan),
        converged=converged,
        elapsed_s=time.perf_counter() - t0,
        num_samples=(inputs.sample_mask.sum(1).numpy().astype(np.int64) if inputs.sample_mask is not None
                     else np.zeros(B, dtype=np.int64)),
        regression=regression,
    )


def _extrinsic_vector(extrinsic: BatchedExtrinsic) -> np.ndarray:
    """(B, 6) rotation vector and translation, detached."""
    return torch.cat([extrinsic.rotation, extrinsic.translation], 1).detach().numpy().copy()


def calibrate(
    problem: CalibrationProblem, config: CalibConfig | None = None, progress: Progress | None = None
) -> CalibrationResult:
    """Calibrate T_radar_lidar with the loss configuration config.loss; returns a CalibrationResult
    with the curvature uncertainty of the reprojection part attached."""
    from radcal.calib.uncertainty import curvature_uncertainty

    config = config or CalibConfig()
    if config.loss in SOLVERS:  # a configuration with its own solver (radcal.calib.solvers)
        return SOLVERS[config.loss](problem, config, progress)
    fit = optimise_batch(problem, config, np.ones((1, problem.num_observations), dtype=bool), [config.seed],
                         progress=progress, regression_without_pe=True)
    T = fit.T_radar_lidar[0]
    uncertainty = curvature_uncertainty(problem, T, config, range_offset_m=float(fit.range_offset_m[0]))
    warnings = []
    if not fit.converged[0]:
        warnings.append(
            f"{fit.loss}: not converged (the extrinsic still moved more than 0.01 deg / 1 mm over the last "
            f"10% of iterations); raise calib.iterations"
        )
    warnings += [
        f"{name} is barely constrained by the data (curvature std {s:.3g} {'deg' if i < 3 else 'm'})"
        for i, (name, s) in enumerate(zip(("roll", "pitch", "yaw", "x", "y", "z"), uncertainty.std))
        if name in uncertainty.poorly_constrained
    ]
    extras: dict[str, Any] = {
        "range_offset_m": float(fit.range_offset_m[0]) if config.estimate_range_offset else None,
        "num_samples_used": int(fit.num_samples[0]),
        "stages": [{"fit": w, "terms": list(t), "iterations": n} for w, t, n in stage_plan(fit.loss, config)],
        "uncertainties": {"curvature": uncertainty},
        "config": config.model_dump(mode="json"),
    }
    if fit.regression is not None:
        extras["regression_examples"] = fit.regression["examples"]
        extras["regression_error"] = {"with_pe": fit.regression["error_with_pe"]}
        if "error_without_pe" in fit.regression:
            extras["regression_error"]["without_pe"] = fit.regression["error_without_pe"]
            network_iterations = sum(n for w, _, n in stage_plan(fit.loss, config) if w != "extrinsic")
            extras["regression_iterations"] = {"with_pe": network_iterations, "without_pe": WITHOUT_PE_ITERATIONS}
    return CalibrationResult(
        loss=fit.loss,
        T_radar_lidar=T,
        T_radar_lidar_initial=np.asarray(problem.T_radar_lidar_initial, dtype=np.float64),
        final_losses={k: float(v[0]) for k, v in fit.final_losses.items()},
        loss_curves={k: v[0] for k, v in fit.loss_curves.items()},
        residual_range_m=fit.residual_range_m[0],
        residual_azimuth_rad=fit.residual_azimuth_rad[0],
        obs_id=problem.obs_id.copy(),
        iterations=fit.iterations,
        converged=bool(fit.converged[0]),
        elapsed_s=fit.elapsed_s,
        uncertainty=uncertainty,
        warnings=tuple(warnings),
        extras=extras,
    )


def calibrate_all(
    problem: CalibrationProblem,
    config: CalibConfig | None = None,
    losses: Sequence[str] = LOSS_NAMES,
    progress: Callable[[str, int, int], None] | None = None,
) -> dict[str, CalibrationResult]:
    """calibrate() under each configuration in `losses` (default: the paper's four)."""
    config = config or CalibConfig()
    out = {}
    for name in losses:
        cb = (lambda d, n, _name=name: progress(_name, d, n)) if progress is not None else None
        out[name] = calibrate(problem, config.model_copy(update={"loss": name}), progress=cb)
    return out
