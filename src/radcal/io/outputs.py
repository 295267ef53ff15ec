"""Output folders: the one place where radcal prepares a folder to write into.

`prepare_output_dir(path, force, what=..., inputs={...})` does, before any work:

1. refuses an output equal to, inside, or containing one of the command's inputs (never write
   into, over or above what is read);
2. checks that the folder can be written (its nearest existing ancestor a writable folder);
3. refuses a folder holding files unless force; with force removes only what radcal's manifest
   there lists (and the empty folders radcal made), never anything else;
4. writes a fresh manifest, MANIFEST, and keeps it open: every file written into the folder
   through radcal.io.atomic is added to it (on disk at once while it is small, else at most
   FLUSH_S seconds later, after each pipeline stage and when the process ends), so that a later
   --force knows what is radcal's.

Library code: no printing. A folder without a manifest that --force writes into is reported on
the "radcal.io.outputs" logger (the CLI prints it as one line).
"""

from __future__ import annotations

import atexit
import json
import logging
import os
import time
from collections.abc import Iterable, Mapping
from pathlib import Path

from radcal.errors import OutputExistsError, RadcalError

MANIFEST = ".radcal-manifest.json"
MANIFEST_FORMAT = "radcal-manifest/1"
# A manifest is rewritten after every write while it is small; a big one (a dataset's thousands of
# frames) at most every FLUSH_S seconds, so that its cost stays linear.
EAGER_FILES = 200
FLUSH_S = 0.5
log = logging.getLogger(__name__)


class OutputError(RadcalError):
    """An output folder cannot be used: it is an input, or it cannot be written."""


class _Manifest:
    """The files and folders radcal wrote under one output folder (paths relative to it)."""

    def __init__(self, root: Path, files: Iterable[str] = (), dirs: Iterable[str] = (), existing_dirs: Iterable[str] = ()):
        self.root = root
        self.abs = os.path.abspath(root)
        self.files: set[str] = set(files)
        self.dirs: set[str] = set(dirs)
        self.existing_dirs: set[str] = set(existing_dirs)  # folders that were there before: not radcal's
        self.dirty = True
        self.flushed_at = 0.0

    def add(self, abs_path: str) -> None:
        rel = os.path.relpath(abs_path, self.abs)
        if rel == MANIFEST or os.path.basename(rel) == MANIFEST:
            return
        self.files.add(rel)
        parent = os.path.dirname(rel)
        while parent and parent not in self.existing_dirs and parent not in self.dirs:
            self.dirs.add(parent)
            parent = os.path.dirname(parent)
        self.dirty = True
        if len(self.files) <= EAGER_FILES or time.monotonic() - self.flushed_at > FLUSH_S:
            self.flush()

    def flush(self) -> None:
        """Write the manifest (atomically, by rename) if it changed; best effort once the folder is gone."""
        if not self.dirty or not os.path.isdir(self.abs):
            return
        doc = {"format": MANIFEST_FORMAT, "files": sorted(self.files), "dirs": sorted(self.dirs)}
        tmp = os.path.join(self.abs, f".{MANIFEST}.{os.getpid()}.tmp")
        with open(tmp, "w", encoding="utf-8") as fh:
            json.dump(doc, fh, indent=0)
            fh.write("\n")
        os.replace(tmp, os.path.join(self.abs, MANIFEST))
        self.dirty = False
        self.flushed_at = time.monotonic()


_ACTIVE: dict[str, _Manifest] = {}


def record_written(path: str | Path) -> None:
    """Note that radcal wrote `path`: it goes into the manifest of every open output folder holding it."""
    if not _ACTIVE:
        return
    p = os.path.abspath(path)
    for root, manifest in list(_ACTIVE.items()):
        if p.startswith(root + os.sep):
            manifest.add(p)


def record_dir(path: str | Path) -> None:
    """Note that `path` is a folder of radcal's own (a pipeline stage's), even if it was there before
    (a killed run made it): a later --force removes it once empty."""
    p = os.path.abspath(path)
    for root, manifest in list(_ACTIVE.items()):
        if p.startswith(root + os.sep):
            rel = os.path.relpath(p, root)
            manifest.existing_dirs.discard(rel)
            if rel not in manifest.dirs:
                manifest.dirs.add(rel)
                manifest.dirty = True


def flush_manifests() -> None:
    """Write every open manifest that changed (after a pipeline stage; at the end of a command);
    forget those whose folder is gone."""
    for key, manifest in list(_ACTIVE.items()):
        if not os.path.isdir(manifest.abs):
            del _ACTIVE[key]
            continue
        try:
            manifest.flush()
        except OSError as exc:  # a folder made read-only or removed under us: nothing to save it into
            log.debug("%s: manifest not written (%s)", manifest.root, exc)


atexit.register(flush_manifests)


def read_manifest(folder: str | Path) -> dict[str, list[str]] | None:
    """{"files": [...], "dirs": [...]} of folder's manifest, or None when there is none (or it is unreadable)."""
    path = Path(folder) / MANIFEST
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    if not isinstance(doc, Mapping) or doc.get("format") != MANIFEST_FORMAT:
        return None
    return {k: [str(v) for v in doc.get(k) or [] if isinstance(v, str)] for k in ("files", "dirs")}


# --- the checks -----------------------------------------------------------------------------


def _inside(a: Path, b: Path) -> bool:
    return a == b or b in a.parents


Inputs = Mapping[str, str | Path | None] | Iterable[tuple[str, str | Path | None]]


def check_outside_inputs(out: str | Path, inputs: Inputs | None) -> None:
    """Refuse an output equal to, inside, or containing an input (one line naming both); inputs are
    {what: path} or (what, path) pairs."""
    o = Path(out).resolve()
    pairs = inputs.items() if isinstance(inputs, Mapping) else (inputs or ())
    for what, inp in pairs:
        if inp is None:
            continue
        i = Path(inp).resolve()
        if o == i:
            rel = "is"
        elif _inside(o, i):
            rel = "is inside"
        elif _inside(i, o):
            rel = "contains"
        else:
            continue
        raise OutputError(f"the output {rel} the {what} {inp}: radcal never writes into, over or above its input; "
                          "choose another output", out)


def _nearest_existing(path: Path) -> Path:
    p = path.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def check_writable(path: str | Path, what: str = "output folder") -> None:
    """Refuse an output that cannot be written: its nearest existing ancestor is a file, or not writable."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputExistsError(f"{what} exists and is not a folder", path)
    base = _nearest_existing(path)
    if not base.is_dir():
        raise OutputError(f"cannot create the {what}: {base} is a file, not a folder", path)
    if not os.access(base, os.W_OK | os.X_OK):
        where = "" if base == path.absolute() else f" ({base} is not writable)"
        raise OutputError(f"cannot write the {what}: permission denied{where}", path)


def check_output_file(path: str | Path, force: bool, what: str, inputs: Inputs | None = None) -> None:
    """An output file (a report, a plot): not an input, its folder writable, not overwritten unless force."""
    path = Path(path)
    check_outside_inputs(path, inputs)
    if path.is_dir():
        raise OutputExistsError(f"{what} is a folder; give a file name", path)
    check_writable(path.parent, f"folder of the {what}")
    if path.exists() and not force:
        raise OutputExistsError(f"{what} already exists; pass --force to overwrite it", path)


def open_output_file(path: str | Path) -> None:
    """Record an output file in its folder's manifest: the folder's own (if radcal made the folder, a new one)."""
    folder = Path(path).parent
    if os.path.abspath(folder) in _ACTIVE:
        return
    made = not folder.exists()
    folder.mkdir(parents=True, exist_ok=True)
    old = read_manifest(folder)
    if old is not None or made:
        _open(folder, old, existing_dirs=())


# --- preparing a folder -----------------------------------------------------------------------


def _user_files(folder: Path) -> list[Path]:
    return [p for p in folder.iterdir() if p.name != MANIFEST]


def _remove_listed(folder: Path, manifest: Mapping[str, list[str]]) -> None:
    """Remove the files a manifest lists (and those of manifests in sub-folders), then its empty folders."""
    files, dirs = set(manifest["files"]), set(manifest["dirs"])
    for nested in folder.rglob(MANIFEST):
        sub = nested.parent
        inner = read_manifest(sub) if sub != folder else None
        if inner is not None:
            sub_rel = sub.relative_to(folder)
            files |= {str(sub_rel / f) for f in inner["files"]} | {str(sub_rel / MANIFEST)}
            dirs |= {str(sub_rel / d) for d in inner["dirs"]}
    root = folder.resolve()
    for name in files:
        p = folder / name
        if root in p.resolve().parents and (p.is_file() or p.is_symlink()):
            p.unlink()
    for name in sorted(dirs, key=lambda d: -len(Path(d).parts)):
        p = folder / name
        if p.is_dir() and not p.is_symlink() and root in p.resolve().parents and not any(p.iterdir()):
            p.rmdir()


def _open(folder: Path, old: Mapping[str, list[str]] | None, existing_dirs: Iterable[str]) -> _Manifest:
    files, dirs = ([], []) if old is None else (old["files"], old["dirs"])
    manifest = _Manifest(folder, files, dirs, existing_dirs=existing_dirs)
    _ACTIVE[manifest.abs] = manifest
    try:
        manifest.flush()
    except OSError as exc:
        raise OutputError(f"cannot write into the folder ({exc.strerror or exc})", folder) from None
    return manifest


def check_output_dir(path: str | Path, force: bool, what: str = "output folder", *, inputs: Inputs | None = None) -> None:
    """prepare_output_dir's refusals without touching anything: for a command that computes first
    and writes at the end (calibrate), so that an interrupted one leaves the folder as it was."""
    path = Path(path)
    check_outside_inputs(path, inputs)
    check_writable(path, what)
    if path.is_dir() and _user_files(path) and not force:
        raise OutputExistsError(f"{what} already holds results; pass --force to overwrite it", path)


def prepare_output_dir(path: str | Path, force: bool, what: str = "output folder", *,
                       inputs: Inputs | None = None, resume: bool = False) -> Path:
    """Make `path` ready for a command's results; see the module doc. `resume`: keep what is there
    (an earlier run being resumed) and go on recording into its manifest."""
    path = Path(path)
    check_output_dir(path, True, what, inputs=inputs)
    flush_manifests()  # what this process wrote there is on the manifest read below
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create the {what} ({exc.strerror or exc})", path) from None
    old = read_manifest(path)
    held = _user_files(path)
    if resume:
        return _open(path, old, _existing_dirs(path, old)).root
    if held and not force:
        raise OutputExistsError(f"{what} already holds results; pass --force to overwrite it", path)
    if held and old is not None:
        _remove_listed(path, old)
    elif held:
        log.warning("%s: no radcal manifest in this %s, so --force overwrites only radcal's own file names "
                    "and leaves the %d entries there in place", path, what, len(held))
    return _open(path, None, _existing_dirs(path, None)).root


def _existing_dirs(path: Path, old: Mapping[str, list[str]] | None) -> list[str]:
    """Sub-folders already there that radcal did not make (not to be removed by a later --force)."""
    theirs = set() if old is None else set(old["dirs"])
    return [d for d in (str(p.relative_to(path)) for p in path.rglob("*") if p.is_dir()) if d not in theirs]
