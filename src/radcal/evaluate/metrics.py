"""Metrics of a calibration: errors against ground truth, reprojection error, the paper's Fig. 7 bounds.

Every function takes plain arrays or the shared types and returns numbers or small frozen result
objects; nothing prints. Units follow the report: angles in degrees, translations in centimetres
for errors (metres for the parameters themselves), reprojection errors in metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from radcal.geometry import cartesian_to_polar, rotation_angle_deg, transform_points, wrap_angle
from radcal.types import PARAMETER_NAMES, CalibrationProblem, CalibrationResult, FloatArray, IntArray

ERROR_UNITS = ("deg", "deg", "deg", "cm", "cm", "cm")
"""Units of the per-axis errors, in PARAMETER_NAMES order."""

PARAMETER_UNITS = ("deg", "deg", "deg", "m", "m", "m")
"""Units of the parameters themselves, in PARAMETER_NAMES order."""


def parameters_of(T_radar_lidar: ArrayLike) -> FloatArray:
    """(roll, pitch, yaw) in degrees and (x, y, z) in metres of a T_radar_lidar, shape (6,)."""
    from radcal.geometry import transform_to_parameters

    return transform_to_parameters(np.asarray(T_radar_lidar, dtype=float))


@dataclass(frozen=True)
class ParameterErrors:
    """Estimate minus truth per axis (deg, deg, deg, cm, cm, cm) and the overall rotation/translation error."""

    per_axis: FloatArray  # (6,) in ERROR_UNITS
    rotation_deg: float  # geodesic angle between estimated and true rotation
    translation_cm: float  # Euclidean distance between estimated and true translation

    def as_dict(self) -> dict[str, float]:
        out = {f"{n}_{u}": float(v) for n, u, v in zip(PARAMETER_NAMES, ERROR_UNITS, self.per_axis)}
        out["rotation_deg"] = self.rotation_deg
        out["translation_cm"] = self.translation_cm
        return out


def parameter_errors(T_estimate: ArrayLike, T_true: ArrayLike) -> ParameterErrors:
    """Per-axis error of an estimated T_radar_lidar against the true one.

    Angle differences are wrapped to (-180, 180] degrees so that a yaw of 179 against -179 is 2
    degrees off, not 358.
    """
    T_estimate = np.asarray(T_estimate, dtype=float)
    T_true = np.asarray(T_true, dtype=float)
    diff = parameters_of(T_estimate) - parameters_of(T_true)
    diff[:3] = np.degrees(wrap_angle(np.radians(diff[:3])))
    diff[3:] *= 100.0
    return ParameterErrors(
        per_axis=diff,
        rotation_deg=rotation_angle_deg(T_estimate[:3, :3], T_true[:3, :3]),
        translation_cm=float(100.0 * np.linalg.norm(T_estimate[:3, 3] - T_true[:3, 3])),
    )


# --- reprojection -----------------------------------------------------------------------------


def planar_distance_m(range_a: ArrayLike, azimuth_a: ArrayLike, range_b: ArrayLike, azimuth_b: ArrayLike) -> FloatArray:
    """Distance in the radar plane between two (range, azimuth) points (law of cosines, stable at 0)."""
    ra, rb = np.asarray(range_a, dtype=float), np.asarray(range_b, dtype=float)
    dtheta = wrap_angle(np.asarray(azimuth_a, dtype=float) - np.asarray(azimuth_b, dtype=float))
    # (ra - rb)^2 + 4 ra rb sin^2(dtheta/2) is the law of cosines without its cancellation.
    return np.sqrt((ra - rb) ** 2 + 4.0 * ra * rb * np.sin(dtheta / 2.0) ** 2)


@dataclass(frozen=True)
class Reprojection:
    """Lidar target centres taken into the radar frame by one extrinsic, against the radar's centres.

    Residuals are measured minus predicted, as in CalibrationResult. `error_m` is the distance in
    the radar plane between the radar's measured centre and the projected lidar centre: the
    paper's "reprojection error in the RADAR coordinate" (Fig. 6).
    """

    obs_id: IntArray  # (K,)
    range_m: FloatArray  # (K,) predicted (lidar centre) range in the radar frame
    azimuth_rad: FloatArray  # (K,) predicted azimuth
    elevation_rad: FloatArray  # (K,) lidar centre's elevation above the radar plane
    range_residual_m: FloatArray  # (K,)
    azimuth_residual_rad: FloatArray  # (K,)
    error_m: FloatArray  # (K,)


def target_centres_radar(problem: CalibrationProblem, T_radar_lidar: ArrayLike) -> FloatArray:
    """(K, 3) lidar target centres of every observation in the radar frame."""
    T = np.asarray(T_radar_lidar, dtype=float)
    centres_lidar = np.asarray(problem.T_lidar_target, dtype=float)[:, :3, 3]
    return transform_points(T, centres_lidar)


def reprojection(problem: CalibrationProblem, T_radar_lidar: ArrayLike) -> Reprojection:
    """Reproject every observation's lidar target centre into the radar frame with T_radar_lidar."""
    range_m, azimuth_rad, elevation_rad = cartesian_to_polar(target_centres_radar(problem, T_radar_lidar))
    measured_range = np.asarray(problem.radar_range_m, dtype=float)
    measured_azimuth = np.asarray(problem.radar_azimuth_rad, dtype=float)
    return Reprojection(
        obs_id=np.asarray(problem.obs_id, dtype=np.int64),
        range_m=range_m,
        azimuth_rad=azimuth_rad,
        elevation_rad=elevation_rad,
        range_residual_m=measured_range - range_m,
        azimuth_residual_rad=wrap_angle(measured_azimuth - azimuth_rad),
        error_m=planar_distance_m(measured_range, measured_azimuth, range_m, azimuth_rad),
    )


def result_reprojection_error_m(result: CalibrationResult, problem: CalibrationProblem) -> FloatArray:
    """(K,) reprojection error from the residuals the result carries, in the problem's row order.

    The predicted centre is the measured one minus the residual, so this needs nothing but the
    result's own numbers (they are what result.json holds) and the measured centres.
    """
    rows = rows_of(problem, result.obs_id)
    measured_range = np.asarray(problem.radar_range_m, dtype=float)[rows]
    measured_azimuth = np.asarray(problem.radar_azimuth_rad, dtype=float)[rows]
    predicted_range = measured_range - np.asarray(result.residual_range_m, dtype=float)
    predicted_azimuth = measured_azimuth - np.asarray(result.residual_azimuth_rad, dtype=float)
    return planar_distance_m(measured_range, measured_azimuth, predicted_range, predicted_azimuth)


def rows_of(problem: CalibrationProblem, obs_id: ArrayLike) -> IntArray:
    """Problem row index of every obs_id; a RadcalError-free ValueError if one is unknown."""
    index = {int(o): i for i, o in enumerate(np.asarray(problem.obs_id))}
    try:
        return np.array([index[int(o)] for o in np.asarray(obs_id)], dtype=np.int64)
    except KeyError as exc:
        raise ValueError(f"observation {exc.args[0]} of the result is not in the problem") from None


@dataclass(frozen=True)
class ErrorStats:
    """Summary statistics of a set of non-negative errors (same unit as the input)."""

    count: int
    mean: float
    median: float
    rms: float
    p95: float
    max: float

    def as_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in self.__dict__.items()}


def error_stats(errors: ArrayLike) -> ErrorStats:
    """Mean, median, RMS, 95th percentile and maximum of `errors` (NaN when empty; NaNs ignored)."""
    e = np.asarray(errors, dtype=float).ravel()
    e = e[np.isfinite(e)]
    if e.size == 0:
        nan = float("nan")
        return ErrorStats(0, nan, nan, nan, nan, nan)
    return ErrorStats(
        count=int(e.size),
        mean=float(np.mean(e)),
        median=float(np.median(e)),
        rms=float(np.sqrt(np.mean(e**2))),
        p95=float(np.percentile(e, 95)),
        max=float(np.max(e)),
    )


# --- Fig. 7: can the radar ray still hit the target? ------------------------------------------


def elevation_bound_rad(range_m: ArrayLike, circumradius_m: float, half_beam_rad: float = 0.0) -> FloatArray:
    """Largest |elevation| of a target centre at `range_m` whose sphere the radar can still hit.

    With half_beam_rad = 0 it is the paper's physical bound for a zero-width ray: asin(r / R)
    (a target closer than its own radius can be hit at any elevation, so the bound is pi/2 there).
    With the radar's half elevation beamwidth added it is the beam-aware bound: a beam of finite
    width reaches a sphere whose centre lies up to half a beam plus its angular radius off the plane.
    """
    R = np.asarray(range_m, dtype=float)
    ratio = np.clip(circumradius_m / np.maximum(R, 1e-12), 0.0, 1.0)
    return np.minimum(np.arcsin(ratio) + half_beam_rad, np.pi / 2)


@dataclass(frozen=True)
class ElevationCheck:
    """Where the lidar target centres sit relative to the radar plane after a calibration (Fig. 7)."""

    range_m: FloatArray  # (K,)
    elevation_deg: FloatArray  # (K,)
    outside_ray: IntArray  # (K,) bool as 0/1: outside the zero-width-ray bound asin(r/R)
    outside_beam: IntArray  # (K,) bool as 0/1: outside the beam-aware bound asin(r/R) + half beam
    circumradius_m: float
    half_beam_deg: float

    @property
    def count_outside_ray(self) -> int:
        return int(np.sum(self.outside_ray))

    @property
    def count_outside_beam(self) -> int:
        return int(np.sum(self.outside_beam))


def elevation_check(problem: CalibrationProblem, T_radar_lidar: ArrayLike) -> ElevationCheck:
    """Elevation against range of every lidar target centre in the radar frame, and which are outside the bounds."""
    range_m, _, elevation_rad = cartesian_to_polar(target_centres_radar(problem, T_radar_lidar))
    half_beam_rad = np.radians(problem.elevation_beamwidth_deg) / 2.0
    ray_bound = elevation_bound_rad(range_m, problem.circumradius_m)
    beam_bound = elevation_bound_rad(range_m, problem.circumradius_m, half_beam_rad)
    return ElevationCheck(
        range_m=range_m,
        elevation_deg=np.degrees(elevation_rad),
        outside_ray=(np.abs(elevation_rad) > ray_bound).astype(np.int64),
        outside_beam=(np.abs(elevation_rad) > beam_bound).astype(np.int64),
        circumradius_m=float(problem.circumradius_m),
        half_beam_deg=float(problem.elevation_beamwidth_deg) / 2.0,
    )


# --- Monte Carlo spread -----------------------------------------------------------------------


def monte_carlo_spread(runs: ArrayLike) -> dict[str, FloatArray]:
    """Mean, std and 95% interval per parameter of Monte Carlo runs (runs, 6), NaN runs ignored."""
    a = np.asarray(runs, dtype=float)
    a = a[np.all(np.isfinite(a), axis=1)] if a.ndim == 2 else a.reshape(0, 6)
    if len(a) == 0:
        nan = np.full(6, np.nan)
        return {"mean": nan, "std": nan, "ci95_low": nan, "ci95_high": nan}
    return {
        "mean": a.mean(axis=0),
        "std": a.std(axis=0, ddof=1) if len(a) > 1 else np.zeros(6),
        "ci95_low": np.percentile(a, 2.5, axis=0),
        "ci95_high": np.percentile(a, 97.5, axis=0),
    }
