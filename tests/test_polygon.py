"""The exact Gaussian measure of convex polygons (inference/polygon.py) and its use by the planar kind:
closed forms, quadrature, Monte Carlo, the angular Hunter bound it replaces, and Figure 1 at length."""

from __future__ import annotations

import json
import math
from pathlib import Path

import mpmath as mp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate
from scipy.special import ndtr

import psp_lang.api as api
from psp_lang.inference.bvn import bvn_lower
from psp_lang.inference.planar import _angular_hunter
from psp_lang.inference.polygon import cone_measure, polygon_measure

EX = Path(__file__).resolve().parent.parent / "examples"


def _measure(v: list[list[float]] | np.ndarray, g: list[float] | np.ndarray) -> tuple[float, float, bool]:
    vv = np.asarray(v, float)
    vv = vv / np.linalg.norm(vv, axis=1, keepdims=True)
    gg = np.asarray(g, float)
    m = polygon_measure(vv[None], gg[None], np.zeros((1, len(gg))))
    return float(m.p_lo[0]), float(1.0 - m.q_lo[0]), bool(m.ok[0])


def _contains(lo: float, hi: float, truth: float, width: float = 1e-12) -> None:
    assert lo <= truth <= hi, (lo, truth, hi)
    assert hi - lo <= width, (lo, hi)


@pytest.mark.parametrize("angle", [1e-3, 0.3, 1.0, 2.0, 3.0, math.pi - 1e-3])
def test_wedge_through_the_mean_is_its_angle_over_two_pi(angle: float) -> None:
    a, b = math.pi / 2 + angle / 2, -math.pi / 2 - angle / 2  # outward normals of a wedge opening along +x
    lo, hi, ok = _measure([[math.cos(a), math.sin(a)], [math.cos(b), math.sin(b)]], [0.0, 0.0])
    assert ok
    _contains(lo, hi, angle / (2 * math.pi))


def test_wedge_with_many_redundant_lines_through_its_apex() -> None:
    th = np.linspace(0.1, 1.5, 300)  # normals in an arc of 1.4: the cone's opening is pi - 1.4
    lo, hi, ok = _measure(np.stack([np.cos(th), np.sin(th)], axis=1), np.zeros(300))
    assert ok
    _contains(lo, hi, (math.pi - 1.4) / (2 * math.pi))


def test_strip_half_plane_empty_and_whole_plane() -> None:
    _contains(*_measure([[1, 0], [-1, 0]], [1.0, 0.5])[:2], float(ndtr(1.0) - ndtr(-0.5)))
    _contains(*_measure([[1, 2]], [0.3])[:2], float(ndtr(0.3)))
    lo, hi, ok = _measure([[1, 0], [-1, 0]], [-1.0, 0.5])  # x < -1 and x > 0.5
    assert ok and lo == 0.0 and hi <= 1e-15
    lo, hi, ok = _measure([[1, 0], [0, 1]], [1e300, np.inf])
    assert ok and hi == 1.0 and 1 - 1e-13 <= lo < 1.0
    lo, hi, ok = _measure([[1, 0], [1, 0]], [0.25, 0.25])  # the same constraint twice
    _contains(lo, hi, float(ndtr(0.25)))


def test_triangle_against_quadrature() -> None:
    pts = np.array([[-0.5, -0.3], [1.2, 0.1], [0.2, 1.4]])
    v, g = [], []
    for i in range(3):
        p, q = pts[i], pts[(i + 1) % 3]
        n = np.array([q[1] - p[1], p[0] - q[0]])  # outward for a counter-clockwise triangle
        n /= np.linalg.norm(n)
        v.append(n)
        g.append(float(n @ p))
    lo, hi, ok = _measure(np.array(v), g)
    assert ok

    def ymax(x: float) -> float:
        return min(pts[0, 1] + (x - pts[0, 0]) * (pts[2, 1] - pts[0, 1]) / (pts[2, 0] - pts[0, 0]),
                   pts[2, 1] + (x - pts[2, 0]) * (pts[1, 1] - pts[2, 1]) / (pts[1, 0] - pts[2, 0]))

    def ymin(x: float) -> float:
        return float(pts[0, 1] + (x - pts[0, 0]) * (pts[1, 1] - pts[0, 1]) / (pts[1, 0] - pts[0, 0]))

    truth, err = integrate.dblquad(lambda y, x: math.exp(-(x * x + y * y) / 2) / (2 * math.pi),
                                   pts[0, 0], pts[1, 0], ymin, ymax, epsabs=1e-14, epsrel=1e-13)
    assert lo - 1e-12 <= truth <= hi + 1e-12 and hi - lo < 1e-12


@settings(max_examples=12, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 9))
def test_random_polygons_against_monte_carlo_and_hunter(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(n, 2))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    g = rng.normal(size=n) + 1.2
    m = polygon_measure(v[None], g[None], np.zeros((1, n)))
    assert m.ok[0]
    lo, hi = float(m.p_lo[0]), float(1.0 - m.q_lo[0])
    assert hi - lo < 1e-11
    x = rng.normal(size=(200_000, 2))
    est = float(np.mean(np.all(x @ v.T < g, axis=1)))
    se = math.sqrt(max(est * (1 - est), 1e-6) / len(x))
    assert lo - 5 * se <= est <= hi + 5 * se
    hp, hq = _angular_hunter(v[None], g[None], ndtr(-g)[None], np.zeros(1))
    assert hp[0] <= hi + 1e-14 and lo <= 1.0 - hq[0] + 1e-14  # the exact value lies within Hunter's bounds


def test_batch_rows_are_independent() -> None:
    rng = np.random.default_rng(3)
    B, n = 60, 10
    v = rng.normal(size=(B, n, 2))
    v /= np.linalg.norm(v, axis=2, keepdims=True)
    g = rng.normal(size=(B, n)) * 1.5 + 1.5
    m = polygon_measure(v, g, np.zeros((B, n)))
    for b in range(0, B, 7):
        one = polygon_measure(v[b:b + 1], g[b:b + 1], np.zeros((1, n)))
        assert abs(one.p_lo[0] - m.p_lo[b]) < 1e-15 and abs(one.q_lo[0] - m.q_lo[b]) < 1e-15


def _fig1(T: int) -> dict[str, np.ndarray]:
    x = np.stack([1.0 + 0.05 * np.arange(T), 0.8 * np.sin(np.arange(T) / max(T, 10) * 3) - 0.2], axis=1)
    return {"x": x, "Mu": np.array([1.0, 0.6]), "Sigma": np.array([[0.04, 0.01], [0.01, 0.09]])}


def _cone_truth(p: dict[str, np.ndarray]) -> float:
    """Figure 1 by hand: the cone {w: w . x_i > 0} has the two extreme directions as its edges; its
    probability is a bivariate normal orthant (30-digit mpmath)."""
    x, mu, S = p["x"], p["Mu"], p["Sigma"]
    ang = np.arctan2(x[:, 1], x[:, 0])
    a, b = x[np.argmin(ang)], x[np.argmax(ang)]
    sa, sb = math.sqrt(a @ S @ a), math.sqrt(b @ S @ b)
    r = float(a @ S @ b) / (sa * sb)
    h, k = float(a @ mu) / sa, float(b @ mu) / sb  # Pr(a.w > 0, b.w > 0) = Pr(Z1 < h, Z2 < k), corr r
    mp.mp.dps = 30
    return _bvn_reference(h, k, r)


@pytest.mark.parametrize("T", [300, 10_000])
def test_figure1_is_exact_at_length(T: int) -> None:
    prog = api.load(EX / "avoid_obstacle_any.psp")
    p = _fig1(T)
    r = prog.query(p, samples=0)
    assert r.method == "exact-polygon"
    _contains(r.lower_bound, r.upper_bound, _cone_truth(p))


def test_figure1_shipped_parameters() -> None:
    P = json.loads((EX / "avoid_obstacle.params.json").read_text())
    p = {k: np.array(v, dtype=float) for k, v in P.items()}
    r = api.load(EX / "avoid_obstacle.psp").query(p, samples=0)
    _contains(r.lower_bound, r.upper_bound, _cone_truth(p))


CORRIDOR = """bool Corridor(double[] t, double p0m, double p0v, double vm, double vv, double lo, double hi)
{
  double p0 ~ Gaussian(p0m, p0v);
  double v ~ Gaussian(vm, vv);
  bool ok = True;
  for (int i = 0; i < len(t); i++)
  {
    double pos = p0 + v * t[i];
    bool inside = pos > lo && pos < hi;
    ok = ok && inside;
  }
  return ok;
}
"""


@pytest.mark.parametrize("T", [40, 300, 1000])
def test_corridor_with_uncertain_start_and_speed_is_exact(T: int) -> None:
    """lo < p0 + v t < hi for t in [0, 10]: a parallelogram in the (p0, v) plane (the ends t = 0 and 10 bind)."""
    p = {"t": np.linspace(0, 10, T), "p0m": 0.0, "p0v": 0.04, "vm": 0.05, "vv": 0.01, "lo": -0.5, "hi": 1.0}
    r = api.load(CORRIDOR).query(p, samples=0)
    assert r.method == "exact-polygon" and r.upper_bound - r.lower_bound < 1e-12
    # truth: integrate over p0 the probability that v keeps both ends inside
    s0, sv = 0.2, 0.1

    def inner(p0: float) -> float:
        vlo, vhi = (p["lo"] - p0) / 10, (p["hi"] - p0) / 10
        return math.exp(-p0 * p0 / (2 * s0 * s0)) / (s0 * math.sqrt(2 * math.pi)) * max(
            0.0, float(ndtr((vhi - 0.05) / sv) - ndtr((vlo - 0.05) / sv)))

    truth, _ = integrate.quad(inner, -0.5, 1.0, epsabs=1e-14, epsrel=1e-13, limit=200)
    assert abs(truth - r.lower_bound) < 1e-9


def _bvn_reference(h: float, k: float, r: float) -> float:
    R = mp.mpf(r)
    s = mp.sqrt(1 - R * R)
    return float(mp.quad(lambda t: mp.npdf(t) * mp.ncdf((k - R * t) / s), [-mp.inf, h]))


def test_bivariate_normal_small_probabilities_absolute_error() -> None:
    """bvn is accurate in absolute terms (what the bounds add as allowances), also for tiny probabilities."""
    mp.mp.dps = 40
    for h, k in ((-5.0, -5.0), (-10.0, -10.0), (-20.0, -15.0), (-37.0, -37.0), (-6.0, 2.0)):
        for r in (0.0, 0.3, -0.5, 0.95, 0.999):
            ref = _bvn_reference(h, k, r)
            got = float(bvn_lower(np.array([h]), np.array([k]), np.array([r]))[0])
            assert abs(got - ref) <= 1e-16 + 1e-12 * ref, (h, k, r, got, ref)


@settings(max_examples=8, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(0.05, 3.0))
def test_cone_path_agrees_with_the_polygon_path(seed: int, arc: float) -> None:
    """Lines through one point (Figure 1's shape): the O(T) cone path and the general path agree."""
    rng = np.random.default_rng(seed)
    n = 40
    th = rng.uniform(0, 2 * np.pi) + np.sort(rng.uniform(0, arc, n))
    v = np.stack([np.cos(th), np.sin(th)], axis=1)[None]
    apex = rng.normal(size=2) * 1.5
    g = (v[0] @ apex)[None]
    c, p = cone_measure(v, g, np.zeros((1, n))), polygon_measure(v, g, np.zeros((1, n)))
    assert c.ok[0] and p.ok[0]
    assert c.p_lo[0] <= 1 - p.q_lo[0] and p.p_lo[0] <= 1 - c.q_lo[0]
    assert 1 - c.q_lo[0] - c.p_lo[0] < 1e-12


def test_figure1_batch_mixes_cones_and_empty_cones() -> None:
    """A batch where one candidate's points surround the origin (the cone is a single point: neither exact
    path certifies it, the angular Hunter bound does) and the others are ordinary cones (the cone path);
    each row as if queried alone."""
    prog = api.load(EX / "avoid_obstacle_any.psp")
    p = _fig1(30)
    around = {**p, "x": np.concatenate([p["x"][:27], -p["x"][:3]], axis=0)}
    r = prog.query_batch([p, around, p])
    assert r.lower_bound[1] == 0.0 and r.upper_bound[1] < 1e-6
    one = prog.query(p, samples=0)
    assert r.lower_bound[0] == one.lower_bound and r.upper_bound[2] == one.upper_bound
    assert r.upper_bound[0] - r.lower_bound[0] < 1e-12
