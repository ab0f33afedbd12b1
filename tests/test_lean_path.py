"""The lean query path: JSON lists and numpy arrays give identical results, single queries equal batches,
the vectorised parameter checks accept and refuse exactly what the element checks do (same messages),
the guarded-literal form of a template equals the general evaluation, and a warm query's work does not
grow with T (structural: counts of templates and of Python calls, not timings)."""

from __future__ import annotations

import cProfile
import json
import pstats
from typing import Any

import numpy as np
import pytest

import psp_lang
from psp_lang import diagnostics as D
from psp_lang.inference.evaluate import GuardedLiteral, TemplateEval
from psp_lang.inference.params import _convert, _convert_checked
from psp_lang.ir.program import ParamInfo

from .conftest import EXAMPLES

FILES = {"fig1": "avoid_obstacle_any.psp", "fig2": "battery_aware_flight.psp", "fig3": "avoid_car_crash.psp"}


def params(name: str, T: int, seed: int = 0) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    if name == "fig1":
        x = np.stack([1.0 + 0.05 * np.arange(T), 0.8 * np.sin(np.arange(T) / max(T, 10) * 3) - 0.2], axis=1)
        return {"x": x + rng.normal(0, 0.01, x.shape), "Mu": np.array([1.0, 0.6]),
                "Sigma": np.array([[0.04, 0.01], [0.01, 0.09]])}
    if name == "fig2":
        return {"height": np.where((np.arange(T) // 7) % 3 == 1, 12.0, 6.0),
                "logbatteryLevel": 4 - 1.5 * np.arange(T) / T + rng.normal(0, 0.01, T),
                "variance": 0.002, "heightThresh": 10.0, "batteryThresh": 2.0}
    t = 0.1 * np.arange(T)
    return {"x": 3 * t, "y": 0.3 * np.sin(t) + rng.normal(0, 0.01, T), "t": t, "mu_x": 6.0, "mu_y": 3.2,
            "mu_sx": 2.5, "mu_sy": 0.0, "sigma_sq": 0.05, "Thresh": 1.5}


def as_json(p: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = json.loads(json.dumps({k: (v.tolist() if isinstance(v, np.ndarray) else v)
                                                for k, v in p.items()}))
    return out


@pytest.mark.parametrize("name", sorted(FILES))
def test_json_numpy_single_batch_identical(name: str) -> None:
    prog = psp_lang.load(EXAMPLES / FILES[name])
    cands = [params(name, 40, seed) for seed in range(3)]
    batch = prog.query_batch([as_json(p) for p in cands])
    for k, p in enumerate(cands):
        a, b = prog.query(as_json(p)), prog.query(p)
        assert (a.lower_bound, a.upper_bound, a.method, a.notes) == (b.lower_bound, b.upper_bound, b.method, b.notes)
        assert [str(r) for r in a.risks] == [str(r) for r in b.risks]
        assert [str(c) for c in a.components] == [str(c) for c in b.components]
        assert (batch.lower_bound[k], batch.upper_bound[k]) == (a.lower_bound, a.upper_bound)


def test_risks_built_only_when_read() -> None:
    prog = psp_lang.load(EXAMPLES / FILES["fig2"])
    r = prog.query(params("fig2", 30))
    assert "_lazy_risks" in r.__dict__ and callable(r.__dict__["_lazy_risks"])
    first = r.risks
    assert first and r.risks is first and r.to_json()["risks"][0]["fail_upper"] == first[0].fail_upper
    assert prog.query(params("fig2", 30), explain=False).risks == []


def _info(base: str, shape: tuple[int, ...], value: int | None = None) -> ParamInfo:
    prog = psp_lang.load(source="bool F(double a) { return a > 0.0; }")
    span = prog.compiled({"a": 1.0}).ir.params[0].span
    return ParamInfo("v", base, shape, span, value)


VALUES: list[Any] = [
    [0.5, 1.5], [1, 2], [1, 2.5], [True, 0.6], [0.6, False], [[1.0, 2.0]], [1.0], [1.0, 2.0, 3.0],
    [1.0, "a"], [1.0, None], [float("inf"), 1.0], [float("nan"), 1.0], [2**63, 1], [2**63 - 1, 0],
    [-(2**63), 0], [-(2**63) - 1, 0], [10**400, 1], [1e308, -1e308], [np.float64(1.0), 2.0], (0.5, 1.5),
    [[1.0], [2.0]], [[1.0, 2.0], [3.0]], [], [True, False], [np.bool_(True), False], 1.0, "x", None,
    [1.0, [2.0]], [1e-320, 0.0],
    [[1.0, 2.0], [3.0, 4.0]], [[1, 2], (3.0, 4.0)], [[True, 1.0], [2.0, 3.0]], [[1.0, 2.0], [3.0, [4.0]]],
    [[1.0, 2.0], [3.0, None]], [[1.0, 2.0], "ab"], [[1.0, 2.0], [3.0, 4.0, 5.0]], [[2**63, 1], [0, 0]],
]


@pytest.mark.parametrize("base", ["double", "int", "bool"])
@pytest.mark.parametrize("v", VALUES, ids=range(len(VALUES)))
def test_fast_checks_equal_element_checks(base: str, v: Any) -> None:
    """The vectorised conversion accepts exactly what the element-by-element checks accept, with the same
    values, and leaves every refusal (and its message) to them."""
    for shape in ((2,), (1, 2), (2, 2), (0, 2), ()):
        p = _info(base, shape)
        fast, slow = _convert(p, v), _convert_checked(p, v)
        assert fast[0] == slow[0]
        if slow[1] is None:
            assert fast[1] is None
        else:
            assert fast[1] is not None and fast[1].dtype == slow[1].dtype and np.array_equal(fast[1], slow[1])
    scalar = _info(base, ())
    for x in (1.0, 3, True, 2**70, float("nan"), "s"):
        assert _convert(scalar, x)[0] == _convert_checked(scalar, x)[0]


def test_bind_batch_refuses_a_bool_among_numbers() -> None:
    prog = psp_lang.load(source="bool F(double[2] a) { z = Gaussian(a[0], 1.0); return z > a[1]; }")
    for bad in ([{"a": [True, 0.6]}], [{"a": [0.1, 0.6]}, {"a": [True, 0.6]}],
                [{"a": np.array([0.1, 0.6])}, {"a": np.array([True, False])}]):
        with pytest.raises(D.CompileError) as single:
            prog.query(bad[-1])
        with pytest.raises(D.CompileError) as batch:
            prog.query_batch(bad)
        (s,), (b,) = single.value.diagnostics, batch.value.diagnostics
        assert s.message == b.message and "found" in s.message and s.code == b.code
        assert D.in_candidate(len(bad) - 1) in b.notes
    ok = prog.query_batch([{"a": [0.1, 0.6]}, {"a": np.array([0.2, 0.5])}, {"a": (1, 0)}])
    assert len(ok) == 3 and ok[2].lower_bound == prog.query({"a": [1.0, 0.0]}).lower_bound


def _generic_vs_lean(prog: psp_lang.Program, p: dict[str, Any]) -> int:
    qp = prog.compiled(p)
    vals = qp.evaluate(p, None, None)[None]
    used = 0
    for ti, t in enumerate(qp.bounds.whole.templates):
        lean = qp.bounds.whole.lean[ti]
        if lean is None:
            continue
        used += 1
        pg, qg = TemplateEval(qp.plan, t, vals, set()).run()
        pl, ql, rest = lean.run(vals)
        ok = np.ones(len(pl), dtype=bool)
        ok[rest] = False
        assert np.array_equal(pl[ok], pg[ok]) and np.array_equal(ql[ok], qg[ok])
    return used


def test_guarded_literal_equals_the_general_evaluation() -> None:
    src = ("bool F(double[] m, double[] v, bool[] g, double t) { bool ok = True;"
           " for (int i = 0; i < m.GetLength(0); i++) { z = Gaussian(m[i], v[i]); ok = ok && (g[i] || z < t); }"
           " return ok; }")
    prog = psp_lang.load(source=src)
    rng = np.random.default_rng(3)
    for scale in (1.0, 1e-90, 1e90):
        n = 50
        p = {"m": rng.normal(0, 2, n) * scale, "v": rng.uniform(0.1, 4, n) * scale**2,
             "g": rng.random(n) < 0.3, "t": 0.5 * scale}
        assert _generic_vs_lean(prog, p) == 1
        r = prog.query(p)
        assert 0.0 <= r.lower_bound <= r.upper_bound <= 1.0


def test_guarded_literal_point_masses_and_fallback() -> None:
    """Figure 2's first step has variance 0: decided as exact_1d decides it; a point mass at its threshold
    or a magnitude beyond 1e100 goes to the general evaluation; results stay within 1e-15 of it."""
    prog = psp_lang.load(EXAMPLES / FILES["fig2"])
    for variance, thresh, level in ((0.002, 2.0, 1.0), (0.0, 4.0, 1.0), (1e-300, 2.0, 1.0), (0.002, 2.0, 1e120)):
        p = params("fig2", 25)
        p.update(variance=variance, batteryThresh=thresh)
        p["logbatteryLevel"] = np.where(np.arange(25) == 3, 4.0, p["logbatteryLevel"]) * level
        qp = prog.compiled(p)
        vals = qp.evaluate(p, None, None)[None]
        for ti, t in enumerate(qp.bounds.whole.templates):
            lean = qp.bounds.whole.lean[ti]
            assert lean is not None
            pg, qg = TemplateEval(qp.plan, t, vals, set()).run()
            pl, ql, rest = lean.run(vals)
            ok = np.ones(len(pl), dtype=bool)
            ok[rest] = False
            assert np.all(np.abs(pl[ok] - pg[ok]) <= 1e-15) and np.all(np.abs(ql[ok] - qg[ok]) <= 1e-15)
        single = prog.query(p)
        assert single.lower_bound <= single.upper_bound


def _calls(prog: psp_lang.Program, p: dict[str, Any], n: int = 5) -> float:
    prog.query(p)
    pr = cProfile.Profile()
    pr.enable()
    for _ in range(n):
        prog.query(p)
    pr.disable()
    return pstats.Stats(pr).total_calls / n  # type: ignore[attr-defined, no-any-return]


@pytest.mark.parametrize("name", ["fig1", "fig2"])
def test_query_work_independent_of_T(name: str) -> None:
    """Structural linear scaling: the templates and the Python calls of a warm query do not grow with T
    (only the numpy arrays do)."""
    prog = psp_lang.load(EXAMPLES / FILES[name])
    small, large = params(name, 40), params(name, 400)
    assert len(prog.compiled(small).bounds.whole.templates) == len(prog.compiled(large).bounds.whole.templates)
    assert _calls(prog, as_json(large)) <= 1.1 * _calls(prog, as_json(small))  # T grew 10x


def test_lean_form_declines_other_shapes() -> None:
    prog = psp_lang.load(EXAMPLES / FILES["fig3"])
    qp = prog.compiled(params("fig3", 20))
    assert all(GuardedLiteral.of(qp.plan, t) is None for t in qp.bounds.chains.pairs.templates)


@pytest.mark.parametrize(("expr", "truth"), [
    ("-x > 1.0", 0.06680720126885807),  # Pr(x < -1), x ~ N(0.5, 1): Phi(-1.5)
    ("x * 2.0 > 1.0", 0.5),  # Pr(x > 0.5)
    ("x * -3.0 < 1.5", 0.8413447460685429),  # Pr(x > -0.5): Phi(1)
    ("x / 4.0 > 0.25", 0.3085375387259869),  # Pr(x > 1): Phi(-0.5)
])
def test_guarded_literal_scaled_coefficients(expr: str, truth: float) -> None:
    """The lean path standardises the direction (coefficient 1), and the atom's coefficient divides the
    threshold: a negated or scaled draw is measured at its own threshold (review: -x > 1 was 0.3085)."""
    prog = psp_lang.load(source=f"bool F(double m) {{ double x ~ Gaussian(m, 1.0); return {expr}; }}")
    r = prog.query({"m": 0.5})
    assert r.lower_bound <= truth <= r.upper_bound and r.upper_bound - r.lower_bound < 1e-9
    g = prog.query({"m": 0.5}, explain=False)  # and through a guard (Figure 2's shape)
    guarded = psp_lang.load(source=f"bool F(double m, bool g) {{ double x ~ Gaussian(m, 1.0); return g || {expr}; }}")
    assert abs(guarded.query({"m": 0.5, "g": False}).lower_bound - g.lower_bound) < 1e-15
