"""Polygons with many edges (inference/polygon.py's angle-sorted scan): curved corridors at T = 300 against a 1-D
quadrature, random many-edged polygons against quadrature over their vertices, many lines through one point,
and the row chunking."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate
from scipy.special import ndtr

import psp_lang.api as api
import psp_lang.inference.polygon as polygon
from psp_lang.inference.polygon import polygon_measure

GEN = Path(__file__).resolve().parent.parent / "benchmarks" / "generality"


def _corridor_truth(t: np.ndarray, lo: np.ndarray, hi: np.ndarray, mp: float, vp: float, mv: float,
                    vv: float) -> float:
    """Pr(lo_i < p0 + v t_i < hi_i for all i), p0 ~ N(mp, vp), v ~ N(mv, vv) independent, by a 1-D quadrature
    over v (given v the admissible p0 form an interval)."""
    sp, sv = math.sqrt(vp), math.sqrt(vv)

    def f(v: float) -> float:
        a = float(np.max(lo - v * t))
        b = float(np.min(hi - v * t))
        if b <= a:
            return 0.0
        return float(ndtr((b - mp) / sp) - ndtr((a - mp) / sp)) * math.exp(-0.5 * ((v - mv) / sv) ** 2) / (
            sv * math.sqrt(2 * math.pi))

    # the integrand's kinks (where the binding lo_i or hi_i changes) isolated between neighbouring grid points
    grid = np.linspace(mv - 9 * sv, mv + 9 * sv, 4001)
    key = np.argmax(lo[None, :] - grid[:, None] * t[None, :], axis=1) * len(t) \
        + np.argmin(hi[None, :] - grid[:, None] * t[None, :], axis=1)
    ch = np.flatnonzero(np.diff(key))
    pts = np.unique(np.concatenate([grid[[0, -1]], grid[ch], grid[ch + 1], np.linspace(grid[0], grid[-1], 13)]))
    return sum(integrate.quad(f, a, b, epsabs=1e-15, epsrel=1e-13, limit=100)[0] for a, b in zip(pts[:-1], pts[1:]))


@settings(max_examples=3, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_random_curved_corridors_at_T300_are_exact(seed: int) -> None:
    rng = np.random.default_rng(seed)
    T = 300
    t = np.linspace(0.0, 4.0, T)
    k = rng.uniform(0.5, 2.5, size=2)
    lo = -0.8 + rng.uniform(-0.2, 0.2) * t + 0.15 * np.sin(k[0] * t + rng.uniform(0, 6))
    hi = 0.8 + rng.uniform(-0.2, 0.2) * t + 0.15 * np.sin(k[1] * t + rng.uniform(0, 6))
    params = {"t": t.tolist(), "lo": lo.tolist(), "hi": hi.tolist(), "mp": float(rng.uniform(-0.2, 0.2)),
              "vp": float(rng.uniform(0.01, 0.06)), "mv": float(rng.uniform(-0.1, 0.1)),
              "vv": float(rng.uniform(0.002, 0.02))}
    prog = api.load(GEN / "corridor_curved.psp")
    r = prog.query(params, samples=0, explain=False)
    truth = _corridor_truth(t, lo, hi, params["mp"], params["vp"], params["mv"], params["vv"])
    assert r.lower_bound - 1e-9 <= truth <= r.upper_bound + 1e-9, (r.lower_bound, truth, r.upper_bound)
    assert r.upper_bound - r.lower_bound < 1e-7
    assert "exact-polygon" in r.method and "hunter" not in r.method


def _poly_truth(v: np.ndarray, g: np.ndarray) -> float:
    """The standard normal measure of {x: v_i . x < g_i} (bounded, nonempty) by quadrature over x_1 between the
    polygon's vertices (found by brute force over all pairs of lines)."""
    n = len(g)
    verts = []
    for i in range(n):
        for j in range(i + 1, n):
            M = np.array([v[i], v[j]])
            if abs(np.linalg.det(M)) < 1e-12:
                continue
            x = np.linalg.solve(M, [g[i], g[j]])
            if np.all(v @ x <= g + 1e-9):
                verts.append(x)
    X = np.array(verts)
    xs = np.unique(np.round(X[:, 0], 12))

    def span(x1: float) -> float:
        ylo, yhi = -np.inf, np.inf
        for vi, gi in zip(v, g):
            if abs(vi[1]) < 1e-15:
                continue
            y = (gi - vi[0] * x1) / vi[1]
            if vi[1] > 0:
                yhi = min(yhi, y)
            else:
                ylo = max(ylo, y)
        if yhi <= ylo:
            return 0.0
        return float(ndtr(yhi) - ndtr(ylo)) * math.exp(-0.5 * x1 * x1) / math.sqrt(2 * math.pi)

    return sum(integrate.quad(span, a, b, epsabs=1e-14, epsrel=1e-12, limit=200)[0] for a, b in zip(xs[:-1], xs[1:]))


@settings(max_examples=4, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(30, 80))
def test_random_many_edged_polygons_against_quadrature(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    th = np.sort(rng.uniform(0, 2 * np.pi, size=n))
    a, b, c = rng.uniform(0.6, 2.5), rng.uniform(0.6, 2.5), rng.normal(scale=0.4, size=2)
    # tangent lines of an ellipse about c (all edges), then as many redundant lines further out
    v = np.stack([np.cos(th) / a, np.sin(th) / b], axis=1)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    g = v @ c + np.sqrt((a * v[:, 0]) ** 2 + (b * v[:, 1]) ** 2)
    vr = rng.normal(size=(n, 2))
    vr /= np.linalg.norm(vr, axis=1, keepdims=True)
    gr = vr @ c + np.sqrt((a * vr[:, 0]) ** 2 + (b * vr[:, 1]) ** 2) + rng.uniform(0.01, 1.0, size=n)
    V, G = np.concatenate([v, vr]), np.concatenate([g, gr])
    perm = rng.permutation(2 * n)
    V, G = V[perm], G[perm]
    m = polygon_measure(V[None], G[None], np.zeros((1, 2 * n)))
    assert m.ok[0]
    lo, hi = float(m.p_lo[0]), float(1.0 - m.q_lo[0])
    truth = _poly_truth(V, G)
    assert lo - 1e-10 <= truth <= hi + 1e-10, (lo, truth, hi)
    assert hi - lo < 1e-8
    assert n - 2 <= m.edges[0]  # the tangent lines are edges (a few may fall outside the box; others cut corners)


def test_many_lines_through_one_vertex_stay_one_vertex() -> None:
    # a straight corridor's lines p0 + v t_i = hi pass through one point: four edges at T = 1000
    t = np.linspace(0, 4, 1000)
    v = np.concatenate([np.stack([np.ones_like(t), t], 1), -np.stack([np.ones_like(t), t], 1)])
    g = np.concatenate([np.full(1000, 1.0), np.full(1000, 1.2)])
    nv = np.linalg.norm(v, axis=1)
    v, g = v / nv[:, None], g / nv
    m = polygon_measure(v[None], g[None], np.zeros((1, 2000)))
    assert m.ok[0] and m.edges[0] == 4


def test_rows_in_chunks_match_rows_alone(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(5)
    B, n = 9, 40
    th = np.sort(rng.uniform(0, 2 * np.pi, size=(B, n)), axis=1)
    v = np.stack([np.cos(th), np.sin(th)], axis=2)
    g = rng.uniform(1.0, 2.0, size=(B, n))
    whole = polygon_measure(v, g, np.zeros((B, n)))
    monkeypatch.setattr(polygon, "MAX_WORK", 1)  # one row per chunk
    parts = polygon_measure(v, g, np.zeros((B, n)))
    assert np.array_equal(whole.ok, parts.ok) and whole.ok.all()
    assert np.allclose(whole.p_lo, parts.p_lo, atol=1e-15, rtol=0) and np.allclose(whole.q_lo, parts.q_lo, atol=1e-15)
