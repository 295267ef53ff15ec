"""An elevation pattern file (docs/formats.md, "Elevation pattern"): the radar's elevation power
pattern as a CSV of `elevation_deg,two_way_gain_db` (or `elevation_deg,one_way_gain_db`, a
datasheet's, doubled on reading), for `calib.energy.elevation_pattern_file`; and the learnt pattern
of a result (extras["elevation_pattern"]) written as one, to reuse it on the same radar.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from radcal.errors import ConfigError
from radcal.io.atomic import write_text_atomic
from radcal.io.text import read_user_text

TWO_WAY_HEADER = "elevation_deg,two_way_gain_db"
ONE_WAY_HEADER = "elevation_deg,one_way_gain_db"
MIN_ROWS = 5
MAIN_LOBE_DROP_DB = 3.0  # the pattern must fall this far below its peak on both sides: it spans the main lobe


@dataclass(frozen=True)
class ElevationPattern:
    """A two-way elevation power pattern: gain_db (peak 0) at elevation_deg (increasing)."""

    elevation_deg: np.ndarray
    gain_db: np.ndarray

    def at(self, elevation_deg: np.ndarray) -> np.ndarray:
        """Two-way gain (dB) at elevations (deg), linear in dB between rows, the end values beyond."""
        return np.interp(elevation_deg, self.elevation_deg, self.gain_db)


def pattern_to_csv(pattern: ElevationPattern, comment: str | None = None) -> str:
    """The file's text: an optional `# comment` line, the two-way header, one row per elevation."""
    lines = [f"# {line}" for line in (comment.splitlines() if comment else [])]
    lines.append(TWO_WAY_HEADER)
    lines += [f"{e!r},{g!r}" for e, g in zip(pattern.elevation_deg.tolist(), pattern.gain_db.tolist())]
    return "\n".join(lines) + "\n"


def write_elevation_pattern(path: str | Path, pattern: ElevationPattern, comment: str | None = None) -> Path:
    return write_text_atomic(path, pattern_to_csv(pattern, comment))


def _rows(path: Path) -> tuple[str, list[tuple[int, str]]]:
    """The header and the (line number, text) of every data row; `#` lines and blank lines skipped."""
    text = read_user_text(path, "elevation pattern file")
    lines = [(i + 1, ln.strip()) for i, ln in enumerate(text.splitlines())]
    lines = [(i, ln) for i, ln in lines if ln and not ln.startswith("#")]
    if not lines:
        raise ConfigError(f"elevation pattern file is empty (expected the header '{TWO_WAY_HEADER}')", path)
    return lines[0][1].replace(" ", ""), lines[1:]


def read_elevation_pattern(path: str | Path) -> ElevationPattern:
    """Read an elevation pattern CSV; normalised to a two-way pattern with its peak at 0 dB.
    Raises ConfigError (one line naming the file) on anything else."""
    path = Path(path)
    header, rows = _rows(path)
    if header not in (TWO_WAY_HEADER, ONE_WAY_HEADER):
        raise ConfigError(f"elevation pattern header is '{header}', expected '{TWO_WAY_HEADER}' or '{ONE_WAY_HEADER}'",
                          path)
    values = []
    for line_no, text in rows:
        cells = text.split(",")
        try:
            if len(cells) != 2:
                raise ValueError
            values.append((float(cells[0]), float(cells[1])))
        except ValueError:
            raise ConfigError(f"line {line_no}: expected two numbers 'elevation_deg,gain_db', got '{text}'", path) from None
        if not all(math.isfinite(v) for v in values[-1]):
            raise ConfigError(f"line {line_no}: NaN or infinite value", path)
    if len(values) < MIN_ROWS:
        raise ConfigError(f"elevation pattern has {len(values)} rows (need at least {MIN_ROWS})", path)
    el, gain = np.array(values).T
    bad = np.flatnonzero(np.diff(el) <= 0)
    if len(bad):
        raise ConfigError(f"line {rows[bad[0] + 1][0]}: elevation_deg must increase ({el[bad[0] + 1]:g} after "
                          f"{el[bad[0]]:g})", path)
    gain = gain * (2.0 if header == ONE_WAY_HEADER else 1.0)
    gain = gain - gain.max()
    peak = int(np.argmax(gain))
    if gain[: peak + 1].min() > -MAIN_LOBE_DROP_DB or gain[peak:].min() > -MAIN_LOBE_DROP_DB:
        raise ConfigError(f"elevation pattern does not fall {MAIN_LOBE_DROP_DB:g} dB below its peak "
                          f"({el[peak]:g} deg) on both sides: it must span the main lobe", path)
    return ElevationPattern(el, gain)


def pattern_from_extras(extras_pattern: object, source: str | Path | None = None) -> ElevationPattern:
    """The learnt pattern of a result's extras["elevation_pattern"] ({elevation_deg, gain_db, ...})."""
    if not isinstance(extras_pattern, dict) or "elevation_deg" not in extras_pattern or "gain_db" not in extras_pattern:
        raise ConfigError("the result holds no learnt elevation pattern (extras.elevation_pattern: only the energy "
                          "configuration learns one, when it fits the energy)", source)
    el = np.asarray(extras_pattern["elevation_deg"], dtype=float)
    gain = np.asarray(extras_pattern["gain_db"], dtype=float)
    return ElevationPattern(el, gain - gain.max())


def learnt_pattern(extras_pattern: object, source: str | Path | None = None) -> ElevationPattern:
    """pattern_from_extras, refused (ConfigError) where the result's pattern was not learnt: a given
    file handed back carries no new information on the radar (`radcal export-pattern`)."""
    pattern = pattern_from_extras(extras_pattern, source)
    how = str(extras_pattern.get("source", "learnt")) if isinstance(extras_pattern, dict) else "learnt"
    if not how.startswith("learnt"):
        raise ConfigError(f"this result's elevation pattern was not learnt ({how})", source)
    return pattern


def mean_pattern(patterns: list[ElevationPattern]) -> ElevationPattern:
    """The mean in dB of several patterns (each learnt on one dataset of the same radar), on the
    first one's elevations where they all reach (a pattern learnt on one problem is noisy: the
    mean of several is the pattern learnt once over them), peak 0 dB."""
    lo = max(float(p.elevation_deg[0]) for p in patterns)
    hi = min(float(p.elevation_deg[-1]) for p in patterns)
    el = patterns[0].elevation_deg
    el = el[(el >= lo - 1e-9) & (el <= hi + 1e-9)]
    gain = np.mean([p.at(el) for p in patterns], axis=0)
    return ElevationPattern(el, gain - gain.max())
