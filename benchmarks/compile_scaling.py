"""Cold start of the paper's three examples: the first query of a new input shape, stage by stage.

Run by hand: python benchmarks/compile_scaling.py [--lengths 1000,10000] [--examples fig1,fig2,fig3]
Each (example, T) runs in a fresh Python process (a true cold start: nothing cached, the garbage collector's
state that of a new process; imports and the parser tables warmed first by a T = 20 query of another
program object). Prints, in seconds: elaborate (parse, shapes, unroll to IR), plan (affine forms, atoms,
formula: ``plan.build_plan``), bound plan (components, builders, templates: ``bounds.build_bound_plan``),
first bound (evaluate and bound the first query), total (``api.load`` + the first ``Program.query`` wall
time, which also holds what the stages do not: draw checks, garbage collection), the IR's node count, the
peak resident memory (MiB, ``ru_maxrss`` of the process, imports included) and each total's ratio to the
first length's. The target is the first query at T = 10,000 in <= 0.5 s, time and memory linear in T.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent

CHILD = r"""
import json, resource, sys, time
sys.path.insert(0, {bench!r})
import numpy as np
import latency as L
import psp_lang.api as api
from psp_lang import driver
from psp_lang.inference import query as Q
name, T = {name!r}, {T}
api.load(str(L.EX / L.FILES[name])).query(L.params(name, 20, np.random.default_rng(0)))  # imports, parser
spent = {{"elaborate": 0.0, "plan": 0.0, "bound plan": 0.0, "first bound": 0.0}}
nodes = [0]

def timed(key, fn):
    def wrapped(*a, **k):
        t0 = time.perf_counter()
        try:
            return fn(*a, **k)
        finally:
            spent[key] += time.perf_counter() - t0
    return wrapped

compile_ = driver.compile
def counted(*a, **k):
    c = compile_(*a, **k)
    nodes[0] = len(c.ir.nodes) if c.ir is not None else 0
    return c
driver.compile = timed("elaborate", counted)
Q.build_plan = timed("plan", Q.build_plan)
Q.build_bound_plan = timed("bound plan", Q.build_bound_plan)
Q.QueryPlan.evaluate = timed("first bound", Q.QueryPlan.evaluate)
Q.QueryPlan.bound = timed("first bound", Q.QueryPlan.bound)
p = L.params(name, T, np.random.default_rng(0))
t0 = time.perf_counter()
r = api.load(str(L.EX / L.FILES[name])).query(p)
total = time.perf_counter() - t0
rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps(dict(spent, total=total, nodes=nodes[0], rss=rss, lower=r.lower_bound, upper=r.upper_bound)))
"""


def run(name: str, T: int) -> dict[str, float]:
    code = CHILD.format(bench=str(HERE), name=name, T=T)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])  # type: ignore[no-any-return]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--lengths", default="1000,10000")
    ap.add_argument("--examples", default="fig1,fig2,fig3")
    args = ap.parse_args()
    lengths = [int(v) for v in args.lengths.split(",")]
    print(f"{'example':7} {'T':>6} {'nodes':>7} {'elab s':>7} {'plan s':>7} {'bplan s':>7} {'bound s':>7} "
          f"{'total s':>7} {'peak MiB':>8} {'x T0':>5}  [lower, upper]")
    for name in args.examples.split(","):
        first = None
        for T in lengths:
            m = run(name, T)
            first = first or m["total"]
            print(f"{name:7} {T:>6} {int(m['nodes']):>7} {m['elaborate']:>7.3f} {m['plan']:>7.3f} "
                  f"{m['bound plan']:>7.3f} {m['first bound']:>7.3f} {m['total']:>7.3f} {m['rss']:>8.0f} "
                  f"{m['total'] / first:>5.1f}  [{m['lower']!r}, {m['upper']!r}]", flush=True)


if __name__ == "__main__":
    main()
