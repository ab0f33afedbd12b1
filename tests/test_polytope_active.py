"""Step 3b of inference/polytope.py: many half-spaces over three variables, the active faces found by cutting
planes; against the dense face lattice, Monte Carlo, and the same prism written with only its binding times."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import psp_lang.api as api
from psp_lang.inference.polytope import poly3_active, poly3_fail

PRISM = """
bool Prism(double[] t, double lo, double hi, double ylo, double yhi, double mp, double vp, double mv, double vv,
           double my, double vy, double c)
{
  p0 = Gaussian(mp, vp);
  v = Gaussian(mv, vv);
  y = Gaussian(my, vy);
  bool ok = y > ylo && y < yhi;
  for (int i = 0; i < len(t); i++)
  {
    double pos = p0 + v * t[i] + c * y;
    ok = ok && pos > lo;
    ok = ok && pos < hi;
  }
  return ok;
}
"""


def _random_faces(rng: np.random.Generator, n_real: int, n_extra: int) -> tuple[np.ndarray, np.ndarray]:
    A = rng.normal(size=(n_real + n_extra, 3))
    A /= np.linalg.norm(A, axis=1, keepdims=True)
    g = np.concatenate([rng.uniform(0.8, 2.0, n_real), rng.uniform(2.5, 4.0, n_extra)])
    return A, g


@settings(max_examples=3, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_many_faces_agree_with_the_dense_lattice_and_monte_carlo(seed: int) -> None:
    rng = np.random.default_rng(seed)
    A, g = _random_faces(rng, 7, 23)  # 30 faces: the dense lattice still takes them
    e = np.full(g.shape, 1e-15)
    lo_a, hi_a, ok_a = poly3_active(A[None], g[None], e[None], np.array([2e-4]))
    lo_d, hi_d, ok_d = poly3_fail(A[None], g[None], e[None], np.array([2e-4]))
    if ok_d[0]:  # two sound brackets of one number (also an undecided row's lower bound on failure)
        assert lo_a[0] <= hi_d[0] + 1e-12 and lo_d[0] <= hi_a[0] + 1e-12
    if ok_a[0]:
        assert hi_a[0] - lo_a[0] < 1e-3
    z = rng.normal(size=(300_000, 3))
    fail = float(np.mean(np.any(z @ A.T >= g, axis=1)))
    se = np.sqrt(max(fail * (1 - fail), 1e-6) / len(z))
    assert lo_a[0] - 5 * se <= fail <= hi_a[0] + 5 * se


def test_empty_and_whole_space_with_many_faces() -> None:
    rng = np.random.default_rng(2)
    A, g = _random_faces(rng, 10, 30)
    e = np.zeros_like(g)
    lo, hi, ok = poly3_active(A[None], np.full((1, 40), -1.0), e[None], np.array([2e-4]))  # the mean violates all
    if ok[0]:
        assert hi[0] >= 1.0 - 1e-12
    lo, hi, ok = poly3_active(A[None], np.full((1, 40), 50.0), e[None], np.array([2e-4]))  # every face far out
    assert ok[0] and lo[0] <= 1e-15 and hi[0] < 1e-12


def test_prism_of_a_sampled_corridor_matches_its_binding_times() -> None:
    prog = api.load(PRISM)
    base = {"lo": -1.0, "hi": 1.2, "ylo": -0.8, "yhi": 1.0, "mp": 0.0, "vp": 0.09, "mv": 0.05, "vv": 0.02,
            "my": 0.1, "vy": 0.2, "c": 0.3}
    many = prog.query(dict(base, t=np.linspace(0, 4, 200).tolist()), samples=0, explain=False)
    two = prog.query(dict(base, t=[0.0, 4.0]), samples=0, explain=False)  # the same event: the walls bind at the ends
    assert "polytope" in many.method and not many.notes
    assert many.upper_bound - many.lower_bound < 1e-4
    assert many.lower_bound <= two.upper_bound + 1e-12 and two.lower_bound <= many.upper_bound + 1e-12
