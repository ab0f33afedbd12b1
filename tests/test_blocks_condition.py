"""The conditioning level of the blocks method (inference/condition_blocks.py): the set bounds against Monte
Carlo and exactness on affine windows, the sweep against the sets formed explicitly, the cells' intervals
against direct slices, and long-window Figure-3 scenes against Monte Carlo (the level alone and through
the API)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy import special

import psp_lang.api as api
from psp_lang.inference import blocks
from psp_lang.inference import condition_blocks as cb

ROOT = Path(__file__).resolve().parent.parent
CAR = ROOT / "examples" / "avoid_car_crash.psp"


def _strips(rng: np.random.Generator, m: int, affine: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """m strips of a standard 2-D normal: a Figure-3 x block (affine in t) or random directions and limits
    (some half-lines, some empty)."""
    if affine:
        t = 0.1 * np.arange(m)
        nrm = np.hypot(1.0, t)
        v = np.stack([1 / nrm, t / nrm], axis=1)
        c = rng.uniform(-2, 2) + rng.uniform(-0.5, 0.5) * t
        w = rng.uniform(0.5, 2.0)
        return v, (c - w) / nrm, (c + w) / nrm
    ang = np.sort(rng.uniform(0, np.pi, m))
    v = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    a = rng.normal(0, 1.5, m)
    b = a + rng.exponential(1.0, m)
    b[rng.random(m) < 0.1] = np.inf
    a[rng.random(m) < 0.1] = -np.inf
    emp = rng.random(m) < 0.05  # some empty events
    b[emp] = a[emp]
    return v, a, b


def _union_mc(v: np.ndarray, a: np.ndarray, b: np.ndarray, S: np.ndarray, n: int,
              rng: np.random.Generator) -> tuple[np.ndarray, float]:
    xi = rng.standard_normal((n, 2))
    val = xi @ v.T
    inside = (val >= a) & (val <= b)  # (n, m)
    est = (inside.astype(float) @ S.T.astype(float) > 0).mean(axis=0)
    return est, float(np.sqrt(0.25 / n))


@pytest.mark.parametrize("affine", [True, False])
def test_set_bounds_bracket_the_union(affine: bool) -> None:
    rng = np.random.default_rng(5 + affine)
    for _ in range(4):
        m = 30
        v, a, b = _strips(rng, m, affine)
        ex = cb.exact_block(v, a, b)
        S = rng.random((25, m)) < rng.uniform(0.1, 0.9, (25, 1))
        S[0] = True
        S[1, :] = False
        S[2, :] = False
        S[2, 7:19] = True  # one run
        lo, hi = cb.set_bounds(ex, S, False), cb.set_bounds(ex, S, True)
        est, se = _union_mc(v, a, b, S, 200_000, rng)
        assert np.all(lo <= est + 5 * se) and np.all(est <= hi + 5 * se)
        assert lo[1] == 0.0 and hi[1] == 0.0
        if affine:  # one run and one sign change per point: both bounds are exact on any set
            assert np.all(hi - lo < 1e-9)


def _dense_sweep(ex: cb.Exact, lo: np.ndarray, hi: np.ndarray, upper: bool) -> np.ndarray:
    """The sweep's sums with every elementary interval's set formed explicitly (``set_bounds``)."""
    out = []
    for c in range(lo.shape[0]):
        ok = hi[c] > lo[c]
        ends = np.unique(np.concatenate([lo[c][ok], hi[c][ok], [-np.inf, np.inf]]))
        L, R = ends[:-1], ends[1:]
        mass = special.ndtr(R) - special.ndtr(L)
        S = ok[None, :] & (lo[c][None, :] <= L[:, None]) & (hi[c][None, :] >= R[:, None])
        out.append(float(np.sum(mass * cb.set_bounds(ex, S, upper))))
    return np.array(out)


@pytest.mark.parametrize("affine", [True, False])
def test_sweep_matches_the_explicit_sets(affine: bool) -> None:
    rng = np.random.default_rng(8 + affine)
    m = 40
    v, a, b = _strips(rng, m, True)
    ex = cb.exact_block(v, a, b)
    vc, ac, bc = _strips(rng, m, affine)
    fr = cb.frame(vc, ac, bc, np.ones(m))
    edges = np.sort(rng.uniform(-3, 3, 7))
    lo_o, hi_o, lo_i, hi_i = cb.cell_boxes(fr, edges[:-1], edges[1:])
    for lo, hi, upper in ((lo_o, hi_o, True), (lo_i, hi_i, False)):
        got = cb._sweep(ex, lo, hi, upper)
        want = _dense_sweep(ex, lo, hi, upper)
        assert np.allclose(got, want, atol=1e-9)


def test_exact_fail_against_monte_carlo() -> None:
    # two random strip families (the exact one affine or not): the level's bounds hold the union
    rng = np.random.default_rng(17)
    for affine in (True, False):
        m = 50
        vx, ax, bx = _strips(rng, m, affine)
        vy, ay, by = _strips(rng, m, False)
        v = np.stack([vx, vy], axis=1)
        a, b = np.stack([ax, ay], axis=1), np.stack([bx, by], axis=1)
        n = 200_000
        X, Y = rng.standard_normal((n, 2)), rng.standard_normal((n, 2))
        fx = ((X @ vx.T) >= ax) & ((X @ vx.T) <= bx)
        fy = ((Y @ vy.T) >= ay) & ((Y @ vy.T) <= by)
        est = float(np.any(fx & fy, axis=1).mean())
        se = np.sqrt(max(est * (1 - est), 1 / n) / n)
        ex = cb.exact_block(vx, ax, bx)
        lo, hi = cb.exact_fail(ex, v, a, b, np.ones(m), np.zeros(m), np.arange(m), 0, 24)
        assert lo <= est + 5 * se and est <= hi + 5 * se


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


@pytest.mark.parametrize("seed,T", [(11, 60), (12, 150), (13, 300), (14, 90), (15, 12)])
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
    assert m.levels == 2
    for level in range(1, m.levels):  # each level alone is sound too
        pl, ql = m.bounds(vals, set(), level)
        assert pl[0] <= est + 5 * se + 1e-9 and 1.0 - ql[0] >= est - 5 * se - 1e-9


def test_shipped_scene_tightens(car: api.Program) -> None:
    p = json.loads((ROOT / "examples" / "avoid_car_crash.T300.json").read_text())
    r0 = car.query(p, explain=False, tolerance=1.0)
    r = car.query(p, explain=False)  # default settings
    assert r0.upper_bound > 0.80  # level 0's upper bound: the best subset's Kounias / Dawson-Sankoff
    assert r.upper_bound - r.lower_bound <= 5e-3 and r.lower_bound >= r0.lower_bound
    truth, se = 0.7415674, 2e-4  # benchmarks/generality/truths.json (Monte Carlo)
    assert r.lower_bound <= truth + 4 * se and truth - 4 * se <= r.upper_bound
    # the level's cells are set by a work count: the same answer under any budget that lets it run
    r2 = car.query(p, explain=False, budget=30.0, tolerance=1e-9)
    assert (r2.lower_bound, r2.upper_bound) == (r.lower_bound, r.upper_bound)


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


def test_a_large_batch_keeps_to_the_budget() -> None:
    """The conditioning level costs about 20-60x level 0 per row: the orchestrator's forecast uses the
    method's own ratio (refine_growth), so a batch of 200 Figure-3 rows stops at level 0 with a note instead
    of spending about 200 x 20 ms past a 1 s budget."""
    import json
    import time
    from pathlib import Path

    import psp_lang
    ex = Path(__file__).resolve().parent.parent / "examples"
    prog = psp_lang.load(str(ex / "avoid_car_crash.psp"))
    prm = json.loads((ex / "avoid_car_crash.T300.json").read_text())
    prog.query(prm)
    t0 = time.perf_counter()
    b = prog.query_batch([prm] * 200, budget=0.5)
    assert time.perf_counter() - t0 < 3.0
    assert b.lower_bound[0] <= 0.741567 <= b.upper_bound[0]
    assert any("refinement stopped" in n for n in b[0].notes)
