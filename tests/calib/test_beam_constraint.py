"""The declared elevation beam as a constraint of the default configuration (issue 17).

Real board data (TU Delft's, 29 detections, no samples, an 18 deg beam) had the default and `rep`
put every target 10-19 deg off the radar plane. Here a simulated board problem of that kind
(board_factory): the default keeps every target within the half-beam plus its angular radius,
at a reprojection cost within 1.1x of the best that respects the bound, found by an independent
constrained solve (scipy's SLSQP, from several starts)."""

from __future__ import annotations

import numpy as np
import pytest
from board_factory import AZIMUTH_NOISE_DEG, RANGE_NOISE_M, make_board_problem
from scipy.optimize import minimize

from radcal.calib import calibrate
from radcal.config import CalibConfig
from radcal.geometry import transform_from_xyz_rpy, transform_to_xyz_rpy, wrap_angle

GUESS = {"guess_rpy_deg": (-8.0, 20.0, 2.0), "guess_xyz_m": (0.0, 0.0, 0.5)}
SEED = 2  # one where the default without the constraint leaves a target 1.3 deg outside the beam


def _elevation_and_bound(problem, T):
    c = problem.T_lidar_target[:, :3, 3] @ T[:3, :3].T + T[:3, 3]
    el = np.degrees(np.arcsin(c[:, 2] / np.linalg.norm(c, axis=1)))
    bound = problem.elevation_beamwidth_deg / 2 + np.degrees(np.arcsin(problem.circumradius_m / problem.radar_range_m))
    return el, bound


def _cost(problem, T):
    c = problem.T_lidar_target[:, :3, 3] @ T[:3, :3].T + T[:3, 3]
    dr = problem.radar_range_m - np.linalg.norm(c, axis=1)
    daz = wrap_angle(problem.radar_azimuth_rad - np.arctan2(c[:, 1], c[:, 0]))
    return float(np.sum((dr / RANGE_NOISE_M) ** 2 + (daz / np.radians(AZIMUTH_NOISE_DEG)) ** 2))


def _best_within_beam(problem, starts):
    def T_of(x):
        return transform_from_xyz_rpy(x[3:], x[:3])

    def margin(x):
        el, bound = _elevation_and_bound(problem, T_of(x))
        return bound - np.abs(el)

    best = np.inf
    for T0 in starts:
        xyz, rpy = transform_to_xyz_rpy(T0)
        sol = minimize(lambda x: _cost(problem, T_of(x)), np.concatenate([rpy, xyz]), method="SLSQP",
                       constraints=[{"type": "ineq", "fun": margin}], options={"maxiter": 500, "ftol": 1e-12})
        if np.all(margin(sol.x) >= -1e-6):
            best = min(best, float(sol.fun))
    return best


@pytest.fixture(scope="module")
def board():
    return make_board_problem(SEED, **GUESS)


def test_without_the_constraint_the_default_leaves_the_beam(board):
    r = calibrate(board, CalibConfig(beam_constraint=False))
    el, bound = _elevation_and_bound(board, r.T_radar_lidar)
    assert np.max(np.abs(el) - bound) > 0.5  # the case the constraint is for
    assert r.extras["beam_constraint"]["enabled"] is False


def test_the_default_keeps_every_board_within_the_beam_at_the_best_cost(board):
    r = calibrate(board, CalibConfig())
    el, bound = _elevation_and_bound(board, r.T_radar_lidar)
    assert np.all(np.abs(el) <= bound)
    best = _best_within_beam(board, [r.T_radar_lidar, board.T_radar_lidar_true, board.T_radar_lidar_initial])
    assert _cost(board, r.T_radar_lidar) <= 1.1 * best
    info = r.extras["beam_constraint"]
    assert info["enabled"] is True and info["bound_observations"] == board.num_observations
    assert info["at_bound_observations"] >= 1


@pytest.mark.parametrize("seed", [0, 1, 3])
def test_other_board_problems_stay_within_the_beam(seed):
    problem = make_board_problem(seed, **GUESS)
    el, bound = _elevation_and_bound(problem, calibrate(problem, CalibConfig()).T_radar_lidar)
    assert np.all(np.abs(el) <= bound)


def test_calibrate_says_the_constraint_was_active_and_result_json_holds_it(board, tmp_path, capsys):
    import json

    from radcal.cli import main
    from radcal.io.problem import write_problem

    write_problem(board, tmp_path / "p")
    assert main(["calibrate", str(tmp_path / "p"), "--out", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    assert ("energy: beam constraint: active on 29 observations (every observation), kept within the declared "
            "18 deg elevation beam plus their angular radius; 1 at the bound") in " ".join(out.split())
    doc = json.loads((tmp_path / "out" / "result.json").read_text())
    assert doc["extras"]["beam_constraint"]["active"] is True


def test_the_constraint_is_dropped_with_a_warning_when_the_detections_contradict_the_beam():
    """A beam declared far too narrow (0.5 deg for boards seen up to a few degrees off the plane)."""
    problem = make_board_problem(SEED, beamwidth_deg=0.5, guess_rpy_deg=(0.0, 0.0, 0.0), guess_xyz_m=(0.0, 0.0, 0.0))
    problem = type(problem)(**{**problem.__dict__, "circumradius_m": 0.01})
    r = calibrate(problem, CalibConfig())
    info = r.extras["beam_constraint"]
    assert info["enabled"] and not info["active"]
    assert any(w.startswith("energy: beam constraint not applied: keeping every target within the declared 0.5 deg "
                            "beam costs") for w in r.warnings), r.warnings
