"""A small, seeded generator of calibration problems with known truth, for the calib tests.

It stands in for radcal.sim.simulate_problem (built elsewhere) so that the optimiser can be
tested on its own. Physics, kept simple but with the features that matter to the losses:

- targets at 3-25 m, any azimuth, at heights that put them inside the elevation beam (and a few
  close, strong ones seen through the sidelobes, as real radars do);
- T_radar_lidar_true with about 3 degrees of pitch (the paper's wedge), initial guess the paper's;
- the measured target centre is the true (slant range, azimuth) plus noise (sub-bin peak);
- samples are the radar cells (range bins x azimuth rows) within 0.6 m of the measured centre,
  energy in Navtech raw units (half-dB steps, 0-255): a two-way Gaussian elevation beam with a
  sidelobe floor, Gaussian azimuth and range responses, R^-4, a per-target amplitude, speckle and
  a noise floor;
- optionally (stand_fraction) targets well above the elevation beam ahead whose detected peak is their
  stand's: the mast at the radar's height is in the beam while the reflector is tens of dB down,
  so the range is the mast's horizontal distance (nearer than the slant range) and the power the
  mast's, without the elevation loss.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from radcal.geometry import invert_transform, make_transform, transform_from_xyz_rpy
from radcal.types import CalibrationProblem

TRUE_XYZ_M = (0.56, -0.26, 0.02)
TRUE_RPY_DEG = (0.4, 3.0, 1.05)
INITIAL_XYZ_M = (0.5, -0.25, 0.05)
INITIAL_RPY_DEG = (0.0, 0.0, 0.0)


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def beam_gain_db(elevation_rad: np.ndarray, beamwidth_deg: float, floor_db: float) -> np.ndarray:
    """Two-way Gaussian beam (FWHM beamwidth one-way) in dB, never below the sidelobe floor."""
    bw = np.radians(beamwidth_deg)
    two_way = -2.0 * 10.0 * np.log10(np.e) * 4.0 * np.log(2.0) * (elevation_rad / bw) ** 2
    return 10.0 * np.log10(10.0 ** (two_way / 10.0) + 10.0 ** (floor_db / 10.0))


def make_problem(
    seed: int = 0,
    num_observations: int = 105,
    *,
    with_samples: bool = True,
    range_noise_m: float = 0.02,
    azimuth_noise_deg: float = 0.1,
    lidar_position_noise_m: float = 0.005,
    lidar_rotation_noise_deg: float = 0.3,
    elevation_beamwidth_deg: float = 1.8,
    azimuth_beamwidth_deg: float = 1.8,
    sidelobe_floor_db: float = -28.0,
    sidelobe_fraction: float = 0.1,
    range_resolution_m: float = 0.0438,
    num_azimuths: int = 400,
    sample_radius_m: float = 0.6,
    true_xyz_m: tuple[float, float, float] = TRUE_XYZ_M,
    true_rpy_deg: tuple[float, float, float] = TRUE_RPY_DEG,
    stand_fraction: float = 0.0,
    stand_db: float = -20.0,
    mast_radius_m: float = 0.015,
) -> CalibrationProblem:
    rng = np.random.default_rng(seed)
    T_radar_lidar = transform_from_xyz_rpy(true_xyz_m, true_rpy_deg)
    T_lidar_radar = invert_transform(T_radar_lidar)
    half_beam = np.radians(elevation_beamwidth_deg) / 2
    amp_db = rng.normal(0.0, 2.0, size=3)  # per-target RCS

    d_az = 2 * np.pi / num_azimuths
    T_lt, rng_meas, az_meas, scene, stop, target = [], [], [], [], [], []
    s_idx, s_xyz, s_e = [], [], []
    stands = []
    for k in range(num_observations):
        r = rng.uniform(3.0, 25.0)
        az = rng.uniform(-np.pi, np.pi)
        stand = stand_fraction > 0 and rng.random() < stand_fraction
        if stand:  # well above the beam ahead (as a tilted radar sees targets at one height): the stand's peak
            az = rng.uniform(-np.pi / 3, np.pi / 3)
            el = rng.uniform(2.5 * half_beam, 5.0 * half_beam)
        elif rng.random() < sidelobe_fraction:  # a close, strong one seen through the sidelobes
            r = rng.uniform(3.0, 8.0)
            el = rng.choice([-1, 1]) * rng.uniform(1.2 * half_beam, 4.0 * half_beam)
        else:
            el = rng.uniform(-1.1 * half_beam, 1.1 * half_beam)
        p_radar = r * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        T_radar_target = make_transform(_rot_z(rng.uniform(-np.pi, np.pi)), p_radar)
        T_lidar_target = T_lidar_radar @ T_radar_target
        # the lidar's estimate of the target pose carries a little noise
        noisy = T_lidar_target.copy()
        noisy[:3, 3] += rng.normal(0.0, lidar_position_noise_m, 3)
        from scipy.spatial.transform import Rotation

        dR = Rotation.from_rotvec(rng.normal(0.0, np.radians(lidar_rotation_noise_deg) / np.sqrt(3), 3)).as_matrix()
        noisy[:3, :3] = dR @ T_lidar_target[:3, :3]
        T_lt.append(noisy)
        r_peak = r * np.cos(el) - mast_radius_m if stand else r  # the mast's near side at the radar's height
        if stand:
            stands.append(k + 100)
        r_m = r_peak + rng.normal(0.0, range_noise_m)
        az_m = np.angle(np.exp(1j * (az + rng.normal(0.0, np.radians(azimuth_noise_deg)))))
        rng_meas.append(r_m)
        az_meas.append(az_m)
        scene.append(f"scene_{k // 21:02d}")
        stop.append((k % 21) // 3)
        target.append(k % 3)
        if not with_samples:
            continue
        # radar cells within sample_radius_m of the measured centre
        bins = np.arange(
            int((r_m - sample_radius_m) / range_resolution_m) - 1,
            int((r_m + sample_radius_m) / range_resolution_m) + 2,
        )
        ranges = (bins + 0.5) * range_resolution_m
        n_az = int(np.ceil(sample_radius_m / (r_m * d_az))) + 1
        row0 = np.round(az_m / d_az)
        azs = (row0 + np.arange(-n_az, n_az + 1)) * d_az
        RR, AA = np.meshgrid(ranges, azs, indexing="ij")
        cells = np.stack([RR * np.cos(AA), RR * np.sin(AA), np.zeros_like(RR)], -1).reshape(-1, 3)
        centre = np.array([r_m * np.cos(az_m), r_m * np.sin(az_m), 0.0])
        keep = np.linalg.norm(cells - centre, axis=1) <= sample_radius_m
        cells = cells[keep]
        c_r = RR.reshape(-1)[keep]
        c_az = AA.reshape(-1)[keep]
        # energy of each cell: target response (dB) over a noise floor, in half-dB raw units
        daz = np.angle(np.exp(1j * (c_az - az)))
        az_gain = -2 * 10 * np.log10(np.e) * 4 * np.log(2) * (daz / np.radians(azimuth_beamwidth_deg)) ** 2
        rng_gain = -10 * np.log10(np.e) * 0.5 * ((c_r - r_peak) / (0.6 * range_resolution_m)) ** 2
        el_gain = stand_db if stand else beam_gain_db(np.array(el), elevation_beamwidth_deg, sidelobe_floor_db)
        signal_db = 95.0 + amp_db[k % 3] - 40 * np.log10(r_peak) + el_gain + az_gain + rng_gain
        signal_db += rng.normal(0.0, 1.0)  # aspect-dependent RCS
        noise_db = 20.0
        power_db = 10 * np.log10(10 ** (signal_db / 10) + 10 ** (noise_db / 10))
        power_db += rng.normal(0.0, 1.5, size=power_db.shape)  # speckle
        energy = np.clip(np.round(2 * power_db), 0, 255)
        s_idx.append(np.full(len(cells), k, dtype=np.int64))
        s_xyz.append(cells)
        s_e.append(energy)
    kw = {}
    if with_samples:
        kw = dict(
            sample_obs_index=np.concatenate(s_idx),
            sample_xyz_radar=np.concatenate(s_xyz),
            sample_energy=np.concatenate(s_e).astype(np.float64),
        )
    return CalibrationProblem(
        obs_id=np.arange(num_observations, dtype=np.int64) + 100,
        scene=tuple(scene),
        stop=np.array(stop, dtype=np.int64),
        target=np.array(target, dtype=np.int64),
        T_lidar_target=np.stack(T_lt),
        radar_range_m=np.array(rng_meas),
        radar_azimuth_rad=np.array(az_meas),
        T_radar_lidar_initial=transform_from_xyz_rpy(INITIAL_XYZ_M, INITIAL_RPY_DEG),
        circumradius_m=0.2,
        elevation_beamwidth_deg=elevation_beamwidth_deg,
        azimuth_beamwidth_deg=azimuth_beamwidth_deg,
        range_resolution_m=range_resolution_m,
        T_radar_lidar_true=T_radar_lidar,
        metadata={"generator": "tests/calib/problem_factory.py", "seed": seed, **({"stand_obs_id": stands} if stands else {})},
        **kw,
    )


def edit_csv_cell(path: Path, line: int, column: str, value: str) -> None:
    """Set one cell of a written problem's CSV file (line 1 is the header), for bad-input tests."""
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    fields = lines[line - 1].split(",")
    fields[header.index(column)] = value
    lines[line - 1] = ",".join(fields)
    path.write_text("\n".join(lines) + "\n")
