"""Fleet checking: rows per second and peak memory of `pspc batch` on Figure-1 rows, local vs Dask, vs query_batch.

Run by hand: python benchmarks/batch_fleet.py [--rows 100000 1000000] [--length 50] [--workers 2]

For each row count a Parquet file of Figure-1 trajectories (examples/avoid_obstacle_any.psp, T points each,
random around the paper's path) is written; then each engine runs in its own process (so its peak memory is
its own), and Program.query_batch is timed on the same rows, chunk by chunk, as the reference throughput.
Peak memory: the driver process's maximum RSS, and for Dask the largest worker's. The machine may be shared, so
beside wall-clock rates the CPU seconds are given (this process and, for Dask, its workers once closed): rows
per CPU-second compares the engines' work independently of what else is running.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

EX = Path(__file__).resolve().parent.parent / "examples"
FIG1 = EX / "avoid_obstacle_any.psp"


def write_input(path: Path, n: int, T: int, seed: int = 0) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    rng = np.random.default_rng(seed)
    base = np.stack([1.0 + 0.05 * np.arange(T), 0.8 * np.sin(np.arange(T) / 10 * 3) - 0.2], axis=1)
    step = 50_000
    with pq.ParquetWriter(path, pa.schema([("id", pa.string()), ("x", pa.list_(pa.list_(pa.float64(), 2), T)),
                                           ("Mu", pa.list_(pa.float64(), 2)),
                                           ("Sigma", pa.list_(pa.list_(pa.float64(), 2), 2))])) as w:
        for start in range(0, n, step):
            m = min(step, n - start)
            x = (base[None] + rng.normal(0, 0.3, size=(m, T, 2))).reshape(-1)
            xs = pa.FixedSizeListArray.from_arrays(pa.FixedSizeListArray.from_arrays(pa.array(x), 2), T)
            mu = pa.FixedSizeListArray.from_arrays(pa.array(np.tile([1.0, 0.6], m)), 2)
            sg = pa.FixedSizeListArray.from_arrays(
                pa.FixedSizeListArray.from_arrays(pa.array(np.tile([0.04, 0.01, 0.01, 0.09], m)), 2), 2)
            ids = pa.array([f"traj-{k}" for k in range(start, start + m)])
            w.write_table(pa.Table.from_arrays([ids, xs, mu, sg], names=["id", "x", "Mu", "Sigma"]))


def one(engine: str, inp: str, out: str, workers: int, chunk: int) -> None:
    """Run one engine in this process and print its JSON measurement."""
    import psp_lang
    import psp_lang.api
    import psp_lang.batch  # noqa: F401 - imports (scipy, pyarrow) are not the engine's work

    t0, c0 = time.perf_counter(), _cpu()
    s = psp_lang.batch(FIG1, inp, out, engine=engine, workers=workers, chunk=chunk)
    sec, cpu = time.perf_counter() - t0, _cpu() - c0
    me = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    print(json.dumps({"rows": s.rows, "unsafe": s.unsafe, "errors": s.errors, "seconds": sec, "cpu": cpu,
                      "driver_mb": me, "worker_mb": kids}))


def _cpu() -> float:
    """CPU seconds of this process and of its finished children (the Dask workers, once closed)."""
    a, b = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime


def reference(inp: str, chunk: int, limit: int) -> dict[str, float]:
    """Program.query_batch on the first `limit` rows, chunk by chunk (rows already as numpy arrays)."""
    import pyarrow.parquet as pq

    import psp_lang

    prog = psp_lang.load(FIG1)
    done, sec, cpu = 0, 0.0, 0.0
    for rb in pq.ParquetFile(inp).iter_batches(batch_size=chunk):
        n = rb.num_rows
        x = np.asarray(rb.column("x").flatten().flatten().to_numpy()).reshape(n, -1, 2)
        cands = [{"x": x[k], "Mu": np.array([1.0, 0.6]), "Sigma": np.array([[0.04, 0.01], [0.01, 0.09]])}
                 for k in range(n)]
        if done == 0:
            prog.query(cands[0])  # compile for this shape (as pspc batch does on its first row)
        t0, c0 = time.perf_counter(), time.process_time()
        prog.query_batch(cands)
        sec += time.perf_counter() - t0
        cpu += time.process_time() - c0
        done += n
        if done >= limit:
            break
    return {"rows": done, "seconds": sec, "cpu": cpu}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rows", type=int, nargs="+", default=[100_000, 1_000_000])
    ap.add_argument("--length", type=int, default=50)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--chunk", type=int, default=10_000)
    ap.add_argument("--engines", nargs="+", default=["local", "dask"])
    ap.add_argument("--reference-rows", type=int, default=50_000, help="rows query_batch is timed on")
    ap.add_argument("--one", nargs=3, metavar=("ENGINE", "INPUT", "OUTPUT"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        one(args.one[0], args.one[1], args.one[2], args.workers, args.chunk)
        return
    tmp = Path(tempfile.mkdtemp(prefix="batch_fleet-"))
    lines = [f"Figure-1 rows, T = {args.length}, chunk {args.chunk:,}, {os.cpu_count()} cores "
             f"(load average {os.getloadavg()[0]:.1f} at start)",
             "| rows | engine | wall s | rows/s (wall) | CPU s | rows per CPU-s | vs query_batch (CPU) "
             "| driver peak MB | worker peak MB |",
             "|---:|---|---:|---:|---:|---:|---:|---:|---:|"]
    for n in args.rows:
        inp = tmp / f"fig1-{n}.parquet"
        write_input(inp, n, args.length)
        ref = reference(str(inp), args.chunk, min(n, args.reference_rows))
        ref_cpu_rate = ref["rows"] / ref["cpu"]
        lines.append(f"| {n:,} | query_batch (first {ref['rows']:,} rows) | {ref['seconds']:.1f} "
                     f"| {ref['rows'] / ref['seconds']:,.0f} | {ref['cpu']:.1f} | {ref_cpu_rate:,.0f} | 1.00 | | |")
        print(lines[-1], flush=True)
        for engine in args.engines:
            out = tmp / f"out-{engine}-{n}.parquet"
            r = subprocess.run([sys.executable, __file__, "--workers", str(args.workers), "--chunk", str(args.chunk),
                                "--one", engine, str(inp), str(out)], capture_output=True, text=True, check=True)
            m = json.loads(r.stdout.strip().splitlines()[-1])
            cpu_rate = m["rows"] / m["cpu"]
            name = engine if engine == "local" else f"dask, {args.workers} workers"
            lines.append(f"| {n:,} | {name} | {m['seconds']:.1f} | {m['rows'] / m['seconds']:,.0f} | {m['cpu']:.1f} "
                         f"| {cpu_rate:,.0f} | {cpu_rate / ref_cpu_rate:.2f} | {m['driver_mb']:.0f} "
                         f"| {m['worker_mb']:.0f} |")
            print(lines[-1], flush=True)
            out.unlink()
        inp.unlink()
    print("\n".join(lines))


if __name__ == "__main__":
    main()
