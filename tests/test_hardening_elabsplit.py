"""The elaborator as a package: families come from distributions.FAMILIES, constant folding from operators.py."""

from __future__ import annotations

import math

import numpy as np
import pytest

from psp_lang import distributions as Dist
from psp_lang import driver
from psp_lang import operators as O
from psp_lang.frontend.elaborate import ASSUMED_LENGTH, DEFAULT_MAX_UNROLL, elaborate
from psp_lang.ir import program as P


def _compile(text: str) -> driver.Compiled:
    return driver.compile_source(driver.source_from_bytes("t.psp", text.encode()))


def _errors(text: str) -> list[str]:
    with pytest.raises(driver.CompileError) as info:
        _compile(text)
    return [d.message for d in info.value.diagnostics]


def test_package_keeps_its_names() -> None:
    assert DEFAULT_MAX_UNROLL == P.MAX_GRAPH_NODES
    assert ASSUMED_LENGTH == 4
    assert callable(elaborate)
    assert Dist.covariance_problem(np.array([[1.0, 2.0], [0.0, 1.0]])).startswith("the covariance is not symmetric")


def test_a_registered_family_is_callable_with_no_other_change() -> None:
    Dist.register(Dist.Family("Rayleigh", "double", ("scale",), "test only",
                              (Dist.Rule(0, lambda v: v > 0, "the scale must be > 0"),),
                              lambda rng, a, shape: rng.rayleigh(a[0], shape)))
    try:
        ir = _compile("bool S(double s, double t) { r = Rayleigh(s); return r < t; }").ir
        draws = [n for n in ir.nodes if n.op == "rayleigh"]
        assert len(draws) == 1 and draws[0].level == P.RANDOM and draws[0].label == "r"
        assert ir.draws() == draws
        assert _errors("bool S(double t) { r = Rayleigh(0.0); return r < t; }") == [
            "Rayleigh: the scale must be > 0, found 0.0"]
        assert _errors("bool S(double t) { r = Rayleigh(1.0, 2.0); return r < t; }") == [
            "'Rayleigh' takes 1 argument (Rayleigh(scale)), but 2 were given"]
    finally:
        Dist.unregister("Rayleigh")
    assert "rayleigh" not in P.DRAWS


def test_upper_limit_rule_reads_as_too_large() -> None:
    assert _errors("bool S(double t) { n = Poisson(1e19); return n < t; }") == [
        "Poisson: the rate 1e+19 is too large (at most 1e+18: a count must fit in a 64-bit int)"]


@pytest.mark.parametrize(("op", "ty", "vals", "kind"), [
    ("idiv", "int", [1, 0], "int_division_by_zero"),
    ("mod", "int", [1, 0], "int_division_by_zero"),
    ("div", "double", [1.0, 0.0], "domain"),
    ("log", "double", [0.0], "domain"),
    ("mul", "int", [2**32, 2**32], "int_overflow"),
    ("exp", "double", [1000.0], "double_overflow"),
    ("mul", "double", [1e300, 1e300], "double_overflow"),
])
def test_fold_value_raises_one_kind_per_problem(op: str, ty: str, vals: list[object], kind: str) -> None:
    with pytest.raises(O.FoldError) as info:
        O.fold_value(op, ty, vals)
    assert info.value.kind == kind


def test_fold_agrees_with_vec() -> None:
    """Python-scalar folding and the vectorised meaning give the same values (C division and modulo)."""
    ints = [(-7, 2), (7, -2), (-7, -2), (6, 3), (0, 5)]
    for op in ("add", "sub", "mul", "idiv", "mod", "lt", "le", "gt", "ge", "eq", "ne", "min", "max"):
        for a, b in ints:
            folded = O.fold_value(op, "int" if O.OPERATORS[op].kind == "arith" else "double", [a, b])
            assert folded == O.OPERATORS[op].vec(np.float64(a), np.float64(b)), (op, a, b)
    for op in ("abs", "sqrt", "exp", "log", "sin", "cos", "tan", "floor", "ceil", "neg"):
        assert math.isclose(O.fold_value(op, "double", [2.5]), float(O.OPERATORS[op].vec(np.float64(2.5))))


def test_ir_op_tables_are_derived_and_unchanged() -> None:
    assert P.ARITH == ("add", "sub", "mul", "div", "idiv", "mod", "neg")
    assert P.COMPARE == ("lt", "le", "gt", "ge", "eq", "ne")
    assert P.LOGIC == ("and", "or", "not")
    assert list(P.BUILTINS) == ["abs", "sqrt", "exp", "log", "sin", "cos", "tan", "atan2", "pow", "min", "max",
                                "floor", "ceil"]
    assert P.OPS[-7:] == ("gaussian", "bernoulli", "beta", "gamma", "exponential", "poisson", "mvn")
    assert set(P.DRAWS) == {"gaussian", "bernoulli", "beta", "gamma", "exponential", "poisson", "mvn"}
