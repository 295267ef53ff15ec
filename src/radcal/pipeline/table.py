"""The pipeline's stages as a table: per stage its name, its RunConfig section, what it computes,
how its artefacts are saved in the run folder and loaded back, and the summary of its stage.json."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from radcal.config import RunConfig
from radcal.io import run_artefacts as art
from radcal.pipeline import stages as st
from radcal.types import (
    CalibrateSummary,
    EvaluateSummary,
    MapSummary,
    RadarStageResult,
    RadarSummary,
    StageSummary,
    StopsSummary,
    TargetsSummary,
)


@dataclass
class StageContext:
    """What every stage sees: the dataset, the run folder, the config and the artefacts so far (by stage)."""

    dataset: Any  # radcal.io.dataset.Dataset
    run_dir: Path
    config: RunConfig
    progress: st.Progress = st.noop
    artefacts: dict[str, Any] = field(default_factory=dict)

    def folder(self, stage: str) -> Path:
        return self.run_dir / stage


@dataclass(frozen=True)
class Stage:
    name: str
    section: str  # its own RunConfig section; its config hash covers it and every upstream one
    run: Callable[[StageContext], Any]
    save: Callable[[StageContext, Any], Any]  # writes the artefact; returns what later stages use
    load: Callable[[Path], Any]  # the artefact back from the run folder
    summary: Callable[[StageContext, Any], StageSummary]
    summary_type: type[StageSummary]


# --- stops, map, targets -------------------------------------------------------------------------


def _save_stops(ctx: StageContext, r: dict) -> dict:
    art.save_stops(ctx.folder("stops"), r)
    return r


def _stops_summary(ctx: StageContext, r: dict) -> StopsSummary:
    # Windows without a whole scan are routine (a recording keeps only the data around its stops).
    warnings = [w for x in r.values() for w in (*x.warnings, *(j for j in x.rejected if "moved" in j))]
    return StopsSummary({s: len(x.stops) for s, x in r.items()}, {s: x.method for s, x in r.items()}, warnings)


def _save_maps(ctx: StageContext, m: dict) -> dict:
    art.save_maps(ctx.folder("map"), m)
    return m


def _map_summary(ctx: StageContext, m: dict) -> MapSummary:
    return MapSummary({s: len(x.stop_index) for s, x in m.items()}, {s: float(np.nanmedian(x.fitness)) for s, x in m.items()},
                      [w for x in m.values() for w in x.dropped])  # fmt: skip


def _save_targets(ctx: StageContext, t: dict) -> dict:
    art.save_targets(ctx.folder("targets"), t)
    return t


def _targets_summary(ctx: StageContext, t: dict) -> TargetsSummary:
    return TargetsSummary({s: len(x.targets) for s, x in t.items()}, ctx.dataset.config.targets.count,
                          [w for x in t.values() for w in x.warnings])  # fmt: skip


# --- radar (the problem), calibrate, evaluate ----------------------------------------------------


def _save_radar(ctx: StageContext, r: RadarStageResult) -> RadarStageResult:
    from radcal.io.problem import read_problem, write_problem

    write_problem(r.problem, ctx.run_dir / "problem", force=True)
    # Calibrate the problem as written, not the one in memory: the files carry T_lidar_target
    # as a quaternion and the initial guess as xyz/rpy, which read back a few ulps off, and a
    # resumed run (--from calibrate) or `radcal calibrate RUN/problem` starts from the files
    # (4e-11 m between the two calibrations otherwise, on the quick preset).
    r.problem = read_problem(ctx.run_dir / "problem")
    art.save_detections(ctx.folder("radar"), r.detections)
    return r


def _load_radar(folder: Path) -> RadarStageResult:
    from radcal.io.problem import read_problem

    return RadarStageResult(read_problem(folder.parent / "problem"), art.load_detections(folder))


def _radar_summary(ctx: StageContext, r: RadarStageResult) -> RadarSummary:
    n, k = len(r.detections), r.problem.num_observations
    warnings = [f"radar: {n - k} of {n} target sightings without a usable return"] if k < n else []
    return RadarSummary(k, n, len(r.problem.sample_energy), warnings + st.unseen_targets(r.detections))  # type: ignore[arg-type]  # the radar stage's problem has sample energy


def _save_result(ctx: StageContext, result: Any) -> Any:
    from radcal.io.result import write_result

    write_result(result, ctx.folder("calibrate"), problem_dir=ctx.run_dir / "problem")
    return result


def _load_result(folder: Path) -> Any:
    from radcal.io.result import read_results_json

    return next(iter(read_results_json(folder / "result.json").values()))


def _calibrate_summary(ctx: StageContext, result: Any) -> CalibrateSummary:
    from radcal.geometry import transform_to_xyz_rpy

    xyz, rpy = transform_to_xyz_rpy(result.T_radar_lidar)
    return CalibrateSummary(result.loss, xyz.tolist(), rpy.tolist(), list(result.warnings))


STAGES: tuple[Stage, ...] = (
    Stage("stops", "stops", lambda c: st.stage_stops(c.dataset, c.config, c.progress),
          _save_stops, art.load_stops, _stops_summary, StopsSummary),
    Stage("map", "map", lambda c: st.stage_map(c.dataset, c.artefacts["stops"], c.config, c.progress),
          _save_maps, art.load_maps, _map_summary, MapSummary),
    Stage("targets", "targets",
          lambda c: st.stage_targets(c.dataset, c.artefacts["stops"], c.artefacts["map"], c.config, c.progress),
          _save_targets, art.load_targets, _targets_summary, TargetsSummary),
    Stage("radar", "radar",
          lambda c: st.stage_radar(c.dataset, c.artefacts["stops"], c.artefacts["map"], c.artefacts["targets"], c.config, c.progress),
          _save_radar, _load_radar, _radar_summary, RadarSummary),
    Stage("calibrate", "calib", lambda c: st.stage_calibrate(c.artefacts["radar"].problem, c.config, c.progress),
          _save_result, _load_result, _calibrate_summary, CalibrateSummary),
    # The report is written by the stage itself (report.html, .csv, .json in the run folder).
    Stage("evaluate", "report", lambda c: st.stage_evaluate(c.run_dir, c.config, c.progress),
          lambda c, path: path, lambda folder: folder.parent / "report.html",
          lambda c, path: EvaluateSummary(str(path)), EvaluateSummary),
)  # fmt: skip
STAGE_NAMES: tuple[str, ...] = tuple(s.name for s in STAGES)


# the same artefacts whatever their value (radcal.pipeline.scene_pool)
RESULT_FREE_SETTINGS = (("stops", "jobs"), ("map", "jobs"), ("targets", "jobs"))


def config_hash(config: RunConfig, stage: str) -> str:
    """The hash of the config sections a stage depends on (its own and every upstream one)."""
    doc = config.model_dump(mode="json")
    upto = STAGE_NAMES.index(stage) + 1
    part = {s.section: doc[s.section] for s in STAGES[:upto]}
    for section, key in RESULT_FREE_SETTINGS:  # how a stage runs, not what it finds: a run folder stays current
        part.get(section, {}).pop(key, None)
    # calibrate runs the Monte Carlo only when the run's config names it (stage_calibrate): then its
    # settings decide the result too; unnamed, the hash stays what it was, so old runs stay current
    if upto > STAGE_NAMES.index("calibrate") and "monte_carlo" in config.model_fields_set:
        part["monte_carlo"] = doc["monte_carlo"]
    return hashlib.sha256(json.dumps(part, sort_keys=True).encode()).hexdigest()[:16]
