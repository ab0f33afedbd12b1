"""Warm-query timings of the discrete programs in this folder: `PYTHONPATH=. python tests/data/discrete/bench.py`."""

from __future__ import annotations

import json
import statistics
import time
from pathlib import Path

import psp_lang

HERE = Path(__file__).resolve().parent
CASES = [("token ring, 6 bools x 10 steps", "token_ring", "token_ring6"),
         ("token ring, 3 processes x 10 steps", "token_ring", "token_ring3"),
         ("absorbing chain, 4 states x 10", "absorbing_chain", "absorbing_chain"),
         ("k-of-n, 16 beams", "k_of_n", "k_of_n16"), ("k-of-n, 24 beams", "k_of_n", "k_of_n24"),
         ("k-of-n, 32 beams", "k_of_n", "k_of_n32"),
         ("markov read twice, T = 12", "markov_twice", "markov_twice_T12"),
         ("markov read twice, T = 20", "markov_twice", "markov_twice_T20"),
         ("markov read twice, T = 50", "markov_twice", "markov_twice_T50"),
         ("sum of two Poissons", "poisson_sum", "poisson_sum")]


def main(reps: int = 30) -> None:
    """Print, per program: the first query (compile included), the warm query's median and minimum."""
    for label, prog, params in CASES:
        p = json.loads((HERE / f"{params}.json").read_text())
        pr = psp_lang.load(HERE / f"{prog}.psp")
        t0 = time.perf_counter()
        r = pr.query(p)
        first = time.perf_counter() - t0
        warm = []
        for _ in range(reps):
            t0 = time.perf_counter()
            r = pr.query(p)
            warm.append(time.perf_counter() - t0)
        print(f"{label:36s} first {first * 1e3:7.1f} ms | warm median {statistics.median(warm) * 1e3:6.2f} ms, "
              f"min {min(warm) * 1e3:6.2f} ms | [{r.lower_bound:.12f}, {r.upper_bound:.12f}] {r.method}")


if __name__ == "__main__":
    main()
