"""Draws that underflow (or round to a support's end) and near-singular correlations, against truths
computed here without pspc: the program computes with the DOUBLE a draw rounds to, so Pr(draw == 0.0) =
Pr(U < 2^-1075) (mpmath, 60 digits) and a Beta draw is 1.0 when U > 1 - 2^-54."""

from __future__ import annotations

import math

import mpmath
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate, special

import psp_lang.api as api
from psp_lang import distributions as dist
from psp_lang.inference.bvn import R_ERR, bvn_bracket, bvn_lower

mpmath.mp.dps = 60
EDGE = mpmath.mpf(2) ** -1075  # below it a draw is held as 0.0 (round to nearest, ties to even)
TOL = 1e-12


def gamma_cdf(k: float, rate: float, x: mpmath.mpf) -> float:
    """Pr(U <= x) for U ~ Gamma(k, rate), to 60 digits."""
    return float(mpmath.gammainc(k, 0, x * rate, regularized=True))


def beta_cdf(a: float, b: float, x: mpmath.mpf) -> float:
    """Pr(U <= x) for U ~ Beta(a, b), to 60 digits."""
    return float(mpmath.betainc(a, b, 0, x, regularized=True))


def contains(r: api.QueryResult, truth: float, tol: float = TOL) -> None:
    assert r.lower_bound <= truth + tol and r.upper_bound >= truth - tol, (r.lower_bound, truth, r.upper_bound,
                                                                            r.method, r.notes)


def q(src: str, params: dict[str, float], **kw: float) -> api.QueryResult:
    return api.load(src).query(params, samples=0, **kw)


# --- the cdfs at the extremes -------------------------------------------------------------------


@pytest.mark.parametrize("k,rate,x", [(1e-3, 1e-3, 5e-324), (1e-3, 1e-3, 1e-310), (0.5, 2.0, 1e-320),
                                      (1e-4, 1e3, 3e-300), (2.0, 1e-5, 1e-300)])
def test_gamma_cdf_at_tiny_arguments(k: float, rate: float, x: float) -> None:
    lt, le, gt, ge = dist.BY_OP["gamma"].cdfs([np.array(k), np.array(rate)], np.array(x))
    truth = gamma_cdf(k, rate, mpmath.mpf(x))
    assert abs(float(le) - truth) < 1e-14 and abs(float(gt) - (1 - truth)) < 1e-14, (float(le), truth)


@pytest.mark.parametrize("a,b,x", [(1e-3, 1e-3, 5e-324), (1e-3, 5.0, 1e-310), (0.3, 0.7, 1e-300)])
def test_beta_cdf_at_tiny_arguments(a: float, b: float, x: float) -> None:
    _, le, gt, _ = dist.BY_OP["beta"].cdfs([np.array(a), np.array(b)], np.array(x))
    truth = beta_cdf(a, b, mpmath.mpf(x))
    assert abs(float(le) - truth) < 1e-14 and abs(float(gt) - (1 - truth)) < 1e-14


def test_exponential_cdf_at_tiny_arguments() -> None:
    _, le, _, _ = dist.BY_OP["exponential"].cdfs([np.array(1e300)], np.array(1e-320))
    assert abs(float(le) - float(-mpmath.expm1(-mpmath.mpf(1e300) * mpmath.mpf(1e-320)))) < 1e-30


def test_rounded_end_masses() -> None:
    m0, m1 = dist.rounded_end_masses("gamma", [np.array(1e-3), np.array(1e-3)])  # type: ignore[misc]
    assert abs(float(m0) - gamma_cdf(1e-3, 1e-3, EDGE)) < 1e-14 and float(m1) == 0.0
    m0, m1 = dist.rounded_end_masses("beta", [np.array(1e-3), np.array(2e-3)])  # type: ignore[misc]
    assert abs(float(m0) - beta_cdf(1e-3, 2e-3, EDGE)) < 1e-14
    assert abs(float(m1) - (1 - beta_cdf(1e-3, 2e-3, 1 - mpmath.mpf(2) ** -54))) < 1e-14
    m0, _ = dist.rounded_end_masses("exponential", [np.array(1e300)])  # type: ignore[misc]
    assert abs(float(m0) - float(-mpmath.expm1(-mpmath.mpf(1e300) * EDGE))) < 1e-30


# --- the exact path ------------------------------------------------------------------------------


@settings(max_examples=25, deadline=None)
@given(st.floats(1e-4, 0.2), st.floats(-3, 3), st.sampled_from(["y > 0.0", "y <= 0.0", "y >= 0.0", "y < 1e-300"]))
def test_gamma_draw_that_underflows_exact(k: float, log_rate: float, cmp: str) -> None:
    rate = 10.0 ** log_rate
    r = q(f"bool S(double k, double r) {{ double y = Gamma(k, r); return {cmp}; }}", {"k": k, "r": rate})
    m0 = gamma_cdf(k, rate, EDGE)  # Pr(y == 0.0)
    truth = {"y > 0.0": 1 - m0, "y <= 0.0": m0, "y >= 0.0": 1.0,
             "y < 1e-300": gamma_cdf(k, rate, mpmath.mpf(1e-300))}[cmp]
    contains(r, truth)


# --- hierarchical cells: the point cells, the rounding band, tiny coefficients ----------------------


def test_hierarchical_variance_that_underflows_is_a_point_mass() -> None:
    src = "bool S(double k, double r) { double y = Gamma(k, r); double x = Gaussian(0.0, y); return x >= 0.0; }"
    r = q(src, {"k": 1e-3, "r": 1e-3})
    m0 = gamma_cdf(1e-3, 1e-3, EDGE)  # y == 0.0: x is 0.0, and x >= 0.0 holds; else it holds half the time
    contains(r, m0 + (1 - m0) / 2)
    assert r.upper_bound - r.lower_bound < 1e-9


def test_hierarchical_beta_variance_at_zero() -> None:
    src = "bool S(double a, double b) { double y = Beta(a, b); double x = Gaussian(0.0, y); return x >= 0.0; }"
    r = q(src, {"a": 1e-3, "b": 1e-3})
    m0 = beta_cdf(1e-3, 1e-3, EDGE)
    contains(r, m0 + (1 - m0) / 2)
    assert r.upper_bound - r.lower_bound < 1e-9


def test_hierarchical_outer_draw_compared_with_zero() -> None:
    src = """bool S(double k, double r) { double y = Gamma(k, r); double x = Gaussian(0.0, y + 1.0);
             return x > 0.0 && y > 0.0; }"""
    r = q(src, {"k": 1e-3, "r": 1e-3})
    contains(r, (1 - gamma_cdf(1e-3, 1e-3, EDGE)) / 2)
    assert r.upper_bound - r.lower_bound < 1e-9


def test_hierarchical_inner_draw_that_underflows() -> None:
    """u ~ Exponential(1) sets the rate of a tiny-shape Gamma compared with 0.0 (an other-family atom)."""
    k, r0 = 1e-3, 1e-3
    src = "bool S(double k, double r) { double u = Exponential(1.0); double g = Gamma(k, u + r); return g > 0.0; }"
    r = q(src, {"k": k, "r": r0})

    def integrand(u: float) -> float:  # Pr(g rounds above 0 | u), from the series' first term (z < 1e-300)
        return math.exp(-u) * (1 - math.exp(k * (-1075 * math.log(2) + math.log(u + r0)) - special.gammaln(k + 1)))
    truth = integrate.quad(integrand, 0, math.inf, epsabs=1e-13)[0]
    contains(r, truth, 1e-9)
    assert r.upper_bound - r.lower_bound < 2e-3


def test_hierarchical_beta_inner_draw_rounds_to_both_ends() -> None:
    src = """bool S(double a, double b) { double u = Exponential(1.0); double g = Beta(a, u + b);
             return g < 1.0 && g > 0.0; }"""
    a, b = 1e-3, 1e-3

    def integrand(u: float) -> float:
        bb = u + b
        m0 = math.exp(a * (-1075 * math.log(2)) - math.log(a) - special.betaln(a, bb))
        m1 = special.betainc(bb, a, 2.0**-54)
        return math.exp(-u) * (1 - m0 - m1)
    truth = integrate.quad(integrand, 0, 60, epsabs=1e-12, limit=200)[0]
    contains(q(src, {"a": a, "b": b}), truth, 1e-9)


def test_hierarchical_tiny_coefficient_is_not_a_point_mass() -> None:
    """y * x with y ~ Gamma(1e-3, 1e-3): y * y underflows, but y * x is not 0 (it is when y is 0.0)."""
    src = "bool S(double k, double r) { double y = Gamma(k, r); double x = Gaussian(0.0, 1.0); return y * x > 0.0; }"
    r = q(src, {"k": 1e-3, "r": 1e-3})
    top = (1 - gamma_cdf(1e-3, 1e-3, EDGE)) / 2  # the truth lies between: a subnormal y may lose the product
    bottom = (1 - gamma_cdf(1e-3, 1e-3, mpmath.mpf(2) ** -1022)) / 2
    assert r.lower_bound <= top + TOL and r.upper_bound >= bottom - TOL, (r.lower_bound, r.upper_bound)
    # sound; loose since the affine forms also carry the subnormal product's absolute allowance (2^-1021 per
    # rounding product), which swamps the cells of a tiny y: the width stays below the undecided half
    assert r.upper_bound - r.lower_bound < 0.5


def test_hierarchical_product_of_two_tiny_draws() -> None:
    src = "bool S(double k, double r) { double y = Gamma(k, r); double z = Gamma(k, r); return y * z > 0.0; }"
    r = q(src, {"k": 1e-3, "r": 1e-3})
    m0 = gamma_cdf(1e-3, 1e-3, EDGE)
    assert r.lower_bound <= (1 - m0) ** 2 + TOL  # both must be nonzero (and their product not underflow)


def test_student_closed_form_leaves_overflowing_runs_undecided() -> None:
    src = "bool S(double k, double r) { double g = Gamma(k, r); double x = Gaussian(0.5, 1.0 / g); return x < 1.0; }"
    r = q(src, {"k": 1e-3, "r": 1e-3})
    undefined = gamma_cdf(1e-3, 1e-3, mpmath.mpf(1.0) / mpmath.mpf(np.finfo(float).max))  # 1 / g = inf
    assert r.upper_bound - r.lower_bound >= undefined - 1e-9
    assert any("overflows" in n for n in r.notes)


# --- grid and branch ---------------------------------------------------------------------------------


def test_grid_product_that_underflows() -> None:
    src = "bool S(double k) { double x = Gaussian(0.0, 100.0); return exp(x) * 1e-320 > 0.0 && exp(x) < 1e300; }"
    r = q(src, {"k": 0.0})
    lo_x = math.log(2.0**-1074) - math.log(2.0) - math.log(1e-320)  # exp(x) * 1e-320 rounds to 0 below 2^-1075
    contains(r, special.ndtr(math.log(1e300) / 10) - special.ndtr(lo_x / 10), 1e-6)


def test_branch_squares_that_underflow() -> None:
    src = """bool S(double k, double r) { double y = Gamma(k, r); double z = Gamma(k, r);
             return y * y + z * z > 0.0; }"""
    r = q(src, {"k": 1e-3, "r": 1e-3}, budget=0.5)
    f = gamma_cdf(1e-3, 1e-3, mpmath.mpf(2) ** mpmath.mpf(-537.5))  # y * y > 0.0 iff y >= 2^-537.5
    contains(r, 1 - f * f, 1e-9)


# --- the bivariate normal under the correlation's rounding --------------------------------------------


@settings(max_examples=60, deadline=None)
@given(st.floats(-3, 3), st.floats(-3, 3), st.floats(1e-12, 1e-3), st.booleans(), st.floats(-1, 1))
def test_bvn_bracket_holds_for_every_correlation_within_its_error(h: float, k: float, gap: float, neg: bool,
                                                                   u: float) -> None:
    r = -(1 - gap) if neg else 1 - gap
    lo, hi = bvn_bracket(np.array([h]), np.array([k]), np.array([r]))
    r_true = float(np.clip(r + u * R_ERR, -1.0, 1.0))
    exact = float(bvn_lower(np.array([h]), np.array([k]), np.array([r_true]))[0])
    assert lo[0] - 2e-15 <= exact <= hi[0] + 2e-15, (lo[0], exact, hi[0])


def test_bvn_bracket_is_tight_away_from_one() -> None:
    lo, hi = bvn_bracket(np.array([0.3]), np.array([-0.2]), np.array([0.5]))
    assert hi[0] - lo[0] < 1e-14
