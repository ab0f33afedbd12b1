"""The order-2 Gauss-Markov recursion (inference/markov2.py): AR(2) chains and double integrators with random
corridors against Monte Carlo, a closed form, rows that are not chains or too large (the built-in bound, still
sound), and the components it must leave alone (the paper's examples, scalar chains)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy import stats

import psp_lang.api as api

ROOT = Path(__file__).resolve().parent.parent

AR2 = """bool AR2(double[] lo, double[] hi, double a, double b, double q, double m) {
  double y1 = 0.0;  double y2 = 0.0;  bool ok = True;
  for (int i = 0; i < lo.GetLength(0); i++) {
    double d = Gaussian(m, q);
    double y = a * y1 + b * y2 + d;
    y2 = y1;  y1 = y;
    ok = ok && y > lo[i] && y < hi[i];
  }
  return ok;
}"""

DI = """bool DI(double[] acc, double[] lo, double[] hi, double p0, double v0, double q, double dt) {
  double p = p0;  double v = v0;  bool ok = True;
  for (int k = 0; k < len(acc); k++) {
    double a ~ Gaussian(acc[k], q);
    v = v + a * dt;
    p = p + v * dt;
    ok = ok && p > lo[k] && !(p >= hi[k]);
  }
  return ok;
}"""

_PROGRAMS: dict[str, api.Program] = {}


def _prog(src: str) -> api.Program:
    if src not in _PROGRAMS:
        _PROGRAMS[src] = api.load(source=src)
    return _PROGRAMS[src]


def _contains(r: api.QueryResult, p: float, se: float) -> None:
    assert r.lower_bound <= p + 5 * se and r.upper_bound >= p - 5 * se, (r.lower_bound, p, se, r.upper_bound)


def _mc_ar2(lo: np.ndarray, hi: np.ndarray, a: float, b: float, q: float, m: float, n: int, seed: int
            ) -> tuple[float, float]:
    rng = np.random.default_rng(seed)
    y1, y2 = np.zeros(n), np.zeros(n)
    ok = np.ones(n, dtype=bool)
    for i in range(len(lo)):
        y = a * y1 + b * y2 + m + np.sqrt(q) * rng.standard_normal(n)
        y2, y1 = y1, y
        ok &= (y > lo[i]) & (y < hi[i])
    p = float(ok.mean())
    return p, max(np.sqrt(p * (1 - p) / n), 1.0 / n)


def _mc_di(acc: np.ndarray, lo: np.ndarray, hi: np.ndarray, p0: float, v0: float, q: float, dt: float, n: int,
           seed: int) -> tuple[float, float]:
    rng = np.random.default_rng(seed)
    p, v = np.full(n, p0), np.full(n, v0)
    ok = np.ones(n, dtype=bool)
    for k in range(len(acc)):
        v = v + (acc[k] + np.sqrt(q) * rng.standard_normal(n)) * dt
        p = p + v * dt
        ok &= (p > lo[k]) & (p < hi[k])
    pr = float(ok.mean())
    return pr, max(np.sqrt(pr * (1 - pr) / n), 1.0 / n)


@pytest.mark.parametrize("T", [20, 50])
def test_ar2_is_tight_and_contains_the_truth(T: int) -> None:
    r = _prog(AR2).query({"lo": [-3.0] * T, "hi": [3.0] * T, "a": 1.2, "b": -0.5, "q": 1.0, "m": 0.0})
    assert r.method.startswith("markov2"), (r.method, r.notes)
    assert r.upper_bound - r.lower_bound < 1e-4
    p, se = _mc_ar2(np.full(T, -3.0), np.full(T, 3.0), 1.2, -0.5, 1.0, 0.0, 200_000, 1)
    _contains(r, p, se)


def test_wide_corridors_give_the_one_step_interval() -> None:
    # only the second step's corridor binds: Pr = Pr(lo < Y_2 < hi) with Y_2 = a d_1 + d_2 ~ N(0, (a^2 + 1) q)
    lo, hi = [-1e3, -0.7, -1e3, -1e3], [1e3, 1.1, 1e3, 1e3]
    r = _prog(AR2).query({"lo": lo, "hi": hi, "a": 0.8, "b": 0.1, "q": 0.5, "m": 0.0}, tolerance=1e-7)
    assert r.method.startswith("markov2"), (r.method, r.notes)
    sd = np.sqrt((0.8**2 + 1) * 0.5)
    truth = stats.norm.cdf(1.1 / sd) - stats.norm.cdf(-0.7 / sd)
    assert r.lower_bound <= truth + 1e-12 and r.upper_bound >= truth - 1e-12, (r.lower_bound, truth, r.upper_bound)
    assert r.upper_bound - r.lower_bound < 1e-5


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(T=st.integers(3, 25), a=st.floats(-1.5, 1.5), b=st.floats(-0.7, 0.3), q=st.floats(0.05, 2.0),
       m=st.floats(-0.3, 0.3), width=st.floats(1.0, 6.0), seed=st.integers(0, 2**31))
def test_ar2_chains_with_random_corridors(T: int, a: float, b: float, q: float, m: float, width: float,
                                          seed: int) -> None:
    rng = np.random.default_rng(seed)
    sd = np.sqrt(q)
    lo = sd * (-width / 2 + rng.normal(0, 0.3, T))
    hi = lo + sd * width * rng.uniform(0.5, 1.5, T)
    r = _prog(AR2).query({"lo": lo.tolist(), "hi": hi.tolist(), "a": a, "b": b, "q": q, "m": m})
    p, se = _mc_ar2(lo, hi, a, b, q, m, 100_000, seed)
    _contains(r, p, se)


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(T=st.integers(3, 15), q=st.floats(0.5, 3.0), dt=st.floats(0.5, 1.0), width=st.floats(1.5, 5.0),
       seed=st.integers(0, 2**31))
def test_double_integrators_with_random_corridors(T: int, q: float, dt: float, width: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    acc = rng.normal(0, 0.3, T)
    s = dt * dt * np.sqrt(q)
    lo = s * (-width / 2 + rng.normal(0, 0.3, T)) * np.sqrt(np.arange(1, T + 1))
    hi = lo + s * width * rng.uniform(0.7, 1.5, T) * np.sqrt(np.arange(1, T + 1))
    params = {"acc": acc.tolist(), "lo": lo.tolist(), "hi": hi.tolist(), "p0": 0.0, "v0": 0.0, "q": q, "dt": dt}
    r = _prog(DI).query(params)
    p, se = _mc_di(acc, lo, hi, 0.0, 0.0, q, dt, 100_000, seed)
    _contains(r, p, se)


def test_double_integrator_is_taken_and_tight() -> None:
    T = 12
    acc = np.zeros(T)
    lo, hi = np.full(T, -4.0), np.full(T, 4.0)
    r = _prog(DI).query({"acc": acc.tolist(), "lo": lo.tolist(), "hi": hi.tolist(), "p0": 0.0, "v0": 0.0,
                         "q": 0.3, "dt": 1.0})
    assert r.method.startswith("markov2"), (r.method, r.notes)
    assert r.upper_bound - r.lower_bound < 1e-3
    p, se = _mc_di(acc, lo, hi, 0.0, 0.0, 0.3, 1.0, 200_000, 5)
    _contains(r, p, se)


def test_rows_it_cannot_take_get_the_built_in_bound() -> None:
    # tiny noise against the corridor (too costly), a PD loop (not an order-2 chain: a moving-average term), and
    # magnitudes beyond 1e80: every interval still contains the truth
    T = 20
    acc = np.r_[np.ones(10), -np.ones(10)]
    lo, hi = np.full(T, -0.5), np.full(T, 1.0)
    r = _prog(DI).query({"acc": acc.tolist(), "lo": lo.tolist(), "hi": hi.tolist(), "p0": 0.0, "v0": 0.0,
                         "q": 1.0, "dt": 0.1})
    p, se = _mc_di(acc, lo, hi, 0.0, 0.0, 1.0, 0.1, 100_000, 7)
    _contains(r, p, se)
    assert r.upper_bound - r.lower_bound < 0.05
    big = 1e90
    r = _prog(AR2).query({"lo": [-3.0 * big] * 8, "hi": [3.0 * big] * 8, "a": 1.2, "b": -0.5, "q": big * big,
                          "m": 0.0})
    p, se = _mc_ar2(np.full(8, -3.0), np.full(8, 3.0), 1.2, -0.5, 1.0, 0.0, 100_000, 2)
    _contains(r, p, se)
    pd = json.loads((ROOT / "benchmarks/generality/di_pd.params.json").read_text())
    r = api.load(ROOT / "benchmarks/generality/di_pd.psp").query(pd)
    assert r.lower_bound <= 0.9736 + 5e-4 and r.upper_bound >= 0.9736 - 5e-4, (r.lower_bound, r.upper_bound)


def test_paper_examples_and_scalar_chains_are_left_alone() -> None:
    for psp in sorted((ROOT / "examples").glob("*.psp")):
        params = json.loads(psp.with_suffix(".params.json").read_text())
        kinds = api.load(psp).compiled(params).bounds.kinds
        assert "markov2" not in kinds, (psp.name, kinds)
    walk = """bool W(double[] lo, double[] hi) { double x = 0.0; bool ok = True;
      for (int i = 0; i < lo.Length; i++) { double d = Gaussian(0.0, 1.0); x = x + d; ok = ok && x > lo[i] && x < hi[i]; }
      return ok; }"""
    r = api.load(source=walk).query({"lo": [-3.0] * 6, "hi": [3.0] * 6})
    assert r.method == "markov", r.method
