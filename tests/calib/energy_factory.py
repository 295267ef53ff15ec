"""Seeded calibration problems whose energy samples come from beams of several shapes.

Stands in for radcal.sim.simulate_problem's pluggable elevation patterns (until it is there) so
that the structured energy model (radcal.calib.energy) is tested on beams it does not assume.
The physics is radcal.sim.radar's and radcal.reflector's (their functions, not copies):

- scenes of 3 octahedral reflectors hung catch-rain (body diagonal vertical; 8 trihedral lobes,
  20 degree half-power half-width, so a 60 degree ripple of a few dB in azimuth), at 0.4-1.7 m
  above flat ground, seen from stops 3-25 m away by a lidar 1 m up with a radar on it;
- received power (counts) = K sigma(aspect) g_el(el)^2 g_az(daz)^2 / r^4 times the squared
  range PSF (Hann-windowed FFT), K = 48 dB (1 m^2 at 10 m, boresight);
- elevation patterns (one-way power gain, floor added): "gaussian" (with floor), "sinc"
  (uniform aperture, two-way sinc^4 with its sidelobes), "asymmetric" (narrower above, wider
  below, boresight tilted 0.5 degree), "table" (a measured-looking table with shoulders);
- coherent clutter: a background scatterer in every target's cell (random phase, its own
  strength: fading of a few dB in the main lobe, much more through sidelobes), occasional strong
  clutter elsewhere inside the sample radius, complex Gaussian receiver noise;
- Navtech encoding: uint8 = round(20 log10(round(P))), i.e. half-dB steps;
- a target is kept when its peak is 10 dB above the local noise (the simulator's rule).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from radcal.antenna import PatternSpec, pattern_gain, two_way_gain_db
from radcal.geometry import invert_transform, make_transform, transform_from_xyz_rpy
from radcal.reflector import catch_rain_rotation, octahedral_rcs_at_wavelength
from radcal.sim.radar import range_psf
from radcal.types import CalibrationProblem

BEAM_SHAPES = ("gaussian", "sinc", "asymmetric", "table")
TRUE_XYZ_M = (0.56, -0.26, 0.02)
TRUE_RPY_DEG = (0.4, 3.0, 1.05)
INITIAL_XYZ_M = (0.5, -0.25, 0.05)
INITIAL_RPY_DEG = (0.0, 0.0, 0.0)

# A measured-looking one-way pattern (dB): shoulders, asymmetric sidelobes, a slightly flat top.
_TABLE_DEG = np.array([-15, -8, -5.5, -4, -3, -2.2, -1.6, -1.0, -0.5, 0.0, 0.4, 0.9, 1.4, 2.0, 2.6, 3.5, 5.0, 8, 15])
_TABLE_DB = np.array([-34, -27, -23, -19, -21, -13, -7.5, -3.0, -0.6, 0.0, -0.5, -2.6, -6.8, -14, -18, -17, -24, -29, -35.0])


def beam_pattern(shape: str, beamwidth_deg: float = 1.8, floor_db: float = -30.0) -> PatternSpec:
    """The simulator's PatternSpec of the named elevation pattern ("table" has no floor)."""
    if shape == "gaussian":
        return PatternSpec(kind="gaussian_floor", beamwidth_deg=beamwidth_deg, floor_db=floor_db)
    if shape == "sinc":
        return PatternSpec(kind="sinc", beamwidth_deg=beamwidth_deg, floor_db=floor_db)
    if shape == "asymmetric":
        return PatternSpec(
            kind="asymmetric", beamwidth_deg=beamwidth_deg, floor_db=floor_db, tilt_deg=0.5,
            upper_beamwidth_deg=0.75 * beamwidth_deg, lower_beamwidth_deg=1.35 * beamwidth_deg,
        )  # fmt: skip
    if shape == "table":
        return PatternSpec(kind="table", beamwidth_deg=beamwidth_deg, table_deg=(_TABLE_DEG * beamwidth_deg / 1.8).tolist(), table_db=_TABLE_DB.tolist())  # noqa: E501
    raise ValueError(f"unknown beam shape {shape!r} (known: {BEAM_SHAPES})")


def one_way_gain(shape: str, elevation_rad: np.ndarray, beamwidth_deg: float = 1.8, floor_db: float = -30.0) -> np.ndarray:
    """One-way power gain (1 on boresight) of the named elevation pattern (radcal.sim.radar.pattern_gain)."""
    return pattern_gain(beam_pattern(shape, beamwidth_deg, floor_db), elevation_rad)


_AZIMUTH_PATTERN = PatternSpec(kind="gaussian_floor", beamwidth_deg=1.8, floor_db=-32.0)
_WAVELENGTH_M = 3.92e-3


def reflector_rcs_m2(view_target: np.ndarray, circumradius_m: float = 0.2) -> np.ndarray:
    """The octahedral reflector's RCS (radcal.reflector) at the factory's 3.92 mm wavelength."""
    return octahedral_rcs_at_wavelength(view_target, circumradius_m, _WAVELENGTH_M)


def make_energy_problem(
    seed: int = 0,
    beam: str = "sinc",
    *,
    scenes: int = 5,
    stops: int = 7,
    targets: int = 3,
    beamwidth_deg: float = 1.8,
    range_noise_m: float = 0.015,
    azimuth_noise_deg: float = 0.08,
    lidar_position_noise_m: float = 0.008,
    lidar_rotation_noise_deg: float = 1.0,
    background_db: tuple[float, float] = (-30.0, -18.0),
    strong_clutter_probability: float = 0.3,
    target_height_m: tuple[float, float] = (0.4, 1.7),
    with_samples: bool = True,
    true_xyz_m: tuple[float, float, float] = TRUE_XYZ_M,
    true_rpy_deg: tuple[float, float, float] = TRUE_RPY_DEG,
) -> CalibrationProblem:
    """About scenes * stops * targets observations (fewer where a target is not detected)."""
    rng = np.random.default_rng(seed)
    T_radar_lidar = transform_from_xyz_rpy(true_xyz_m, true_rpy_deg)
    T_lidar_radar = invert_transform(T_radar_lidar)
    res, num_rows, native = 0.0438, 400, 0.15
    d_az = 2 * np.pi / num_rows
    k_counts = 10 ** 4.8 * 1e4  # 48 dB for 1 m^2 at 10 m
    noise_counts = 2.3
    radius = 0.6
    R_cr = catch_rain_rotation()
    out = {k: [] for k in ("T", "r", "az", "scene", "stop", "target", "si", "sx", "se")}
    k_obs = 0
    for s in range(scenes):
        centre = rng.uniform(-3, 3, 2)
        t_xyz = np.array([[*(centre + rng.uniform(-5, 5, 2)), 0.0] for _ in range(targets)])
        lo, hi = target_height_m
        t_xyz[:, 2] = lo + (hi - lo) * (np.arange(targets) + rng.uniform(0.2, 0.8, targets)) / targets
        rng.shuffle(t_xyz[:, 2])
        T_w_t = []
        for j in range(targets):
            yaw = rng.uniform(-np.pi, np.pi)
            c, sn = np.cos(yaw), np.sin(yaw)
            T_w_t.append(make_transform(np.array([[c, -sn, 0], [sn, c, 0], [0, 0, 1.0]]) @ R_cr, t_xyz[j]))
        amp_db = rng.normal(0.0, 1.5, targets)  # reflectors differ a little
        for st in range(stops):
            # a stop: 3-25 m from the scene centre, facing a random way, level within a degree
            for _ in range(100):
                ang = rng.uniform(-np.pi, np.pi)
                pos = centre + rng.uniform(6, 22) * np.array([np.cos(ang), np.sin(ang)])
                d = np.linalg.norm(t_xyz[:, :2] - pos, axis=1)
                if d.min() > 3.0 and d.max() < 25.0:
                    break
            tilt = np.radians(rng.normal(0, 0.5, 2))  # the ground is level within a degree
            R_w_l = Rotation.from_euler("zyx", [rng.uniform(-np.pi, np.pi), *tilt]).as_matrix()
            T_w_l = make_transform(R_w_l, [pos[0], pos[1], 1.0])
            T_r_w = invert_transform(T_w_l @ T_lidar_radar)
            for j in range(targets):
                T_r_t = T_r_w @ T_w_t[j]
                p = T_r_t[:3, 3]
                r = np.linalg.norm(p)
                az = np.arctan2(p[1], p[0])
                el = np.arcsin(p[2] / r)
                view_t = T_r_t[:3, :3].T @ (-p / r)
                sigma = reflector_rcs_m2(view_t) * 10 ** (amp_db[j] / 10)
                g_el = one_way_gain(beam, el, beamwidth_deg)
                r_m = r + rng.normal(0, range_noise_m)
                az_m = np.angle(np.exp(1j * (az + rng.normal(0, np.radians(azimuth_noise_deg)))))
                # cells within the sample radius of the measured centre
                bins = np.arange(int((r_m - radius) / res) - 1, int((r_m + radius) / res) + 2)
                ranges = (bins + 0.5) * res
                n_az = int(np.ceil(radius / (r_m * d_az))) + 1
                azs = (np.round(az_m / d_az) + np.arange(-n_az, n_az + 1)) * d_az
                RR, AA = np.meshgrid(ranges, azs, indexing="ij")
                cells = np.stack([RR * np.cos(AA), RR * np.sin(AA), np.zeros_like(RR)], -1).reshape(-1, 3)
                keep = np.linalg.norm(cells - [r_m * np.cos(az_m), r_m * np.sin(az_m), 0.0], axis=1) <= radius
                c_r, c_az = RR.reshape(-1)[keep], AA.reshape(-1)[keep]

                def response(rng_m: float, az_rad: float, power: float, phase: float) -> np.ndarray:
                    daz = np.angle(np.exp(1j * (c_az - az_rad)))  # noqa: B023
                    g_az = pattern_gain(_AZIMUTH_PATTERN, daz)
                    return np.sqrt(power) * g_az * range_psf((c_r - rng_m) / native) * np.exp(1j * phase)  # noqa: B023

                p_target = k_counts * sigma * g_el**2 / r**4
                field = response(r, az, p_target, rng.uniform(0, 2 * np.pi))
                # background clutter in the target's own cell (ground, the stand): fading
                p_boresight = k_counts * reflector_rcs_m2(view_t) / r**4
                bg = p_boresight * 10 ** (rng.uniform(*background_db) / 10)
                field += response(r + rng.normal(0, 0.03), az + rng.normal(0, 0.002), bg, rng.uniform(0, 2 * np.pi))
                if rng.random() < strong_clutter_probability:  # a pole or a bush inside the radius
                    off = rng.uniform(0.25, radius)
                    a = rng.uniform(0, 2 * np.pi)
                    cr = r + off * np.cos(a)
                    caz = az + off * np.sin(a) / r
                    field += response(cr, caz, p_target * 10 ** rng.uniform(-1.0, 1.0), rng.uniform(0, 2 * np.pi))
                field += np.sqrt(noise_counts / 2) * (rng.standard_normal(len(c_r)) + 1j * rng.standard_normal(len(c_r)))
                power = np.abs(field) ** 2
                energy = np.clip(np.rint(20 * np.log10(np.maximum(np.rint(power), 1.0))), 0, 255)
                if 10 * np.log10(max(p_target, 1e-12) / noise_counts) < 10.0:
                    continue  # not detected
                T_l_t = T_lidar_radar @ T_r_t
                noisy = T_l_t.copy()
                noisy[:3, 3] += rng.normal(0, lidar_position_noise_m, 3)
                dR = Rotation.from_rotvec(rng.normal(0, np.radians(lidar_rotation_noise_deg) / np.sqrt(3), 3)).as_matrix()
                noisy[:3, :3] = dR @ T_l_t[:3, :3]
                out["T"].append(noisy)
                out["r"].append(r_m)
                out["az"].append(az_m)
                out["scene"].append(f"scene_{s:02d}")
                out["stop"].append(st)
                out["target"].append(j)
                if with_samples:
                    out["si"].append(np.full(int(keep.sum()), k_obs, dtype=np.int64))
                    out["sx"].append(cells[keep])
                    out["se"].append(energy)
                k_obs += 1
    kw = {}
    if with_samples:
        kw = dict(
            sample_obs_index=np.concatenate(out["si"]),
            sample_xyz_radar=np.concatenate(out["sx"]),
            sample_energy=np.concatenate(out["se"]).astype(np.float64),
        )
    el_grid = np.linspace(-15.0, 15.0, 601)
    truth_db = two_way_gain_db(beam_pattern(beam, beamwidth_deg), np.radians(el_grid))
    return CalibrationProblem(
        obs_id=np.arange(k_obs, dtype=np.int64),
        scene=tuple(out["scene"]),
        stop=np.array(out["stop"], dtype=np.int64),
        target=np.array(out["target"], dtype=np.int64),
        T_lidar_target=np.stack(out["T"]),
        radar_range_m=np.array(out["r"]),
        radar_azimuth_rad=np.array(out["az"]),
        T_radar_lidar_initial=transform_from_xyz_rpy(INITIAL_XYZ_M, INITIAL_RPY_DEG),
        circumradius_m=0.2,
        elevation_beamwidth_deg=beamwidth_deg,
        azimuth_beamwidth_deg=1.8,
        range_resolution_m=res,
        T_radar_lidar_true=T_radar_lidar,
        metadata={
            "generator": "tests/calib/energy_factory.py",
            "seed": seed,
            "beam": beam,
            "true_elevation_pattern": {"elevation_deg": el_grid.tolist(), "gain_db": (truth_db - truth_db.max()).tolist()},
        },
        **kw,
    )
