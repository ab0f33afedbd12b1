"""Branch and bound over cells of a few draws (inference/branch.py): closed forms, Monte Carlo property
tests, the [0, 1] note, and the components it must leave to the other methods."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import special, stats

import psp_lang.api as api


def _query(src: str, params: dict, **kw):  # type: ignore[no-untyped-def]
    return api.load(src).query(params, **kw)


def _inside(r, truth: float, margin: float = 1e-12) -> None:  # type: ignore[no-untyped-def]
    assert r.lower_bound <= truth + margin, (r.lower_bound, truth)
    assert truth - margin <= r.upper_bound, (r.upper_bound, truth)


def test_square_of_a_gamma_is_an_interval() -> None:  # (hierarchical, before branch, takes it)
    src = """bool S(double k, double rate, double c) {
      double x ~ Gamma(k, rate);
      return x * x < c;
    }"""
    k, rate, c = 2.5, 1.5, 2.0
    r = _query(src, {"k": k, "rate": rate, "c": c})
    truth = special.gammainc(k, rate * math.sqrt(c))
    _inside(r, truth)
    assert r.upper_bound - r.lower_bound < 5e-4


def test_one_gaussian_dimension_is_left_to_the_grid() -> None:
    src = """bool S(double m, double v, double c) {
      double x ~ Gaussian(m, v);
      return x * x < c;
    }"""
    m, v, c = 0.3, 1.5, 2.0
    r = _query(src, {"m": m, "v": v, "c": c})
    s = math.sqrt(v)
    truth = special.ndtr((math.sqrt(c) - m) / s) - special.ndtr((-math.sqrt(c) - m) / s)
    assert r.method == "grid"
    _inside(r, truth)
    assert r.upper_bound - r.lower_bound < 1e-4


def test_ball_around_an_uncertain_centre_is_noncentral_chi_square() -> None:
    src = """bool D(double px, double py, double pz, double[3] Mu, double[3, 3] S, double r) {
      c = Gaussian(Mu, S);
      double dx = px - c[0];
      double dy = py - c[1];
      double dz = pz - c[2];
      return dx * dx + dy * dy + dz * dz > r * r;
    }"""
    p = {"px": 0.7, "py": -0.4, "pz": 0.1, "Mu": [0.1, 0.2, 0.0], "S": np.eye(3).tolist(), "r": 1.3}
    r = _query(src, p)
    nc = (0.7 - 0.1) ** 2 + (-0.4 - 0.2) ** 2 + 0.1**2
    truth = float(stats.ncx2(df=3, nc=nc).sf(1.3**2))
    assert "branch" in r.method
    _inside(r, truth)
    assert r.upper_bound - r.lower_bound < 0.1  # 3-D cells: the width falls as 1 / sqrt(cells)


def test_abs_of_a_nonlinear_value() -> None:
    src = """bool A(double m) {
      double x ~ Gaussian(m, 1.0);
      return abs(x * x - 1.0) < 0.5;
    }"""
    r = _query(src, {"m": 0.2})
    a, b = math.sqrt(0.5), math.sqrt(1.5)
    truth = sum(special.ndtr(hi - 0.2) - special.ndtr(lo - 0.2) for lo, hi in ((a, b), (-b, -a)))
    _inside(r, truth)
    assert r.upper_bound - r.lower_bound < 1e-4


def test_max_and_min_of_independent_exponentials() -> None:
    src = """bool M(double l1, double l2, double t) {
      double a ~ Exponential(l1);
      double b ~ Exponential(l2);
      return max(a, b) * 2.0 < t && min(a, b) * 3.0 < t;
    }"""
    l1, l2, t = 1.0, 2.5, 3.0
    r = _query(src, {"l1": l1, "l2": l2, "t": t})
    fa, fb = (lambda x: 1 - math.exp(-l1 * x)), (lambda x: 1 - math.exp(-l2 * x))
    p_max = fa(t / 2) * fb(t / 2)  # max < t/2; given that, min < t/3 fails only when both are in [t/3, t/2)
    truth = p_max - (fa(t / 2) - fa(t / 3)) * (fb(t / 2) - fb(t / 3))
    assert "branch" in r.method
    _inside(r, truth)
    assert r.upper_bound - r.lower_bound < 1e-3


def test_gamma_and_beta() -> None:
    src = """bool G(double k, double rate, double a, double b) {
      double g ~ Gamma(k, rate);
      double u ~ Beta(a, b);
      return sqrt(g) * u < 1.0;
    }"""
    k, rate, a, b = 2.0, 1.5, 2.0, 3.0
    r = _query(src, {"k": k, "rate": rate, "a": a, "b": b})
    # Pr(sqrt(g) u < 1) = E_u[Pr(g < 1 / u^2)], by quadrature (a reference only)
    from scipy import integrate
    truth, _ = integrate.quad(lambda u: stats.beta(a, b).pdf(u) * special.gammainc(k, rate / (u * u)), 0, 1,
                              epsabs=1e-12)
    _inside(r, truth, 1e-9)
    assert r.upper_bound - r.lower_bound < 1e-3


def test_heading_and_point_mass() -> None:
    src = """bool H(double m, double v, double c) {
      double h ~ Gaussian(m, v);
      return cos(h) > c;
    }"""
    r = _query(src, {"m": 0.5, "v": 0.0, "c": 0.5})  # a point mass: cos(0.5) = 0.877 > 0.5
    assert r.lower_bound > 0.999999
    r = _query(src, {"m": 0.2, "v": 4.0, "c": 0.5})  # wraps around 2 pi
    ks = np.arange(-20, 21)  # cos(h) > 0.5 on (-pi/3, pi/3) + 2 pi k
    truth = float(np.sum(special.ndtr((np.pi / 3 + 2 * np.pi * ks - 0.2) / 2.0)
                         - special.ndtr((-np.pi / 3 + 2 * np.pi * ks - 0.2) / 2.0)))
    _inside(r, truth, 1e-12)
    assert r.upper_bound - r.lower_bound < 1e-3


def test_no_cell_decided_says_which_comparison_and_why() -> None:
    src = """bool N(double m) {
      double x ~ Gaussian(m, 1.0);
      double y ~ Gaussian(m, 1.0);
      double z ~ Gaussian(m, 1.0);
      return sqrt(x * y + z - 100.0) < 1.0;
    }"""
    r = _query(src, {"m": 0.0})
    assert "branch" in r.method
    assert r.lower_bound == 0.0 and r.upper_bound == 1.0
    assert any("line 5" in n and "sqrt" in n for n in r.notes), r.notes


def test_huge_and_tiny_magnitudes_stay_sound() -> None:
    src = """bool H(double m, double v, double c) {
      double x ~ Gaussian(m, v);
      double y ~ Gaussian(m, v);
      return x * y < c;
    }"""
    for m, v, c, truth in ((1e155, 1e300, 1e308, None), (1e-200, 1e-400, 1e-300, 1.0), (0.0, 1e-300, 0.0, 0.5)):
        r = _query(src, {"m": m, "v": v, "c": c})
        assert 0.0 <= r.lower_bound <= r.upper_bound <= 1.0
        if truth is not None:
            _inside(r, truth, 1e-9)


def test_two_gaussian_dimensions_are_left_to_the_grid() -> None:
    src = """bool T(double m) {
      double x ~ Gaussian(m, 1.0);
      double y ~ Gaussian(m, 1.0);
      return x * y < 1.0;
    }"""
    assert "branch" not in _query(src, {"m": 0.1}).method


def test_paper_examples_are_not_taken() -> None:
    from pathlib import Path
    root = Path(__file__).resolve().parent.parent / "examples"
    import json
    for psp in sorted(root.glob("*.psp")):
        params = json.loads((root / (psp.stem + ".params.json")).read_text())
        r = api.load(psp).query(params)
        assert "branch" not in r.method, psp.name


def _mc_check(src: str, params: dict, sample, n: int = 400_000, method: str = "") -> None:  # type: ignore[no-untyped-def]
    r = _query(src, params)
    assert method in r.method
    est = float(np.mean(sample(np.random.default_rng(7), n)))
    se = math.sqrt(max(est * (1 - est), 1.0 / n) / n)
    assert r.lower_bound <= est + 5 * se, (r.lower_bound, est, r.method)
    assert est - 5 * se <= r.upper_bound, (r.upper_bound, est, r.method)


UNICYCLE = """bool U(double mth, double vth, double mv, double vv, double dt, int T, double w, double goal) {
  double th ~ Gaussian(mth, vth);
  double v ~ Gaussian(mv, vv);
  double x = 0.0;
  double y ~ Gaussian(0.0, 0.0025);
  bool ok = True;
  for (int t = 0; t < T; t++) {
    x = x + v * cos(th) * dt;
    y = y + v * sin(th) * dt;
    ok = ok && y < w && y > -w;
  }
  return ok && x > goal;
}"""


@settings(max_examples=3, deadline=None)
@given(st.floats(-0.3, 0.3), st.floats(0.01, 0.3), st.floats(0.5, 2.0), st.floats(0.05, 0.3), st.floats(0.1, 0.6))
def test_unicycle_against_monte_carlo(mth: float, sth: float, mv: float, sv: float, w: float) -> None:
    T, dt, goal = 10, 0.1, 0.6

    def sample(rng: np.random.Generator, n: int) -> np.ndarray:
        th = mth + sth * rng.standard_normal(n)
        v = mv + sv * rng.standard_normal(n)
        y0 = 0.05 * rng.standard_normal(n)
        ys = y0[:, None] + np.cumsum(np.repeat((v * np.sin(th) * dt)[:, None], T, axis=1), axis=1)
        return np.all(np.abs(ys) < w, axis=1) & (T * v * np.cos(th) * dt > goal)

    _mc_check(UNICYCLE, {"mth": mth, "vth": sth**2, "mv": mv, "vv": sv**2, "dt": dt, "T": T, "w": w, "goal": goal},
              sample)


FOUR = """bool F(double m1, double k, double rate, double lam, double[3] Mu, double[3, 3] S) {
  double a ~ Gaussian(m1, 1.0);
  double r ~ Gamma(k, rate);
  double d ~ Exponential(lam);
  p = Gaussian(Mu, S);
  return a * r < 2.0 + d && atan2(p[1], p[0]) < 1.0 && p[0] * p[1] < 0.5 + p[2] * p[2];
}"""


@settings(max_examples=3, deadline=None)
@given(st.floats(-1.0, 1.0), st.floats(1.0, 4.0), st.floats(0.5, 3.0), st.floats(-0.5, 0.5))
def test_mixed_families_and_a_vector_against_monte_carlo(m1: float, k: float, lam: float, rho: float) -> None:
    Mu = [0.5, 0.2, 0.0]
    S = [[1.0, rho, 0.0], [rho, 1.0, 0.1], [0.0, 0.1, 0.5]]

    def sample(rng: np.random.Generator, n: int) -> np.ndarray:
        a = m1 + rng.standard_normal(n)
        r = rng.gamma(k, 1 / 1.5, n)
        d = rng.exponential(1 / lam, n)
        p = rng.multivariate_normal(Mu, S, n)
        ok1 = a * r < 2.0 + d
        ok2 = (np.arctan2(p[:, 1], p[:, 0]) < 1.0) & (p[:, 0] * p[:, 1] < 0.5 + p[:, 2] ** 2)
        return ok1 & ok2

    _mc_check(FOUR, {"m1": m1, "k": k, "rate": 1.5, "lam": lam, "Mu": Mu, "S": S}, sample, method="branch")
