"""Running the chunks: in this process (``local``) or as tasks on Dask (``dask``), with a progress line.

Both engines call the same ``score.score_chunk`` on the same chunks, so their results are identical; on
Dask each worker process loads the program once and compiles it once per input shape. At most
``2 * workers`` chunks are in flight (read, shipped, or being scored), so memory does not grow with
the input's length; results are written by this process as they arrive, each chunk atomically.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from .. import diagnostics as D
from .rows import Chunk
from .score import Options, ProgramSpec, score_chunk

Sink = Callable[[Chunk, dict[str, Any]], None]


class Progress:
    """A one-line progress bar on stderr (rows, rate, ETA), redrawn at most 5 times a second."""

    def __init__(self, total: int | None, enabled: bool) -> None:
        self.total = total
        self.enabled = enabled
        self.done = 0
        self.t0 = time.perf_counter()
        self._last = 0.0

    def add(self, rows: int) -> None:
        """Count rows scored in this run and redraw."""
        self.done += rows
        now = time.perf_counter()
        if self.enabled and (now - self._last > 0.2 or (self.total is not None and self.done >= self.total)):
            self._last = now
            rate = self.done / max(now - self.t0, 1e-9)
            sys.stderr.write("\r" + D.batch_progress(self.done, self.total, rate) + "\033[K")
            sys.stderr.flush()

    def close(self) -> None:
        """End the progress line."""
        if self.enabled and self.done:
            sys.stderr.write("\n")

    @property
    def seconds(self) -> float:
        """Seconds since the run started."""
        return time.perf_counter() - self.t0


def run_local(spec: ProgramSpec, chunks: Iterator[Chunk], opts: Options, params_name: str | None,
              sink: Sink) -> None:
    """Score the chunks one after the other in this process."""
    for c in chunks:
        sink(c, score_chunk(spec, c, opts, params_name))


def _score_task(spec: ProgramSpec, c: Chunk, opts: Options, params_name: str | None) -> dict[str, Any]:
    return {k: (v if isinstance(v, np.ndarray) else list(v)) for k, v in score_chunk(spec, c, opts, params_name).items()}


def run_dask(spec: ProgramSpec, chunks: Iterator[Chunk], opts: Options, params_name: str | None, sink: Sink,
             scheduler: str | None, workers: int) -> None:
    """Score the chunks as Dask tasks on the scheduler at ``scheduler``, or on a local cluster of ``workers``
    single-threaded worker processes; at most twice as many chunks in flight as there are workers."""
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise D.CompileError([D.input_error("pspc batch", D.batch_no_dask())], None) from None
    cluster = None
    if scheduler is None:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
    else:
        client = Client(scheduler)
    try:
        n = max(1, len(client.scheduler_info().get("workers", {})) or workers)
        window = 2 * n
        it = iter(chunks)
        pending: dict[Any, Chunk] = {}
        ac = as_completed()
        for c in it:
            fut = client.submit(_score_task, spec, c, opts, params_name, pure=False)
            pending[fut] = c
            ac.add(fut)
            if len(pending) >= window:
                break
        for fut in ac:
            c = pending.pop(fut)
            sink(c, fut.result())
            del fut
            nxt = next(it, None)
            if nxt is not None:
                f2 = client.submit(_score_task, spec, nxt, opts, params_name, pure=False)
                pending[f2] = nxt
                ac.add(f2)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
