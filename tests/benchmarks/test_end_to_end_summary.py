"""bench_end_to_end's per-axis summary (issue 16's "within 1.5x of the direct problem per axis") on
hand-made errors with known RMSEs and ratios."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]


def _load():
    spec = importlib.util.spec_from_file_location("bench_end_to_end", ROOT / "benchmarks" / "bench_end_to_end.py")
    module = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    sys.modules["bench_end_to_end"] = module
    spec.loader.exec_module(module)
    return module


# Two seeds; columns roll, pitch, yaw (deg), x, y, z (m). Run roll [1, 7]: RMSE 5; direct [2, -2]: RMSE 2.
RUN = np.array([[1.0, 0.3, 0.0, 0.001, 0.0, -0.003], [7.0, -0.3, 0.0, 0.007, 0.0, -0.003]])
DIRECT = np.array([[2.0, 0.4, 0.1, 0.0028, 0.001, 0.004], [-2.0, 0.4, -0.1, 0.0004, -0.001, 0.004]])
STD = np.array([[1.0, 0.1, 0.1, 0.001, 0.001, 0.002], [7.0, 0.1, 0.1, 0.001, 0.001, 0.002]])


def test_axis_summary_rmse_ratio_and_units():
    s = _load().axis_summary(RUN, DIRECT, STD)
    assert list(s) == ["roll_deg", "pitch_deg", "yaw_deg", "x_mm", "y_mm", "z_mm"]
    assert s["roll_deg"]["run_rmse"] == pytest.approx(5.0, rel=1e-12)
    assert s["roll_deg"]["direct_rmse"] == pytest.approx(2.0, rel=1e-12)
    assert s["roll_deg"]["ratio"] == pytest.approx(2.5, rel=1e-12)
    assert s["roll_deg"]["run_median_abs"] == pytest.approx(4.0, rel=1e-12)
    assert s["roll_deg"]["run_mean"] == pytest.approx(4.0, rel=1e-12)
    assert s["roll_deg"]["direct_sigma_median"] == pytest.approx(4.0, rel=1e-12)  # median of 1 and 7
    assert s["roll_deg"]["run_over_direct_sigma"] == pytest.approx(1.25, rel=1e-12)
    assert s["pitch_deg"]["ratio"] == pytest.approx(0.75, rel=1e-12)
    assert s["pitch_deg"]["run_mean"] == pytest.approx(0.0, abs=1e-15)  # a sign flip: no bias, same RMSE
    assert s["yaw_deg"]["ratio"] == 0.0
    # x in mm: run [1, 7] -> 5 mm, direct [2.8, 0.4] -> sqrt((7.84 + 0.16) / 2) = 2 mm
    assert s["x_mm"]["run_rmse"] == pytest.approx(5.0, rel=1e-12)
    assert s["x_mm"]["direct_rmse"] == pytest.approx(2.0, rel=1e-12)
    assert s["x_mm"]["ratio"] == pytest.approx(2.5, rel=1e-12)
    assert s["z_mm"]["ratio"] == pytest.approx(0.75, rel=1e-12)
    assert s["z_mm"]["run_mean"] == pytest.approx(-3.0, rel=1e-12)
    assert s["z_mm"]["run_over_direct_sigma"] == pytest.approx(1.5, rel=1e-12)


def test_axis_summary_without_direct_error_or_sigma():
    s = _load().axis_summary(RUN, np.zeros_like(DIRECT))
    assert s["roll_deg"]["ratio"] is None  # no ratio to a zero error, rather than inf
    assert s["roll_deg"]["direct_sigma_median"] is None and s["roll_deg"]["run_over_direct_sigma"] is None


def _report(seed: int, run: np.ndarray | None, direct: np.ndarray, found: int) -> dict:
    def entry(e: np.ndarray, std: np.ndarray | None = None) -> dict:
        return {"signed_rpy_deg": e[:3].tolist(), "signed_xyz_m": e[3:].tolist(), "std": None if std is None else std.tolist()}

    report = {"seed": seed, "frontend": {"targets_found": found, "targets_expected": 15}, "direct_problem": entry(direct, STD[0])}
    if run is not None:
        report["calibration"] = entry(run)
    return report


def test_summarise_counts_targets_and_leaves_out_a_seed_without_calibration():
    m = _load()
    reports = [_report(0, RUN[0], DIRECT[0], 15), _report(1, None, DIRECT[0], 3), _report(2, RUN[1], DIRECT[1], 14)]
    s = m.summarise(reports)
    assert s["seeds"] == [0, 1, 2] and s["seeds_without_calibration"] == [1]
    assert (s["targets_found"], s["targets_expected"]) == (32, 45)
    assert s["axes"]["roll_deg"]["ratio"] == pytest.approx(2.5, rel=1e-12)  # seeds 0 and 2 only
    assert s["within_1_5x"] is False
    within = m.summarise([_report(0, DIRECT[0], DIRECT[0], 15), _report(1, DIRECT[1], DIRECT[1], 15)])
    assert within["within_1_5x"] is True  # ratio 1 on every axis
    assert "| roll_deg | 5 | 2 | **2.5** |" in m.table(s)


def test_target_checks_count_false_targets_over_all_seeds_take_the_worst_and_say_none_for_records_without_them():
    m = _load()
    reports = [_report(0, RUN[0], DIRECT[0], 15), _report(1, RUN[1], DIRECT[1], 14)]
    for r in reports:
        r["frontend"]["observations"], r["direct_problem"]["observations"] = 270, 268
    reports[0]["frontend"].update(false_targets=2, target_median_m=0.0011, target_worst_m=0.0042, target_worst_deg=0.31)
    reports[1]["frontend"].update(false_targets=1, target_median_m=0.0023, target_worst_m=0.0087, target_worst_deg=0.12)
    s = m.summarise(reports)
    assert (s["false_targets"], s["target_median_m_max"], s["target_worst_m"], s["target_worst_deg"]) == (3, 0.0023, 0.0087, 0.31)
    assert isinstance(s["false_targets"], int)
    assert "| 1 | 14 of 15 | 1 | 2.30 / 8.70 | - / 0.12 |" in m.seed_table(reports)  # no orientation median recorded
    del reports[1]["frontend"]["target_worst_m"]  # a record of an older run
    assert m.summarise(reports)["target_worst_m"] is None


def test_a_run_that_stopped_counts_its_targets_as_not_found_is_listed_and_leaves_the_other_seeds_figures():
    m = _load()
    reports = [_report(0, RUN[0], DIRECT[0], 15)]
    reports[0]["frontend"].update(observations=270, false_targets=0, target_median_m=0.0011, target_worst_m=0.0042,
                                  target_worst_deg=0.31)
    reports[0]["direct_problem"]["observations"] = 268
    reason = "no target found in any scene map (check targets.circumradius_m and the targets gates)"
    reports.append({"seed": 1, "stopped": {"stage": "targets", "reason": reason},
                    "frontend": {"targets_found": 0, "targets_expected": 15, "observations": 0}})
    s = m.summarise(reports)
    assert (s["targets_found"], s["targets_expected"], s["seeds_without_calibration"]) == (15, 30, [1])
    assert s["stopped"] == {"1": {"stage": "targets", "reason": reason}}
    assert (s["false_targets"], s["target_worst_m"]) == (0, 0.0042)
    assert f"| 1 | 0 of 15 | stopped at targets: {reason} |" in m.seed_table(reports)


def test_bench_frontend_reports_a_run_stopped_before_the_radar_with_no_target_found_and_its_reason(monkeypatch):
    from radcal.errors import PipelineError

    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    spec = importlib.util.spec_from_file_location("bench_frontend", ROOT / "benchmarks" / "bench_frontend.py")
    module = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    spec.loader.exec_module(module)
    error = PipelineError("no target found in any scene map (check targets.circumradius_m and the targets gates)", "/data/set")
    stopped = module._stopped_report(error, "targets", "paper", {"scene": {"targets": 4}})
    assert stopped == {"stopped": {"stage": "targets", "reason": error.reason},
                       "frontend": {"targets_found": 0, "targets_expected": 20, "observations": 0}}  # the paper preset: 5 scenes
    assert module._stopped_report(error, "radar", "paper", {})["frontend"]["targets_found"] is None
