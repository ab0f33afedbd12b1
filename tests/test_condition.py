"""Conditioning on shared Bernoulli draws (inference/condition.py): closed forms, generated mode-switch
programs against Monte Carlo, and extreme probabilities."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

import psp_lang.api as api

P = stats.norm.cdf

SWITCH = """bool S(double p, double a, double b) {
  mode = Bernoulli(p);
  x = Gaussian(0.0, 1.0);
  return (mode && x < a) || (!mode && x > b);
}"""

DROPOUT = """bool S(double p, double[] t) {
  drop = Bernoulli(p);
  bool ok = True;
  for (int i = 0; i < t.Length; i++) {
    x = Gaussian(0.0, 1.0);
    ok = ok && (drop || x < t[i]);
  }
  return ok;
}"""


def _tight(r, truth: float, width: float = 1e-9) -> None:  # type: ignore[no-untyped-def]
    assert r.lower_bound <= truth + 1e-12 and truth - 1e-12 <= r.upper_bound, (r.lower_bound, truth, r.upper_bound)
    assert r.upper_bound - r.lower_bound <= width, (r.lower_bound, r.upper_bound, r.method, r.notes)


@pytest.mark.parametrize("p,a,b", [(0.3, 1.0, -0.5), (0.0, 2.0, 0.0), (1.0, -1.0, 3.0), (1e-300, 0.5, 0.5),
                                   (1 - 1e-16, 8.0, -8.0)])
def test_a_mode_read_in_both_branches(p: float, a: float, b: float) -> None:
    r = api.load(SWITCH).query({"p": p, "a": a, "b": b})
    _tight(r, p * P(a) + (1 - p) * (1 - P(b)))
    assert "conditioning" in r.method


@pytest.mark.parametrize("n,p,t", [(20, 0.2, 1.5), (50, 0.01, 2.5), (5, 0.5, -1.0)])
def test_a_dropout_read_at_every_step(n: int, p: float, t: float) -> None:
    r = api.load(DROPOUT).query({"p": p, "t": [t] * n})
    _tight(r, p + (1 - p) * P(t) ** n)


def test_the_batch_path_matches_single_queries() -> None:
    prog = api.load(DROPOUT)
    cands = [{"p": p, "t": [t] * 8} for p, t in [(0.1, 1.0), (0.9, -2.0), (0.5, 3.0)]]
    res = prog.query_batch(cands)
    for k, c in enumerate(cands):
        r = prog.query(c)
        assert res.lower_bound[k] == pytest.approx(r.lower_bound, abs=1e-12)
        assert res.upper_bound[k] == pytest.approx(r.upper_bound, abs=1e-12)


def _random_program(rng: np.random.Generator) -> tuple[str, dict[str, object], object]:
    """A random formula over 1-3 Bernoulli modes and 2-3 Gaussian readings, each read several times;
    the program text, its parameters, and a numpy evaluator of the same formula."""
    nb, nx = int(rng.integers(1, 4)), int(rng.integers(2, 4))
    ps = [float(v) for v in rng.uniform(0.05, 0.95, nb)]
    counter = [0]
    thresholds: list[float] = []

    def atom() -> tuple[str, object]:
        if rng.random() < 0.4:
            j = int(rng.integers(nb))
            return f"b{j}", lambda B, X, T, j=j: B[j]
        i, k = int(rng.integers(nx)), counter[0]
        counter[0] += 1
        thresholds.append(float(rng.normal(0.0, 1.0)))
        if rng.random() < 0.5:
            return f"x{i} < c[{k}]", lambda B, X, T, i=i, k=k: X[i] < T[k]
        return f"x{i} + 0.5 * x{(i + 1) % nx} > c[{k}]", lambda B, X, T, i=i, k=k: X[i] + 0.5 * X[(i + 1) % nx] > T[k]

    def tree(depth: int) -> tuple[str, object]:
        if depth == 0 or rng.random() < 0.3:
            s, f = atom()
            if rng.random() < 0.3:
                return f"!({s})", lambda B, X, T, f=f: ~f(B, X, T)  # type: ignore[operator]
            return s, f
        (s1, f1), (s2, f2) = tree(depth - 1), tree(depth - 1)
        if rng.random() < 0.5:
            return f"({s1} && {s2})", lambda B, X, T: f1(B, X, T) & f2(B, X, T)  # type: ignore[operator]
        return f"({s1} || {s2})", lambda B, X, T: f1(B, X, T) | f2(B, X, T)  # type: ignore[operator]

    text, fn = tree(4)
    body = "".join(f"  b{j} = Bernoulli(p[{j}]);\n" for j in range(nb))
    body += "".join(f"  x{i} = Gaussian(0.0, 1.0);\n" for i in range(nx))
    src = f"bool S(double[] p, double[] c) {{\n{body}  return {text} || False;\n}}"
    return src, {"p": ps, "c": thresholds or [0.0]}, (fn, ps, nx)


@pytest.mark.parametrize("seed", range(12))
def test_generated_mode_switches_against_monte_carlo(seed: int) -> None:
    rng = np.random.default_rng(1000 + seed)
    src, params, (fn, ps, nx) = _random_program(rng)
    r = api.load(src).query(params)
    n = 400_000
    mc = np.random.default_rng(seed)
    B = [mc.random(n) < p for p in ps]
    X = [mc.standard_normal(n) for _ in range(nx)]
    hits = fn(B, X, params["c"])  # type: ignore[operator]
    est = float(np.mean(hits))
    se = max(np.sqrt(est * (1 - est) / n), 1.0 / n)
    assert r.lower_bound <= est + 5 * se + 1e-9, (src, r.lower_bound, est, se)
    assert r.upper_bound >= est - 5 * se - 1e-9, (src, r.upper_bound, est, se)
