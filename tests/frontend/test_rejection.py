from __future__ import annotations

import pytest

from radcal.frontend.rejection import MORE_REJECTED_NOTE, GateFailure, Stage, likeliest_rejections


def _line(where: str, why: GateFailure) -> str:
    return f"scene_00: candidate at ({where}) not fitted: {why.message}"


# The dev `trihedral` case (BENCHMARKS.md, session 30): clutter with many points refused by the RMSE
# gate, a sparse target that fits the plates refused by its apex error alone, and small fry.
CLUTTER = GateFailure("max_fit_rmse_m", 0.041, 0.027, Stage.RESIDUAL, "plate RMSE 0.041 m over max_fit_rmse_m 0.025 (0.027 m for 180 points)")
TARGET = GateFailure("max_apex_sigma_m", 0.0053, 0.005, Stage.APEX,
                     "declared model's apex standard error 5.3 mm over max_apex_sigma_m 0.005 (100 rays on the model, range noise 14 mm)")
SPARSE = GateFailure("min_points", 12, 30, Stage.POINTS, "12 points, under min_points 30")


def test_a_candidate_refused_at_a_later_gate_is_named_before_one_with_more_points():
    rejected = [(420, CLUTTER, _line("0.10, 4.00, 2.85", CLUTTER)), (12, SPARSE, _line("9.00, 1.00, 0.50", SPARSE)),
                (63, TARGET, _line("2.48, -3.10, 0.19", TARGET))]  # fmt: skip
    assert likeliest_rejections(rejected, 1) == [_line("2.48, -3.10, 0.19", TARGET), f"2{MORE_REJECTED_NOTE}"]
    assert likeliest_rejections(rejected, 2) == [_line("2.48, -3.10, 0.19", TARGET), _line("0.10, 4.00, 2.85", CLUTTER),
                                                 f"1{MORE_REJECTED_NOTE}"]  # fmt: skip
    everyone = (("2.48, -3.10, 0.19", TARGET), ("0.10, 4.00, 2.85", CLUTTER), ("9.00, 1.00, 0.50", SPARSE))
    assert likeliest_rejections(rejected, 3) == [_line(w, g) for w, g in everyone]
    assert likeliest_rejections([], 2) == []


def test_at_one_gate_the_nearest_to_passing_is_named_first_then_the_one_with_more_points():
    far = GateFailure("max_apex_sigma_m", 0.012, 0.005, Stage.APEX, "far")
    near = GateFailure("max_apex_sigma_m", 0.0056, 0.005, Stage.APEX, "near")
    assert likeliest_rejections([(300, far, "far"), (40, near, "near")], 1) == ["near", f"1{MORE_REJECTED_NOTE}"]
    assert likeliest_rejections([(40, near, "a"), (41, near, "b")], 1)[0] == "b"
    # a `min_` gate's shortfall is the limit over the figure: 25 % of the points on the plates is nearer than 10 %
    quarter = GateFailure("min_plate_inlier_fraction", 0.25, 0.3, Stage.ON_PLATES, "quarter")
    tenth = GateFailure("min_plate_inlier_fraction", 0.1, 0.3, Stage.ON_PLATES, "tenth")
    assert (quarter.shortfall, tenth.shortfall) == (pytest.approx(1.2), pytest.approx(3.0))
    assert likeliest_rejections([(500, tenth, "tenth"), (50, quarter, "quarter")], 1)[0] == "quarter"
    assert GateFailure("min_plate_points", 0, 4, Stage.PLATES_SEEN, "bare").shortfall == float("inf")


def test_the_stages_run_in_the_gates_order():
    assert Stage.POINTS < Stage.RESIDUAL < Stage.ON_PLATES < Stage.PLATES_SEEN < Stage.APEX

