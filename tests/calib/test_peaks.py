"""Peak extraction on the scan's own grid (issue 17): the same problem with its samples written at
3, 4 or 6 decimals gives the same peaks and the same `energy` result (samples at 4 decimals made
the azimuth step inferred from unique float azimuths 1e-6 rad, and `energy` fell back to
reprojection: "only 0-4 observations have a usable peak")."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from radcal.calib import calibrate
from radcal.calib.energy import extract_peaks
from radcal.config import CalibConfig, EnergyConfig
from radcal.geometry import transform_to_xyz_rpy
from radcal.io.problem import read_problem, write_problem
from radcal.io.scan_grid import infer_azimuths_per_turn, infer_range_resolution
from radcal.sim import simulate_problem

DECIMALS = (3, 4, 6)


@pytest.fixture(scope="module")
def problem():
    return simulate_problem(None, "paper", 0, scene={"scenes": 3, "stops": 12})


def _rounded(problem, decimals: int, declared: bool = True):
    return dataclasses.replace(problem, sample_xyz_radar=np.round(problem.sample_xyz_radar, decimals),
                               azimuths_per_turn=problem.azimuths_per_turn if declared else None)


def test_the_simulator_declares_its_grid(problem):
    assert problem.azimuths_per_turn == 400
    assert problem.range_resolution_m == pytest.approx(0.0438)


@pytest.mark.parametrize("decimals", DECIMALS)
def test_the_grid_is_inferred_exactly_from_rounded_samples(problem, decimals):
    q = _rounded(problem, decimals)
    xyz = q.sample_xyz_radar
    az = np.arctan2(xyz[:, 1], xyz[:, 0])
    assert infer_azimuths_per_turn(az, q.sample_obs_index) == 400
    res = infer_range_resolution(np.linalg.norm(xyz[:, :2], axis=1), az, q.sample_obs_index, 400)
    assert res == pytest.approx(0.0438, rel=1e-4)


@pytest.mark.parametrize("declared", [True, False])
@pytest.mark.parametrize("decimals", DECIMALS)
def test_peaks_do_not_depend_on_the_written_precision(problem, decimals, declared):
    full = extract_peaks(problem, EnergyConfig())
    got = extract_peaks(_rounded(problem, decimals, declared), EnergyConfig())
    assert full.valid.sum() >= 0.9 * problem.num_observations
    np.testing.assert_array_equal(got.valid, full.valid)
    np.testing.assert_array_equal(got.peak_db[got.valid], full.peak_db[full.valid])


@pytest.mark.slow
def test_energy_result_is_the_same_at_3_4_and_6_decimals(problem, tmp_path):
    """The issue's check, through the files: samples.csv rewritten at 3, 4 and 6 decimals."""
    write_problem(problem, tmp_path / "full")
    results = {}
    for decimals in DECIMALS:
        back = read_problem(tmp_path / "full")
        folder = write_problem(_rounded(back, decimals), tmp_path / f"d{decimals}")
        r = calibrate(read_problem(folder), CalibConfig())
        assert r.extras["energy"]["used_energy"], r.extras["energy"]["fallback_reason"]
        xyz, rpy = transform_to_xyz_rpy(r.T_radar_lidar)
        results[decimals] = (rpy, xyz)
    for decimals in (3, 4):
        np.testing.assert_allclose(results[decimals][0], results[6][0], atol=0.01)  # deg
        np.testing.assert_allclose(results[decimals][1], results[6][1], atol=1e-3)  # m


def test_a_compressed_peak_is_not_read_as_a_power(problem):
    """A peak whose row reads one value over a whole return's width (a compressing receiver's flat
    top) is not a power measurement: left out like a clipped one, the other peaks as they were."""
    from radcal.calib.energy.peaks import problem_grid

    cfg = EnergyConfig()
    before = extract_peaks(problem, cfg)
    k = int(np.flatnonzero(before.valid)[0])
    idx = np.flatnonzero(problem.sample_obs_index == k)
    grid = problem_grid(problem)
    xyz = problem.sample_xyz_radar[idx]
    rows, bins = grid.rows(np.arctan2(xyz[:, 1], xyz[:, 0])), grid.bins(np.linalg.norm(xyz[:, :2], axis=1))
    j = int(np.argmax(problem.sample_energy[idx]))
    top = (rows == rows[j]) & (np.abs(bins - bins[j]) <= 4)  # 9 bins of the peak's row at its value
    assert top.sum() == 9
    energy = problem.sample_energy.copy()
    energy[idx[top]] = energy[idx[j]]
    after = extract_peaks(dataclasses.replace(problem, sample_energy=energy), cfg)
    assert not after.valid[k]
    others = np.arange(len(before.valid)) != k
    np.testing.assert_array_equal(after.valid[others], before.valid[others])
    np.testing.assert_array_equal(after.peak_db[others & after.valid], before.peak_db[others & after.valid])
