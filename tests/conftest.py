"""Shared fixtures: the real recordings beside the project, and seeded randomness."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))  # tests/process_group.py, for tests in any folder
REPO_ROOT = Path(__file__).resolve().parents[1]
REALDATA = REPO_ROOT.parent / "shared" / "realdata"


def pytest_configure(config: pytest.Config) -> None:
    """One compute thread per test process, and for the CLI runs it starts.

    Why: `make test` runs one xdist worker per core, and torch's and BLAS's own thread pools on top
    of them oversubscribe the cores: tests/calib/test_uncertainty_coverage.py took 325 s with the
    default threads on a loaded 2-core machine and 59 s with one (session 27). Results do not
    depend on it beyond rounding; the docs' CLI runs were on one thread already.
    """
    import torch
    from threadpoolctl import threadpool_limits

    os.environ["OMP_NUM_THREADS"] = "1"  # inherited by the subprocesses (radcal CLI) the tests start
    torch.set_num_threads(1)
    threadpool_limits(limits=1)


@pytest.fixture
def realdata() -> Path:
    """The folder of real recordings (../shared/realdata); the test skips when it is absent."""
    if not REALDATA.is_dir():
        pytest.skip(f"real recordings not found at {REALDATA} (they live beside the project, not in it)")
    return REALDATA


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
