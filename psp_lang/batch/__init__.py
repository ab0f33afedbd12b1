"""Fleet-scale checking: one program, millions of logged parameter sets, streamed chunk by chunk.

    psp_lang.batch("avoid_obstacle_any.psp", "fleet.parquet", "verdicts.parquet", threshold=0.95)
    for r in psp_lang.batch(prog, rows):   # no output: the results, one dict per row, in order
        ...

Rows are read in chunks (``rows.py``), each chunk scored through the vectorised query path with bad rows
isolated as their own errors (``score.py``), on this process or on Dask (``engine.py``), and written
atomically with a manifest so that an interrupted run resumes where it stopped (``store.py``).

Soundness: each row's interval is the engine's certified interval for that row's values (the same
computation as ``Program.query_batch``); this package only routes rows and writes the numbers.
"""

from __future__ import annotations

import sys
import types
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import diagnostics as D
from .. import driver
from ..api import Program, _arg_problem, check_query_args, check_refine_args
from ..limits import DEFAULT_BUDGET, DEFAULT_TOLERANCE
from . import rows as R
from .engine import Progress, run_dask, run_local
from .score import Options, load_spec, score_chunk
from .store import Store, fields, to_table

DEFAULT_CHUNK = 10_000
ENGINES = ("local", "dask")

__all__ = ["batch", "BatchSummary", "DEFAULT_CHUNK"]


@dataclass
class BatchSummary:
    """What a written batch run did: rows in the output, unsafe rows, error rows, and this run's speed."""

    output: str
    rows: int
    unsafe: int
    errors: int
    scored: int  # rows scored by this run (less than rows after --resume)
    seconds: float

    @property
    def rows_per_second(self) -> float:
        """Rows scored per second by this run."""
        return self.scored / max(self.seconds, 1e-9)

    def __str__(self) -> str:
        return D.batch_summary(self.rows, self.unsafe, self.errors, self.rows_per_second, self.seconds)


def batch(program: str | Path | Program, rows: str | Path | Iterable[dict[str, Any]], output: str | Path | None = None,
          *, threshold: float = 0.95, samples: int = 0, seed: int = 0, confidence: float = 0.99,
          budget: float = DEFAULT_BUDGET, tolerance: float = DEFAULT_TOLERANCE, stop: str = "width",
          chunk: int = DEFAULT_CHUNK, engine: str = "local", scheduler: str | None = None, workers: int = 2,
          resume: bool = False, entry: str | None = None, max_unroll: int = driver.DEFAULT_MAX_UNROLL,
          progress: bool = False) -> BatchSummary | Iterator[dict[str, Any]]:
    """Bound Pr(program returns True) for every row of ``rows`` (a JSON Lines or Parquet path, or an iterable
    of parameter dicts; an optional ``id`` field names a row).

    With ``output`` (a .parquet or .jsonl path) the results are written there, chunk by chunk, and a
    BatchSummary is returned; ``resume=True`` continues an interrupted run. Without ``output`` the results
    are yielded, one dict per row in input order (local engine only). ``budget`` is the refinement time
    of each vectorised group of rows (at most one chunk); the other query options are as for ``Program.query``.
    """
    check_query_args(threshold, samples, seed, confidence)
    check_refine_args(budget, tolerance, stop)
    if not isinstance(chunk, int) or isinstance(chunk, bool) or chunk < 1:
        raise _arg_problem("chunk", D.expect_positive_count(), chunk, type_error=not isinstance(chunk, int))
    if engine not in ENGINES:
        raise _arg_problem("engine", D.expect_one_of(ENGINES), engine, type_error=not isinstance(engine, str))
    if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
        raise _arg_problem("workers", D.expect_positive_count(), workers, type_error=not isinstance(workers, int))
    spec = load_spec(program if isinstance(program, Program) else str(program), entry, max_unroll)
    _check_program(spec.text, spec.name, spec.entry, spec.max_unroll)
    opts = Options(float(threshold), float(budget), float(tolerance), stop, int(samples), int(seed),
                   float(confidence))
    if isinstance(rows, (str, Path)):
        path = str(rows)
        R.check_input(path)
        chunks: Iterator[R.Chunk] = R.path_chunks(path, chunk)
        params_name: str | None = path
        identity: dict[str, Any] | None = R.input_identity(path)
        total: int | None = R.count_rows(path) if progress else None
    else:
        if isinstance(rows, dict) or not isinstance(rows, Iterable):
            raise _arg_problem("rows", D.expect_rows(), rows, type_error=True)
        chunks, params_name, identity = R.iter_chunks(rows, chunk), None, None
        total = len(rows) if hasattr(rows, "__len__") else None  # type: ignore[arg-type]
    if output is None:
        if engine != "local":
            raise _arg_problem("output", D.batch_expect_output(), output)
        return _yield(spec, chunks, opts, params_name)
    settings = {"program": spec.digest, "entry": spec.entry, "max_unroll": spec.max_unroll, "input": identity,
                "chunk": chunk, "threshold": opts.threshold, "samples": opts.samples, "seed": opts.seed,
                "confidence": opts.confidence, "budget": opts.budget, "tolerance": opts.tolerance,
                "stop": opts.stop}
    store = Store(str(output), settings, resume)
    bar = Progress(total, progress)
    bar.add(0)
    if store.done:
        bar.total = None if total is None else total - store.totals()[0]
    seen = [0]

    def todo() -> Iterator[R.Chunk]:
        for c in chunks:
            seen[0] = c.index + 1
            if c.index not in store.done:
                yield c

    def sink(c: R.Chunk, cols: dict[str, Any]) -> None:
        unsafe = sum(1 for v in cols["verdict"] if v == "unsafe")
        errors = sum(1 for e in cols["error"] if e is not None)
        store.write(c.index, to_table(cols, opts.samples > 0), [c.count, unsafe, errors])
        bar.add(c.count)

    try:
        if engine == "local":
            run_local(spec, todo(), opts, params_name, sink)
        else:
            run_dask(spec, todo(), opts, params_name, sink, scheduler, workers)
    finally:
        bar.close()
    store.assemble(seen[0], opts.samples > 0)
    n, unsafe, errors = store.totals()
    return BatchSummary(str(output), n, unsafe, errors, bar.done, bar.seconds)


def _check_program(text: str, name: str, entry: str | None, max_unroll: int) -> None:
    """A bad program fails before any work, with the usual located errors."""
    from ..source import SourceFile

    source = SourceFile(name, text)
    errors = [d for d in driver.check_source(source, entry=entry, max_unroll=max_unroll) if d.severity == "error"]
    if errors:
        raise D.CompileError(errors, source)


def _yield(spec: Any, chunks: Iterator[R.Chunk], opts: Options, params_name: str | None) -> Iterator[dict[str, Any]]:
    names = [n for n, _ in fields(opts.samples > 0)]
    for c in chunks:
        cols = score_chunk(spec, c, opts, params_name)
        for i in range(c.count):
            out = {}
            for n in names:
                v = cols[n][i]
                if isinstance(v, np.generic):
                    v = v.item()
                if n in ("risk_line", "risk_index") and v is not None and v < 0:
                    v = None
                if isinstance(v, float) and v != v:
                    v = None
                out[n] = v
            yield out


class _CallableModule(types.ModuleType):
    """This package, callable as its ``batch`` function: importing ``psp_lang.batch`` sets the attribute
    ``psp_lang.batch`` to the package, and ``psp_lang.batch(...)`` must still run a batch."""

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return batch(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
