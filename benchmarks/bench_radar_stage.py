"""The radar stage against the truth: is a target inside the beam and not occluded found? (issue 16)

    .venv/bin/python benchmarks/bench_radar_stage.py --preset paper --seed 0 [--set KEY=VALUE ...]
        [--dataset DIR] [--run DIR]

Simulates the preset with the `--set` overrides of radcal.sim (e.g. radar.rcs_model=physical_optics,
radar.artefacts.occlusion_loss_db=30; unless --dataset names the one simulated with the same
preset, seed and overrides), runs radcal.pipeline up to the radar stage, and sorts every sighting
(a stop and a target found in the map) by the truth: occluded (the simulator's own line of sight
through walls and vehicles, radcal.sim.radar_artefacts.RadarOcclusion, when occlusion is on),
outside the declared -3 dB half beam (the true target centre's elevation in the true radar frame),
or inside the beam and visible. Prints one JSON object: the counts, the share found inside the
beam (issue 16's aim: >= 95 %) and every such sighting missed, with the stage's reasons.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from _common import machine_info


def _overrides(sets: list[str]) -> dict:
    out: dict = {}
    for item in sets:
        key, _, value = item.partition("=")
        node = out
        *path, leaf = key.split(".")
        for k in path:
            node = node.setdefault(k, {})
        node[leaf] = yaml.safe_load(value)
    return out


def _visibility(preset: str, seed: int, overrides: dict):
    """(scene, origin, centre) -> bool from the simulator's scenes, or None when occlusion is off."""
    from radcal.sim import make_config
    from radcal.sim.generate import _plan_scenes
    from radcal.sim.radar_artefacts import RadarOcclusion

    cfg = make_config(preset, overrides)
    if cfg.radar.artefacts.occlusion_loss_db <= 0:
        return None
    occluders = {p.scene.name: RadarOcclusion(p.scene) for p in _plan_scenes(cfg, seed)}
    return lambda scene, origin, centre: bool(occluders[scene].visible(origin, centre[None])[0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--set", dest="sets", action="append", default=[], help="simulator KEY=VALUE (YAML value)")
    ap.add_argument("--dataset", type=Path, default=None, help="simulated with the same preset, seed and --set (simulated there when missing)")
    ap.add_argument("--run", type=Path, default=None, help="run folder (default: a temp folder, removed)")
    args = ap.parse_args()

    from radcal.config import RunConfig
    from radcal.frontend.check import FrontendErrors, check_maps_and_targets, check_sightings
    from radcal.io import run_artefacts as art
    from radcal.io.dataset import open_dataset
    from radcal.pipeline import run_pipeline

    overrides = _overrides(args.sets)
    tmp = Path(tempfile.mkdtemp(prefix="bench_radar_stage_"))
    report: dict = {"benchmark": "radar_stage", "preset": args.preset, "seed": args.seed, "overrides": overrides,
                    "machine": machine_info()}  # fmt: skip
    try:
        root = args.dataset
        if root is None or not root.exists():  # simulated into --dataset when it names a new folder (kept)
            from radcal.sim import simulate_dataset

            t0 = time.perf_counter()
            root = simulate_dataset(root or tmp / "dataset", preset=args.preset, seed=args.seed, **overrides)
            report["simulate_s"] = round(time.perf_counter() - t0, 1)
        run_dir = args.run or tmp / "run"
        if run_dir.exists():
            shutil.rmtree(run_dir)
        t0 = time.perf_counter()
        run_pipeline(root, run_dir, RunConfig(), to_stage="radar")
        report["front_end_s"] = round(time.perf_counter() - t0, 1)
        report["load_average_1min"] = os.getloadavg()[0]
        dataset = open_dataset(root)
        gt = dataset.ground_truth
        stops, targets = art.load_stops(run_dir / "stops"), art.load_targets(run_dir / "targets")
        G_of = check_maps_and_targets(stops, art.load_maps(run_dir / "map"), targets, gt, FrontendErrors())
        half_beam = np.radians(dataset.config.radar.elevation_beamwidth_deg / 2)
        check = check_sightings(art.load_detections(run_dir / "radar"), stops, targets, gt, G_of, half_beam,
                                _visibility(args.preset, args.seed, overrides))  # fmt: skip
        report["sightings"] = check.summary()
        report["missed_in_beam_visible"] = check.missed
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    json.dump(report, sys.stdout, indent=1)
    print()


if __name__ == "__main__":
    main()
