"""`radcal run` on the simulator's quick preset, against its ground truth (issue 5's checks)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from radcal.cli import main
from radcal.frontend.check import check_run
from radcal.io.dataset import open_dataset


@pytest.fixture(scope="module")
def quick_dataset(tmp_path_factory):
    from radcal.sim import simulate_dataset

    return simulate_dataset(tmp_path_factory.mktemp("sim") / "quick", preset="quick", seed=0)


@pytest.fixture(scope="module")
def frontend_run(quick_dataset, tmp_path_factory):
    run = tmp_path_factory.mktemp("run") / "run"
    assert main(["run", str(quick_dataset), "--out", str(run), "--to", "radar"]) == 0
    return run


@pytest.mark.slow
def test_frontend_meets_the_issue_checks_on_quick(quick_dataset, frontend_run):
    e = check_run(frontend_run, open_dataset(quick_dataset)).summary()
    assert e["stops_found_fraction"] >= 0.95 and e["moving_frames_used"] == 0
    assert e["pose_median_m"] < 0.02 and e["pose_median_deg"] < 0.1
    assert e["targets_found"] >= 0.8 * e["targets_expected"]
    assert e["target_median_m"] < 0.015
    assert e["radar_median_range_m"] < 0.02 and e["radar_median_azimuth_deg"] < 0.15
    assert e["false_association_fraction"] < 0.02


@pytest.mark.slow
def test_resume_uses_the_cache_and_a_config_change_reruns_from_its_stage(quick_dataset, frontend_run, tmp_path, capsys):
    assert main(["run", str(quick_dataset), "--out", str(frontend_run), "--to", "radar"]) == 0
    assert "ran nothing" in capsys.readouterr().out
    cfg = tmp_path / "run.yaml"
    cfg.write_text("radar:\n  sample_radius_m: 0.4\n")
    assert main(["run", str(quick_dataset), "--out", str(frontend_run), "--to", "radar", "--config", str(cfg)]) == 0
    assert "ran radar in" in capsys.readouterr().out
    assert main(["radar", str(quick_dataset), "--out", str(frontend_run), "--rerun"]) == 0  # back to the default config
    assert "ran radar in" in capsys.readouterr().out
    stage = json.loads((frontend_run / "stops" / "stage.json").read_text())
    assert stage["stage"] == "stops" and "config_hash" in stage


def test_bad_stage_and_foreign_folder_are_one_line_errors(quick_dataset, tmp_path, capsys):
    assert main(["run", str(quick_dataset), "--out", str(tmp_path / "r"), "--from", "mapp"]) == 2
    err = capsys.readouterr().err
    assert err.splitlines() == ["Error: Invalid value for '--from': 'mapp' is not one of 'stops', 'map', 'targets', 'radar', "
                                "'calibrate', 'evaluate'. (see 'radcal run --help')"]
    other = tmp_path / "other"
    other.mkdir()
    (other / "x.txt").write_text("mine")
    assert main(["run", str(quick_dataset), "--out", str(other)]) == 2
    assert "no run.yaml: not a radcal run; pass --force" in capsys.readouterr().err


def _error(T, T_true) -> tuple[float, float]:
    from radcal.geometry import rotation_angle_deg

    return rotation_angle_deg(T[:3, :3], T_true[:3, :3]), float(np.linalg.norm(T[:3, 3] - T_true[:3, 3]))


@pytest.mark.slow
def test_end_to_end_accuracy_within_1p5x_of_the_direct_problem(quick_dataset, frontend_run):
    """The whole chain against the calibration core on the simulator's own problem (same seed).

    With 15-18 observations the reprojection-only fit leaves roll, pitch and z loose (curvature std
    0.6-0.9 deg and 7 cm), so single errors swing with the noise; the comparison is on one scalar,
    rotation error in degrees plus translation error in units of 5 cm (a degree of rotation moves
    a target at 3 m by about 5 cm).
    """
    from radcal.calib.optimize import calibrate
    from radcal.config import CalibConfig, RunConfig
    from radcal.io.problem import read_problem
    from radcal.pipeline import stage_calibrate
    from radcal.sim import simulate_problem

    config = RunConfig()
    run_problem = read_problem(frontend_run / "problem")
    ours = stage_calibrate(run_problem, config)
    direct_problem = simulate_problem(None, "quick", 0)
    direct = calibrate(direct_problem, CalibConfig())
    rot_ours, t_ours = _error(ours.T_radar_lidar, direct_problem.T_radar_lidar_true)
    rot_direct, t_direct = _error(direct.T_radar_lidar, direct_problem.T_radar_lidar_true)
    print(f"run: {rot_ours:.3f} deg {t_ours:.4f} m; direct: {rot_direct:.3f} deg {t_direct:.4f} m")
    assert rot_ours + t_ours / 0.05 <= 1.5 * (rot_direct + t_direct / 0.05)


@pytest.mark.slow
def test_two_runs_give_the_same_bytes_and_a_resumed_calibration_the_same_extrinsic(quick_dataset, frontend_run, tmp_path):
    """`radcal run` is bit-reproducible (MapConfig.num_threads = 1, radcal.frontend.registration):
    a second run of the same dataset writes the same artefacts, and its calibration is the same
    whether computed in the run or resumed from the problem files (`--from calibrate`).

    A short `rep` calibration stands in for the default `energy` one (45 s under load): what is
    checked is that both start from the same bits, which does not depend on the loss.
    """
    from radcal.config import CalibConfig, RunConfig
    from radcal.pipeline import run_pipeline

    config = RunConfig(calib=CalibConfig(loss="rep", iterations=30, rep_warmup_iterations=0))
    second = tmp_path / "second"
    full = run_pipeline(quick_dataset, second, config, to_stage="calibrate").result
    for rel in ("stops/stops.json", "map/maps.json", "map/scene_00.npy", "map/scene_01.npy", "targets/targets.json",
                "radar/detections.json", "problem/observations.csv", "problem/samples.csv", "problem/problem.yaml"):
        assert (second / rel).read_bytes() == (frontend_run / rel).read_bytes(), rel
    resumed = run_pipeline(quick_dataset, second, config, from_stage="calibrate", to_stage="calibrate").result
    np.testing.assert_array_equal(resumed.T_radar_lidar, full.T_radar_lidar)
