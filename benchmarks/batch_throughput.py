"""Planner throughput: Figure-1 candidate trajectories scored per second by Program.query_batch.

Run by hand: python benchmarks/batch_throughput.py [--candidates 10000] [--length 50]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

import psp_lang

EX = Path(__file__).resolve().parent.parent / "examples"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--candidates", type=int, default=10_000)
    ap.add_argument("--length", type=int, default=50)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    T = args.length
    base = np.stack([1.0 + 0.05 * np.arange(T), 0.8 * np.sin(np.arange(T) / 10 * 3) - 0.2], axis=1)
    mu, sigma = np.array([1.0, 0.6]), np.array([[0.04, 0.01], [0.01, 0.09]])
    cands = [{"x": base + rng.normal(0, 0.3, size=(T, 2)), "Mu": mu, "Sigma": sigma} for _ in range(args.candidates)]
    prog = psp_lang.load(EX / "avoid_obstacle_any.psp")
    prog.query(cands[0])  # compile for this shape
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        r = prog.query_batch(cands)
        times.append(time.perf_counter() - t0)
    med = statistics.median(times)
    print(f"{args.candidates} candidates of length {T}: median {med:.3f} s -> {args.candidates / med:,.0f} per second "
          f"(best {args.candidates / min(times):,.0f}); {int(r.safe.sum())} deemed safe at 0.95; "
          f"mean interval width {float(np.mean(r.upper_bound - r.lower_bound)):.2e}")


if __name__ == "__main__":
    main()
