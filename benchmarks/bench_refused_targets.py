"""The true targets the targets stage misses, and whether the gate that refused each was right (issue 16).

    PYTHONPATH=src:benchmarks OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_refused_targets.py \
        --set trihedral,three_small --seeds 2 [--columns 1024 --beam-stride 2 --frames-per-stop 1] \
        [--only '{"trihedral": [[1, 3]]}']

Per build, seed and scene (bench_targets.run_scene: the same scenes, lidar and config; no template
pass, which refits only kept targets), for every true target not found: the candidate fitted
nearest it (within NEAR_M), the gate that refused it and its figure, and the poses both fits gave
(the declared model's ray refit and the plate fit) with their stated apex standard error against
their actual centre error; "no candidate" where none reached the fit. Its points, the stops they
came from, their median range. One JSON line per missed target, then one summary line per build:
found, refused by the apex gate alone (their errors over 1 cm), never a candidate. `--only`: the
(seed, scene) pairs to run per build (e.g. a reduced run's misses, rerun at full resolution).
"""

from __future__ import annotations

import argparse
import json
from typing import Any

import numpy as np

import bench_targets as bt
from _common import machine_info

NEAR_M = 0.5  # a fitted candidate whose points' median lies this near a missed target's apex is that target


def main() -> None:
    import radcal.frontend.fit_choice as fit_choice
    import radcal.frontend.targets as targets
    from radcal.frontend.plate_fit import apex_sigma_m
    from radcal.frontend.rejection import GateFailure
    from radcal.sim.presets import make_config

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    bt.add_reduced_scene_args(ap)
    ap.add_argument("--only", default="", help='JSON {build: [[seed, scene], ...]}: only those scenes')
    args = ap.parse_args()
    only = json.loads(args.only) if args.only else None
    seen: list[dict[str, Any]] = []  # per fit_candidate call: its points, origins, both fits and the answer
    call: dict[str, Any] = {}
    ray_polish, fit_plates, fit_candidate = fit_choice.ray_polish, fit_choice.fit_plates, targets.fit_candidate

    def spy_ray(*a: Any, **k: Any) -> Any:
        call["ray"] = ray_polish(*a, **k)
        return call["ray"]

    def spy_plates(*a: Any, **k: Any) -> Any:
        call["plates"] = fit_plates(*a, **k)
        return call["plates"]

    def spy_candidate(pts: np.ndarray, origins: np.ndarray, *a: Any, **k: Any) -> Any:
        call.clear()
        out = fit_candidate(pts, origins, *a, **k)
        seen.append({**call, "pts": pts, "origins": origins, "out": out})
        return out

    fit_choice.ray_polish, fit_choice.fit_plates, targets.fit_candidate = spy_ray, spy_plates, spy_candidate  # type: ignore[assignment]
    print(json.dumps({"benchmark": "refused_targets", **vars(args), "machine": machine_info()}), flush=True)
    for name in args.set.split(","):
        overrides = json.loads(json.dumps(bt.BUILDS[name][1]))
        overrides.setdefault("lidar", {}).update({"columns": args.columns, "beam_stride": args.beam_stride})
        cfg = make_config("paper", overrides)
        tally = {"expected": 0, "found": 0, "apex_refused": 0, "apex_refused_over_1cm": 0, "other_gate": 0, "no_candidate": 0}
        for seed in range(args.seeds):
            for k in range(cfg.scene.scenes):
                if only is not None and [seed, k] not in only.get(name, []):
                    continue
                seen.clear()
                scene, found, _, _ = bt.run_scene(cfg, f"scene_{k:02d}", seed, k, args.frames_per_stop, "both")
                fits = [t.T_scene_target[:3, 3] for t in found.targets]
                for j, T in enumerate(scene.T_scene_target):
                    c = T[:3, 3]
                    tally["expected"] += 1
                    d = [float(np.linalg.norm(f - c)) for f in fits]
                    if d and min(d) < bt.MATCH_M:
                        tally["found"] += 1
                        if only is not None:  # the scenes asked for: each target's error and stated error too
                            kept = found.targets[int(np.argmin(d))]
                            print(json.dumps({"build": name, "seed": seed, "scene": k, "target": j, "verdict": "found", "fit": kept.fit,
                                              "err_mm": round(1000 * min(d), 2), "sigma_mm": round(1000 * kept.apex_sigma_m, 2),
                                              "points": kept.num_points}), flush=True)  # fmt: skip
                        continue
                    row = _missed(c, seen, apex_sigma_m, GateFailure)
                    tally[row["verdict"]] += 1
                    tally["apex_refused_over_1cm"] += row["verdict"] == "apex_refused" and row["refused_err_mm"] > 10.0
                    print(json.dumps({"build": name, "seed": seed, "scene": k, "target": j, **row}), flush=True)
        print(json.dumps({"build": name, "set": bt.BUILDS[name][0], **tally}), flush=True)


def _missed(centre: np.ndarray, seen: list[dict[str, Any]], apex_sigma_m: Any, GateFailure: type) -> dict[str, Any]:
    """What became of a missed true target (apex `centre`, scene frame): the nearest fitted candidate's
    gate, its refused pose's stated apex error against its actual one, and both fits'."""
    near = [s for s in seen if np.linalg.norm(np.median(s["pts"], axis=0) - centre) < NEAR_M]
    if not near:
        return {"verdict": "no_candidate"}
    s = min(near, key=lambda s: float(np.linalg.norm(np.median(s["pts"], axis=0) - centre)))
    out, known = s["out"], np.isfinite(s["origins"]).all(axis=1)
    row: dict[str, Any] = {"points": len(s["pts"]), "stops": len(np.unique(s["origins"][known], axis=0)),
                           "range_m": round(float(np.median(np.linalg.norm(s["pts"][known] - s["origins"][known], axis=1))), 1)}  # fmt: skip
    if not isinstance(out, GateFailure):
        return {"verdict": "other_gate", "gate": "kept but not matched (ranked out, or over MATCH_M)", **row}
    row.update({"gate": out.gate, "figure": round(out.figure, 4)})
    poses = {}
    if s.get("ray") is not None:
        r = s["ray"]
        poses["ray"] = (r.T_scene_target, r.apex_sigma_m)
        row.update({"ray_rays": r.num_rays, "range_noise_mm": round(1000 * r.range_sigma_m, 1)})
    if s.get("plates") is not None:
        poses["plates"] = (s["plates"].T_scene_target, apex_sigma_m(s["plates"]))
    for fit, (T, sigma) in poses.items():
        row[f"{fit}_err_mm"], row[f"{fit}_sigma_mm"] = round(1000 * float(np.linalg.norm(T[:3, 3] - centre)), 2), round(1000 * sigma, 2)
    # The refused pose: the one whose stated error is the gate's figure (the plate pose where `both` chose it).
    refused = min(poses, key=lambda f: abs(poses[f][1] - out.figure)) if poses else None
    row["verdict"] = "apex_refused" if out.gate == "max_apex_sigma_m" else "other_gate"
    row["refused_fit"] = refused
    row["refused_err_mm"] = row.get(f"{refused}_err_mm", float("nan"))
    return row


if __name__ == "__main__":
    main()
