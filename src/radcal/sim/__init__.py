"""The simulator: corner-reflector yards seen by a Navtech radar, an Ouster lidar and an IMU, with ground truth.

`simulate_dataset(out, preset, seed)` writes dataset format v1 plus ground_truth.yaml;
`simulate_problem(out_or_None, preset, seed)` gives a calibration problem straight from the
geometry. Presets: `paper` (the paper's experiment) and `quick` (seconds, for tests).
"""

from __future__ import annotations

from radcal.sim.generate import simulate_dataset, simulate_problem
from radcal.sim.presets import PRESETS, SimConfig, make_config

__all__ = ["PRESETS", "SimConfig", "make_config", "simulate_dataset", "simulate_problem"]
