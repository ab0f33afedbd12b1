"""Hardening of the elaborator: 64-bit ints, finite doubles, bounded unrolling and inputs, built-in names,
long operator chains and constant distribution arguments. Every bad input is a located error (exit 2)."""

from __future__ import annotations

import dataclasses
import resource
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from psp_lang import driver
from psp_lang.cli import main
from psp_lang.diagnostics import CompileError, Diagnostic, render
from psp_lang.frontend import ast as A
from psp_lang.frontend.parse import parse
from psp_lang.source import SourceFile

from .conftest import ROOT

INT64_MAX = 2**63 - 1


def _compile(text: str, **kw: Any) -> driver.Compilation:
    return driver.compile_source(SourceFile("t.psp", text), **kw)


def _errors(text: str, **kw: Any) -> list[Diagnostic]:
    with pytest.raises(CompileError) as info:
        _compile(text, **kw)
    diags = info.value.diagnostics
    assert diags
    for d in diags:
        assert d.code != "X900", render(d, info.value.source)
        render(d, info.value.source)
    return diags


def _one(text: str, **kw: Any) -> Diagnostic:
    diags = _errors(text, **kw)
    assert len(diags) == 1, [d.message for d in diags]
    return diags[0]


def _at(text: str, d: Diagnostic, fragment: str, start: int = 0) -> None:
    """The diagnostic points at the first occurrence of ``fragment`` in ``text`` (from ``start``)."""
    i = text.index(fragment, start)
    line = text.count("\n", 0, i) + 1
    col = i - (text.rfind("\n", 0, i) + 1) + 1
    assert (d.span.line, d.span.col) == (line, col), (d.span, d.message)


def _entry(body: str, params: str = "double x") -> str:
    return f"bool S({params}) {{\n{body}\n  return x > 0;\n}}\n"


# --- 1. ints are 64-bit machine integers ----------------------------------------------------

def test_int_overflow_in_a_loop_is_a_located_error_not_a_huge_integer() -> None:
    src = _entry("  int k = 2;\n  for (int i = 0; i < 40; i++) { k = k * k; }\n  double y = k;")
    t = time.perf_counter()
    d = _one(src)
    assert time.perf_counter() - t < 5
    assert d.message == ("integer overflow: 4294967296 * 4294967296 does not fit in a 64-bit int (i = 5)")
    assert d.help and "double" in d.help
    _at(src, d, "k * k")


@pytest.mark.parametrize("expr, text", [
    ("9223372036854775807 + 1", "9223372036854775807 + 1"),
    ("-9223372036854775807 - 2", "-9223372036854775807 - 2"),
    ("3037000500 * 3037000500", "3037000500 * 3037000500"),
    ("(-9223372036854775807 - 1) / -1", "-9223372036854775808 / -1"),
    ("-(-9223372036854775807 - 1)", "-(-9223372036854775808)"),
    ("abs(-9223372036854775807 - 1)", "abs(-9223372036854775808)"),
])
def test_int_overflow_siblings(expr: str, text: str) -> None:
    src = _entry(f"  int k = {expr};")
    d = _one(src)
    assert d.message == f"integer overflow: {text} does not fit in a 64-bit int"
    assert "64-bit" in d.notes[0]


def test_int64_extremes_fit() -> None:
    ir = _compile(_entry("  int a = 9223372036854775807;\n  int b = -9223372036854775807 - 1;\n"
                         "  x = x + a + b;")).ir
    assert ir is not None


def test_int_literal_too_large() -> None:
    src = _entry("  int k = 9223372036854775808;")
    d = _one(src)
    assert "does not fit in a 64-bit int" in d.message  # the parser's check (P008) comes first
    _at(src, d, "9223372036854775808")


def test_a_5000_digit_literal_is_the_same_located_error() -> None:
    for lit in ("9" * 5000, "1" + "0" * 30):
        d = _one(_entry(f"  int k = {lit};"))
        assert d.code == "P008" and (d.span.line, d.span.col) == (2, 11)
    d = _one(_entry(f"  double k = {'9' * 5000}.0;"))
    assert d.code == "P009"


def test_loop_variable_overflowing_on_its_last_step() -> None:
    src = _entry("  for (int i = 9223372036854775800; i < 9223372036854775807; i += 5) { x = x + 1; }")
    d = _one(src)
    assert d.message.startswith("integer overflow: the last step of 'i', 9223372036854775805 + 5,")


# --- 2. constant doubles stay finite ---------------------------------------------------------

@pytest.mark.parametrize("expr, message", [
    ("1.0 / 0.0", "division by zero: 1.0 / 0.0"),
    ("0.0 / 0.0", "division by zero: 0.0 / 0.0"),
    ("1 / 0.0", "division by zero: 1 / 0.0"),
    ("log(-1.0)", "log of a negative number: log(-1.0)"),
    ("log(0.0)", "log of zero: log(0.0)"),
    ("sqrt(-1.0)", "sqrt of a negative number: sqrt(-1.0)"),
    ("pow(-8.0, 0.5)", "pow of a negative number to a non-integer power: pow(-8.0, 0.5)"),
    ("pow(0.0, -1.0)", "pow of zero to a negative power: pow(0.0, -1.0)"),
    ("exp(1000.0)", "exp(1000.0) overflows a double (the largest is about 1.8e308)"),
    ("pow(10.0, 400.0)", "pow(10.0, 400.0) overflows a double (the largest is about 1.8e308)"),
    ("1e300 * 1e300", "1e+300 * 1e+300 overflows a double (the largest is about 1.8e308)"),
    ("1e308 + 1e308", "1e+308 + 1e+308 overflows a double (the largest is about 1.8e308)"),
    ("-1e308 - 1e308", "-1e+308 - 1e+308 overflows a double (the largest is about 1.8e308)"),
    ("1e300 / 1e-300", "1e+300 / 1e-300 overflows a double (the largest is about 1.8e308)"),
    ("1e400", "the number 1e400 is too large for a double (it would be infinite)"),
])
def test_constant_double_errors_name_the_operation_and_value(expr: str, message: str) -> None:
    src = _entry(f"  double y = {expr};\n  x = x + y;")
    d = _one(src)
    assert d.message == message
    _at(src, d, expr)


def test_constant_double_error_inside_a_loop_names_the_iteration() -> None:
    src = _entry("  double y = 1.0;\n  for (int i = 0; i < 10; i++) { y = y * 1e100; }\n  x = x + y;")
    d = _one(src)
    assert d.message.endswith("overflows a double (the largest is about 1.8e308) (i = 3)")


def test_finite_results_and_runtime_values_still_compile() -> None:
    ir = _compile(_entry("  double a = exp(-1000.0) + log(1.0) + sqrt(0.0) + pow(-8.0, 3.0) + 1.0 / 3.0;\n"
                         "  double b = log(x) + sqrt(x) + 1.0 / x;\n  x = a + b;")).ir
    assert ir is not None


# --- 3. loop bounds and local arrays ---------------------------------------------------------

@pytest.mark.parametrize("head, code, fragment", [
    ("int i = 0; i < 1e30; i++", "D403", "the loop bound must be an int, found double"),
    ("int i = 0; i < 2.5; i++", "D403", "the loop bound must be an int, found double"),
    ("int i = 0; i < 9223372036854775807; i++", "D406", "runs 9,223,372,036,854,775,807 times"),
    ("int i = 0; i <= 9223372036854775807; i++", "D406", "runs 9,223,372,036,854,775,808 times"),
    ("int i = 9223372036854775807; i > -9223372036854775807 - 1; i--", "D406", "times"),
    ("int i = -9223372036854775807; i < 9223372036854775807; i += 2", "D406", "times"),
    ("int i = 0; i < 10000000000000000000; i++", "P008", "does not fit in a 64-bit int"),
])
def test_huge_or_double_loop_bounds_are_located_errors(head: str, code: str, fragment: str) -> None:
    d = _one(_entry(f"  for ({head}) {{ x = x + 1; }}"))
    assert d.code == code and fragment in d.message


def test_nested_huge_loops_stop_before_unrolling() -> None:
    src = _entry("  for (int i = 0; i < 1000000; i++) {\n    for (int j = 0; j < 1000000; j++) { x = x + 1; }\n  }")
    t = time.perf_counter()
    d = _one(src)
    assert time.perf_counter() - t < 5
    assert d.code == "D406" and "--max-unroll" in (d.help or "")


@pytest.mark.parametrize("decl", ["double[9223372036854775807] a;", "double[3037000500, 3037000500] a;",
                                  "int[100000, 100000] a;"])
def test_huge_local_arrays_are_checked_before_allocating(decl: str) -> None:
    src = _entry(f"  {decl}")
    d = _one(src)
    assert d.code == "D406" and "elements" in d.message
    _at(src, d, decl.split()[0])


def test_local_arrays_in_a_loop_count_against_the_limit() -> None:
    d = _one(_entry("  for (int i = 0; i < 100; i++) { double[1000] a; x = x + a[0]; }"), max_unroll=50_000)
    assert d.code == "D406"


def test_statements_and_calls_that_compute_nothing_still_count() -> None:
    # a loop of no-op statements, and calls that multiply (2^30 inlined calls) without creating a node
    d = _one(_entry("  double y = x;\n  for (int i = 0; i < 1000000; i++) { y = x; y = x; y = x; }"),
             max_unroll=10_000)
    assert d.code == "D406"
    fs = ["double f0(double a) { return a; }"]
    fs += [f"double f{k}(double a) {{ return f{k - 1}(f{k - 1}(a)); }}" for k in range(1, 31)]
    t = time.perf_counter()
    d = _one("\n".join(fs) + "\nbool S(double x) { return f30(x) > 0; }", max_unroll=10_000)
    assert d.code == "D406" and time.perf_counter() - t < 10


# --- 4. shapes and parameters ----------------------------------------------------------------

def _limited(code: str) -> subprocess.CompletedProcess[str]:
    """Run ``code`` in a fresh interpreter limited to 2 GiB of address space and 120 s."""
    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30))
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                          preexec_fn=limit, cwd=ROOT, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})


def test_huge_shapes_are_rejected_before_allocating(tmp_path: Path) -> None:
    psp = tmp_path / "m.psp"
    psp.write_text("bool S(double[,] x) { return x[0, 0] > 0; }\n")
    r = _limited("import sys\nfrom psp_lang.cli import main\n"
                 f"sys.argv = ['pspc', 'compile', {str(psp)!r}, '--shape', 'x=1000000000,2']\nmain()")
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith(f"{psp}:1:18: error: parameter 'x' has 2,000,000,000 elements, more than the "
                               "limit of 1,000,000\n"), r.stderr
    assert "--max-unroll" in r.stderr and "Traceback" not in r.stderr


def test_parameter_elements_are_counted_together() -> None:
    d = _one("bool S(double[] a, double[] b) { return a[0] > b[0]; }", shapes={"a": (600,), "b": (600,)},
             max_unroll=1000)
    assert d.message == ("parameter 'b' has 600 elements, which brings the parameters to 1,200 elements, "
                         "more than the limit of 1,000")
    assert _compile("bool S(double[] a, double[] b) { return a[0] > b[0]; }", shapes={"a": (600,), "b": (600,)},
                    max_unroll=2000).ir


@pytest.mark.parametrize("arg, fragment", [
    ("x=1e30", "'1e30' is not a whole number written in digits"),
    ("x=2.5", "'2.5' is not a whole number written in digits"),
    ("x=99999999999999999999", "does not fit in a 64-bit int"),
    ("x=" + "9" * 5000, "does not fit in a 64-bit int"),
    ("x=-3,2", "cannot be negative"),
])
def test_bad_shape_option_values_exit_2(arg: str, fragment: str, tmp_path: Path) -> None:
    psp = tmp_path / "m.psp"
    psp.write_text("bool S(double[] x) { return x[0] > 0; }\n")
    r = CliRunner().invoke(main, ["compile", str(psp), "--shape", arg])
    assert r.exit_code == 2, r.output
    assert fragment in r.output and "Traceback" not in r.output


def test_parse_shape_option() -> None:
    assert driver.parse_shape_option("x=300,2") == ("x", (300, 2))
    assert driver.parse_shape_option("N=-5") == ("N", (-5,))  # an int parameter's value may be negative
    assert driver.parse_shape_option(f"N={INT64_MAX}") == ("N", (INT64_MAX,))
    with pytest.raises(ValueError, match="64-bit"):
        driver.parse_shape_option(f"N={INT64_MAX + 1}")


def test_int_parameter_values_negative_and_huge() -> None:
    prog = "bool S(double x, int n) { double y = x + n; return y > 0; }"
    assert _compile(prog, shapes={"n": (-5,)}).ir.params[1].value == -5
    d = _one(prog, shapes={"n": 2**70})
    assert d.code == "I632" and "does not fit in a 64-bit int" in d.message
    d = _one(prog, params={"x": 1.0, "n": 2**70}, params_name="p.json")
    assert d.code == "I632" and "(in p.json)" in d.message
    d = _one(prog, params={"x": 1.0, "n": 10**40})
    assert "more than 10^30" in d.message
    for bad in [(-5,), 1e30, (2, -(10**40)), (True,)]:
        d = _one("bool S(double[] x) { return x[0] > 0; }", shapes={"x": bad})
        assert d.code == "I603" and "array sizes must be whole numbers >= 0" in d.message


def test_shape_of_a_double_scalar_is_an_error() -> None:
    d = _one("bool S(double x) { return x > 0; }", shapes={"x": (3,)})
    assert d.code == "I603" and "--shape cannot set it" in d.message


def test_huge_int_parameter_as_a_size_or_bound() -> None:
    d = _one("bool S(double x, int n) { double[n] a; return x > a[0]; }", shapes={"n": INT64_MAX})
    assert d.code == "D406"
    d = _one("bool S(double x, int n) { for (int i = 0; i <= n; i++) { x = x + 1; } return x > 0; }",
             shapes={"n": INT64_MAX})
    assert d.code == "D406"


# --- 5. built-in names -----------------------------------------------------------------------

@pytest.mark.parametrize("name, kind", [("abs", "function"), ("sqrt", "function"), ("min", "function"),
                                        ("len", "function"), ("Gaussian", "distribution"),
                                        ("Poisson", "distribution")])
def test_a_function_named_like_a_builtin_is_rejected(name: str, kind: str) -> None:
    src = f"double {name}(double a, double b) {{ return -a; }}\nbool S(double x) {{ return x > 0; }}\n"
    d = _one(src)
    assert d.message == f"'{name}' is a built-in {kind}; a function cannot be named '{name}'"
    assert d.help == f"rename the function, e.g. `my_{name}`"
    _at(src, d, name)
    assert _compile(src.replace(name, f"my_{name}")).ir


def test_builtin_named_entry_is_rejected() -> None:
    d = _one("bool abs(double x) { return x > 0; }")
    assert d.code == "S231"


# --- 6. long chains: no recursion per term ---------------------------------------------------

def _with_init(monkeypatch: pytest.MonkeyPatch, build: Any,
               text: str = "bool S(double x) { double y = x; return y > 0; }") -> SourceFile:
    """``bool S(double x) { double y = <build(x)>; return y > 0; }``, the initialiser built as an AST
    (so that the test does not depend on how the parser handles long chains), compiled by the driver."""
    src = SourceFile("t.psp", text)
    prog, errors = parse(src)
    assert prog is not None and not errors
    fn = prog.functions[0]
    decl = fn.body.stmts[0]
    assert isinstance(decl, A.VarDecl) and isinstance(decl.init, A.Name)
    body = dataclasses.replace(fn.body, stmts=(dataclasses.replace(decl, init=build(decl.init)),) + fn.body.stmts[1:])
    prog = dataclasses.replace(prog, functions=(dataclasses.replace(fn, body=body),))
    monkeypatch.setattr(driver, "parse", lambda source: (prog, []))
    return src


def _left_chain(x: A.Name, ops: list[str]) -> A.Expr:
    e: A.Expr = x
    for op in ops:
        e = A.Binary(op, e, x, x.span, x.span)
    return e


def test_a_5000_term_sum_compiles(monkeypatch: pytest.MonkeyPatch) -> None:
    src = _with_init(monkeypatch, lambda x: _left_chain(x, ["+"] * 4999))
    ir = driver.compile_source(src).ir
    assert sum(n.op == "add" for n in ir.nodes) == 4999


def test_long_mixed_chains_and_unary_runs_compile(monkeypatch: pytest.MonkeyPatch) -> None:
    src = _with_init(monkeypatch, lambda x: _left_chain(x, ["+", "-", "*", "/"] * 1500))
    assert len(driver.compile_source(src).ir.nodes) > 6000

    def negations(x: A.Name) -> A.Expr:
        e: A.Expr = x
        for _ in range(5000):
            e = A.Unary("-", e, x.span)
        return e
    src = _with_init(monkeypatch, negations)
    assert sum(n.op == "neg" for n in driver.compile_source(src).ir.nodes) == 5000


def test_a_chain_of_comparisons_and_logic(monkeypatch: pytest.MonkeyPatch) -> None:
    def conj(x: A.Name) -> A.Expr:
        e: A.Expr = A.Binary(">", x, x, x.span, x.span)
        for k in range(3000):
            e = A.Binary("&&" if k % 2 else "||", e, A.Binary("<", x, x, x.span, x.span), x.span, x.span)
        return e
    src = _with_init(monkeypatch, conj, "bool S(double x) { bool y = x; return y; }")
    assert driver.compile_source(src).ir
    src = _with_init(monkeypatch, conj)  # a bool chain where a double is declared: one plain type error
    with pytest.raises(CompileError) as info:
        driver.compile_source(src)
    assert [e.code for e in info.value.diagnostics] == ["T301"]


def test_deep_nesting_is_a_located_error_not_a_recursion_error(monkeypatch: pytest.MonkeyPatch) -> None:
    def nested(x: A.Name) -> A.Expr:
        e: A.Expr = x
        for _ in range(5000):
            e = A.Binary("*", x, e, x.span, x.span)  # x * (x * (x * ...))
        return e
    src = _with_init(monkeypatch, nested)
    with pytest.raises(CompileError) as info:
        driver.compile_source(src)
    [d] = info.value.diagnostics
    assert d.code == "D436" and (d.span.line, d.span.col) == (1, 20)


def test_moderate_nesting_compiles(monkeypatch: pytest.MonkeyPatch) -> None:
    def nested(x: A.Name) -> A.Expr:
        e: A.Expr = x
        for _ in range(200):
            e = A.Call("sqrt", (A.Binary("*", x, e, x.span, x.span),), x.span, x.span)
        return e
    src = _with_init(monkeypatch, nested)
    assert driver.compile_source(src).ir


# --- 7. constant distribution arguments ------------------------------------------------------

@pytest.mark.parametrize("call, at, message", [
    ("Poisson(1e20)", "1e20", "Poisson: the rate 1e+20 is too large (at most 1e+18: a count must fit in a 64-bit int)"),
    ("Poisson(-1)", "-1", "Poisson: the rate must be >= 0, found -1"),
    ("Beta(0, 1)", "0", "Beta: a must be > 0, found 0"),
    ("Beta(1, -2.5)", "-2.5", "Beta: b must be > 0, found -2.5"),
    ("Gamma(-1, 1)", "-1", "Gamma: the shape must be > 0, found -1"),
    ("Gamma(1, 0)", "0", "Gamma: the rate must be > 0, found 0"),
    ("Gamma(1, 1e-320)", "1e-320", "Gamma: the rate is so small that 1/rate overflows a double, found 1e-320"),
    ("Exponential(0)", "0", "Exponential: the rate must be > 0, found 0"),
    ("Exponential(1e-320)", "1e-320",
     "Exponential: the rate is so small that 1/rate overflows a double, found 1e-320"),
    ("Bernoulli(1.5)", "1.5", "Bernoulli: p must be between 0 and 1, found 1.5"),
    ("Gaussian(0, -1)", "-1", "Gaussian: the variance must be >= 0, found -1"),
    ("Poisson(exp(1000.0))", "exp", "exp(1000.0) overflows a double (the largest is about 1.8e308)"),
])
def test_invalid_constant_distribution_arguments(call: str, at: str, message: str) -> None:
    src = _entry(f"  v ~ {call};\n  x = x + v;")
    d = _one(src)
    assert d.message == message
    _at(src, d, at, src.index(call) + call.index("("))


def test_large_valid_poisson_rate_compiles() -> None:
    assert _compile(_entry("  v ~ Poisson(1e18);\n  x = x + v;")).ir


# --- 8. generated programs -------------------------------------------------------------------

_INTS = st.one_of(st.integers(0, 12), st.integers(-(2**64), 2**64), st.sampled_from([INT64_MAX, 2**63, 3037000500]))
_DOUBLES = st.one_of(st.floats(0, 10, allow_nan=False), st.sampled_from(["0.0", "1e300", "1e-300", "1e400",
                                                                          "1e-320", "2.5", "1e18", "1e20"]))


def _int_expr(depth: int) -> st.SearchStrategy[str]:
    leaf = st.one_of(_INTS.map(lambda v: f"({v})" if v < 0 else str(v)), st.just("n"), st.just("len(xs)"))
    if depth == 0:
        return leaf
    sub = _int_expr(depth - 1)
    return st.one_of(leaf, st.tuples(sub, st.sampled_from(["+", "-", "*", "/", "%"]), sub).map(
        lambda t: f"({t[0]} {t[1]} {t[2]})"), sub.map(lambda s: f"-({s})"),
        st.tuples(st.sampled_from(["abs", "min", "max"]), sub, sub).map(
            lambda t: f"{t[0]}({t[1]})" if t[0] == "abs" else f"{t[0]}({t[1]}, {t[2]})"))


def _double_expr(depth: int) -> st.SearchStrategy[str]:
    leaf = st.one_of(_DOUBLES.map(lambda v: repr(float(v)) if not isinstance(v, str) else v), st.just("x"),
                     _int_expr(0), st.just("xs[0]"))
    if depth == 0:
        return leaf
    sub = _double_expr(depth - 1)
    return st.one_of(leaf, st.tuples(sub, st.sampled_from(["+", "-", "*", "/"]), sub).map(
        lambda t: f"({t[0]} {t[1]} {t[2]})"),
        st.tuples(st.sampled_from(["sqrt", "exp", "log", "sin", "floor", "abs"]), sub).map(lambda t: f"{t[0]}({t[1]})"),
        st.tuples(st.sampled_from(["pow", "atan2", "min"]), sub, sub).map(lambda t: f"{t[0]}({t[1]}, {t[2]})"))


_STMTS = st.one_of(
    _double_expr(3).map(lambda e: f"y = y + {e};"),
    _int_expr(3).map(lambda e: f"k = {e};"),
    st.tuples(_int_expr(1), _int_expr(2), st.sampled_from(["i++", "i += 3", "i--"]), _double_expr(2)).map(
        lambda t: f"for (int i = {t[0]}; i {'>' if t[2] == 'i--' else '<'} {t[1]}; {t[2]}) {{ y = y + {t[3]}; }}"),
    st.tuples(_int_expr(1), _int_expr(1)).map(
        lambda t: f"for (int i = 0; i < {t[0]}; i++) {{ for (int j = 0; j < {t[1]}; j++) {{ k = k + 1; }} }}"),
    _int_expr(1).map(lambda e: f"{{ double[{e}] a; y = y + a[0]; }}"),
    st.tuples(st.sampled_from(["Poisson", "Exponential", "Bernoulli"]), _double_expr(1)).map(
        lambda t: f"{{ v ~ {t[0]}({t[1]}); }}"),
    st.tuples(_double_expr(1), _double_expr(1)).map(lambda t: f"{{ g ~ Gamma({t[0]}, {t[1]}); y = y + g; }}"),
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
@given(st.lists(_STMTS, min_size=1, max_size=5), st.integers(-(2**65), 2**65))
def test_generated_programs_compile_or_fail_with_located_errors(stmts: list[str], n: int) -> None:
    body = "\n  ".join(stmts)
    src = f"bool S(double x, double[] xs, int n) {{\n  double y = 0;\n  int k = 0;\n  {body}\n  return y > k;\n}}\n"
    t = time.perf_counter()
    try:
        _compile(src, shapes={"xs": (3,), "n": n}, max_unroll=20_000)
    except CompileError as e:
        for d in e.diagnostics:
            assert d.code != "X900", render(d, e.source)
            assert d.file is not None or (1 <= d.span.line <= src.count("\n") and d.span.col >= 1), d
            assert render(d, e.source).startswith("t.psp:")
    assert time.perf_counter() - t < 5, src


def test_cli_exit_status_for_folding_errors(tmp_path: Path) -> None:
    psp = tmp_path / "m.psp"
    psp.write_text(_entry("  int k = 2;\n  for (int i = 0; i < 40; i++) { k = k * k; }\n  x = x + k;"))
    r = CliRunner().invoke(main, ["compile", str(psp)])
    assert r.exit_code == 2
    assert f"{psp}:3:38: error: integer overflow" in r.output
