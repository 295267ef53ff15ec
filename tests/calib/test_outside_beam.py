"""Stands seen through a narrow beam (issue 17): observations whose peak is the reflector's stand.

tests/calib/problem_factory.py with stand_fraction 0.3: targets 2.5-5 half-beams above a 1.8 deg
beam ahead of the radar (as a tilted radar sees targets at one height) whose peak is the mast's,
at its horizontal distance less the mast's radius (1-5 cm short of the slant range) and at the
mast's power (30 dB under a reflector's, over a -45 dB sidelobe floor). Measured x error, cm, seeds
0-3 (range noise 0.5 cm): the default (off, as the old code) -0.23, -1.07, -0.77, -0.47;
calib.energy.rep_outside_beam_db 20: +0.05, -0.18, +0.08, -0.06 (17-30 observations left out of the range/azimuth terms; the stands whose range is
more than about 4 cm short are rejected as outliers before, old code and new).
"""

from __future__ import annotations

import numpy as np
from problem_factory import make_problem

from radcal.calib.energy.result import calibrate_energy
from radcal.config import CalibConfig
from radcal.geometry import transform_to_xyz_rpy


def _stand_problem():
    return make_problem(2, 105, stand_fraction=0.3, stand_db=-30.0, range_noise_m=0.005, sidelobe_floor_db=-45.0)


def _true_elevation_deg(problem) -> np.ndarray:
    p = problem.T_lidar_target[:, :3, 3] @ problem.T_radar_lidar_true[:3, :3].T + problem.T_radar_lidar_true[:3, 3]
    return np.degrees(np.arcsin(p[:, 2] / np.linalg.norm(p, axis=1)))


def test_outside_beam_leaves_stand_peaks_out_of_the_range_terms_and_recovers_x():
    problem = _stand_problem()
    result = calibrate_energy(problem, CalibConfig(energy={"rep_outside_beam_db": 20.0}))
    xyz, _ = transform_to_xyz_rpy(result.T_radar_lidar)
    xyz_true, _ = transform_to_xyz_rpy(problem.T_radar_lidar_true)
    assert result.extras["energy"]["used_energy"]
    assert abs(xyz[0] - xyz_true[0]) < 0.0025  # the old code: 0.77 cm short
    out = result.extras["outside_beam"]
    assert out["applied"] and out["threshold_db"] == 20.0
    left_out = {o["obs_id"] for o in out["observations"]}
    stands = set(problem.metadata["stand_obs_id"])
    in_beam = set(problem.obs_id[np.abs(_true_elevation_deg(problem)) < problem.elevation_beamwidth_deg / 2].tolist())
    rejected = {o["obs_id"] for o in result.extras["rejected_observations"]}  # the stands 4-8 cm short
    assert len(left_out & stands) >= 15
    assert len((left_out | rejected) & stands) >= 0.9 * len(stands)
    assert not left_out & in_beam
    assert all("stand" in o["reason"] and o["gain_db"] < -20.0 for o in out["observations"])


def test_off_by_default_keeps_every_observation_and_says_so():
    problem = _stand_problem()
    result = calibrate_energy(problem, CalibConfig())
    xyz, _ = transform_to_xyz_rpy(result.T_radar_lidar)
    out = result.extras["outside_beam"]
    assert not out["applied"] and out["observations"] == []
    assert out["note"] == "off (calib.energy.rep_outside_beam_db is 0)"
    assert abs(xyz[0] - problem.T_radar_lidar_true[0, 3]) > 0.005  # the stands' bias, as before
