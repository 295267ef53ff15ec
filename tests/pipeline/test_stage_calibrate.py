"""The pipeline's calibrate stage attaches the Monte Carlo only when the run's config names one
(the rule of `radcal calibrate`), so a run without the section writes what it always did."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "calib"))
from problem_factory import make_problem  # noqa: E402

from radcal.config import RunConfig, validate_config  # noqa: E402
from radcal.pipeline.stages import stage_calibrate  # noqa: E402

FAST = {"loss": "rep", "iterations": 40, "rep_warmup_iterations": 20}


def test_a_monte_carlo_section_gives_its_runs_and_the_jackknife():
    problem = make_problem(1, num_observations=60, with_samples=False)
    config = validate_config(RunConfig, {"calib": FAST, "monte_carlo": {"runs": 4}})
    result = stage_calibrate(problem, config)
    assert result.monte_carlo is not None and result.monte_carlo.shape == (4, 6)
    assert result.uncertainty.source == "jackknife"  # the verdict's; the Monte Carlo is the robustness figure
    assert set(result.extras["uncertainties"]) == {"curvature", "jackknife", "monte_carlo"}


def test_without_the_section_the_stage_calibrates_as_before():
    problem = make_problem(1, num_observations=60, with_samples=False)
    config = validate_config(RunConfig, {"calib": FAST})
    assert config.monte_carlo.runs > 0  # RunConfig's default alone runs none
    result = stage_calibrate(problem, config)
    assert result.monte_carlo is None
    assert result.uncertainty.source == "curvature"
    assert set(result.extras["uncertainties"]) == {"curvature"}


def test_the_calibrate_hash_follows_a_named_monte_carlo_section_and_only_then():
    from radcal.pipeline.table import config_hash

    plain = validate_config(RunConfig, {"calib": FAST})
    mc4 = validate_config(RunConfig, {"calib": FAST, "monte_carlo": {"runs": 4}})
    mc8 = validate_config(RunConfig, {"calib": FAST, "monte_carlo": {"runs": 8}})
    assert config_hash(mc4, "calibrate") != config_hash(mc8, "calibrate")  # a cached result of 4 runs is stale for 8
    assert config_hash(mc4, "calibrate") != config_hash(plain, "calibrate")
    assert config_hash(mc4, "evaluate") != config_hash(mc8, "evaluate")
    assert config_hash(mc4, "radar") == config_hash(mc8, "radar")  # upstream stages do not depend on it
