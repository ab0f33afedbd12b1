"""Hardening of the front end's text stage: parse time, comments, size limits, nesting, chains,
literals, line endings, and a fuzz target. Anything that could hang or blow memory runs in a
subprocess with a timeout and an address-space limit."""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from psp_lang import driver
from psp_lang.diagnostics import CompileError, render
from psp_lang.frontend import parse as P
from psp_lang.source import MAX_SOURCE_BYTES, SourceFile

ROOT = Path(__file__).resolve().parent.parent
HEAD = "bool Safe(double x) {\n  double y = x;\n"
TAIL = "  return y > 0;\n}\n"


def _limit_memory() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30))


def _pspc(args: list[str], timeout: float = 60) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "psp_lang", *args], capture_output=True, text=True,
                          timeout=timeout, env=env, preexec_fn=_limit_memory)


def _diags(text: str) -> list:
    return driver.check_source(SourceFile("t.psp", text))


def _body(n: int, bad: set[int] = frozenset()) -> str:  # type: ignore[assignment]
    lines = ["  y = y + * x;" if i in bad else f"  y = y + {i} * x;" for i in range(n)]
    return HEAD + "\n".join(lines) + "\n" + TAIL


# --- 1. parse time is linear: checkpoints never copy the tree ----------------------------------

def test_checkpoints_do_not_deep_copy(monkeypatch: pytest.MonkeyPatch) -> None:
    from lark.parsers.lalr_parser_state import ParserState
    calls = []
    orig = ParserState.copy

    def counting(self, deepcopy_values=True):  # type: ignore[no-untyped-def]
        calls.append(deepcopy_values)
        return orig(self, deepcopy_values)

    monkeypatch.setattr(ParserState, "copy", counting)
    P.parse(SourceFile("t.psp", _body(300)))
    P.parse(SourceFile("t.psp", _body(300, {5, 100, 250})))
    assert True not in calls  # a deep copy costs the size of the tree built so far


def test_long_file_parses_fast_and_recovery_still_reports_every_error() -> None:
    start = time.perf_counter()
    program, errors = P.parse(SourceFile("t.psp", _body(3000)))
    assert program is not None and not errors
    bad = {10, 1000, 2000, 2990}
    program, errors = P.parse(SourceFile("t.psp", _body(3000, bad)))
    elapsed = time.perf_counter() - start
    assert program is None
    assert [e.span.line for e in errors] == [i + 3 for i in sorted(bad)]
    assert all(e.span.col == 11 for e in errors)  # at the '*' after '+'
    assert elapsed < 20  # was about 2 minutes before: every checkpoint deep-copied the tree


def test_repaired_semicolon_keeps_the_tree() -> None:
    program, errors = P.parse(SourceFile("t.psp", HEAD + "  y = y + 1\n  y = y * 2;\n" + TAIL))
    assert program is not None
    assert [(e.code, e.span.line) for e in errors] == [("P102", 3)]


# --- 2. block comments: linear and bounded; unterminated at its start ---------------------------

def test_huge_comment_is_linear() -> None:
    code = ("import time; from psp_lang.source import SourceFile; from psp_lang.frontend.parse import parse\n"
            "t = '/*' + '*x' * 2_500_000 + '**/\\n' + 'bool Safe(double x) { return x > 0; }'\n"
            "p, e = parse(SourceFile('c.psp', t)); assert p is not None and not e, e\n")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=env,
                       preexec_fn=_limit_memory)
    assert r.returncode == 0, r.stderr


def test_unterminated_comment_at_its_start() -> None:
    (d,) = _diags("bool Safe(double x) { return x > 0; }\n  /* never closed " + "x" * 5000 + "\n")
    assert d.code == "P003" and (d.span.line, d.span.col) == (2, 3)


# --- 3. input size limits ----------------------------------------------------------------------

def test_file_over_the_size_limit(tmp_path: Path) -> None:
    big = tmp_path / "big.psp"
    big.write_bytes(b" " * (MAX_SOURCE_BYTES + 1))
    with pytest.raises(CompileError) as e:
        driver.read_source(big)
    (d,) = e.value.diagnostics
    assert d.code == "P004" and d.file == str(big) and f"{MAX_SOURCE_BYTES:,}" in d.message
    with pytest.raises(CompileError):
        driver.source_from_bytes("b.psp", b" " * (MAX_SOURCE_BYTES + 1))


def test_dev_zero_stops_at_the_limit() -> None:
    if not Path("/dev/zero").exists():
        pytest.skip("no /dev/zero")
    r = _pspc(["check", "/dev/zero"], timeout=60)
    assert r.returncode == 2, r.stderr
    assert "larger than the limit" in r.stderr


def test_text_over_the_size_limit_from_the_api() -> None:
    program, (d,) = P.parse(SourceFile("t.psp", " " * (MAX_SOURCE_BYTES + 1)))
    assert program is None and d.code == "P004"


def test_token_limit(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(P, "MAX_TOKENS", 50)
    program, (d,) = P.parse(SourceFile("t.psp", _body(20)))
    assert program is None and d.code == "P005" and "50" in d.message
    assert d.span.line >= 3  # the first token over the limit, not the file's start


@pytest.mark.parametrize("open_, close, width", [("(", ")", 1), ("- ", "", 2), ("!", "", 1)])
def test_nesting_limit_is_located(open_: str, close: str, width: int) -> None:
    n = P.MAX_NESTING  # the function's '{' is the first level
    head = "bool Safe(double x) {\n  bool b = x > 0;\n  double y = "
    ok = head + open_ * (n - 1) + "x" + close * (n - 1) + ";\n  return b;\n}\n"
    bad = head + open_ * n + "x" + close * n + ";\n  return b;\n}\n"
    program, errors = P.parse(SourceFile("t.psp", ok))
    assert not any(e.code == "P006" for e in errors)
    program, (d,) = P.parse(SourceFile("t.psp", bad))
    assert d.code == "P006" and str(P.MAX_NESTING) in d.message
    assert (d.span.line, d.span.col) == (3, 14 + width * (n - 1))  # the operator or bracket over the limit


def test_nested_braces_past_the_limit() -> None:
    n = P.MAX_NESTING + 1
    text = HEAD + "{" * n + "y = x;" + "}" * n + "\n" + TAIL
    (d,) = _diags(text)
    assert d.code == "P006" and (d.span.line, d.span.col) == (3, n - 1)  # the function's '{' is level 1


def test_deep_loops_without_braces() -> None:
    text = HEAD + "  for (int i = 0; i < 1; i++)\n" * 400 + "  y = y + x;\n" + TAIL
    (d,) = _diags(text)
    assert d.code == "P007" and str(P.MAX_TREE_DEPTH) in d.message and d.span.line > 3


def test_deep_nesting_exits_2_not_3(tmp_path: Path) -> None:
    f = tmp_path / "deep.psp"
    f.write_text(HEAD + "  y = " + "(" * 3000 + "x" + ")" * 3000 + ";\n" + TAIL)
    r = _pspc(["check", str(f)])
    assert r.returncode == 2, r.stderr
    assert f"{f}:3:" in r.stderr and "nesting is deeper" in r.stderr


# --- 4. long flat chains ---------------------------------------------------------------------

def test_long_sum_chain_is_balanced_and_elaborates() -> None:
    text = HEAD + "  y = " + " - ".join(["x"] * 5000) + ";\n" + TAIL
    assert _diags(text) == []
    bools = "bool Safe(double x) {\n  bool b = " + " && ".join(["x > 0"] * 3000) + ";\n  return b || b;\n}\n"
    assert _diags(bools) == []


def test_balanced_chain_has_the_same_value() -> None:
    import random
    rng = random.Random(7)
    vals = [rng.randint(-99, 99) for _ in range(700)]
    expr = str(vals[0]) + "".join(f" {rng.choice('+-')} {v}" for v in vals[1:])
    prod = " * ".join(str(rng.choice([1, -1, 1])) for _ in range(200))
    src = SourceFile("t.psp", f"bool Safe(double x) {{\n  int k = {expr};\n  int m = {prod};\n"
                               "  return x > k + m;\n}\n")
    compiled = driver.compile_source(src)
    consts = {n.attr for n in compiled.ir.nodes if n.op == "const"}
    assert eval(expr) + eval(prod) in consts  # noqa: S307 - our own arithmetic


def test_short_chains_are_left_as_written() -> None:
    program, _ = P.parse(SourceFile("t.psp", HEAD + "  y = x - x - x;\n" + TAIL))
    assert program is not None
    value = program.functions[0].body.stmts[1].value
    assert value.op == "-" and value.left.op == "-" and value.right.__class__.__name__ == "Name"


def test_long_non_associative_chain_is_an_error_not_a_crash() -> None:
    (d,) = _diags(HEAD + "  y = " + " / ".join(["x"] * 1000) + ";\n" + TAIL)
    assert d.code == "P007" and d.span.line == 3


# --- 5. literals out of range --------------------------------------------------------------------

@pytest.mark.parametrize("lit", ["99999999999999999999999", "9223372036854775808", "9" * 6000])
def test_int_literal_too_large(lit: str) -> None:
    (d,) = _diags(f"bool Safe(double x) {{\n  int k = {lit};\n  return x > k;\n}}\n")
    assert d.code == "P008" and (d.span.line, d.span.col) == (2, 11)
    assert "64-bit" in d.message


def test_int_literal_at_the_limit() -> None:
    assert _diags("bool Safe(double x) {\n  int k = 9223372036854775807;\n  return x > k;\n}\n") == []


@pytest.mark.parametrize("lit", ["1e400", "1" * 400 + ".0"])
def test_float_literal_overflow(lit: str) -> None:
    (d,) = _diags(f"bool Safe(double x) {{\n  double k = {lit};\n  return x > k;\n}}\n")
    assert d.code == "P009" and (d.span.line, d.span.col) == (2, 14)


# --- 6. line endings -------------------------------------------------------------------------

@pytest.mark.parametrize("nl", ["\n", "\r\n", "\r"])
def test_line_endings_locate_errors(nl: str) -> None:
    text = nl.join(["bool Safe(double x) {", "  // note", "  double y = x", "  /* a", " b */ return z > 0;", "}", ""])
    src = SourceFile("t.psp", text)
    diags = driver.check_source(src)
    assert [(d.code, d.span.line, d.span.col) for d in diags] == [("P102", 3, 15), ("S201", 5, 14)]
    fixed = SourceFile("t.psp", text.replace("= x", "= x;"))
    (d,) = driver.check_source(fixed)
    assert (d.code, d.span.line, d.span.col) == ("S201", 5, 14)  # undefined 'z'
    shown = render(d, fixed)
    assert "\r" not in shown
    assert " 5 |  b */ return z > 0;\n   |              ^\n" in shown


def test_mixed_line_endings() -> None:
    text = "bool Safe(double x) {\r\n  double y = x;\r  // c\r  return z > 0;\n}\r"
    (d,) = _diags(text)
    assert (d.span.line, d.span.col) == (4, 10)
    src = SourceFile("t.psp", text)
    assert [src.line_text(i) for i in range(1, 6)] == ["bool Safe(double x) {", "  double y = x;", "  // c",
                                                       "  return z > 0;", "}"]


# --- 7. fuzz -------------------------------------------------------------------------------------

SOUP = ["bool", "int", "double", "for", "return", "x", "y", "i", "(", ")", "{", "}", "[", "]", ",", ";", "=",
        "+", "-", "*", "/", "%", "<", "==", "&&", "||", "!", "++", "0", "1", "2.5", "1e400", "99999999999999999999",
        "/*", "*/", "//", "\n", "\r", "\r\n", "?"]


def _check_quickly(data: bytes) -> None:
    start = time.perf_counter()
    try:
        source = driver.source_from_bytes("fuzz.psp", data)
        diags = driver.check_source(source)
    except CompileError as e:  # not UTF-8, too large
        diags, source = e.diagnostics, e.source
    for d in diags:
        assert d.code != "X900", render(d, source)
        if d.file is None and source is not None:
            assert 1 <= d.span.line <= source.line_count
            assert d.span.col >= 1
        render(d, source)
    assert time.perf_counter() - start < 10


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
@given(st.lists(st.sampled_from(SOUP), max_size=60), st.booleans())
def test_fuzz_token_soup(tokens: list[str], wrap: bool) -> None:
    text = " ".join(tokens)
    if wrap:
        text = HEAD + text + TAIL
    _check_quickly(text.encode())


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
@given(st.binary(max_size=300))
def test_fuzz_random_bytes(data: bytes) -> None:
    _check_quickly(data)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
@given(st.sampled_from(["(", "[", "{", "-", "!", "x + ", "x / ", "f(", "for (int i = 0; i < 1; i++) "]),
       st.integers(min_value=1, max_value=1500), st.booleans())
def test_fuzz_deep_and_long(piece: str, n: int, close: bool) -> None:
    closer = {"(": ")", "[": "]", "{": "}", "f(": ")"}.get(piece, "")
    expr = piece * n + "x" + (closer * n if close else "")
    _check_quickly((HEAD + "  y = " + expr + ";\n" + TAIL).encode())
