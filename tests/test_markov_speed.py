"""The Gauss-Markov recursion's banded kernels and work budget (inference/markov.py): banded runs (narrow noise in
a wide corridor, a decreasing source for negative coefficients, reach-avoid) against independent references,
long chains within their time, and the work caps (a level over its cap is skipped; a run over its budget stops
with the trivial bound)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from scipy import stats

import psp_lang.api as api
from psp_lang import diagnostics as D
from psp_lang.inference import markov

WALK = """bool Walk(double[] lo, double[] hi, double q, double y0) {
  double pos = y0;  bool ok = True;
  for (int i = 0; i < lo.GetLength(0); i++) {
    double d = Gaussian(0.0, q);
    pos = pos + d;
    ok = ok && pos > lo[i] && pos < hi[i];
  }
  return ok;
}"""

AR1 = """bool AR(double[] lo, double[] hi, double[] a, double q) {
  double pos = 0.0;  bool ok = True;
  for (int i = 0; i < lo.GetLength(0); i++) {
    double d = Gaussian(0.02, q);
    pos = a[i] * pos + d;
    ok = ok && lo[i] < pos && pos < hi[i];
  }
  return ok;
}"""

REACH = """bool Dock(double[] u, double q, double dock, double r, double lo, double hi) {
  double x = 0.0;  bool docked = False;  bool inside = True;
  for (int t = 0; t < u.Length; t++) {
    double c ~ Gaussian(0.0, q);
    x = x + u[t] + c;
    docked = docked || (x > dock - r && x < dock + r);
    inside = inside && x > lo && x < hi;
  }
  return docked && inside;
}"""

_PROGRAMS: dict[str, api.Program] = {}


def _prog(src: str) -> api.Program:
    if src not in _PROGRAMS:
        _PROGRAMS[src] = api.load(source=src)
    return _PROGRAMS[src]


class _Banded:
    """Counts the kernel segments made banded and dense while installed."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.banded = self.dense = 0
        orig = markov._KernelPlan.segment

        def segment(kp: markov._KernelPlan, i: int) -> markov._Kernels:
            k = orig(kp, i)
            if k.cols is None:
                self.dense += 1
            else:
                self.banded += 1
            return k
        monkeypatch.setattr(markov._KernelPlan, "segment", segment)


def _dense_reference(lo: float, hi: float, q: float, y0: float, T: int, m: int = 3000) -> float:
    """An independent fine midpoint-rule recursion on the corridor."""
    h = (hi - lo) / m
    x = lo + h * (np.arange(m) + 0.5)
    sd = math.sqrt(q)
    f = stats.norm.pdf(x, y0, sd)
    K = np.exp(-0.5 * ((x[:, None] - x[None, :]) / sd) ** 2) * (h / (sd * math.sqrt(2 * math.pi)))
    for _ in range(T - 1):
        f = K @ f
    return float(np.sum(f) * h)


def test_banded_walk_against_a_dense_reference(monkeypatch: pytest.MonkeyPatch) -> None:
    counter = _Banded(monkeypatch)
    T, q = 40, 0.0009  # sd 0.03 in a corridor of 2: the band is a small part of it
    r = _prog(WALK).query({"lo": [-1.0] * T, "hi": [1.0] * T, "q": q, "y0": 0.3}, tolerance=1e-6)
    assert "markov" in r.method and counter.banded > 0
    ref = _dense_reference(-1.0, 1.0, q, 0.3, T)
    assert r.lower_bound - 2e-5 <= ref <= r.upper_bound + 2e-5, (r.lower_bound, ref, r.upper_bound)
    assert r.upper_bound - r.lower_bound <= 1e-6


def _mc_ar(lo: np.ndarray, hi: np.ndarray, a: np.ndarray, q: float, n: int, seed: int) -> tuple[float, float]:
    rng = np.random.default_rng(seed)
    pos = np.zeros(n)
    ok = np.ones(n, dtype=bool)
    for i in range(len(lo)):
        pos = a[i] * pos + 0.02 + math.sqrt(q) * rng.standard_normal(n)
        ok &= (lo[i] < pos) & (pos < hi[i])
    p = float(ok.mean())
    return p, max(math.sqrt(p * (1 - p) / n), 1.0 / n)


@pytest.mark.parametrize("sign", [-1.0, 1.0])
def test_banded_ar1_against_monte_carlo(monkeypatch: pytest.MonkeyPatch, sign: float) -> None:
    counter = _Banded(monkeypatch)
    rng = np.random.default_rng(11)
    T, q = 30, 0.0009  # sd 0.03 in a corridor of about 1.4
    a = sign * rng.uniform(0.9, 1.05, T)
    lo = -0.7 + 0.05 * rng.standard_normal(T)
    hi = 0.65 + 0.05 * rng.standard_normal(T)
    r = _prog(AR1).query({"lo": lo.tolist(), "hi": hi.tolist(), "a": a.tolist(), "q": q}, tolerance=1e-5)
    assert "markov" in r.method and counter.banded > 0
    p, se = _mc_ar(lo, hi, a, q, 400_000, 3)
    assert r.lower_bound <= p + 5 * se and r.upper_bound >= p - 5 * se, (r.lower_bound, p, se, r.upper_bound)
    assert r.upper_bound - r.lower_bound <= 1e-4


def test_banded_reach_avoid_against_monte_carlo(monkeypatch: pytest.MonkeyPatch) -> None:
    counter = _Banded(monkeypatch)
    T, q = 30, 0.003
    u = [max(0.0, 0.45 - 0.0216 * t) for t in range(T)]
    r = _prog(REACH).query({"u": u, "q": q, "dock": 5.0, "r": 0.3, "lo": -0.5, "hi": 5.6}, tolerance=1e-6)
    assert "markov" in r.method and counter.banded > 0
    rng = np.random.default_rng(9)
    n = 400_000
    x = np.zeros(n)
    docked = np.zeros(n, dtype=bool)
    inside = np.ones(n, dtype=bool)
    for t in range(T):
        x = x + u[t] + math.sqrt(q) * rng.standard_normal(n)
        docked |= (x > 4.7) & (x < 5.3)
        inside &= (x > -0.5) & (x < 5.6)
    p = float((docked & inside).mean())
    se = math.sqrt(p * (1 - p) / n)
    assert r.lower_bound <= p + 5 * se and r.upper_bound >= p - 5 * se, (r.lower_bound, p, se, r.upper_bound)
    assert r.upper_bound - r.lower_bound <= 1e-5


def _corridor(T: int) -> dict[str, object]:
    return {"lo": [-1.0 - 0.25 * math.sin(t / 50) for t in range(T)],
            "hi": [1.0 + 0.2 * math.sin(t / 37) for t in range(T)], "q": 0.0025, "y0": 0.1}


def test_long_time_varying_chain_within_its_budget() -> None:
    T = 1000
    params = _corridor(T)
    prog = _prog(WALK)
    prog.query(params, budget=0.5)  # compiles the plan for this shape
    t0 = time.process_time()
    r = prog.query(params, budget=0.5)
    spent = time.process_time() - t0
    assert "markov" in r.method
    assert spent < 1.0, spent  # the first level is capped at about 0.15 s of work (0.5 s under heavy load)
    assert r.upper_bound - r.lower_bound < 1e-3, (r.lower_bound, r.upper_bound, r.notes)
    rng = np.random.default_rng(2)
    n = 40_000
    pos = np.full(n, 0.1)
    ok = np.ones(n, dtype=bool)
    lo, hi = np.array(params["lo"]), np.array(params["hi"])
    for i in range(T):
        pos += 0.05 * rng.standard_normal(n)
        ok &= (pos > lo[i]) & (pos < hi[i])
    p = float(ok.mean())
    se = max(math.sqrt(p * (1 - p) / n), 1.0 / n)
    assert r.lower_bound <= p + 5 * se and r.upper_bound >= p - 5 * se, (r.lower_bound, p, r.upper_bound)


def test_time_invariant_chain_reuses_its_kernel(monkeypatch: pytest.MonkeyPatch) -> None:
    counter = _Banded(monkeypatch)
    T = 300
    r = _prog(WALK).query({"lo": [-1.0] * T, "hi": [1.0] * T, "q": 0.0025, "y0": 0.1})
    assert "markov" in r.method and r.upper_bound - r.lower_bound <= 1e-4
    assert counter.banded + counter.dense <= 4  # the first steps, then one kernel for the rest


def test_a_level_over_its_cap_is_skipped(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(markov, "LEVEL0_WORK", 1000)
    T = 60
    r = api.load(source=WALK).query({"lo": [-1.0] * T, "hi": [1.0] * T, "q": 0.0025, "y0": 0.1}, budget=5.0)
    assert any(n.startswith(D.markov_too_costly(1, 0.0)[:40]) for n in r.notes), r.notes
    assert 0.0 <= r.lower_bound <= r.upper_bound <= 1.0


def test_a_run_over_its_budget_stops_with_the_trivial_bound(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(markov, "_work", lambda *args: 0.0)  # the estimate says free: the run's count stops it
    monkeypatch.setattr(markov, "LEVEL0_WORK", 50_000)
    monkeypatch.setattr(markov, "MAX_WORK", 50_000)
    monkeypatch.setattr(markov, "FALLBACK_WIDTH", 2.0)  # no built-in bound beside it
    T = 80
    r = api.load(source=WALK).query({"lo": [-1.0] * T, "hi": [1.0] * T, "q": 0.0025, "y0": 0.1})
    assert D.markov_work_stopped(1) in r.notes, r.notes
    assert r.lower_bound == 0.0 and r.upper_bound == 1.0
