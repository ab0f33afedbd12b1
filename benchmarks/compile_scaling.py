"""Compile-time scaling of the paper's Figure 1: parse, elaborate and graph time, and peak memory.

Run by hand: python benchmarks/compile_scaling.py   (prints a table; the target is
T = 10,000 in under 1 s, with time and memory growing linearly in T).
"""

from __future__ import annotations

import time
import tracemalloc
from pathlib import Path

from psp_lang import driver
from psp_lang.frontend.elaborate import elaborate
from psp_lang.frontend.parse import parse
from psp_lang.ir import factor_graph

SOURCE = (Path(__file__).resolve().parent.parent / "examples" / "avoid_obstacle_any.psp").read_text()


def measure(T: int, repeat: int = 3) -> tuple[float, float, float, float, int]:
    src = driver.source_from_bytes("fig1.psp", SOURCE.encode())
    best = [float("inf")] * 3
    for _ in range(repeat):
        t0 = time.perf_counter()
        program, _ = parse(src)
        t1 = time.perf_counter()
        ir, errors = elaborate(program, "fig1.psp", shapes={"x": (T, 2)})  # type: ignore[arg-type]
        assert ir is not None, errors
        t2 = time.perf_counter()
        factor_graph.to_json(ir)
        t3 = time.perf_counter()
        best = [min(b, v) for b, v in zip(best, (t1 - t0, t2 - t1, t3 - t2))]
    tracemalloc.start()
    program, _ = parse(src)
    ir, _ = elaborate(program, "fig1.psp", shapes={"x": (T, 2)})  # type: ignore[arg-type]
    text = factor_graph.to_json(ir)  # type: ignore[arg-type]
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    del text
    return best[0], best[1], best[2], peak / 2**20, len(ir.nodes)  # type: ignore[union-attr]


def main() -> None:
    parse(driver.source_from_bytes("warm.psp", SOURCE.encode()))  # build the parser tables once
    print(f"{'T':>7} {'nodes':>8} {'parse ms':>9} {'elab ms':>9} {'graph ms':>9} {'total ms':>9} {'peak MiB':>9}")
    for T in (10, 100, 1000, 10000):
        p, e, g, mem, n = measure(T)
        print(f"{T:>7} {n:>8} {p * 1e3:>9.2f} {e * 1e3:>9.1f} {g * 1e3:>9.1f} {(p + e + g) * 1e3:>9.1f} {mem:>9.1f}")


if __name__ == "__main__":
    main()
