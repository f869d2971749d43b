"""The checks of a model file's values: each refuses a value of the wrong type naming its key
(``'fit.samples' must be an integer``), and the JSON-ready copy every block is written from.

Every check is ``check(value, where)``: ``where`` is the key's path in the file, for the
message. A number passes as it is (an int stays an int), so a rewritten file keeps its bytes.
"""

from __future__ import annotations

import reprlib
from collections.abc import Mapping
from math import isfinite

import numpy as np

from msmatool.errors import ModelError


def _short_repr() -> reprlib.Repr:
    short = reprlib.Repr()
    short.maxlevel, short.maxlist, short.maxdict = 2, 4, 3
    short.maxstring, short.maxlong, short.maxother = 40, 24, 40
    return short


_SHORT_REPR = _short_repr()


def shown(value) -> str:
    """A value for a message: its repr, cut short (a hand-edited value may be a list nested
    1000 levels deep, or an integer of 400 digits)."""
    return _SHORT_REPR.repr(value)


def is_number(value) -> bool:
    """An int or a float, not a bool."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def as_python(value):
    """A numpy scalar as the Python number it holds (anything else as it is)."""
    return value.item() if isinstance(value, np.generic) else value


def is_finite(value) -> bool:
    """A finite number within double precision (a JSON integer may exceed it)."""
    try:
        return isfinite(value)
    except OverflowError:
        return False


def integer(value, where: str) -> int:
    value = as_python(value)
    if isinstance(value, bool) or not isinstance(value, int):
        raise ModelError(f"'{where}' must be an integer, got {shown(value)}")
    return value


def real(value, where: str) -> float:
    """A number as it is (an int stays an int, so a rewritten file keeps its bytes)."""
    value = as_python(value)
    if not is_number(value) or not is_finite(value):
        raise ModelError(f"'{where}' must be a finite number, got {shown(value)}")
    return value


def duration(value, where: str) -> float:
    value = as_python(value)
    if not is_number(value) or not is_finite(value) or value < 0:
        raise ModelError(f"'{where}' must be a finite number of seconds >= 0, got {shown(value)}")
    return value


def nonnegative(value, where: str) -> float:
    value = as_python(value)
    if not is_number(value) or not is_finite(value) or value < 0:
        raise ModelError(f"'{where}' must be a finite number >= 0, got {shown(value)}")
    return value


def text(value, where: str) -> str:
    if not isinstance(value, str):
        raise ModelError(f"'{where}' must be a string, got {shown(value)}")
    return value


def flag(value, where: str) -> bool:
    value = as_python(value)
    if not isinstance(value, bool):
        raise ModelError(f"'{where}' must be true or false, got {shown(value)}")
    return value


def number_range(value, where: str) -> tuple:
    """``[low, high]``: two finite numbers, low <= high."""
    if isinstance(value, (list, tuple)):
        value = [as_python(v) for v in value]
    if (not isinstance(value, (list, tuple)) or len(value) != 2
            or not all(is_number(v) and is_finite(v) for v in value) or value[0] > value[1]):
        raise ModelError(f"'{where}' must be two finite numbers [low, high] with low <= high, "
                         f"got {shown(value)}")
    return tuple(value)


def json_ready(value):
    """JSON-ready copy: numpy scalars and arrays become Python numbers and lists, mappings
    (and blocks) dicts."""
    if isinstance(value, Mapping):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value
