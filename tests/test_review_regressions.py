"""Regressions found by review of the new methods: each was unsound or a crash."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import special

import psp_lang.api as api


def _inside(r, truth: float) -> None:  # type: ignore[no-untyped-def]
    assert r.lower_bound <= truth + 1e-12 and truth - 1e-12 <= r.upper_bound, (r.lower_bound, truth, r.upper_bound)


@pytest.mark.parametrize("t", [1e-20, 1e-14, 1e-12, 0.3])
def test_beta_survival_near_zero(t: float) -> None:
    # Pr(X > t) was betainc(b, a, 1 - t): 1 - t rounds, and Beta(0.01, 5) has most of its mass below 1e-16
    r = api.load("bool f(double a, double b, double t) { p = Beta(a, b); return p > t; }").query(
        {"a": 0.01, "b": 5.0, "t": t})
    _inside(r, float(special.betaincc(0.01, 5.0, t)))


@pytest.mark.parametrize("a,b", [(0.01, 5.0), (0.01, 1.0), (0.001, 50.0)])
def test_beta_probability_read_twice(a: float, b: float) -> None:
    src = "bool f(double a, double b, bool d) { p = Beta(a, b); c = Bernoulli(p); e = Bernoulli(p); return (c && e) || d; }"
    r = api.load(src).query({"a": a, "b": b, "d": False})
    _inside(r, a * (a + 1) / ((a + b) * (a + b + 1)))  # E[p^2]


def test_abs_of_a_count() -> None:
    r = api.load("bool f() { n = Poisson(1.0); return abs(n) < 8.0; }").query({})
    _inside(r, float(special.pdtr(7, 1.0)))


def test_a_random_argument_beside_a_division_by_zero() -> None:
    # the draw-argument check read the first synthetic node (here inf) as the constant-0 slot
    src = "bool f() { x = Exponential(2.0); g = Gamma(1.0, x + 0.5); return x / 0.0 >= 1.0 || g < 1.0; }"
    r = api.load(src).query({}, samples=20_000, seed=3)
    assert 0.0 <= r.lower_bound <= r.upper_bound <= 1.0
    assert r.sampling is not None and not r.disagreement


@pytest.mark.parametrize("src,params,truth", [
    # x * 1e-300 is exactly 0 below 2.47e-24: the program says False there
    ("bool f(double r) { x = Exponential(r); return x * 1e-300 > 0.0; }", {"r": 1e24}, 0.08455),
    ("bool f(double r) { x = Exponential(r); return x / 10.0 <= 0.3; }", {"r": 1.0}, 0.950212931632136),
])
def test_non_gaussian_rounding_and_underflow(src: str, params: dict[str, float], truth: float) -> None:
    r = api.load(src).query(params)
    assert r.lower_bound <= truth + 1e-4 and truth - 1e-4 <= r.upper_bound, (r.lower_bound, r.upper_bound)


def test_a_count_beyond_two_to_the_52_is_not_measured_as_exact() -> None:
    # pdtr(k, lam) evaluates at k + 1, which rounds for k >= 2**53: the old answer excluded the truth by 4e-9
    r = api.load("bool f(double lam, double t) { n = Poisson(lam); return n <= t; }").query({"lam": 1e16, "t": 1e16})
    assert r.lower_bound <= 0.5000000027 <= r.upper_bound and r.notes


def test_a_draw_that_rounds_to_zero() -> None:
    # Gamma(1e-3, 2) is below 2^-1075 (held as 0.0) with probability gammainc(1e-3, 2 * 2^-1075) ~ 0.475
    r = api.load("bool f() { v = Gamma(1e-3, 2.0); return v > 0.0; }").query({})
    truth = 1.0 - float(special.gammainc(1e-3, 2.0 * 2.0**-1075))
    assert r.lower_bound <= truth <= r.upper_bound and r.notes


def test_an_intermediate_that_overflows() -> None:
    # x * 2.0 is inf for x > 9e307, so the program says False where the real x / 2 < 5e307 holds
    r = api.load("bool f(double r) { x = Exponential(r); return (x * 2.0) / 4.0 < 5e307; }").query({"r": 1e-308})
    truth = 1.0 - float(np.exp(-1e-308 * 8.98846567431158e307))
    assert r.lower_bound <= truth <= r.upper_bound and r.notes
    # a large multiplier whose product stays finite is still tight
    r = api.load("bool f() { x = Gamma(2.0, 1.0); return 1e300 * x < 1e301; }").query({})
    assert r.upper_bound - r.lower_bound < 1e-9


# an intermediate overflowing to infinity: the affine form says x > -1e9 (0.54), the program computes -inf for
# x < -1.8e8 (0.504); sums of huge Exponentials times 1e160 overflow almost surely
@pytest.mark.parametrize("src,params,truth", [
    ("bool f(double s) { x = Gaussian(0.0, s); return x * 1e300 / 1e300 > -1e9; }", {"s": 1e20},
     float(special.ndtr(np.finfo(float).max / 1e300 / 1e10))),
    ("bool f(double m, double s) { mu = Gaussian(m, s); x = Gaussian(mu, 1.0); return x * 1e300 / 1e300 > -1e9; }",
     {"m": 0.0, "s": 1e20}, float(special.ndtr(np.finfo(float).max / 1e300 / 1e10))),
    ("bool f(double r) { x = Exponential(r); y = Exponential(r); return (x + y) * 1e160 / 1e160 < 1e156; }",
     {"r": 1e-155}, 0.0),
])
def test_intermediate_overflow_is_bounded(src: str, params: dict[str, float], truth: float) -> None:
    r = api.load(src).query(params, samples=20_000, seed=1)
    _inside(r, truth)
    assert any("overflow" in n for n in r.notes)


def test_no_overflow_note_on_ordinary_magnitudes() -> None:
    r = api.load("bool f(double s) { x = Gaussian(0.0, s); return x * 1e10 / 1e10 > -1.0; }").query({"s": 1.0})
    assert r.upper_bound - r.lower_bound < 1e-9 and not r.notes


def test_overflow_of_the_last_operation_is_harmless() -> None:
    # x * 1e300 rounds to +-inf beyond the largest double: monotone, so against a finite threshold it compares
    # as its exact value does; no widening
    prog = api.load("bool f(double s, double t) { x = Gaussian(0.0, s); return x * 1e300 > t; }")
    r = prog.query({"s": 1e20, "t": 0.0})
    assert abs(r.lower_bound - 0.5) < 1e-9 and abs(r.upper_bound - 0.5) < 1e-9 and not r.notes


def test_polygon_whitening_near_a_singular_plane() -> None:
    # rho = -(1 - 1.05e-10): sqrt(1 - rho^2) from a rounded rho has a relative error ~1e-6, once outside every
    # allowance (the exact polygon was 2.6e-8 above the truth with a 1e-13 wide interval)
    from pathlib import Path
    prog = api.load(Path(__file__).resolve().parent.parent / "examples" / "avoid_obstacle.psp")
    x = [[1.2662954035760425, 0.5734395457408138], [-1.266367567019851, -0.5734844316235646]] * 5
    r = prog.query({"x": x, "Mu": [-1.4506170874306673e-05, 2.371922807599949e-06],
                    "Sigma": [[0.6235645279841197, -1.3769548926202302], [-1.3769548926202302, 3.040591136314984]]},
                   samples=0)
    _inside(r, 0.178529766971100)  # 50-digit mpmath, two ways (review)


@pytest.mark.parametrize("op", ["<", ">"])
def test_hierarchical_coefficient_whose_square_overflows(op: str) -> None:
    # exp(x) * y with x ~ Exponential(0.01): exp(x)^2 overflows for x > 354.9 (mass 0.029), where the cells read
    # an infinite variance as Phi(0) = 1/2 ([0.985, 0.986] for a true 1 - 2.9e-7); now those cells are [0, 1]
    src = f"bool f(double l, double c) {{ x = Exponential(l); y = Gaussian(-5.0, 1.0); return exp(x) * y {op} c; }}"
    r = api.load(src).query({"l": 0.01, "c": 0.0})
    # Pr(exp(x) * y >= 0) = Pr(y >= 0) = Phi(-5), whatever x is
    below = 1.0 - float(special.ndtr(-5.0))
    _inside(r, below if op == "<" else 1.0 - below)
