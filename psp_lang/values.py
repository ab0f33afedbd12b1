"""JSON-like parameter values (nested lists, numpy arrays): their shape and a word for their kind."""

from __future__ import annotations

from typing import Any

import numpy as np


def nested_shape(value: Any) -> tuple[int, ...] | None:
    """The shape of a rectangular nested list (or a numpy array), or None when it is ragged."""
    if isinstance(value, np.ndarray):
        return tuple(value.shape) if value.dtype != object else None
    shape: list[int] = []
    v = value
    while isinstance(v, list):
        shape.append(len(v))
        if not v:
            break
        v = v[0]
    # verify rectangular
    def ok(x: Any, depth: int) -> bool:
        if depth == len(shape):
            return not isinstance(x, list)
        if not isinstance(x, list) or len(x) != shape[depth]:
            return False
        return all(ok(y, depth + 1) for y in x)
    return tuple(shape) if ok(value, 0) else None


def kind(v: Any) -> str:
    """A phrase for a value's JSON kind, for messages (\"a bool\", \"an array\", ...)."""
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
    return "null"
