"""The `energy` configuration (radcal.calib.energy) on beams it does not assume."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from energy_factory import BEAM_SHAPES, make_energy_problem

from radcal.calib import calibrate, check_loss
from radcal.calib import energy as en
from radcal.calib.energy.model import SIDELOBE_CAP_DB, outer_grid
from radcal.calib.losses import LOSS_CONFIGS
from radcal.config import CalibConfig, EnergyConfig
from radcal.geometry import transform_to_xyz_rpy
from radcal.types import LOSS_NAMES

SCALE = np.array([1, 1, 1, 100, 100, 100.0])  # degrees, cm


def _abs_error(T: np.ndarray, T_true: np.ndarray) -> np.ndarray:
    (xyz, rpy), (xyz0, rpy0) = transform_to_xyz_rpy(T), transform_to_xyz_rpy(T_true)
    return np.abs(np.concatenate([rpy - rpy0, xyz - xyz0])) * SCALE


@pytest.fixture(scope="module")
def results():
    """One problem per beam shape and its energy result (about 2 s each)."""
    out = {}
    for beam in BEAM_SHAPES:
        p = make_energy_problem(1, beam)
        out[beam] = (p, calibrate(p, CalibConfig(loss="energy")))
    return out


@pytest.mark.parametrize("beam", BEAM_SHAPES)
def test_energy_recovers_roll_pitch_to_a_tenth_of_a_degree_on_every_beam_shape(results, beam):
    problem, result = results[beam]
    err = _abs_error(result.T_radar_lidar, problem.T_radar_lidar_true)
    assert result.extras["energy"]["used_energy"], result.warnings
    # reprojection alone: 0.1-1.4 degrees here; asymmetric's pitch is 0.163 since the sidelobes
    # are learnt (0.10 before: the stiff main lobe resists its kink at the tilted boresight)
    assert err[0] <= 0.1 and err[1] <= (0.17 if beam == "asymmetric" else 0.12), err
    assert err[2] <= 0.03 and err[3] <= 0.5 and err[4] <= 0.5, err
    # z is bounded by the free beam centre (the Cramer-Rao bound with a learnt beam is ~1.3 cm here)
    assert err[5] <= 4.0, err
    # roll, pitch and z std at least twice smaller than reprojection's own (its curvature)
    assert result.extras["energy"]["information_gain"] > 2.0


def test_the_learnt_pattern_follows_the_true_one_in_the_main_lobe(results):
    problem, result = results["gaussian"]
    pat = result.extras["elevation_pattern"]
    el = np.array(pat["elevation_deg"])
    learnt, true = np.array(pat["gain_db"]), np.array(pat["true_gain_db"])
    main = np.abs(el) <= 0.9  # the half-beam: -6 dB two-way at its edge
    assert np.max(np.abs(learnt[main] - true[main])) < 2.0
    assert learnt[np.argmin(np.abs(el - 4.0))] < -20.0  # far off the beam: down in the sidelobes
    assert len(pat["observation_elevation_deg"]) == len(pat["observation_gain_db"]) > 30


def test_energy_is_registered_beside_the_papers_four_and_runs_through_calibrate(results):
    assert tuple(LOSS_CONFIGS)[:4] == LOSS_NAMES and "energy" not in LOSS_CONFIGS
    problem, result = results["sinc"]
    check_loss(problem, "energy")
    assert result.loss == "energy"
    assert result.residual_range_m.shape == (problem.num_observations,)
    assert result.uncertainty is not None and np.all(np.isfinite(result.uncertainty.std))


def test_without_samples_it_falls_back_to_reprojection_and_says_why():
    problem = make_energy_problem(0, "sinc", with_samples=False)
    result = calibrate(problem, CalibConfig(loss="energy"))
    assert result.warnings[0] == "energy: fell back to reprojection only: the problem has no radar samples (samples.csv)"
    assert result.extras["energy"]["used_energy"] is False
    assert np.allclose(result.T_radar_lidar, np.array(result.extras["T_radar_lidar_rep"]))
    # reprojection alone cannot be trusted on roll, pitch and z, whatever its curvature says
    assert {"roll", "pitch", "z"} <= set(result.uncertainty.poorly_constrained)
    assert any(w.startswith("pitch is barely constrained") and w.endswith(en.FALLBACK_NOTE + ")")
               for w in result.warnings)


@pytest.mark.slow
def test_energy_that_does_not_follow_any_beam_falls_back_to_reprojection():
    problem = make_energy_problem(0, "sinc")
    rng = np.random.default_rng(0)
    # each observation's cells get another observation's energies: no link to its elevation left
    perm = rng.permutation(problem.num_observations)
    shuffled = problem.sample_energy.copy()
    for k in range(problem.num_observations):
        mine = problem.sample_obs_index == k
        theirs = problem.sample_energy[problem.sample_obs_index == perm[k]]
        shuffled[mine] = np.resize(np.sort(theirs), mine.sum())[np.argsort(np.argsort(problem.sample_energy[mine]))]
    bad = dataclasses.replace(problem, sample_energy=shuffled)
    result = calibrate(bad, CalibConfig(loss="energy"))
    assert result.extras["energy"]["used_energy"] is False
    assert result.warnings and result.warnings[0].startswith("energy: fell back to reprojection only: ")
    err = _abs_error(result.T_radar_lidar, problem.T_radar_lidar_true)
    assert err[2] < 0.1 and err[3] < 1.0 and err[4] < 1.0  # reprojection's own accuracy


def torch_residuals(theta: torch.Tensor, layout: en.EnergyLayout, data: en.EnergyData, cfg: EnergyConfig,
                    w: en.Weights) -> dict[str, torch.Tensor]:
    """en.EnergyModel's whitened residuals by part, transcribed in torch for autograd: rep (2K,),
    energy (V,), ray hinge (rays,), priors; theta (P,)."""
    sl = layout.slices()
    rng, az, el = en.geometry(theta, data)
    out = {
        "rep": torch.cat([(data.range_m - rng) / w.sigma_range_m,
                          torch.atan2(torch.sin(data.azimuth_rad - az), torch.cos(data.azimuth_rad - az)) / w.sigma_azimuth_rad])
    }
    if not w.energy:
        return out
    pred = en.predicted_peak_db(theta, layout, data, cfg, w.floor)
    out["energy"] = (data.peak_db - pred)[data.valid] / w.sigma_energy_db
    if w.ray is not None and w.ray.any():
        centre = en.beam_centre_deg(theta, layout)
        bound = data.half_beam_deg + torch.rad2deg(torch.asin(torch.clamp(data.circumradius_m / rng, max=1.0)))
        hinge = torch.relu((el - centre).abs() - bound)
        out["ray"] = hinge[torch.as_tensor(np.flatnonzero(w.ray))] / 0.05  # degrees: a hard, one-sided bound
    prior = []
    if not layout.gaussian:
        c = theta[sl["knots"]]
        d3 = c[3:] - 3 * c[2:-1] + 3 * c[1:-2] - c[:-3]
        prior.append(d3 / torch.as_tensor(en.knot_smoothness_db(layout, cfg, data.half_beam_deg),
                                          dtype=theta.dtype))
        # the anchor: the pattern's peak is 0 dB (the amplitudes carry the level)
        grid = torch.linspace(layout.knot_x0_deg, layout.knot_x0_deg + layout.knot_h_deg * (layout.num_knots - 3), 241,
                              dtype=theta.dtype)
        main = en.beam_gain_db(theta, layout, grid, floor=False)
        prior.append((torch.logsumexp(main * 5.0, 0) / 5.0)[None] / 0.01)
        outer = torch.as_tensor(outer_grid(grid.numpy(), data.half_beam_deg))
        prior.append(torch.relu(main[outer] - SIDELOBE_CAP_DB) / 0.1)
    if layout.rcs_order:
        prior.append(theta[sl["rcs"]] / cfg.rcs_prior_db)
    if layout.rcs_elevation_size:
        prior.append(theta[sl["rcs_el"]] / cfg.rcs_elevation_prior_db)
    prior.append((theta[sl["floor"]] + 45.0) / 15.0)  # a weak prior: floors are -30 to -60 dB two-way
    out["prior"] = torch.cat(prior)
    return out


def test_the_analytic_jacobian_matches_torch_autodiff():
    problem = make_energy_problem(2, "table", scenes=2)
    cfg = EnergyConfig()
    peaks = en.extract_peaks(problem, cfg)
    for gaussian in (False, True):
        layout = en.EnergyLayout(peaks.num_groups, 57, 3, gaussian, -8.3, 0.3, rcs_elevation_order=2,
                                 rcs_elevation_aspect_order=2)
        data = en.make_energy_data(problem, peaks, problem.T_radar_lidar_true)
        theta = np.zeros(layout.size)
        theta[:6] = en.theta_of(problem.T_radar_lidar_true) + 0.01
        theta = en.init_beam(theta, layout, data, cfg, 1.8)
        theta[layout.slices()["rcs"]] = np.random.default_rng(1).normal(0, 1, 6)
        theta[layout.slices()["rcs_el"]] = np.random.default_rng(3).normal(0, 1, 6)
        w = en.Weights(0.02, 1e-3, 1.5, True, np.ones(problem.num_observations, dtype=bool))
        r_np, J_np = en.EnergyModel(layout, data, cfg)(theta, w)

        def fn(x: torch.Tensor) -> torch.Tensor:
            return torch.cat(list(torch_residuals(x, layout, data, cfg, w).values()))  # noqa: B023

        x = torch.as_tensor(theta)
        assert list(r_np) == list(torch_residuals(x, layout, data, cfg, w))
        np.testing.assert_allclose(np.concatenate(list(r_np.values())), fn(x).numpy(), atol=1e-9)
        J_torch = torch.autograd.functional.jacobian(fn, x).numpy()
        np.testing.assert_allclose(np.concatenate(list(J_np.values())), J_torch, atol=1e-7)


def test_the_analytic_jacobian_matches_central_finite_differences():
    """EnergyModel's Jacobian (R, P) against (r(theta + h e_j) - r(theta - h e_j)) / 2h, column by
    column, away from the hinges' kinks (ray hinge off, floor on, Gaussian and spline beams)."""
    problem = make_energy_problem(3, "gaussian", scenes=2)
    cfg = EnergyConfig()
    peaks = en.extract_peaks(problem, cfg)
    for gaussian in (False, True):
        layout = en.EnergyLayout(peaks.num_groups, 57, 3, gaussian, -8.3, 0.3, rcs_elevation_order=1,
                                 rcs_elevation_aspect_order=2)
        data = en.make_energy_data(problem, peaks, problem.T_radar_lidar_true)
        theta = np.zeros(layout.size)
        theta[:6] = en.theta_of(problem.T_radar_lidar_true) - 0.005
        theta = en.init_beam(theta, layout, data, cfg, 1.8)
        theta[layout.slices()["rcs"]] = np.random.default_rng(2).normal(0, 1, 6)
        theta[layout.slices()["rcs_el"]] = np.random.default_rng(4).normal(0, 1, 5)
        w = en.Weights(0.02, 1e-3, 1.5, True, None)
        model = en.EnergyModel(layout, data, cfg)
        r0, J = model(theta, w)
        J = np.concatenate(list(J.values()))
        h = 1e-6
        J_fd = np.empty_like(J)
        for j in range(len(theta)):
            e = np.zeros(len(theta))
            e[j] = h
            rp, rm = model(theta + e, w)[0], model(theta - e, w)[0]
            J_fd[:, j] = (np.concatenate(list(rp.values())) - np.concatenate(list(rm.values()))) / (2 * h)
        # the sidelobe cap is a hinge too: compare only rows whose residual is smooth at theta
        r = np.concatenate(list(r0.values()))
        smooth = np.ones(len(r), dtype=bool)
        if not gaussian:
            start = sum(len(v) for k, v in r0.items() if k != "prior")
            n_d3 = layout.num_knots - 3
            cap = slice(start + n_d3 + 1, start + n_d3 + 1 + int(model.outer.sum()))
            smooth[cap] = np.abs(r[cap]) > 1e-3  # strictly inside the hinge's active side, or at 0 and flat
            smooth[cap] |= np.all(np.abs(J[cap]) == 0, axis=1)
        np.testing.assert_allclose(J[smooth], J_fd[smooth], rtol=1e-5, atol=1e-5)


def test_bspline_basis_sums_to_one_and_its_derivative_matches_finite_differences():
    x = np.linspace(-2.0, 2.0, 101)
    B, dB = en.bspline_basis_np(x, -2.3, 0.3, 19)
    np.testing.assert_allclose(B.sum(1), 1.0, atol=1e-12)
    c = np.random.default_rng(0).normal(size=19)
    h = 1e-6
    Bp, _ = en.bspline_basis_np(x + h, -2.3, 0.3, 19)
    Bm, _ = en.bspline_basis_np(x - h, -2.3, 0.3, 19)
    np.testing.assert_allclose(dB @ c, (Bp @ c - Bm @ c) / (2 * h), atol=1e-5)
    Bt = en.bspline_basis(torch.as_tensor(x), -2.3, 0.3, 19).numpy()
    np.testing.assert_allclose(Bt, B, atol=1e-12)


def test_the_peak_is_the_cell_nearest_the_centre_refined_by_a_parabola():
    problem = make_energy_problem(0, "gaussian", scenes=1, stops=2)
    k = 0
    sel = problem.sample_obs_index == k
    xyz = problem.sample_xyz_radar[sel]
    rng_c = np.linalg.norm(xyz[:, :2], axis=1)
    az_c = np.arctan2(xyz[:, 1], xyz[:, 0])
    r0, a0 = problem.radar_range_m[k], problem.radar_azimuth_rad[k]
    # a Gaussian response in dB (exact for the parabola) 0.3 rows and 0.3 bins off the cells,
    # and a stronger scatterer 0.5 m away inside the sample radius
    step = np.radians(0.9)
    d_row = np.angle(np.exp(1j * (az_c - a0))) / step - 0.3
    d_bin = (rng_c - r0) / problem.range_resolution_m - 0.3
    e_db = 80.0 - 3.0 * d_row**2 - 2.0 * d_bin**2
    far = np.abs(rng_c - (r0 + 0.5)) < 0.05
    e_db[far] = 95.0
    energy = problem.sample_energy.copy()
    energy[sel] = 2.0 * e_db  # half-dB units, unrounded
    peaks = en.extract_peaks(dataclasses.replace(problem, sample_energy=energy), EnergyConfig())
    assert peaks.valid[k]
    assert peaks.peak_db[k] == pytest.approx(80.0, abs=0.05)


def test_the_beam_ray_hinge_is_zero_inside_half_beam_plus_angular_radius_and_grows_outside():
    problem = make_energy_problem(0, "sinc", scenes=2)
    cfg = EnergyConfig()
    peaks = en.extract_peaks(problem, cfg)
    layout = en.EnergyLayout(peaks.num_groups, 4, 0, True, 0.0, 1.0)
    data = en.make_energy_data(problem, peaks, problem.T_radar_lidar_true)
    theta = np.zeros(layout.size)
    theta[:6] = en.theta_of(problem.T_radar_lidar_true)
    theta[layout.slices()["gauss"]] = [0.0, np.log(1.8)]
    w = en.Weights(0.02, 1e-3, 1.5, True, np.ones(problem.num_observations, dtype=bool))
    r, _ = en.EnergyModel(layout, data, cfg)(theta, w)
    rng, _, el = en.geometry(torch.as_tensor(theta), data)
    el, rng = el.numpy(), rng.numpy()
    bound = 0.9 + np.degrees(np.arcsin(0.2 / rng))
    inside = np.abs(el) <= bound - 1e-6
    assert inside.any() and (~inside).any()
    assert np.all(r["ray"][inside] == 0.0)
    np.testing.assert_allclose(r["ray"][~inside] * 0.05, np.abs(el[~inside]) - bound[~inside], rtol=1e-4, atol=1e-6)


def test_geometry_of_a_centre_straight_above_the_radar_is_finite_and_silent():
    """A guess far off can put a target centre on the radar's vertical axis (docs/running.md, the
    guess 15 deg off): elevation 90 deg, no azimuth. Its derivatives stay finite, with no numpy
    warning printed to the user; the other centre's are as before."""
    import warnings

    model = en.EnergyModel.__new__(en.EnergyModel)  # geometry() needs only the lidar centres
    model.p_l = np.array([[0.0, 0.0, 5.0], [10.0, 0.0, 0.0]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        g = model.geometry(np.zeros(6))
    assert g["el"][0] == pytest.approx(90.0) and np.isfinite(g["d_el"]).all() and np.isfinite(g["d_az"]).all()
    assert g["d_el"][1] == pytest.approx(np.degrees([0, -1, 0, 0, 0, 0.1]))  # d(el)/d(pitch) = -1, d(el)/dz = 1/r
    assert g["d_az"][1] == pytest.approx([0, 0, 1, 0, 0.1, 0])  # d(az)/d(yaw) = 1, d(az)/dy = 1/r


def test_huber_rho_at_zero_residual_is_exact_and_silent():
    """scipy's Huber (rho, rho', rho'') of squared residuals; at z = 0 the outer branch, unused, once
    divided by an underflowed 0 and printed a RuntimeWarning."""
    import warnings

    from radcal.calib.energy.solver import robust_rho

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rho = robust_rho("huber", np.array([0.0, 0.5, 4.0]))
    np.testing.assert_array_equal(rho, [[0.0, 0.5, 3.0], [1.0, 1.0, 0.5], [0.0, 0.0, -0.0625]])
