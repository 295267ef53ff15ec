"""The primary uncertainty of every configuration: a delete-a-group jackknife over the targets.

Why a jackknife over targets, and not the fit's curvature (measured on simulated problems with
known truth, BENCHMARKS.md "Uncertainty"): the curvature is right only when the model is, and it
is not on data it was not built on. energy's curvature assumes independent peaks that follow its
beam and reflector model; under the physical-optics RCS, reflectors that differ and a ground
reflection, each target's peaks share an error the model does not know, and its 95 % interval
held the truth in z 27 % of the time. rep's curvature is 5-10x too wide (the optimiser's path
from the guess, not the loss's flat valley, sets where it ends in roll, pitch and z). Refitting
without one group of targets at a time measures how far the estimate itself moves when the data
changes, whatever the model, the solver or its guard: observations of one reflector are one
cluster (they share its RCS, its aspect and its ground bounce), and the fit is taken as it
comes, so a change of the energy model changes nothing here.

    jackknife_uncertainty(problem, config, result, groups) -> Uncertainty   (source "jackknife")
    with_robust_uncertainty(problem, config, result) -> CalibrationResult    (it as the primary)

Intervals use Student's t with groups - 1 degrees of freedom: the variance comes from `groups`
replicates, not from an infinite sample. What it cannot see: a bias common to every target (a
wrong range offset, a beam model wrong the same way for all of them); docs/method.md says so.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from radcal.config import CalibConfig
from radcal.geometry import transform_to_parameters, wrap_parameter_angles
from radcal.types import PARAMETER_NAMES, CalibrationProblem, CalibrationResult, Uncertainty

# 8 groups: 7 degrees of freedom (a t quantile of 2.36 instead of 1.96) for 8 refits; fewer makes
# the interval wide by chance, more costs a refit each (the energy fit takes seconds)
JACKKNIFE_GROUPS = 8

def at_least_curvature_applies(loss: str) -> bool:
    """Whether the primary interval is widened to the curvature's (at_least_curvature): for the
    paper's losses (Adam from the guess: roll, pitch, z follow it, rep's z held the truth in 0.50 of
    its jackknife intervals, 0.88 widened), not for the configurations with a solver of their own
    (energy: converged least squares whose curvature is already widened where energy and reprojection
    disagree; widened again its roll was 8x too cautious). Measured on the tuned variants
    (BENCHMARKS.md "Does the stated uncertainty hold?")."""
    from radcal.calib.solvers import SOLVERS

    return loss not in SOLVERS

_Z95 = 1.959963984540054
MIN_GROUPS = 4  # below this the variance has too few degrees of freedom to be worth stating


def _t975(dof: int) -> float:
    from scipy.stats import t

    return float(t.ppf(0.975, dof))


def target_clusters(problem: CalibrationProblem) -> np.ndarray:
    """(K,) cluster index of every observation: one cluster per reflector of a scene."""
    keys = [f"{s}\x00{t}" for s, t in zip(np.asarray(problem.scene).astype(str), np.asarray(problem.target).astype(str))]
    _, idx = np.unique(np.array(keys), return_inverse=True)
    return idx.astype(np.int64)


def jackknife_folds(problem: CalibrationProblem, groups: int = JACKKNIFE_GROUPS, seed: int = 0) -> np.ndarray:
    """(K,) fold of every observation: the clusters shuffled (seeded) and dealt into `groups` folds."""
    clusters = target_clusters(problem)
    n = int(clusters.max()) + 1 if len(clusters) else 0
    order = np.random.default_rng(seed).permutation(n)
    fold_of_cluster = np.empty(n, dtype=np.int64)
    fold_of_cluster[order] = np.arange(n) % max(1, min(groups, n))
    return fold_of_cluster[clusters]


def replicate_estimates(problem: CalibrationProblem, config: CalibConfig, folds: np.ndarray) -> np.ndarray:
    """(G, 6) parameters of the fit without each fold, by the same calibrate() the full fit used
    (the batched optimiser for the paper's losses: the replicates in one batch), or the solver's
    refit where it has one (solvers.REFITS: the same estimate without the full result's reports)."""
    from radcal.calib import optimize  # optimize.calibrate at call time: the one the full fit went through
    from radcal.calib.solvers import REFITS, SOLVERS

    G = int(folds.max()) + 1
    keep = np.stack([folds != g for g in range(G)])
    if config.loss in REFITS:
        refit = REFITS[config.loss]
        return np.stack([transform_to_parameters(refit(problem.subset(np.flatnonzero(k)), config)) for k in keep])
    if config.loss in SOLVERS:
        return np.stack([optimize.calibrate(problem.subset(np.flatnonzero(k)), config).parameters for k in keep])
    fit = optimize.optimise_batch(problem, config, keep, [config.seed] * G)
    return np.stack([transform_to_parameters(T) for T in fit.T_radar_lidar])


def jackknife_deviations(problem: CalibrationProblem, config: CalibConfig, result: CalibrationResult,
                         groups: int = JACKKNIFE_GROUPS) -> np.ndarray | None:
    """(G, 6) each replicate's parameters minus result's (angles wrapped); None below MIN_GROUPS."""
    folds = jackknife_folds(problem, groups, config.seed)
    G = int(folds.max()) + 1 if len(folds) else 0
    if G < MIN_GROUPS:
        return None
    return wrap_parameter_angles(replicate_estimates(problem, config, folds) - np.asarray(result.parameters, dtype=float))


def jackknife_uncertainty(problem: CalibrationProblem, config: CalibConfig, result: CalibrationResult,
                          groups: int = JACKKNIFE_GROUPS, deviations: np.ndarray | None = None) -> Uncertainty | None:
    """The delete-a-group jackknife covariance of result's parameters (module doc); None when the
    problem has fewer than MIN_GROUPS clusters. deviations: jackknife_deviations' when already at hand."""
    from radcal.calib.uncertainty import weak_parameters

    d = jackknife_deviations(problem, config, result, groups) if deviations is None else deviations
    if d is None:
        return None
    G = len(d)
    est = np.asarray(result.parameters, dtype=float)
    d = d - d.mean(0)
    cov = (G - 1) / G * d.T @ d
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    half = _t975(G - 1) * std
    flagged = set(weak_parameters(std, config))
    if result.uncertainty is not None and len(result.obs_id) < 10:  # too few to say anything (energy's rule)
        flagged |= set(result.uncertainty.poorly_constrained)
    return Uncertainty(std=std, ci95_low=est - half, ci95_high=est + half, source="jackknife", covariance=cov,
                       poorly_constrained=tuple(n for n in PARAMETER_NAMES if n in flagged))


def at_least_curvature(jk: Uncertainty, curvature: Uncertainty | None) -> Uncertainty:
    """jk widened, axis by axis, to the curvature's 95 % interval where that is wider: a parameter
    that merely follows the initial guess (rep's roll, pitch and z: Adam from the guess barely moves
    it) moves no more in the refits than in the full fit, and only the curvature says it is weak."""
    if curvature is None or curvature.covariance is None:
        return jk
    est = (np.asarray(jk.ci95_low) + np.asarray(jk.ci95_high)) / 2.0
    half_j = (np.asarray(jk.ci95_high) - np.asarray(jk.ci95_low)) / 2.0
    half_c = (np.asarray(curvature.ci95_high) - np.asarray(curvature.ci95_low)) / 2.0
    if not np.all(np.isfinite(half_c)):
        half_c = np.where(np.isfinite(half_c), half_c, 0.0)
    half = np.maximum(half_j, half_c)
    scale = half / np.maximum(half_j, 1e-300)
    cov = None if jk.covariance is None else np.asarray(jk.covariance) * scale[:, None] * scale[None, :]
    return dataclasses.replace(jk, std=np.asarray(jk.std) * scale, ci95_low=est - half, ci95_high=est + half,
                               covariance=cov)


# The error that no estimate from the fit's own data explains, as a std per axis (roll, pitch, yaw in
# deg; x, y, z in m), added in quadrature to the stated one; measured on the 24 tuned simulated
# problems only (bench_uncertainty.TUNED), never on the held-out physics.
# rep: sqrt(max(0, mean(error^2) - mean(stated std^2))) (BENCHMARKS.md "rep's pitch: a bias its data
# cannot show"). rep's pitch ends 1.5-3.5 deg below the truth on nearly every problem; the refits, the
# curvature, the L1 loss's own minimum and its cluster-robust width, its minima under other range /
# azimuth weights, and rep+ray all agree on the biased pitch (the error is common to every target),
# so only a comparison against the truth measures it.
# energy: x, the smallest term for which the tuned median of |error| / sqrt(std^2 + s^2) is at most
# 0.711, the median of |t_7| that a right 8-group jackknife gives (0.21 cm; rep's rms rule gives 0,
# set by half_stops' 1 cm stds). Why x: a bias shared by the targets, which no refit sees: the stand
# inside the beam shortens the ranges of the targets off the beam (BENCHMARKS.md "Where the -0.5 cm
# range bias comes from"), mean x error -0.15 cm on paper, -0.25 beam_gaussian, +0.51 flat_targets;
# the robust jackknife's median |error| / sigma in x was 0.79 and its 95 % coverage 21/24 there.
# The other axes' tuned medians are under 0.711: no term. The other paper losses get none (not measured).
SYSTEMATIC_STD: dict[str, tuple[float, ...]] = {"rep": (0.0, 1.45, 0.0, 0.0012, 0.0, 0.0),
                                                "energy": (0.0, 0.0, 0.0, 0.002, 0.0, 0.0)}
# rep's stated std also takes, per problem, how far its estimate moves when the off-beam ranges and
# azimuths are the stands' (radcal.calib.stand_bias), on the axes given here (BENCHMARKS.md "rep's
# systematic term from the stands"). Why a term from the data on top of the constant: with the
# stands' scatterers switched off rep's pitch error halved (1.7-2.6 -> 0.8-1.1 deg) and seed 1's roll
# miss vanished (2.0 -> 0.4 deg), so the stands are a per-problem part of the bias, and the only
# data-driven one; what remains (~0.9 deg pitch without stands) is the constant's. Roll and pitch
# only: on the tuned problems the term on x or z made them 2x too wide (medians 0.37, 0.47).
STAND_TERM_AXES: dict[str, tuple[float, ...]] = {"rep": (1.0, 1.0, 0.0, 0.0, 0.0, 0.0)}


def systematic_std(loss: str, stand_shift: np.ndarray | list[float] | None = None) -> np.ndarray:
    """(6,) the systematic std added to `loss`'s stated one: SYSTEMATIC_STD, and in quadrature the
    stand term |stand_shift| on STAND_TERM_AXES where the loss has one and the shift is known."""
    s = np.asarray(SYSTEMATIC_STD.get(loss, (0.0,) * 6), dtype=float)
    axes = STAND_TERM_AXES.get(loss)
    if axes is None or stand_shift is None:
        return s
    return np.hypot(s, np.abs(np.asarray(stand_shift, dtype=float)) * np.asarray(axes))


def with_systematic(unc: Uncertainty, systematic_std: np.ndarray | tuple[float, ...]) -> Uncertainty:
    """unc with a systematic std added in quadrature, axis by axis: to the std, to the covariance's
    diagonal, and (at the normal's 1.96) to the 95 % half-width."""
    s = np.asarray(systematic_std, dtype=float)
    if not np.any(s > 0):
        return unc
    est = (np.asarray(unc.ci95_low) + np.asarray(unc.ci95_high)) / 2.0
    half = np.sqrt(((np.asarray(unc.ci95_high) - np.asarray(unc.ci95_low)) / 2.0) ** 2 + (_Z95 * s) ** 2)
    cov = None if unc.covariance is None else np.asarray(unc.covariance) + np.diag(s**2)
    return dataclasses.replace(unc, std=np.sqrt(np.asarray(unc.std) ** 2 + s**2), ci95_low=est - half,
                               ci95_high=est + half, covariance=cov)


HAMPEL_CUT = 3.0  # a replicate beyond this many robust std of the median is an outlier (Hampel's identifier)


@functools.lru_cache(maxsize=16)
def mad_to_std(groups: int) -> float:
    """b = 1 / E[MAD] of `groups` normal values, so that b * MAD estimates their std (1.67 for 8;
    1.4826 only for many). Seeded simulation, exact to ~0.2 %."""
    x = np.random.default_rng(0).standard_normal((200_000, groups))
    return 1.0 / float(np.median(np.abs(x - np.median(x, axis=1, keepdims=True)), axis=1).mean())


def _kept_spread(d: np.ndarray) -> tuple[float, int]:
    """(std, replicates kept) of one parameter's jackknife without its Hampel outliers."""
    G = len(d)
    med = np.median(d)
    scale = mad_to_std(G) * np.median(np.abs(d - med))
    kept = d[np.abs(d - med) <= HAMPEL_CUT * scale] if scale > 0 else d  # no MAD (refits agree): keep all
    return float(np.sqrt((G - 1) / len(kept) * ((kept - kept.mean()) ** 2).sum())), len(kept)


def robust_jackknife(jk: Uncertainty, deviations: np.ndarray, curvature: Uncertainty | None,
                     flagged: tuple[str, ...]) -> Uncertainty:
    """The jackknife without its outlying replicates, for the configurations with a solver of their
    own (energy). Why: energy's refits are not smooth in the data (a refit falls back to reprojection,
    drops outliers or lands in another minimum), and one such replicate set the plain jackknife's
    spread: its held-out medians of |error| / sigma were 0.28 (roll) and 0.34 (z), 2-3x too cautious.
    Per parameter, a replicate beyond HAMPEL_CUT robust std (b * MAD) of the median is dropped and the
    jackknife formula taken over the rest, (G - 1) / G' * sum (d - mean)^2 (the plain one when none is
    dropped), with Student's t at G' - 1 dof. A flagged parameter is the exception: there the jumping
    replicate IS the evidence of the weakness, and a bias shared by every target (flat targets: pitch
    at the beam's peak) moves no refit, so its 95 % interval is the widest of this one, the plain
    jackknife's and the fit's curvature (energy's made honest with the energy/reprojection
    disagreement: honest_covariance). std stays this spread; only the interval is widened."""
    d = np.asarray(deviations, dtype=float)
    spread = [_kept_spread(d[:, i]) for i in range(d.shape[1])]
    std = np.array([sd for sd, _ in spread])
    half = np.array([_t975(n - 1) for _, n in spread]) * std
    est = (np.asarray(jk.ci95_low) + np.asarray(jk.ci95_high)) / 2.0
    half_j = (np.asarray(jk.ci95_high) - np.asarray(jk.ci95_low)) / 2.0
    weak = np.array([n in flagged for n in PARAMETER_NAMES])
    half_c = np.zeros(6)
    if curvature is not None:
        half_c = (np.asarray(curvature.ci95_high) - np.asarray(curvature.ci95_low)) / 2.0
        half_c = np.where(np.isfinite(half_c), half_c, np.inf)  # an unbounded curvature: no interval at all
    half = np.where(weak, np.maximum.reduce([half, half_j, half_c]), half)
    ratio = std / np.maximum(np.asarray(jk.std, dtype=float), 1e-300)
    cov = None if jk.covariance is None else np.asarray(jk.covariance) * ratio[:, None] * ratio[None, :]
    return dataclasses.replace(jk, std=std, ci95_low=est - half, ci95_high=est + half, covariance=cov,
                               source="jackknife")


def with_robust_uncertainty(problem: CalibrationProblem, config: CalibConfig, result: CalibrationResult,
                            groups: int = JACKKNIFE_GROUPS) -> CalibrationResult:
    """result with the jackknife as its primary uncertainty, the curvature kept in
    extras["uncertainties"]; unchanged (curvature primary) when there are too few targets."""
    config = config.model_copy(update={"loss": result.loss})
    if result.loss == "energy":  # a given elevation pattern the result refused: refit what it returned
        from radcal.calib.energy.given_pattern import config_for_result

        config = config_for_result(config, result.extras)
    d = jackknife_deviations(problem, config, result, groups)
    unc = None if d is None else jackknife_uncertainty(problem, config, result, groups, deviations=d)
    if unc is None or d is None:
        return result
    plain_std = np.asarray(unc.std, dtype=float)  # the spread that raised the jackknife's flags
    if at_least_curvature_applies(result.loss):
        unc = at_least_curvature(unc, result.uncertainty)
    else:  # the flags as below: the plain jackknife's and the fit's
        fit_flags = tuple(result.uncertainty.poorly_constrained) if result.uncertainty is not None else ()
        unc = robust_jackknife(unc, d, result.uncertainty, tuple(unc.poorly_constrained) + fit_flags)
    extras = dict(result.extras)
    stand_shift = None
    if result.loss in STAND_TERM_AXES:
        from radcal.calib.stand_bias import stand_bias_shift

        stand_shift = stand_bias_shift(problem, config, result)
        extras["stand_bias_shift"] = None if stand_shift is None else [float(v) for v in stand_shift]
    systematic = systematic_std(result.loss, stand_shift)
    if np.any(systematic > 0):
        from radcal.calib.uncertainty import weak_parameters

        unc = with_systematic(unc, systematic)
        # an axis the systematic term made weak is flagged (the verdict calls it poor)
        widened = {n for n, s in zip(PARAMETER_NAMES, systematic) if s > 0}
        weak = set(unc.poorly_constrained) | (set(weak_parameters(np.asarray(unc.std), config)) & widened)
        unc = dataclasses.replace(unc, poorly_constrained=tuple(n for n in PARAMETER_NAMES if n in weak))
    # the flags' warnings quote the std that result.json and the table state (energy: the robust
    # jackknife's, not the plain one's; with the systematic term where there is one)
    stated_std = np.asarray(unc.std, dtype=float)
    extras["uncertainties"] = {**extras.get("uncertainties", {}), "jackknife": unc}
    # a parameter the fit itself flagged stays flagged (an energy fit that fell back flags roll, pitch
    # and z whatever the spread says): the jackknife may only add flags, never clear one
    fit_flags = tuple(result.uncertainty.poorly_constrained) if result.uncertainty is not None else ()
    jk_flagged = [n for n in PARAMETER_NAMES if n in unc.poorly_constrained]  # warned with the jackknife's std
    unc = dataclasses.replace(unc, poorly_constrained=tuple(n for n in PARAMETER_NAMES if n in jk_flagged or n in fit_flags))
    warnings = [w for w in result.warnings
                if not any(w.startswith(f"{n} is barely constrained by the data (curvature std") for n in jk_flagged)]
    warnings += [_flag_warning(result.loss, n, stated_std, plain_std, systematic) for n in jk_flagged]
    return dataclasses.replace(result, uncertainty=unc, warnings=tuple(warnings), extras=extras)


def _flag_warning(loss: str, name: str, stated_std: np.ndarray, plain_std: np.ndarray, systematic: np.ndarray) -> str:
    """The warning of a parameter the jackknife flagged. It quotes the std that the result states;
    where the robust jackknife set refits aside (energy) and the plain spread that raised the flag is
    wider, that one too, so that a stated std under the threshold does not read as a contradiction."""
    i = PARAMETER_NAMES.index(name)
    unit = "deg" if i < 3 else "m"
    with_systematic_text = f", with {loss} systematic error" if systematic[i] > 0 else ""
    plain = f"; {plain_std[i]:.3g} {unit} with the outlying refits" if f"{plain_std[i]:.3g}" != f"{stated_std[i]:.3g}" \
        and plain_std[i] > stated_std[i] else ""
    return f"{name} is barely constrained by the data (jackknife std {stated_std[i]:.3g} {unit}{with_systematic_text}{plain})"
