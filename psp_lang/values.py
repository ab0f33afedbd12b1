"""JSON-like parameter values (nested lists, numpy arrays): their shape and a word for their kind."""

from __future__ import annotations

from typing import Any

import numpy as np


def nested_shape(value: Any) -> tuple[int, ...] | None:
    """The shape of a rectangular nested list or tuple (or a numpy array), or None when it is ragged
    or not an array at all (a string, an object, null: only numbers and bools are scalars).

    Checked level by level (no recursion, so any nesting depth is safe), each element once.
    """
    if isinstance(value, np.ndarray):
        return tuple(value.shape)
    if not isinstance(value, (list, tuple, bool, int, float, np.generic)):
        return None
    shape: list[int] = []
    level: list[Any] = [value]
    while True:
        lists = [isinstance(x, (list, tuple)) for x in level]
        if not any(lists):
            return tuple(shape)
        if not all(lists):
            return None
        n = len(level[0])
        if any(len(x) != n for x in level):
            return None
        shape.append(n)
        if n == 0:
            return tuple(shape)
        level = [y for x in level for y in x]


class ParamValues(dict):  # type: ignore[type-arg]
    """Parameter values read from a file, with the (line, col) of each top-level value in that file."""

    def __init__(self, file: str) -> None:
        super().__init__()
        self.file = file
        self.positions: dict[str, tuple[int, int]] = {}


_DTYPE_KINDS = {"b": "bools", "i": "integers", "u": "integers", "f": "numbers", "c": "complex numbers",
                "U": "strings", "S": "byte strings", "O": "Python objects", "M": "dates", "m": "time spans"}


def kind(v: Any) -> str:
    """A phrase for a value's JSON kind, for messages (\"a bool\", \"an array\", ...).

    numpy values are described by their dtype: a numpy bool is "a bool", an int64 array
    "an array of integers (int64)".
    """
    if isinstance(v, np.ndarray):
        if v.ndim == 0:
            return kind(v[()])
        what = _DTYPE_KINDS.get(v.dtype.kind, "values")
        return f"an array of {what} ({v.dtype})"
    if isinstance(v, np.generic):
        if isinstance(v, np.bool_):
            return "a bool"
        if isinstance(v, np.integer):
            return "an integer"
        if isinstance(v, np.floating):
            return "a number"
        if isinstance(v, np.complexfloating):
            return "a complex number"
        if isinstance(v, (np.str_, np.bytes_)):
            return "a string"
        return f"a numpy {v.dtype}"
    if isinstance(v, bool):
        return "a bool"
    if isinstance(v, int):
        return "an integer"
    if isinstance(v, float):
        return "a number"
    if isinstance(v, str):
        return "a string"
    if isinstance(v, list):
        return "an array"
    if isinstance(v, dict):
        return "an object"
    if isinstance(v, tuple):
        return "a tuple"
    if v is None:
        return "null"
    return f"a {type(v).__name__}"
