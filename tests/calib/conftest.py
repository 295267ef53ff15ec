"""Make tests/calib/problem_factory.py importable as `problem_factory` (tests are not a package)."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
