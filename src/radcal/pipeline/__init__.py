"""The pipeline: dataset -> stops -> map -> targets -> radar (problem) -> calibrate -> evaluate.

Each stage (radcal.pipeline.table) computes its artefacts from those before it
(radcal.pipeline.stages) and saves them in the run folder (radcal.io.run_artefacts; a stage's
`stage.json` is written last and marks it complete); they can be loaded back, so a run resumes at
the first stage that is missing or whose configuration (or an upstream one) changed, and
`--from STAGE` re-runs from there. Library code: no printing; a `progress(stage, text)` callback
reports what is going on. The run folder's layout is in docs/formats.md.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from radcal.config import RunConfig, read_yaml, validate_config
from radcal.errors import OutputExistsError, PipelineError
from radcal.io.outputs import (
    MANIFEST,
    check_outside_inputs,
    check_writable,
    flush_manifests,
    prepare_output_dir,
    record_dir,
)
from radcal.io.run_artefacts import (  # noqa: F401  (load_*: the run folder's readers, also from here)
    RUN_YAML,
    STAGE_FILE,
    load_maps,
    load_stops,
    load_targets,
    read_stage_file,
    run_dataset,
    stage_config_hash,
    write_run_yaml,
    write_stage_file,
)
from radcal.pipeline.stages import (  # noqa: F401  (the stages' computations, also from here)
    Progress,
    noop,
    stage_calibrate,
    stage_evaluate,
    stage_map,
    stage_radar,
    stage_stops,
    stage_targets,
    unseen_targets,
)
from radcal.pipeline.table import STAGE_NAMES, Stage, StageContext, config_hash
from radcal.pipeline.table import STAGES as STAGE_TABLE
from radcal.types import PipelineResult, RadarStageResult, StageSummary  # noqa: F401

STAGES: tuple[str, ...] = STAGE_NAMES
OnStage = Callable[[str, str], None]


def run_pipeline(
    dataset_root: str | Path,
    run_dir: str | Path,
    config: RunConfig | None = None,
    *,
    from_stage: str | None = None,
    to_stage: str | None = None,
    force: bool = False,
    progress: Progress | None = None,
    on_stage: OnStage | None = None,
) -> PipelineResult:
    """Run the stages from the first missing (or `from_stage`) up to `to_stage` (default: all).

    on_stage(stage, "start" | "loaded" | "done") is called around every stage.
    """
    from radcal.io.dataset import open_dataset

    config = config or RunConfig()
    on_stage = on_stage or (lambda stage, what: None)
    _check_stage_names(from_stage, to_stage)
    run_dir, dataset_root = Path(run_dir), Path(dataset_root)
    check_outside_inputs(run_dir, {"dataset": dataset_root})  # before anything is read or removed
    check_writable(run_dir, "run folder")
    dataset = open_dataset(dataset_root)
    prepare_run_dir(run_dir, dataset_root, config, force)
    ctx = StageContext(dataset, run_dir, config, progress or noop)
    res = PipelineResult(run_dir, [], [], {}, [])
    # --force recomputes every stage: a folder without a manifest keeps its old stage files
    first_forced = 0 if force else STAGES.index(from_stage) if from_stage else len(STAGES)
    last = STAGES.index(to_stage) if to_stage else len(STAGES) - 1
    stale = False  # once a stage runs, every later stage runs too
    for k, stage in enumerate(STAGE_TABLE[: last + 1]):
        if not stale and k < first_forced and _is_current(ctx, stage):
            on_stage(stage.name, "loaded")
            _load_stage(ctx, stage, res)
            continue
        stale = True
        on_stage(stage.name, "start")
        _run_stage(ctx, stage, res)
        on_stage(stage.name, "done")
    res.result = ctx.artefacts.get("calibrate")
    res.report = ctx.artefacts.get("evaluate")
    return res


def _check_stage_names(from_stage: str | None, to_stage: str | None) -> None:
    for name, value in (("--from", from_stage), ("--to", to_stage)):
        if value is not None and value not in STAGES:
            raise PipelineError(f"{name} {value}: no such stage (stages: {', '.join(STAGES)})")


def _is_current(ctx: StageContext, stage: Stage) -> bool:
    """Whether the stage finished in the run folder with the config sections it depends on unchanged."""
    return stage_config_hash(ctx.folder(stage.name)) == config_hash(ctx.config, stage.name)


def _load_stage(ctx: StageContext, stage: Stage, res: PipelineResult) -> None:
    folder = ctx.folder(stage.name)
    ctx.artefacts[stage.name] = stage.load(folder)
    res.loaded.append(stage.name)
    res.summaries[stage.name] = stage.summary_type.from_json(read_stage_file(folder))


def _run_stage(ctx: StageContext, stage: Stage, res: PipelineResult) -> None:
    """Compute, save and summarise one stage; its stage.json goes last (it marks the stage complete)."""
    folder = ctx.folder(stage.name)
    t0 = time.perf_counter()
    (folder / STAGE_FILE).unlink(missing_ok=True)
    _remove_temporaries(folder)
    folder.mkdir(parents=True, exist_ok=True)
    record_dir(folder)
    ctx.artefacts[stage.name] = artefact = stage.save(ctx, stage.run(ctx))
    summary = stage.summary(ctx, artefact)
    summary.elapsed_s = round(time.perf_counter() - t0, 3)
    write_stage_file(folder, {**summary.to_json(), "stage": stage.name, "config_hash": config_hash(ctx.config, stage.name),
                              "elapsed_s": summary.elapsed_s})  # fmt: skip
    res.summaries[stage.name] = summary
    res.warnings += summary.stage_warnings
    res.ran.append(stage.name)
    flush_manifests()  # a finished stage is on the run folder's manifest even if the run is killed next


def _remove_temporaries(folder: Path) -> None:
    """Temporary files of radcal.io.atomic that a killed run left in a stage folder (never renamed
    into place, so never an artefact): removed before the stage runs again."""
    if folder.is_dir():
        for tmp in folder.glob(".*.tmp"):
            tmp.unlink(missing_ok=True)


def prepare_run_dir(run_dir: Path, dataset_root: Path, config: RunConfig, force: bool) -> None:
    """A new run folder, or the same dataset's earlier run (resumed); any other folder is refused.
    With force, what radcal wrote there goes (radcal.io.outputs), the user's files stay."""
    inputs = {"dataset": dataset_root}
    check_outside_inputs(run_dir, inputs)
    check_writable(run_dir, "run folder")
    resume = False
    if not force and run_dir.is_dir() and any(p.name != MANIFEST for p in run_dir.iterdir()):
        if not (run_dir / RUN_YAML).is_file():
            raise OutputExistsError("folder holds files but no run.yaml: not a radcal run; pass --force to replace it", run_dir)
        if Path(str(run_dataset(run_dir) or "")).resolve() != dataset_root.resolve():
            raise OutputExistsError(f"this run folder belongs to dataset {run_dataset(run_dir)}; pass --force to replace it", run_dir)
        resume = True
    prepare_output_dir(run_dir, force, "run folder", inputs=inputs, resume=resume)
    write_run_yaml(run_dir, dataset_root, config.model_dump(mode="json"))


def load_run_config(path: str | Path) -> RunConfig:
    """A RunConfig from a YAML file (unknown keys are errors naming the file)."""
    return validate_config(RunConfig, read_yaml(path), path)

