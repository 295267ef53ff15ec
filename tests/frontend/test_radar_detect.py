from __future__ import annotations

import numpy as np
import pytest

from radcal.config import RadarDetectConfig
from radcal.frontend.radar_detect import RadarReturn, Rejection, detect_in_scans, detect_return, predict_polar, window_rows
from radcal.frontend.sampling import cells_near
from radcal.geometry import transform_from_xyz_rpy
from radcal.types import RadarScan

RES = 0.0438


def _scan(peaks, rng, num_bins=800, noise_db=4.0, saturate=False):
    """A Navtech-like scan (values = 20 log10 power) with Gaussian returns at (range_m, azimuth_rad, peak_db)."""
    A = 400
    enc = np.arange(A) * 14
    az = np.angle(np.exp(-1j * 2 * np.pi * enc / 5600))
    r = (np.arange(num_bins) + 0.5) * RES
    power_lin = 10 ** (noise_db / 10) * rng.exponential(1.0, (A, num_bins))
    for rc, ac, peak_db in peaks:
        daz = np.angle(np.exp(1j * (az - ac)))
        g = np.exp(-0.5 * (daz[:, None] / np.radians(0.6)) ** 2 - 0.5 * ((r[None, :] - rc) / 0.08) ** 2)
        power_lin += 10 ** (peak_db / 10) * g
    value = np.clip(np.rint(20 * np.log10(np.maximum(power_lin, 1))), 0, 255)
    if saturate:
        value = np.minimum(value, 120)
    return RadarScan(
        timestamps_us=np.arange(A, dtype=np.int64) * 625, encoder=enc.astype(np.int64), valid=np.ones(A, bool),
        azimuth_rad=az, power=value.astype(np.float32), range_resolution_m=RES,
    )


def test_sub_bin_centre_within_2cm_and_0p15deg(rng):
    errs_r, errs_a = [], []
    for _ in range(20):
        rc, ac = rng.uniform(5, 25), rng.uniform(-np.pi, np.pi)
        scan = _scan([(rc, ac, 60.0)], rng)
        ret = detect_return(scan, rc + 0.3, ac + np.radians(1.5), RadarDetectConfig())
        assert isinstance(ret, RadarReturn)
        errs_r.append(ret.range_m - rc)
        errs_a.append(np.degrees(np.angle(np.exp(1j * (ret.azimuth_rad - ac)))))
    assert np.median(np.abs(errs_r)) < 0.02
    assert np.median(np.abs(errs_a)) < 0.15


@pytest.mark.parametrize(
    "peaks, reason, saturate",
    [
        ([], "weak", False),
        ([(10.0, 0.3, 60.0), (10.6, 0.3, 59.0)], "ambiguous", False),
        ([(10.0, 0.3, 140.0)], "saturated", False),  # 20 log10 of power clips at 255
    ],
)
def test_rejections_say_why(rng, peaks, reason, saturate):
    scan = _scan(peaks, rng, saturate=saturate)
    ret = detect_return(scan, 10.2, 0.3, RadarDetectConfig())
    assert isinstance(ret, Rejection) and ret.reason == reason


def test_fixed_threshold_and_scans_are_averaged(rng):
    scans = [_scan([(12.0, -1.0, 50.0)], rng) for _ in range(3)]
    found, agree, rejected = detect_in_scans(scans, 12.2, -1.01, RadarDetectConfig(method="fixed", fixed_threshold=60))
    assert found is not None and len(agree) == 3 and not rejected
    assert abs(found.range_m - 12.0) < 0.02


def test_a_return_only_one_of_a_stops_scans_shows_is_refused_as_weak(rng):
    """A stop's scans repeat one view: a return that three of four do not show is at the noise
    threshold (its centre the noise's); three of four showing it is a return."""
    one = [_scan([(12.0, -1.0, 50.0)], rng)] + [_scan([], rng) for _ in range(3)]
    found, agree, rejected = detect_in_scans(one, 12.2, -1.01, RadarDetectConfig())
    assert found is None and agree == []
    assert rejected[-1].reason == "weak" and rejected[-1].detail == "found in only 1 of the stop's 4 scans"
    three = [_scan([(12.0, -1.0, 50.0)], rng) for _ in range(3)] + [_scan([], rng)]
    found, agree, _ = detect_in_scans(three, 12.2, -1.01, RadarDetectConfig())
    assert found is not None and len(agree) == 3 and abs(found.range_m - 12.0) < 0.02


def test_predict_polar_follows_design_conventions():
    T_radar_lidar = transform_from_xyz_rpy([0.5, -0.25, 0.0], [0, 0, 0])
    T_lidar_target = transform_from_xyz_rpy([9.5, 10.25, 0.0], [0, 0, 0])  # at (10, 10, 0) in the radar frame
    r, az, el = predict_polar(T_radar_lidar, T_lidar_target)
    assert r == pytest.approx(np.hypot(10, 10)) and az == pytest.approx(np.pi / 4) and el == pytest.approx(0)


def test_cells_near_are_within_radius_and_carry_energy(rng):
    scan = _scan([(10.0, 0.5, 60.0)], rng)
    xyz, e = cells_near(scan, 10.0, 0.5, 0.6)
    centre = np.array([10 * np.cos(0.5), 10 * np.sin(0.5), 0.0])
    d = np.linalg.norm(xyz - centre, axis=1)
    assert d.max() <= 0.6 and np.all(xyz[:, 2] == 0)
    # every cell within 0.6 m is there: about pi 0.6^2 / (bin x row width) cells
    expected = np.pi * 0.36 / (RES * 10 * 2 * np.pi / 400)
    assert 0.85 * expected < len(e) < 1.15 * expected
    assert e[np.argmin(d)] > 100  # the return itself, as read


def test_scans_that_disagree_are_rejected_with_a_reason_not_a_crash(rng):
    # two scans of a stop, each with its own single peak 0.5 m apart: the median lies between them
    scans = [_scan([(12.0, -1.0, 60.0)], rng), _scan([(12.5, -1.0, 60.0)], rng)]
    found, agree, rejected = detect_in_scans(scans, 12.25, -1.0, RadarDetectConfig())
    assert found is None and agree == []
    assert rejected[-1].reason == "ambiguous" and "2 detections disagree" in rejected[-1].detail


def _compressed_scan(rc: float, ac: float, rng: np.random.Generator, peak_db: float = 85.0, top_db: float = 68.0) -> RadarScan:
    """A near reflector through a compressing receiver (radcal.sim.radar_artefacts.saturate's law,
    P_sat (1 - exp(-P / P_sat))): a sinc^4 azimuth lobe with its sidelobes and a range lobe, pressed to `top_db`."""
    A, num_bins = 400, 800
    enc = np.arange(A) * 14
    az = np.angle(np.exp(-1j * 2 * np.pi * enc / 5600))
    r = (np.arange(num_bins) + 0.5) * RES
    daz = np.angle(np.exp(1j * (az - ac)))
    lobe_az = np.sinc(daz / np.radians(1.8 / 0.886)) ** 4 + 10 ** (-6.0)  # two-way sinc of a 1.8 deg beam, -60 dB floor
    lobe_r = np.exp(-0.5 * ((r - rc) / 0.08) ** 2)
    p = 10 ** (4.0 / 10) * rng.exponential(1.0, (A, num_bins)) + 10 ** (peak_db / 10) * lobe_az[:, None] * lobe_r[None, :]
    p_sat = 10 ** (top_db / 10)
    value = np.clip(np.rint(20 * np.log10(np.maximum(p_sat * -np.expm1(-p / p_sat), 1))), 0, 255)
    return RadarScan(timestamps_us=np.arange(A, dtype=np.int64) * 625, encoder=enc.astype(np.int64), valid=np.ones(A, bool),
                     azimuth_rad=az, power=value.astype(np.float32), range_resolution_m=RES)  # fmt: skip


def test_a_compressed_near_return_is_found_at_its_flat_tops_centre(rng):
    """Near the sensor the receiver presses a reflector's main lobe and sidelobes to one level over
    several rows; the return is the flat top's centre, not its first cell, and no second return."""
    errs_a = []
    for _ in range(10):
        rc, ac = rng.uniform(4, 8), rng.uniform(-np.pi, np.pi)
        scan = _compressed_scan(rc, ac, rng)
        rows = window_rows(scan, ac, np.radians(4.0))
        assert (scan.power[rows] == scan.power.max()).sum() >= 8  # a flat top as wide as a whole return
        ret = detect_return(scan, rc + 0.2, ac + np.radians(1.0), RadarDetectConfig())
        assert isinstance(ret, RadarReturn), ret
        assert abs(ret.range_m - rc) < 0.03
        errs_a.append(np.degrees(np.angle(np.exp(1j * (ret.azimuth_rad - ac)))))
    assert np.median(np.abs(errs_a)) < 0.15 and np.max(np.abs(errs_a)) < 0.3  # a third of a 0.9 deg row at worst


def test_an_unclipped_return_is_not_taken_for_a_compressed_one(rng):
    """Two separate returns at one range stay ambiguous: only a top wider than the beam's own is compression."""
    scan = _scan([(10.0, 0.3, 60.0), (10.0, 0.3 + np.radians(3.6), 59.0)], rng)
    ret = detect_return(scan, 10.0, 0.3 + np.radians(1.8), RadarDetectConfig())
    assert isinstance(ret, Rejection) and ret.reason == "ambiguous"
