"""The rounding model of affine forms (inference/affine.py): signed error variables through feedback loops,
and the absolute rounding of products in the subnormal range. Truths: closed forms, or a numpy simulation
of the program in doubles (the same operations in the same order)."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
from scipy import special

import psp_lang.api as api

PD = """
bool PdTracks(double[] ref, double kp, double kd, double q, double dt, double tol)
{
  double p = 0.0;
  double v = 0.0;
  bool ok = True;
  for (int k = 0; k < len(ref); k++)
  {
    double noise ~ Gaussian(0.0, q);
    double a = kp * (ref[k] - p) - kd * v + noise;
    p = p + v * dt + 0.5 * a * dt * dt;
    v = v + a * dt;
    double err = p - ref[k];
    ok = ok && err < tol && err > -tol;
  }
  return ok;
}
"""


def _pd_params(T: int) -> dict[str, object]:
    ref = [min(1.0, 0.5 - 0.5 * float(np.cos(np.pi * k / 60))) for k in range(T)]
    return {"ref": ref, "kp": 36.0, "kd": 9.0, "q": 16.0, "dt": 0.05, "tol": 0.2}


def _pd_truth(p: dict[str, object], n: int, seed: int) -> tuple[float, float]:
    """Monte Carlo of the program in doubles: (estimate, standard error)."""
    rng = np.random.default_rng(seed)
    ref = np.asarray(p["ref"])
    kp, kd, q, dt, tol = (float(p[k]) for k in ("kp", "kd", "q", "dt", "tol"))  # type: ignore[arg-type]
    ok = np.ones(n, dtype=bool)
    pos, vel = np.zeros(n), np.zeros(n)
    for k in range(len(ref)):
        a = kp * (ref[k] - pos) - kd * vel + rng.normal(0.0, np.sqrt(q), n)
        pos = pos + vel * dt + 0.5 * a * dt * dt
        vel = vel + a * dt
        err = pos - ref[k]
        ok &= (err < tol) & (err > -tol)
    m = float(ok.mean())
    return m, float(np.sqrt(m * (1 - m) / n))


def _max_atom_mag(prog: api.Program, params: dict[str, object]) -> float:
    qp = prog.compiled(params)
    vals = qp.evaluate(params, None, prog.source)
    return max((float(abs(vals[a.mag])) for a in qp.plan.atoms if a.mag >= 0), default=0.0)


@pytest.mark.parametrize("T", [100, 300])
def test_stable_feedback_loop_allowance_does_not_compound(T: int) -> None:
    # the old allowance |k| (mag + |offset|) grew like the path sums of A^T: 1.7e19 at T = 100, [0, 0.993]
    prog = api.load(PD)
    p = _pd_params(T)
    assert _max_atom_mag(prog, p) < 1e3
    r = prog.query(p)
    truth, se = _pd_truth(p, 200_000 if T <= 100 else 60_000, 1)
    assert r.lower_bound <= truth + 4 * se and truth - 4 * se <= r.upper_bound, (r.lower_bound, truth, r.upper_bound)
    assert r.lower_bound > truth - (0.01 if T <= 100 else 0.03)  # (the rest of the gap: Hunter's chain)
    assert not any("widened" in n for n in r.notes)


def test_feedback_loop_with_large_offsets_stays_sound() -> None:
    # the program really loses digits here (x + big - big): the signed bound must still cover it
    src = """
    bool F(double a11, double a12, double a21, double a22, double b, double big, double q, double hi, int T)
    {
      double p = 0.0;
      double v = 0.0;
      bool ok = True;
      for (int k = 0; k < T; k++)
      {
        double w ~ Gaussian(0.0, q);
        double pn = a11 * p + a12 * v + b;
        double vn = a21 * p + a22 * v + w;
        p = pn + big - big;
        v = vn;
        ok = ok && p < hi && p > -hi;
      }
      return ok;
    }
    """
    rng = np.random.default_rng(7)
    prog = api.load(src)
    for _ in range(4):
        a11, a12, a21, a22 = (float(x) for x in rng.uniform(-0.7, 0.7, 4))
        par = {"a11": a11, "a12": a12, "a21": a21, "a22": a22, "b": float(rng.uniform(-1, 1)),
               "big": float(10.0 ** rng.uniform(10, 15)), "q": 0.3, "hi": 2.0, "T": 30}
        r = prog.query(par)
        n = 100_000
        g = np.random.default_rng(3)
        pos, vel, ok = np.zeros(n), np.zeros(n), np.ones(n, dtype=bool)
        for _k in range(30):
            w = g.normal(0.0, np.sqrt(0.3), n)
            pn = a11 * pos + a12 * vel + par["b"]
            vn = a21 * pos + a22 * vel + w
            pos = pn + par["big"] - par["big"]
            vel = vn
            ok &= (pos < 2.0) & (pos > -2.0)
        m = float(ok.mean())
        se = float(np.sqrt(m * (1 - m) / n)) + 1e-9
        assert r.lower_bound <= m + 4 * se and m - 4 * se <= r.upper_bound, (par, r.lower_bound, m, r.upper_bound)


def _round_above_zero(k: float) -> float:
    """Pr(fl(x * k) > 0) for x ~ N(0, 1) and k > 0 in the subnormal range: x k above half the least double."""
    t = Fraction(1, 2**1075) / Fraction(k)
    return float(special.ndtr(-float(t)))


@pytest.mark.parametrize("k", [5e-324, 1e-323, 3e-322])
def test_a_product_in_the_subnormal_range(k: float) -> None:
    # measured as 0.5 before: the program returns True only where x * k rounds above 0 (k = 5e-324: x > 0.5)
    r = api.load("bool f(double k) { x = Gaussian(0.0, 1.0); return x * k > 0.0; }").query({"k": k})
    truth = _round_above_zero(k)
    assert r.lower_bound <= truth <= r.upper_bound, (r.lower_bound, truth, r.upper_bound)
    assert r.notes


def test_a_subnormal_product_scaled_up() -> None:
    src = "bool f(double k, double m) { x = Gaussian(0.0, 1.0); y = x * k; return y * m > 0.0; }"
    r = api.load(src).query({"k": 1e-320, "m": 1e10})
    truth = _round_above_zero(1e-320)
    assert r.lower_bound <= truth <= r.upper_bound, (r.lower_bound, truth, r.upper_bound)
    assert r.upper_bound - r.lower_bound < 0.01


def test_sums_of_tiny_products() -> None:
    # each product rounds by at most 2^-1075, far below the sd (1.4e-310): the interval stays narrow
    src = "bool f(double k, double t) { x = Gaussian(0.0, 1.0); y = Gaussian(0.0, 1.0); return x * k + y * k > t; }"
    r = api.load(src).query({"k": 1e-310, "t": 1e-309})
    ratio = float(Fraction(1e-309) / Fraction(1e-310))
    truth = float(special.ndtr(-ratio / np.sqrt(2.0)))
    assert r.lower_bound <= truth <= r.upper_bound
    assert r.upper_bound - r.lower_bound < 1e-12


def test_exact_forms_keep_a_zero_allowance() -> None:
    # a bare draw, a sum of draws, an int scaling: the program computes them exactly; mag stays the constant 0
    src = """
    bool f(double t, int n) {
      double x = 0.0;
      bool ok = True;
      for (int i = 0; i < n; i++) { double w ~ Gaussian(0.0, 1.0); x = x + w; ok = ok && x < t; }
      int c = Poisson(3.0);
      return ok && 2 * c < 9 && -x < t;
    }
    """
    prog = api.load(src)
    params = {"t": 3.0, "n": 20}
    qp = prog.compiled(params)
    for a in qp.plan.atoms:
        if a.mag >= 0:
            assert qp.plan.sym.is_const(a.mag, 0.0), a


def test_no_error_variables_without_feedback() -> None:
    # Figure 3's forms (no value with two consumers that reconverge carries rounding): no extra nodes
    prog = api.load(open("examples/avoid_car_crash.psp").read())
    import json
    params = json.load(open("examples/avoid_car_crash.params.json"))
    qp = prog.compiled(params)
    assert all(not f.errs for f in qp.plan.forms.values())


@pytest.mark.parametrize("src,params,truth", [
    # the lean path (evaluate.GuardedLiteral) took the atom's coefficient for the direction's: u = c sd, then
    # t / c again; wrong wherever c != 1 and the mean is not 0 (it was reached where mag was 0: -x, x * k)
    ("bool f(double m) { x = Gaussian(m, 1.0); return -x > 1.0; }", {"m": 0.5}, float(special.ndtr(-1.5))),
    ("bool f(double k) { x = Gaussian(0.5, 1.0); return x * k > 1.0; }", {"k": 2.0}, 0.5),
    ("bool f(double[] k, bool[] g) { bool ok = True; for (int i = 0; i < len(k); i++) {"
     " double x ~ Gaussian(0.5, 1.0); ok = ok && (g[i] || x * k[i] > 1.0); } return ok; }",
     {"k": [2.0, -3.0, 0.5], "g": [False, False, True]}, 0.5 * float(special.ndtr(-1 / 3 - 0.5))),
])
def test_scaled_single_literals(src: str, params: dict[str, object], truth: float) -> None:
    r = api.load(src).query(params)
    assert r.lower_bound <= truth + 1e-12 and truth - 1e-12 <= r.upper_bound, (r.lower_bound, truth, r.upper_bound)
    assert r.upper_bound - r.lower_bound < 1e-9


LOOP2 = """
bool F(double a11, double a12, double a21, double a22, double[] b, double q, double[] hi)
{
  double p = 0.0;
  double v = 0.0;
  bool ok = True;
  for (int k = 0; k < len(b); k++)
  {
    double w ~ Gaussian(0.0, q);
    double pn = a11 * p + a12 * v + b[k];
    double vn = a21 * p + a22 * v + w;
    p = pn;
    v = vn;
    ok = ok && p < hi[k];
  }
  return ok;
}
"""


@pytest.mark.parametrize("case", range(4))
def test_property_loops_whose_rounding_is_material(case: int) -> None:
    # offsets 1e4..1e9 and noise a few hundred ulps of them: the program's rounding moves the answer by
    # percents; the thresholds sit 2.2 sd above the program's own median, computed in doubles
    rng = np.random.default_rng(100 + case)
    T, n = 20, 100_000
    A = rng.uniform(-0.8, 0.8, 4)
    scale = 10.0 ** rng.uniform(4, 9)
    b = rng.uniform(0.5, 1.0, T) * scale
    q = (scale * 2e-16 * 10 ** rng.uniform(1.8, 3.2)) ** 2
    W = np.random.default_rng(case).normal(0.0, np.sqrt(q), (T, n))
    p, v, P = np.zeros(n), np.zeros(n), []
    for k in range(T):
        pn = A[0] * p + A[1] * v + b[k]
        vn = A[2] * p + A[3] * v + W[k]
        p, v = pn, vn
        P.append(p)
    Pm = np.array(P)
    hi = np.median(Pm, axis=1) + 2.2 * Pm.std(axis=1)
    m = float(np.all(Pm < hi[:, None], axis=0).mean())
    se = float(np.sqrt(m * (1 - m) / n)) + 1e-9
    r = api.load(LOOP2).query({"a11": A[0], "a12": A[1], "a21": A[2], "a22": A[3], "b": b.tolist(), "q": q,
                               "hi": hi.tolist()})
    assert r.lower_bound <= m + 4 * se and m - 4 * se <= r.upper_bound, (r.lower_bound, m, r.upper_bound)
