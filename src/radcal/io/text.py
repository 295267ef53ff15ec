"""Reading a user's text file (YAML, CSV) whole, with one error line naming it."""

from __future__ import annotations

from pathlib import Path

from radcal.errors import ConfigError


def read_user_text(path: Path, what: str = "file") -> str:
    """The UTF-8 text of path; missing or unreadable is a ConfigError naming the file and `what` it is."""
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{what} not found", path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read {what} ({exc.__class__.__name__}: {exc})", path) from None
