"""Which refused candidates the targets stage's "fewer targets" warning names, against the truth (issue 16).

    PYTHONPATH=src:benchmarks .venv/bin/python benchmarks/bench_rejection_names.py --set trihedral,three_small --seeds 2
        [--columns 1024 --beam-stride 2 --frames-per-stop 1]

Per build, seed and scene (bench_targets.run_scene: the same scenes, lidar and config), where the
stage names refused candidates because targets are missing: the lines that the ranking of session
31 (radcal.frontend.rejection.likeliest_rejections: stage reached, shortfall, points) and the one
before it (most points first) name, each with its distance to the nearest missed true target, and
the refused candidates within NEAR_M of a missed target (points, gate, stage, shortfall). Prints
one JSON line per such scene, then a summary line per build: of the scenes where a refused
candidate lies near a missed target, in how many each ranking names it.
"""

from __future__ import annotations

import argparse
import json
import re
from typing import Any

import numpy as np

import bench_targets as bt
from _common import machine_info

NEAR_M = 0.3  # a refused candidate's head centre this near a missed target's apex is that target
_CENTRE = re.compile(r"candidate at \(([^)]*)\) not fitted")


def _distance(line: str, missed: list[np.ndarray]) -> float:
    """The distance (m) of the candidate a stage line names to the nearest missed true target."""
    m = _CENTRE.search(line)
    assert m is not None
    xyz = np.array([float(v) for v in m[1].split(",")])
    return round(float(min(np.linalg.norm(xyz - c) for c in missed)), 2)


def main() -> None:
    import radcal.frontend.targets as targets
    from radcal.frontend.rejection import likeliest_rejections
    from radcal.sim.presets import make_config

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    bt.add_reduced_scene_args(ap)
    args = ap.parse_args()
    seen: list[tuple[list[Any], int]] = []

    def spy(rejected: list[Any], missing: int) -> list[str]:  # what the stage ranks, kept for the old ranking
        seen.append((list(rejected), missing))
        return likeliest_rejections(rejected, missing)

    targets.likeliest_rejections = spy  # type: ignore[assignment]
    print(json.dumps({"benchmark": "rejection_names", **vars(args), "machine": machine_info()}), flush=True)
    for name in args.set.split(","):
        overrides = json.loads(json.dumps(bt.BUILDS[name][1]))
        overrides.setdefault("lidar", {}).update({"columns": args.columns, "beam_stride": args.beam_stride})
        cfg = make_config("paper", overrides)
        tally = {"scenes_missing": 0, "with_refused_target": 0, "old_names_it": 0, "new_names_it": 0}
        for seed in range(args.seeds):
            for k in range(cfg.scene.scenes):
                seen.clear()
                scene, found, _, _ = bt.run_scene(cfg, f"scene_{k:02d}", seed, k, args.frames_per_stop, "both")
                truth = [T[:3, 3] for T in scene.T_scene_target]
                fits = [t.T_scene_target[:3, 3] for t in found.targets]
                missed = [c for c in truth if not fits or min(np.linalg.norm(f - c) for f in fits) >= bt.MATCH_M]
                if not missed:
                    continue
                tally["scenes_missing"] += 1
                if not seen:
                    print(json.dumps({"build": name, "seed": seed, "scene": k, "missed": len(missed), "note": "no warning names a candidate"}))
                    continue
                rejected, missing = seen[0]
                old = [r[2] for r in sorted(rejected, key=lambda r: -r[0])[:missing]]  # the ranking before session 31
                new = likeliest_rejections(rejected, missing)[: min(missing, len(rejected))]
                near = [(n, why.gate, why.stage.name, round(why.shortfall, 2), _distance(line, missed)) for n, why, line in rejected
                        if _distance(line, missed) < NEAR_M]  # fmt: skip
                if near:
                    tally["with_refused_target"] += 1
                    tally["old_names_it"] += any(_distance(line, missed) < NEAR_M for line in old)
                    tally["new_names_it"] += any(_distance(line, missed) < NEAR_M for line in new)
                print(json.dumps({"build": name, "seed": seed, "scene": k, "missing": missing, "missed": len(missed),
                                  "refused": len(rejected), "old": [(line, _distance(line, missed)) for line in old],
                                  "new": [(line, _distance(line, missed)) for line in new],
                                  "refused_near_missed (points, gate, stage, shortfall, m)": near}), flush=True)  # fmt: skip
        print(json.dumps({"build": name, "set": bt.BUILDS[name][0], **tally}), flush=True)


if __name__ == "__main__":
    main()
