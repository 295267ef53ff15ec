"""The one errors module: every failure radcal expects is a RadcalError subclass.

The message names the file (when there is one) and what is wrong, in one line, so that the CLI
can print it as it is and exit with code 2.
"""

from __future__ import annotations

from pathlib import Path


class RadcalError(Exception):
    """Base class of every error radcal raises on purpose."""

    def __init__(self, message: str, path: str | Path | None = None) -> None:
        self.path = None if path is None else Path(path)
        self.reason = message
        super().__init__(f"{self.path}: {message}" if self.path is not None else message)


class ConfigError(RadcalError):
    """A configuration or YAML file is invalid (unknown key, wrong type, impossible value)."""


class SensorFileError(RadcalError):
    """A radar or lidar file cannot be read (truncated, wrong layout, NaN, empty)."""


class DatasetError(RadcalError):
    """A dataset folder does not follow dataset format v1."""


class ProblemError(RadcalError):
    """A calibration problem (problem format v1) is invalid or cannot be solved as asked."""


class PipelineError(RadcalError):
    """A pipeline stage cannot go on with the data it was given (no stop, no target, ...)."""


class OutputExistsError(RadcalError):
    """An output would overwrite an earlier result and --force was not given."""


class MissingDependencyError(RadcalError):
    """An optional package is needed for this input; the message says how to install it."""
