"""What the peak energies can give at best under the held-out physics, and which term of the
`energy` model costs z (issue 17).

    .venv/bin/python benchmarks/bench_energy_oracle.py [--variants dev] [--seeds 3] [--first-seed 100]
        [--configs learnt,oracle,beam,rcs,ground,gains,oracle-beam,oracle-rcs] [--out FILE]

Per problem (radcal.sim.simulate_problem, the same as bench_accuracy's), the extrinsic is fitted
by robust least squares (Cauchy on range/azimuth and on the peak energies, at the scales of the
energy configuration, its noise levels re-estimated by MAD between two passes) on the same
observations and the same peaks (radcal.calib.energy.peaks.extract_peaks), with a received-power
model assembled from four terms, each either the simulator's truth or the energy model's learnt
version:

- beam: the true elevation pattern (radcal.antenna.pattern_gain of the variant), or the energy
  model's learnt spline with its floor and priors;
- rcs: the reflector's true scattering amplitude for each view (radcal.sim.rcs_po through
  radcal.sim.target_returns, the view's elevation included, from the measured target pose), or
  the learnt Fourier series in aspect azimuth;
- ground: the true two-ray paths (direct and ground bounces, Fresnel coefficient, retro beam
  factor, summed coherently; the ground plane known in the lidar frame), or the direct path only;
- gains: the true per-reflector gain offsets and one global level, or a learnt amplitude per
  reflector.

`learnt` is all four learnt (a transcription of the energy model, checked against fit_energy's
error on the same problem, `energy` in the output); `oracle` is all four true, the best the data
can give; `beam`, `rcs+gains`, ... turn those terms true from `learnt`; `oracle-X` turns X back
to learnt from `oracle`. Every fit starts from the energy fit's reprojection stage (`@truth`
appended: from the true extrinsic, which tells a local minimum from the model's own optimum). The
oracle's Gauss-Newton std at the truth (non-robust, its own MAD noise levels) and the
Cramer-Rao bound of the energy model (radcal.calib.crb, learnt and known beam) are reported
beside. Target poses are the problem's (measured, with the lidar fit's noise). Prints one JSON
object; one process, one thread.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from types import SimpleNamespace

import numpy as np

from _common import machine_info

sys.path.insert(0, os.path.dirname(__file__))
from bench_accuracy import DEV_VARIANTS, VARIANTS, _error, _params  # noqa: E402

TERMS = ("beam", "rcs", "ground", "gains")


def config_terms(name: str) -> tuple[set[str], bool]:
    """The true terms of a configuration name ("learnt", "oracle", "beam+rcs", "oracle-ground",
    any of them with "@truth": started from the true extrinsic) and whether it starts at the truth."""
    base, at_truth = name.removesuffix("@truth"), name.endswith("@truth")
    if base == "learnt":
        return set(), at_truth
    if base.startswith("oracle"):
        return set(TERMS) - set(base.removeprefix("oracle").split("-")[1:]), at_truth
    terms = set(base.split("+"))
    if not terms <= set(TERMS):
        raise SystemExit(f"unknown configuration {name!r}: terms are {', '.join(TERMS)}")
    return terms, at_truth
MIRROR = np.array([1.0, 1.0, -1.0])


def scene_truth(cfg, seed: int) -> dict:
    """scene name -> (Scene, [T_scene_lidar per stop]) as simulate_problem built them."""
    from radcal.sim.generate import _rngs, scene_names
    from radcal.sim.scene import build_scene

    out = {}
    for k, name in enumerate(scene_names(cfg)):
        scene = build_scene(cfg, name, _rngs(seed, k, 6)[0])
        stops = [scene.trajectory.T_scene_lidar(np.array([s + 0.1]))[0] for s, _e in scene.trajectory.stops_s]
        out[name] = (scene, stops)
    return out


class PowerModel:
    """Predicted peak power (dB) of every usable observation for theta = (extrinsic 6, energy
    layout's nuisance, global level), with `true` the terms taken from the simulator."""

    def __init__(self, problem, cfg, truth: dict, peaks, layout, energy_cfg, aspect: np.ndarray, true: set[str]):
        import torch

        from radcal.calib.energy.model import EnergyData, EnergyModel
        from radcal.sim.target_returns import target_gain_offsets_db

        self.true, self.spec, self.layout = true, cfg.radar, layout
        self.v = np.flatnonzero(peaks.valid)
        self.y, self.N, self.group = peaks.peak_db[self.v], peaks.noise_db[self.v], peaks.group[self.v]
        self.sim = SimpleNamespace(spec=cfg.radar, scene=SimpleNamespace(circumradius_m=problem.circumradius_m),
                                   wavelength_m=299_792_458.0 / cfg.radar.frequency_hz)
        T_sl = np.array([truth[s][1][i] for s, i in zip(problem.scene, problem.stop)])[self.v]
        T_lt = problem.T_lidar_target[self.v]
        self.T_scene_lidar = T_sl
        self.c = np.einsum("kij,kj->ki", T_sl[:, :3, :3], T_lt[:, :3, 3]) + T_sl[:, :3, 3]
        self.R_target = T_sl[:, :3, :3] @ T_lt[:, :3, :3]
        self.gain_db = np.array([target_gain_offsets_db(truth[s][0].T_scene_target, cfg.radar.target_gain_spread_db)[t]
                                 for s, t in zip(np.asarray(problem.scene)[self.v], problem.target[self.v])])
        m = np.arange(1, layout.rcs_order + 1)
        a = aspect[self.v]
        self.rcs_features = np.concatenate([np.cos(a[:, None] * m), np.sin(a[:, None] * m)], 1)
        f64 = torch.float64
        K = problem.num_observations
        dummy = EnergyData(torch.zeros(K, 3, dtype=f64), torch.ones(K, dtype=f64), torch.zeros(K, dtype=f64),
                           torch.zeros(K, dtype=f64), torch.zeros(K, dtype=f64), torch.as_tensor(self.v),
                           torch.as_tensor(peaks.group), torch.as_tensor(aspect, dtype=f64), problem.circumradius_m,
                           problem.elevation_beamwidth_deg / 2.0)
        self.em = EnergyModel(layout, dummy, energy_cfg)  # its beam() and _priors(): the learnt terms as fitted
        self._cache: tuple[bytes, list] | None = None

    def _legs(self, theta6: np.ndarray) -> list:
        """Per path: (one-way elevations out/back (rad), ranges, scattering amplitude S, Fresnel factor)."""
        from radcal.calib.energy.solver import transform_of
        from radcal.geometry import invert_transform
        from radcal.sim.target_returns import _amplitude, fresnel_reflection

        key = theta6.tobytes()
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1]
        T_sr = self.T_scene_lidar @ invert_transform(transform_of(theta6))
        o, R = T_sr[:, :3, 3], T_sr[:, :3, :3]

        def leg(x):
            d = x - o
            p = np.einsum("kji,kj->ki", R, d)
            r = np.linalg.norm(p, axis=1)
            return {"range": r, "el": np.arcsin(np.clip(p[:, 2] / r, -1, 1)), "to_radar": -d / r[:, None]}

        direct = leg(self.c)
        legs = [(direct, direct["to_radar"], 1.0)]
        if "ground" in self.true and self.spec.ground.kind == "two_ray":
            image = leg(self.c * MIRROR)
            grazing = np.arcsin(np.clip((o[:, 2] + self.c[:, 2]) / image["range"], 0.0, 1.0))
            legs.append((image, image["to_radar"] * MIRROR,
                         fresnel_reflection(grazing, self.spec.ground, self.spec.polarisation, self.sim.wavelength_m)))
        paths = []
        for lo, uo, go in legs:
            for lb, ub, gb in legs:
                if "rcs" in self.true:
                    S = _amplitude(self.sim, self.R_target, R[:, :, 2], uo, ub)
                else:  # the learnt RCS's sign and retro factor (as the home model's)
                    from radcal.sim.rcs_po import retro_beam_factor

                    bis = np.arccos(np.clip(np.einsum("ni,ni->n", uo, ub), -1.0, 1.0))
                    area = np.full(len(bis), self.sim.scene.circumradius_m ** 2 / np.sqrt(3.0))
                    S = -retro_beam_factor(bis, area, self.sim.wavelength_m)
                paths.append((lo["el"], lb["el"], lo["range"], lb["range"], S, go * gb))
        self._cache = (key, paths)
        return paths

    def predict_db(self, theta: np.ndarray, noise: bool = True) -> np.ndarray:
        from radcal.antenna import pattern_gain

        sl = self.layout.slices()
        from radcal.sim.radar_signal import range_psf

        field = np.zeros(len(self.v), dtype=complex)
        lam = self.sim.wavelength_m
        paths = self._legs(theta[:6])
        r_direct = paths[0][2]
        native_res_m = 299_792_458.0 / (2.0 * self.spec.sweep_bandwidth_hz)
        for el_o, el_b, r_o, r_b, S, gam in paths:
            # a ground path comes back longer: the range response at the direct path's peak
            gam = gam * range_psf(((r_o + r_b) / 2.0 - r_direct) / native_res_m, self.spec.window)
            if "beam" in self.true:
                g = np.sqrt(pattern_gain(self.spec.elevation_pattern, el_o) * pattern_gain(self.spec.elevation_pattern, el_b))
            else:  # the learnt two-way pattern, half of it per leg
                G_o = self.em.beam(theta, np.degrees(el_o), True)[0]
                G_b = G_o if el_b is el_o else self.em.beam(theta, np.degrees(el_b), True)[0]
                g = 10.0 ** ((G_o + G_b) / 40.0)
            field += g * S * gam / (r_o * r_b) * np.exp(2j * np.pi * (r_o + r_b) / lam)
        s = 10.0 * np.log10(np.maximum(np.abs(field) ** 2, 1e-300))
        if "rcs" not in self.true:
            s = s + self.rcs_features @ theta[sl["rcs"]]
        s = s + (theta[-1] + self.gain_db if "gains" in self.true else theta[sl["amplitude"]][self.group])
        if not noise:
            return s
        return np.logaddexp(s * math.log(10) / 10, self.N * math.log(10) / 10) / (math.log(10) / 10)

    def init_level(self, theta: np.ndarray) -> np.ndarray:
        """theta with the global level (true gains) or each reflector's amplitude at the median of
        the peaks well over the noise less the prediction."""
        theta = theta.copy()
        sl = self.layout.slices()
        if "gains" in self.true:
            theta[-1] = 0.0
        else:
            theta[sl["amplitude"]] = 0.0
        d = self.y - self.predict_db(theta, noise=False)
        strong = self.y > self.N + 10.0
        if "gains" in self.true:
            theta[-1] = float(np.median(d[strong]))
        else:
            for g in np.unique(self.group):
                sel = (self.group == g) & strong
                theta[sl["amplitude"].start + g] = float(np.median(d[sel if sel.any() else self.group == g]))
        return theta

    def free(self) -> np.ndarray:
        sl = self.layout.slices()
        f = np.zeros(self.layout.size + 1, dtype=bool)
        f[:6] = True
        if "gains" in self.true:
            f[-1] = True
        else:
            f[sl["amplitude"]] = np.bincount(self.group, minlength=self.layout.num_groups) > 0
        if "beam" not in self.true:
            f[sl["knots"]] = True
            f[sl["floor"]] = True
        if "rcs" not in self.true:
            f[sl["rcs"]] = True
        return f

    def priors(self, theta: np.ndarray) -> np.ndarray:
        return self.em._priors(theta[:-1])[0]


def cauchy_whiten(r: np.ndarray, c: float) -> np.ndarray:
    """Residuals whose squares sum to the Cauchy cost c^2 log(1 + (r/c)^2)."""
    return np.sign(r) * c * np.sqrt(np.log1p((r / c) ** 2))


def fit(problem, model: PowerModel, theta0: np.ndarray, sig: dict, ecfg, robust: bool = True, passes: int = 2):
    """Robust least squares of range, azimuth and peak energy; returns theta and the energy std (dB)."""
    from scipy.optimize import least_squares

    from radcal.calib.energy.solver import transform_of

    free = model.free()
    p_l = problem.T_lidar_target[:, :3, 3]
    s_e = 2.0

    def residuals(x, s_r, s_a, s_e, robust=robust):
        th = theta.copy()
        th[free] = x
        T = transform_of(th[:6])
        p = p_l @ T[:3, :3].T + T[:3, 3]
        dr = (problem.radar_range_m - np.linalg.norm(p, axis=1)) / s_r
        da = np.angle(np.exp(1j * (problem.radar_azimuth_rad - np.arctan2(p[:, 1], p[:, 0])))) / s_a
        de = (model.y - model.predict_db(th)) / s_e
        if robust:
            dr, da = cauchy_whiten(dr, ecfg.rep_robust_scale), cauchy_whiten(da, ecfg.rep_robust_scale)
            de = cauchy_whiten(de, ecfg.robust_scale)
        return np.concatenate([dr, da, de, model.priors(th)])

    theta = theta0.copy()
    s_r, s_a = sig["range_m"], math.radians(sig["azimuth_deg"])
    x_scale = np.ones(len(theta))
    x_scale[:3], x_scale[3:6] = 1e-3, 1e-2
    for _ in range(passes):
        sol = least_squares(residuals, theta[free], args=(s_r, s_a, s_e), x_scale=x_scale[free], method="trf",
                            max_nfev=200, xtol=1e-10, ftol=1e-10, gtol=1e-10)
        theta[free] = sol.x
        de = model.y - model.predict_db(theta)
        s_e = max(1.4826 * float(np.median(np.abs(de - np.median(de)))), 0.3)
    return theta, s_e, sol, residuals, free, (s_r, s_a)


def gn_std(sol_fun, x, args) -> np.ndarray:
    """Gauss-Newton std (rad, m) of the 6 extrinsic parameters (non-robust residuals at x)."""
    from scipy.optimize._numdiff import approx_derivative

    J = approx_derivative(lambda z: sol_fun(z, *args), x, method="2-point")
    cov = np.linalg.pinv(J.T @ J, rcond=1e-12)
    return np.sqrt(np.diag(cov)[:6])


def run_problem(variant: str, seed: int, configs: list[str]) -> dict:
    from radcal.calib.crb import cramer_rao_bound
    from radcal.calib.energy.fit import _layout, fit_energy, init_beam
    from radcal.calib.energy.model import make_energy_data
    from radcal.calib.energy.peaks import aspect_azimuth, extract_peaks
    from radcal.calib.energy.solver import theta_of, transform_of
    from radcal.config import CalibConfig
    from radcal.sim import make_config, simulate_problem

    t0 = time.perf_counter()
    cfg = make_config("paper", VARIANTS[variant][1](make_config("paper")))
    problem = simulate_problem(None, "paper", seed, **VARIANTS[variant][1](make_config("paper")))
    truth6 = _params(problem.T_radar_lidar_true)
    config = CalibConfig(loss="energy")
    ecfg = config.energy
    efit = fit_energy(problem, config)
    out: dict = {"variant": variant, "seed": seed, "observations": problem.num_observations,
                 "error": {"energy": _error(_params(efit.T_radar_lidar), truth6).tolist()},
                 "energy_sigma_db": {"energy": efit.sigmas.get("energy_db")}, "std": {}}
    peaks = extract_peaks(problem, ecfg)
    layout = _layout(peaks.num_groups, ecfg)
    data = make_energy_data(problem, peaks, efit.T_rep)
    theta_rep = theta_of(efit.T_rep)
    start = np.zeros(layout.size + 1)
    start[:6] = theta_rep
    start[: layout.size] = init_beam(start[: layout.size].copy(), layout, data, ecfg, float(problem.elevation_beamwidth_deg))
    aspect = aspect_azimuth(problem, efit.T_rep)
    truth = scene_truth(cfg, seed)
    for name in configs:
        terms, at_truth = config_terms(name)
        model = PowerModel(problem, cfg, truth, peaks, layout, ecfg, aspect, terms)
        th0 = start.copy()
        if at_truth:
            th0[:6] = theta_of(problem.T_radar_lidar_true)
        th0 = model.init_level(th0)
        t1 = time.perf_counter()
        theta, s_e, sol, resid, free, (s_r, s_a) = fit(problem, model, th0, efit.sigmas, ecfg)
        out["error"][name] = _error(_params(transform_of(theta[:6])), truth6).tolist()
        out["energy_sigma_db"][name] = round(s_e, 3)
        out.setdefault("time_s", {})[name] = round(time.perf_counter() - t1, 1)
        if name == configs[0] and "oracle" in name:  # its Gauss-Newton std at the truth: the bound under the true physics
            th_t = theta.copy()
            th_t[:6] = theta_of(problem.T_radar_lidar_true)
            std = gn_std(lambda z, *a, f=resid: f(z, *a, robust=False), th_t[free], (s_r, s_a, s_e))
            out["std"]["oracle_gn_at_truth"] = (std * np.array([180 / math.pi] * 3 + [1.0] * 3)).tolist()
    try:
        s = efit.sigmas
        kw = dict(sigma_range_m=s["range_m"], sigma_azimuth_rad=math.radians(s["azimuth_deg"]),
                  sigma_lidar_m=cfg.problem.target_position_noise_m, sigmas_include_lidar=True)
        if efit.theta is not None:
            for beam in ("learnt", "known"):
                out["std"][f"crb_energy_{beam}_beam"] = cramer_rao_bound(
                    problem, "energy", fit=efit, sigma_energy_db=s.get("energy_db", 1.5), beam=beam, **kw).std.tolist()
    except Exception as exc:  # the bound is context, not the measurement
        out["std"]["crb_error"] = f"{type(exc).__name__}: {exc}"
    out["total_s"] = round(time.perf_counter() - t0, 1)
    return out


def summarise(rows: list[dict]) -> dict:
    out: dict = {}
    for variant in sorted({r["variant"] for r in rows}):
        rs = [r for r in rows if r["variant"] == variant]
        names = list(rs[0]["error"])
        ent = {}
        for n in names:
            E = np.abs(np.array([r["error"][n] for r in rs if n in r["error"]])) * np.array([1, 1, 1, 100, 100, 100])
            ent[n] = {"median": np.round(np.median(E, 0), 3).tolist(), "worst": np.round(E.max(0), 3).tolist(),
                      "z_cm_per_seed": np.round(E[:, 5], 3).tolist()}
        out[variant] = ent
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--variants", default="dev")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--first-seed", type=int, default=100)
    ap.add_argument("--configs", default="learnt,oracle,beam,rcs,ground,gains")
    ap.add_argument("--out")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    variants = list(DEV_VARIANTS) if args.variants == "dev" else args.variants.split(",")
    configs = args.configs.split(",")
    info = machine_info()
    t0 = time.perf_counter()
    rows = []
    for v in variants:
        for s in range(args.first_seed, args.first_seed + args.seeds):
            rows.append(run_problem(v, s, configs))
            print(json.dumps({"done": v, "seed": s, "z_cm": {k: round(100 * e[5], 3) for k, e in rows[-1]["error"].items()}}),
                  file=sys.stderr, flush=True)
    res = {"machine": info, "wall_s": round(time.perf_counter() - t0, 1), "load_avg_end": round(os.getloadavg()[0], 1),
           "args": vars(args), "summary": summarise(rows), "rows": rows}
    text = json.dumps(res, indent=1)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text)
    print(text)


if __name__ == "__main__":
    main()
