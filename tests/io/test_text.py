"""radcal.io.text: a user's text file read whole, or one error line naming it."""

from __future__ import annotations

from pathlib import Path

import pytest

from radcal.errors import ConfigError
from radcal.io.text import read_user_text


def test_a_utf8_file_is_read_whole(tmp_path: Path) -> None:
    path = tmp_path / "a.yaml"
    path.write_text("format: x\n# grüße\n", encoding="utf-8")
    assert read_user_text(path) == "format: x\n# grüße\n"


def test_a_missing_file_is_named_with_what_it_is(tmp_path: Path) -> None:
    path = tmp_path / "beam.csv"
    with pytest.raises(ConfigError) as info:
        read_user_text(path, "elevation pattern file")
    assert str(info.value) == f"{path}: elevation pattern file not found"


def test_a_file_that_is_not_utf8_is_named_with_the_reason(tmp_path: Path) -> None:
    path = tmp_path / "a.yaml"
    path.write_bytes(b"format: \xff\xfe\n")
    with pytest.raises(ConfigError, match=r"a\.yaml: cannot read file \(UnicodeDecodeError: .*\)$"):
        read_user_text(path)
