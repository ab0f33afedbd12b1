"""Planner throughput: Figure-1 candidate trajectories scored per second, beside plain numpy references.

Run by hand: python benchmarks/batch_throughput.py [--candidates 10000] [--length 50] [--repeat 5]

Prints candidates per second (medians over --repeat runs, all in one process) for
- ``Program.query_batch`` on a list of dicts (the whole call: conversion, checks, bounds, result);
- the same candidates as stacked arrays through the engine (``det.run_batch`` + ``bound_batch``: the
  exact polygon path for all rows at once), and the list-of-dicts conversion and checks on their own
  (``evaluate_batch``);
- a vectorised plain-numpy exact method (the cone's two binding directions and one bivariate normal per
  candidate, from the same ``bvn`` routine) and a plain-numpy Monte Carlo with 1e3 samples per candidate.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

import psp_lang
from psp_lang.inference.bounds import Settings
from psp_lang.inference.bvn import bvn_lower

EX = Path(__file__).resolve().parent.parent / "examples"


def _median(f: Callable[[], object], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        f()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def numpy_exact(x: np.ndarray, mu: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """Pr(w . x_i > 0 for all i), w ~ N(mu, sigma), for stacked x (B, T, 2) whose points span less than a
    half-turn: the cone's edges are the two extreme directions, its measure one bivariate normal."""
    B = x.shape[0]
    ang = np.arctan2(x[..., 1], x[..., 0])
    rows = np.arange(B)
    a, b = x[rows, np.argmin(ang, axis=1)], x[rows, np.argmax(ang, axis=1)]
    sa, sb = np.sqrt(np.einsum("bi,ij,bj->b", a, sigma, a)), np.sqrt(np.einsum("bi,ij,bj->b", b, sigma, b))
    r = np.einsum("bi,ij,bj->b", a, sigma, b) / (sa * sb)
    return bvn_lower(a @ mu / sa, b @ mu / sb, r)


def numpy_mc(x: np.ndarray, mu: np.ndarray, sigma: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """The Monte Carlo estimate with n samples of w per candidate (the same samples for all candidates)."""
    w = rng.multivariate_normal(mu, sigma, size=n)  # (n, 2)
    return np.mean(np.all(np.einsum("btk,nk->bnt", x, w) > 0, axis=2), axis=1)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--candidates", type=int, default=10_000)
    ap.add_argument("--length", type=int, default=50)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    T, N = args.length, args.candidates
    base = np.stack([1.0 + 0.05 * np.arange(T), 0.8 * np.sin(np.arange(T) / 10 * 3) - 0.2], axis=1)
    mu, sigma = np.array([1.0, 0.6]), np.array([[0.04, 0.01], [0.01, 0.09]])
    xs = base[None] + rng.normal(0, 0.3, size=(N, T, 2))
    xs[..., 0] = np.abs(xs[..., 0]) + 0.05  # points ahead (x > 0): each cone spans less than a half-turn
    cands = [{"x": xs[k], "Mu": mu, "Sigma": sigma} for k in range(N)]
    prog = psp_lang.load(EX / "avoid_obstacle_any.psp")
    prog.query(cands[0])  # compile for this shape
    qp = prog.compiled(cands[0])
    stacked = {"x": xs, "Mu": np.broadcast_to(mu, (N, 2)), "Sigma": np.broadcast_to(sigma, (N, 2, 2))}
    settings = Settings()
    r = prog.query_batch(cands)
    vals = qp.plan.det.run_batch(stacked)
    b = qp.bound_batch(vals, settings)
    ref = numpy_exact(xs, mu, sigma)
    rows = [
        ("query_batch, list of dicts", _median(lambda: prog.query_batch(cands), args.repeat)),
        ("engine on stacked arrays (run_batch + bound_batch)",
         _median(lambda: qp.bound_batch(qp.plan.det.run_batch(stacked), settings), args.repeat)),
        ("  of which bound_batch (the exact polygon path)", _median(lambda: qp.bound_batch(vals, settings), args.repeat)),
        ("list-of-dicts conversion and checks (evaluate_batch)",
         _median(lambda: qp.evaluate_batch(cands, list(range(N)), None), args.repeat)),
        ("plain numpy exact (extreme directions + one BVN)", _median(lambda: numpy_exact(xs, mu, sigma), args.repeat)),
        ("plain numpy Monte Carlo, 1e3 samples (timed on 500, scaled)",
         _median(lambda: numpy_mc(xs[:500], mu, sigma, 1000, rng), args.repeat) * N / 500),
    ]
    print(f"Figure 1, {N} candidates of length {T} (medians of {args.repeat}):")
    for name, sec in rows:
        print(f"  {name:55} {sec * 1e3:9.2f} ms  {N / sec:>12,.0f} per second")
    print(f"  method {b.method}; mean width {float(np.mean(b.upper - b.lower)):.2e}; "
          f"max |lower - numpy exact| {float(np.max(np.abs(b.lower - ref))):.2e}; "
          f"query_batch deems {int(r.safe.sum())} safe at 0.95")


if __name__ == "__main__":
    main()
