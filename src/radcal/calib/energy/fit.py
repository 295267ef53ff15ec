"""The staged fit of the `energy` configuration: reprojection alone, the beam initialised from
the data, the joint passes, and the guard that falls back to reprojection (docs/method.md)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
import torch

from radcal.calib.energy.constraints import (
    MAX_BEAM_COST_RATIO,
    ConstrainedModel,
    beam_summary,
    solve_within_beam,
)
from radcal.calib.energy.given_pattern import given_pattern, hold_fixed, init_given_beam, with_pattern
from radcal.calib.energy.guard import apply_lack_of_fit, fallback_reason
from radcal.calib.energy.model import (
    FLOOR_INIT_DB,
    KNOT_INIT_MIN_DB,
    TWO_WAY_GAUSS_DB,
    EnergyData,
    EnergyLayout,
    Weights,
    make_energy_data,
)
from radcal.calib.energy.outside_beam import OutsideBeam, outside_beam
from radcal.calib.energy.peaks import PeakEnergies, extract_peaks, group_keys
from radcal.calib.energy.solver import (
    SOLVE_MAX_NFEV,
    SOLVE_TOL,
    Robust,
    covariance6,
    mad,
    solve,
    theta_of,
    to_reporting_units,
    transform_of,
)
from radcal.calib.energy.starts import Passes, better_of_two, combine_ends, robust_cost
from radcal.calib.energy.torch_model import beam_gain_db, geometry
from radcal.calib.energy.warm import WarmStart, refit_peaks
from radcal.calib.energy.warm import start as warm_start
from radcal.config import CalibConfig, EnergyConfig
from radcal.types import CalibrationProblem


@dataclass
class EnergyFit:
    """Everything a fit learnt, for the result's extras and the benchmarks."""

    T_radar_lidar: np.ndarray
    T_rep: np.ndarray
    used_energy: bool
    reason: str | None
    covariance: np.ndarray  # (6, 6) deg and m
    covariance_rep: np.ndarray
    sigmas: dict[str, float]
    theta: np.ndarray | None = None
    layout: EnergyLayout | None = None
    data: EnergyData | None = None
    nfev: int = 0
    info: dict = field(default_factory=dict)
    range_offset_m: float | None = None  # estimated (calib.estimate_range_offset), else None
    beam_constraint: dict = field(default_factory=dict)  # constraints.beam_summary
    # whether the range offset was estimated and why (radcal.calib.range_offset; result.json extras)
    range_offset: dict = field(default_factory=dict)
    # the lack-of-fit guard's factor on each extrinsic std (radcal.calib.energy.guard; 1: none)
    inflation: np.ndarray = field(default_factory=lambda: np.ones(6))
    # the two starts' factor on each extrinsic std: their spread (radcal.calib.energy.starts; 1: one start)
    start_spread: np.ndarray = field(default_factory=lambda: np.ones(6))
    # the observations left out of the range/azimuth terms (radcal.calib.energy.outside_beam)
    outside_beam: OutsideBeam | None = None
    weights: Weights | None = None  # the joint passes' final weights (None: not run; radcal.calib.energy.warm)
    other_start: tuple[np.ndarray, Weights] | None = None  # the other start's end and weights (starts.py; None: one)
    peaks: PeakEnergies | None = None  # every observation's peak (radcal.calib.energy.peaks)


def robust_losses(cfg: EnergyConfig, first: bool = False) -> Robust:
    """Huber on reprojection from the initial guess (convex: safe far from the answer), Cauchy
    after it: a wrong peak (clutter taken for the target) is metres or degrees off and must not
    pull; Cauchy on the energy (sidelobes, clutter)."""
    if not cfg.robust:
        return {}
    return {"rep": ("huber" if first else "cauchy", cfg.rep_robust_scale), "energy": ("cauchy", cfg.robust_scale)}


@dataclass
class Plumbing:
    """What the solve adds to the model (radcal.calib.energy.constraints): the observations the
    beam constraint binds (None: none), whether it is on at all, and whether the range offset is
    theta's last entry."""

    rows: np.ndarray | None
    offset: bool
    beam: bool = False
    tol: float = SOLVE_TOL  # the solver's tolerances (radcal.calib.energy.refit measured looser ones)
    max_nfev: int = SOLVE_MAX_NFEV  # each solve's evaluation cap (the Monte Carlo's runs have their own)

    def size(self, layout: EnergyLayout) -> int:
        return layout.size + int(self.offset)

    def model(self, layout: EnergyLayout, data: EnergyData, cfg: EnergyConfig) -> ConstrainedModel:
        return ConstrainedModel(layout, data, cfg, self.rows, self.offset)

    def binding(self, rows: np.ndarray | None) -> Plumbing:
        return dataclasses.replace(self, rows=rows if self.beam else None)


def _solve(theta: np.ndarray, layout: EnergyLayout, data: EnergyData, cfg: EnergyConfig, w: Weights,
           free: np.ndarray, plumbing: Plumbing, **kw) -> tuple[np.ndarray, dict]:
    """solve() on the constrained model, the beam hinge tightened until the solution keeps to it."""
    model = plumbing.model(layout, data, cfg)
    kw.setdefault("max_nfev", plumbing.max_nfev)  # the curvature's single evaluation stays one
    theta, out = solve_within_beam(lambda th, m: solve(th, layout, data, cfg, w, free, model=m, tol=plumbing.tol, **kw),
                                   theta, model)
    out["model"] = model
    return theta, out


def _covariance(out: dict) -> np.ndarray:
    """covariance6 without the beam hinge's rows: a bound is no measurement, and its stiff rows
    would claim the constrained direction known to the hinge's scale."""
    n = len(out["residuals"].get("beam", ()))
    end = len(out["fun"]) - n
    return covariance6(out["jac"][:end], out["weights"][:end])


def _rep_cost(theta: np.ndarray, layout: EnergyLayout, data: EnergyData, cfg: EnergyConfig, w: Weights,
              plumbing: Plumbing) -> float:
    """Sum of squared whitened range and azimuth residuals (no robust loss)."""
    res, _ = plumbing.binding(None).model(layout, data, cfg)(theta, w)
    return float(np.sum(res["rep"] ** 2))


def _rep_within_beam(problem: CalibrationProblem, data: EnergyData, cfg: EnergyConfig, layout: EnergyLayout,
                     plumbing: Plumbing, free_fit: tuple[np.ndarray, Weights, np.ndarray]
                     ) -> tuple[tuple[np.ndarray, Weights, np.ndarray], str | None]:
    """Reprojection alone with every observation kept within the declared beam, or the free fit and
    why not: when keeping to the beam costs more than MAX_BEAM_COST_RATIO times the free fit's
    reprojection cost, the detections contradict the declared beam (sidelobe detections, a wrong
    beamwidth) and a constrained answer would be a confident wrong one."""
    bound = plumbing.binding(np.arange(problem.num_observations))
    fit = _fit_rep(problem, data, cfg, layout, bound)
    free_cost = _rep_cost(free_fit[0], layout, data, cfg, free_fit[1], plumbing)
    cost = _rep_cost(fit[0], layout, data, cfg, free_fit[1], plumbing)
    if cost > MAX_BEAM_COST_RATIO * max(free_cost, 1e-12):
        return free_fit, (f"not applied: keeping every target within the declared {2 * data.half_beam_deg:g} deg beam "
                          f"costs {cost / max(free_cost, 1e-12):.1f}x the reprojection cost (more than "
                          f"{MAX_BEAM_COST_RATIO:g}x): detections through sidelobes, or a wrong elevation_beamwidth_deg")
    return fit, None


def _fit_rep(problem: CalibrationProblem, data: EnergyData, cfg: EnergyConfig, layout: EnergyLayout,
             plumbing: Plumbing, keep: np.ndarray | None = None) -> tuple[np.ndarray, Weights, np.ndarray]:
    """Reprojection alone, three times (noise levels from the previous fit's residuals), over the
    observations in keep (None: all)."""
    theta = np.zeros(plumbing.size(layout))
    theta[:6] = theta_of(problem.T_radar_lidar_initial)
    w = Weights(0.05, math.radians(0.2), 2.0, energy=False, rep_keep=keep)
    kept = np.ones(problem.num_observations, dtype=bool) if keep is None else keep
    free = np.zeros(len(theta), dtype=bool)
    free[:6] = True
    free[layout.size:] = True  # the range offset
    K = problem.num_observations
    for i in range(3):
        theta, out = _solve(theta, layout, data, cfg, w, free, plumbing, robust=robust_losses(cfg, first=i == 0))
        rep = out["residuals"]["rep"]
        w = Weights(max(mad(rep[:K][kept]) * w.sigma_range_m, 1e-3), max(mad(rep[K:][kept]) * w.sigma_azimuth_rad, 1e-5),
                    2.0, energy=False, rep_keep=keep)
    _, out = _solve(theta, layout, data, cfg, w, free, plumbing, robust=robust_losses(cfg), max_nfev=1)
    return theta, w, _covariance(out)


def init_beam(theta: np.ndarray, layout: EnergyLayout, data: EnergyData, cfg: EnergyConfig, beamwidth_deg: float
               ) -> np.ndarray:
    """Centre and width of a Gaussian-with-floor beam that best explain the peaks at the
    reprojection fit's elevations (grid search; amplitudes by per-reflector means), as the start of
    the learnt pattern."""
    sl = layout.slices()
    with torch.no_grad():
        rng, _, el = geometry(torch.as_tensor(theta), data)
    el = el.numpy()  # type: ignore[assignment]  # el as numpy from here on
    v = np.zeros(len(el), dtype=bool)
    v[data.valid.numpy()] = True
    y = data.peak_db.numpy() + 10.0 * cfg.range_exponent * np.log10(rng.numpy())
    g = data.group.numpy()
    best = (np.inf, 0.0, beamwidth_deg)
    centres = np.arange(-1.5, 1.51, 0.1) if cfg.beam_from_data else np.array([0.0])
    widths = beamwidth_deg * (np.arange(0.5, 2.01, 0.1) if cfg.beam_from_data else np.array([1.0]))
    n_g = layout.num_groups

    def amplitudes(G: np.ndarray) -> np.ndarray:
        # per reflector: mean of (power - gain) over its main-lobe peaks, else over all of its peaks
        sel = v & (G > -12.0)
        num = np.bincount(g[sel], (y - G)[sel], n_g)
        cnt = np.bincount(g[sel], minlength=n_g)
        num_all = np.bincount(g[v], (y - G)[v], n_g)
        cnt_all = np.bincount(g[v], minlength=n_g)
        return np.where(cnt > 0, num / np.maximum(cnt, 1), num_all / np.maximum(cnt_all, 1))

    for c in centres:
        for bw in widths:
            G = np.maximum(-TWO_WAY_GAUSS_DB * ((el - c) / bw) ** 2, -45.0)
            r = (y - G - amplitudes(G)[g])[v]
            cost = np.sum(np.log1p((r / 3.0) ** 2))
            if cost < best[0]:
                best = (cost, c, bw)
    _, c, bw = best
    G = np.maximum(-TWO_WAY_GAUSS_DB * ((el - c) / bw) ** 2, -45.0)
    theta[sl["amplitude"]] = amplitudes(G)
    if layout.gaussian:
        theta[sl["gauss"]] = [c, math.log(bw)]
    else:
        knots = layout.knot_x0_deg + layout.knot_h_deg * (np.arange(layout.num_knots) - 1)
        theta[sl["knots"]] = np.maximum(-TWO_WAY_GAUSS_DB * ((knots - c) / bw) ** 2, KNOT_INIT_MIN_DB)
    theta[sl["floor"]] = FLOOR_INIT_DB
    return theta


def _gain_at_observations(theta: np.ndarray, layout: EnergyLayout, data: EnergyData, cfg: EnergyConfig) -> np.ndarray:
    """(K,) the learnt beam's gain G(el_k) in dB at every observation's predicted elevation."""
    with torch.no_grad():
        tt = torch.as_tensor(theta)
        _, _, el = geometry(tt, data)
        return beam_gain_db(tt, layout, el, floor=cfg.beam_floor).numpy()


def _layout(num_groups: int, cfg: EnergyConfig) -> EnergyLayout:
    span = cfg.beam_half_width_deg
    n_knots = int(round(2 * span / cfg.beam_knot_spacing_deg)) + 3
    gaussian = cfg.beam_shape == "gaussian" and cfg.elevation_pattern_file is None  # a given pattern is a spline
    return EnergyLayout(num_groups, n_knots, cfg.rcs_order, gaussian,
                        knot_x0_deg=-span - cfg.beam_knot_spacing_deg, knot_h_deg=cfg.beam_knot_spacing_deg,
                        rcs_elevation_order=cfg.rcs_elevation_order,
                        rcs_elevation_aspect_order=cfg.rcs_elevation_aspect_order)


def _joint_passes(problem: CalibrationProblem, layout: EnergyLayout, data: EnergyData, cfg: EnergyConfig,
                  theta: np.ndarray, w: Weights, free: np.ndarray, plumbing: Plumbing, first_pass: int = 0
                  ) -> tuple[np.ndarray, Weights, int, OutsideBeam | None]:
    """cfg.passes joint fits, the noise levels (and the ray hinge's observations, and the
    observations outside the learnt beam) re-estimated after each; the last pass is refitted with
    the hinge on. Returns theta, the final weights, nfev and what was left out of range/azimuth.
    first_pass: the passes before it skipped (a warm start: radcal.calib.energy.warm)."""
    nfev = 0
    ob: OutsideBeam | None = None
    # the first pass holds the pattern stiff (nearly a Gaussian in dB): a pattern free to bend at
    # once bends to fit the reprojection stage's roll/pitch error instead of correcting it
    stiff = cfg.model_copy(update={"beam_smoothness": min(cfg.beam_mainlobe_smoothness, cfg.beam_smoothness)})
    K = problem.num_observations
    for p in range(min(first_pass, cfg.passes - 1), cfg.passes):
        first = stiff if p == 0 and cfg.stiff_first_pass else cfg
        theta, out = _solve(theta, layout, data, first, w, free, plumbing, robust=robust_losses(cfg))
        nfev += out["nfev"]
        res = out["residuals"]
        kept = np.ones(K, dtype=bool) if w.rep_keep is None else w.rep_keep
        s_e = max(mad(res["energy"][kept[data.valid.numpy()]]) * w.sigma_energy_db, 0.3)
        s_r = max(mad(res["rep"][:K][kept]) * w.sigma_range_m, 1e-3)
        s_a = max(mad(res["rep"][K:][kept]) * w.sigma_azimuth_rad, 1e-5)
        gain = _gain_at_observations(theta, layout, data, cfg)
        mainlobe = gain >= -cfg.mainlobe_db
        ob = outside_beam(gain, cfg)
        ray = mainlobe if cfg.beam_ray else None
        # the beam constraint binds the observations with a peak the learnt beam puts in its main lobe
        valid = np.zeros(K, dtype=bool)
        valid[data.valid.numpy()] = True
        plumbing = plumbing.binding(np.flatnonzero(mainlobe & valid))
        w = Weights(s_r, s_a, s_e, energy=True, ray=ray, floor=cfg.beam_floor, rep_keep=ob.keep)
        if p == cfg.passes - 1 and ray is not None and ray.any():
            theta, out = _solve(theta, layout, data, cfg, w, free, plumbing, robust=robust_losses(cfg))
            nfev += out["nfev"]
    return theta, w, nfev, ob


def _joint_passes_best_start(problem: CalibrationProblem, layout: EnergyLayout, data: EnergyData, cfg: EnergyConfig,
                             theta: np.ndarray, w: Weights, free: np.ndarray, plumbing: Plumbing, *, cold: bool,
                             learnt: bool, warm_other: tuple[np.ndarray, Weights] | None = None
                             ) -> tuple[Passes, Passes | None, dict]:
    """_joint_passes; from a cold start (not warm) with a learnt spline pattern (not a given one)
    and cfg.free_start, also without the stiff first pass (radcal.calib.energy.starts). A warm
    start runs the last pass only, from both of the earlier fit's ends where it had two
    (warm_other: the other's state). Returns the lower-cost start's passes (nfev: both starts'), the
    other start's (None: one start; fit_energy combines the two) and {"start": the costs} (or {})."""
    last = cfg.passes - 1
    if not cold:
        staged = _joint_passes(problem, layout, data, cfg, theta, w, free, plumbing, first_pass=last)
        if warm_other is None:
            return staged, None, {}
        # the earlier fit's two ends, each refitted: a warm refit combines them as the cold one does
        loose = _joint_passes(problem, layout, data, cfg, warm_other[0], warm_other[1], free, plumbing, first_pass=last)
    else:
        staged = _joint_passes(problem, layout, data, cfg, theta.copy(), w, free, plumbing)
        if not (cfg.free_start and cfg.stiff_first_pass and learnt) or layout.gaussian:  # a Gaussian has no stiffness
            return staged, None, {}
        loose = _joint_passes(problem, layout, data, cfg.model_copy(update={"stiff_first_pass": False}), theta.copy(),
                              w, free, plumbing)
    model = plumbing.binding(None).model(layout, data, cfg)
    robust = robust_losses(cfg)
    kept, info = better_of_two(staged, loose, lambda th, ww: robust_cost(model(th, ww)[0], robust))
    other = loose if info["kept"] == "staged" else staged
    return kept, other, {"start": info}


def _range_offset_mode(problem: CalibrationProblem, config: CalibConfig, data: EnergyData, layout: EnergyLayout,
                       plumbing: Plumbing) -> tuple[dict, tuple[np.ndarray, Weights, np.ndarray] | None]:
    """Whether the fit estimates the range offset and why, and (auto, estimated) the reprojection
    fit with it. auto tests the separability at that fit, not at one without the offset: an
    offset left out is absorbed by z and pitch, and the targets' elevations there are wrong."""
    from radcal.calib.range_offset import offset_decision, offset_separability

    cfg = config.energy
    if config.estimate_range_offset:
        return {"estimated": True, "mode": "requested", "reason": "estimated: calib.estimate_range_offset is set"}, None
    if cfg.range_offset == "off":
        return {"estimated": False, "mode": "off", "reason": "not estimated: calib.energy.range_offset is off"}, None
    fit = _fit_rep(problem, data, cfg, layout, dataclasses.replace(plumbing, rows=None, offset=True))
    sep = offset_separability(problem, transform_of(fit[0]), fit[1].sigma_range_m, fit[1].sigma_azimuth_rad)
    active, reason = offset_decision(sep, cfg.range_offset_max_std_inflation, problem.num_observations)
    return {"estimated": active, "mode": "auto", "reason": reason, **sep.as_dict()}, (fit if active else None)


# why long: the staged fit in order, with its two exits (finish, fallback) as closures over the same state
def fit_energy(problem: CalibrationProblem, config: CalibConfig | None = None, tol: float = SOLVE_TOL,
               max_nfev: int = SOLVE_MAX_NFEV, *, warm: WarmStart | None = None, lack_of_fit: bool = True
               ) -> EnergyFit:
    """Staged fit of the `energy` configuration (docs/method.md); no printing, no exits.
    tol, max_nfev: every solve's tolerances and evaluation cap
    (radcal.calib.energy.refit: the Monte Carlo's runs use their own, calibrate and the jackknife these).
    warm: start the joint fit from an earlier fit's state and run its last pass only
    (radcal.calib.energy.warm); lack_of_fit False: without the lack-of-fit figures (they widen the
    covariance and move no estimate: the Monte Carlo's runs)."""
    config = config or CalibConfig()
    cfg = config.energy
    peaks = None if warm is None else refit_peaks(warm, group_keys(problem))
    peaks = peaks or extract_peaks(problem, cfg)
    layout = _layout(peaks.num_groups, cfg)
    pattern = given_pattern(cfg)  # a bad file is the user's error, raised before any fit
    if pattern is not None:
        layout = with_pattern(layout, pattern, cfg)
    plumbing = Plumbing(None, bool(config.estimate_range_offset), bool(config.beam_constraint), tol, max_nfev)
    data = make_energy_data(problem, peaks, problem.T_radar_lidar_initial)
    theta_rep, w_rep, cov_rep = _fit_rep(problem, data, cfg, layout, plumbing)  # the joint fit's start
    offset_info, with_offset = _range_offset_mode(problem, config, data, layout, plumbing)
    if with_offset is not None:  # auto, and the geometry separates it: the fit with the offset
        plumbing = dataclasses.replace(plumbing, rows=None, offset=True)
        theta_rep, w_rep, cov_rep = with_offset
    T_rep = transform_of(theta_rep)
    sigmas = {"range_m": w_rep.sigma_range_m, "azimuth_deg": math.degrees(w_rep.sigma_azimuth_rad)}

    def finish(fit: EnergyFit, theta: np.ndarray, rows: np.ndarray | None, how: str, note: str | None = None,
               returned: np.ndarray | None = None) -> EnergyFit:
        """returned: the parameters whose extrinsic is returned (start_choice mean: not theta); its offset is reported."""
        fit.range_offset_m = float((theta if returned is None else returned)[-1]) if plumbing.offset else None
        fit.peaks = peaks
        fit.range_offset = offset_info
        fit.beam_constraint = beam_summary(plumbing.binding(rows).model(layout, data, cfg), theta, plumbing.beam,
                                           how, note)
        return fit

    def fallback(reason: str, **info) -> EnergyFit:
        """Reprojection alone, within the declared beam where the detections allow it."""
        theta_f, w_f, cov_f, note, rows = theta_rep, w_rep, cov_rep, None, None
        if plumbing.beam:
            (theta_f, w_f, cov_f), note = _rep_within_beam(problem, data, cfg, layout, plumbing,
                                                           (theta_rep, w_rep, cov_rep))
            rows = None if note else np.arange(problem.num_observations)
        T_f = transform_of(theta_f)
        s_f = {"range_m": w_f.sigma_range_m, "azimuth_deg": math.degrees(w_f.sigma_azimuth_rad)}
        return finish(EnergyFit(T_f, T_f, False, reason, to_reporting_units(cov_f), to_reporting_units(cov_f), s_f,
                                info=info), theta_f, rows, "every observation", note)

    if not problem.has_samples:
        return fallback("the problem has no radar samples (samples.csv)")
    if peaks.valid.sum() < cfg.min_mainlobe_observations:
        return fallback(f"only {int(peaks.valid.sum())} observations have a usable peak")

    data = make_energy_data(problem, peaks, T_rep)  # aspects seen from the reprojection fit
    warm_other = None
    if warm is not None:
        theta, w = warm_start(warm, layout, group_keys(problem), theta_rep)
        if warm.other is not None:
            warm_other = warm_start(dataclasses.replace(warm, theta=warm.other[0], weights=warm.other[1]), layout,
                                    group_keys(problem), theta_rep)
        G0 = _gain_at_observations(theta, layout, data, cfg)  # the hinge binds as the last pass's would
        plumbing = plumbing.binding(np.flatnonzero(peaks.valid & (G0 >= -cfg.mainlobe_db)))
    else:
        theta = theta_rep.copy() if cfg.rep_first else np.zeros(plumbing.size(layout))
        if not cfg.rep_first:
            theta[:6] = theta_of(problem.T_radar_lidar_initial)
        theta = init_beam(theta, layout, data, cfg, float(problem.elevation_beamwidth_deg))
        if pattern is not None:
            theta = init_given_beam(theta, layout, data, cfg)
        w = Weights(w_rep.sigma_range_m, w_rep.sigma_azimuth_rad, 2.0, energy=True, floor=cfg.beam_floor)
    # a reflector without a usable peak (a Monte Carlo subset can drop all of its observations)
    # has no information on its amplitude: held, or the scaled trust region steps to infinity
    free = np.ones(plumbing.size(layout), dtype=bool)
    seen = np.bincount(peaks.group[peaks.valid], minlength=layout.num_groups) > 0
    free[layout.slices()["amplitude"]] = seen
    if pattern is not None:
        free = hold_fixed(free, layout)
    (theta, w, nfev, ob), other, start_info = _joint_passes_best_start(problem, layout, data, cfg, theta, w, free,
                                                                       plumbing, cold=warm is None,
                                                                       learnt=pattern is None, warm_other=warm_other)
    theta_ref, cov_ref, T_ref = theta_rep, cov_rep, T_rep
    if ob is not None and ob.keep is not None:  # the guard's reference: reprojection on the same observations
        theta_ref, _, cov_ref = _fit_rep(problem, data, cfg, layout, plumbing, keep=ob.keep)
        T_ref = transform_of(theta_ref)
    # final curvature with the final weights
    _, out = _solve(theta, layout, data, cfg, w, free, plumbing, robust=robust_losses(cfg), max_nfev=1)
    cov = _covariance(out)
    # what is returned: the kept end, or with start_choice "mean" its extrinsic halfway to the other
    # end's; everything checked below (lack of fit, guard, beam) is checked at the kept end, a minimum
    theta_out, spread = theta, np.ones(6)
    if other is not None:  # the other start's end and curvature: how far apart the minima are (starts.py)
        _, out_o = _solve(other[0], layout, data, cfg, other[1], free, plumbing, robust=robust_losses(cfg), max_nfev=1)
        theta_out, spread, ends_info = combine_ends(theta, to_reporting_units(cov), other[0],
                                                to_reporting_units(_covariance(out_o)), cfg, plumbing.offset)
        start_info["start"].update(ends_info)
    sigmas.update(range_m=w.sigma_range_m, azimuth_deg=math.degrees(w.sigma_azimuth_rad), energy_db=w.sigma_energy_db)
    G = _gain_at_observations(theta, layout, data, cfg)
    mainlobe = int((peaks.valid & (G >= -cfg.mainlobe_db)).sum())
    fit = EnergyFit(transform_of(theta_out), T_ref, True, None, to_reporting_units(cov), to_reporting_units(cov_ref), sigmas,
                    theta, layout, data, nfev, info={"mainlobe_observations": mainlobe,
                                                     "valid_peaks": int(peaks.valid.sum()), **start_info},
                    outside_beam=ob, weights=w, other_start=None if other is None else (other[0], other[1]))
    if lack_of_fit:
        apply_lack_of_fit(fit, cfg)
    fit.start_spread = spread
    ml_rows = np.flatnonzero(peaks.valid & (G >= -cfg.mainlobe_db))
    how = "the observations the learnt beam puts in its main lobe"
    if not cfg.guard:
        return finish(fit, theta, ml_rows, how, returned=theta_out)
    reason = fallback_reason(fit, theta_ref, cov, cov_ref, mainlobe, cfg)
    if reason is not None:
        fb = fallback(reason, **fit.info)
        fb.theta, fb.layout, fb.data, fb.nfev, fb.weights = theta, layout, data, nfev, w
        fb.other_start = fit.other_start
        return fb
    return finish(fit, theta, ml_rows, how, returned=theta_out)
