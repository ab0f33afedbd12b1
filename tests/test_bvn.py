"""The bivariate normal probabilities every 2-D bound is built on, against a 30-digit reference (mpmath
quadrature of Pr(X < h, Y < k) = int_{-inf}^{h} phi(x) Phi((k - r x) / sqrt(1 - r^2)) dx)."""

from __future__ import annotations

import mpmath as mp
import numpy as np
import pytest

from psp_lang.inference.bvn import bvn_bracket, bvn_lower, owen_lower

mp.mp.dps = 30


def reference(h: float, k: float, r: float) -> float:
    H, K, R = mp.mpf(h), mp.mpf(k), mp.mpf(r)
    s = mp.sqrt(1 - R * R)
    pts = [-mp.inf]
    if R != 0 and K / R < H:
        pts.append(K / R)  # the integrand's kink
    pts.append(H)
    return float(mp.quad(lambda x: mp.npdf(x) * mp.ncdf((K - R * x) / s), pts))


EDGES = [(0.0, 0.0), (0.0, 1.0), (1.0, 0.0), (-0.0, -1.0), (3.0, 3.0), (-3.0, -3.0), (-5.0, 6.0), (2.0, -2.0),
         (1e-300, 1e-300), (1e-300, -1e-300), (-8.0, -8.0), (8.0, 8.0), (3.0, 3.0000001), (-1.0, -1.2)]
RHOS = [0.0, 0.3, -0.6, 0.925, 0.99, -0.99, 0.999999, -0.9999999, 1 - 1e-10, 1 - 1e-15, -1 + 1e-12]


@pytest.mark.parametrize("h,k", EDGES)
def test_edges_within_a_few_ulps(h: float, k: float) -> None:
    for r in RHOS:
        got = float(bvn_lower(np.array([h]), np.array([k]), np.array([r]))[0])
        assert abs(got - reference(h, k, r)) <= 4e-16, (h, k, r, got, reference(h, k, r))


def test_random_high_correlations_within_a_few_ulps() -> None:
    rng = np.random.default_rng(7)
    n = 60
    h, k = rng.normal(0, 3, n), rng.normal(0, 3, n)
    r = np.sign(rng.normal(size=n)) * (1 - 10 ** rng.uniform(-15, np.log10(0.075), n))
    got = bvn_lower(h, k, r)
    want = np.array([reference(*v) for v in zip(h, k, r)])
    assert np.max(np.abs(got - want)) <= 4e-16
    # the Owen's T path alone agrees where it is used
    assert np.max(np.abs(owen_lower(h, k, r) - want)) <= 4e-16


def test_the_bracket_holds_as_r_reaches_one() -> None:
    for h, k in [(0.5, 0.5), (1.0, 1.0 + 1e-9), (-2.0, -2.0)]:
        for r in (1 - 1e-12, 1 - 1e-15, 1.0, -1.0, -1 + 1e-13):
            lo, hi = bvn_bracket(np.array([h]), np.array([k]), np.array([r]))
            truth = float(mp.ncdf(min(h, k))) if r == 1.0 else max(0.0, float(mp.ncdf(h) - mp.ncdf(-k))) \
                if r == -1.0 else reference(h, k, r)
            assert lo[0] - 1e-15 <= truth <= hi[0] + 1e-15, (h, k, r, lo, hi, truth)
