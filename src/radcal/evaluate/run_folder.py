"""Gather what a report needs from a run folder: every result.json under it, the problem, ground truth.

A run folder is what `radcal run` (radcal.pipeline), `radcal calibrate` or `radcal demo` wrote.
Rather than hard-wire one layout, the loader looks for the artefacts by name (a few levels deep),
so the report works on a pipeline run, on a bare `radcal calibrate --out DIR`, and on a demo:

- ``**/result.json``: one CalibrationResult each (its ``loss`` names the configuration), or a
  mapping ``{"results": {name: result, ...}}`` of several;
- the problem (problem format v1) the results were computed on: the folder `--problem` names,
  else the one a result.json records (``problem_folder``), else a ``**/problem.yaml`` under it;
- ground truth: the problem's ``ground_truth`` entry, else a ``ground_truth.yaml`` in the run
  folder or in the dataset that a ``run.yaml``/``run.json`` names as ``dataset``.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from radcal.errors import PipelineError, RadcalError
from radcal.evaluate.report import OverlayScene, ReportInput
from radcal.io.result import matrix_from_json, read_results_json, result_from_dict  # noqa: F401  (re-exported: read there since issue 21)
from radcal.types import CalibrationProblem, CalibrationResult

MAX_DEPTH = 4


def _find(run_dir: Path, name: str) -> list[Path]:
    """Files called `name` under run_dir, at most MAX_DEPTH deep, shallowest first, hidden folders skipped."""
    found = []
    for path in run_dir.rglob(name):
        rel = path.relative_to(run_dir)
        if len(rel.parts) <= MAX_DEPTH and not any(p.startswith(".") for p in rel.parts):
            found.append(path)
    return sorted(found, key=lambda p: (len(p.relative_to(run_dir).parts), str(p)))


def recorded_problem_folders(run_dir: Path, files: Mapping[str, str]) -> list[Path]:
    """The problem folders the run's result.json files record (radcal.io.result), in order, once each."""
    from radcal.io.result import problem_folder_of

    found: list[Path] = []
    for rel in dict.fromkeys(files.values()):
        path = run_dir / rel
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError):
            continue
        folder = problem_folder_of(doc, path) if isinstance(doc, Mapping) else None
        if folder is not None and folder not in found:
            found.append(folder)
    return found


def _problem_folder(run_dir: Path, files: Mapping[str, str], problem_dir: Path | None) -> tuple[Path | None, list[str]]:
    """Which problem folder the report reads, and the notes that say so (or why there is none)."""
    if problem_dir is not None:
        if not (Path(problem_dir) / "problem.yaml").is_file():
            raise PipelineError("--problem: no problem.yaml in this folder", problem_dir)
        return Path(problem_dir), []
    notes: list[str] = []
    recorded = recorded_problem_folders(run_dir, files)
    for folder in recorded:
        if (folder / "problem.yaml").is_file():
            return folder, notes
    if recorded:
        notes.append(f"the problem folder result.json records ({recorded[0]}) is not there any more; "
                     "pass --problem DIR to `radcal report` where it moved")
    problems = _find(run_dir, "problem.yaml")
    return (problems[0].parent if problems else None), notes


def _computed_elsewhere(results: Mapping[str, CalibrationResult], problem: CalibrationProblem) -> str:
    """Why the results cannot have been computed on `problem` (their observation ids are not its), or ""."""
    ids = set(np.asarray(problem.obs_id).tolist())
    for name, res in results.items():
        missing = [i for i in np.asarray(res.obs_id).tolist() if i not in ids]
        if missing:
            return (f"{name} was computed on other observations ({len(missing)} of its {len(res.obs_id)} "
                    f"observation ids are not in this problem); figures drawn from it would be wrong")
    return ""


def load_results(run_dir: Path) -> tuple[dict[str, CalibrationResult], dict[str, str]]:
    """Every result under run_dir by configuration name.

    A name seen twice keeps the file with Monte Carlo runs, else the shallower one (a pipeline's
    calibrate/result.json beside a demo's fuller run of the same configuration).
    """
    results: dict[str, CalibrationResult] = {}
    files: dict[str, str] = {}
    for path in _find(run_dir, "result.json"):
        for name, res in read_results_json(path).items():
            if name not in results or (results[name].monte_carlo is None and res.monte_carlo is not None):
                results[name] = res
                files[name] = str(path.relative_to(run_dir))
    return results, files


def load_overlay_scene(run_dir: Path, problem: CalibrationProblem | None) -> OverlayScene | None:
    """The lidar map of the scene with the most observations, from a pipeline's map/maps.json and <scene>.npy."""
    from radcal.io.run_artefacts import MAPS_JSON, load_maps

    maps = _find(run_dir, MAPS_JSON)
    if not maps or problem is None or problem.num_observations == 0:
        return None
    folder = maps[0].parent
    try:
        scenes, counts = np.unique(np.asarray(problem.scene), return_counts=True)
        for scene in scenes[np.argsort(-counts, kind="stable")]:
            if not (folder / f"{scene}.npy").is_file():
                continue
            m = load_maps(folder, [str(scene)]).get(str(scene))
            if m is None:
                continue
            return OverlayScene(scene=str(scene), map_xyz=np.asarray(m.points, dtype=float)[:, :3],
                                T_scene_lidar={int(i): m.T_scene_lidar[k] for k, i in enumerate(m.stop_index)})
    except (RadcalError, OSError, ValueError, KeyError, TypeError) as exc:  # the overlay is a picture: draw it without the map
        import logging

        logging.getLogger(__name__).warning("%s: lidar map not usable for the overlay (%s)", maps[0], exc)
    return None


def _ground_truth_from_yaml(path: Path) -> np.ndarray | None:
    from radcal.config import read_yaml

    doc = read_yaml(path)
    if isinstance(doc, Mapping) and "T_radar_lidar" in doc:
        return matrix_from_json(doc["T_radar_lidar"], "T_radar_lidar", path)
    return None


def _dataset_of_run(run_dir: Path) -> Path | None:
    from radcal.config import read_yaml

    for name in ("run.yaml", "run.json", "manifest.yaml", "manifest.json"):
        path = run_dir / name
        if path.is_file():
            doc = json.loads(path.read_text()) if name.endswith(".json") else read_yaml(path)
            if isinstance(doc, Mapping) and doc.get("dataset"):
                ds = Path(str(doc["dataset"]))
                return ds if ds.is_absolute() else (run_dir / ds)
    return None


def load_run(run_dir: str | Path, *, title: str = "radcal calibration report", primary: str | None = None,
             problem_dir: str | Path | None = None) -> ReportInput:
    """A ReportInput from a run folder; a folder without any result.json is a PipelineError naming it.
    `problem_dir` overrides the problem folder the results record (it moved)."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise PipelineError("run folder not found", run_dir)
    results, files = load_results(run_dir)
    if not results:
        raise PipelineError("no result.json in this run folder: run `radcal calibrate` or `radcal run` first", run_dir)
    problem: CalibrationProblem | None = None
    stranger = ""
    folder, notes = _problem_folder(run_dir, files, None if problem_dir is None else Path(problem_dir))
    if folder is not None:
        from radcal.io.problem import read_problem

        problem = read_problem(folder)
        stranger = _computed_elsewhere(results, problem)
        if stranger and problem_dir is not None:
            raise PipelineError(f"--problem: {stranger}", problem_dir)
    if stranger:  # a problem found by its name, not the one these results were computed on
        notes.append(f"problem {folder} not used: {stranger}")
        problem, folder = None, None
    if problem is not None and folder is not None:
        r, f = run_dir.resolve(), folder.resolve()
        shown = f.relative_to(r) if f == r or r in f.parents else folder
        notes.append(f"problem: {shown} "
                     f"({problem.num_observations} observations, "
                     f"{0 if problem.sample_energy is None else len(problem.sample_energy)} energy samples)")
    else:
        notes.append("no problem folder in this run: figures that need the observations are not available")
    truth = None if problem is None else problem.T_radar_lidar_true
    if truth is None:
        candidates = [run_dir / "ground_truth.yaml"]
        ds = _dataset_of_run(run_dir)
        if ds is not None:
            candidates.append(ds / "ground_truth.yaml")
        for c in candidates:
            if c.is_file():
                truth = _ground_truth_from_yaml(c)
                if truth is not None:
                    notes.append(f"ground truth from {c}")
                    break
    # a run's lidar maps belong to the problem its radar stage wrote (inside it), not to one from elsewhere
    inside = folder is not None and (folder.resolve() == run_dir.resolve() or run_dir.resolve() in folder.resolve().parents)
    overlay = load_overlay_scene(run_dir, problem) if inside else None
    return ReportInput(results=results, problem=problem, T_radar_lidar_true=truth, primary=primary,
                       title=title, source=str(run_dir), notes=notes, result_files=files, overlay_scene=overlay,
                       problem_folder=folder)


def check_report_output(html_path: Path, inp: ReportInput) -> None:
    """The report's three files (html, csv, json) must not land on what the report reads: a
    result.json (`--out RUN/result.html` would replace RUN/result.json) or the problem's files."""
    from radcal.io.outputs import check_outside_inputs

    inputs = [("result", Path(inp.source) / rel) for rel in inp.result_files.values()]
    if inp.problem_folder is not None:
        inputs += [("problem file", inp.problem_folder / name) for name in ("problem.yaml", "observations.csv", "samples.csv")]
    for path in (html_path, html_path.with_suffix(".csv"), html_path.with_suffix(".json")):
        check_outside_inputs(path, inputs)

