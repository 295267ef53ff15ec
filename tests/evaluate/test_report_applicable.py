"""A figure whose data does not apply to the run says so instead of drawing something misleading
(issue 19): the learnt elevation pattern of an `energy` fit that fell back to reprojection, and
results drawn against a problem they were not computed on."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from radcal.errors import PipelineError
from radcal.evaluate.report import ReportInput, build_report
from radcal.evaluate.run_folder import load_run
from radcal.io.problem import write_problem
from radcal.io.result import write_result

FALLBACK = "energy fell back to reprojection (the problem has no radar samples (samples.csv)); no elevation pattern was learnt"


@pytest.fixture(scope="module")
def fallen_back():
    """A real energy result that fell back: the problem has no samples.csv."""
    from run_factory import make_problem

    from radcal.calib import calibrate
    from radcal.config import CalibConfig

    problem = make_problem(seed=3, num_observations=24, with_samples=False)
    result = calibrate(problem, CalibConfig(loss="energy"))
    assert result.extras["energy"]["used_energy"] is False
    return problem, result


def test_a_fallen_back_energy_fit_draws_no_elevation_pattern_and_says_why(fallen_back):
    problem, result = fallen_back
    report = build_report(ReportInput(results={"energy": result}, problem=problem))
    assert report.tables["figures"]["elevation-pattern"] == FALLBACK
    assert f'<p class="muted" id="why-elevation-pattern">Not drawn: {FALLBACK}.</p>' in report.html.replace("&#x27;", "'")


def test_a_pattern_the_fallback_carries_is_still_not_drawn(fallen_back, small_results):
    """The guard's fallback keeps the rejected beam parameters: a pattern in extras must not be drawn."""
    problem, result = fallen_back
    pattern = {"elevation_deg": np.linspace(-5, 5, 21).tolist(), "gain_db": (-np.linspace(-5, 5, 21) ** 2).tolist()}
    carrying = replace(result, extras={**result.extras, "elevation_pattern": pattern})
    drawn = replace(carrying, extras={**carrying.extras, "energy": {**carrying.extras["energy"], "used_energy": True}})
    shown = build_report(ReportInput(results={"energy": drawn}, problem=problem))
    refused = build_report(ReportInput(results={"energy": carrying}, problem=problem))
    assert shown.tables["figures"]["elevation-pattern"] == "drawn"
    assert refused.tables["figures"]["elevation-pattern"] == FALLBACK
    assert shown.figures["elevation-pattern"] != refused.figures["elevation-pattern"]


def test_results_are_not_drawn_against_a_problem_they_were_not_computed_on(small_results, tmp_path):
    from run_factory import make_problem

    other = make_problem(seed=9, num_observations=10)
    other = replace(other, obs_id=other.obs_id + 1000)
    write_problem(other, tmp_path / "other")
    write_result(small_results["rep"], tmp_path / "cal", exports=False)
    with pytest.raises(PipelineError, match="--problem: rep was computed on other observations"):
        load_run(tmp_path / "cal", problem_dir=tmp_path / "other")
    (tmp_path / "cal" / "p").mkdir()
    write_problem(other, tmp_path / "cal" / "p", force=True)  # found by name under the run: dropped with a note
    inp = load_run(tmp_path / "cal")
    assert inp.problem is None and any("not used: rep was computed on other observations" in n for n in inp.notes)
