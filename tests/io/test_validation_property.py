"""Property: whatever numbers problem.yaml, observations.csv, samples.csv and dataset.yaml hold (NaN,
inf, huge, negative, zero, degrees for radians, a missing key, text), the readers return a value
or raise a RadcalError of one line, and `radcal calibrate` / `radcal run` give a result or one line
with exit 2, never a traceback (issue 19). Seeded (derandomize) and small, so it stays fast."""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "calib"))
from problem_factory import edit_csv_cell, make_problem  # noqa: E402

from radcal.errors import RadcalError
from radcal.io.problem import read_problem, write_problem

EXAMPLES = int(os.environ.get("RADCAL_PROPERTY_EXAMPLES", "60"))  # more for a deeper search, e.g. 400
READERS = settings(max_examples=EXAMPLES, deadline=None, derandomize=True,
                   suppress_health_check=[HealthCheck.function_scoped_fixture])
CLI = settings(max_examples=max(6, EXAMPLES // 10), deadline=None, derandomize=True,
               suppress_health_check=[HealthCheck.function_scoped_fixture])

MISSING = "<missing>"
NUMBERS = st.one_of(
    st.sampled_from([math.nan, math.inf, -math.inf, 1e300, -1e300, 1e9, -1e9, -1.0, 0.0, -0.0, 1e-300,
                     180.0, -180.0, 360.0, 400.0, 5.0, 0.0438]),
    st.floats(allow_nan=True, allow_infinity=True),
)
VALUES = st.one_of(NUMBERS, st.sampled_from([MISSING, "abc", "", None, [1.0, 2.0], True]))

PROBLEM_KEYS = [
    ("format",), ("initial_guess", "xyz_m", 0), ("initial_guess", "xyz_m", 2), ("initial_guess", "rpy_deg", 1),
    ("initial_guess", "rpy_deg", 2), ("initial_guess", "xyz_m"), ("targets", "circumradius_m"),
    ("radar", "elevation_beamwidth_deg"), ("radar", "azimuth_beamwidth_deg"), ("radar", "range_resolution_m"),
    ("ground_truth", "rpy_deg", 0), ("ground_truth", "xyz_m", 1),
]
DATASET_KEYS = [
    ("format",), ("initial_guess", "xyz_m", 1), ("initial_guess", "rpy_deg", 0), ("targets", "circumradius_m"),
    ("targets", "count"), ("radar", "range_resolution_m"), ("radar", "range_offset_m"), ("radar", "encoder_size"),
    ("radar", "elevation_beamwidth_deg"), ("radar", "azimuth_beamwidth_deg"), ("radar", "num_azimuths"),
]
OBSERVATION_COLUMNS = ("lidar_x", "lidar_y", "lidar_z", "lidar_qx", "lidar_qw", "radar_range_m", "radar_azimuth_rad")
SAMPLE_COLUMNS = ("x", "y", "z", "energy")


def _set(doc: dict[str, Any], key: tuple, value: Any) -> None:
    """Set (or delete, for MISSING) doc[key[0]][key[1]]... creating nothing that is not there."""
    *parents, last = key
    block: Any = doc
    for part in parents:
        block = block[part]
    if value == MISSING and not isinstance(value, float):
        del block[last]
    else:
        block[last] = value


def _edit_yaml(path: Path, key: tuple, value: Any) -> None:
    doc = yaml.safe_load(path.read_text())
    _set(doc, key, value)
    path.write_text(yaml.safe_dump(doc, sort_keys=False))


def _cell(value: Any) -> str:
    return "" if value is None or value == MISSING else value if isinstance(value, str) else repr(value)


def _outcome(read) -> str:
    """'ok' or the one-line RadcalError; anything else (a traceback) fails the test."""
    try:
        read()
    except RadcalError as exc:
        assert "\n" not in str(exc), str(exc)
        return str(exc)
    return "ok"


@pytest.fixture(scope="module")
def problem_dir(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("prop") / "p"
    write_problem(make_problem(5, num_observations=12), folder)
    return folder


def _copy(folder: Path, to: Path) -> Path:
    import shutil

    if to.exists():
        shutil.rmtree(to)
    shutil.copytree(folder, to)
    return to


@READERS
@given(key=st.sampled_from(PROBLEM_KEYS), value=VALUES)
def test_problem_yaml_values(problem_dir, tmp_path, key, value):
    folder = _copy(problem_dir, tmp_path / "p")
    _edit_yaml(folder / "problem.yaml", key, value)
    _outcome(lambda: read_problem(folder))


@READERS
@given(column=st.sampled_from(OBSERVATION_COLUMNS), line=st.integers(2, 13), value=VALUES,
       degrees=st.booleans())
def test_observation_values(problem_dir, tmp_path, column, line, value, degrees):
    folder = _copy(problem_dir, tmp_path / "p")
    if degrees:  # every azimuth in degrees: refused at the first row outside one turn
        problem = read_problem(folder)
        write_problem(type(problem)(**{**problem.__dict__, "radar_azimuth_rad": np.degrees(problem.radar_azimuth_rad)}),
                      folder, force=True)
    edit_csv_cell(folder / "observations.csv", line, column, _cell(value))
    outcome = _outcome(lambda: read_problem(folder))
    if degrees and column != "radar_azimuth_rad":
        assert outcome != "ok"


@READERS
@given(column=st.sampled_from(SAMPLE_COLUMNS), line=st.integers(2, 40), value=VALUES)
def test_sample_values(problem_dir, tmp_path, column, line, value):
    folder = _copy(problem_dir, tmp_path / "p")
    edit_csv_cell(folder / "samples.csv", line, column, _cell(value))
    outcome = _outcome(lambda: read_problem(folder))
    if isinstance(value, float) and not math.isfinite(value):
        assert outcome.endswith("(NaN or infinite)")


@pytest.fixture(scope="module")
def dataset_dir(tmp_path_factory) -> Path:
    from radcal.config import DatasetConfig
    from radcal.io.dataset import DatasetWriter
    from radcal.io.radar_png import make_radar_scan
    from radcal.types import LidarFrame

    rng = np.random.default_rng(0)
    writer = DatasetWriter(tmp_path_factory.mktemp("prop") / "ds", DatasetConfig())
    for k in range(2):
        writer.add_radar("scene_00", make_radar_scan(1_000_000 + 250_000 * k + np.arange(8) * 100, np.arange(8) * 700,
                                                     rng.integers(0, 255, (8, 20)), range_resolution_m=0.0438))
        writer.add_lidar("scene_00", LidarFrame(1_000_000 + 100_000 * k, rng.normal(size=(200, 3)) * [5, 5, 1],
                                                rng.random(200)))
    return writer.close()


def _open_and_load(root: Path) -> None:
    from radcal.io.dataset import open_dataset

    ds = open_dataset(root)
    ds.load_radar("scene_00", int(ds.radar_timestamps("scene_00")[0]))
    ds.load_lidar("scene_00", int(ds.lidar_timestamps("scene_00")[0]))


@READERS
@given(key=st.sampled_from(DATASET_KEYS), value=VALUES)
def test_dataset_yaml_values(dataset_dir, tmp_path, key, value):
    root = _copy(dataset_dir, tmp_path / "ds")
    _edit_yaml(root / "dataset.yaml", key, value)
    outcome = _outcome(lambda: _open_and_load(root))
    if isinstance(value, float) and not math.isfinite(value) and key != ("format",):
        assert outcome.endswith("every number must be finite")


# --- the CLI, a handful of examples: a result (exit 0) or one line (exit 2) ---


def _cli(argv: list[str], capsys) -> int:
    from radcal.cli import main

    code = main(argv)
    err = capsys.readouterr().err
    assert code in (0, 2), err
    if code == 2:
        assert err.startswith("radcal: error: ") and err.count("\n") == 1, err
    return code


@CLI
@given(key=st.sampled_from(PROBLEM_KEYS[1:8]), value=NUMBERS, column=st.sampled_from(OBSERVATION_COLUMNS),
       cell=NUMBERS)
def test_calibrate_gives_a_result_or_one_line(problem_dir, tmp_path, capsys, key, value, column, cell):
    folder = _copy(problem_dir, tmp_path / "p")
    (folder / "samples.csv").unlink()  # rep only: fast
    _edit_yaml(folder / "problem.yaml", key, value)
    edit_csv_cell(folder / "observations.csv", 5, column, repr(cell))
    out = tmp_path / "out"
    if out.exists():
        import shutil

        shutil.rmtree(out)
    code = _cli(["calibrate", str(folder), "--out", str(out), "--loss", "rep"], capsys)
    assert (out / "result.json").is_file() == (code == 0)


@CLI
@given(key=st.sampled_from(DATASET_KEYS), value=NUMBERS)
def test_run_gives_a_result_or_one_line(dataset_dir, tmp_path, capsys, key, value):
    root = _copy(dataset_dir, tmp_path / "ds")
    _edit_yaml(root / "dataset.yaml", key, value)
    run = tmp_path / "run"
    if run.exists():
        import shutil

        shutil.rmtree(run)
    _cli(["run", str(root), "--out", str(run), "--to", "stops"], capsys)


# --- --force never removes a file radcal did not write --------------------------------------------

NAME = st.text(alphabet="abcxyz_-.0123", min_size=1, max_size=10).filter(lambda s: s not in (".", ".."))
USER_FILES = st.lists(st.tuples(st.sampled_from(["", "rep", "rep_ray", "plots"]), NAME, st.binary(max_size=64)),
                      min_size=1, max_size=8)


@pytest.fixture(scope="module")
def earlier_output(problem_dir, tmp_path_factory) -> Path:
    """What `radcal calibrate --all-losses` wrote (rep/, rep_ray/, summary.json and its manifest)."""
    from radcal.cli import main

    out = tmp_path_factory.mktemp("prop") / "cal"
    no_samples = _copy(problem_dir, tmp_path_factory.mktemp("prop") / "p")
    (no_samples / "samples.csv").unlink()  # rep and rep+ray: fast
    assert main(["calibrate", str(no_samples), "--out", str(out), "--all-losses"]) == 0
    return out


@CLI
@given(files=USER_FILES)
def test_force_never_removes_a_file_radcal_did_not_write(earlier_output, problem_dir, tmp_path, capsys, files):
    import hashlib

    from radcal.io.outputs import MANIFEST, read_manifest

    out = _copy(earlier_output, tmp_path / "cal")
    radcals = set(read_manifest(out)["files"]) | {MANIFEST}
    placed: dict[str, str] = {}
    for folder, name, data in files:
        rel = f"{folder}/{name}" if folder else name
        if rel in radcals or rel in placed or (out / rel).is_dir():
            continue  # radcal's own name, or taken: not a user file
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        (out / rel).write_bytes(data)
        placed[rel] = hashlib.sha256(data).hexdigest()
    no_samples = _copy(problem_dir, tmp_path / "p")
    (no_samples / "samples.csv").unlink()
    assert _cli(["calibrate", str(no_samples), "--out", str(out), "--loss", "rep", "--force"], capsys) == 0
    assert {rel: hashlib.sha256((out / rel).read_bytes()).hexdigest() for rel in placed if (out / rel).is_file()} == placed
    assert (out / "result.json").is_file() and not (out / "summary.json").exists()  # radcal's stale file went
