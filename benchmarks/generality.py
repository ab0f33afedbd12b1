"""Generality benchmark: certified bounds on a held-out suite against truths computed without pspc.

Run by hand: python benchmarks/generality.py [--filter NAME] [--budget S] [--timeout S] [--json OUT]

Each program in benchmarks/generality/ (NAME.psp with NAME.params.json and NAME.TAG.params.json)
is loaded with psp_lang.load and queried the way a planner does (Program.query, sampling off,
explain off): one cold query (compiles the plan for the shape), then at least 20 warm queries,
whose median time is reported (fewer, marked '*', when they exceed --budget seconds). The truths
come from benchmarks/generality/truths.json (recomputed by truths.py when missing), never from pspc.

Flags: UNSOUND when the truth is outside [lower, upper] by more than 4 standard errors (+1e-9);
LOOSE when truth - lower > 1e-3; SLOW when a warm query takes more than 2 ms (discrete and 1-D
hierarchical programs) or 20 ms (others); ERROR when the compiler or engine raises; TIMEOUT when
the cold query exceeds --timeout seconds (interrupted by an alarm signal).
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import statistics
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent / "generality"))

import truths as T  # noqa: E402  (benchmarks/generality/truths.py)

import psp_lang.api as api  # noqa: E402

HERE = Path(__file__).resolve().parent / "generality"
WARM_CALLS = 20
SLOW_MS = {"discrete": 2.0, "hier1d": 2.0, "other": 20.0}
LOOSE_GAP = 1e-3


class Timeout(Exception):
    """The cold query ran past --timeout."""


def _alarm(signum: int, frame: Any) -> None:
    raise Timeout()


def load_truths(names: list[str]) -> dict[str, Any]:
    """truths.json, recomputing it (truths.py) when a wanted program/params row is missing."""
    path = HERE / "truths.json"
    have = json.loads(path.read_text()) if path.exists() else {}
    wanted = [f"{n}/{tag}" for n in names for tag, _ in T.param_sets(n)]
    if any(k not in have for k in wanted):
        print("truths.json is missing rows: recomputing (benchmarks/generality/truths.py)", flush=True)
        argv = sys.argv
        sys.argv = [argv[0]]
        try:
            T.main()
        finally:
            sys.argv = argv
        have = json.loads(path.read_text())
    return have


def run_row(name: str, tag: str, params_file: Path, truth: dict[str, Any], budget: float,
            timeout: float) -> dict[str, Any]:
    """One program and parameter set: cold query under an alarm, then the warm queries."""
    row: dict[str, Any] = {"program": name, "params": tag, "truth": truth["truth"], "se": truth["se"],
                           "kind": truth["kind"], "category": truth["category"], "lower": None, "upper": None,
                           "gap": None, "width": None, "ms": None, "warm_calls": 0, "cold_ms": None,
                           "method": "", "notes": [], "flags": [], "error": ""}
    params = json.loads(params_file.read_text())
    signal.signal(signal.SIGALRM, _alarm)
    t0 = time.perf_counter()
    try:
        signal.setitimer(signal.ITIMER_REAL, timeout)
        prog = api.load(HERE / f"{name}.psp")
        r = prog.query(params, explain=False)
        signal.setitimer(signal.ITIMER_REAL, 0)
    except Timeout:
        row["flags"] = ["TIMEOUT"]
        row["error"] = f"cold query exceeded {timeout:g} s"
        return row
    except Exception as e:  # noqa: BLE001  (a finding to report, whatever it is)
        signal.setitimer(signal.ITIMER_REAL, 0)
        row["flags"] = ["ERROR"]
        row["error"] = f"{type(e).__name__}: {e}".strip()
        return row
    row["cold_ms"] = (time.perf_counter() - t0) * 1e3
    ts: list[float] = []
    start = time.perf_counter()
    while len(ts) < WARM_CALLS and (time.perf_counter() - start < budget or len(ts) < 3):
        t1 = time.perf_counter()
        prog.query(params, explain=False)
        ts.append(time.perf_counter() - t1)
    lo, hi = float(r.lower_bound), float(r.upper_bound)
    tv, se = float(truth["truth"]), float(truth["se"])
    row.update(lower=lo, upper=hi, gap=tv - lo, width=hi - lo, ms=statistics.median(ts) * 1e3,
               warm_calls=len(ts), method=r.method, notes=list(r.notes))
    tol = 4 * se + 1e-9
    flags = []
    if not (lo - tol <= tv <= hi + tol) or math.isnan(lo) or math.isnan(hi):
        flags.append("UNSOUND")
    if tv - lo > LOOSE_GAP:
        flags.append("LOOSE")
    if row["ms"] > SLOW_MS[truth["category"]]:
        flags.append("SLOW")
    row["flags"] = flags
    return row


def fmt(v: float | None, spec: str = ".6f") -> str:
    """A number for the table, '-' when absent."""
    return "-" if v is None else format(v, spec)


def main() -> None:
    """Run the suite (or the programs whose name contains --filter) and print the table."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--filter", default="", help="only programs whose name contains this")
    ap.add_argument("--budget", type=float, default=2.0, help="seconds of warm queries per row at most")
    ap.add_argument("--timeout", type=float, default=6.0, help="seconds for the cold query of a row")
    ap.add_argument("--json", default="", help="write the rows to this file")
    args = ap.parse_args()
    names = [n for n in T.PROGRAMS if args.filter in n]
    truths = load_truths(names)
    head = (f"{'program':27} {'params':8} {'truth':>10} {'+-se':>8} {'lower':>10} {'upper':>10} {'gap':>9} "
            f"{'width':>9} {'ms':>9}  {'method':28} flags")
    print(head)
    print("-" * len(head))
    rows = []
    t_all = time.perf_counter()
    for name in names:
        for tag, f in T.param_sets(name):
            row = run_row(name, tag, f, truths[f"{name}/{tag}"], args.budget, args.timeout)
            rows.append(row)
            ms = "-" if row["ms"] is None else f"{row['ms']:.3f}" + ("*" if row["warm_calls"] < WARM_CALLS else "")
            print(f"{name:27} {tag:8} {row['truth']:>10.6f} {row['se']:>8.1e} {fmt(row['lower']):>10} "
                  f"{fmt(row['upper']):>10} {fmt(row['gap'], '.2e'):>9} {fmt(row['width'], '.2e'):>9} {ms:>9}  "
                  f"{row['method'][:28]:28} {' '.join(row['flags'])}", flush=True)
            if row["error"]:
                print(f"    {row['error'][:300]}", flush=True)
    counts = {k: sum(k in r["flags"] for r in rows) for k in ("UNSOUND", "LOOSE", "SLOW", "ERROR", "TIMEOUT")}
    print(f"\n{len(rows)} rows from {len(names)} programs in {time.perf_counter() - t_all:.1f} s: "
          + ", ".join(f"{k} {v}" for k, v in counts.items()))
    for r in rows:
        if "UNSOUND" in r["flags"]:
            print(f"  UNSOUND {r['program']}/{r['params']}: truth {r['truth']:.10g} (se {r['se']:.2g}) "
                  f"outside [{r['lower']:.10g}, {r['upper']:.10g}] via {r['method']}")
    if args.json:
        Path(args.json).write_text(json.dumps({"rows": rows, "summary": counts}, indent=1) + "\n")


if __name__ == "__main__":
    main()
