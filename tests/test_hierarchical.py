"""Hierarchical draws (a draw's argument is another draw): certified bounds against independent Monte Carlo,
the closed forms against scipy, refinement, extremes, and components the method must leave alone."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy import special, stats

import psp_lang.api as api
from psp_lang.inference.hierarchical import HierarchicalMethod

DATA = Path(__file__).parent / "data" / "hierarchical"
N = 1_000_000


def method_of(src: str, params: dict) -> tuple[HierarchicalMethod, np.ndarray]:  # type: ignore[type-arg]
    qp = api.load(src).compiled(params)
    ms = [m for m in qp.bounds.methods.values() if isinstance(m, HierarchicalMethod)]
    assert ms, "the hierarchical method did not take the component"
    return ms[0], qp.evaluate(params, None, None)[None, :]


def levels(src: str, params: dict) -> list[tuple[float, float]]:  # type: ignore[type-arg]
    """The method's interval at each level, on Pr(program) (a program that is an OR has a negated plan)."""
    m, vals = method_of(src, params)
    negated = api.load(src).compiled(params).plan.negated
    out = []
    for lv in range(m.levels):
        p, q = m.bounds(vals, set(), lv)
        out.append((float(q[0]), 1.0 - float(p[0])) if negated else (float(p[0]), 1.0 - float(q[0])))
    return out


def check_mc(lo: float, hi: float, hits: np.ndarray) -> None:
    est = float(np.mean(hits))
    se = max(float(np.std(hits)) / np.sqrt(len(hits)), 1e-7)
    assert lo - 4 * se <= est <= hi + 4 * se, (lo, est, hi, se)


def program(name: str) -> tuple[str, list[dict]]:  # type: ignore[type-arg]
    sets = [json.loads((DATA / f"{name}.{i}.json").read_text()) for i in (1, 2, 3)]
    return (DATA / f"{name}.psp").read_text(), sets


def mc(name: str, p: dict, rng: np.random.Generator) -> np.ndarray:  # type: ignore[type-arg]
    """The programs of tests/data/hierarchical, sampled directly in numpy."""
    if name == "gamma_variance":
        v = rng.gamma(p["shape"], 1 / p["rate"], N)
        return rng.normal(0.0, np.sqrt(v)) < p["t"]
    if name == "beta_rate":
        r = rng.beta(p["a"], p["b"], N)
        return rng.normal(p["k"] * r, np.sqrt(r)) > p["t"]
    if name == "beta_bernoulli":
        c = rng.random(N) < rng.beta(p["a"], p["b"], N)
        return c & (rng.normal(p["m"], 1.0, N) < p["t"])
    if name == "gamma_poisson":
        return rng.poisson(rng.gamma(p["shape"], 1 / p["rate"], N)) <= p["n"]
    if name == "gaussian_mean_random_var":
        v = rng.gamma(p["shape"], 1 / p["rate"], N)
        x = rng.normal(rng.normal(p["m0"], np.sqrt(v)), 1.0)
        return (x < p["t"]) & (x > -p["t"])
    assert name == "shared_scale"
    s = rng.gamma(p["shape"], 1 / p["rate"], N)
    ok = np.ones(N, dtype=bool)
    for m, t in zip(p["m"], p["t"]):
        ok &= rng.normal(m, np.sqrt(s)) < t
    return ok


NAMES = ["gamma_variance", "beta_rate", "beta_bernoulli", "gamma_poisson", "gaussian_mean_random_var",
         "shared_scale"]


@pytest.mark.parametrize("name", NAMES)
def test_against_monte_carlo(name: str) -> None:
    src, sets = program(name)
    rng = np.random.default_rng(7)
    for p in sets[:2]:
        hits = mc(name, p, rng)
        r = api.load(src).query(p, samples=0)  # the whole query path (level 0, every component)
        assert "hierarchical" in r.method
        check_mc(r.lower_bound, r.upper_bound, hits)
        if len(api.load(src).compiled(p).bounds.comp_members) == 1:  # the finest level of the method alone
            lo, hi = levels(src, p)[-1]
            check_mc(lo, hi, hits)
            assert r.lower_bound <= hi + 1e-12 and r.upper_bound >= lo - 1e-12


@pytest.mark.parametrize("name", ["gamma_variance", "beta_rate", "gaussian_mean_random_var", "shared_scale"])
def test_width_decreases_with_level(name: str) -> None:
    src, sets = program(name)
    got = levels(src, sets[0])
    widths = [hi - lo for lo, hi in got]
    assert all(b < a for a, b in zip(widths, widths[1:])), widths
    assert widths[-1] < 2e-3, widths
    for (lo1, hi1), (lo2, hi2) in zip(got, got[1:]):  # the intervals overlap (all contain the truth)
        assert lo2 <= hi1 and lo1 <= hi2


def test_beta_bernoulli_closed_form() -> None:
    src = "bool S(double a, double b) { p = Beta(a, b); c = Bernoulli(p); return c; }"
    for a, b in [(2.0, 5.0), (1e-3, 1e-3), (1e3, 1.0), (0.5, 1e4)]:
        r = api.load(src).query({"a": a, "b": b}, samples=0)
        truth = a / (a + b)
        assert r.lower_bound <= truth <= r.upper_bound
        assert r.upper_bound - r.lower_bound < 1e-12


def test_negative_binomial_closed_form() -> None:
    src = "bool S(double k, double r, int n) { lam = Gamma(k, r); c = Poisson(lam); return c <= n; }"
    for k, rate, n in [(2.0, 0.5, 5), (1e-3, 1e-3, 0), (1e3, 10.0, 110), (3.5, 1e-6, 7), (0.7, 1e6, 0)]:
        r = api.load(src).query({"k": k, "r": rate, "n": n}, samples=0)
        truth = stats.nbinom.cdf(n, k, rate / (1 + rate))
        assert r.lower_bound <= truth + 1e-12 and r.upper_bound >= truth - 1e-12, (k, rate, n, r.lower_bound, truth)
        assert r.upper_bound - r.lower_bound < 1e-9
    src2 = "bool S(double k, double r, int n) { lam = Gamma(k, r); c = Poisson(lam); return c > n; }"
    r = api.load(src2).query({"k": 2.0, "r": 0.5, "n": 5}, samples=0)
    assert r.lower_bound <= stats.nbinom.sf(5, 2.0, 1 / 3) <= r.upper_bound


def test_gaussian_variance_gamma_against_scale_mixture() -> None:
    """x ~ N(0, 1/g), g ~ Gamma(a, b): x sqrt(a/b) is Student-t with 2a degrees of freedom."""
    src = "bool S(double a, double b, double t) { g = Gamma(a, b); x = Gaussian(0.0, 1.0 / g); return x < t; }"
    a, b, t = 3.0, 2.0, 1.0
    truth = special.stdtr(2 * a, t * np.sqrt(a / b))
    lo, hi = levels(src, {"a": a, "b": b, "t": t})[-1]
    assert lo <= truth <= hi and hi - lo < 5e-3


def test_student_t_closed_form() -> None:
    src = """bool S(double a, double b, double c, double m, double t) {
      g = Gamma(a, b); x = Gaussian(m, c / g); return x < t && x > -t; }"""
    for a, b, c, m, t in [(3.0, 2.0, 1.0, 0.0, 1.0), (1e-3, 1.0, 1.0, 0.5, 2.0), (1e3, 1e3, 4.0, 0.2, 0.1),
                          (2.0, 1e-100, 1e100, 0.0, 1.0)]:
        r = api.load(src).query({"a": a, "b": b, "c": c, "m": m, "t": t}, samples=0)
        s = np.sqrt(c * b / a)
        truth = special.stdtr(2 * a, (t - m) / s) - special.stdtr(2 * a, (-t - m) / s)
        assert r.lower_bound <= truth + 1e-12 and r.upper_bound >= truth - 1e-12, (a, b, r.lower_bound, truth)
        # g below 4 c / max double makes c / g overflow (a = 1e-3: about half the runs): those runs have no
        # defined result, so the interval is that much wider (the real-number Student t is not the program's)
        undefined = special.gammainc(a, b * 4 * c / np.finfo(float).max)
        assert r.upper_bound - r.lower_bound < 1e-9 + 2 * undefined, r.method


def test_student_variable_shared_with_another_draw_uses_cells() -> None:
    src = "bool S() { g = Gamma(3.0, 2.0); x = Gaussian(0.0, 1.0 / g); y = Gaussian(x, 1.0); return y < 1.0; }"
    rng = np.random.default_rng(19)
    x = rng.normal(0.0, np.sqrt(1.0 / rng.gamma(3.0, 1 / 2.0, N)))
    hits = rng.normal(x, 1.0) < 1.0
    got = levels(src, {})
    assert len(got) > 1
    check_mc(*got[-1], hits)


@pytest.mark.parametrize("shape,rate", [(1e-3, 1.0), (1e3, 1.0), (2.0, 1e-150), (2.0, 1e150), (1e-3, 1e100)])
def test_gamma_extremes_stay_sound(shape: float, rate: float) -> None:
    src = "bool S(double k, double r, double t) { v = Gamma(k, r); x = Gaussian(1.0, v); return x < t; }"
    rng = np.random.default_rng(3)
    for t in (0.0, 1.5):
        got = levels(src, {"k": shape, "r": rate, "t": t})
        with np.errstate(all="ignore"):
            v = rng.gamma(shape, 1 / rate, 200_000)
            hits = rng.normal(1.0, np.sqrt(v)) < t
        for lo, hi in got:
            assert 0.0 <= lo <= hi <= 1.0
            check_mc(lo, hi, hits)


@pytest.mark.parametrize("a,b", [(1e-3, 1e-3), (1e3, 1e-3), (1e3, 1e3), (1.0, 1.0)])
def test_beta_extremes_stay_sound(a: float, b: float) -> None:
    src = "bool S(double a, double b) { r = Beta(a, b); x = Gaussian(10.0 * r, r); return x > 3.0; }"
    rng = np.random.default_rng(5)
    r = rng.beta(a, b, 200_000)
    hits = rng.normal(10 * r, np.sqrt(r)) > 3.0
    for lo, hi in levels(src, {"a": a, "b": b}):
        assert 0.0 <= lo <= hi <= 1.0
        check_mc(lo, hi, hits)


def test_invalid_inner_parameter_is_widened() -> None:
    """Gaussian(0, v - 1) draws from an invalid distribution where v < 1: those cells give [0, 1]."""
    src = "bool S(double k) { v = Gamma(k, 1.0); x = Gaussian(0.0, v - 1.0); return x < 1.0; }"
    m, vals = method_of(src, {"k": 3.0})
    notes: set[str] = set()
    p, q = m.bounds(vals, notes, 2)
    bad = stats.gamma.cdf(1.0, 3.0)  # the mass where the program is invalid
    assert 1 - q[0] - p[0] >= bad - 1e-3
    assert notes


def test_outer_draw_also_in_the_formula() -> None:
    src = "bool S() { r = Beta(2.0, 5.0); x = Gaussian(10.0 * r, r); return x > 3.0 && r < 0.5; }"
    rng = np.random.default_rng(11)
    r = rng.beta(2.0, 5.0, N)
    hits = (rng.normal(10 * r, np.sqrt(r)) > 3.0) & (r < 0.5)
    lo, hi = levels(src, {})[-1]
    check_mc(lo, hi, hits)
    assert hi - lo < 5e-3


def test_two_sided_on_one_variable_is_tight() -> None:
    src = "bool S() { v = Gamma(2.0, 1.0); x = Gaussian(0.0, v); return x > -1.0 && x < 1.0; }"
    rng = np.random.default_rng(13)
    hits = np.abs(rng.normal(0.0, np.sqrt(rng.gamma(2.0, 1.0, N)))) < 1.0
    lo, hi = levels(src, {})[-1]
    check_mc(lo, hi, hits)
    assert hi - lo < 2e-3


def test_or_of_hierarchical_readings() -> None:
    src = """bool S(double[] t) { s = Gamma(3.0, 3.0); bool any = False;
      for (int i = 0; i < len(t); i++) { x = Gaussian(0.0, s); any = any || x > t[i]; } return any; }"""
    t = [1.0, 1.5, 2.0]
    rng = np.random.default_rng(17)
    s = rng.gamma(3.0, 1 / 3.0, N)
    hits = np.zeros(N, dtype=bool)
    for ti in t:
        hits |= rng.normal(0.0, np.sqrt(s)) > ti
    r = api.load(src).query({"t": t}, samples=0)
    check_mc(r.lower_bound, r.upper_bound, hits)


def test_not_hierarchical_is_untouched() -> None:
    # (x * y < 1.0 of two Gaussians is conditioned on x now: a draw read directly by an opaque atom)
    for src in ["bool S() { g = Gamma(2.0, 1.0); return g < 1.0; }",
                "bool S() { x = Gaussian(0.0, 1.0); return x < 1.0; }"]:
        qp = api.load(src).compiled({})
        assert not any(isinstance(m, HierarchicalMethod) for m in qp.bounds.methods.values())


def _sim_cases(rng: np.random.Generator, n: int) -> list[tuple[str, np.ndarray]]:
    u = rng.exponential(0.5, n)
    e1 = rng.normal(u, np.sqrt(np.exp(u))) < 1.0
    g = rng.normal(0.0, 1.0, n)
    x = rng.normal(2 * g, np.sqrt(np.exp(g)))
    p = rng.beta(2.0, 3.0, n)
    k = rng.poisson(3 * rng.gamma(2.0, 1.0, n) + 1.0)
    b = rng.beta(1 + (w := rng.beta(2.0, 2.0, n)), 2 - w)
    s = rng.normal(0, np.sqrt(1 / rng.gamma(2.0, 1.0, n)))
    return [
        ("bool S() { u = Exponential(2.0); x = Gaussian(u, exp(u)); return x < 1.0; }", e1),
        ("bool S() { u = Gaussian(0.0, 1.0); x = Gaussian(2.0 * u, exp(u)); return x > 0.5 || x < -3.0; }",
         (x > 0.5) | (x < -3.0)),
        ("bool S() { p = Beta(2.0, 3.0); c = Bernoulli(p * p); d = Bernoulli(1.0 - p); return c || d; }",
         (rng.random(n) < p * p) | (rng.random(n) < 1 - p)),
        ("bool S() { u = Gamma(2.0, 1.0); n = Poisson(3.0 * u + 1.0); return n >= 2 && n < 6; }", (k >= 2) & (k < 6)),
        ("bool S() { u = Beta(2.0, 2.0); b = Beta(1.0 + u, 2.0 - u); return b < 0.3 || b > 0.9; }",
         (b < 0.3) | (b > 0.9)),
        ("bool S() { s = Gamma(2.0, 1.0); x = Gaussian(0.0, 1.0 / s); return x < 1.0 || x > 2.0; }",
         (s < 1.0) | (s > 2.0)),
    ]


def test_more_shapes_against_monte_carlo() -> None:
    """Outer Exponential / Gaussian draws, exp of the outer draw, Bernoulli(p * p), an affine Poisson rate,
    a Beta whose parameters are random, programs that are an OR (a negated plan), closed forms in an OR."""
    n = 400_000
    for src, hits in _sim_cases(np.random.default_rng(23), n):
        prog = api.load(src)
        r = prog.query({}, samples=0)
        assert "hierarchical" in r.method, src
        check_mc(r.lower_bound, r.upper_bound, hits)
        qp = prog.compiled({})
        m = next(m for m in qp.bounds.methods.values() if isinstance(m, HierarchicalMethod))
        p, q = m.bounds(qp.evaluate({}, None, None)[None], set(), m.levels - 1)
        lo, hi = (p[0], 1 - q[0]) if not qp.plan.negated else (q[0], 1 - p[0])
        check_mc(lo, hi, hits)


def test_equality_on_a_count() -> None:
    """n == k on a count with a random rate: Pr(N <= k) - Pr(N < k), bounded over each cell."""
    for src, truth in [
        ("bool S() { s = Gamma(2.0, 1.0); n = Poisson(s); return n != 2; }", 1 - stats.nbinom.pmf(2, 2, 0.5)),
        ("bool S() { s = Gamma(2.0, 1.0); n = Poisson(s); return n == 1 || n > 3; }",
         stats.nbinom.pmf(1, 2, 0.5) + stats.nbinom.sf(3, 2, 0.5)),
    ]:
        r = api.load(src).query({}, samples=0)
        assert r.lower_bound <= truth + 1e-12 and r.upper_bound >= truth - 1e-12
    src = "bool S() { u = Beta(2.0, 2.0); n = Poisson(4.0 * u); return n == 1; }"
    rng = np.random.default_rng(29)
    hits = rng.poisson(4.0 * rng.beta(2.0, 2.0, N)) == 1
    for lo, hi in levels(src, {}):
        check_mc(lo, hi, hits)
    assert hi - lo < 2e-3


def test_two_dependent_gaussian_directions() -> None:
    """Two literals on different directions sharing draws (given the outer draw): a bivariate normal over
    the box of standardised thresholds and correlation (Slepian), in an and and in an or."""
    rng = np.random.default_rng(31)
    u = rng.gamma(2.0, 0.5, N)
    x = rng.normal(0.0, np.sqrt(u))
    y = rng.normal(x, np.sqrt(u))
    m = rng.normal(0.0, 1.0, N)
    w = rng.normal(m, np.sqrt(rng.exponential(1.0, N)))
    for src, hits in [
        ("bool S() { u = Gamma(2.0, 2.0); x = Gaussian(0.0, u); y = Gaussian(x, u); return y - x < 1.0 && x < 0.5; }",
         (y - x < 1.0) & (x < 0.5)),
        ("bool S() { u = Gamma(2.0, 2.0); x = Gaussian(0.0, u); y = Gaussian(x, u); return !(y < 1.0) || x > 0.5; }",
         (y >= 1.0) | (x > 0.5)),
        ("bool S() { m = Gaussian(0.0, 1.0); v = Exponential(1.0); y = Gaussian(m, v); return y < 1.0 && m > -1.0; }",
         (w < 1.0) & (m > -1.0)),
    ]:
        got = levels(src, {})
        for lo, hi in got:
            check_mc(lo, hi, hits)
        assert got[-1][1] - got[-1][0] < 2e-3, got[-1]
