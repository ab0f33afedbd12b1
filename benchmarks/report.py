"""The paper's Figure 4, regenerated: query time and false-negative rate of the certified bound.

    python benchmarks/report.py --out DIR            # the full figure (a few minutes)
    python benchmarks/report.py --out DIR --quick    # a smoke run (T in {10, 50}, few sets), under a minute

For each of the paper's three examples (Figure 1 avoid_obstacle_any.psp, Figure 2
battery_aware_flight.psp, Figure 3 avoid_car_crash.psp):
- top row: the median warm query time against the trajectory length T for the certified bound
  (`Program.query(samples=0)`) and for the project's Monte Carlo at 1e3, 1e4, 1e5 samples (the
  `sampling` timing of `Program.query(samples=n)`), on the parameter sets of benchmarks/latency.py;
- bottom row: the false-negative rate against the threshold epsilon in [0.5, 0.99] (the share of
  parameter sets with truth >= epsilon whose lower bound is < epsilon), per T, on `--sets` random
  parameter sets per T drawn and accepted as in benchmarks/accuracy.py (truth in [0.5, 0.999]),
  with the truths computed there independently of pspc (Figure 1: a 1-D integral to 1e-10;
  Figure 2: the exact product; Figure 3: a hand-written Monte Carlo with `--mc` samples, whose
  standard error is printed in the table).
Writes DIR/fig4.png (2 x 3 panels, the paper's claims of < 3 ms at T = 300 and < 4% false negatives
drawn as reference lines), DIR/fig4.md (the same numbers as tables) and DIR/fig4.json.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import accuracy  # noqa: E402  (benchmarks/accuracy.py: parameter sets and independent truths)
import latency  # noqa: E402  (benchmarks/latency.py: timing parameter sets)

import psp_lang.api as api  # noqa: E402

EXAMPLES = {"fig1": ("Figure 1: avoid obstacle", "avoid_obstacle_any.psp"),
            "fig2": ("Figure 2: battery-aware flight", "battery_aware_flight.psp"),
            "fig3": ("Figure 3: avoid car crash", "avoid_car_crash.psp")}
SAMPLES = (1_000, 10_000, 100_000)
EPS = np.round(np.linspace(0.5, 0.99, 50), 4)
TABLE_EPS = (0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.99)
CLAIM_MS = 3.0
CLAIM_FN = 0.04


def timings(prog: api.Program, ex: str, T: int, repeat: int) -> dict[str, float]:
    """Median milliseconds: the bound, and Monte Carlo at each sample count (its own timing)."""
    p = latency.params(ex, T, np.random.default_rng(0))
    prog.query(p, explain=False)  # compile once for this shape
    out = {"bound_ms": 1e3 * latency.median_time(lambda: prog.query(p, explain=False), repeat)}
    for n in SAMPLES:
        reps = max(1, repeat // 10) if n >= 100_000 else max(1, repeat // 3)
        ts = [prog.query(p, samples=n, seed=k, explain=False).timings["sampling"] for k in range(reps)]
        out[f"mc{n}_ms"] = 1e3 * statistics.median(ts)
    return out


def accuracy_rows(prog: api.Program, ex: str, T: int, sets: int, mc: int) -> tuple[np.ndarray, float]:
    """(truth, lower_bound) per accepted parameter set, as benchmarks/accuracy.py draws them; truth error."""
    rng = np.random.default_rng(1000 * T + len(ex))
    rows: list[tuple[float, float]] = []
    err = 0.0
    tries = 0
    while len(rows) < sets and tries < 200 * sets:
        tries += 1
        p: Any = {"fig1": accuracy.fig1_params, "fig2": accuracy.fig2_params, "fig3": accuracy.fig3_params}[ex](T, rng)
        if ex == "fig1":
            truth, e = accuracy.fig1_truth(p["x"], p["Mu"], p["Sigma"]), 1e-10
        elif ex == "fig2":
            truth, e = accuracy.fig2_truth(p), 1e-12
        else:
            quick, _ = accuracy.fig3_truth(p, 20_000, rng)
            if not 0.5 <= quick <= 0.999:
                continue
            truth, e = accuracy.fig3_truth(p, mc, rng)
        if not 0.5 <= truth <= 0.999:
            continue
        rows.append((truth, prog.query(p, explain=False).lower_bound))
        err = max(err, e)
    return np.asarray(rows).reshape(-1, 2), err


def false_negative_rate(rows: np.ndarray, eps: np.ndarray) -> np.ndarray:
    """Per threshold: the share of sets with truth >= eps whose lower bound is < eps (nan: no such set)."""
    out = np.full(len(eps), np.nan)
    for k, e in enumerate(eps):
        pos = rows[:, 0] >= e
        if pos.any():
            out[k] = float(np.mean(rows[pos, 1] < e))
    return out


def markdown(res: dict[str, Any], args: argparse.Namespace) -> str:
    """The tables of fig4.md."""
    lines = [f"# Figure 4, regenerated (`python benchmarks/report.py --out DIR{' --quick' if args.quick else ''}`)",
             "", f"{args.sets} parameter sets per T; Figure 3 truths by Monte Carlo with {args.mc:,} samples.", "",
             "## Median query time (ms)", "",
             "| example | T | bound | MC 1e3 | MC 1e4 | MC 1e5 |", "| --- | ---: | ---: | ---: | ---: | ---: |"]
    for ex, per_t in res.items():
        for T, r in per_t.items():
            t = r["time"]
            lines.append(f"| {ex} | {T} | {t['bound_ms']:.3f} | {t['mc1000_ms']:.2f} | {t['mc10000_ms']:.2f} | "
                         f"{t['mc100000_ms']:.1f} |")
    lines += ["", f"Paper's claim: under {CLAIM_MS:g} ms at T = 300.", "",
              "## False-negative rate (truth >= eps, lower bound < eps)", "",
              "| example | T | sets | " + " | ".join(f"eps {e:g}" for e in TABLE_EPS) + " | max over eps in [0.5, 0.99] |",
              "| --- | ---: | ---: | " + " | ".join("---:" for _ in TABLE_EPS) + " | ---: |"]
    for ex, per_t in res.items():
        for T, r in per_t.items():
            fn = np.asarray(r["fn"], float)
            cells = []
            for e in TABLE_EPS:
                v = fn[int(np.argmin(np.abs(EPS - e)))]
                cells.append("n/a" if np.isnan(v) else f"{100 * v:.1f}%")
            mx = np.nanmax(fn) if np.any(~np.isnan(fn)) else np.nan
            lines.append(f"| {ex} | {T} | {r['sets']} | " + " | ".join(cells)
                         + f" | {'n/a' if np.isnan(mx) else f'{100 * mx:.1f}%'} |")
    lines += ["", f"Paper's claim: under {100 * CLAIM_FN:g}% false negatives.",
              f"Figure 3 truth standard error at most {max(r['truth_err'] for pt in res.values() for r in pt.values()):.1e}.",
              ""]
    return "\n".join(lines)


def plot(res: dict[str, Any], out: Path) -> Path:
    """fig4.png: the time panels on top, the false-negative panels below."""
    try:
        import matplotlib
    except ImportError:
        raise SystemExit("matplotlib is needed for the figure: pip install -e '.[plots]' "
                         "(or pip install 'matplotlib>=3.8'); fig4.md and fig4.json are written") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 3, figsize=(15, 8.5))
    for col, (ex, per_t) in enumerate(res.items()):
        Ts = [int(T) for T in per_t]
        ax = axes[0, col]
        ax.plot(Ts, [per_t[T]["time"]["bound_ms"] for T in per_t], "o-", lw=2.2, label="certified bound")
        for n, st in zip(SAMPLES, (":", "-.", "--")):
            ax.plot(Ts, [per_t[T]["time"][f"mc{n}_ms"] for T in per_t], "s" + st, label=f"Monte Carlo {n:.0e}")
        ax.axhline(CLAIM_MS, color="k", lw=1, ls="--", alpha=0.6, label="paper: 3 ms at T = 300")
        ax.set_yscale("log")
        ax.set_xlabel("trajectory length T")
        ax.set_ylabel("median query time (ms)")
        ax.set_title(EXAMPLES[ex][0])
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
        ax = axes[1, col]
        for T in per_t:
            ax.plot(EPS, 100 * np.asarray(per_t[T]["fn"], float), "-", lw=1.8, label=f"T = {T}")
        ax.axhline(100 * CLAIM_FN, color="k", lw=1, ls="--", alpha=0.6, label="paper: < 4%")
        ax.set_xlabel("threshold epsilon")
        ax.set_ylabel("false negatives (% of safe sets)")
        ax.set_xlim(0.5, 0.99)
        ax.set_ylim(-1, max(10.0, 5 + max(np.nanmax(100 * np.asarray(per_t[T]["fn"], float)) for T in per_t)))
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Figure 4 regenerated: query time (top) and false-negative rate of the certified bound (bottom)")
    fig.tight_layout()
    path = out / "fig4.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    """The command line."""
    ap = argparse.ArgumentParser(description="Figure 4 of the paper, regenerated")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--quick", action="store_true", help="smoke run: T in {10, 50}, 6 sets, fewer repeats")
    ap.add_argument("--lengths", default="10,50,100,200,300")
    ap.add_argument("--sets", type=int, default=50)
    ap.add_argument("--mc", type=int, default=200_000, help="Monte Carlo samples per Figure 3 truth")
    ap.add_argument("--repeat", type=int, default=30, help="repeats of the bound timing")
    ap.add_argument("--examples", default="fig1,fig2,fig3")
    args = ap.parse_args(argv)
    if args.quick:
        args.lengths, args.sets, args.mc, args.repeat = "10,50", 6, 20_000, 3
    args.out.mkdir(parents=True, exist_ok=True)
    here = Path(__file__).resolve().parent.parent / "examples"
    res: dict[str, Any] = {}
    for ex in args.examples.split(","):
        prog = api.load(here / EXAMPLES[ex][1])
        res[ex] = {}
        for T in (int(v) for v in args.lengths.split(",")):
            t0 = time.perf_counter()
            rows, err = accuracy_rows(prog, ex, T, args.sets, args.mc)
            res[ex][T] = {"time": timings(prog, ex, T, args.repeat), "sets": len(rows), "truth_err": err,
                          "fn": [None if np.isnan(v) else float(v) for v in false_negative_rate(rows, EPS)],
                          "max_gap": float(np.max(rows[:, 0] - rows[:, 1])) if len(rows) else None,
                          "bound_above_truth": int(np.sum(rows[:, 1] > rows[:, 0] + 4 * err + 1e-9))}
            print(f"{ex} T={T}: {res[ex][T]['time']['bound_ms']:.3f} ms bound, {len(rows)} sets, "
                  f"{time.perf_counter() - t0:.1f} s", flush=True)
    for per_t in res.values():  # NaN-free JSON
        for r in per_t.values():
            r["fn"] = [np.nan if v is None else v for v in r["fn"]]
    (args.out / "fig4.md").write_text(markdown(res, args))
    (args.out / "fig4.json").write_text(json.dumps(
        {"eps": EPS.tolist(), "samples": SAMPLES, "settings": vars(args) | {"out": str(args.out)},
         "results": {ex: {str(T): r | {"fn": [None if np.isnan(v) else v for v in r["fn"]]} for T, r in pt.items()}
                     for ex, pt in res.items()}}, indent=1) + "\n")
    print(plot(res, args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
