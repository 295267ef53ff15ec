"""Atomic writes shared by every output of radcal; each write is recorded in its output folder's
manifest, and output folders are prepared by radcal.io.outputs.prepare_output_dir (re-exported)."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from radcal.io.outputs import prepare_output_dir, record_written

__all__ = ["atomic_path", "write_bytes_atomic", "write_text_atomic", "write_with_atomic", "prepare_output_dir"]

_UMASK = os.umask(0)
os.umask(_UMASK)


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside `path`; on success it is renamed onto `path`, else removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    os.chmod(tmp_path, 0o666 & ~_UMASK)  # mkstemp makes 0600; results are ordinary files for their users
    try:
        yield tmp_path
        os.replace(tmp_path, path)
        record_written(path)  # into the manifest of the output folder it is in (radcal.io.outputs)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def write_bytes_atomic(path: str | Path, data: bytes) -> Path:
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
    return Path(path)


def write_text_atomic(path: str | Path, text: str) -> Path:
    return write_bytes_atomic(path, text.encode("utf-8"))


def write_with_atomic(path: str | Path, writer: Callable[[Path], None]) -> Path:
    """Call writer(tmp_path) (e.g. a matplotlib savefig or np.save) and move the result into place."""
    with atomic_path(path) as tmp:
        writer(tmp)
    return Path(path)
