"""Fixtures of the evaluation tests: a small problem with known truth and four fabricated results."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from run_factory import OFFSETS, fabricate_result, make_problem  # noqa: E402

from radcal.types import CalibrationProblem, CalibrationResult  # noqa: E402


@pytest.fixture(scope="session")
def small_problem() -> CalibrationProblem:
    return make_problem(seed=3, num_observations=36)


@pytest.fixture(scope="session")
def small_results(small_problem) -> dict[str, CalibrationResult]:
    return {name: fabricate_result(small_problem, name, seed=i) for i, name in enumerate(OFFSETS)}
