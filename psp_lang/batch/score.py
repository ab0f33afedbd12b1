"""Scoring one chunk: its rows grouped by input shape, each group through the vectorised path
(``QueryPlan.evaluate_batch`` + ``bound_batch``, as ``Program.query_batch``), bad rows isolated.

A group whose stacked evaluation raises is cut in halves until the bad rows stand alone; a row alone is
evaluated by the single-query path (``QueryPlan.evaluate``), so its error is the one ``pspc query`` reports
for it, word for word. Good rows keep the batched speed: b bad rows in n cost O(b log n) smaller batches.

Soundness: every interval is the one the engine's own batched (or, for an isolated row, single) bound
computes for that row's value table; nothing here changes a bound, only where a row's numbers go.
"""

from __future__ import annotations

import hashlib
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import diagnostics as D
from ..api import Program, load
from ..inference.bounds import Settings
from ..inference.query import QueryPlan
from ..source import SourceFile
from .rows import Chunk, decode


@dataclass(frozen=True)
class ProgramSpec:
    """What a worker needs to compile the program: its text, name, entry and unroll limit."""

    text: str
    name: str
    entry: str | None
    max_unroll: int

    @property
    def digest(self) -> str:
        """A hash of the program text (for the resume manifest)."""
        return hashlib.sha256(self.text.encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class Options:
    """The per-row query options: threshold, refinement settings, sampling."""

    threshold: float
    budget: float
    tolerance: float
    stop: str
    samples: int = 0
    seed: int = 0
    confidence: float = 0.99


_PROGRAMS: dict[ProgramSpec, Program] = {}  # per process: each worker compiles the program once per shape
_LOCK = threading.Lock()  # a Dask worker with several threads scores one chunk at a time (plans are not shared)


def program_for(spec: ProgramSpec) -> Program:
    """The loaded program for ``spec`` (loaded once per process; its plans are cached per shape)."""
    prog = _PROGRAMS.get(spec)
    if prog is None:
        prog = Program(SourceFile(spec.name, spec.text), entry=spec.entry, max_unroll=spec.max_unroll)
        _PROGRAMS.clear()
        _PROGRAMS[spec] = prog
    return prog


def param_names(prog: Program) -> set[str]:
    """The declared parameter names of the program's entry function."""
    fn = prog._fn
    return {p.name for p in fn.params} if fn is not None else set()


def score_chunk(spec: ProgramSpec | Program, chunk: Chunk, opts: Options, params_name: str | None) -> dict[str, Any]:
    """One chunk's result columns (a dict of equal-length lists/arrays; see store.fields)."""
    with _LOCK:
        return _score_chunk(spec, chunk, opts, params_name)


def _score_chunk(spec: ProgramSpec | Program, chunk: Chunk, opts: Options, params_name: str | None) -> dict[str, Any]:
    prog = spec if isinstance(spec, Program) else program_for(spec)
    dec = decode(chunk, param_names(prog), params_name or "<rows>")
    n = chunk.count
    out = _Columns(n, opts.samples > 0)
    out.row[:] = np.arange(chunk.first, chunk.first + n)
    out.ids = dec.ids
    out.error = list(dec.errors)
    settings = Settings(float(opts.budget), float(opts.tolerance), opts.stop, float(opts.threshold))
    groups: dict[int, tuple[QueryPlan, list[int]]] = {}
    for k, r in enumerate(dec.rows):
        if r is None:
            continue
        try:
            qp = prog.compiled(r, params_name)
        except D.CompileError as e:
            out.error[k] = _message(e, prog)
            continue
        if dec.strict[k] and not _alone_ok(prog, qp, r, k, params_name, out):
            continue
        groups.setdefault(id(qp), (qp, []))[1].append(k)
    for qp, idx in groups.values():
        info = _risk_info(qp)
        for start in range(0, len(idx), qp.batch_chunk):
            _score_group(prog, qp, info, dec.rows, idx[start:start + qp.batch_chunk], settings, opts, params_name,
                         out)
    return out.as_dict(opts.threshold)


def _alone_ok(prog: Program, qp: QueryPlan, r: dict[str, Any], k: int, params_name: str | None,
              out: _Columns) -> bool:
    try:
        qp.evaluate(r, params_name, prog.source)
    except D.CompileError as e:
        out.error[k] = _message(e, prog, qp)
        return False
    return True


def _score_group(prog: Program, qp: QueryPlan, info: _RiskInfo, rows: list[Any], idx: list[int], settings: Settings,
                 opts: Options, params_name: str | None, out: _Columns) -> None:
    if len(idx) == 1:
        k = idx[0]
        try:
            vals = qp.evaluate(rows[k], params_name, prog.source)[None]
        except D.CompileError as e:
            out.error[k] = _message(e, prog, qp)
            return
    else:
        try:
            vals = qp.evaluate_batch([rows[k] for k in idx], idx, prog.source)
        except D.CompileError:
            half = len(idx) // 2
            _score_group(prog, qp, info, rows, idx[:half], settings, opts, params_name, out)
            _score_group(prog, qp, info, rows, idx[half:], settings, opts, params_name, out)
            return
    b = qp.bound_batch(vals, settings)
    ii = np.asarray(idx)
    out.lower[ii], out.upper[ii] = b.lower, b.upper
    notes = "; ".join(b.notes) if b.notes else None
    for k in idx:
        out.method[k] = b.method
        out.notes[k] = notes
    if info.line.size and b.conjunct_fail.shape[1] == info.line.size:
        cf = np.nan_to_num(b.conjunct_fail, nan=-1.0)
        top = np.argmax(cf, axis=1)
        q = cf[np.arange(len(idx)), top]
        has = q > 0
        out.risk_line[ii] = np.where(has, info.line[top], -1)
        out.risk_index[ii] = np.where(has, info.index[top], -1)
        out.risk_fail[ii] = np.where(has, q, np.nan)
        for j, k in enumerate(idx):
            if has[j]:
                out.risk_context[k] = info.context[top[j]]
    if opts.samples > 0:
        for j, k in enumerate(idx):
            s = qp.sample(vals[j], opts.samples, opts.seed + int(out.row[k]), opts.confidence)
            out.sample_estimate[k], out.sample_low[k], out.sample_high[k] = s.estimate, s.ci_low, s.ci_high


@dataclass
class _RiskInfo:
    line: np.ndarray
    index: np.ndarray
    context: list[str | None]


_RISK: dict[int, tuple[QueryPlan, _RiskInfo]] = {}


def _risk_info(qp: QueryPlan) -> _RiskInfo:
    """Per conjunct of the plan: its line, its innermost loop index (-1 outside loops) and its loop context."""
    got = _RISK.get(id(qp))
    if got is not None and got[0] is qp:
        return got[1]
    if qp.plan.negated or not qp.plan.conjuncts:
        info = _RiskInfo(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), [])
    else:
        nodes = [qp.ir.nodes[c[1]] for c in qp.plan.conjuncts]
        ctxs = [qp.ir.contexts[n.ctx] for n in nodes]
        info = _RiskInfo(np.array([n.span.line for n in nodes], dtype=np.int64),
                         np.array([int(c[-1][1]) if c else -1 for c in ctxs], dtype=np.int64),
                         [qp.ir.context_text(n.ctx) or None for n in nodes])
    if len(_RISK) > 64:
        _RISK.clear()
    _RISK[id(qp)] = (qp, info)
    return info


def _message(e: D.CompileError, prog: Program, qp: QueryPlan | None = None) -> str:
    """A row's error, rendered as ``pspc query`` prints it (located in the program)."""
    from ..api import _in_program

    e.source = e.source or prog.source
    if qp is not None:
        e = _in_program(e, qp.ir, prog.source)
    return e.render().rstrip()


class _Columns:
    def __init__(self, n: int, sampling: bool) -> None:
        self.row = np.zeros(n, dtype=np.int64)
        self.ids: list[str | None] = [None] * n
        self.lower = np.full(n, np.nan)
        self.upper = np.full(n, np.nan)
        self.method: list[str | None] = [None] * n
        self.risk_line = np.full(n, -1, dtype=np.int64)
        self.risk_index = np.full(n, -1, dtype=np.int64)
        self.risk_context: list[str | None] = [None] * n
        self.risk_fail = np.full(n, np.nan)
        self.notes: list[str | None] = [None] * n
        self.error: list[str | None] = [None] * n
        self.sampling = sampling
        self.sample_estimate = np.full(n, np.nan)
        self.sample_low = np.full(n, np.nan)
        self.sample_high = np.full(n, np.nan)

    def as_dict(self, threshold: float) -> dict[str, Any]:
        bad = np.array([e is not None for e in self.error], dtype=bool)
        verdict = np.where(self.lower >= threshold, "safe", np.where(self.upper < threshold, "unsafe", "undecided"))
        d: dict[str, Any] = {
            "row": self.row, "id": self.ids,
            "lower_bound": self.lower, "upper_bound": self.upper,
            "verdict": [None if b else str(v) for b, v in zip(bad, verdict)],
            "method": self.method,
            "risk_line": self.risk_line, "risk_index": self.risk_index, "risk_context": self.risk_context,
            "risk_fail": self.risk_fail, "notes": self.notes, "error": self.error,
        }
        if self.sampling:
            d.update(sample_estimate=self.sample_estimate, sample_low=self.sample_low, sample_high=self.sample_high)
        return d


def load_spec(program: str | Program, entry: str | None, max_unroll: int) -> ProgramSpec:
    """The ProgramSpec of a path, program text or loaded Program (a compiled graph cannot be shipped)."""
    prog = program if isinstance(program, Program) else load(program, entry=entry, max_unroll=max_unroll)
    if prog.source is None:
        raise D.CompileError([D.input_error(prog.name, D.batch_needs_source())], None)
    return ProgramSpec(prog.source.text, prog.source.name, prog.entry, prog.max_unroll)
