"""The query's fixed cost (issue 11, task L): every fast path gives what the full path gives, bit for bit,
on random inputs that include NaN, infinities, signed zeros, huge and tiny magnitudes and point masses;
and a warm query's Python calls stay few (structural: counts, not timings)."""

from __future__ import annotations

import math
import sys
from collections import Counter
from typing import Any

import numpy as np
import pytest

import psp_lang
from psp_lang import api
from psp_lang import diagnostics as D
from psp_lang.inference import bounds as bounds_mod
from psp_lang.inference import draw_args, evaluate, overflow
from psp_lang.inference.evaluate import TemplateEval
from psp_lang.inference.params import _convert, _convert_checked
from psp_lang.ir.program import ParamInfo

from .conftest import EXAMPLES

SPECIAL = [0.0, -0.0, 1.0, -1.0, 0.5, 2.0, 1e-320, -1e-320, 1e-101, 1e-99, 1e99, 1e101, 1e-200, 1e200, 1e308,
           -1e308, math.inf, -math.inf, math.nan, 3.0, -2.5, 1e-13, 1e-12]


def _value(rng: np.random.Generator) -> float:
    if rng.random() < 0.35:
        return float(SPECIAL[int(rng.integers(len(SPECIAL)))])
    return float(rng.normal() * 10.0 ** rng.integers(-3, 4))


def _bits(a: Any) -> bytes:
    return np.ascontiguousarray(np.asarray(a, dtype=np.float64)).tobytes()


ONE = {"below": "bool F(double c, double t, double m, double v) { z = Gaussian(m, v); return c * z < t; }",
       "above": "bool F(double c, double t, double m, double v) { z = Gaussian(m, v); return c * z > t; }"}


@pytest.mark.parametrize("side", sorted(ONE))
def test_one_instance_floats_equal_the_vector_path(side: str) -> None:
    """GuardedLiteral._run_one (one candidate, one instance) against run's vector path (two identical
    candidates) and, where it takes the row, against TemplateEval; with and without an exact point mass."""
    prog = psp_lang.load(source=ONE[side])
    qp = prog.compiled({"c": 1.0, "t": 0.0, "m": 0.0, "v": 1.0})
    (lean,), (tmpl,) = qp.bounds.whole.lean, qp.bounds.whole.templates
    assert lean is not None and len(set(lean.idx1.tolist())) == 5
    base = qp.evaluate({"c": 1.0, "t": 0.0, "m": 0.0, "v": 1.0}, None, None)
    rng = np.random.default_rng(11)
    taken = 0
    for k in range(3000):
        row = base.copy()
        row[lean.idx1] = [_value(rng) for _ in range(5)]  # t, mag, c, m, var
        if k % 3 == 0:
            row[lean.idx1[4]] = 0.0  # a point mass
        if k % 5 == 0:
            row[lean.idx1[1]] = 0.0  # no rounding magnitude
        for exact in (False, True):
            lean.exact[0] = exact
            p1, q1, r1 = lean.run(row[None, :])
            p2, q2, r2 = lean.run(np.stack([row, row]))
            assert len(r1) == len(r2), (row[lean.idx1], exact)
            if not len(r1):
                assert _bits(p1) == _bits(p2[:1]) and _bits(q1) == _bits(q2[:1]), (row[lean.idx1], exact)
                if not exact:
                    taken += 1
                    pg, qg = TemplateEval(qp.plan, tmpl, row[None, :], set()).run()
                    assert _bits(p1) == _bits(pg) and _bits(q1) == _bits(qg), row[lean.idx1]
        lean.exact[0] = False
    assert taken > 300


GUARDED = ("bool F(double[] h, double[] m, double v, double th) { bool s = True;"
           " for (int i = 0; i < h.Length; i++) { x = Gaussian(m[i], i * v); s = s && (!(h[i] > th) || x > 0.0); }"
           " return s; }")


def test_point_mass_rows_in_floats_equal_the_vector_test(monkeypatch: pytest.MonkeyPatch) -> None:
    """run's point-mass decision on its few rows not fine, in floats, against the vector test on all rows
    (forced by _FEW_ROWS = -1); one candidate and a batch of three."""
    prog = psp_lang.load(source=GUARDED)
    rng = np.random.default_rng(5)
    for _ in range(300):
        n = int(rng.integers(1, 12))
        p = {"h": rng.normal(0, 1, n), "m": np.array([_value(rng) for _ in range(n)]),
             "v": float(rng.choice([0.0, 1.0, 1e-300, 1e300, 0.3])), "th": float(rng.normal())}
        p["m"] = np.where(np.isfinite(p["m"]), p["m"], 0.0)
        qp = prog.compiled(p)
        lean = qp.bounds.whole.lean[0]
        if lean is None:
            continue
        vals = qp.evaluate(p, None, None)[None, :]
        for v in (vals, np.concatenate([vals, vals * 0.5, vals])):
            a = lean.run(v)
            with monkeypatch.context() as mp:
                mp.setattr(evaluate, "_FEW_ROWS", -1)
                b = lean.run(v)
            assert all(_bits(x) == _bits(y) for x, y in zip(a[:2], b[:2])) and np.array_equal(a[2], b[2])


def _combine_reference(negated: bool, comp_p: np.ndarray, comp_q: np.ndarray,
                       notes: set[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """bounds._combine as it was before it was fused (the reference the fused forms must equal)."""
    lower = np.multiply.reduce(comp_p, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        fail_lo = -np.expm1(np.add.reduce(np.log1p(-np.minimum(comp_q, 1.0)), axis=1))
        fail_upper = -np.expm1(np.add.reduce(np.log1p(-np.minimum(1.0 - comp_p, 1.0)), axis=1))
    upper = 1.0 - fail_lo
    if negated:
        lower, upper = 1.0 - upper, 1.0 - lower
        fail_upper = 1.0 - lower
    if np.isnan(np.add.reduce(lower + upper + fail_upper)):
        nan_lo, nan_hi = np.isnan(lower), np.isnan(upper) | np.isnan(fail_upper)
        if nan_lo.any() or nan_hi.any():
            notes.add(D.bound_arith_nan())
        lower, upper = np.where(nan_lo, 0.0, lower), np.where(nan_hi, 1.0, upper)
        fail_upper = np.where(nan_lo | np.isnan(fail_upper), 1.0 - lower, fail_upper)
    lower = np.minimum(np.maximum(lower, 0.0), 1.0)
    upper = np.minimum(np.maximum(np.maximum(upper, lower), 0.0), 1.0)
    fail_upper = np.minimum(np.maximum(fail_upper, 0.0), 1.0)
    return lower, upper, fail_upper


class _Plan:
    def __init__(self, negated: bool) -> None:
        self.negated = negated


def test_combine_equals_its_reference() -> None:
    """The fused _combine (and its one-value form) against the unfused reference, bit for bit, notes too."""
    rng = np.random.default_rng(7)
    probs = [0.0, -0.0, 1.0, 1.0 - 1e-16, 1e-300, 0.5, 1.5, -0.2, math.nan, math.inf, -math.inf, 1e-17, 0.999]
    for k in range(3000):
        shape = (1, 1) if k % 2 else (int(rng.integers(1, 4)), int(rng.integers(0, 12)))
        cp, cq = (np.where(rng.random(shape) < 0.3, np.array(probs)[rng.integers(len(probs), size=shape)],
                           rng.random(shape)) for _ in range(2))
        for negated in (False, True):
            n1: set[str] = set()
            n2: set[str] = set()
            with np.errstate(all="ignore"):
                got = bounds_mod._combine(_Plan(negated), cp.copy(), cq.copy(), n1)  # type: ignore[arg-type]
                ref = _combine_reference(negated, cp, cq, n2)
            assert all(_bits(a) == _bits(b) for a, b in zip(got, ref)), (cp, cq, negated)
            assert n1 == n2


def test_overflow_quick_tests_equal_the_vector_test(monkeypatch: pytest.MonkeyPatch) -> None:
    """OverflowCheck's one-row float test and its float tail against the numpy test (forced by _FEW = -1):
    the same masses, bit for bit."""
    prog = psp_lang.load(source="bool F(double a, double v, double t) { z = Gaussian(a, v); y = Gaussian(t, v);"
                                " return z * 3.0 < t || y + a > 1.0; }")
    qp = prog.compiled({"a": 1.0, "v": 1.0, "t": 0.0})
    check = qp.bounds.overflow
    assert check is not None and len(check.quick) <= overflow._FEW
    base = qp.evaluate({"a": 1.0, "v": 1.0, "t": 0.0}, None, None)
    rng = np.random.default_rng(9)
    cols = np.unique(check.quick)
    for _ in range(2000):
        row = base.copy()
        row[cols] = [_value(rng) if rng.random() < 0.5 else abs(_value(rng)) for _ in cols]
        a = check.mass(row[None, :])
        with monkeypatch.context() as mp:
            mp.setattr(overflow, "_FEW", -1)
            b = check.mass(row[None, :])
            c = check.mass(np.stack([row, row]))
        assert _bits(a) == _bits(b) == _bits(c[:1])


def test_quick_draw_check_accepts_only_what_check_accepts() -> None:
    """QuickCheck.ok (one gather) says True only where draw_args.check finds nothing, on random arguments
    of every family with rules (and False wherever check refuses)."""
    src = ("bool F(double m, double v, double p, double a, double b, double r, double k) {"
           " x = Gaussian(m, v); c = Bernoulli(p); y = Beta(a, b); g = Gamma(k, r); e = Exponential(r);"
           " n = Poisson(r); return x > 0.0 && c && y < 0.5 && g > 1.0 && e < 2.0 && n > 1; }")
    prog = psp_lang.load(source=src)
    names = ["m", "v", "p", "a", "b", "r", "k"]
    good = dict.fromkeys(names, 0.5)
    qp = prog.compiled(good)
    base = qp.evaluate(good, None, None)
    slots = {p.name: int(qp.plan.det.params[p.name][0][0]) for p in qp.ir.params}
    rng = np.random.default_rng(13)
    accepted = 0
    for _ in range(2000):
        row = base.copy()
        for name in names:
            if rng.random() < 0.3:
                row[slots[name]] = _value(rng)
        row = qp.plan.det.run({n: np.array(row[slots[n]]) for n in names})
        ok = qp.draw_quick.ok(row)
        try:
            draw_args.check(qp.ir, qp.draws, row, None)
            refused = False
        except D.CompileError:
            refused = True
        assert not (ok and refused)
        assert ok or refused  # (for these families the quick check is exact)
        accepted += ok
    assert accepted > 100


def test_plain_args_only_where_the_checks_pass() -> None:
    values: list[object] = [0.0, -0.0, 1.0, 0.95, 1.5, -0.1, math.nan, math.inf, 1e-300, 0, 1, 10, -1, True,
                            np.float64(0.5), "0.5", None, 2**70, 1e6, 1e9]
    rng = np.random.default_rng(17)
    for _ in range(3000):
        args = [values[int(rng.integers(len(values)))] for _ in range(6)]
        stop = ["width", "verdict", "other", 3][int(rng.integers(4))]
        threshold, samples, seed, confidence, budget, tolerance = args
        if rng.random() < 0.5:
            seed = None
        plain = api._plain_args(threshold, samples, seed, confidence, budget, tolerance, stop)
        try:
            api.check_query_args(threshold, samples, seed, confidence)
            api.check_refine_args(budget, tolerance, stop)
            passed = True
        except D.CompileError:
            passed = False
        assert passed or not plain, (args, stop)


def test_plain_float_parameter_equals_the_checked_path() -> None:
    span = psp_lang.load(source="bool F(double a) { return a > 0.0; }").compiled({"a": 1.0}).ir.params[0].span
    p = ParamInfo("v", "double", (), span, None)
    for x in SPECIAL + [5e-324, -5e-324, 1.7976931348623157e308]:
        fast, slow = _convert(p, x), _convert_checked(p, x)
        assert fast[0] == slow[0]
        if slow[1] is not None:
            assert fast[1] is not None and fast[1].shape == () and _bits(fast[1]) == _bits(slow[1])


def _calls(prog: psp_lang.Program, p: dict[str, Any]) -> Counter[str]:
    prog.query(p)
    cnt: Counter[str] = Counter()

    def prof(frame: Any, event: str, arg: Any) -> None:
        if event in ("call", "c_call"):
            cnt[event] += 1

    sys.setprofile(prof)
    try:
        prog.query(p)
    finally:
        sys.setprofile(None)
    return cnt


def test_a_warm_query_makes_few_calls() -> None:
    """Structural: a one-comparison program's warm query and Figure 2's (T = 300, JSON lists) make few
    Python and C-level calls (they were 80 and 118, and 115 and 185, before this work)."""
    one = _calls(psp_lang.load(source="bool F(double a) { z = Gaussian(a, 1.0); return z > 0.0; }"), {"a": 1.0})
    assert one["call"] <= 50 and one["c_call"] <= 80, one
    T = 300
    fig2 = {"height": np.where((np.arange(T) // 7) % 3 == 1, 12.0, 6.0).tolist(),
            "logbatteryLevel": (4 - 1.5 * np.arange(T) / T).tolist(), "variance": 0.002, "heightThresh": 10.0,
            "batteryThresh": 2.0}
    two = _calls(psp_lang.load(EXAMPLES / "battery_aware_flight.psp"), fig2)
    assert two["call"] <= 105 and two["c_call"] <= 175, two
