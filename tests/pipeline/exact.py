"""An exact comparison of stage results: what a pooled stage returns against one process."""

from __future__ import annotations

import dataclasses
import struct
from collections.abc import Callable

import numpy as np
import pytest

from radcal.errors import DatasetError


def bits(x: object, layout: bool = False) -> object:
    """x with every float and array as its bytes (NaN == NaN, -0.0 != 0.0), for an exact comparison;
    layout: the arrays' strides too."""
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return type(x).__name__, tuple((f.name, bits(getattr(x, f.name), layout)) for f in dataclasses.fields(x))
    if isinstance(x, dict):
        return tuple((bits(k, layout), bits(v, layout)) for k, v in x.items())
    if isinstance(x, (list, tuple)):
        return tuple(bits(v, layout) for v in x)
    if isinstance(x, np.ndarray):
        return x.dtype.str, x.shape, x.strides if layout else None, x.tobytes()
    if isinstance(x, (float, np.floating)):
        return struct.pack("<d", float(x))
    return x


def first_sweep_missing(stops: dict) -> tuple[dict, str]:
    """(the stops with the first scene's first stop pointing at a sweep the dataset lacks (123 us),
    that scene): the worker of that scene fails reading it, before anything else is done."""
    first = list(stops)[0]
    bad = stops[first].stops[0]
    broken = dict(stops)
    broken[first] = dataclasses.replace(stops[first], stops=(dataclasses.replace(bad, lidar_timestamps_us=(123,)),) + stops[first].stops[1:])
    return broken, first


def same_error_with_1_and_2_workers(run: Callable[[int], object]) -> str:
    """The DatasetError of run(jobs), which must be the same one line with 1 and 2 workers."""
    errors = []
    for jobs in (1, 2):
        with pytest.raises(DatasetError) as e:
            run(jobs)
        errors.append(str(e.value))
    assert errors[0] == errors[1] and "\n" not in errors[0]
    return errors[0]


def missing_sweep_error(run: Callable[[int, dict], object], stops: dict) -> str:
    """The one-line error of run(jobs, stops with first_sweep_missing), the same with 1 and 2 workers."""
    broken, first = first_sweep_missing(stops)
    error = same_error_with_1_and_2_workers(lambda jobs: run(jobs, broken))
    assert f"no lidar frame at 123 us in scene '{first}'" in error
    return error
