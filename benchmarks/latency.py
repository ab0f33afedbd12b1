"""Warm query latency of the paper's three examples against a plain numpy Monte Carlo.

Run by hand: python benchmarks/latency.py [--lengths 10,50,100,300,1000,10000] [--mc-cells 3e8]
Prints, per example and trajectory length T, the median time of Program.query(params, samples=0) with the
parameters as JSON lists (what a user loads from a file) and as numpy arrays, of a plain numpy Monte Carlo
of the same program with 10^3, 10^4, 10^5 samples (ten lines a user could write, below), and the ratio
MC(1e4) / pspc(JSON); then the fixed cost per query (a one-comparison program). A Monte Carlo whose
samples x steps exceed --mc-cells is skipped ("-"), so a run stays within minutes on a shared machine.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

import psp_lang.api as api

EX = Path(__file__).resolve().parent.parent / "examples"
CHUNK = 2_000_000  # doubles per Monte Carlo chunk (samples x steps), so memory stays flat in T


def params(name: str, T: int, rng: np.random.Generator) -> dict[str, object]:
    if name == "fig1":
        x = np.stack([1.0 + 0.05 * np.arange(T), 0.8 * np.sin(np.arange(T) / max(T, 10) * 3) - 0.2], axis=1)
        return {"x": x, "Mu": np.array([1.0, 0.6]), "Sigma": np.array([[0.04, 0.01], [0.01, 0.09]])}
    if name == "fig2":
        return {"height": np.where((np.arange(T) // 7) % 3 == 1, 12.0, 6.0), "logbatteryLevel": 4 - 1.5 * np.arange(T) / T,
                "variance": 0.002, "heightThresh": 10.0, "batteryThresh": 2.0}
    t = 0.1 * np.arange(T)
    return {"x": 3 * t, "y": 0.3 * np.sin(t), "t": t, "mu_x": 6.0, "mu_y": 3.2, "mu_sx": 2.5, "mu_sy": 0.0,
            "sigma_sq": 0.05, "Thresh": 1.5}


FILES = {"fig1": "avoid_obstacle_any.psp", "fig2": "battery_aware_flight.psp", "fig3": "avoid_car_crash.psp"}


def as_json(p: dict[str, object]) -> dict[str, object]:
    """The parameters as a user loads them from a JSON file: nested lists of Python floats."""
    return json.loads(json.dumps({k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in p.items()}))


def _chunks(n: int, T: int) -> list[int]:
    per = max(1, CHUNK // max(T, 1))
    return [min(per, n - s) for s in range(0, n, per)]


def mc_fig1(p: dict[str, np.ndarray], n: int, rng: np.random.Generator) -> float:
    """Pr(w . x_i > 0 for every i), w ~ N(Mu, Sigma)."""
    L = np.linalg.cholesky(p["Sigma"])
    ok = 0
    for m in _chunks(n, len(p["x"])):
        w = p["Mu"] + rng.standard_normal((m, 2)) @ L.T
        ok += int(np.all(w @ p["x"].T > 0, axis=1).sum())
    return ok / n


def mc_fig2(p: dict[str, np.ndarray], n: int, rng: np.random.Generator) -> float:
    """Pr(for every step i: no high flight in steps i..i+2, or battery_i > thresh), battery_i ~ N(l_i, i v)."""
    h, lb = p["height"], p["logbatteryLevel"]
    steps = len(h) - 3
    if steps <= 0:
        return 1.0
    high = np.lib.stride_tricks.sliding_window_view(h > p["heightThresh"], 3)[:steps].any(axis=1)
    sd = np.sqrt(np.arange(steps) * p["variance"])
    ok = 0
    for m in _chunks(n, steps):
        bat = lb[:steps] + sd * rng.standard_normal((m, steps))
        ok += int(np.all(~high | (bat > p["batteryThresh"]), axis=1).sum())
    return ok / n


def mc_fig3(p: dict[str, np.ndarray], n: int, rng: np.random.Generator) -> float:
    """Pr(at every step the other car is more than Thresh away in x or in y)."""
    s = np.sqrt(p["sigma_sq"])
    th = p["Thresh"]
    ok = 0
    for m in _chunks(n, len(p["t"])):
        xo, yo, sx, sy = (mu + s * rng.standard_normal((m, 1)) for mu in (p["mu_x"], p["mu_y"], p["mu_sx"], p["mu_sy"]))
        dx = p["x"] - (xo + p["t"] * sx)
        dy = p["y"] - (yo + p["t"] * sy)
        ok += int(np.all((np.abs(dx) > th) | (np.abs(dy) > th), axis=1).sum())
    return ok / n


MC: dict[str, Callable[[dict[str, np.ndarray], int, np.random.Generator], float]] = {
    "fig1": mc_fig1, "fig2": mc_fig2, "fig3": mc_fig3}


def median_time(f, repeat: int) -> float:  # type: ignore[no-untyped-def]
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def fixed_cost(repeat: int = 2000) -> float:
    """Seconds per warm query of a one-comparison program (one Gaussian draw) (everything but the bound's own work)."""
    prog = api.load(source="bool F(double a) { z = Gaussian(a, 1.0); return z > 0.0; }")
    p = {"a": 1.0}
    prog.query(p)
    return median_time(lambda: prog.query(p), repeat)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--lengths", default="10,50,100,300,1000,10000")
    ap.add_argument("--mc-cells", type=float, default=3e8, help="skip a Monte Carlo above samples x steps")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    print(f"{'example':7} {'T':>6} {'json ms':>8} {'numpy ms':>9} {'MC 1e3 ms':>10} {'MC 1e4 ms':>10} "
          f"{'MC 1e5 ms':>10} {'MC1e4/json':>10}  [lower, upper] / MC")
    for name, file in FILES.items():
        prog = api.load(EX / file)
        for T in (int(v) for v in args.lengths.split(",")):
            p = params(name, T, rng)
            pj = as_json(p)
            pn = {k: np.asarray(v, dtype=np.float64) for k, v in p.items()}
            r = prog.query(pj)  # compile once for this shape
            reps = 200 if T <= 1000 else 20
            tj = median_time(lambda prog=prog, pj=pj: prog.query(pj), reps)
            tn = median_time(lambda prog=prog, pn=pn: prog.query(pn), reps)
            tm: list[float | None] = []
            est = float("nan")
            for n in (10**3, 10**4, 10**5):
                if n * T > args.mc_cells:
                    tm.append(None)
                    continue
                tm.append(median_time(lambda n=n, pn=pn, mc=MC[name]: mc(pn, n, rng), 3 if n < 10**5 else 1))
                est = MC[name](pn, n, rng)
            cells = [f"{t * 1e3:>10.2f}" if t is not None else f"{'-':>10}" for t in tm]
            ratio = f"{tm[1] / tj:>10.1f}" if tm[1] is not None else f"{'-':>10}"
            print(f"{name:7} {T:>6} {tj * 1e3:>8.3f} {tn * 1e3:>9.3f} {' '.join(cells)} {ratio}"
                  f"  [{r.lower_bound:.5f}, {r.upper_bound:.5f}] / {est:.5f}")
    print(f"fixed cost per query (one Gaussian comparison, JSON parameters): {fixed_cost() * 1e3:.4f} ms")


if __name__ == "__main__":
    main()
