"""radcal: radar-lidar extrinsic calibration from corner reflectors, learning from raw radar energy."""

from __future__ import annotations

import logging

from radcal.errors import RadcalError
from radcal.types import CalibrationProblem, CalibrationResult, LidarFrame, RadarScan

__version__ = "0.1.0"

logging.getLogger("radcal").addHandler(logging.NullHandler())

__all__ = [
    "CalibrationProblem",
    "CalibrationResult",
    "LidarFrame",
    "RadarScan",
    "RadcalError",
    "__version__",
]
