from __future__ import annotations

import numpy as np
import pytest

from radcal.evaluate import metrics
from radcal.geometry import transform_from_xyz_rpy


def test_parameter_errors_per_axis_in_degrees_and_centimetres():
    T_true = transform_from_xyz_rpy((0.5, -0.25, 0.05), (0.3, 3.0, 179.5))
    T_est = transform_from_xyz_rpy((0.51, -0.27, 0.02), (0.1, 3.5, -179.5))
    e = metrics.parameter_errors(T_est, T_true)
    np.testing.assert_allclose(e.per_axis, [-0.2, 0.5, 1.0, 1.0, -2.0, -3.0], atol=1e-9)  # yaw wraps
    assert e.translation_cm == pytest.approx(np.sqrt(1 + 4 + 9))
    assert 0.9 < e.rotation_deg < 1.3
    assert set(e.as_dict()) == {"roll_deg", "pitch_deg", "yaw_deg", "x_cm", "y_cm", "z_cm",
                                "rotation_deg", "translation_cm"}


def test_planar_distance_matches_cartesian_distance(rng):
    ra, rb = rng.uniform(0, 30, 50), rng.uniform(0, 30, 50)
    aa, ab = rng.uniform(-np.pi, np.pi, 50), rng.uniform(-np.pi, np.pi, 50)
    pa = np.stack([ra * np.cos(aa), ra * np.sin(aa)], 1)
    pb = np.stack([rb * np.cos(ab), rb * np.sin(ab)], 1)
    np.testing.assert_allclose(metrics.planar_distance_m(ra, aa, rb, ab), np.linalg.norm(pa - pb, axis=1), atol=1e-9)


def test_reprojection_at_truth_is_the_measurement_noise(small_problem):
    rep = metrics.reprojection(small_problem, small_problem.T_radar_lidar_true)
    # the factory's noise: 2 cm in range, 0.1 deg in azimuth, 5 mm of lidar position
    assert np.median(rep.error_m) < 0.05
    assert np.median(np.abs(rep.range_residual_m)) < 0.03
    wrong = metrics.reprojection(small_problem, small_problem.T_radar_lidar_initial)
    assert np.median(wrong.error_m) > 2 * np.median(rep.error_m)


def test_result_reprojection_error_equals_recomputed_one(small_problem, small_results):
    res = small_results["rep"]
    from_result = metrics.result_reprojection_error_m(res, small_problem)
    recomputed = metrics.reprojection(small_problem, res.T_radar_lidar).error_m
    np.testing.assert_allclose(from_result, recomputed, atol=1e-9)


def test_rows_of_unknown_observation_names_it(small_problem):
    with pytest.raises(ValueError, match="observation 99999 of the result is not in the problem"):
        metrics.rows_of(small_problem, [99999])


def test_error_stats():
    s = metrics.error_stats([3.0, 4.0, np.nan, 0.0])
    assert (s.count, s.mean, s.median, s.max) == (3, pytest.approx(7 / 3), 3.0, 4.0)
    assert s.rms == pytest.approx(np.sqrt(25 / 3))
    assert metrics.error_stats([]).count == 0


def test_elevation_bounds_are_the_papers_and_the_beam_aware_one():
    R = np.array([0.1, 0.4, 20.0])
    np.testing.assert_allclose(metrics.elevation_bound_rad(R, 0.2), [np.pi / 2, np.pi / 6, np.arcsin(0.01)])
    half = np.radians(0.9)
    np.testing.assert_allclose(metrics.elevation_bound_rad(R[1:], 0.2, half), [np.pi / 6 + half, np.arcsin(0.01) + half])


def test_elevation_check_counts_points_outside_each_bound(small_problem):
    at_truth = metrics.elevation_check(small_problem, small_problem.T_radar_lidar_true)
    # the factory puts targets within 1.1 half-beams, and 10% through the sidelobes
    assert at_truth.count_outside_beam <= at_truth.count_outside_ray
    tilted = metrics.elevation_check(small_problem, transform_from_xyz_rpy((0.56, -0.26, 0.02), (0.4, 8.0, 1.05)))
    assert tilted.count_outside_beam > at_truth.count_outside_beam
    # brute force: outside means |elevation| > asin(r/R) (+ half beam)
    bound = np.degrees(np.arcsin(np.clip(0.2 / tilted.range_m, 0, 1)))
    np.testing.assert_array_equal(tilted.outside_ray, np.abs(tilted.elevation_deg) > bound)
    np.testing.assert_array_equal(tilted.outside_beam, np.abs(tilted.elevation_deg) > bound + 0.9)


def test_monte_carlo_spread_ignores_failed_runs(rng):
    runs = rng.normal(0, 1, (200, 6)) * np.array([1, 2, 3, 4, 5, 6])
    runs[5] = np.nan
    s = metrics.monte_carlo_spread(runs)
    np.testing.assert_allclose(s["std"], [1, 2, 3, 4, 5, 6], rtol=0.15)
    assert np.all(s["ci95_low"] < s["mean"]) and np.all(s["mean"] < s["ci95_high"])
