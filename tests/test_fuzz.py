"""Random bytes and token soups never produce a traceback: only diagnostics."""

from __future__ import annotations

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from psp_lang import driver
from psp_lang.diagnostics import CompileError, render

TOKENS = ["bool", "int", "double", "for", "return", "if", "while", "True", "False", "x", "y", "w", "i", "F",
          "Gaussian", "Bernoulli", "Uniform", "len", "GetLength", "Length", "(", ")", "{", "}", "[", "]", ",",
          ";", "=", "~", "+", "-", "*", "/", "%", "<", "<=", ">", "==", "!=", "&&", "||", "!", "++", "+=", ".",
          "0", "1", "3", "2.5", "1e-3", "/*", "*/", "//", "\n", "@", "?"]
PREFIX = "bool F(double[] x, double y, int n) {"


def _run(data: bytes) -> None:
    try:
        source = driver.source_from_bytes("fuzz.psp", data)
        driver.compile_source(source, shapes={"x": (3,), "n": 2}, max_unroll=20_000)
    except CompileError as e:
        assert e.diagnostics
        for d in e.diagnostics:
            assert d.code != "X900", render(d, e.source)
            render(d, e.source)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
@given(st.binary(max_size=200))
def test_random_bytes(data: bytes) -> None:
    _run(data)


@settings(max_examples=600, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
@given(st.lists(st.sampled_from(TOKENS), max_size=40), st.booleans())
def test_token_soup(tokens: list[str], wrap: bool) -> None:
    text = " ".join(tokens)
    if wrap:
        text = PREFIX + text + " return y > 0; }"
    _run(text.encode())
