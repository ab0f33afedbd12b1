"""Step 2b of inference/polytope.py: half-spaces implied by two others (the walls of one linear motion at several
times) are dropped soundly, so the 4-D cells decide the face lattice; checked against Monte Carlo."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import psp_lang.api as api
from psp_lang.inference.polytope import drop_concurrent

GEN = Path(__file__).resolve().parent.parent / "benchmarks" / "generality"


def test_implied_half_space_is_a_copy_of_its_witness() -> None:
    a0, a2 = np.array([1.0, 0.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0, 0.0])
    mids = [a0 + t * a2 for t in (0.0, 0.5, 1.0)]
    A = np.array([m / np.linalg.norm(m) for m in mids] + [[0.0, 1.0, 0.0, 0.0]])[None]
    g = np.array([[1.0, 1.0 / np.linalg.norm(mids[1]), 1.0 / np.linalg.norm(mids[2]), 2.0]])
    A2, g2, e2, dropped = drop_concurrent(A, g, np.zeros_like(g))
    assert dropped[0].tolist() == [False, True, False, False]  # the middle wall is implied by the other two
    assert np.array_equal(A2[0, 1], A2[0, 0]) and g2[0, 1] == g2[0, 0] and 0 <= e2[0, 1] < 1e-12
    g_loose = g.copy()
    g_loose[0, 1] -= 1e-3  # tighter than the two others allow: not implied, kept
    assert not drop_concurrent(A, g_loose, np.zeros_like(g))[3].any()


@settings(max_examples=3, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_concurrent_walls_in_4d_against_monte_carlo(seed: int) -> None:
    rng = np.random.default_rng(seed)
    params = json.loads((GEN / "poly4.params.json").read_text())
    M = rng.normal(size=(4, 4)) * 0.15
    params["Sigma"] = (M @ M.T + np.diag(rng.uniform(0.02, 0.08, 4))).tolist()
    params["Mu"] = (np.array(params["Mu"]) + rng.normal(scale=0.1, size=4)).tolist()
    r = api.load(GEN / "poly4.psp").query(params, samples=0, explain=False)
    S, mu = np.array(params["Sigma"]), np.array(params["Mu"])
    x = rng.multivariate_normal(mu, S, size=400_000)
    t1, t2, wx, wy, vm = params["tau1"], params["tau2"], params["wallX"], params["wallY"], params["vmax"]
    ok = (x[:, 0] < wx) & (x[:, 0] + t1 * x[:, 2] < wx) & (x[:, 0] + t2 * x[:, 2] < wx) & (x[:, 1] > wy) \
        & (x[:, 1] + t1 * x[:, 3] > wy) & (x[:, 1] + t2 * x[:, 3] > wy) & (x[:, 2] < vm) & (x[:, 2] > -vm)
    p = float(ok.mean())
    se = np.sqrt(max(p * (1 - p), 1e-6) / len(x))
    assert r.lower_bound - 5 * se <= p <= r.upper_bound + 5 * se, (r.lower_bound, p, r.upper_bound)
    assert r.upper_bound - r.lower_bound < 0.2  # (4-D widths vary with the draw and the refinement reached)

