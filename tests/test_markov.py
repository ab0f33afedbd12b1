"""The Gauss-Markov chain recursion (inference/markov.py): closed forms, a dense independent reference, random
walks and AR(1) chains with random corridors against Monte Carlo, reach-avoid and "eventually" programs, and
the components it must leave alone (the paper's examples)."""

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

WALK = """bool Walk(double[] lo, double[] hi, double q, double y0) {
  double pos = y0;  bool ok = True;
  for (int i = 0; i < lo.GetLength(0); i++) {
    double d = Gaussian(0.0, q);
    pos = pos + d;
    ok = ok && pos > lo[i] && pos < hi[i];
  }
  return ok;
}"""

AR1 = """bool AR(double[] lo, double[] hi, double[] a, double b, double q, double m0, double v0) {
  double pos = Gaussian(m0, v0);  bool ok = True;
  for (int i = 0; i < lo.GetLength(0); i++) {
    double d = Gaussian(0.0, q);
    pos = a[i] * pos + b + d;
    ok = ok && lo[i] < pos && pos < hi[i];
  }
  return ok;
}"""

REACH = """bool Dock(double[] lo, double[] hi, double goal, double q) {
  double pos = 0.0;  bool safe = True;  bool reached = False;
  for (int i = 0; i < lo.GetLength(0); i++) {
    double d = Gaussian(0.1, q);
    pos = pos + d;
    safe = safe && pos > lo[i] && pos < hi[i];
    reached = reached || pos > goal;
  }
  return safe && reached;
}"""

EVER = """bool Ever(double[] hi, double q) {
  double pos = 0.0;  bool out = False;
  for (int i = 0; i < hi.GetLength(0); i++) {
    double d = Gaussian(0.0, q);
    pos = pos + d;
    out = out || abs(pos) > hi[i];
  }
  return out;
}"""

_PROGRAMS: dict[str, api.Program] = {}


def _prog(src: str) -> api.Program:
    if src not in _PROGRAMS:
        _PROGRAMS[src] = api.load(source=src)
    return _PROGRAMS[src]


def _query(src: str, params: dict, tolerance: float = 1e-4) -> api.QueryResult:  # type: ignore[type-arg]
    r = _prog(src).query(params, tolerance=tolerance)
    assert "markov" in r.method, (r.method, r.notes)
    return r


def _mc_chain(lo: np.ndarray, hi: np.ndarray, a: np.ndarray, b: float, q: float, m0: float, v0: float,
              n: int, seed: int) -> tuple[float, float]:
    rng = np.random.default_rng(seed)
    pos = m0 + np.sqrt(v0) * rng.standard_normal(n)
    ok = np.ones(n, dtype=bool)
    for i in range(len(lo)):
        pos = a[i] * pos + b + np.sqrt(q) * rng.standard_normal(n)
        ok &= (pos > lo[i]) & (pos < hi[i])
    p = float(ok.mean())
    return p, max(np.sqrt(p * (1 - p) / n), 1.0 / n)


def _contains(r: api.QueryResult, p: float, se: float) -> None:
    assert r.lower_bound <= p + 5 * se and r.upper_bound >= p - 5 * se, (r.lower_bound, p, se, r.upper_bound)


def test_first_step_is_a_gaussian_interval() -> None:
    # the later steps' corridors are far beyond any mass: the answer is the first step's interval probability
    lo, hi = [-0.5, -1e3, -1e3], [1.2, 1e3, 1e3]
    r = _query(WALK, {"lo": lo, "hi": hi, "q": 0.3, "y0": 0.1}, tolerance=1e-9)
    sd = np.sqrt(0.3)
    truth = stats.norm.cdf((1.2 - 0.1) / sd) - stats.norm.cdf((-0.5 - 0.1) / sd)
    assert r.lower_bound <= truth + 1e-12 and r.upper_bound >= truth - 1e-9, (r.lower_bound, truth, r.upper_bound)
    assert r.upper_bound - r.lower_bound < 1e-6


def _dense_reference(lo: float, hi: float, q: float, y0: float, T: int, m: int = 1500) -> float:
    """An independent fine midpoint-rule recursion on the corridor (accurate to about 1e-5 here)."""
    h = (hi - lo) / m
    x = lo + h * (np.arange(m) + 0.5)
    sd = np.sqrt(q)
    f = stats.norm.pdf(x, y0, sd)
    K = stats.norm.pdf(x[:, None] - x[None, :], 0.0, sd) * h
    for _ in range(T - 1):
        f = K @ f
    return float(np.sum(f) * h)


@pytest.mark.parametrize("T,q", [(5, 0.04), (20, 0.04), (12, 0.1)])
def test_random_walk_against_a_dense_reference(T: int, q: float) -> None:
    r = _query(WALK, {"lo": [-1.0] * T, "hi": [1.0] * T, "q": q, "y0": 0.1})
    ref = _dense_reference(-1.0, 1.0, q, 0.1, T)
    assert r.lower_bound - 1e-4 <= ref <= r.upper_bound + 1e-4, (r.lower_bound, ref, r.upper_bound)
    assert r.upper_bound - r.lower_bound <= 1e-4


def test_long_walk_is_tight_and_fast_enough() -> None:
    T = 300
    r = _query(WALK, {"lo": [-1.0] * T, "hi": [1.0] * T, "q": 0.01, "y0": 0.0})
    assert r.upper_bound - r.lower_bound <= 1e-3
    p, se = _mc_chain(np.full(T, -1.0), np.full(T, 1.0), np.ones(T), 0.0, 0.01, 0.0, 0.0, 20_000, 3)
    _contains(r, p, se)


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(T=st.integers(2, 25), q=st.floats(0.005, 0.5), y0=st.floats(-0.5, 0.5), width=st.floats(0.3, 3.0),
       seed=st.integers(0, 2**31))
def test_random_walks_with_random_corridors(T: int, q: float, y0: float, width: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    lo = -width / 2 + rng.normal(0, 0.2, T)
    hi = lo + width * rng.uniform(0.5, 1.5, T)
    r = _query(WALK, {"lo": lo.tolist(), "hi": hi.tolist(), "q": q, "y0": y0})
    p, se = _mc_chain(lo, hi, np.ones(T), 0.0, q, y0, 0.0, 100_000, seed)
    _contains(r, p, se)


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(T=st.integers(2, 25), q=st.floats(0.005, 0.5), b=st.floats(-0.2, 0.2), v0=st.floats(0.001, 1.0),
       seed=st.integers(0, 2**31))
def test_ar1_with_random_coefficients(T: int, q: float, b: float, v0: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    a = rng.uniform(-1.2, 1.2, T)
    lo = -1.5 + rng.normal(0, 0.3, T)
    hi = 1.5 + rng.normal(0, 0.3, T)
    r = _query(AR1, {"lo": lo.tolist(), "hi": hi.tolist(), "a": a.tolist(), "b": b, "q": q, "m0": 0.2, "v0": v0})
    p, se = _mc_chain(lo, hi, a, b, q, 0.2, v0, 100_000, seed)
    _contains(r, p, se)


def test_reach_avoid_against_monte_carlo() -> None:
    T, q = 20, 0.05
    lo, hi = np.full(T, -0.8), np.full(T, 2.5)
    r = _query(REACH, {"lo": lo.tolist(), "hi": hi.tolist(), "goal": 1.5, "q": q})
    rng = np.random.default_rng(5)
    n = 200_000
    pos = np.zeros(n)
    safe = np.ones(n, dtype=bool)
    reached = np.zeros(n, dtype=bool)
    for i in range(T):
        pos = pos + 0.1 + np.sqrt(q) * rng.standard_normal(n)
        safe &= (pos > lo[i]) & (pos < hi[i])
        reached |= pos > 1.5
    p = float((safe & reached).mean())
    _contains(r, p, np.sqrt(p * (1 - p) / n))
    assert r.upper_bound - r.lower_bound <= 1e-3


def test_eventually_is_one_minus_the_chain() -> None:
    T, q = 15, 0.05
    r = _query(EVER, {"hi": [1.0] * T, "q": q})
    safe = _query(WALK, {"lo": [-1.0] * T, "hi": [1.0] * T, "q": q, "y0": 0.0})
    assert abs(r.lower_bound - (1 - safe.upper_bound)) < 1e-9
    assert abs(r.upper_bound - (1 - safe.lower_bound)) < 1e-9


@pytest.mark.parametrize("q", [0.0, 1e-200, 1e170])
def test_extreme_noise_is_sound(q: float) -> None:
    T = 6
    r = _prog(WALK).query({"lo": [-1.0] * T, "hi": [1.0] * T, "q": q, "y0": 0.1})
    truth = 1.0 if q < 1e-100 else 0.0
    assert r.lower_bound <= truth <= r.upper_bound, (q, r.lower_bound, r.upper_bound, r.notes)


def test_paper_examples_keep_their_methods() -> None:
    for psp in sorted((ROOT / "examples").glob("*.psp")):
        params = json.loads(psp.with_suffix(".params.json").read_text())
        kinds = api.load(psp).compiled(params).bounds.kinds
        assert "markov" not in kinds, (psp.name, kinds)


def test_shared_draw_is_declined() -> None:
    # the state depends on one draw only (no fresh noise per step): exact in one dimension elsewhere
    src = """bool S(double[] t) { v = Gaussian(0.0, 1.0); bool ok = True;
      for (int i = 0; i < t.Length; i++) { ok = ok && v * t[i] < 1.0 && v * t[i] > -1.0; } return ok; }"""
    kinds = api.load(source=src).compiled({"t": [1.0, 2.0, 3.0]}).bounds.kinds
    assert "markov" not in kinds


UNTIL = """bool Until(double[] c, double goal, double q) {
  double pos = 0.0;  bool reached = False;  bool stayed = True;
  for (int i = 0; i < c.GetLength(0); i++) {
    double d = Gaussian(0.1, q);
    pos = pos + d;
    stayed = stayed && (reached || abs(pos) < c[i]);
    reached = reached || pos > goal;
  }
  return reached && stayed;
}"""


@pytest.mark.parametrize("goal", [0.8, 1.1])
def test_until_against_monte_carlo(goal: float) -> None:
    # the corridor binds only until the goal is reached
    T, q = 20, 0.05
    c = np.full(T, 1.2)
    r = _query(UNTIL, {"c": c.tolist(), "goal": goal, "q": q})
    rng = np.random.default_rng(7)
    n = 200_000
    pos = np.zeros(n)
    stayed = np.ones(n, dtype=bool)
    reached = np.zeros(n, dtype=bool)
    for i in range(T):
        pos = pos + 0.1 + np.sqrt(q) * rng.standard_normal(n)
        stayed &= reached | (np.abs(pos) < c[i])
        reached |= pos > goal
    p = float((reached & stayed).mean())
    _contains(r, p, max(np.sqrt(p * (1 - p) / n), 1.0 / n))
    assert r.upper_bound - r.lower_bound <= 1e-3
