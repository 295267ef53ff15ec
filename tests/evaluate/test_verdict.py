"""The verdict speaks from the jackknife (measured against the truth), not from the 50 % Monte
Carlo (the robustness figure), and a "good" is a 95 % interval within the stated limit (issue 18)."""

from __future__ import annotations

import dataclasses

import numpy as np

from radcal.evaluate import report as rp
from radcal.evaluate.report import ReportInput, parameter_level, verdict, verdict_uncertainty
from radcal.types import Uncertainty


def _unc(std: list[float], source: str, z: float = 2.36) -> Uncertainty:
    s = np.array(std, float)
    return Uncertainty(std=s, ci95_low=-z * s, ci95_high=z * s, source=source)


def test_levels_come_from_the_95_percent_half_width():
    assert parameter_level(5, 0.019, False) == "good"  # z within +-2 cm
    assert parameter_level(5, 0.021, False) == "fair"
    assert parameter_level(5, 0.061, False) == "poor"
    assert parameter_level(0, 0.2, False) == "good" and parameter_level(0, 0.21, False) == "fair"
    assert parameter_level(0, 0.01, True) == "poor"  # flagged by the fit: poor whatever its width
    assert parameter_level(0, float("nan"), False) == "poor"
    assert rp.stated_limit(5) == 0.02 and rp.stated_limit(1) == 0.2


def test_the_jackknife_wins_over_a_wide_monte_carlo(small_problem, small_results):
    # issue 18's demo: the 50 % Monte Carlo says z 3 cm (energy fell back on some halves) while the
    # full fit's jackknife says 0.4 cm: the verdict must speak from the jackknife
    res = small_results["rep"]
    mc = _unc([0.3, 0.3, 0.01, 0.002, 0.002, 0.0304], "monte_carlo", z=1.96)
    jk = _unc([0.02, 0.02, 0.01, 0.002, 0.002, 0.004], "jackknife")
    res = dataclasses.replace(res, uncertainty=mc, extras={**res.extras, "uncertainties": {"jackknife": jk,
                                                                                          "monte_carlo": mc}})
    assert verdict_uncertainty(res) is jk
    v = verdict(ReportInput(results={"rep": res}, problem=small_problem), "rep")
    assert v["source"] == "jackknife" and v["levels"]["z"] == "good"
    assert "jackknife" in " ".join(v["lines"]) and "±0.94 cm" in " ".join(v["lines"])


def test_a_monte_carlo_alone_is_used_and_named_as_the_robustness_figure(small_problem, small_results):
    res = small_results["rep"]  # fabricated with Monte Carlo runs only
    v = verdict(ReportInput(results={"rep": res}, problem=small_problem), "rep")
    assert v["source"] == "monte_carlo"
    assert "robustness figure" in " ".join(v["lines"])
