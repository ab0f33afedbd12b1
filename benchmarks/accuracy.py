"""Accuracy of the certified lower bound on the paper's three examples (its Figure 4, bottom row).

Run by hand: python benchmarks/accuracy.py [--sets 50] [--lengths 10,50,100,300] [--mc 1000000]

For each example and trajectory length: random parameter sets whose true safety
probability lies in [0.5, 0.999]; the truth is computed independently of pspc
(Figure 1: a one-dimensional integral over the safe wedge, to 1e-10; Figure 2:
the exact product; Figure 3: a hand-written Monte Carlo with --mc samples).
Prints mean and max (truth - lower_bound), the number of bounds above the truth
beyond its error, and the false-negative rate (truth >= threshold but
lower_bound < threshold) at thresholds 0.5, 0.9, 0.95, 0.99.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np
from scipy import integrate, special

import psp_lang.api as api

EX = Path(__file__).resolve().parent.parent / "examples"
THRESHOLDS = (0.5, 0.9, 0.95, 0.99)


# --- Figure 1: the Gaussian mass of a wedge ----------------------------------------------------

def _ray_mass(p: np.ndarray, u: np.ndarray) -> float:
    """Integral over r >= 0 of r * phi2(p + r u): the mass density per radian from apex p."""
    a = float(p @ u)
    c = float(p @ p) - a * a
    return math.exp(-c / 2) / (2 * math.pi) * (math.exp(-a * a / 2) - a * math.sqrt(2 * math.pi) * special.ndtr(-a))


def fig1_truth(x: np.ndarray, mu: np.ndarray, S: np.ndarray) -> float:
    """Pr(w . x_i > 0 for all i), w ~ N(mu, S): in whitened space a wedge with apex -L^-1 mu."""
    L = np.linalg.cholesky(S)
    apex = -np.linalg.solve(L, mu)
    normals = x @ L  # constraint: normal . (xi - apex) > 0
    ang = np.arctan2(normals[:, 1], normals[:, 0])
    lo, hi = -np.inf, np.inf  # allowed directions: within pi/2 of every normal; intersect arcs around ang[0]
    ref = ang[0]
    for a in ang:
        d = (a - ref + np.pi) % (2 * np.pi) - np.pi
        lo, hi = max(lo, d - np.pi / 2), min(hi, d + np.pi / 2)
    if hi <= lo:
        return 0.0
    f = lambda th: _ray_mass(apex, np.array([math.cos(th + ref), math.sin(th + ref)]))  # noqa: E731
    val, _ = integrate.quad(f, lo, hi, epsabs=1e-13, epsrel=1e-11, limit=200)
    return float(val)


def fig1_params(T: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    s = np.arange(T) / max(T - 1, 1)
    x = np.stack([1.0 + 2.0 * s, rng.uniform(-1, 1) * np.sin(s * rng.uniform(1, 6)) + rng.uniform(-0.5, 0.5)], 1)
    x += rng.normal(0, 0.05, size=x.shape)
    A = rng.normal(size=(2, 2))
    return {"x": x, "Mu": np.array([rng.uniform(0.2, 2.0), rng.uniform(-0.5, 0.5)]),
            "Sigma": A @ A.T * rng.uniform(0.02, 0.3) + np.eye(2) * 0.01}


# --- Figure 2: the exact product ----------------------------------------------------------------

def fig2_truth(p: dict[str, np.ndarray]) -> float:
    h, lv, var = p["height"], p["logbatteryLevel"], float(p["variance"])
    out = 1.0
    for i in range(len(h) - 3):
        if np.any(h[i:i + 3] > p["heightThresh"]):
            sd = math.sqrt(i * var)
            good = (lv[i] > p["batteryThresh"]) if sd == 0 else special.ndtr((lv[i] - p["batteryThresh"]) / sd)
            out *= float(good)
    return out


def fig2_params(T: int, rng: np.random.Generator) -> dict[str, object]:
    high = rng.random(T) < rng.uniform(0.05, 0.3)
    return {"height": np.where(high, 12.0, 6.0), "logbatteryLevel": 4.0 - rng.uniform(0.5, 1.9) * np.arange(T) / T,
            "variance": rng.uniform(0.001, 0.05) * 10 / T, "heightThresh": 10.0, "batteryThresh": 2.0}


# --- Figure 3: Monte Carlo written by hand ------------------------------------------------------

def fig3_truth(p: dict[str, object], n: int, rng: np.random.Generator) -> tuple[float, float]:
    x, y, t = (np.asarray(p[k]) for k in ("x", "y", "t"))
    s = math.sqrt(float(p["sigma_sq"]))  # type: ignore[arg-type]
    th = float(p["Thresh"])  # type: ignore[arg-type]
    safe = 0
    chunk = max(1000, 4_000_000 // len(x))
    done = 0
    while done < n:
        m = min(chunk, n - done)
        xo, yo, sx, sy = (rng.standard_normal(m) * s + float(p[k]) for k in ("mu_x", "mu_y", "mu_sx", "mu_sy"))  # type: ignore[arg-type]
        xd = np.abs(x[None, :] - (xo[:, None] + t[None, :] * sx[:, None])) > th
        yd = np.abs(y[None, :] - (yo[:, None] + t[None, :] * sy[:, None])) > th
        safe += int(np.count_nonzero(np.all(xd | yd, axis=1)))
        done += m
    est = safe / n
    return est, math.sqrt(max(est * (1 - est), 1.0 / n) / n)


def fig3_params(T: int, rng: np.random.Generator) -> dict[str, object]:
    t = np.linspace(0, 6.0, T)
    return {"x": 3.0 * t, "y": 0.2 * np.sin(t), "t": t, "mu_x": rng.uniform(4, 12), "mu_y": rng.uniform(1.6, 3.5),
            "mu_sx": rng.uniform(1.0, 2.8), "mu_sy": rng.uniform(-0.2, 0.2), "sigma_sq": rng.uniform(0.02, 0.2),
            "Thresh": 1.5}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sets", type=int, default=50)
    ap.add_argument("--lengths", default="10,50,100,300")
    ap.add_argument("--mc", type=int, default=1_000_000)
    ap.add_argument("--examples", default="fig1,fig2,fig3")
    args = ap.parse_args()
    progs = {"fig1": api.load(EX / "avoid_obstacle_any.psp"), "fig2": api.load(EX / "battery_aware_flight.psp"),
             "fig3": api.load(EX / "avoid_car_crash.psp")}
    print(f"{'ex':5} {'T':>4} {'sets':>4} {'mean gap':>10} {'max gap':>10} {'above':>5} "
          + " ".join(f"FN@{th:<4}" for th in THRESHOLDS) + "   truth range   seconds")
    for ex in args.examples.split(","):
        for T in (int(v) for v in args.lengths.split(",")):
            rng = np.random.default_rng(1000 * T + len(ex))
            rows = []
            t0 = time.perf_counter()
            tries = 0
            while len(rows) < args.sets and tries < 200 * args.sets:
                tries += 1
                p = {"fig1": fig1_params, "fig2": fig2_params, "fig3": fig3_params}[ex](T, rng)
                if ex == "fig1":
                    truth, err = fig1_truth(p["x"], p["Mu"], p["Sigma"]), 1e-10  # type: ignore[arg-type]
                elif ex == "fig2":
                    truth, err = fig2_truth(p), 1e-12  # type: ignore[arg-type]
                else:
                    quick, _ = fig3_truth(p, 20_000, rng)
                    if not 0.5 <= quick <= 0.999:
                        continue
                    truth, err = fig3_truth(p, args.mc, rng)
                if not 0.5 <= truth <= 0.999:
                    continue
                r = progs[ex].query(p, explain=False)
                rows.append((truth, err, r.lower_bound))
            a = np.array(rows)
            gap = a[:, 0] - a[:, 2]
            above = int(np.sum(a[:, 2] > a[:, 0] + 4 * a[:, 1] + 1e-9))
            fns = []
            for th in THRESHOLDS:
                pos = a[:, 0] >= th
                fns.append(float(np.mean(a[pos, 2] < th)) if np.any(pos) else float("nan"))
            print(f"{ex:5} {T:>4} {len(a):>4} {gap.mean():>10.2e} {gap.max():>10.2e} {above:>5} "
                  + " ".join(f"{100 * f:6.1f}%" if f == f else "    n/a" for f in fns)
                  + f"   [{a[:, 0].min():.3f}, {a[:, 0].max():.3f}]  {time.perf_counter() - t0:6.1f}")


if __name__ == "__main__":
    main()
