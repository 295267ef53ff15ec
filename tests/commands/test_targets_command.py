"""`radcal check-targets RUN` on a quick-preset run folder (stops, map and targets stages)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from radcal.cli import main
from radcal.frontend.target_check import GATES, check_target, parse_rejected
from radcal.geometry import transform_points
from radcal.io.run_artefacts import load_targets
from radcal.reflector import plate_mesh, sample_mesh_surface, target_transform


@pytest.fixture(scope="module")
def targets_run(tmp_path_factory):
    from radcal.sim import simulate_dataset

    dataset = simulate_dataset(tmp_path_factory.mktemp("sim") / "quick", preset="quick", seed=0)
    run = tmp_path_factory.mktemp("run") / "run"
    assert main(["run", str(dataset), "--out", str(run), "--to", "targets"]) == 0
    return run


@pytest.mark.slow
def test_targets_json_lists_every_fitted_target_with_finite_figures(targets_run, capsys):
    capsys.readouterr()
    assert main(["check-targets", str(targets_run), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    known = {(scene, t.target_id): t for scene, st in load_targets(targets_run / "targets").items() for t in st.targets}
    assert len(known) >= 4  # the quick preset's run finds most of its 6 targets
    assert {(t["scene"], t["target_id"]) for t in doc["targets"]} == set(known)
    for t in doc["targets"]:
        np.testing.assert_allclose(t["centre_m"], known[(t["scene"], t["target_id"])].T_scene_target[:3, 3], atol=1e-4)
        assert np.isfinite(t["plate_rmse_m"]) and 0 < t["plate_rmse_m"] < 0.05
        assert 0 < t["inlier_fraction"] <= 1 and t["num_points"] > 0
        if t["stops_seen"] >= 2:
            assert t["centre_spread_mm"] is not None and 0 <= t["centre_spread_mm"] < 100
        pose = known[(t["scene"], t["target_id"])]
        assert t["fit"] == pose.fit in ("ray", "mesh", "plates", "template")
        assert t["apex_sigma_m"] == (pose.apex_sigma_m if np.isfinite(pose.apex_sigma_m) else None)
    stated = [t["apex_sigma_m"] for t in doc["targets"] if t["fit"] != "mesh"]  # the quick preset's rays are known: every fit states one
    assert stated and all(s is not None and 0 < s <= 0.005 for s in stated)  # within max_apex_sigma_m, the gate they passed
    assert doc["rejected"] and all(r["gate"] in GATES for r in doc["rejected"])


@pytest.mark.slow
def test_targets_table_names_each_target_and_rejected_gate(targets_run, capsys):
    capsys.readouterr()
    assert main(["check-targets", str(targets_run)]) == 0
    out = capsys.readouterr().out
    assert "scene_00" in out and "spread" in out and "rejected scene_" in out and "gate min_points" in out
    rows = [line for line in out.splitlines() if line.startswith("  scene_")]
    poses = [t for st in load_targets(targets_run / "targets").values() for t in st.targets]
    assert len(rows) == len(poses) and out.splitlines()[1].endswith("   spread     sigma  fit")
    for row, t in zip(rows, poses):  # each target's stated centre error and its fit close its row
        sigma = "-" if np.isnan(t.apex_sigma_m) else f"{1000 * t.apex_sigma_m:.1f} mm"
        assert row.endswith(f" {sigma:>9}  {t.fit}"), row
    assert "more candidates not fitted" not in out  # every rejected candidate is listed, so no count beside them
    listed = sum(len(st.rejected) for st in load_targets(targets_run / "targets").values())
    assert out.count("\n  rejected ") == listed


def test_a_folder_without_a_targets_stage_is_one_line_and_exit_2(tmp_path, capsys):
    assert main(["check-targets", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "no targets/targets.json" in err and "Traceback" not in err


def test_rejected_candidates_are_read_back_with_their_gate():
    rejected, other = parse_rejected([
        "scene_00: candidate at (6.12, -3.76, 1.15) not fitted: plate RMSE 0.027 m over max_fit_rmse_m 0.025",
        "scene_00: candidate at (-10.14, 27.54, 1.04) not fitted: 15 points, under min_points 30",
        "scene_00: found 1 of 3 targets (5 candidates passed the shape gates)",
    ])
    assert [r.gate for r in rejected] == ["max_fit_rmse_m", "min_points"]
    np.testing.assert_allclose(rejected[0].centre_scene, [6.12, -3.76, 1.15])
    assert rejected[1].reason == "15 points, under min_points 30"
    assert other == ["scene_00: found 1 of 3 targets (5 candidates passed the shape gates)"]


def test_the_more_candidates_note_is_dropped_beside_the_full_list_only():
    from radcal.frontend.rejection import MORE_REJECTED_NOTE
    from radcal.frontend.target_check import scene_rejections
    from radcal.types import SceneTargets

    named = "scene_00: candidate at (6.12, -3.76, 1.15) not fitted: plate RMSE 0.027 m over max_fit_rmse_m 0.025"
    other = "scene_00: candidate at (1.00, 2.00, 0.50) not fitted: 15 points, under min_points 30"
    more = "1 more candidates not fitted (fewer points: clutter, or a target seen too sparsely)"  # the wording before session 31
    found = "scene_00: found 2 of 3 targets (4 candidates passed the shape gates)"
    for note in (more, f"1{MORE_REJECTED_NOTE}"):
        full = SceneTargets("scene_00", (), 3, 4, (named, note, found), (named, other))
        rejected, notes = scene_rejections(full)
        assert [r.reason for r in rejected] == ["plate RMSE 0.027 m over max_fit_rmse_m 0.025", "15 points, under min_points 30"]
        assert notes == [found]
    old = SceneTargets("scene_00", (), 3, 4, (named, more, found), ())  # a run from before the full list was kept
    rejected, notes = scene_rejections(old)
    assert len(rejected) == 1 and notes == [more, found]


def test_per_stop_apex_of_a_clean_target_scatters_by_the_noise_only(rng):
    from radcal.config import TargetDetectConfig

    v, t = plate_mesh(0.2)
    p, _, _ = sample_mesh_surface(v, t, 0.01, seed=0)
    T = target_transform(np.array([4.0, 1.0, 1.0]), 0.4)
    # origins unknown (NaN): the samples cover every side of the plates, which no one sensor sees
    stops = [(i, transform_points(T, p[rng.choice(len(p), 300)]) + rng.normal(0, 0.005, (300, 3)), np.full(3, np.nan))
             for i in range(4)]  # fmt: skip
    T_off = T.copy()
    T_off[:3, 3] += [0.004, -0.003, 0.002]  # the joint fit a few mm off: each stop's own apex comes back to the truth
    check = check_target("yard", 0, T_off, 0.01, stops, 0.2, TargetDetectConfig())
    assert len(check.stops) == 4 and check.centre_spread_mm < 2.0
    mean_apex = T_off[:3, 3] + np.mean([s.offset_m for s in check.stops], axis=0)
    assert np.linalg.norm(mean_apex - T[:3, 3]) < 0.002
    assert check.plate_rmse_m < 0.01 and check.inlier_fraction > 0.9


@pytest.mark.slow
def test_the_report_section_draws_the_run_targets(targets_run):
    from radcal.evaluate.plots_targets import targets_section_html

    body = targets_section_html(targets_run)
    assert 'id="img-target-fits"' in body and "data:image/png;base64," in body and len(body) > 10000
