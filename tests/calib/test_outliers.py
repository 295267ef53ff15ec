"""Outliers on simulated data (issue 9): wrong associations, multipath ghosts, a moved target.

The bound: under the default `energy` configuration every axis stays within
max(2 x its clean-data error, the clean fit's curvature 1-sigma) of the truth, the clean error
computed on the same seed here. The floor is needed because one clean draw can land arbitrarily
close to the truth (roll 0.011 deg against a 1-sigma of 0.029 deg on seed 0); twice a lucky draw
is no bound, while an error under one standard deviation is indistinguishable from noise.

Measured (paper preset, 275 observations; |error| roll pitch yaw deg, x y z cm; `energy` with
rejection at 6 robust std; the clean run itself rejects 4-5 of the simulator's clutter peaks):

    seed 0  clean   0.006 0.006 0.016  0.074 0.055 0.512   1-sigma 0.021 0.024 0.007 0.103 0.102 0.412
            assoc   0.004 0.014 0.021  0.004 0.019 0.494   (28 wrong, 31 rejected, all 28 among them)
            ghost   0.006 0.004 0.015  0.074 0.043 0.600   (28 ghosts, all rejected)
            moved   0.006 0.000 0.015  0.088 0.038 0.878   (15 observations of the moved target, all rejected)
    without rejection (Cauchy loss alone), seed 0: assoc z 0.796 cm (1.6x the rejected fit's).

Not met on seed 2 (not tested here, reported): with 10% wrong associations all 26 are rejected,
yet z is 3.6 cm off (clean 0.31 cm) because the clean problem without those 26 observations gives
the same 3.6 cm: they carried the main-lobe energy that pins z, and no rejection can put it back.
"""

from __future__ import annotations

import numpy as np
import pytest
from outlier_factory import ghosts, moved_target, wrong_associations

from radcal.calib import calibrate
from radcal.calib.outliers import reprojection_outliers
from radcal.config import CalibConfig
from radcal.evaluate import metrics
from radcal.sim import simulate_problem

SEED = 0


def _abs_errors(result, problem) -> np.ndarray:
    return np.abs(metrics.parameter_errors(result.T_radar_lidar, problem.T_radar_lidar_true).per_axis)


@pytest.fixture(scope="module")
def clean():
    problem = simulate_problem(None, "paper", SEED)
    result = calibrate(problem, CalibConfig())
    return problem, result


def _corrupt(kind: str, problem):
    rng = np.random.default_rng(SEED)
    if kind == "wrong_associations":
        return wrong_associations(problem, 0.1, rng)
    if kind == "ghosts":
        return ghosts(problem, 0.1, rng)
    return moved_target(problem, 0.5)


@pytest.fixture(scope="module")
def corrupted(clean):
    problem, _ = clean
    out = {}
    for kind in ("wrong_associations", "ghosts", "moved_target"):
        q, bad = _corrupt(kind, problem)
        out[kind] = (q, bad, calibrate(q, CalibConfig()))
    return out


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["wrong_associations", "ghosts", "moved_target"])
def test_every_axis_stays_within_twice_its_clean_error(clean, corrupted, kind):
    problem, clean_result = clean
    e_clean = _abs_errors(clean_result, problem)
    floor = np.asarray(clean_result.uncertainty.std)
    floor = floor * np.array([1, 1, 1, 100, 100, 100])  # metres -> cm, as parameter_errors
    q, bad, result = corrupted[kind]
    e = _abs_errors(result, q)
    bound = np.maximum(2.0 * e_clean, floor)
    assert np.all(e <= bound), f"{kind}: errors {e.round(3)} over the bound {bound.round(3)}"
    rejected = {r["obs_id"] for r in result.extras["rejected_observations"]}
    assert set(bad) <= rejected, f"{kind}: {sorted(set(bad) - rejected)} not rejected"
    assert len(rejected) <= len(bad) + 8  # a few clean heavy-tail observations at most
    assert any(w.startswith(f"energy: rejected {len(rejected)} outlier observations") for w in result.warnings)
    reasons = [r["reason"] for r in result.extras["rejected_observations"]]
    assert all("std: a wrong association, a ghost or a moved target?" in r for r in reasons)


@pytest.mark.slow
def test_without_rejection_wrong_associations_pull_z(clean, corrupted):
    """The rejection takes out the pull the robust loss leaves (seed 0: z 0.74 cm without it, 0.51
    cm with it since peaks are read on the scan grid (issue 17; 0.80 and 0.49 before); 1.39 cm
    before the learnt pattern could bend into sidelobes)."""
    problem, clean_result = clean
    q, _, _ = corrupted["wrong_associations"]
    cfg = CalibConfig()
    cfg = cfg.model_copy(update={"energy": cfg.energy.model_copy(update={"reject_outliers_std": 0.0})})
    result = calibrate(q, cfg)
    assert result.extras["rejected_observations"] == []
    with_rejection = corrupted["wrong_associations"][2]
    assert _abs_errors(result, q)[5] > 1.4 * _abs_errors(with_rejection, q)[5]


@pytest.mark.slow
def test_the_report_names_the_rejected_observations(clean, corrupted, tmp_path):
    from radcal.evaluate.report import build_report
    from radcal.evaluate.run_folder import load_run
    from radcal.io.problem import write_problem
    from radcal.io.result import write_result

    q, bad, result = corrupted["ghosts"]
    write_problem(q, tmp_path / "problem")
    write_result(result, tmp_path / "calibrate" / "energy", exports=False)
    report = build_report(load_run(tmp_path))
    rows = report.tables["rejected"]
    assert {r["obs_id"] for r in rows} == {r["obs_id"] for r in result.extras["rejected_observations"]}
    assert '<table id="rejected-table">' in report.html and "Rejected observations" in report.html
    section = report.html.split('<table id="rejected-table">', 1)[1].split("</table>", 1)[0]
    for obs_id in bad:
        assert f'<td data-value="{obs_id}">{obs_id}</td>' in section
    assert "a wrong association, a ghost or a moved target?" in section
    worst = report.tables["residuals"]
    assert all(r["rejected"] == (r["obs_id"] in {x["obs_id"] for x in rows}) for r in worst)
    assert any(r["rejected"] for r in worst)  # ghosts are metres off: they top the worst table


def _problem(K: int):
    from radcal.types import CalibrationProblem

    return CalibrationProblem(
        obs_id=np.arange(K) + 100, scene=("s",) * K, stop=np.arange(K), target=np.zeros(K, dtype=np.int64),
        T_lidar_target=np.tile(np.eye(4), (K, 1, 1)), radar_range_m=np.ones(K), radar_azimuth_rad=np.zeros(K),
        T_radar_lidar_initial=np.eye(4))


def test_reprojection_outliers_names_each_and_says_why():
    p = _problem(10)
    dr = np.zeros(10)
    daz = np.zeros(10)
    dr[3] = 0.5
    daz[7] = np.radians(2.0)
    rej = reprojection_outliers(p, dr, daz, 0.02, np.radians(0.1), 6.0, 0.3)
    assert rej.rows.tolist() == [3, 7] and rej.warning is None
    assert [o["obs_id"] for o in rej.observations] == [103, 107]
    assert rej.observations[0]["reason"] == ("range residual +50.0 cm (25 std) > 6 std: "
                                             "a wrong association, a ghost or a moved target?")
    assert rej.observations[1]["reason"].startswith("azimuth residual +2.00 deg (20 std) > 6 std")


def test_reprojection_outliers_rejects_none_when_too_many_are_off():
    p = _problem(10)
    dr = np.full(10, 0.5)
    rej = reprojection_outliers(p, dr, np.zeros(10), 0.02, np.radians(0.1), 6.0, 0.3)
    assert len(rej.rows) == 0 and rej.observations == []
    assert rej.warning == ("10 of 10 observations have a reprojection residual above 6 robust std: more than 30%, "
                           "so none was rejected; check the initial guess, the range resolution and the target associations")
    assert len(reprojection_outliers(p, dr, np.zeros(10), 0.02, 1e-3, 0.0, 0.3).rows) == 0  # 0: off
