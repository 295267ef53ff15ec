"""radcal.io.outputs at library level: what a manifest records, and what --force may remove."""

from __future__ import annotations

import json

import pytest

from radcal.errors import OutputExistsError
from radcal.io.atomic import write_text_atomic
from radcal.io.outputs import EAGER_FILES, MANIFEST, flush_manifests, prepare_output_dir, read_manifest


def test_force_on_an_outer_folder_removes_what_radcal_wrote_in_a_nested_one(tmp_path):
    out = tmp_path / "demo"
    prepare_output_dir(out, force=False)
    prepare_output_dir(out / "run", force=False)  # as the demo prepares its run inside its folder
    write_text_atomic(out / "run" / "stops" / "stops.json", "{}")
    (out / "run" / "mine.txt").write_text("mine")
    assert read_manifest(out)["files"] == ["run/stops/stops.json"]
    assert read_manifest(out)["dirs"] == ["run", "run/stops"]  # both made by radcal after the outer folder
    prepare_output_dir(out, force=True)
    assert sorted(str(p.relative_to(out)) for p in out.rglob("*")) == [MANIFEST, "run", "run/mine.txt"]


def test_a_manifest_naming_a_path_outside_its_folder_removes_nothing_there(tmp_path):
    out = tmp_path / "out"
    prepare_output_dir(out, force=False)
    (tmp_path / "precious.txt").write_text("outside")
    (tmp_path / "empty").mkdir()
    write_text_atomic(out / "result.json", "{}")
    (out / MANIFEST).write_text(json.dumps({"format": "radcal-manifest/1", "files": ["../precious.txt", "result.json"],
                                            "dirs": ["../empty"]}))
    prepare_output_dir(out, force=True)
    assert (tmp_path / "precious.txt").read_text() == "outside" and (tmp_path / "empty").is_dir()
    assert not (out / "result.json").exists()


def test_a_big_output_is_on_its_manifest_once_flushed(tmp_path):
    out = tmp_path / "ds"
    prepare_output_dir(out, force=False)
    n = EAGER_FILES + 50
    for k in range(n):
        write_text_atomic(out / "scene_00" / "radar" / f"{k}.png", "x")
    flush_manifests()
    assert len(read_manifest(out)["files"]) == n
    assert read_manifest(out)["dirs"] == ["scene_00", "scene_00/radar"]


def test_resume_keeps_the_folder_and_extends_its_manifest(tmp_path):
    out = tmp_path / "run"
    prepare_output_dir(out, force=False)
    write_text_atomic(out / "run.yaml", "a")
    with pytest.raises(OutputExistsError):
        prepare_output_dir(out, force=False)
    prepare_output_dir(out, force=False, resume=True)
    write_text_atomic(out / "map" / "maps.json", "{}")
    assert read_manifest(out)["files"] == ["map/maps.json", "run.yaml"]
