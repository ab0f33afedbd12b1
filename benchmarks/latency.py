"""Warm query latency of the paper's three examples against the project's own Monte Carlo.

Run by hand: python benchmarks/latency.py [--lengths 10,50,100,300,1000]
Prints the median time of Program.query(params, samples=0) and of sampling with
10^3, 10^4, 10^5 samples, per example and trajectory length.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

import psp_lang.api as api

EX = Path(__file__).resolve().parent.parent / "examples"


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


def median_time(f, repeat: int) -> float:  # type: ignore[no-untyped-def]
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--lengths", default="10,50,100,300,1000,10000")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    print(f"{'example':7} {'T':>6} {'bound ms':>9} {'MC 1e3 ms':>10} {'MC 1e4 ms':>10} {'MC 1e5 ms':>10}  lower / MC(1e5)")
    for name, file in FILES.items():
        prog = api.load(EX / file)
        for T in (int(v) for v in args.lengths.split(",")):
            p = params(name, T, rng)
            r = prog.query(p)  # compile once for this shape
            reps = 200 if T <= 1000 else 20
            tb = median_time(lambda prog=prog, p=p: prog.query(p, explain=False), reps)
            comp = prog.compiled(p)
            vals = comp.plan.det.run({k: np.asarray(v, float) for k, v in p.items()})
            tm = [median_time(lambda n=n, comp=comp, vals=vals: comp.sampler.run(vals, n, 1), 3 if n < 10**5 else 1)
                  for n in (10**3, 10**4, 10**5)]
            est = comp.sampler.run(vals, 10**5, 2).estimate
            print(f"{name:7} {T:>6} {tb * 1e3:>9.3f} {tm[0] * 1e3:>10.2f} {tm[1] * 1e3:>10.2f} {tm[2] * 1e3:>10.1f}"
                  f"  {r.lower_bound:.5f} / {est:.5f}")


if __name__ == "__main__":
    main()
