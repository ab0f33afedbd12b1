"""Parameter values in, checked numpy arrays bound to the compiled program's parameters out."""

from __future__ import annotations

import itertools
import math
import operator
import re
from typing import Any

import numpy as np

from .. import diagnostics as D
from ..ir.program import IRProgram, ParamInfo
from ..limits import INT_LIMIT as _INT_LIMIT
from ..values import kind as _kind
from ..values import nested_shape as _nested_shape


def bind_values(ir: IRProgram, values: dict[str, Any], file: str | None = None) -> dict[str, np.ndarray]:
    """Check parameter values against the compiled program's declarations; numpy arrays out.

    Raises CompileError naming the parameter for anything missing, unknown, wrongly
    typed or shaped, or not finite.
    """
    errors: list[D.Diagnostic] = []
    out: dict[str, np.ndarray] = {}
    known = {p.name: p for p in ir.params}
    for key in values:
        if key not in known:
            sp = ir.params[0].span if ir.params else D.Span(1, 1, 1, 1, 0, 0, True)
            errors.append(D.unknown_param(sp, key, file, known))
    for p in ir.params:
        if p.name not in values:
            errors.append(D.param_error(p.span, p.name, D.param_missing(), file))
            continue
        problem, arr = _convert(p, values[p.name])
        if problem:
            errors.append(D.param_error(p.span, p.name, problem, file))
        else:
            assert arr is not None
            out[p.name] = arr
    if errors:
        raise D.CompileError(errors, None)
    return out


def _convert(p: ParamInfo, v: Any) -> tuple[str | None, np.ndarray | None]:
    fast = _convert_array(p, v) if isinstance(v, np.ndarray) else _convert_json(p, v)
    if fast is not None:
        return None, fast
    return _convert_checked(p, v)


_NUMBERS = frozenset((float, int))
_BOOLS = frozenset((bool,))
_FLOAT_INT_LIMIT = float(_INT_LIMIT)
_LISTS = frozenset((list, tuple))
_chain = itertools.chain.from_iterable
_KIND = operator.attrgetter("dtype.kind")


def _convert_json(p: ParamInfo, v: Any) -> np.ndarray | None:
    """The JSON fast path: plain Python numbers (or bools) in nested lists of the right shape, converted
    with np.asarray and checked with whole-array operations. None when anything is off (or merely unusual):
    the element-by-element checks then find the problem and word it."""
    obj: Any
    if not p.shape and type(v) is float and p.base == "double" and p.value is None:  # the steps below, in short
        return np.array(v) if math.isfinite(v) else None
    if p.shape:
        if not isinstance(v, (list, tuple)) or len(v) != p.shape[0]:
            return None
        if len(p.shape) == 1 or (len(p.shape) == 2 and v):  # a list (of rows): flattened in Python, whose loops over lists are the cheapest
            if len(p.shape) == 2:
                if not set(map(type, v)) <= _LISTS or set(map(len, v)) - {p.shape[1]}:
                    return None
                obj = list(_chain(v))
            else:
                obj = v
            types = set(map(type, obj))
        else:
            try:
                arr = np.asarray(v, dtype=object)
            except ValueError:
                return None
            if arr.shape != p.shape:
                return None
            obj, types = arr, set(map(type, arr.ravel().tolist()))
    else:
        obj, types = v, {type(v)}
    if p.base == "bool":
        return np.asarray(obj, dtype=bool).reshape(p.shape) if types <= _BOOLS else None
    if not types <= _NUMBERS:
        return None
    try:
        arr = np.asarray(obj, dtype=np.float64).reshape(p.shape)
    except OverflowError:  # an integer beyond the doubles
        return None
    if not np.isfinite(arr).all():
        return None
    if int in types and not (np.abs(arr) < _FLOAT_INT_LIMIT).all():
        return None  # near or beyond the integer limit: checked exactly, one by one
    if p.base == "int" and not np.array_equal(arr, np.floor(arr)):
        return None
    if p.value is not None and int(arr) != p.value:
        return None
    return arr


def _convert_array(p: ParamInfo, v: np.ndarray) -> np.ndarray | None:
    """The planner's fast path: a numpy array of the right shape and kind, checked with a few vector ops."""
    if v.shape != p.shape:
        return None
    if p.base == "bool":
        return v if v.dtype == np.bool_ else None
    if v.dtype.kind not in "fiu":
        return None
    arr = np.asarray(v, dtype=np.float64)
    if not np.isfinite(arr).all():
        return None
    if p.base == "int" and not np.array_equal(arr, np.round(arr)):
        return None
    if p.value is not None and int(arr) != p.value:
        return None
    return arr


def _convert_checked(p: ParamInfo, v: Any) -> tuple[str | None, np.ndarray | None]:
    """Element-by-element checks (JSON input, or anything the fast path refused), with a precise message."""
    if isinstance(v, np.ndarray):
        arr = v
        if arr.shape != p.shape:
            return D.param_shape(p.shape, arr.shape), None
        if arr.dtype.kind not in ("bO" if p.base == "bool" else "fiuO"):
            return D.param_values_kind(p.base, _kind(arr)), None
    else:
        if p.shape:
            shape = _nested_shape(v)
            if shape is None:
                return (D.param_ragged() if isinstance(v, (list, tuple)) else D.param_not_array(_kind(v))), None
            if shape != p.shape:
                return D.param_shape(p.shape, shape, compiled=True), None
        elif isinstance(v, (list, tuple)):
            return D.param_not_scalar(p.base), None
        try:
            arr = np.asarray(v, dtype=object)
        except ValueError:
            return D.param_unreadable(), None
    flat = arr.reshape(-1)
    if p.base == "bool":
        if not all(isinstance(x, (bool, np.bool_)) for x in flat):
            return D.param_not_bools(), None
        return None, np.asarray(arr, dtype=bool)
    for x in flat:
        if isinstance(x, (bool, np.bool_)) or not isinstance(x, (int, float, np.integer, np.floating)):
            return D.param_values_kind(p.base, _kind(x)), None
        if isinstance(x, int) and not -_INT_LIMIT <= x < _INT_LIMIT:
            return D.param_int_too_large(x.bit_length()), None
        if p.base == "int" and not (isinstance(x, (int, np.integer)) or float(x).is_integer()):
            return D.param_values_kind("int", x), None
        if not math.isfinite(float(x)):
            return D.param_not_finite(x), None
    res = np.asarray(arr, dtype=np.float64)
    if p.value is not None and int(res) != p.value:
        return D.param_compiled_value(p.name, p.value, int(res)), None
    return None, res


def bind_batch(ir: IRProgram, candidates: list[dict[str, Any]],
               numbers: list[int] | None = None) -> dict[str, np.ndarray]:
    """Stack many candidates' parameters (leading batch axis), checked with vector operations.

    When anything is off, each candidate is checked on its own so that the error names the
    parameter and the candidate (by its entry in ``numbers``, its position in the caller's batch).
    """
    names = {p.name for p in ir.params}
    out: dict[str, np.ndarray] = {}
    if set(map(type, candidates)) <= {dict}:  # plain dicts: checked without a Python call per candidate
        ok = set(map(len, candidates)) <= {len(names)} and all(map(names.issubset, candidates))
    else:
        ok = all(isinstance(c, dict) and len(c) == len(names) and all(n in c for n in names) for c in candidates)
    if ok:
        for p in ir.params:
            column = [c[p.name] for c in candidates]
            try:
                arr = np.asarray(column)
            except (ValueError, TypeError):
                ok = False
                break
            ok_dtype = arr.dtype.kind in ("b" if p.base == "bool" else "fiu") and _same_kinds(p, column)
            probe = _convert_array(p, arr[0]) if ok_dtype and arr.ndim == len(p.shape) + 1 and len(arr) else None
            if probe is None or arr.shape[1:] != p.shape:
                ok = False
                break
            if p.base == "bool":
                good = arr.dtype == np.bool_
                out[p.name] = arr
            else:
                good = arr.dtype.kind in "fiu"
                arr = arr.astype(np.float64, copy=False)  # (arr is fresh: np.asarray of a list)
                good = good and bool(np.isfinite(arr).all())
                if p.base == "int":
                    good = good and bool(np.array_equal(arr, np.round(arr)))
                    if p.value is not None:
                        good = good and bool(np.all(arr == p.value))
                out[p.name] = arr
            if not good:
                ok = False
                break
    if ok:
        return out
    bound = []
    for k, c in enumerate(candidates):
        try:
            bound.append(bind_values(ir, c))
        except D.CompileError as e:
            e.diagnostics = [D.Diagnostic(d.code, d.severity, d.span, d.message,
                                          d.notes + (D.in_candidate(numbers[k] if numbers else k),), d.help,
                                          d.file)
                             for d in e.diagnostics]
            raise
    try:  # each candidate is fine on its own (mixed lists and arrays, say): stack the checked arrays
        return {p.name: np.stack([b[p.name] for b in bound]) for p in ir.params} if bound else out
    except ValueError:
        raise D.CompileError([D.batch_not_stackable()], None) from None


def _same_kinds(p: ParamInfo, column: list[Any]) -> bool:
    """Whether every candidate's value holds elements of the parameter's kind (np.asarray alone would turn a
    bool among numbers into 1.0, or a bool array stacked with number arrays into numbers)."""
    want = "b" if p.base == "bool" else "fiu"
    types = set(map(type, column))
    if types <= {np.ndarray}:
        return set(map(_KIND, column)) <= set(want)
    plain = _BOOLS if p.base == "bool" else _NUMBERS
    if not p.shape:
        return types <= plain
    if not types <= {list, tuple}:
        return False
    try:
        obj = np.asarray(column, dtype=object)
    except ValueError:
        return False
    return set(map(type, obj.ravel().tolist())) <= plain


_NAMED = re.compile(r"^(?:unknown )?parameter '(.*?)'(?=[ :]|$)")


def locate_values(e: D.CompileError, values: Any) -> D.CompileError:
    """Point errors about parameter values at the value's position in its file (``file:line:col``).

    Only values read by driver.load_params know their positions; other errors are left alone.
    """
    positions = getattr(values, "positions", None)
    file = getattr(values, "file", None)
    if not positions or file is None:
        return e
    out = []
    for d in e.diagnostics:
        m = _NAMED.match(d.message) if d.code in ("I602", "I603", "I605") else None
        pos = positions.get(m.group(1)) if m else None
        if m is None or pos is None:
            out.append(d)
            continue
        rest = d.message[m.end():]
        for mention in (f" (in {file})", f" in {file}"):
            if rest.startswith(mention):
                rest = rest[len(mention):]
                break
        msg = d.message[:m.end()] + " " + D.param_value_at(file, *pos) + rest
        out.append(D.Diagnostic(d.code, d.severity, d.span, msg, d.notes, d.help, d.file))
    e.diagnostics = out
    return e
