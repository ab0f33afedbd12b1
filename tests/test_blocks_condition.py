"""The conditioning levels of the blocks method (inference/condition_blocks.py): the union-of-boxes pieces
against exact areas, the cells' boxes against direct slices, and long-window Figure-3 scenes against
Monte Carlo (levels 1+ only, and all levels through the API)."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest

import psp_lang.api as api
from psp_lang.inference import blocks
from psp_lang.inference import condition_blocks as cb

ROOT = Path(__file__).resolve().parent.parent
CAR = ROOT / "examples" / "avoid_car_crash.psp"


def _exact_area(X0: np.ndarray, X1: np.ndarray, Y0: np.ndarray, Y1: np.ndarray) -> float:
    """Inclusion-exclusion over the subsets (an intersection of rectangles is a rectangle)."""
    n = len(X0)
    total = 0.0
    for k in range(1, n + 1):
        for sub in itertools.combinations(range(n), k):
            s = list(sub)
            w = max(0.0, min(X1[s]) - max(X0[s])) * max(0.0, min(Y1[s]) - max(Y0[s]))
            total += (-1) ** (k + 1) * w
    return total


def _random_boxes(rng: np.random.Generator, c: int, n: int, path: bool) -> list[np.ndarray]:
    if path:  # a moving box, as the steps of a scene (with turns)
        cx = 0.2 + np.cumsum(rng.uniform(0.0, 0.05, (c, n)), axis=1)
        cy = 0.5 + np.cumsum(rng.uniform(-0.05, 0.05, (c, n)), axis=1)
        w, h = rng.uniform(0.05, 0.2, (c, n)), rng.uniform(0.05, 0.2, (c, n))
        X0, X1, Y0, Y1 = cx - w, cx + w, cy - h, cy + h
    else:
        X0, Y0 = rng.random((c, n)), rng.random((c, n))
        X1, Y1 = X0 + rng.random((c, n)) * 0.5, Y0 + rng.random((c, n)) * 0.5
    X0, X1, Y0, Y1 = (np.clip(z, 0.0, 1.0) for z in (X0, X1, Y0, Y1))
    empty = rng.random((c, n)) < 0.15
    X1 = np.where(empty, X0, X1)  # some empty rectangles
    return [X0, X1, Y0, Y1]


@pytest.mark.parametrize("path", [False, True])
def test_union_area_exact(path: bool) -> None:
    rng = np.random.default_rng(1)
    X0, X1, Y0, Y1 = _random_boxes(rng, 40, 7, path)
    got = cb.union_area(X0, X1, Y0, Y1)
    for i in range(40):
        ok = (X1[i] > X0[i]) & (Y1[i] > Y0[i])
        want = _exact_area(X0[i][ok], X1[i][ok], Y0[i][ok], Y1[i][ok])
        assert abs(got[i] - want) < 1e-12


@pytest.mark.parametrize("r", [1, 2, 3, 5, 16])
def test_group_bounds_bracket_the_union(r: int) -> None:
    rng = np.random.default_rng(2 + r)
    for path in (False, True):
        X0, X1, Y0, Y1 = _random_boxes(rng, 60, 14, path)
        exact = cb.union_area(X0, X1, Y0, Y1)
        lo = cb.group_lower(X0, X1, Y0, Y1, r)
        hi = cb.group_upper(X0, X1, Y0, Y1, r)
        assert np.all(lo <= exact + 1e-13) and np.all(exact <= hi + 1e-13)
        if r >= 14:
            assert np.allclose(lo, exact, atol=1e-13) and np.allclose(hi, exact, atol=1e-13)


def test_cell_boxes_contain_every_slice() -> None:
    rng = np.random.default_rng(3)
    m = 50
    ang = rng.uniform(0, 2 * np.pi, m)
    v = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    a = rng.normal(0, 2, m)
    b = a + rng.exponential(1.0, m)
    b[:5] = np.inf  # half-lines
    a[5:10] = -np.inf
    v[10] = [0.0, 1.0]  # one along each axis
    v[11] = [1.0, 0.0]
    fr = cb.frame(v, a, b, rng.random(m))
    edges = np.sort(rng.uniform(-4, 4, 9))
    lo_o, hi_o, lo_i, hi_i = cb.cell_boxes(fr, edges[:-1], edges[1:])
    for k in range(len(edges) - 1):
        for u in np.linspace(edges[k], edges[k + 1], 7):
            # the slice at U = u: W with alpha W + beta u in [a, b] (a, b clipped as the frame does)
            w = np.linspace(-60, 60, 24001)
            val = fr.alpha[None, :] * w[:, None] + fr.beta[None, :] * u
            inside = (val >= fr.a[None, :]) & (val <= fr.b[None, :])
            for t in range(m):
                ws = w[inside[:, t]]
                if len(ws):
                    assert lo_o[k, t] <= ws.min() + 1e-9 and ws.max() <= hi_o[k, t] + 1e-9
                if hi_i[k, t] > lo_i[k, t]:  # the inner interval lies in the slice
                    probe = np.linspace(lo_i[k, t], hi_i[k, t], 5)
                    pv = fr.alpha[t] * probe + fr.beta[t] * u
                    assert np.all((pv >= fr.a[t] - 1e-9) & (pv <= fr.b[t] + 1e-9))


def _scene(rng: np.random.Generator, T: int) -> dict[str, object]:
    """A long interaction window: the ego car beside the other car (a lane apart, drifting) for much of T."""
    t = np.round(0.1 * np.arange(T), 6)
    sigma_sq = rng.uniform(0.002, 0.05)
    mu_y = rng.uniform(0.5, 3.2)
    sx = rng.uniform(1.5, 3.0)
    x = sx * t + rng.uniform(-1.0, 1.0) + 0.2 * np.sin(t)
    y = mu_y + rng.choice([-1.0, 1.0]) * rng.uniform(1.6, 2.6) + 0.3 * np.sin(0.7 * t)
    return {"x": [float(v) for v in x], "y": [float(v) for v in y], "t": [float(v) for v in t],
            "mu_x": 0.0, "mu_y": float(mu_y), "mu_sx": float(sx + rng.uniform(-0.1, 0.1)),
            "mu_sy": float(rng.uniform(-0.05, 0.05)), "sigma_sq": float(sigma_sq), "Thresh": 1.5}


def _monte_carlo(p: dict[str, object], n: int, rng: np.random.Generator) -> tuple[float, float]:
    """Pr(safe) by plain sampling, in doubles as the program computes it, and its standard error."""
    x, y, t = (np.array(p[k]) for k in ("x", "y", "t"))
    sd = np.sqrt(float(p["sigma_sq"]))  # type: ignore[arg-type]
    th = float(p["Thresh"])  # type: ignore[arg-type]
    safe = 0
    chunk = max(1, 4_000_000 // len(t))
    for start in range(0, n, chunk):
        m = min(chunk, n - start)
        xo, yo, sxo, syo = (float(p[k]) + sd * rng.standard_normal((m, 1))  # type: ignore[arg-type]
                            for k in ("mu_x", "mu_y", "mu_sx", "mu_sy"))
        dx = x[None, :] - (xo + t[None, :] * sxo)
        dy = y[None, :] - (yo + t[None, :] * syo)
        safe += int(np.all(((dx > th) | (dx < -th)) | ((dy > th) | (dy < -th)), axis=1).sum())
    est = safe / n
    return est, float(np.sqrt(max(est * (1 - est), 1.0 / n) / n))


def _method_and_vals(prog: api.Program, p: dict[str, object]) -> tuple[blocks.BlocksMethod, np.ndarray]:
    """The blocks method the query path built for these parameters' shape, and their value table."""
    qp = prog.compiled(p)
    found = [m for m in qp.bounds.methods.values() if isinstance(m, blocks.BlocksMethod)]
    assert found
    return found[0], qp.evaluate(p, None, None)[None, :]


@pytest.fixture(scope="module")
def car() -> api.Program:
    return api.load(str(CAR))


@pytest.mark.parametrize("seed,T", [(11, 60), (12, 150), (13, 300), (14, 90)])
def test_levels_against_monte_carlo(car: api.Program, seed: int, T: int) -> None:
    rng = np.random.default_rng(seed)
    p = _scene(rng, T)
    r0 = car.query(p, explain=False, tolerance=1.0)  # level 0 only
    r = car.query(p, explain=False, budget=30.0, tolerance=1e-6)  # every level
    est, se = _monte_carlo(p, 100_000, rng)
    for lo, hi in ((r0.lower_bound, r0.upper_bound), (r.lower_bound, r.upper_bound)):
        assert lo <= est + 5 * se + 1e-9 and hi >= est - 5 * se - 1e-9
    assert r.lower_bound >= r0.lower_bound and r.upper_bound <= r0.upper_bound
    m, vals = _method_and_vals(car, p)
    assert m.levels == 1 + len(blocks.COND_LEVELS)
    for level in range(1, m.levels):  # each level alone is sound too
        pl, ql = m.bounds(vals, set(), level)
        assert pl[0] <= est + 5 * se + 1e-9 and 1.0 - ql[0] >= est - 5 * se - 1e-9


def test_shipped_scene_tightens(car: api.Program) -> None:
    p = json.loads((ROOT / "examples" / "avoid_car_crash.T300.json").read_text())
    r0 = car.query(p, explain=False, tolerance=1.0)
    r = car.query(p, explain=False, budget=30.0, tolerance=1e-6)
    assert r0.upper_bound > 0.80  # level 0's upper bound: the best subset's Kounias / Dawson-Sankoff
    assert r.upper_bound < 0.76 and r.lower_bound >= r0.lower_bound  # truth 0.7416 (Monte Carlo, se 2e-4)
    assert r.lower_bound <= 0.7416 + 1e-3 <= r.upper_bound + 2e-3


ONE_D_X = """
bool Car1(double[] x, double[] y, double[] t, double mu_x, double mu_y, double sx, double mu_sy,
  double sigma_sq, double Thresh)
{
  x_other = Gaussian(mu_x, sigma_sq);
  y_other = Gaussian(mu_y, sigma_sq);
  sy_other = Gaussian(mu_sy, sigma_sq);
  bool isSafe = True;
  for (int i = 0; i < x.GetLength(0); i++)
  {
    Xd = x[i] - (x_other + t[i]*sx);
    Yd = y[i] - (y_other + t[i]*sy_other);
    isSafe = isSafe && ((Xd > Thresh) || (Xd < -Thresh) || (Yd > Thresh) || (Yd < -Thresh));
  }
  return isSafe;
}
"""


def test_one_dimensional_block(car: api.Program) -> None:
    # the other car's x speed is known: a 1-D block (one cell) beside a 2-D one
    prog = api.load(source=ONE_D_X)
    rng = np.random.default_rng(21)
    p = _scene(rng, 120)
    q = {k: v for k, v in p.items() if k != "mu_sx"}
    q["sx"] = p["mu_sx"]
    r = prog.query(q, explain=False, budget=30.0, tolerance=1e-6)
    x, y, t = (np.array(p[k]) for k in ("x", "y", "t"))
    sd = np.sqrt(float(p["sigma_sq"]))  # type: ignore[arg-type]
    n = 100_000
    xo, yo, syo = (float(p[k]) + sd * rng.standard_normal((n, 1)) for k in ("mu_x", "mu_y", "mu_sy"))  # type: ignore[arg-type]
    dx = x[None, :] - (xo + t[None, :] * float(q["sx"]))  # type: ignore[arg-type]
    dy = y[None, :] - (yo + t[None, :] * syo)
    est = float(np.mean(np.all((np.abs(dx) > 1.5) | (np.abs(dy) > 1.5), axis=1)))
    se = np.sqrt(max(est * (1 - est), 1.0 / n) / n)
    assert r.lower_bound <= est + 5 * se + 1e-9 and r.upper_bound >= est - 5 * se - 1e-9


MVN_CAR = """
bool MvnCar(double[] x, double[] y, double[] t, double[] MuX, double[,] SX, double[] MuY, double[,] SY,
  double Thresh)
{
  ox = Gaussian(MuX, SX);
  oy = Gaussian(MuY, SY);
  bool crash = False;
  for (int i = 0; i < x.GetLength(0); i++)
  {
    dx = x[i] - (ox[0] + t[i]*ox[1]);
    dy = y[i] - (oy[0] + t[i]*oy[1]);
    crash = crash || (abs(dx) <= Thresh && abs(dy) <= Thresh);
  }
  return !crash;
}
"""


@pytest.mark.parametrize("T,seed", [(60, 0), (150, 1)])
def test_correlated_blocks_levels(T: int, seed: int) -> None:
    # correlated position and speed in each block, the crash written as an OR and negated
    prog = api.load(source=MVN_CAR)
    t = np.round(0.1 * np.arange(T), 6)
    p = {"x": list(2.0 * t + 0.3), "y": list(2.0 + 0.1 * np.sin(t)), "t": list(t), "MuX": [0.0, 2.0],
         "SX": [[0.05, 0.02], [0.02, 0.03]], "MuY": [0.5, 0.0], "SY": [[0.04, -0.01], [-0.01, 0.02]], "Thresh": 1.0}
    r0 = prog.query(p, explain=False, tolerance=1.0)
    r = prog.query(p, explain=False, budget=30.0, tolerance=1e-6)
    rng = np.random.default_rng(seed)
    n = 100_000
    X = rng.multivariate_normal(p["MuX"], p["SX"], n)  # type: ignore[arg-type]
    Y = rng.multivariate_normal(p["MuY"], p["SY"], n)  # type: ignore[arg-type]
    dx = np.array(p["x"])[None] - (X[:, :1] + t[None] * X[:, 1:])
    dy = np.array(p["y"])[None] - (Y[:, :1] + t[None] * Y[:, 1:])
    est = 1 - float(np.any((np.abs(dx) <= 1.0) & (np.abs(dy) <= 1.0), axis=1).mean())
    se = np.sqrt(max(est * (1 - est), 1.0 / n) / n)
    assert r.lower_bound <= est + 5 * se and r.upper_bound >= est - 5 * se
    assert r.upper_bound - r.lower_bound <= r0.upper_bound - r0.lower_bound + 1e-12


def test_program_rounding_at_large_offsets_levels(car: api.Program) -> None:
    # both cars far from the origin: the bands of the program's rounding enter every level
    offset = 1e13
    t = np.round(0.1 * np.arange(60), 6)
    p = {"x": list(offset + 0.5 * t), "y": list(0.2 * np.sin(t)), "t": list(t), "mu_x": offset, "mu_y": 0.5,
         "mu_sx": 0.4, "mu_sy": 0.0, "sigma_sq": 0.3, "Thresh": 1.5}
    r = car.query(p, explain=False, budget=30.0, tolerance=1e-6)
    est, se = _monte_carlo(p, 100_000, np.random.default_rng(3))
    assert r.lower_bound <= est + 5 * se and r.upper_bound >= est - 5 * se


def test_batch_with_a_singular_row(car: api.Program) -> None:
    rng = np.random.default_rng(9)
    ps = [_scene(rng, 80) for _ in range(3)]
    ps[1]["sigma_sq"] = 0.0  # point masses: the fallback answers that row at level 0, the levels skip it
    b = car.query_batch(ps, budget=30.0, tolerance=1e-6)
    for k, p in enumerate(ps):
        r = car.query(p, explain=False, budget=30.0, tolerance=1e-6)
        assert abs(b.lower_bound[k] - r.lower_bound) < 1e-12 and abs(b.upper_bound[k] - r.upper_bound) < 1e-12
        if k != 1:
            est, se = _monte_carlo(p, 50_000, rng)
            assert r.lower_bound <= est + 5 * se and r.upper_bound >= est - 5 * se
