"""Monte Carlo robustness (the paper's Fig. 8): K runs, each on a random subsample of the
observations, all from the same initial guess, fitted together as one batched optimisation.

Runs are independent inside the batch (radcal.calib.model explains why), so the batch gives what
K sequential calibrations with the same subsets and seeds give (`monte_carlo_sequential`, the
reference the tests compare it with). Chunks of `chunk_size` runs bound the memory and keep
each chunk's activations small enough for the cache (100 MLPs in one bmm ran twice slower per
model than one: docs/method.md).

    calibrate_with_uncertainty(problem, config, mc) -> CalibrationResult   the use-case: calibrate,
        the jackknife over targets as the primary uncertainty (radcal.calib.robust_covariance), then
        (mc.runs > 0) the Monte Carlo, attached by attach_monte_carlo as the robustness figure

The Monte Carlo is the paper's robustness figure (Fig. 8): the spread of fits on half the data.
It is not the full fit's uncertainty (a half-data fit is sqrt(2) noisier, and `energy` falls back
to reprojection on some halves), so it is primary only for a result without a jackknife.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from radcal.calib.optimize import calibrate, optimise_batch
from radcal.calib.solvers import REFITS, SOLVERS, Progress
from radcal.calib.uncertainty import monte_carlo_uncertainty
from radcal.config import CalibConfig, MonteCarloConfig
from radcal.errors import ProblemError
from radcal.geometry import transform_to_parameters
from radcal.types import (
    PARAMETER_NAMES,
    CalibrationProblem,
    CalibrationResult,
    Uncertainty,
)


@dataclass(frozen=True)
class MonteCarloResult:
    loss: str
    parameters: np.ndarray  # (runs, 6) roll, pitch, yaw (deg), x, y, z (m)
    T_radar_lidar: np.ndarray  # (runs, 4, 4)
    rows: np.ndarray  # (runs, n) observation rows of each run
    seeds: np.ndarray  # (runs,) network seed of each run
    converged: np.ndarray  # (runs,) bool
    uncertainty: Uncertainty
    elapsed_s: float


def monte_carlo_subsets(num_observations: int, mc: MonteCarloConfig) -> np.ndarray:
    """(runs, n) sorted observation rows, n = round(fraction * N), drawn from mc.seed."""
    n = int(round(mc.fraction * num_observations))
    if n < 3:
        raise ProblemError(
            f"a Monte Carlo run of {mc.fraction:.0%} of {num_observations} observations keeps {n}; at least 3 are needed"
        )
    rng = np.random.default_rng(mc.seed)
    return np.stack([np.sort(rng.choice(num_observations, n, replace=False)) for _ in range(mc.runs)])


def _seeds(config: CalibConfig, runs: int) -> np.ndarray:
    return config.seed + np.arange(runs, dtype=np.int64)


def _parameters(T: np.ndarray) -> np.ndarray:
    return np.array([transform_to_parameters(Tk) for Tk in T])


def monte_carlo(
    problem: CalibrationProblem,
    config: CalibConfig,
    mc: MonteCarloConfig | None = None,
    progress: Progress | None = None,
) -> MonteCarloResult:
    """mc.runs calibrations under config.loss on random subsamples, batched chunk by chunk.

    progress(runs_done, runs) is called after each chunk."""
    mc = mc or MonteCarloConfig()
    if config.loss in SOLVERS:  # their own solvers are not batched: the runs one by one, by its refit if any
        return monte_carlo_sequential(problem, config, mc, jobs=_jobs(mc.runs), refit=config.loss in REFITS)
    t0 = time.perf_counter()
    rows = monte_carlo_subsets(problem.num_observations, mc)
    seeds = _seeds(config, mc.runs)
    T_all, conv = [], []
    for start in range(0, mc.runs, mc.chunk_size):
        chunk = slice(start, min(start + mc.chunk_size, mc.runs))
        masks = np.zeros((len(rows[chunk]), problem.num_observations), dtype=bool)
        for b, r in enumerate(rows[chunk]):
            masks[b, r] = True
        fit = optimise_batch(problem, config, masks, list(seeds[chunk]))
        T_all.append(fit.T_radar_lidar)
        conv.append(fit.converged)
        if progress is not None:
            progress(chunk.stop, mc.runs)
    T = np.concatenate(T_all) if T_all else np.zeros((0, 4, 4))
    return _runs_result(config, T, rows, seeds, np.concatenate(conv) if conv else np.zeros(0, dtype=bool), t0)


def _jobs(runs: int) -> int:
    """Worker processes for `runs` sequential runs: one per core (at most 2 below 8 runs: a worker
    costs ~3 s of start-up, an energy run on half the data ~2 s)."""
    import os

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return 1 if runs < 4 else max(1, min(cores, 2 if runs < 8 else cores))


_WORKER: dict[str, object] = {}  # a worker's problem, sent once (not one subset per run)


def _one_thread(problem: CalibrationProblem | None = None) -> None:
    import torch

    torch.set_num_threads(1)  # one torch thread per worker (radcal.workers: one BLAS thread): the workers fill the cores
    _WORKER["problem"] = problem


def run_budget(mc: MonteCarloConfig) -> dict[str, float | bool]:
    """The solver budget of each Monte Carlo run's refit (solvers.REFITS' keywords): the figure is
    the runs' spread, which a looser stop than the full fit's and an outlier refit warm-started
    from the run's first fit were measured to keep (BENCHMARKS.md "The energy Monte Carlo's own
    solve budget", "Warm-started outlier refits of the energy Monte Carlo"); the jackknife's
    refits keep calibrate's."""
    return {"max_nfev": mc.max_evaluations, "tol": mc.tol, "warm_refit": mc.warm_refit}


RunArgs = tuple[np.ndarray | None, CalibConfig, bool, dict[str, float | bool]]


def _calibrate_one(args: RunArgs, problem: CalibrationProblem | None = None) -> tuple[np.ndarray, bool]:
    """One run's (T_radar_lidar, converged) on the problem's observation rows (None: problem
    itself): by calibrate(), or by the solver's refit with `budget` (converged, as its calibrate
    reports it). problem None: the worker's (_one_thread)."""
    rows, config, refit, budget = args
    problem = problem if problem is not None else _WORKER["problem"]  # type: ignore[assignment]
    assert isinstance(problem, CalibrationProblem)
    sub = problem if rows is None else problem.subset(rows)
    if refit:
        return REFITS[config.loss](sub, config, **budget), True
    result = calibrate(sub, config)
    return result.T_radar_lidar, result.converged


def monte_carlo_sequential(
    problem: CalibrationProblem, config: CalibConfig, mc: MonteCarloConfig | None = None, jobs: int = 1,
    refit: bool = False,
) -> MonteCarloResult:
    """The reference: the same runs through calibrate() on problem.subset(), one after another, or
    over `jobs` worker processes (what monte_carlo() does for the configurations with a solver of
    their own: the same figures, as each run is deterministic). refit: through the solver's refit
    (solvers.REFITS: the estimate without the full result's reports) with the Monte Carlo's solver
    budget (run_budget) instead of calibrate()."""
    mc = mc or MonteCarloConfig()
    t0 = time.perf_counter()
    rows = monte_carlo_subsets(problem.num_observations, mc)
    seeds = _seeds(config, mc.runs)
    budget = run_budget(mc)
    args: list[RunArgs] = [(r, config.model_copy(update={"seed": int(s)}), refit, budget) for r, s in zip(rows, seeds)]
    if jobs > 1:  # the runs are independent and deterministic: the same figures, over the cores
        from radcal.workers import run_in_pool

        # one run per task: 100 runs in chunks of 12 left a core idle for the last chunk's ~20 s
        results = run_in_pool(_calibrate_one, [(a,) for a in args], jobs, initializer=_one_thread, initargs=(problem,))
    else:
        results = [_calibrate_one(a, problem) for a in args]
    T = np.stack([T for T, _ in results])
    return _runs_result(config, T, rows, seeds, np.array([c for _, c in results]), t0)


def attach_monte_carlo(result: CalibrationResult, mcr: MonteCarloResult, mc: MonteCarloConfig, *,
                       annotate: bool = True) -> CalibrationResult:
    """The result with the Monte Carlo runs, and their uncertainty as the primary one unless the
    result's is a jackknife (module doc: the Monte Carlo is the robustness figure, not the verdict's).

    annotate (`radcal calibrate`): also extras["uncertainties"]["monte_carlo"], extras
    ["monte_carlo_info"] and a warning per poorly constrained parameter; `radcal demo` has always
    attached the runs and the uncertainty alone (annotate=False keeps its result.json as it was)."""
    keep = result.uncertainty is not None and result.uncertainty.source == "jackknife"
    primary = result.uncertainty if keep else mcr.uncertainty
    if not annotate:
        return dataclasses.replace(result, monte_carlo=mcr.parameters, uncertainty=primary)
    extras = dict(result.extras)
    extras["uncertainties"] = {**extras.get("uncertainties", {}), "monte_carlo": mcr.uncertainty}
    extras["monte_carlo_info"] = {"fraction": mc.fraction, "seed": mc.seed, "elapsed_s": mcr.elapsed_s,
                                  "converged_runs": int(mcr.converged.sum())}
    warnings = list(result.warnings) + [
        f"{name} is barely constrained by the data (Monte Carlo std "
        f"{mcr.uncertainty.std[i]:.3g} {'deg' if i < 3 else 'm'})"
        for i, name in enumerate(PARAMETER_NAMES)
        if name in mcr.uncertainty.poorly_constrained
    ]
    if keep:  # the Monte Carlo's own flags are the robustness figure's, not the verdict's
        warnings = list(result.warnings)
    return dataclasses.replace(result, monte_carlo=mcr.parameters, uncertainty=primary,
                               warnings=tuple(dict.fromkeys(warnings)), extras=extras)


def calibrate_with_uncertainty(
    problem: CalibrationProblem,
    config: CalibConfig,
    mc: MonteCarloConfig,
    progress: Progress | None = None,
    mc_progress: Progress | None = None,
    *,
    annotate: bool = True,
    robust: bool = True,
) -> CalibrationResult:
    """calibrate(problem, config); with robust, the jackknife over targets as the primary
    uncertainty (radcal.calib.robust_covariance); then, when mc.runs > 0, mc.runs Monte Carlo runs
    attached (attach_monte_carlo). mc_progress(0, mc.runs) announces the Monte Carlo, then each chunk."""
    from radcal.calib.robust_covariance import with_robust_uncertainty

    result = calibrate(problem, config, progress=progress)
    if robust:
        result = with_robust_uncertainty(problem, config, result)
    if mc.runs <= 0:
        return result
    if result.loss == "energy":  # a given elevation pattern the result refused: the runs refit what it returned
        from radcal.calib.energy.given_pattern import config_for_result

        config = config_for_result(config, result.extras)
    if mc_progress is not None:
        mc_progress(0, mc.runs)
    mcr = monte_carlo(problem, config, mc, progress=mc_progress)
    return attach_monte_carlo(result, mcr, mc, annotate=annotate)


def _runs_result(config: CalibConfig, T: np.ndarray, rows: np.ndarray, seeds: np.ndarray, converged: np.ndarray,
                 t0: float) -> MonteCarloResult:
    """The Monte Carlo's result from its runs' extrinsics (batched or one by one alike)."""
    params = _parameters(T)
    return MonteCarloResult(loss=config.loss, parameters=params, T_radar_lidar=T, rows=rows, seeds=seeds,
                            converged=converged, uncertainty=monte_carlo_uncertainty(params, config),
                            elapsed_s=time.perf_counter() - t0)
