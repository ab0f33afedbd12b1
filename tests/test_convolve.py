"""The cell-conditioning method (inference/convolve.py): affine comparisons of several independent draws.

Closed forms (Erlang, Gamma sums, the hypoexponential cdf), Monte Carlo references written here with
numpy (>= 1e6 samples, failing beyond 4 standard errors outside the interval), point masses, negative
coefficients, extreme parameters, levels, and the paper's examples left to the other methods.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import integrate, special

import psp_lang
from psp_lang.inference.convolve import ConvolveMethod

from .conftest import EXAMPLES

DATA = Path(__file__).resolve().parent / "data" / "convolve"
N_MC = 1_000_000


def _query(src: str, params: dict[str, object]) -> tuple[float, float, str]:
    r = psp_lang.load(src).query(params)
    return r.lower_bound, r.upper_bound, r.method


def _method(src: str, params: dict[str, object]) -> tuple[ConvolveMethod, np.ndarray]:
    qp = psp_lang.load(src).compiled(params)
    (m,) = qp.bounds.methods.values()
    assert isinstance(m, ConvolveMethod)
    return m, qp.evaluate(params, None, None)[None]


def _inside(lo: float, hi: float, p: float, tol: float = 1e-10) -> None:
    assert lo - tol <= p <= hi + tol, (lo, p, hi)


def _mc_inside(lo: float, hi: float, hits: np.ndarray) -> None:
    p = float(hits.mean())
    se = math.sqrt(max(p * (1 - p), 1.0 / len(hits)) / len(hits))
    assert lo <= p + 4 * se and hi >= p - 4 * se, (lo, p, hi, se)


ERLANG = """bool f(double l, double T) { double t1 = Exponential(l); double t2 = Exponential(l);
  double t3 = Exponential(l); return t1 + t2 + t3 <= T; }"""


@pytest.mark.parametrize("rate, T", [(1.0, 3.0), (0.5, 2.0), (1e-200, 3e200), (1e155, 4e-155), (2.0, 0.01)])
def test_erlang_is_exact(rate: float, T: float) -> None:
    lo, hi, method = _query(ERLANG, {"l": rate, "T": T})
    x = rate * T
    exact = 1.0 - math.exp(-x) * (1.0 + x + x * x / 2)
    assert method == "convolve"
    _inside(lo, hi, exact)
    assert hi - lo < 1e-9


def test_gamma_sum_common_rate() -> None:
    src = "bool f(double a, double b, double r, double c) { double g1 = Gamma(a, r); double g2 = Gamma(b, r); " \
          "return g1 + g2 <= c; }"
    for a, b, r, c in [(1.5, 2.5, 2.0, 2.0), (2.0, 3.0, 1.0, 4.0), (0.25, 0.5, 1e155, 3e-155)]:
        lo, hi, _ = _query(src, {"a": a, "b": b, "r": r, "c": c})
        _inside(lo, hi, float(special.gammainc(a + b, r * c)))
        assert hi - lo < 1e-9
    # shapes whose sum is not exact in doubles are not merged: the cells still bound it
    lo, hi, _ = _query(src, {"a": 0.1, "b": 0.2, "r": 1.0, "c": 0.5})
    _inside(lo, hi, float(special.gammainc(0.30000000000000004, 0.5)), 1e-9)
    assert hi - lo < 1e-2


HYPO = "bool f(double l1, double l2, double T) { double t1 = Exponential(l1); double t2 = Exponential(l2); " \
       "return t1 + t2 <= T; }"


@pytest.mark.parametrize("l1, l2, T", [(1.0, 2.0, 2.0), (0.3, 5.0, 4.0), (1e155, 2e155, 2e-155), (1e-200, 3e-200, 1e200)])
def test_hypoexponential_and_levels(l1: float, l2: float, T: float) -> None:
    exact = 1.0 - (l2 * math.exp(-l1 * T) - l1 * math.exp(-l2 * T)) / (l2 - l1)
    m, vals = _method(HYPO, {"l1": l1, "l2": l2, "T": T})
    widths = []
    for level in range(m.levels):
        p, q = m.bounds(vals, set(), level)
        _inside(float(p[0]), 1.0 - float(q[0]), exact)
        widths.append(1.0 - float(q[0]) - float(p[0]))
    assert widths[0] < 5e-3
    assert all(b <= a + 1e-9 for a, b in zip(widths, widths[1:]))
    assert widths[-1] < widths[0] / 10


def test_unequal_rates_in_a_batch() -> None:
    prog = psp_lang.load(ERLANG.replace("double t3 = Exponential(l)", "double t3 = Exponential(l * 1.5)"))
    rows = [{"l": 1.0, "T": 3.0}, {"l": 2.0, "T": 1.0}]
    res = prog.query_batch(rows)
    for k, r in enumerate(rows):
        single = prog.query(r)
        assert abs(res[k].lower_bound - single.lower_bound) < 1e-12
        assert single.upper_bound - single.lower_bound < 1e-2


def test_beta_plus_exponential_monte_carlo() -> None:
    rng = np.random.default_rng(11)
    src = "bool f(double c) { double b = Beta(2.0, 3.0); double e = Exponential(1.0); return b + 0.5 * e < c; }"
    b, e = rng.beta(2.0, 3.0, N_MC), rng.exponential(1.0, N_MC)
    for c in (1.2, 0.3):
        lo, hi, _ = _query(src, {"c": c})
        _mc_inside(lo, hi, b + 0.5 * e < c)
        assert hi - lo < 5e-3


def test_gaussian_plus_gamma_monte_carlo() -> None:
    rng = np.random.default_rng(12)
    src = "bool f(double c) { double g = Gaussian(0.0, 1.0); double h = Gamma(2.0, 1.0); double x = g + h; " \
          "return x < c && x > -1.0; }"
    x = rng.standard_normal(N_MC) + rng.standard_gamma(2.0, N_MC)
    for c in (3.0, 0.5):
        lo, hi, method = _query(src, {"c": c})
        assert method == "convolve"
        _mc_inside(lo, hi, (x < c) & (x > -1.0))
        assert hi - lo < 1e-2


def test_poisson_point_masses() -> None:
    rng = np.random.default_rng(13)
    src = "bool f(double T) { int n = Poisson(3.0); double e = Exponential(0.5); return n + e <= T; }"
    n, e = rng.poisson(3.0, N_MC), rng.exponential(2.0, N_MC)
    for T in (5.0, 0.0, 2.5):
        lo, hi, _ = _query(src, {"T": T})
        _mc_inside(lo, hi, n + e <= T)
    # two counts compared exactly (int arithmetic): the sum is Poisson(5), point masses at the threshold
    src2 = "bool f(int T) { int n = Poisson(3.0); int k = Poisson(2.0); return n + k <= T; }"
    src3 = "bool f(int T) { int n = Poisson(3.0); int k = Poisson(2.0); return n + k < T; }"
    for T in (0, 5, 9):
        lo, hi, _ = _query(src2, {"T": T})
        _inside(lo, hi, float(special.pdtr(T, 5.0)))
        assert hi - lo < 1e-9
        lo, hi, _ = _query(src3, {"T": T})
        _inside(lo, hi, float(special.pdtr(T - 1, 5.0)) if T > 0 else 0.0)
        assert hi - lo < 1e-9
    # equalities of counts: exact at the point mass; of a continuous sum: probability 0
    src6 = "bool f(int T) { int n = Poisson(3.0); int k = Poisson(2.0); return n - k == T && n < 4; }"
    lo, hi, _ = _query(src6, {"T": 1})
    _inside(lo, hi, sum(float(special.pdtr(j, 3.0) - special.pdtr(j - 1, 3.0)) * float(
        special.pdtr(j - 1, 2.0) - (special.pdtr(j - 2, 2.0) if j >= 2 else 0.0)) for j in range(1, 4)))
    assert hi - lo < 1e-9
    src7 = "bool f(double T) { int n = Poisson(3.0); double e = Exponential(1.0); return n + e != T; }"
    lo, hi, _ = _query(src7, {"T": 2.0})
    assert hi == 1.0 and lo > 0.99
    # a double threshold against an exact int sum: still decided exactly at the point masses
    src5 = "bool f(double T) { int n = Poisson(3.0); int k = Poisson(2.0); return n + k <= T; }"
    lo, hi, _ = _query(src5, {"T": 5.0})
    _inside(lo, hi, float(special.pdtr(5, 5.0)))
    assert hi - lo < 1e-9
    # computed in doubles (0.1 * n rounds): sound, never decided at a point mass by the engine's arithmetic
    src4 = "bool f(double T) { int n = Poisson(3.0); int k = Poisson(2.0); return 0.1 * n + 0.1 * k <= T; }"
    lo, hi, _ = _query(src4, {"T": 0.5})
    _inside(lo, hi, float(special.pdtr(5, 5.0)), 1e-9)


def test_negative_coefficients_monte_carlo() -> None:
    rng = np.random.default_rng(14)
    src = (DATA / "battery.psp").read_text()
    charge, used = rng.beta(8.0, 2.0, N_MC), rng.standard_gamma(3.0, N_MC) / 0.1
    lo, hi, _ = _query(src, {"a": 8.0, "b": 2.0, "shape": 3.0, "rate": 0.1, "reserve": 40.0})
    _mc_inside(lo, hi, charge * 100.0 - used >= 40.0)
    src2 = "bool f(double T) { double a = Exponential(1.0); double b = Gamma(2.0, 3.0); " \
           "double c = Beta(2.0, 2.0); return a + b - c <= T; }"
    a, b, c = rng.exponential(1.0, N_MC), rng.standard_gamma(2.0, N_MC) / 3.0, rng.beta(2.0, 2.0, N_MC)
    lo, hi, _ = _query(src2, {"T": 1.0})
    _mc_inside(lo, hi, a + b - c <= 1.0)
    assert hi - lo < 0.1


def test_conjunction_on_shared_draws() -> None:
    src = (DATA / "arrivals.psp").read_text()
    l1, l2, T, tmin = 1.0, 2.0, 2.0, 0.1
    exact, _ = integrate.quad(lambda x: l1 * math.exp(-l1 * x) * (1 - math.exp(-l2 * (T - x))), tmin, T,
                              epsabs=1e-13)
    lo, hi, _ = _query(src, {"l1": l1, "l2": l2, "T": T, "tmin": tmin})
    _inside(lo, hi, exact, 1e-9)
    assert hi - lo < 5e-3
    # the negation (an OR of the negated atoms) is bounded by the same component
    neg = src.replace("return t1 + t2 <= T && t1 >= tmin;", "return t1 + t2 > T || t1 < tmin;")
    lo2, hi2, _ = _query(neg, {"l1": l1, "l2": l2, "T": T, "tmin": tmin})
    _inside(lo2, hi2, 1.0 - exact, 1e-9)


def _mc_extreme(rng: np.random.Generator, fam: str, p: tuple[float, ...], n: int) -> np.ndarray:
    if fam == "Exponential":
        return rng.standard_exponential(n) / p[0]
    if fam == "Gamma":
        return rng.standard_gamma(p[0], n) / p[1]
    if fam == "Beta":
        return rng.beta(p[0], p[1], n)
    return rng.poisson(p[0], n).astype(float)


@pytest.mark.parametrize("seed", range(3))
def test_extreme_parameters_never_unsound(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    choices = [("Exponential", (1e-200,)), ("Exponential", (1e155,)), ("Gamma", (1e-3, 1.0)),
               ("Gamma", (1e3, 1.0)), ("Gamma", (1e-3, 1e-200)), ("Beta", (1e-3, 1e-3)), ("Beta", (1e3, 2.0)),
               ("Poisson", (1e3,)), ("Poisson", (0.0,)), ("Exponential", (1.0,))]
    n = 200_000
    for _ in range(6):
        picks = [choices[i] for i in rng.choice(len(choices), 2)]
        coefs = [float(c) for c in rng.choice([1.0, -1.0, 0.5, -3.0], 2)]
        xs = [_mc_extreme(rng, f, p, n) for f, p in picks]
        L = coefs[0] * xs[0] + coefs[1] * xs[1]
        t = float(np.quantile(L, rng.uniform(0.1, 0.9)))
        decl = " ".join(f"{'int' if f == 'Poisson' else 'double'} x{i} = {f}({', '.join(map(repr, p))});"
                        for i, (f, p) in enumerate(picks))
        src = f"bool f(double t) {{ {decl} return {coefs[0]!r} * x0 + {coefs[1]!r} * x1 <= t; }}"
        lo, hi, _ = _query(src, {"t": t})
        p_mc = float((L <= t).mean())
        se = math.sqrt(max(p_mc * (1 - p_mc), 1.0 / n) / n)
        assert lo <= p_mc + 5 * se and hi >= p_mc - 5 * se, (src, t, lo, hi, p_mc)


def test_non_finite_rows_are_widened() -> None:
    src = "bool f(double c) { double b = Beta(2.0, 3.0); double e = Exponential(1.0); " \
          "return b * c + e < 1.0; }"
    r = psp_lang.load(src).query({"c": 1e308})
    assert 0.0 <= r.lower_bound <= r.upper_bound <= 1.0
    m, vals = _method(src, {"c": 1.0})
    vals = vals.copy()
    vals[:, :] = np.where(vals == 1.0, np.nan, vals)  # every 1.0 in the table NaN: coefficient and threshold
    notes: set[str] = set()
    p, q = m.bounds(vals, notes, 0)
    assert p[0] == 0.0 and q[0] == 0.0 and notes


def test_data_files_bounded() -> None:
    for psp in sorted(DATA.glob("*.psp")):
        prog = psp_lang.load(psp)
        for pj in sorted(DATA.glob(f"{psp.stem}.*.json")):
            r = prog.query(json.loads(pj.read_text()))
            assert r.method == "convolve", pj
            assert r.upper_bound - r.lower_bound < 0.1, pj


def test_paper_examples_untouched() -> None:
    for psp in sorted(EXAMPLES.glob("*.psp")):
        params = json.loads((EXAMPLES / f"{psp.stem}.params.json").read_text())
        qp = psp_lang.load(psp).compiled(params)
        assert not any(isinstance(m, ConvolveMethod) for m in qp.bounds.methods.values()), psp.name


def test_random_formulas_monte_carlo() -> None:
    """and / or / not over comparisons that share draws (three-valued logic per cell) against numpy."""
    rng = np.random.default_rng(21)
    n = 400_000
    draws = {"z": rng.beta(2.0, 3.0, n), "e": rng.exponential(1 / 1.5, n), "k": rng.poisson(2.0, n).astype(float),
             "a": 0.3 + rng.standard_normal(n)}
    decl = "double z = Beta(2.0, 3.0); double e = Exponential(1.5); int k = Poisson(2.0); " \
           "double a = Gaussian(0.3, 1.0);"
    terms = ["z + e", "e - 0.5 * z", "k + e", "a + e", "2.0 * z - e", "k - 3.0 * z", "e"]
    ops = {"<": np.less, "<=": np.less_equal, ">": np.greater, ">=": np.greater_equal}
    for _ in range(12):
        atoms_src, atoms_mc = [], []
        for _ in range(int(rng.integers(2, 4))):
            t = str(rng.choice(terms))
            op = str(rng.choice(list(ops)))
            val = eval(t, {}, draws)  # noqa: S307 (the test's own arithmetic on its own strings)
            thr = float(np.quantile(val, rng.uniform(0.2, 0.8)))
            atoms_src.append(f"({t} {op} {thr!r})")
            atoms_mc.append(ops[op](val, thr))
        joins = [str(rng.choice(["&&", "||"])) for _ in atoms_src[1:]]
        src_expr, hits = atoms_src[0], atoms_mc[0]
        for j, s_, h in zip(joins, atoms_src[1:], atoms_mc[1:]):
            src_expr = f"({src_expr} {j} {s_})"
            hits = (hits & h) if j == "&&" else (hits | h)
        if rng.random() < 0.3:
            src_expr, hits = f"!{src_expr}", ~hits
        src = f"bool f() {{ {decl} return {src_expr}; }}"
        r = psp_lang.load(src).query({})
        _mc_inside(r.lower_bound, r.upper_bound, hits)
