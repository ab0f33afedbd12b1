"""Gaussian polytopes (inference/polytope.py, inference/tvn.py): closed forms, random 3-D and 4-D polytopes
against Monte Carlo, complements (a program that is an OR), degenerate inputs, and the paper's examples,
which the method must leave alone."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy import stats

import psp_lang.api as api
from psp_lang.inference import bounds, polytope
from psp_lang.inference.tvn import tvn_upper

P = stats.norm.cdf
EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def poly_src(k: int, op: str = "<", join: str = "&&") -> str:
    """A k-dimensional Gaussian vector and one half-space per row of A."""
    terms = " + ".join(f"w[{j}] * A[i, {j}]" for j in range(k))
    init = "True" if join == "&&" else "False"
    return f"""bool Poly(double[] Mu, double[,] Sigma, double[,] A, double[] d) {{
  w = Gaussian(Mu, Sigma);
  bool ok = {init};
  for (int i = 0; i < d.Length; i++) {{
    ok = ok {join} ({terms} {op} d[i]);
  }}
  return ok;
}}"""


def mc(params: dict, n: int, seed: int, below: bool = True) -> tuple[float, float]:  # type: ignore[type-arg]
    """Monte Carlo estimate and standard error of Pr(all A w < d) (or of its complement's OR form)."""
    rng = np.random.default_rng(seed)
    A = np.array(params["A"])
    X = rng.multivariate_normal(params["Mu"], params["Sigma"], size=n)
    hit = np.all(X @ A.T < np.array(params["d"]), axis=1)
    p = float(np.mean(hit if below else ~hit))
    return p, max(np.sqrt(p * (1 - p) / n), 1.0 / n)


def random_case(k: int, n: int, seed: int) -> dict:  # type: ignore[type-arg]
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, k))
    A /= np.linalg.norm(A, axis=1)[:, None]
    M = rng.normal(size=(k, k)) * 0.5
    S = M @ M.T + 0.5 * np.eye(k)
    return {"Mu": (rng.normal(size=k) * 0.3).tolist(), "Sigma": S.tolist(), "A": A.tolist(),
            "d": (0.3 + rng.uniform(0, 1.5, size=n)).tolist()}


def test_orthant_closed_form() -> None:
    src = """bool O(double[] Mu, double[,] Sigma) {
  w = Gaussian(Mu, Sigma);
  return w[0] < 0.0 && w[1] < 0.0 && w[2] < 0.0;
}"""
    for r12, r13, r23 in [(0.3, -0.2, 0.5), (0.0, 0.0, 0.0), (0.9, 0.8, 0.75), (-0.4, -0.3, -0.2)]:
        S = [[1.0, r12, r13], [r12, 1.0, r23], [r13, r23, 1.0]]
        r = api.load(src).query({"Mu": [0.0, 0.0, 0.0], "Sigma": S})
        truth = 1 / 8 + (np.arcsin(r12) + np.arcsin(r13) + np.arcsin(r23)) / (4 * np.pi)
        assert r.method.startswith("polytope"), r.method
        assert r.lower_bound <= truth <= r.upper_bound
        assert r.upper_bound - r.lower_bound < 1e-3


def test_tvn_closed_form_and_bracket() -> None:
    r = np.array([[0.3, -0.5, 0.2], [0.95, 0.9, 0.9], [-0.45, -0.45, -0.05]])
    lo, hi = tvn_upper(np.zeros((3, 3)), r, np.full(3, 1e-6))
    truth = 1 / 8 + np.arcsin(r).sum(axis=1) / (4 * np.pi)
    assert np.all(lo <= truth) and np.all(truth <= hi) and np.all(hi - lo < 3e-6)
    # independent: the product of the three tails
    h = np.array([[0.5, -1.0, 2.0]])
    lo, hi = tvn_upper(h, np.zeros((1, 3)), np.array([1e-7]))
    truth = float(np.prod(1 - P(h)))
    assert lo[0] <= truth <= hi[0]


def test_product_of_independent_intervals() -> None:
    src = """bool Box(double[] Mu, double[,] Sigma, double[] lo, double[] hi) {
  w = Gaussian(Mu, Sigma);
  bool ok = True;
  for (int j = 0; j < 3; j++) { ok = ok && w[j] > lo[j] && w[j] < hi[j]; }
  return ok;
}"""
    mu, sd = np.array([0.2, -0.1, 0.4]), np.array([1.0, 2.0, 0.5])
    lo, hi = np.array([-1.0, -2.5, 0.0]), np.array([1.5, 1.0, 0.9])
    r = api.load(src).query({"Mu": mu.tolist(), "Sigma": np.diag(sd**2).tolist(), "lo": lo.tolist(),
                             "hi": hi.tolist()})
    truth = float(np.prod(P((hi - mu) / sd) - P((lo - mu) / sd)))
    assert r.method.startswith("polytope"), r.method
    assert r.lower_bound <= truth <= r.upper_bound
    assert r.upper_bound - r.lower_bound < 1e-3


@settings(max_examples=6, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.integers(3, 9), st.integers(0, 10**6))
def test_random_3d_polytopes_against_monte_carlo(n: int, seed: int) -> None:
    params = random_case(3, n, seed)
    r = api.load(poly_src(3)).query(params)
    p, se = mc(params, 400_000, seed)
    assert r.lower_bound - 5 * se <= p <= r.upper_bound + 5 * se, (r.lower_bound, p, r.upper_bound)
    if r.method.startswith("polytope") and not r.notes:
        assert r.upper_bound - r.lower_bound < 1e-3


@settings(max_examples=3, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.integers(4, 6), st.integers(0, 10**6))
def test_random_4d_polytopes_against_monte_carlo(n: int, seed: int) -> None:
    params = random_case(4, n, seed)
    r = api.load(poly_src(4)).query(params, budget=0.3)
    p, se = mc(params, 400_000, seed)
    assert r.lower_bound - 5 * se <= p <= r.upper_bound + 5 * se, (r.lower_bound, p, r.upper_bound)
    assert r.upper_bound - r.lower_bound < 0.1


def test_or_of_half_spaces_is_the_complement() -> None:
    params = random_case(3, 5, 7)
    params["d"] = (np.array(params["d"]) - 1.2).tolist()
    r = api.load(poly_src(3, ">", "||")).query(params)  # OR_i (a_i w > d_i) = NOT AND_i (a_i w <= d_i)
    p, se = mc(params, 400_000, 3, below=False)
    assert r.method.startswith("polytope"), r.method
    assert r.lower_bound - 5 * se <= p <= r.upper_bound + 5 * se
    assert r.upper_bound - r.lower_bound < 1e-3


def test_rank_two_in_three_variables_and_degenerate_inputs() -> None:
    params = random_case(3, 5, 11)
    A = np.array(params["A"])
    A[:, 2] = A[:, 0]  # every direction reads w0 + w2 the same: rank 2
    params["A"] = A.tolist()
    r = api.load(poly_src(3)).query(params)
    p, se = mc(params, 400_000, 5)
    assert r.lower_bound - 5 * se <= p <= r.upper_bound + 5 * se
    assert r.upper_bound - r.lower_bound < 1e-3
    # a singular covariance: the Hunter chain takes the row, with a note
    sing = dict(params, Sigma=[[1.0, 1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    r = api.load(poly_src(3)).query(sing)
    p, se = mc(sing, 200_000, 6)
    assert r.lower_bound - 5 * se <= p <= r.upper_bound + 5 * se
    assert any("degenerate" in x for x in r.notes)
    # duplicated and parallel half-spaces, and a pyramid apex where four faces meet
    dup = random_case(3, 4, 12)
    dup["A"] = dup["A"] + [dup["A"][0], dup["A"][1]]
    dup["d"] = dup["d"] + [dup["d"][0], dup["d"][1] + 0.5]
    r = api.load(poly_src(3)).query(dup)
    p, se = mc(dup, 400_000, 8)
    assert r.lower_bound - 5 * se <= p <= r.upper_bound + 5 * se
    assert r.upper_bound - r.lower_bound < 1e-3
    apex = {"Mu": [0.0, 0.0, 0.0], "Sigma": np.eye(3).tolist(), "d": [0.5, 0.5, 0.5, 0.5, 1.0],
            "A": [[0.6, 0.0, 0.8], [-0.6, 0.0, 0.8], [0.0, 0.6, 0.8], [0.0, -0.6, 0.8], [0.0, 0.0, -1.0]]}
    r = api.load(poly_src(3)).query(apex)
    p, se = mc(apex, 400_000, 9)
    assert r.lower_bound - 5 * se <= p <= r.upper_bound + 5 * se


def test_extreme_magnitudes_stay_sound() -> None:
    params = random_case(3, 5, 21)
    for scale in (1e-120, 1e120):
        q = dict(params, Mu=(np.array(params["Mu"]) * scale).tolist(),
                 Sigma=(np.array(params["Sigma"]) * scale * scale).tolist(), d=(np.array(params["d"]) * scale).tolist())
        r = api.load(poly_src(3)).query(q)
        p, se = mc(params, 200_000, 4)
        assert r.lower_bound - 5 * se <= p <= r.upper_bound + 5 * se, (scale, r.lower_bound, r.upper_bound)


def test_large_components_decline_quickly() -> None:
    params = random_case(3, 300, 1)  # three variables: step 3b takes it; more variables: declined at plan time
    r = api.load(poly_src(3)).query(params)
    p, se = mc(params, 200_000, 3)
    assert r.lower_bound - 5 * se <= p <= r.upper_bound + 5 * se
    if not r.method.startswith("polytope"):
        return
    assert r.upper_bound - r.lower_bound < 0.137  # the engine's chain alone: [0, 0.137]
    params = random_case(4, 300, 1)
    assert not api.load(poly_src(4)).query(params).method.startswith("polytope")


@pytest.mark.parametrize("name", sorted(p.name.split(".")[0] for p in EXAMPLES.glob("*.params.json")))
def test_paper_examples_keep_their_method(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    params = json.loads((EXAMPLES / f"{name}.params.json").read_text())
    src = (EXAMPLES / f"{name}.psp").read_text()
    with_it = api.load(src).query(params)
    monkeypatch.setattr(bounds, "BUILDERS", [b for b in bounds.BUILDERS if b is not polytope.build])
    without = api.load(src).query(params)
    assert "polytope" not in with_it.method
    assert (with_it.lower_bound, with_it.upper_bound, with_it.method) == \
        (without.lower_bound, without.upper_bound, without.method)


@settings(max_examples=3, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.integers(5, 9), st.integers(0, 10**6))
def test_six_dimensions_by_the_cherry_tree(n: int, seed: int) -> None:
    params = random_case(6, n, seed)
    r = api.load(poly_src(6)).query(params)
    p, se = mc(params, 400_000, seed)
    assert r.method.startswith("polytope"), r.method
    assert r.lower_bound - 5 * se <= p <= r.upper_bound + 5 * se, (r.lower_bound, p, r.upper_bound)
    assert any("t-cherry" in x for x in r.notes)
