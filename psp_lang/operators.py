"""The operators of the IR, one entry each: arity, kind, and their meaning for every evaluator.

``vec`` is the vectorised numpy meaning the deterministic evaluator and the sampler use (C semantics:
``idiv`` truncates, ``mod`` takes the sign of the dividend); ``interval`` maps argument intervals to an
interval that contains every value the operator can take on them (outward where exactness is not
available, ``[-inf, inf]`` when nothing better is known; the grid integrator relies on it for
soundness). An interval whose ends are NaN means "may be NaN" (the program's value may be NaN: a square
root or logarithm of a negative number, 0 * inf, 0 / 0, inf - inf, cos of inf): every consumer reads it as
undecided, and ``interval`` passes it on through every operator (abs, exp, min, max, sin, ... would
otherwise map it to a NaN-free range, while NaN compares false in the program). Constant folding in the
elaborator uses the same table (``fold``).

Part of the core layer: imports nothing of the package.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .limits import INT64_MAX, INT64_MIN

Interval = tuple[np.ndarray, np.ndarray]
IntervalFn = Callable[[list[Interval], tuple[int, ...], tuple[int, ...]], Interval]


@dataclass(frozen=True)
class Operator:
    """One IR operator."""

    name: str
    arity: int
    kind: str  # "arith" | "compare" | "logic" | "builtin"
    vec: Callable[..., Any]
    fold: Callable[..., Any]  # the meaning on Python scalars; may raise FoldError
    interval: IntervalFn | None = None  # None: no interval meaning (comparisons, logic)


# --- folding: the meaning on Python scalars ---------------------------------------------------

class FoldError(Exception):
    """An operation on constants has no finite, in-range result.

    ``kind``: "int_division_by_zero", "domain" (``problem`` is a code saying why, e.g. "log_zero"; the
    caller words it: diagnostics.fold_problem),
    "int_overflow" (the result does not fit in 64 bits) or "double_overflow" (it is infinite)."""

    def __init__(self, kind: str, problem: str = "") -> None:
        super().__init__(problem or kind)
        self.kind = kind
        self.problem = problem


def _c_idiv(a: int, b: int) -> int:
    if b == 0:
        raise FoldError("int_division_by_zero")
    q = abs(a) // abs(b)
    return q if (a >= 0) == (b >= 0) else -q


def _c_mod(a: int, b: int) -> int:
    return a - _c_idiv(a, b) * b


def _fdiv(a: float, b: float) -> float:
    if b == 0:
        raise FoldError("domain", "division_by_zero")
    return float(a / b)


def _flog(a: float) -> float:
    if a <= 0:
        raise FoldError("domain", "log_zero" if a == 0 else "log_negative")
    return math.log(a)


def _fsqrt(a: float) -> float:
    if a < 0:
        raise FoldError("domain", "sqrt_negative")
    return math.sqrt(a)


def _fpow(a: float, b: float) -> float:
    if a < 0 and not float(b).is_integer():
        raise FoldError("domain", "pow_negative_fractional")
    if a == 0 and b < 0:
        raise FoldError("domain", "pow_zero_negative")
    return math.pow(a, b)


def _ffloor(a: float) -> float:
    return float(math.floor(a)) if math.isfinite(a) else a


def _fceil(a: float) -> float:
    return float(math.ceil(a)) if math.isfinite(a) else a


# --- the vectorised and interval meanings -----------------------------------------------------

def _trunc_div(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.trunc(a / b)


def _unknown(shape: tuple[int, ...]) -> Interval:
    inf = np.full(shape, np.inf)
    return -inf, inf


def _maybe_nan(shape: tuple[int, ...]) -> Interval:
    nan = np.full(shape, np.nan)
    return nan, nan


def _add(args: list[Interval], refs: tuple[int, ...], shape: tuple[int, ...]) -> Interval:
    (a, b), (c, d) = args
    return a + c, b + d


def _sub(args: list[Interval], refs: tuple[int, ...], shape: tuple[int, ...]) -> Interval:
    (a, b), (c, d) = args
    return a - d, b - c


def _neg(args: list[Interval], refs: tuple[int, ...], shape: tuple[int, ...]) -> Interval:
    ((a, b),) = args
    return -b, -a


def square(a: np.ndarray, b: np.ndarray) -> Interval:
    """The range of x * x for x in [a, b]."""
    lo = np.where((a <= 0) & (b >= 0), 0.0, np.minimum(a * a, b * b))
    return lo, np.maximum(a * a, b * b)


def _mul(args: list[Interval], refs: tuple[int, ...], shape: tuple[int, ...]) -> Interval:
    (a, b), (c, d) = args
    if refs[0] == refs[1]:  # x * x: a square, not a product of independent intervals
        return square(a, b)
    ps = np.stack([a * c, a * d, b * c, b * d])
    lo, hi = np.min(ps, axis=0), np.max(ps, axis=0)
    nan = np.isnan(lo) | np.isnan(hi)  # 0 * inf: the program's product may be NaN
    return np.where(nan, np.nan, lo), np.where(nan, np.nan, hi)


def _div(args: list[Interval], refs: tuple[int, ...], shape: tuple[int, ...]) -> Interval:
    (a, b), (c, d) = args
    zero = (c <= 0) & (d >= 0)
    ps = np.stack([a / c, a / d, b / c, b / d])
    lo, hi = np.min(ps, axis=0), np.max(ps, axis=0)
    num_inf = ~np.isfinite(a) | ~np.isfinite(b)
    # 0 / 0 and inf / inf are NaN; x / 0 for x != 0 is +-inf, of either sign
    nan = np.isnan(lo) | np.isnan(hi) | (zero & (((a <= 0) & (b >= 0)) | num_inf)) \
        | (num_inf & (~np.isfinite(c) | ~np.isfinite(d)))
    bad = zero | nan
    return np.where(nan, np.nan, np.where(bad, -np.inf, lo)), np.where(nan, np.nan, np.where(bad, np.inf, hi))


def _abs(args: list[Interval], refs: tuple[int, ...], shape: tuple[int, ...]) -> Interval:
    ((a, b),) = args
    lo = np.where(a >= 0, a, np.where(b <= 0, -b, 0.0))
    return lo, np.maximum(np.abs(a), np.abs(b))


def _sqrt(args: list[Interval], refs: tuple[int, ...], shape: tuple[int, ...]) -> Interval:
    ((a, b),) = args
    ok = a >= 0  # a negative part would make the program's value NaN
    return np.where(ok, np.sqrt(np.maximum(a, 0)), np.nan), np.where(ok, np.sqrt(np.maximum(b, 0)), np.nan)


def _log(args: list[Interval], refs: tuple[int, ...], shape: tuple[int, ...]) -> Interval:
    ((a, b),) = args
    ok = a > 0
    nan = a < 0  # the log of a negative number is NaN (of 0, -inf)
    lo = np.where(ok, np.log(np.where(ok, a, 1.0)), np.where(nan, np.nan, -np.inf))
    hi = np.where(ok, np.log(np.where(ok, b, 1.0)), np.where(nan, np.nan, np.log(np.maximum(b, 0.0))))
    return lo, hi


def _monotone(f: Callable[[np.ndarray], np.ndarray]) -> IntervalFn:
    def interval(args: list[Interval], refs: tuple[int, ...], shape: tuple[int, ...]) -> Interval:
        ((a, b),) = args
        return f(a), f(b)
    return interval


def _min(args: list[Interval], refs: tuple[int, ...], shape: tuple[int, ...]) -> Interval:
    (a, b), (c, d) = args
    return np.minimum(a, c), np.minimum(b, d)


def _max(args: list[Interval], refs: tuple[int, ...], shape: tuple[int, ...]) -> Interval:
    (a, b), (c, d) = args
    return np.maximum(a, c), np.maximum(b, d)


def _unit(args: list[Interval], refs: tuple[int, ...], shape: tuple[int, ...]) -> Interval:
    return np.full(shape, -1.0), np.full(shape, 1.0)


def _periodic(f: Callable[[np.ndarray], np.ndarray], peak: float) -> IntervalFn:
    """The interval of sin (peak pi/2) or cos (peak 0) over [a, b]: the ends' values, widened to 1 where a
    peak peak + 2 pi k may lie inside and to -1 where a trough (peak + pi + 2 pi k) may; the membership
    tests and the ends' values are widened (1e-9 relative in the argument, 1e-15 in the value), and an
    interval wider than 2 pi or beyond 1e15 in magnitude is [-1, 1]."""
    def interval(args: list[Interval], refs: tuple[int, ...], shape: tuple[int, ...]) -> Interval:
        ((a, b),) = args
        with np.errstate(all="ignore"):
            fa, fb = f(a), f(b)
            lo, hi = np.minimum(fa, fb) - 1e-15, np.maximum(fa, fb) + 1e-15
            slack = 1e-9 * (1.0 + np.maximum(np.abs(a), np.abs(b)))
            two_pi = 2 * np.pi

            def hits(c: float) -> np.ndarray:  # may c + 2 pi k lie in [a, b]?
                k = np.ceil((a - slack - c) / two_pi)
                return c + two_pi * k <= b + slack  # type: ignore[no-any-return]

            hi = np.where(hits(peak), 1.0, hi)
            lo = np.where(hits(peak + np.pi), -1.0, lo)
            wide = (b - a >= two_pi) | (np.maximum(np.abs(a), np.abs(b)) > 1e15)
            nan = ~np.isfinite(a) | ~np.isfinite(b)  # sin and cos of +-inf are NaN
            lo = np.where(wide, -1.0, np.maximum(lo, -1.0))
            hi = np.where(wide, 1.0, np.minimum(hi, 1.0))
        return np.where(nan, np.nan, lo), np.where(nan, np.nan, hi)
    return interval


def _pow(args: list[Interval], refs: tuple[int, ...], shape: tuple[int, ...]) -> Interval:
    """x ** y for a known exponent y = c: 2 exactly as a square; otherwise, for a base interval within
    x > 0, monotone in x (increasing for c > 0, decreasing for c < 0), widened by 1e-15 relative (pow is
    correctly rounded to within an ulp or two); anything else (a base that may be <= 0, a varying
    exponent) is unknown."""
    (a, b), (c, d) = args
    if np.all(c == 2.0) and np.all(d == 2.0):
        return square(a, b)
    out_lo, out_hi = _maybe_nan(shape)  # a negative base to a non-integer power is NaN
    with np.errstate(all="ignore"):
        ok = (c == d) & np.isfinite(c) & (a > 0) & np.isfinite(b)
        pa, pb = np.power(np.where(ok, a, 1.0), np.where(ok, c, 1.0)), np.power(np.where(ok, b, 1.0), np.where(ok, c, 1.0))
        lo, hi = np.minimum(pa, pb), np.maximum(pa, pb)
        lo, hi = lo - 1e-15 * np.abs(lo), hi + 1e-15 * np.abs(hi)
        ok &= np.isfinite(lo) & np.isfinite(hi)
    return np.where(ok, lo, out_lo), np.where(ok, hi, out_hi)


def _atan2(args: list[Interval], refs: tuple[int, ...], shape: tuple[int, ...]) -> Interval:
    """atan2(y, x) over a box: the angles of a convex set that does not hold the origin form an interval
    whose ends are reached at extreme points, so, where the box neither holds the origin nor meets the
    branch cut (x < 0, y = 0, where the value jumps between -pi and pi), the corners' values widened by
    1e-15; elsewhere [-pi, pi]."""
    (y0, y1), (x0, x1) = args
    with np.errstate(all="ignore"):
        corners = np.stack([np.arctan2(y0, x0), np.arctan2(y0, x1), np.arctan2(y1, x0), np.arctan2(y1, x1)])
        lo, hi = np.min(corners, axis=0) - 1e-15, np.max(corners, axis=0) + 1e-15
        cut = (x0 <= 0) & (y0 <= 0) & (y1 >= 0)  # holds the origin, or meets the cut (or its end)
        ok = ~cut & np.isfinite(x0) & np.isfinite(x1) & np.isfinite(y0) & np.isfinite(y1)
    return np.where(ok, lo, -np.pi - 1e-15), np.where(ok, hi, np.pi + 1e-15)


def _tan(args: list[Interval], refs: tuple[int, ...], shape: tuple[int, ...]) -> Interval:
    """tan over [a, b]: increasing between its poles pi/2 + k pi, so [tan a, tan b] (widened 1e-15
    relative) where no pole may lie inside (tested with slack 1e-9 relative), else unknown."""
    ((a, b),) = args
    with np.errstate(all="ignore"):
        slack = 1e-9 * (1.0 + np.maximum(np.abs(a), np.abs(b)))
        k = np.ceil((a - slack - np.pi / 2) / np.pi)
        pole = np.pi / 2 + np.pi * k <= b + slack
        ta, tb = np.tan(a), np.tan(b)
        ok = ~pole & np.isfinite(ta) & np.isfinite(tb) & (np.maximum(np.abs(a), np.abs(b)) < 1e15)
        lo, hi = ta - 1e-15 * np.abs(ta), tb + 1e-15 * np.abs(tb)
        nan = ~np.isfinite(a) | ~np.isfinite(b)  # tan of +-inf is NaN
    return np.where(ok, lo, np.where(nan, np.nan, -np.inf)), np.where(ok, hi, np.where(nan, np.nan, np.inf))


OPERATORS: dict[str, Operator] = {o.name: o for o in (
    Operator("add", 2, "arith", np.add, lambda a, b: a + b, _add),
    Operator("sub", 2, "arith", np.subtract, lambda a, b: a - b, _sub),
    Operator("mul", 2, "arith", np.multiply, lambda a, b: a * b, _mul),
    Operator("div", 2, "arith", np.divide, _fdiv, _div),
    Operator("idiv", 2, "arith", _trunc_div, _c_idiv),
    Operator("mod", 2, "arith", np.fmod, _c_mod),
    Operator("neg", 1, "arith", np.negative, lambda a: -a, _neg),
    Operator("lt", 2, "compare", np.less, lambda a, b: a < b),
    Operator("le", 2, "compare", np.less_equal, lambda a, b: a <= b),
    Operator("gt", 2, "compare", np.greater, lambda a, b: a > b),
    Operator("ge", 2, "compare", np.greater_equal, lambda a, b: a >= b),
    Operator("eq", 2, "compare", np.equal, lambda a, b: a == b),
    Operator("ne", 2, "compare", np.not_equal, lambda a, b: a != b),
    Operator("and", 2, "logic", np.logical_and, lambda a, b: a and b),
    Operator("or", 2, "logic", np.logical_or, lambda a, b: a or b),
    Operator("not", 1, "logic", np.logical_not, lambda a: not a),
    Operator("abs", 1, "builtin", np.abs, abs, _abs),
    Operator("sqrt", 1, "builtin", np.sqrt, _fsqrt, _sqrt),
    Operator("exp", 1, "builtin", np.exp, math.exp, _monotone(np.exp)),
    Operator("log", 1, "builtin", np.log, _flog, _log),
    Operator("sin", 1, "builtin", np.sin, math.sin, _periodic(np.sin, np.pi / 2)),
    Operator("cos", 1, "builtin", np.cos, math.cos, _periodic(np.cos, 0.0)),
    Operator("tan", 1, "builtin", np.tan, math.tan, _tan),
    Operator("atan2", 2, "builtin", np.arctan2, math.atan2, _atan2),
    Operator("pow", 2, "builtin", np.power, _fpow, _pow),
    Operator("min", 2, "builtin", np.minimum, min, _min),
    Operator("max", 2, "builtin", np.maximum, max, _max),
    Operator("floor", 1, "builtin", np.floor, _ffloor, _monotone(np.floor)),
    Operator("ceil", 1, "builtin", np.ceil, _fceil, _monotone(np.ceil)),
)}

#: the vectorised meaning of every operator, for the evaluators
VEC: dict[str, Callable[..., Any]] = {name: o.vec for name, o in OPERATORS.items()}
#: the built-in functions a program may call, with their arity
BUILTINS: dict[str, int] = {name: o.arity for name, o in OPERATORS.items() if o.kind == "builtin"}


def fold_value(op: str, ty: str, vals: list[Any]) -> Any:
    """The value of ``op`` on constants of result type ``ty``: an int must fit in 64 bits and a double must
    be finite (C's undefined behaviour and IEEE's inf/NaN are errors); raises FoldError otherwise."""
    try:
        v = OPERATORS[op].fold(*vals)
    except OverflowError:
        raise FoldError("double_overflow") from None
    except ValueError:
        raise FoldError("domain", "not a real number") from None
    if ty == "int":
        if not INT64_MIN <= v <= INT64_MAX:
            raise FoldError("int_overflow")
    elif ty == "double" and not math.isfinite(v):
        raise FoldError("double_overflow")
    return v


def interval(op: str, args: list[Interval], refs: tuple[int, ...], shape: tuple[int, ...]) -> Interval:
    """The interval meaning of an operator on argument intervals; [-inf, inf] where none is known, NaN ends
    where the value may be NaN (an argument that may be NaN makes the result one too)."""
    fn = OPERATORS[op].interval if op in OPERATORS else None
    if fn is None:  # (idiv and mod: a zero divisor, or fmod of inf, is NaN)
        return _maybe_nan(shape)
    with np.errstate(all="ignore"):
        lo, hi = fn(args, refs, shape)
        nan = np.zeros(np.shape(lo), dtype=bool)
        for a, b in args:
            nan = nan | np.isnan(a) | np.isnan(b)
        if nan.any():
            lo, hi = np.where(nan, np.nan, lo), np.where(nan, np.nan, hi)
    return lo, hi
