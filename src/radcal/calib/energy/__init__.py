"""The `energy` configuration: reprojection fitted jointly with a structured model of each
observation's received power, whose physics is fixed and whose shapes are learnt (docs/method.md,
"The energy configuration", gives the model, the staging and the guard, and how they were chosen).

    peaks        extract_peaks, aspect_azimuth: each observation's peak power and aspect
    model        EnergyLayout, EnergyData, Weights, EnergyModel: the model and its Jacobian
    torch_model  geometry, beam_gain_db, predicted_peak_db: the same model in torch (autograd)
    solver       solve: the robust least squares; covariances
    fit          fit_energy: the staged fit and its guard -> EnergyFit
    pattern      elevation_pattern: the learnt pattern on a grid
    result       calibrate_energy -> CalibrationResult (loss "energy")
"""

from radcal.calib.energy.fit import EnergyFit, fit_energy, init_beam, robust_losses
from radcal.calib.energy.model import (
    EnergyData,
    EnergyLayout,
    EnergyModel,
    Weights,
    bspline_basis_np,
    knot_smoothness_db,
    make_energy_data,
)
from radcal.calib.energy.pattern import elevation_pattern, true_elevation_pattern
from radcal.calib.energy.peaks import PeakEnergies, aspect_azimuth, extract_peaks
from radcal.calib.energy.result import (
    CONFIG_NAME,
    DISAGREE_STD,
    FALLBACK_NOTE,
    MIN_OBSERVATIONS,
    calibrate_energy,
    honest_covariance,
)
from radcal.calib.energy.solver import (
    Robust,
    solve,
    theta_of,
    to_reporting_units,
    transform_of,
)
from radcal.calib.energy.torch_model import (
    beam_centre_deg,
    beam_gain_db,
    bspline_basis,
    geometry,
    predicted_peak_db,
)

__all__ = [
    "CONFIG_NAME", "DISAGREE_STD", "FALLBACK_NOTE", "MIN_OBSERVATIONS", "EnergyData", "EnergyFit", "EnergyLayout",
    "EnergyModel", "PeakEnergies", "Robust", "Weights", "aspect_azimuth", "beam_centre_deg", "beam_gain_db",
    "bspline_basis", "bspline_basis_np", "calibrate_energy", "elevation_pattern", "extract_peaks", "fit_energy",
    "geometry", "honest_covariance", "init_beam", "knot_smoothness_db", "make_energy_data", "predicted_peak_db",
    "robust_losses", "solve", "theta_of", "to_reporting_units", "transform_of", "true_elevation_pattern",
]
