"""Fabricated but self-consistent calibration results for the evaluation tests.

The problem comes from tests/calib/problem_factory.py (a seeded generator with physics that
matter to the losses); the results are fabricated near the truth, with residuals, loss curves,
Monte Carlo runs, an uncertainty and MLP extras computed consistently from that problem.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "calib"))

from problem_factory import make_problem  # noqa: E402,F401

from radcal.evaluate import metrics  # noqa: E402
from radcal.geometry import transform_from_xyz_rpy  # noqa: E402
from radcal.types import PARAMETER_NAMES, CalibrationProblem, CalibrationResult, Uncertainty  # noqa: E402

# per configuration: offset from the truth (roll, pitch, yaw deg; x, y, z m) and Monte Carlo spread
OFFSETS = {
    "rep": ((0.9, 3.5, 0.05, 0.004, -0.003, 0.03), (0.4, 0.5, 0.03, 0.005, 0.005, 0.03)),
    "mlp": ((0.2, -0.4, 0.02, 0.002, 0.001, 0.005), (0.08, 0.12, 0.02, 0.003, 0.003, 0.01)),
    "mlp+ray": ((-0.1, 0.1, 0.01, 0.001, 0.001, -0.004), (0.05, 0.06, 0.02, 0.003, 0.003, 0.008)),
    "rep+ray": ((0.1, 0.6, 0.03, 0.003, -0.002, 0.012), (0.2, 0.3, 0.03, 0.004, 0.004, 0.04)),
}


def fabricate_result(problem: CalibrationProblem, loss: str, seed: int = 0, mc_runs: int = 12) -> CalibrationResult:
    rng = np.random.default_rng(seed)
    offset, spread = OFFSETS[loss]
    truth = metrics.parameters_of(problem.T_radar_lidar_true)
    p = truth + np.asarray(offset)
    T = transform_from_xyz_rpy(p[3:], p[:3])
    rep = metrics.reprojection(problem, T)
    iters = 50
    curve = 10.0 * np.exp(-np.arange(iters) / 10.0) + 0.5
    runs = p + rng.normal(0.0, 1.0, (max(mc_runs, 2), 6)) * np.asarray(spread)
    std = runs.std(axis=0, ddof=1)
    poorly = tuple(n for n, s, u in zip(PARAMETER_NAMES, std, metrics.PARAMETER_UNITS)
                   if s > (0.5 if u == "deg" else 0.03))
    extras = {}
    if loss.startswith("mlp"):
        examples = []
        for k in range(3):
            m = rng.uniform(40, 200, 30)
            examples.append({"obs_id": int(problem.obs_id[k]), "measured": m.tolist(),
                             "predicted": (m + rng.normal(0, 5, 30)).tolist()})
        extras = {"regression_examples": examples,
                  "regression_error": {"with_pe": rng.normal(0, 4, 300).tolist(),
                                       "without_pe": rng.normal(0, 9, 300).tolist()}}
    return CalibrationResult(
        loss=loss,
        T_radar_lidar=T,
        T_radar_lidar_initial=problem.T_radar_lidar_initial,
        final_losses={"rep": float(curve[-1]), "total": float(curve[-1] * 1.5)},
        loss_curves={"rep": curve, "total": curve * 1.5},
        residual_range_m=rep.range_residual_m,
        residual_azimuth_rad=rep.azimuth_residual_rad,
        obs_id=problem.obs_id.copy(),
        iterations=iters,
        converged=True,
        elapsed_s=1.25,
        uncertainty=None if mc_runs < 2 else Uncertainty(
            std=std, ci95_low=np.percentile(runs, 2.5, axis=0), ci95_high=np.percentile(runs, 97.5, axis=0),
            source="monte_carlo", poorly_constrained=poorly),
        monte_carlo=runs if mc_runs >= 2 else None,
        extras=extras,
    )


