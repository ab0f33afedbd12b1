"""Order-free Hunter bounds (hunter.hunter_tree over candidate pairs) and the union's lower bounds.

Checks: the closed form for two conjuncts (Hunter with one pair is inclusion-exclusion); the tree bound is
never looser than the source-order chain; the same conjuncts written in two orders get nearly the same
bound, at least the better of the chain's two; soundness against numpy Monte Carlo on generated
Gauss-Markov programs (interleaved or grouped constraints, a shared non-Gaussian draw, "eventually" ORs).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import psp_lang.api as api
from psp_lang.inference import bounds as B
from psp_lang.inference import hunter as H


def _chain_only(groups, dirs=None):  # type: ignore[no-untyped-def]
    n = len(groups)
    return np.stack([np.arange(n - 1), np.arange(1, n)], axis=1) if n > 1 else np.zeros((0, 2), dtype=np.int64)


def _query(src: str, params: dict[str, object], chain: bool = False) -> tuple[float, float, str]:
    if chain:
        mp = pytest.MonkeyPatch()
        mp.setattr(B, "candidate_pairs", _chain_only)
        try:
            r = api.load(source=src).query(params)
        finally:
            mp.undo()
    else:
        r = api.load(source=src).query(params)
    return r.lower_bound, r.upper_bound, r.method


# --- the bound's arithmetic


def test_two_conjuncts_is_inclusion_exclusion() -> None:
    q1, q2, q12 = 0.1, 0.2, 0.05
    cp, cq = np.array([[1 - q1, 1 - q2]]), np.array([[q1, q2]])
    pp, pq = np.array([[1 - q12]]), np.array([[q12]])
    p_lo, q_lo, _ = H.hunter_tree((cp, cq), (pp, pq), np.array([0, 1]), np.array([0]), np.array([0]), np.array([1]))
    exact = 1 - (q1 + q2 - q12)
    assert exact - 1e-12 < p_lo[0] <= exact and 1 - exact - 1e-12 < q_lo[0] <= 1 - exact


def test_forest_is_maximum_weight() -> None:
    rng = np.random.default_rng(1)
    n = 7
    pairs = np.array([(i, j) for i in range(n) for j in range(i + 1, n)])
    w = rng.uniform(0, 1, (3, len(pairs)))
    w[1, ::3] = 0.0
    got = H.max_forest_weight(w, pairs[:, 0], pairs[:, 1], n)
    for row in range(3):  # Kruskal by hand
        parent = list(range(n))

        def find(x: int, parent: list[int] = parent) -> int:
            while parent[x] != x:
                x = parent[x]
            return x
        tot = 0.0
        for k in np.argsort(-w[row]):
            a, b = find(int(pairs[k, 0])), find(int(pairs[k, 1]))
            if a != b and w[row, k] > 0:
                parent[a] = b
                tot += w[row, k]
        assert abs(got[row] - tot) < 1e-12


def test_union_lower_is_a_lower_bound_on_disjoint_and_nested_events() -> None:
    # disjoint events (all pairs evaluated as 0): the union is the sum
    q = np.array([[0.1, 0.2, 0.05, 0.15]])
    la, lb = np.array([0, 0, 0, 1, 1, 2]), np.array([1, 2, 3, 2, 3, 3])
    got = H.union_lower(q, q, np.zeros((1, 6)), la, lb)
    assert 0.5 - 1e-9 < got[0] <= 0.5 + 1e-15
    # nested events (A1 in A2 in ...): the union is the largest; pairs: the smaller of the two
    w = np.minimum(q[:, la], q[:, lb])
    assert H.union_lower(q, q, w, la, lb)[0] <= 0.2 + 1e-15  # rounding: hunter_tree subtracts SLACK


def test_candidates_hold_the_chain_and_cross_constraint_pairs() -> None:
    groups = ["a", "b"] * 5  # interleaved: a0 b0 a1 b1 ...
    got = {tuple(p) for p in H.candidate_pairs(groups).tolist()}
    assert {(i, i + 1) for i in range(9)} <= got and (0, 2) in got and len(got) <= 10 * 10
    grouped = ["a"] * 5 + ["b"] * 5
    got = {tuple(p) for p in H.candidate_pairs(grouped).tolist()}
    assert (0, 5) in got and (4, 9) in got  # step t of one constraint with step t of the other


# --- programs

CLIMB = """bool Climb(double[] rate, double v, double drain, double w, double c, double ceil, double reserve)
{{
  alt = 0.0;
  batt = 100.0;
  bool okA = True;
  bool okB = True;
  for (int i = 0; i < rate.GetLength(0); i++)
  {{
    r = Gaussian(rate[i], v);
    alt = alt + r;
    d = Gaussian(drain, w);
    batt = batt - c * r - d;
    {body}
  }}
  return {ret};
}}
"""
INTERLEAVED = dict(body="okA = okA && alt < ceil && batt > reserve;", ret="okA")
GROUPED = dict(body="okA = okA && alt < ceil;\n    okB = okB && batt > reserve;", ret="okA && okB")
CLIMB_P = {"rate": [0.3] * 30, "v": 0.5, "drain": 0.5, "w": 0.1, "c": 1.0, "ceil": 16.0, "reserve": 72.0}


def test_order_free_climb() -> None:
    inter, grouped = CLIMB.format(**INTERLEAVED), CLIMB.format(**GROUPED)
    lo_i, up_i, m_i = _query(inter, CLIMB_P)
    lo_g, up_g, _ = _query(grouped, CLIMB_P)
    old_i, old_ui, _ = _query(inter, CLIMB_P, chain=True)
    old_g, old_ug, _ = _query(grouped, CLIMB_P, chain=True)
    assert m_i.startswith("hunter-chain")
    assert min(lo_i, lo_g) >= max(old_i, old_g) - 1e-9  # at least the better order's chain
    assert abs(lo_i - lo_g) < 5e-3 and abs(up_i - up_g) < 5e-3  # nearly the same, whatever the order
    assert up_i <= old_ui + 1e-9 and up_g <= old_ug + 1e-9
    assert lo_i <= 0.8225 + 0.003 <= up_i + 0.006  # the truth (numpy MC, 1e6 samples): 0.8225 +- 0.0004


# --- generated Gauss-Markov programs against numpy Monte Carlo


@st.composite
def specs(draw: st.DrawFn) -> dict[str, object]:
    return {
        "T": draw(st.integers(3, 9)),
        "a": draw(st.sampled_from([1.0, 0.9, 0.6])),
        "b": draw(st.sampled_from([0.5, -0.8, 0.0])),
        "hi": draw(st.sampled_from([1.5, 2.5, 4.0])),
        "lo": draw(st.sampled_from([-1.0, -2.5])),
        "cy": draw(st.sampled_from([1.0, 2.0])),
        "th": draw(st.sampled_from([0.3, 1.0])),
        "atoms": draw(st.lists(st.sampled_from(["hi", "lo", "cy", "mix"]), min_size=1, max_size=3, unique=True)),
        "grouped": draw(st.booleans()),
        "eventually": draw(st.booleans()),
    }


ATOM_SRC = {"hi": "p < hi", "lo": "p > lo", "cy": "y - p < cy", "mix": "(p < hi || z > th)"}


def _program(s: dict[str, object]) -> str:
    atoms = s["atoms"]
    assert isinstance(atoms, list)
    op, init = ("||", "False") if s["eventually"] else ("&&", "True")
    if s["eventually"]:  # "eventually some atom fails": an OR of the negations
        conds = [f"!({ATOM_SRC[a]})" for a in atoms]
    else:
        conds = [ATOM_SRC[a] for a in atoms]
    if s["grouped"]:
        decl = "".join(f"  bool ok{k} = {init};\n" for k in range(len(atoms)))
        body = "".join(f"    ok{k} = ok{k} {op} {c};\n" for k, c in enumerate(conds))
        ret = f" {op} ".join(f"ok{k}" for k in range(len(atoms)))
    else:
        decl = f"  bool ok0 = {init};\n"
        body = f"    ok0 = ok0 {op} " + f" {op} ".join(conds) + ";\n"
        ret = "ok0"
    return ("bool G(double[] u, double a, double b, double hi, double lo, double cy, double th)\n{\n"
            "  p = 0.0;\n  y = 0.0;\n  z = Exponential(1.0);\n" + decl +
            "  for (int i = 0; i < u.GetLength(0); i++)\n  {\n"
            "    e = Gaussian(0.0, 0.3);\n    f = Gaussian(0.0, 0.2);\n"
            "    p = a * p + u[i] + e;\n    y = y + b * e + f;\n" + body + "  }\n  return " + ret + ";\n}\n")


def _mc(s: dict[str, object], n: int, seed: int) -> float:
    rng = np.random.default_rng(seed)
    T = int(s["T"])  # type: ignore[call-overload]
    a, b = float(s["a"]), float(s["b"])  # type: ignore[arg-type]
    hi, lo, cy, th = (float(s[k]) for k in ("hi", "lo", "cy", "th"))  # type: ignore[arg-type]
    p, y, z = np.zeros(n), np.zeros(n), rng.exponential(1.0, n)
    ok = np.ones(n, dtype=bool)
    for i in range(T):
        e, f = rng.normal(0, math.sqrt(0.3), n), rng.normal(0, math.sqrt(0.2), n)
        p = a * p + 0.1 * i + e
        y = y + b * e + f
        for at in s["atoms"]:  # type: ignore[attr-defined]
            ok &= {"hi": p < hi, "lo": p > lo, "cy": y - p < cy, "mix": (p < hi) | (z > th)}[at]
    return float((~ok).mean() if s["eventually"] else ok.mean())


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(specs())
def test_sound_and_never_looser_than_the_chain(s: dict[str, object]) -> None:
    src = _program(s)
    T = int(s["T"])  # type: ignore[call-overload]
    params = {"u": [0.1 * i for i in range(T)], **{k: s[k] for k in ("a", "b", "hi", "lo", "cy", "th")}}
    lo, up, method = _query(src, params)
    n = 200_000
    est = _mc(s, n, 7)
    se = math.sqrt(max(est * (1 - est), 4.0 / n) / n)  # 5 se >= 10 / n: no failure in n runs is likely at q < 1e-5
    assert lo <= est + 5 * se + 1e-9 and up >= est - 5 * se - 1e-9, (src, lo, up, est)
    if "hunter-chain" in method:
        old_lo, old_up, _ = _query(src, params, chain=True)
        assert lo >= old_lo - 1e-9 and up <= old_up + 1e-9, (src, lo, up, old_lo, old_up)


def test_batch_rows_match_single_queries() -> None:
    prog = api.load(source=CLIMB.format(**INTERLEAVED))
    ps = [dict(CLIMB_P, ceil=c, reserve=r) for c, r in ((16.0, 72.0), (14.0, 71.0), (18.0, 74.0), (30.0, 60.0))]
    batch = prog.query_batch(ps)
    for k, p in enumerate(ps):
        one = prog.query(p)
        assert abs(batch.lower_bound[k] - one.lower_bound) < 1e-9
        assert abs(batch.upper_bound[k] - one.upper_bound) < 1e-9


def test_range_min() -> None:
    rng = np.random.default_rng(0)
    x = rng.uniform(size=(3, 50))
    lo = rng.integers(0, 49, 200)
    hi = np.minimum(lo + rng.integers(1, 40, 200), 50)
    ref = np.array([[x[b, a:c].min() for a, c in zip(lo, hi)] for b in range(3)])
    assert np.array_equal(H._range_min(x, lo, hi), ref)
