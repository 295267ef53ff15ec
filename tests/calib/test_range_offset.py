"""--estimate-range-offset for the default `energy` and the paper's `rep` (issue 17).

A range bias b is simulated by shifting the radar's measured ranges and every sample's range by b
(the cells a radar with that offset reports; azimuths unchanged). Check: from the paper's initial
guess, the offset within 1 cm of b and the extrinsic errors within 1.5x those of the unbiased
problem (plus 0.001 deg / 0.1 mm, for components the unbiased fit gets all but exactly)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from problem_factory import make_problem

from radcal.calib import calibrate
from radcal.config import CalibConfig
from radcal.geometry import transform_to_xyz_rpy
from radcal.sim import simulate_problem

BIASES_M = (-0.3, 0.3)


def shifted(problem, bias_m: float):
    """The problem as a radar with range offset bias_m reports it."""
    kw = {"radar_range_m": problem.radar_range_m + bias_m}
    if problem.has_samples:
        xyz = problem.sample_xyz_radar.copy()
        r = np.linalg.norm(xyz[:, :2], axis=1, keepdims=True)
        xyz[:, :2] *= (r + bias_m) / r
        kw["sample_xyz_radar"] = xyz
    return dataclasses.replace(problem, **kw)


def _errors(result, problem) -> np.ndarray:
    (xyz, rpy), (xyz0, rpy0) = transform_to_xyz_rpy(result.T_radar_lidar), transform_to_xyz_rpy(problem.T_radar_lidar_true)
    return np.abs(np.concatenate([rpy - rpy0, xyz - xyz0]))


def _check(problem, config: CalibConfig, bias_m: float, reference: np.ndarray) -> None:
    r = calibrate(shifted(problem, bias_m), config.model_copy(update={"estimate_range_offset": True}))
    assert abs(r.extras["range_offset_m"] - bias_m) < 0.01
    slack = np.array([1e-3] * 3 + [1e-4] * 3)
    err = _errors(r, problem)
    assert np.all(err <= 1.5 * reference + slack), (err, reference)


@pytest.fixture(scope="module")
def sim_problem():
    return simulate_problem(None, "paper", 0, scene={"scenes": 3, "stops": 12})


@pytest.mark.slow
@pytest.mark.parametrize("loss", ["energy", "rep"])
@pytest.mark.parametrize("bias_m", BIASES_M)
def test_the_offset_is_recovered_at_the_unbiased_accuracy(sim_problem, loss, bias_m):
    """The issue's check: against the unbiased problem calibrated without an offset."""
    config = CalibConfig(loss=loss)
    _check(sim_problem, config, bias_m, _errors(calibrate(sim_problem, config), sim_problem))


@pytest.mark.parametrize("loss", ["energy", "rep"])
def test_the_estimate_does_not_depend_on_the_bias(loss):
    """No samples, few observations: estimating the offset costs accuracy (it is correlated with
    x, z and pitch), but a bias of -0.3 m is then recovered as well as none."""
    problem = make_problem(7, num_observations=60, with_samples=False)
    config = CalibConfig(loss=loss, estimate_range_offset=True)
    _check(problem, config, -0.3, _errors(calibrate(problem, config), problem))


# --- the automatic range offset (calib.energy.range_offset: auto; off by default) ----------------

AUTO = CalibConfig(energy={"range_offset": "auto"})


def test_the_default_estimates_no_offset_unless_asked():
    """Off by default (docs/method.md: on the development variants it moved nothing, and on one
    weak geometry it turned a flagged fallback into an unflagged 2.9 deg pitch error)."""
    assert CalibConfig().energy.range_offset == "off" and not CalibConfig().estimate_range_offset
    assert CalibConfig(energy={"range_offset": False}).energy.range_offset == "off"  # YAML's bare `off`


def _half_turn(problem, half_width_deg: float):
    """The observations within half_width_deg of the radar's forward axis (measured azimuth)."""
    return problem.subset(np.flatnonzero(np.abs(problem.radar_azimuth_rad) < np.radians(half_width_deg)))


@pytest.fixture(scope="module")
def forward_problem():
    """Targets over the radar's front half only (45 of 105): the geometry still separates a range
    offset from the translation, but an offset left out is absorbed by z and pitch."""
    return _half_turn(make_problem(3), 90.0)


def test_auto_estimates_the_offset_where_the_geometry_separates_it(forward_problem):
    """Bias +0.1 m: auto (no flag) recovers it within 1 cm and the extrinsic within 1.5x the
    unbiased fit's errors (+0.001 deg / 0.1 mm); with the automatic offset off (the old default) z
    ends up more than 30 cm off (measured 92 cm; pitch 3.7 deg)."""
    biased = shifted(forward_problem, 0.1)
    r = calibrate(biased, AUTO)
    info = r.extras["range_offset"]
    assert info["estimated"] and info["mode"] == "auto", info
    assert info["reason"].startswith("estimated: the targets' geometry separates it")
    assert abs(r.extras["range_offset_m"] - 0.1) < 0.01
    reference = _errors(calibrate(forward_problem, CalibConfig(energy={"range_offset": "off"})), forward_problem)
    slack = np.array([1e-3] * 3 + [1e-4] * 3)
    err = _errors(r, forward_problem)
    assert np.all(err <= 1.5 * reference + slack), (err, reference)
    off = calibrate(biased, CalibConfig(energy={"range_offset": "off"}))
    assert off.extras["range_offset_m"] is None and not off.extras["range_offset"]["estimated"]
    assert _errors(off, forward_problem)[5] > 0.3


def test_the_guard_refuses_the_offset_on_a_one_azimuth_geometry():
    """Targets within +-30 deg of one azimuth: the offset and x are nearly one parameter, so the
    automatic mode does not estimate it and says why in the result."""
    problem = _half_turn(make_problem(3), 30.0)
    r = calibrate(problem, AUTO)
    info = r.extras["range_offset"]
    assert not info["estimated"] and info["mode"] == "auto"
    assert r.extras["range_offset_m"] is None
    assert info["reason"].startswith("not estimated: the targets span too little azimuth to separate it")
    assert info["azimuth_spread_deg"] < 30.0


def test_the_flag_forces_the_offset_and_the_paper_losses_keep_theirs_off():
    """calib.estimate_range_offset estimates it whatever the geometry; rep (the paper's) does not
    estimate one unless asked."""
    problem = _half_turn(make_problem(3), 30.0)
    r = calibrate(problem, CalibConfig(estimate_range_offset=True))
    assert r.extras["range_offset"]["mode"] == "requested" and r.extras["range_offset_m"] is not None
    rep = calibrate(problem, CalibConfig(loss="rep"))
    assert rep.extras.get("range_offset_m") is None
