from __future__ import annotations

import stat

import pytest

from radcal.errors import OutputExistsError
from radcal.io.atomic import atomic_path, prepare_output_dir, write_text_atomic


def test_written_file_has_the_umask_mode_not_mkstemps_0600(tmp_path):
    from radcal.io import atomic

    path = write_text_atomic(tmp_path / "a.txt", "hello")
    assert path.read_text() == "hello"
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~atomic._UMASK


def test_a_failed_write_leaves_neither_file_nor_temporary(tmp_path):
    target = tmp_path / "b.txt"
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("killed")
    assert list(tmp_path.iterdir()) == []


def test_output_folder_is_not_overwritten_without_force(tmp_path):
    out = tmp_path / "run"
    prepare_output_dir(out, force=False)
    write_text_atomic(out / "result.json", "{}")  # radcal's: on the manifest
    (out / "notes.txt").write_text("mine")  # the user's: never removed
    with pytest.raises(OutputExistsError, match="pass --force to overwrite it"):
        prepare_output_dir(out, force=False)
    prepare_output_dir(out, force=True)
    assert sorted(p.name for p in out.iterdir()) == [".radcal-manifest.json", "notes.txt"]
