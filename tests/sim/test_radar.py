from __future__ import annotations

import numpy as np
import pytest

from radcal.antenna import pattern_gain, two_way_gain_db
from radcal.geometry import invert_transform
from radcal.sim import make_config
from radcal.sim.presets import PatternSpec
from radcal.sim.radar import RadarSimulator, navtech_encode, range_psf
from radcal.sim.targets import reflector_rcs_m2, target_transform

from .conftest import lone_target_scene


@pytest.mark.parametrize("kind", ["gaussian_floor", "sinc", "asymmetric"])
def test_patterns_are_half_power_at_half_the_beamwidth(kind):
    spec = PatternSpec(kind=kind, beamwidth_deg=1.8, floor_db=-40.0)
    g = pattern_gain(spec, np.radians([0.0, 0.9, -0.9]))
    assert g[0] == pytest.approx(1.0)
    assert 10 * np.log10(g[1:]) == pytest.approx([-3.01, -3.01], abs=0.05)


def test_pattern_floor_tilt_asymmetry_and_table():
    floor = PatternSpec(kind="gaussian_floor", floor_db=-25.0)
    assert 10 * np.log10(pattern_gain(floor, np.radians(10.0))) == pytest.approx(-25.0, abs=0.01)
    tilted = PatternSpec(kind="sinc", tilt_deg=1.0)
    assert pattern_gain(tilted, np.radians(1.0)) == pytest.approx(1.0)
    asym = PatternSpec(kind="asymmetric", upper_beamwidth_deg=3.0, lower_beamwidth_deg=1.0, floor_db=-60)
    assert pattern_gain(asym, np.radians(1.0)) > pattern_gain(asym, np.radians(-1.0))
    table = PatternSpec(kind="table", table_deg=[-5, 0, 5], table_db=[-20, 0, -10])
    assert 10 * np.log10(pattern_gain(table, np.radians([2.5, -2.5]))) == pytest.approx([-5.0, -10.0])


def test_range_psf_is_a_hann_response():
    assert range_psf(np.array([0.0, 1.0, 2.0]), "hann") == pytest.approx([1.0, 0.5, 0.0], abs=1e-12)
    x = np.linspace(2.0, 3.0, 1001)
    assert 20 * np.log10(np.abs(range_psf(x, "hann")).max()) == pytest.approx(-31.5, abs=0.2)


def test_navtech_encoding_is_half_db_of_integer_power():
    v = navtech_encode(np.array([0.0, 1.0, 2.0, 3.0, 4.0, 1e6, 1e15]))
    assert v.tolist() == [0.0, 0.0, 6.0, 10.0, 12.0, 120.0, 255.0]


def _quiet(cfg, **radar):
    """The quick radar without noise or clutter floor, so powers are exact."""
    return cfg.radar.model_copy(update={"noise_mean_counts": 1e-6, "near_field_counts": 0.0, "ground_gamma_db": -300.0, **radar})


@pytest.mark.parametrize(
    "pattern",
    [
        PatternSpec(kind="sinc", beamwidth_deg=1.8, floor_db=-30.0),
        PatternSpec(kind="gaussian_floor", beamwidth_deg=1.8, floor_db=-25.0),
        PatternSpec(kind="asymmetric", upper_beamwidth_deg=2.5, lower_beamwidth_deg=1.2, tilt_deg=0.5, floor_db=-30),
    ],
    ids=["sinc", "gaussian", "tilted-asymmetric"],
)
def test_target_energy_falls_with_elevation_as_the_pattern_says(pattern):
    cfg = make_config("quick")
    spec = _quiet(cfg, elevation_pattern=pattern)
    heights = 1.0 + 10.0 * np.tan(np.radians(np.linspace(-4.0, 4.0, 17)))
    peaks, expected = [], []
    for h in heights:
        T_target = target_transform(np.array([10.0, 0.0, h]), 0.3)
        scene = lone_target_scene(T_target)
        radar = RadarSimulator(scene, spec, np.eye(4))
        T_rows = radar.row_poses(1.0)
        power = radar.power_counts(T_rows, np.random.default_rng(0))
        peaks.append(10 * np.log10(power.max()))
        d = np.array([10.0, 0.0, h - 1.0])
        r = np.linalg.norm(d)
        el = np.arcsin(d[2] / r)
        rcs = reflector_rcs_m2((T_target[:3, :3].T @ (-d / r))[None], 0.2, spec.frequency_hz, spec.rcs_floor_db)[0]
        smear_db = 10 * np.log10(radar.azimuth_two_way(np.zeros(1))[0])  # the row's own azimuth loss
        expected.append(spec.reference_level_db + 10 * np.log10(rcs) + two_way_gain_db(pattern, el) + smear_db - 40 * np.log10(r / 10.0))
    peaks, expected = np.array(peaks), np.array(expected)
    # within the sampling loss of the range PSF between bins (<= 0.3 dB) and of the azimuth rows
    assert np.all(expected - peaks > -0.05) and np.all(expected - peaks < 0.45), np.c_[peaks, expected]
    assert peaks.max() - peaks.min() > 15.0  # the elevation beam really shapes the energy


def test_strongest_return_is_where_the_true_extrinsic_puts_each_target(quick_scene):
    cfg, scene, T_lidar_radar = quick_scene
    radar = RadarSimulator(scene, cfg.radar, T_lidar_radar)
    A, res = cfg.radar.num_azimuths, cfg.radar.range_resolution_m
    checked = 0
    for s, _e in scene.trajectory.stops_s:
        scan = radar.scan(s + 0.1, np.random.default_rng(1))
        T_radar_scene = invert_transform(radar.row_poses(s + 0.1)[0])
        for T in scene.T_scene_target:
            p = T_radar_scene[:3, :3] @ T[:3, 3] + T_radar_scene[:3, 3]
            r, az = np.linalg.norm(p), np.arctan2(p[1], p[0])
            row_f = np.mod(-az / (2 * np.pi) * A, A)
            bin_f = r / res - 0.5
            rows = np.round(row_f).astype(int) + np.arange(-4, 5)
            bins = np.round(bin_f).astype(int) + np.arange(-23, 24)  # +-1 m
            win = scan.power[np.ix_(rows % A, np.clip(bins, 0, scan.num_bins - 1))]
            i, j = np.unravel_index(np.argmax(win), win.shape)
            # 27 dB over the noise, and in or near the beam (far out of it, the tripod mast in the
            # main lobe below can outshine the reflector)
            if win[i, j] < 60 or abs(np.degrees(np.arcsin(p[2] / r))) > 4.0:
                continue
            checked += 1
            # the half-dB encoding flattens a strong peak's top: take the middle of the plateau
            plateau = np.flatnonzero(win[i] == win[i, j])
            assert abs(bins[plateau].mean() - bin_f) <= 1.0, (r, bins[plateau], bin_f)
            d_row = (rows[i] - row_f + A / 2) % A - A / 2
            assert abs(d_row) <= 1.0, (az, rows[i], row_f)
    assert checked >= 4


def test_scan_rows_are_timed_so_a_moving_scan_is_distorted(quick_scene):
    cfg, scene, T_lidar_radar = quick_scene
    radar = RadarSimulator(scene, cfg.radar, T_lidar_radar)
    s, e = scene.trajectory.stops_s[0]
    moving, static = radar.row_poses(e + 0.3), radar.row_poses(s + 0.1)
    assert np.ptp(static[:, :3, 3], axis=0).max() == 0.0
    assert np.linalg.norm(moving[-1, :3, 3] - moving[0, :3, 3]) > 0.05
    scan = radar.scan(s + 0.1, np.random.default_rng(0), epoch_us=10**12)
    assert np.all(np.diff(scan.timestamps_us) == 625) and scan.timestamp_us == 10**12 + round((s + 0.1) * 1e6)
    assert scan.encoder[:3].tolist() == [0, 14, 28]


def test_same_seed_same_scan(quick_scene):
    cfg, scene, T_lidar_radar = quick_scene
    radar = RadarSimulator(scene, cfg.radar, T_lidar_radar)
    a = radar.scan(2.0, np.random.default_rng(5)).power
    b = radar.scan(2.0, np.random.default_rng(5)).power
    c = radar.scan(2.0, np.random.default_rng(6)).power
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_ground_bounce_multipath_modulates_a_target_within_its_physical_bounds():
    cfg = make_config("quick")
    T_target = target_transform(np.array([12.0, 0.0, 0.6]), 0.3)
    scene = lone_target_scene(T_target)
    peaks = {}
    for mp in (False, True):
        radar = RadarSimulator(scene, _quiet(cfg, multipath=mp, ground_reflection_coeff=0.3), np.eye(4))
        peaks[mp] = 10 * np.log10(radar.power_counts(radar.row_poses(1.0), np.random.default_rng(0)).max())
    # four paths with amplitudes 1, rho, rho, rho^2 (times pattern ratios): at most (1 + rho)^2 in amplitude
    assert peaks[True] != pytest.approx(peaks[False], abs=0.05)
    assert abs(peaks[True] - peaks[False]) < 40 * np.log10(1.3) + 0.1


def test_scans_at_one_stop_share_clutter_speckle_but_not_noise(quick_scene):
    cfg, scene, T_lidar_radar = quick_scene
    radar = RadarSimulator(scene, cfg.radar, T_lidar_radar, static_seed=4, include_clutter=False)
    s, e = scene.trajectory.stops_s[0]
    rng = np.random.default_rng(0)
    a, b = radar.scan(s + 0.1, rng).power, radar.scan(s + 0.6, rng).power
    near = slice(0, 40)  # transmitter leakage (static clutter) dominates the first ~1.6 m
    far = slice(-100, None)  # receiver noise dominates at the far end of the quick range
    corr = lambda x, y: np.corrcoef(x.ravel(), y.ravel())[0, 1]  # noqa: E731
    assert corr(a[:, near], b[:, near]) > 0.9
    assert abs(corr(a[:, far], b[:, far])) < 0.3
