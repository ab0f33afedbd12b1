"""Soundness on generated programs: the certified interval must agree with Monte Carlo.

Programs mix affine and nonlinear expressions, Gaussian (scalar, hierarchical,
multivariate) and other families, conjunctions, disjunctions, negations and
nested loops. The check: lower <= MC + 4 se and upper >= MC - 4 se.
"""

from __future__ import annotations

import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import psp_lang.api as api

DRAWS = """  a = Gaussian(0.3, 1.0);
  b = Gaussian(a * 0.5, 0.5);
  double[2] mu; mu[0] = 0.2; mu[1] = -0.1;
  double[2, 2] S; S[0, 0] = 1.0; S[0, 1] = 0.6; S[1, 0] = 0.6; S[1, 1] = 2.0;
  w = Gaussian(mu, S);
  z = Beta(2.0, 3.0);
  e = Exponential(1.5);
  k ~ Poisson(2.0);
"""

TERMS = ["a", "b", "w[0]", "w[1]", "a + c[i] * b", "w[0] * c[i] - w[1]", "2.0 * a - b + c[i]",
         "a * b", "abs(a - c[i])", "max(a, w[1])", "z + c[i] * 0.1", "e", "k", "z * e", "g", "a + g * c[i]"]
CMPS = ["<", ">", "<=", ">="]


@st.composite
def programs(draw: st.DrawFn) -> str:
    n_atoms = draw(st.integers(1, 3))
    atoms = []
    for _ in range(n_atoms):
        t = draw(st.sampled_from(TERMS))
        op = draw(st.sampled_from(CMPS))
        thr = draw(st.sampled_from(["c[i]", "0.0", "0.5", "-0.4", "1.2"]))
        atom = f"({t} {op} {thr})"
        if draw(st.booleans()):
            atom = f"(!f || {atom})" if draw(st.booleans()) else f"!{atom}"
        atoms.append(atom)
    inner = draw(st.sampled_from(["&&", "||"])).join(atoms)
    acc_op = draw(st.sampled_from(["&&", "||"]))
    init = "True" if acc_op == "&&" else "False"
    nested = draw(st.booleans())
    loop_body = f"    g = Gaussian(c[i] * 0.2, 0.3);\n    f ~ Bernoulli(0.3);\n    r = r {acc_op} ({inner});\n"
    if nested:
        loop_body = f"    g = Gaussian(c[i] * 0.2, 0.3);\n    f ~ Bernoulli(0.3);\n    for (int j = 0; j < 2; j++)\n      r = r {acc_op} (({inner}) || c[i] > 1.5 + j);\n"
    neg = "!" if draw(st.booleans()) else ""
    return (f"bool P(double[] c) {{\n{DRAWS}  bool r = {init};\n  for (int i = 0; i < len(c); i++) {{\n"
            f"{loop_body}  }}\n  return {neg}r;\n}}\n")


@settings(max_examples=150, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(programs(), st.lists(st.sampled_from([-1.0, -0.3, 0.0, 0.4, 1.0, 2.0]), min_size=1, max_size=4))
def test_bounds_contain_monte_carlo(src: str, c: list[float]) -> None:
    r = api.load(src).query({"c": c}, samples=20_000, seed=11)
    s = r.sampling
    assert s is not None
    se = math.sqrt(max(s.estimate * (1 - s.estimate), 1.0 / s.samples) / s.samples)
    assert 0.0 <= r.lower_bound <= r.upper_bound <= 1.0
    assert r.lower_bound <= s.estimate + 4 * se + 1e-9, (src, c, r.lower_bound, s.estimate, r.method)
    assert r.upper_bound >= s.estimate - 4 * se - 1e-9, (src, c, r.upper_bound, s.estimate, r.method)


PLANAR = """bool P(double[,] x, double[] b, double[2] Mu, double[2,2] Sigma) {
  w = Gaussian(Mu, Sigma);
  bool ok = True;
  for (int i = 0; i < x.GetLength(0); i++)
    ok = ok && (w[0] * x[i, 0] + w[1] * x[i, 1] + b[i] > 0);
  return ok;
}"""


@settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(2, 40), st.integers(0, 2**31 - 1))
def test_planar_conjunctions_against_monte_carlo(T: int, seed: int) -> None:
    import numpy as np

    rng = np.random.default_rng(seed)
    A = rng.normal(size=(2, 2))
    params = {"x": rng.normal(size=(T, 2)) + [2.0, 0.5], "b": rng.normal(0, 0.5, size=T),
              "Mu": rng.normal(size=2) + [1.0, 0.0], "Sigma": A @ A.T * 0.2 + np.eye(2) * 0.01}
    r = api.load(PLANAR).query(params, samples=50_000, seed=seed % 1000)
    s = r.sampling
    assert s is not None
    se = math.sqrt(max(s.estimate * (1 - s.estimate), 1.0 / s.samples) / s.samples)
    assert r.lower_bound <= s.estimate + 4 * se + 1e-9
    assert r.upper_bound >= s.estimate - 4 * se - 1e-9


@settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(programs(), st.lists(st.lists(st.sampled_from([-1.0, -0.3, 0.0, 0.4, 1.0, 2.0]), min_size=3, max_size=3),
                            min_size=1, max_size=4))
def test_batch_equals_single_queries(src: str, cs: list[list[float]]) -> None:
    prog = api.load(src)
    batch = prog.query_batch([{"c": c} for c in cs])
    for k, c in enumerate(cs):
        r = prog.query({"c": c})
        assert abs(batch.lower_bound[k] - r.lower_bound) < 1e-12 and abs(batch.upper_bound[k] - r.upper_bound) < 1e-12
