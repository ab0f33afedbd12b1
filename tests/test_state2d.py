"""Two coupled Gauss-Markov chains bounded by Gaussian comparison (inference/state2d.py): random 2-D walks and
AR(1) pairs with correlated MVN noise and random thresholds against a numpy Monte Carlo, the comparison's
preconditions (orientations, transition factors), and the components it must leave alone."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import psp_lang.api as api

ROOT = Path(__file__).resolve().parent.parent

PAIR = """bool Pair(double[] lo_a, double[] lo_b, double[2] M, double[2, 2] C, double ka, double kb,
                 double a0, double b0) {
  double a = a0;  double b = b0;  bool ok = True;
  for (int i = 0; i < len(lo_a); i++) {
    d = Gaussian(M, C);
    a = ka * a + d[0];
    b = kb * b + d[1];
    ok = ok && a > lo_a[i] && b > lo_b[i];
  }
  return ok;
}"""

# battery checked from above, altitude from below: orientations differ between the chains (allowed)
UPDOWN = """bool UpDown(double[] lo_a, double[] hi_b, double[2] M, double[2, 2] C) {
  double a = 0.0;  double b = 0.0;  bool ok = True;
  for (int i = 0; i < len(lo_a); i++) {
    d = Gaussian(M, C);
    a = a + d[0];
    b = b + d[1];
    ok = ok && a > lo_a[i] && !(b >= hi_b[i]);
  }
  return ok;
}"""

# a corridor on one chain: its literals are oriented both ways, so the comparison does not apply
CORRIDOR = """bool Corr(double[] lo_a, double[] hi_a, double[] lo_b, double[2] M, double[2, 2] C) {
  double a = 0.0;  double b = 0.0;  bool ok = True;
  for (int i = 0; i < len(lo_a); i++) {
    d = Gaussian(M, C);
    a = a + d[0];
    b = b + d[1];
    ok = ok && a > lo_a[i] && a < hi_a[i] && b > lo_b[i];
  }
  return ok;
}"""


def _mc(p: dict, T: int, ka: float, kb: float, up_b: bool, n: int, seed: int) -> tuple[float, float]:
    rng = np.random.default_rng(seed)
    w, U = np.linalg.eigh(np.asarray(p["C"]))
    L = U * np.sqrt(np.maximum(w, 0.0))  # (a semidefinite covariance too)
    z = rng.standard_normal((n, T, 2)) @ L.T + np.asarray(p["M"])
    a = np.full(n, p.get("a0", 0.0))
    b = np.full(n, p.get("b0", 0.0))
    ok = np.ones(n, dtype=bool)
    for t in range(T):
        a = ka * a + z[:, t, 0]
        b = kb * b + z[:, t, 1]
        ok &= a > p["lo_a"][t]
        ok &= (b < p["hi_b"][t]) if up_b else (b > p["lo_b"][t])
    m = float(ok.mean())
    return m, float(np.sqrt(max(m * (1 - m), 1.0 / n) / n))


def _cov(rng: np.random.Generator) -> list[list[float]]:
    sa, sb = rng.uniform(0.1, 0.5, 2)
    rho = rng.uniform(-0.95, 0.95)
    return [[sa * sa, rho * sa * sb], [rho * sa * sb, sb * sb]]


@pytest.mark.parametrize("seed", range(8))
def test_pair_against_monte_carlo(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    T = int(rng.integers(3, 14))
    same = seed % 2 == 0
    ka = float(rng.uniform(0.7, 1.0))
    kb = ka if same else float(rng.uniform(0.7, 1.0))
    C = _cov(rng)
    M = [float(rng.uniform(0.0, 0.3)), float(rng.uniform(-0.2, 0.1))]
    t = np.arange(1, T + 1)
    p = {"lo_a": list(-1.2 + rng.uniform(-0.3, 0.3) + 0.1 * t * rng.uniform(0, 1)), "lo_b": list(
        -1.5 + rng.uniform(-0.3, 0.3) + 0.0 * t), "M": M, "C": C, "ka": ka, "kb": kb, "a0": 0.0, "b0": 0.0}
    r = api.load(source=PAIR).query(p)
    m, se = _mc(p, T, ka, kb, False, 200_000, seed)
    assert r.lower_bound <= m + 5 * se + 1e-9, (r.lower_bound, m, se, r.method)
    assert r.upper_bound >= m - 5 * se - 1e-9, (r.upper_bound, m, se, r.method)
    assert "state2d" in r.method


def test_climb_tight_and_sound() -> None:
    """The shipped climb at T = 50: the comparison's lower bound is within 1e-3 of the truth."""
    prog = api.load(ROOT / "benchmarks/generality/climb_interleaved.psp")
    p = json.loads((ROOT / "benchmarks/generality/climb_interleaved.T50.params.json").read_text())
    r = prog.query(p)
    assert "state2d" in r.method
    assert 0.7635 <= r.lower_bound <= 0.7651 <= r.upper_bound <= 0.78


@pytest.mark.parametrize("rho", [-0.8, 0.0, 0.8])
def test_orientations_differ_between_chains(rho: float) -> None:
    T = 8
    C = [[0.04, rho * 0.2 * 0.15], [rho * 0.2 * 0.15, 0.0225]]
    p = {"lo_a": [-0.5 - 0.02 * i for i in range(T)], "hi_b": [0.5 + 0.03 * i for i in range(T)],
         "M": [0.05, 0.02], "C": C}
    r = api.load(source=UPDOWN).query(p)
    m, se = _mc(p, T, 1.0, 1.0, True, 300_000, 7)
    assert r.lower_bound <= m + 5 * se + 1e-9 and r.upper_bound >= m - 5 * se - 1e-9
    assert "state2d" in r.method
    if rho == 0.0:  # independent chains: the product is exact up to the recursions' remainders
        assert r.upper_bound - r.lower_bound < 1e-3


def test_corridor_on_one_chain_stays_sound() -> None:
    T = 6
    p = {"lo_a": [-0.6] * T, "hi_a": [0.8] * T, "lo_b": [-0.7] * T, "M": [0.02, 0.0],
         "C": [[0.04, -0.02], [-0.02, 0.03]]}
    r = api.load(source=CORRIDOR).query(p)
    rng = np.random.default_rng(3)
    z = np.cumsum(rng.standard_normal((300_000, T, 2)) @ np.linalg.cholesky(np.asarray(p["C"])).T + p["M"], axis=1)
    ok = ((z[..., 0] > -0.6) & (z[..., 0] < 0.8) & (z[..., 1] > -0.7)).all(axis=1)
    m, se = float(ok.mean()), float(np.sqrt(ok.mean() * (1 - ok.mean()) / 300_000))
    assert r.lower_bound <= m + 5 * se + 1e-9 and r.upper_bound >= m - 5 * se - 1e-9


def test_paper_examples_not_taken() -> None:
    for name in ("avoid_obstacle", "avoid_car_crash", "battery_aware_flight"):
        src = ROOT / "examples" / f"{name}.psp"
        if not src.exists():
            continue
        params = sorted((ROOT / "examples").glob(f"{name}*.json"))
        if not params:
            continue
        r = api.load(src).query(json.loads(params[0].read_text()))
        assert "state2d" not in r.method


PAIR2 = """bool Pair2(double[] lo_a, double[] lo_b, double[2] M, double[2, 2] C, double ka, double kb) {
  double a = 0.0;  double b = 0.0;  bool ok = True;
  for (int i = 0; i < len(lo_a); i++) {
    d = Gaussian(M, C);
    a = ka * a + d[0];
    b = kb * b + d[1];
    ok = ok && a > lo_a[i] && b > lo_b[i];
  }
  return ok;
}"""


@pytest.mark.parametrize("ka,kb,rho", [(0.9, 0.6, -0.7), (0.8, 0.95, 0.7), (-0.8, 0.9, -0.5), (0.9, 0.9, 0.99)])
def test_pair_factors_and_signs(ka: float, kb: float, rho: float) -> None:
    """Different factors (only the product side is a comparison), a negative factor (cross covariances change
    sign: not bounded here), a nearly degenerate pair: each still contains the Monte Carlo estimate."""
    T = 7
    C = [[0.09, rho * 0.3 * 0.25], [rho * 0.3 * 0.25, 0.0625]]
    p = {"lo_a": [-0.7] * T, "lo_b": [-0.6] * T, "M": [0.05, 0.03], "C": C, "ka": ka, "kb": kb}
    r = api.load(source=PAIR2).query(p)
    m, se = _mc(p, T, ka, kb, False, 300_000, 11)
    assert r.lower_bound <= m + 5 * se + 1e-9, (r.lower_bound, m, r.method)
    assert r.upper_bound >= m - 5 * se - 1e-9, (r.upper_bound, m, r.method)
    if ka > 0 and kb > 0 and abs(rho) < 0.9:
        assert "state2d" in r.method


def test_batch_rows_differ() -> None:
    """A batch whose rows fall in different cases (signs of the cross covariance, degenerate) is bounded row by
    row."""
    prog = api.load(source=PAIR)
    T = 6
    rows = []
    for rho in (-0.6, 0.0, 0.6, 1.0):
        C = [[0.04, rho * 0.2 * 0.2], [rho * 0.2 * 0.2, 0.04]]
        rows.append({"lo_a": [-0.5] * T, "lo_b": [-0.5] * T, "M": [0.0, 0.0], "C": C, "ka": 1.0, "kb": 1.0,
                     "a0": 0.0, "b0": 0.0})
    res = prog.query_batch(rows)
    for k, p in enumerate(rows):
        m, se = _mc(p, T, 1.0, 1.0, False, 200_000, 5)
        lo, hi = float(res.lower_bound[k]), float(res.upper_bound[k])
        assert lo <= m + 5 * se + 1e-9 and hi >= m - 5 * se - 1e-9, (k, lo, hi, m)
