"""The blocks method's lean query path (inference/blocks.py): the cheap corners (Phi(min) where a corner's
limits are GAP conditional sds apart) and the rectangles against a 30-digit reference, bounds the same or
tighter than the previous (Owen-only) path's on recorded scenes, few Owen T evaluations, ties of the angle
order, and the general layouts (1-D blocks, several literals, three blocks) against Monte Carlo."""

from __future__ import annotations

import json
from pathlib import Path

import mpmath as mp
import numpy as np
import pytest
from scipy import special

import psp_lang.api as api
from psp_lang.inference import blocks

ROOT = Path(__file__).resolve().parent.parent
CAR = ROOT / "examples" / "avoid_car_crash.psp"


@pytest.fixture(scope="module")
def car() -> api.Program:
    return api.load(str(CAR))


def _scene(rng: np.random.Generator, T: int, long_window: bool) -> dict[str, object]:
    t = np.round(0.1 * np.arange(T), 6)
    sigma_sq = rng.uniform(0.02, 0.1)
    mu_y = rng.uniform(0.5, 3.2)
    if long_window:
        sigma_sq = rng.uniform(0.002, 0.01)
        sx = rng.uniform(1.5, 3.0)
        x = sx * t + rng.uniform(-1.0, 1.0) + 0.2 * np.sin(t)
        y = mu_y + rng.choice([-1.0, 1.0]) * rng.uniform(2.2, 3.0) + 0.2 * np.sin(0.7 * t)
        mu_x, mu_sx = 0.0, sx + rng.uniform(-0.05, 0.05)
    else:
        x = 3.0 * t
        y = 0.3 * np.sin(t)
        mu_x, mu_sx = rng.uniform(1.0, 6.0), rng.uniform(1.5, 3.5)
    return {"x": x.tolist(), "y": y.tolist(), "t": t.tolist(), "mu_x": float(mu_x), "mu_y": float(mu_y),
            "mu_sx": float(mu_sx), "mu_sy": float(rng.uniform(-0.05, 0.05)), "sigma_sq": float(sigma_sq),
            "Thresh": 1.5}


# (T, long window, lower, upper) of the previous path (every corner by Owen's formula), seed 2026 in order
RECORDED = [
    (12, False, 0.9999926399236113, 0.9999926399256527),
    (40, False, 0.9445541819639913, 0.9452092294767509),
    (120, True, 0.9310106479214285, 0.9366787198459926),
    (300, True, 0.8125960367692672, 0.8883856380414483),
    (300, False, 0.40484879695105697, 0.46586249179595085),
    (1000, True, 0.3585619267975057, 0.7516133325723788),
]


def test_same_or_tighter_than_the_owen_only_path(car: api.Program) -> None:
    rng = np.random.default_rng(2026)
    for T, long_window, lo, hi in RECORDED:
        r = car.query(_scene(rng, T, long_window), samples=0, explain=False)
        assert r.method.startswith("blocks")
        assert r.lower_bound >= lo - 1e-12 and r.upper_bound <= hi + 1e-12, (T, r.lower_bound, r.upper_bound)
    p = json.loads((ROOT / "examples" / "avoid_car_crash.T300.json").read_text())
    r = car.query(p, samples=0, explain=False)
    assert r.lower_bound >= 0.7252741862863198 - 1e-12 and r.upper_bound <= 0.8095772187603729 + 1e-12


def _corner_mp(h: float, k: float, r: float) -> mp.mpf:
    """Pr(X < h, Y < k), correlation r in [0, 1): the integral of phi(x) Phi((k - r x) / s) up to h."""
    s = mp.sqrt(1 - mp.mpf(r) ** 2)
    f = lambda x: mp.npdf(x) * mp.ncdf((k - r * x) / s)  # noqa: E731
    pts = sorted({-40.0, h} | {min(max(k / r + d * float(s) / r, -40.0), h) for d in (-12, 0, 12)} if r > 0
                 else {-40.0, h})
    return mp.quad(f, pts)


def test_cheap_corners_against_mpmath() -> None:
    mp.mp.dps = 30
    rng = np.random.default_rng(5)
    checked = 0
    while checked < 40:
        r = float(1 - 10 ** rng.uniform(-9, -0.3)) if rng.random() < 0.8 else float(rng.uniform(0, 0.5))
        s = np.sqrt((1 - r) * (1 + r))
        h = float(rng.uniform(-6, 6))
        d = float(rng.uniform(blocks.GAP, blocks.GAP + 3))  # the gap in conditional sds
        k = (d * s + r * h)  # k - r h = d s
        if not h <= k <= 40:
            continue
        gap_ok = (k - h) + (1 - r) * h >= blocks.GAP * s
        if not gap_ok:
            continue
        exact = _corner_mp(h, k, r)
        miss = mp.ncdf(h) - exact  # Phi(min) - L, in [0, Phi(h) Phi(-d)]
        assert -1e-28 <= miss <= blocks.EPS_GAP, (h, k, r, miss)
        checked += 1


def _rect_mp(ai: float, bi: float, aj: float, bj: float, r: float) -> mp.mpf:
    """Pr(X in [ai, bi], Y in [aj, bj]), correlation r, to 30 digits (Y = r X exactly at |r| = 1)."""
    if abs(r) >= 1:
        lo, hi = (max(ai, aj), min(bi, bj)) if r > 0 else (max(ai, -bj), min(bi, -aj))
        return mp.ncdf(hi) - mp.ncdf(lo) if hi > lo else mp.mpf(0)
    s = mp.sqrt(1 - mp.mpf(r) ** 2)
    f = lambda x: mp.npdf(x) * (mp.ncdf((bj - r * x) / s) - mp.ncdf((aj - r * x) / s))  # noqa: E731
    lo, hi = max(ai, -40.0), min(bi, 40.0)
    pts = {lo, hi}
    if r != 0:
        for c in (aj / r, bj / r):
            for dd in (-12, -3, 0, 3, 12):
                x = c + dd * float(s) / abs(r)
                if lo < x < hi:
                    pts.add(x)
    return mp.quad(f, sorted(pts))


def _W(a: np.ndarray, b: np.ndarray, v: np.ndarray) -> np.ndarray:
    """A one-block ``_Rows.W`` of steps with limits a, b and unit directions v (n, 2)."""
    n = len(a)
    W = np.empty((7, 1, n))
    W[0, 0], W[1, 0] = special.ndtr(a), special.ndtr(b)
    W[2, 0], W[3, 0] = np.clip(a, -blocks.CLIP, blocks.CLIP), np.clip(b, -blocks.CLIP, blocks.CLIP)
    W[4, 0], W[5, 0] = v[:, 0], v[:, 1]
    W[6, 0] = np.where(a > 0, special.ndtr(-a) - special.ndtr(-b), special.ndtr(b) - special.ndtr(a))
    return W


@pytest.mark.parametrize("kind", ["near_parallel", "spread", "opposite", "near_one", "same", "limits"])
def test_rectangles_against_mpmath(kind: str) -> None:
    mp.mp.dps = 30
    rng = np.random.default_rng(["near_parallel", "spread", "opposite", "near_one", "same", "limits"].index(kind))
    n = 24
    th = rng.uniform(-1.2, 1.2)
    if kind == "near_parallel":  # consecutive steps of a trajectory: angles 1e-4 .. 1e-2 apart
        ang = th + np.cumsum(10 ** rng.uniform(-4, -2, n))
    elif kind == "spread":
        ang = rng.uniform(-np.pi, np.pi, n)
    elif kind == "opposite":  # directions of opposite orientation: r < 0
        ang = th + np.pi * (np.arange(n) % 2) + rng.uniform(-0.05, 0.05, n)
    elif kind == "near_one":  # within bvn.NEAR_ONE of r = 1
        ang = th + np.cumsum(10 ** rng.uniform(-6, -4.8, n))
    else:
        ang = np.full(n, th)
    v = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    if kind == "same":
        v[1::2] = -v[1::2]  # exact negatives: the same line
    c = rng.uniform(-3, 3, n)
    w = 10 ** rng.uniform(-2, 0.7, n)
    a, b = c - w, c + w
    if kind == "limits":  # half-lines, zero limits, equal limits
        a[::3], b[1::3], a[2::5], b[2::5] = -np.inf, np.inf, 0.0, 0.0
    i = np.arange(n - 1)
    j = i + 1
    i, j = np.concatenate([i, rng.integers(0, n, 12)]), np.concatenate([j, rng.integers(0, n, 12)])
    lo, hi = blocks._rect(_W(a, b, v), i, j)
    for t in range(len(i)):
        vi, vj = v[i[t]], v[j[t]]
        r = float(np.clip(vi @ vj, -1, 1))
        if kind == "same" or i[t] == j[t]:
            r = 1.0 if vi @ vj > 0 else -1.0
        exact = float(_rect_mp(a[i[t]], b[i[t]], a[j[t]], b[j[t]], r))
        assert lo[t] <= exact + 1e-300 and hi[t] >= exact - 1e-300, (kind, t, lo[t], exact, hi[t])
        if abs(r) < 1 - 1e-6:
            assert hi[t] - lo[t] < 1e-11, (kind, t, lo[t], hi[t])


def test_few_owen_evaluations(car: api.Program, monkeypatch: pytest.MonkeyPatch) -> None:
    # Figure 3 at T = 300: consecutive strips are nearly parallel; most corners are Phi(min) to 1e-19
    p = json.loads((ROOT / "examples" / "avoid_car_crash.T300.json").read_text())
    seen = {"owen": 0, "corners": 0}
    owen, rect = blocks._owen_part, blocks._rect

    def count_owen(h: np.ndarray, *args: np.ndarray) -> np.ndarray:
        seen["owen"] += len(h)
        return owen(h, *args)

    def count_rect(W: np.ndarray, i: np.ndarray, j: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        seen["corners"] += 4 * W.shape[1] * len(i)
        return rect(W, i, j)

    monkeypatch.setattr(blocks, "_owen_part", count_owen)
    monkeypatch.setattr(blocks, "_rect", count_rect)
    r = car.query(p, samples=0, explain=False)
    assert r.method.startswith("blocks")
    assert seen["corners"] > 2000 and seen["owen"] < 0.2 * seen["corners"], seen


def test_ties_of_the_angle_order(car: api.Program) -> None:
    # every step twice (equal directions: ties broken by the limits), in two orders: the same bound
    rng = np.random.default_rng(3)
    p = _scene(rng, 60, True)
    for k in ("x", "y", "t"):
        p[k] = [v for v in p[k] for _ in range(2)]  # type: ignore[attr-defined]
    q = dict(p)
    perm = rng.permutation(120)
    for k in ("x", "y", "t"):
        q[k] = [p[k][i] for i in perm]  # type: ignore[index]
    a = car.query(p, samples=0, explain=False)
    b = car.query(q, samples=0, explain=False)
    assert a.method.startswith("blocks")
    assert abs(a.lower_bound - b.lower_bound) < 1e-12 and abs(a.upper_bound - b.upper_bound) < 1e-12


ONE_D = """
bool OneD(double[] x, double[] y, double mx, double my, double vx, double vy, double th)
{
  X = Gaussian(mx, vx);
  Y = Gaussian(my, vy);
  bool ok = True;
  for (int i = 0; i < x.GetLength(0); i++)
  {
    ok = ok && (abs(x[i] - X) > th || abs(y[i] - Y) > th);
  }
  return ok;
}
"""
MULTI = """
bool Multi(double[] x, double[] y, double[] t, double mx, double my, double v, double th, double th2)
{
  X = Gaussian(mx, v);
  Y = Gaussian(my, v);
  SX = Gaussian(2.5, v);
  SY = Gaussian(0.0, v);
  bool ok = True;
  for (int i = 0; i < x.GetLength(0); i++)
  {
    dx = x[i] - (X + t[i]*SX);
    dy = y[i] - (Y + t[i]*SY);
    ok = ok && !(dx <= th && dx >= -th && dx <= th2 && dy <= th && dy >= -th);
  }
  return ok && (X < mx + 3.0);
}
"""


def _mc(case: str, p: dict[str, object], n: int, rng: np.random.Generator) -> tuple[float, float]:
    if case == "oned":
        X = float(p["mx"]) + np.sqrt(float(p["vx"])) * rng.standard_normal((n, 1))  # type: ignore[arg-type]
        Y = float(p["my"]) + np.sqrt(float(p["vy"])) * rng.standard_normal((n, 1))  # type: ignore[arg-type]
        th = float(p["th"])  # type: ignore[arg-type]
        ok = (np.abs(np.array(p["x"])[None] - X) > th) | (np.abs(np.array(p["y"])[None] - Y) > th)
        safe = ok.all(axis=1)
    else:
        sd = np.sqrt(float(p["v"]))  # type: ignore[arg-type]
        X, Y, SX, SY = (m + sd * rng.standard_normal((n, 1)) for m in (float(p["mx"]), float(p["my"]), 2.5, 0.0))  # type: ignore[arg-type]
        t = np.array(p["t"])
        dx = np.array(p["x"])[None] - (X + t[None] * SX)
        dy = np.array(p["y"])[None] - (Y + t[None] * SY)
        th, th2 = float(p["th"]), float(p["th2"])  # type: ignore[arg-type]
        fail = (dx <= th) & (dx >= -th) & (dx <= th2) & (dy <= th) & (dy >= -th)
        safe = ~fail.any(axis=1) & (X[:, 0] < float(p["mx"]) + 3.0)  # type: ignore[arg-type]
    est = float(safe.mean())
    return est, float(np.sqrt(max(est * (1 - est), 1.0 / n) / n))


@pytest.mark.parametrize("case,seed", [("oned", 0), ("oned", 1), ("multi", 0), ("multi", 1)])
def test_general_layouts_against_monte_carlo(case: str, seed: int) -> None:
    # 1-D blocks, several literals on one block, a conjunct reading one block only: the general passes
    rng = np.random.default_rng(seed)
    T = 50
    if case == "oned":
        prog = api.load(source=ONE_D)
        p: dict[str, object] = {"x": list(rng.uniform(-2, 2, T)), "y": list(rng.uniform(-2, 2, T)),
                                "mx": float(rng.uniform(-1, 1)), "my": float(rng.uniform(-1, 1)),
                                "vx": float(rng.uniform(0.5, 3)), "vy": float(rng.uniform(0.5, 3)), "th": 0.3}
    else:
        prog = api.load(source=MULTI)
        t = np.round(0.1 * np.arange(T), 6)
        p = {"x": list(3 * t), "y": list(0.3 * np.sin(t)), "t": list(t), "mx": float(rng.uniform(2, 6)),
             "my": float(rng.uniform(0.5, 3)), "v": float(rng.uniform(0.02, 0.1)), "th": 1.5,
             "th2": float(rng.uniform(0.5, 2.0))}
    r = prog.query(p, samples=0, explain=False)
    assert r.method.startswith("blocks")
    est, se = _mc(case, p, 100_000, rng)
    assert r.lower_bound <= est + 5 * se + 1e-9 and r.upper_bound >= est - 5 * se - 1e-9
