"""The blocks method (inference/blocks.py): Figure-3-like scenes against Monte Carlo, a closed form,
independence of the conjuncts' order, and declining the other examples."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy import special

import psp_lang.api as api

ROOT = Path(__file__).resolve().parent.parent
CAR = ROOT / "examples" / "avoid_car_crash.psp"


@pytest.fixture(scope="module")
def car() -> api.Program:
    return api.load(str(CAR))


def _scene(rng: np.random.Generator, T: int, long_window: bool) -> dict[str, object]:
    t = np.round(0.1 * np.arange(T), 6)
    sigma_sq = rng.uniform(0.02, 0.1)
    mu_y = rng.uniform(0.5, 3.2)
    if long_window:  # the ego car drives beside the other car (a lane apart) for much of the window
        sigma_sq = rng.uniform(0.002, 0.01)
        sx = rng.uniform(1.5, 3.0)
        x = sx * t + rng.uniform(-1.0, 1.0) + 0.2 * np.sin(t)
        y = mu_y + rng.choice([-1.0, 1.0]) * rng.uniform(2.2, 3.0) + 0.2 * np.sin(0.7 * t)
        mu_x, mu_sx = 0.0, sx + rng.uniform(-0.05, 0.05)
    else:
        x = 3.0 * t
        y = 0.3 * np.sin(t)
        mu_x, mu_sx = rng.uniform(1.0, 6.0), rng.uniform(1.5, 3.5)
    return {"x": [float(v) for v in x], "y": [float(v) for v in y], "t": [float(v) for v in t],
            "mu_x": float(mu_x), "mu_y": float(mu_y), "mu_sx": float(mu_sx),
            "mu_sy": float(rng.uniform(-0.05, 0.05)), "sigma_sq": float(sigma_sq), "Thresh": 1.5}


def _monte_carlo(p: dict[str, object], n: int, rng: np.random.Generator) -> tuple[float, float]:
    """Pr(safe) by plain sampling, computed as the program computes it (in doubles), and its standard error."""
    x, y, t = (np.array(p[k]) for k in ("x", "y", "t"))
    sd = np.sqrt(float(p["sigma_sq"]))  # type: ignore[arg-type]
    th = float(p["Thresh"])  # type: ignore[arg-type]
    safe = 0
    chunk = 20_000
    for start in range(0, n, chunk):
        m = min(chunk, n - start)
        xo, yo, sxo, syo = (float(p[k]) + sd * rng.standard_normal((m, 1))  # type: ignore[arg-type]
                            for k in ("mu_x", "mu_y", "mu_sx", "mu_sy"))
        dx = x[None, :] - (xo + t[None, :] * sxo)
        dy = y[None, :] - (yo + t[None, :] * syo)
        ok = ((dx > th) | (dx < -th)) | ((dy > th) | (dy < -th))
        safe += int(np.all(ok, axis=1).sum())
    est = safe / n
    return est, float(np.sqrt(max(est * (1 - est), 1.0 / n) / n))


@pytest.mark.parametrize("seed,T,long_window", [(1, 12, False), (2, 40, False), (3, 120, True), (4, 300, True),
                                                (5, 200, True)])
def test_against_monte_carlo(car: api.Program, seed: int, T: int, long_window: bool) -> None:
    rng = np.random.default_rng(seed)
    p = _scene(rng, T, long_window)
    r = car.query(p, explain=False, tolerance=1.0)
    assert r.method.startswith("blocks")
    est, se = _monte_carlo(p, 200_000, rng)
    assert r.lower_bound <= est + 5 * se + 1e-9
    assert r.upper_bound >= est - 5 * se - 1e-9


def test_closed_form_one_step(car: api.Program) -> None:
    # the second step is far away (its failure negligible, dropped): the union is the first step's failure,
    # a product of two interval probabilities
    p = {"x": [1.0, 90.0], "y": [0.5, 60.0], "t": [0.7, 0.8], "mu_x": 0.3, "mu_y": 1.1, "mu_sx": 1.2,
         "mu_sy": 0.2, "sigma_sq": 0.3, "Thresh": 1.5}
    r = car.query(p, explain=False)
    assert r.method.startswith("blocks")
    sd = np.sqrt(0.3 * (1 + 0.7**2))

    def inside(mean: float) -> float:
        return float(special.ndtr((1.5 - mean) / sd) - special.ndtr((-1.5 - mean) / sd))

    fail = inside(1.0 - 0.3 - 0.7 * 1.2) * inside(0.5 - 1.1 - 0.7 * 0.2)
    assert r.lower_bound <= 1 - fail <= r.upper_bound
    assert r.upper_bound - r.lower_bound < 1e-11


def test_order_independent(car: api.Program) -> None:
    rng = np.random.default_rng(7)
    p = _scene(rng, 150, True)
    perm = rng.permutation(150)
    q = dict(p)
    for k in ("x", "y", "t"):
        q[k] = [p[k][i] for i in perm]  # type: ignore[index]
    a = car.query(p, explain=False, tolerance=1.0)
    b = car.query(q, explain=False, tolerance=1.0)
    assert abs(a.lower_bound - b.lower_bound) < 1e-12
    assert abs(a.upper_bound - b.upper_bound) < 1e-12


def test_better_than_chain_on_shipped_scene(car: api.Program) -> None:
    p = json.loads((ROOT / "examples" / "avoid_car_crash.T300.json").read_text())
    r = car.query(p, explain=False, tolerance=1.0)
    assert r.method.startswith("blocks")
    assert r.lower_bound >= 0.725 and r.upper_bound <= 0.85  # the source-order chain gave [0.7253, 0.9056]


def test_singular_rows_fall_back(car: api.Program) -> None:
    p = json.loads((ROOT / "examples" / "avoid_car_crash.params.json").read_text())
    p["sigma_sq"] = 0.0  # point masses: the built-in bound of the same component answers
    r = car.query(p, explain=False)
    assert 0.0 <= r.lower_bound <= r.upper_bound <= 1.0


def test_other_examples_decline() -> None:
    for src in sorted((ROOT / "examples").glob("*.psp")):
        if src.name == CAR.name:
            continue
        params = src.with_suffix(".params.json")
        if not params.exists():
            continue
        r = api.load(str(src)).query(json.loads(params.read_text()), explain=False)
        assert "blocks" not in r.method, src.name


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
def test_correlated_vector_blocks_negated_or(T: int, seed: int) -> None:
    # vector Gaussians (correlated position and speed), the crash written as an OR and negated
    prog = api.load(source=MVN_CAR)
    t = np.round(0.1 * np.arange(T), 6)
    p = {"x": list(2.0 * t + 0.3), "y": list(2.0 + 0.1 * np.sin(t)), "t": list(t), "MuX": [0.0, 2.0],
         "SX": [[0.05, 0.02], [0.02, 0.03]], "MuY": [0.5, 0.0], "SY": [[0.04, -0.01], [-0.01, 0.02]], "Thresh": 1.0}
    r = prog.query(p, explain=False, tolerance=1.0)
    assert r.method.startswith("blocks")
    rng = np.random.default_rng(seed)
    n = 100_000
    X = rng.multivariate_normal(p["MuX"], p["SX"], n)  # type: ignore[arg-type]
    Y = rng.multivariate_normal(p["MuY"], p["SY"], n)  # type: ignore[arg-type]
    dx = np.array(p["x"])[None] - (X[:, :1] + t[None] * X[:, 1:])
    dy = np.array(p["y"])[None] - (Y[:, :1] + t[None] * Y[:, 1:])
    est = 1 - float(np.any((np.abs(dx) <= 1.0) & (np.abs(dy) <= 1.0), axis=1).mean())
    se = np.sqrt(est * (1 - est) / n)
    assert r.lower_bound <= est + 5 * se and r.upper_bound >= est - 5 * se
    assert r.upper_bound - r.lower_bound < 0.12


def test_batch_rows_match_single_queries(car: api.Program) -> None:
    rng = np.random.default_rng(9)
    ps = [_scene(rng, 80, True) for _ in range(3)]
    ps[1]["sigma_sq"] = 0.0  # a singular row in the batch: the fallback answers it alone
    b = car.query_batch(ps, tolerance=1.0)
    for k, p in enumerate(ps):
        r = car.query(p, explain=False, tolerance=1.0)
        assert abs(b.lower_bound[k] - r.lower_bound) < 1e-12 and abs(b.upper_bound[k] - r.upper_bound) < 1e-12


@pytest.mark.parametrize("offset", [1e10, 1e13, 1e16])
def test_program_rounding_at_large_offsets(car: api.Program, offset: float) -> None:
    # both cars far from the origin: the program's distances lose digits; the bound must hold for what the
    # program computes (Monte Carlo in doubles), and say that it allowed for the rounding
    t = np.round(0.1 * np.arange(20), 6)
    p = {"x": list(offset + 0.5 * t), "y": list(0.2 * np.sin(t)), "t": list(t), "mu_x": offset, "mu_y": 0.5,
         "mu_sx": 0.4, "mu_sy": 0.0, "sigma_sq": 0.3, "Thresh": 1.5}
    r = car.query(p, explain=False)
    est, se = _monte_carlo(p, 100_000, np.random.default_rng(3))
    assert r.lower_bound <= est + 5 * se and r.upper_bound >= est - 5 * se
    assert any("magnitudes" in n for n in r.notes)


def test_explain_still_lists_the_riskiest_steps() -> None:
    # the method bounds the whole component; --explain's per-step failure bounds come from the templates
    root = Path(__file__).resolve().parent.parent / "examples"
    prog = api.load(root / "avoid_car_crash.psp")
    r = prog.query(json.loads((root / "avoid_car_crash.T300.json").read_text()), samples=0, explain=True)
    assert "blocks" in r.method
    assert r.risks and r.risks[0].line == 24 and 0.05 < r.risks[0].fail_upper < 0.2
