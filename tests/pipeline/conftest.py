"""Make tests/pipeline/exact.py importable as `exact` (tests are not a package)."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
