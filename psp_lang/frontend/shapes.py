"""Parameter values in, the entry's array shapes and int values out (what the elaborator needs)."""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import diagnostics as D
from ..operators import INT64_MAX, INT64_MIN
from ..values import kind as _kind
from ..values import nested_shape as _nested_shape
from . import ast as A


def shapes_from_values(fn: A.Function, values: dict[str, Any], file: str | None) -> tuple[dict[str, Any], list[D.Diagnostic]]:
    """Array shapes and int values of the entry parameters, from a parameter object."""
    out: dict[str, Any] = {}
    errors: list[D.Diagnostic] = []
    names = {p.name for p in fn.params}
    for key in values:
        if key not in names:
            errors.append(D.unknown_param(fn.name_span, key, file, names))
    for p in fn.params:
        if p.name not in values:
            errors.append(D.param_error(p.name_span, p.name, D.param_missing(), file))
            continue
        v = values[p.name]
        if p.type.dims is None:
            if p.type.base == "int":
                if isinstance(v, np.integer):
                    v = int(v)
                if isinstance(v, bool) or not isinstance(v, int):
                    errors.append(D.param_error(p.name_span, p.name, D.param_not_json_int(_kind(v)), file))
                elif not INT64_MIN <= v <= INT64_MAX:
                    errors.append(D.int_param_range(p.name_span, p.name, v, file))
                else:
                    out[p.name] = v
            continue
        shape = _nested_shape(v)
        if shape is None:
            errors.append(D.param_error(p.name_span, p.name, D.param_ragged_rows() if isinstance(v, list)
                                        else D.param_not_array(_kind(v)), file))
            continue
        if len(shape) != len(p.type.dims):
            errors.append(D.param_error(p.name_span, p.name, D.param_rank(len(p.type.dims), len(shape)), file))
            continue
        fixed: list[int | None] = [int(d.value) if isinstance(d, A.Num) and d.is_int else None for d in p.type.dims]
        if any(f is not None and f != g for f, g in zip(fixed, shape)):
            errors.append(D.shape_mismatch(p.type.span, p.name, fixed, shape))
            continue
        out[p.name] = shape
    return out, errors
