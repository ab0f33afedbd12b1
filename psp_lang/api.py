"""The Python API for planners: load a program once, query it many times.

    prog = psp_lang.load("avoid_obstacle.psp")
    r = prog.query({"x": x, "Mu": mu, "Sigma": S}, threshold=0.95)
    r.lower_bound, r.upper_bound, r.verdict, r.explain()

A plan (unrolled IR, vectorised evaluator, bound templates, sampler) is built
once per input shape and cached; later queries with that shape only evaluate.
"""

from __future__ import annotations

import itertools
import math
import operator
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Generic, TypeVar, overload

import numpy as np

from . import diagnostics as D
from . import driver
from .driver import DEFAULT_MAX_UNROLL
from .inference.bounds import BoundResult, Settings
from .inference.params import locate_values
from .inference.query import QueryPlan
from .inference.sampling import SamplingResult
from .ir.factor_graph import read_graph
from .ir.program import IRProgram
from .limits import DEFAULT_BUDGET, DEFAULT_TOLERANCE, MAX_SAMPLES
from .source import NO_SPAN, SourceFile

_T = TypeVar("_T")
MAX_CACHED_SHAPES = 16  # plans kept per Program (least recently used dropped first)
SCHEMA_VERSION = 1  # of QueryResult.to_json (psp_lang/ir/query_result.schema.json); bumped on incompatible changes


class QueryArgumentError(D.CompileError, ValueError):
    """A query argument out of range (a ValueError, and a CompileError so the CLI exits 2)."""


class QueryTypeError(D.CompileError, TypeError):
    """A query argument of the wrong type (a TypeError, and a CompileError so the CLI exits 2)."""


def _arg_problem(name: str, expected: str, got: object, *, type_error: bool = False) -> D.CompileError:
    msg = D.bad_query_argument(name, expected, got)
    cls = QueryTypeError if type_error else QueryArgumentError
    return cls([D.input_error("pspc query", msg)], None)


def _is_int(v: object) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))


def _is_real(v: object) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


def check_query_args(threshold: object, samples: object = 0, seed: object = None, confidence: object = 0.99) -> None:
    """The query arguments a user passes: a located, clear error for each one out of range."""
    if not _is_real(threshold):
        raise _arg_problem("threshold", D.expect_probability(), threshold, type_error=True)
    if not (math.isfinite(float(threshold)) and 0.0 <= float(threshold) <= 1.0):  # type: ignore[arg-type]
        raise _arg_problem("threshold", D.expect_probability(), threshold)
    if not _is_int(samples):
        raise _arg_problem("samples", D.expect_sample_count(MAX_SAMPLES), samples, type_error=True)
    if not 0 <= int(samples) <= MAX_SAMPLES:  # type: ignore[call-overload]
        raise _arg_problem("samples", D.expect_sample_count(MAX_SAMPLES), samples)
    if seed is not None and not _is_int(seed):
        raise _arg_problem("seed", D.expect_seed(), seed, type_error=True)
    if seed is not None and int(seed) < 0:  # type: ignore[call-overload]
        raise _arg_problem("seed", D.expect_nonnegative_seed(), seed)
    if not _is_real(confidence):
        raise _arg_problem("confidence", D.expect_open_probability(), confidence, type_error=True)
    if not (math.isfinite(float(confidence)) and 0.0 < float(confidence) < 1.0):  # type: ignore[arg-type]
        raise _arg_problem("confidence", D.expect_open_probability(), confidence)


STOPS = ("width", "verdict")


def check_refine_args(budget: object, tolerance: object, stop: object) -> None:
    """The refinement arguments: a budget in seconds > 0, a tolerance in [0, 1], a stop rule."""
    if not _is_real(budget):
        raise _arg_problem("budget", D.expect_budget(), budget, type_error=True)
    if not (math.isfinite(float(budget)) and float(budget) > 0.0):  # type: ignore[arg-type]
        raise _arg_problem("budget", D.expect_budget(), budget)
    if not _is_real(tolerance):
        raise _arg_problem("tolerance", D.expect_probability(), tolerance, type_error=True)
    if not (math.isfinite(float(tolerance)) and 0.0 <= float(tolerance) <= 1.0):  # type: ignore[arg-type]
        raise _arg_problem("tolerance", D.expect_probability(), tolerance)
    if stop not in STOPS:
        raise _arg_problem("stop", D.expect_one_of(STOPS), stop, type_error=not isinstance(stop, str))


def _plain_args(threshold: object, samples: object, seed: object, confidence: object, budget: object,
                tolerance: object, stop: object) -> bool:
    """True when the arguments are plain Python numbers inside their ranges (the defaults' kind): a subset
    of what check_query_args and check_refine_args accept (floats and ints by exact type, so no bool; the
    chained comparisons are False on NaN and exclude infinities), so a query can skip them."""
    return (type(threshold) is float and 0.0 <= threshold <= 1.0  # type: ignore[operator]
            and type(samples) is int and 0 <= samples <= MAX_SAMPLES  # type: ignore[operator]
            and seed is None and type(confidence) is float and 0.0 < confidence < 1.0  # type: ignore[operator]
            and type(budget) is float and 0.0 < budget < math.inf  # type: ignore[operator]
            and type(tolerance) is float and 0.0 <= tolerance <= 1.0  # type: ignore[operator]
            and type(stop) is str and stop in STOPS)


def _int_text(v: int) -> str:
    return str(v) if v.bit_length() <= 256 else f"with {v.bit_length()} bits"


def _check_params_arg(params: object, what: str = "params") -> None:
    if not isinstance(params, dict):
        raise _arg_problem(what, D.expect_params_dict(), params, type_error=True)
    bad = next((k for k in params if not isinstance(k, str)), None)
    if bad is not None:
        raise _arg_problem(D.keys_of(what), D.expect_param_names(), bad, type_error=True)


@dataclass
class Risk:
    """One conjunct of the safety condition with a high bound on its failure probability (for explain)."""

    line: int
    col: int
    label: str
    context: str
    fail_upper: float
    loop: dict[str, int] = field(default_factory=dict)  # the loop indices of the step, e.g. {"i": 14}

    def __str__(self) -> str:
        name = f" `{self.label}`" if self.label else ""
        ctx = f", {self.context}" if self.context else ""
        return f"line {self.line}{name}{ctx}: Pr(fail) <= {self.fail_upper:.3g}"


@dataclass
class Component:
    """One independent part of the safety condition (conjuncts sharing draws): its method and interval."""

    line: int
    col: int
    label: str
    context: str
    conjuncts: int
    method: str
    lower_bound: float
    upper_bound: float
    loop: dict[str, int] = field(default_factory=dict)  # the loop indices of its first conjunct

    def __str__(self) -> str:
        name = f" `{self.label}`" if self.label else ""
        ctx = f", {self.context}" if self.context else ""
        more = f" and {self.conjuncts - 1} more" if self.conjuncts > 1 else ""
        return (f"line {self.line}{name}{ctx}{more}: [{prob_text(self.lower_bound)}, "
                f"{prob_text(self.upper_bound)}] by {self.method}")


def prob_text(p: float) -> str:
    """A probability for people: near 1 as `1 - q`, so small failure probabilities stay visible."""
    if 0.999999 < p < 1.0:
        return f"1 - {1.0 - p:.3g}"
    return f"{p:.6g}"


class _Lazy(Generic[_T]):
    """A dataclass field computed on first read: set it to a function of no arguments (or to its value)."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.slot = "_lazy_" + name

    @overload
    def __get__(self, obj: None, owner: type | None = None) -> tuple[()]: ...

    @overload
    def __get__(self, obj: object, owner: type | None = None) -> list[_T]: ...

    def __get__(self, obj: object | None, owner: type | None = None) -> list[_T] | tuple[()]:
        if obj is None:
            return ()  # the field's default (empty)
        v = obj.__dict__[self.slot]
        if callable(v):
            v = obj.__dict__[self.slot] = v()
        return v  # type: ignore[no-any-return]

    def __set__(self, obj: object, value: list[_T] | tuple[()] | Callable[[], list[_T]]) -> None:
        obj.__dict__[self.slot] = list(value) if isinstance(value, tuple) else value


@dataclass
class QueryResult:
    """The answer to one query: the certified interval, its verdict, the sampling check, notes and timings."""

    lower_bound: float
    upper_bound: float
    threshold: float
    verdict: str
    method: str
    notes: list[str]
    sampling: SamplingResult | None
    timings: dict[str, float]
    risks: _Lazy[Risk] = _Lazy()  # the riskiest conjuncts (built on first read)
    fail_upper: float = 0.0
    disagreement: bool = False
    components: _Lazy[Component] = _Lazy()  # the widest independent parts, widest first (built on first read)
    program: str = ""  # the program's file name (or ``<string>``)

    def __getstate__(self) -> dict[str, Any]:
        """For pickling and copying: the lazy fields built first (a closure does not pickle)."""
        _ = self.risks, self.components
        return self.__dict__

    def interval_text(self) -> str:
        """The interval for people: near 1, as 1 - (failure probability), so no digits are hidden."""
        return f"[{prob_text(self.lower_bound)}, {prob_text(self.upper_bound)}]"

    def explain(self, top: int = 5) -> str:
        """The interval, the riskiest `top` conjuncts and the notes, as lines of text."""
        lines = [f"Pr(safe) in {self.interval_text()} ({self.method})"]
        for r in self.risks[:top]:
            lines.append("  " + str(r))
        lines.extend("  part " + str(c) for c in self.components[:top])
        lines.extend("  note: " + n for n in self.notes)
        return "\n".join(lines)

    def to_json(self) -> dict[str, Any]:
        """The result as a JSON-ready dict (the `pspc query --json` output)."""
        return {
            "schema_version": SCHEMA_VERSION, "program": self.program,
            "lower_bound": self.lower_bound, "upper_bound": self.upper_bound, "fail_upper": self.fail_upper,
            "threshold": self.threshold, "verdict": self.verdict, "method": self.method, "notes": self.notes,
            "sampling": self.sampling.to_json() if self.sampling else
            {"estimate": None, "ci_low": None, "ci_high": None, "samples": 0, "confidence": None, "seed": None,
             "seconds": 0.0},
            "disagreement": self.disagreement,
            "timings": {k: round(v, 6) for k, v in self.timings.items()},
            "components": [{"line": c.line, "col": c.col, "label": c.label, "context": c.context,
                            "conjuncts": c.conjuncts, "method": c.method, "lower_bound": c.lower_bound,
                            "upper_bound": c.upper_bound, "loop": dict(c.loop)} for c in self.components],
            "risks": [{"line": r.line, "col": r.col, "label": r.label, "context": r.context,
                       "fail_upper": r.fail_upper, "loop": dict(r.loop)} for r in self.risks],
        }


class Program:
    """A loaded program: source (compiled per shape on demand) or a compiled factor graph (one shape)."""

    def __init__(self, source: SourceFile | None, ir: IRProgram | None = None, *, entry: str | None = None,
                 max_unroll: int = DEFAULT_MAX_UNROLL) -> None:
        self.source = source
        self.entry = entry
        self.max_unroll = max_unroll
        self._cache: OrderedDict[Any, QueryPlan] = OrderedDict()
        self._fixed = QueryPlan(ir) if ir is not None else None
        self._fn = None
        if source is not None:
            ast = driver.compile(source, stop_after="ast").raise_errors().ast
            assert ast is not None
            self._fn = driver.entry_function(ast, entry)
            if entry is not None and self._fn is None:
                fns = ast.functions
                span = fns[-1].name_span if fns else NO_SPAN
                raise D.CompileError([D.entry_not_found(span, entry, [f.name for f in fns])], source)
        if ir is not None and entry is not None and entry != ir.entry:
            raise D.CompileError([D.graph_entry_mismatch(ir.source_name, ir.entry, entry)], None)

    @property
    def name(self) -> str:
        """The program's file name (or ``<string>``)."""
        return self.source.name if self.source else (self._fixed.ir.source_name if self._fixed else "<program>")

    def _shape_key(self, params: dict[str, Any]) -> tuple[Any, ...] | None:
        if self._fn is None:
            return None  # no function: compiling reports why
        key = []
        for p in self._fn.params:
            v = params.get(p.name)
            if p.type.dims is None:
                key.append((p.name, v if p.type.base == "int" else None))
            else:
                key.append((p.name, _quick_shape(v) if v is not None else None))
        return tuple(key)

    def _batch_keys(self, params_list: list[dict[str, Any]] | tuple[dict[str, Any], ...]) -> list[Any]:
        """Per candidate, a key that is equal exactly where ``_shape_key`` is (the grouping of query_batch),
        computed a parameter at a time: an attribute read per candidate, not a Python call."""
        if self._fixed is not None or self._fn is None:
            return [()] * len(params_list)
        cols = []
        for p in self._fn.params:
            column = [c.get(p.name) for c in params_list]
            if p.type.dims is None:
                cols.append(column if p.type.base == "int" else [None] * len(column))
            elif set(map(type, column)) <= {np.ndarray}:
                cols.append(list(map(_SHAPE, column)))
            else:
                cols.append([_quick_shape(v) if v is not None else None for v in column])
        return list(zip(*cols)) if cols else [()] * len(params_list)

    def compiled(self, params: dict[str, Any], params_name: str | None = None) -> QueryPlan:
        """The query plan for the shape of ``params`` (compiled on first use, then cached)."""
        if self._fixed is not None:
            return self._fixed
        assert self.source is not None
        try:
            key = self._shape_key(params)
            hash(key)
        except (TypeError, ValueError):
            key = None
        if self._fn is not None:
            big = [p for p in self._fn.params if p.type.dims is None and p.type.base == "int"
                   and isinstance(params.get(p.name), (int, np.integer))
                   and not -(2**63) <= int(params[p.name]) < 2**63]  # type: ignore[call-overload]
            if big:
                raise locate_values(D.CompileError(
                    [D.param_error(p.name_span, p.name, D.params_number_range(_int_text(int(params[p.name]))),
                                   params_name) for p in big], self.source), params)
        got = self._cache.get(key) if key is not None else None
        if got is not None:
            self._cache.move_to_end(key)
            return got
        got = driver.compile(self.source, entry=self.entry, params=params, params_name=params_name,
                             max_unroll=self.max_unroll).query_plan  # its errors point into the params file
        if key is not None:
            self._cache[key] = got
            while len(self._cache) > MAX_CACHED_SHAPES:
                self._cache.popitem(last=False)
        return got

    def query(self, params: dict[str, Any], *, threshold: float = 0.95, samples: int = 0, seed: int | None = None,
              confidence: float = 0.99, explain: bool = True, params_name: str | None = None,
              progress: bool = False, budget: float = DEFAULT_BUDGET, tolerance: float = DEFAULT_TOLERANCE,
              stop: str = "width") -> QueryResult:
        """Bound Pr(the program returns True) for one parameter set; ``samples > 0`` adds a Monte Carlo check.

        The bound is refined (where its methods can) until ``upper - lower <= tolerance``, or with
        ``stop="verdict"`` until the verdict at ``threshold`` is decided, or until ``budget`` seconds are spent.
        """
        t0 = time.perf_counter()
        _check_params_arg(params)
        if not _plain_args(threshold, samples, seed, confidence, budget, tolerance, stop):
            check_query_args(threshold, samples, seed, confidence)
            check_refine_args(budget, tolerance, stop)
        settings = Settings(float(budget), float(tolerance), stop, float(threshold))
        if params_name is None:
            params_name = getattr(params, "file", None)
        qp = self.compiled(params, params_name)
        t1 = time.perf_counter()
        try:
            vals = qp.evaluate(params, params_name, self.source)
        except D.CompileError as e:
            e.source = e.source or self.source
            raise _in_program(locate_values(e, params), qp.ir, self.source) from None
        t2 = time.perf_counter()
        b = qp.bound(vals, settings)
        t3 = time.perf_counter()
        sampling = qp.sample(vals, samples, seed, confidence, progress) if samples > 0 else None
        t4 = time.perf_counter()
        r = _result(qp, b, threshold, sampling, {"compile": t1 - t0, "evaluate": t2 - t1, "bound": t3 - t2,
                                                 "sampling": t4 - t3, "total": t4 - t0}, explain)
        r.program = self.name
        return r

    def query_batch(self, params_list: list[dict[str, Any]], *, threshold: float = 0.95,
                    budget: float = DEFAULT_BUDGET, tolerance: float = DEFAULT_TOLERANCE,
                    stop: str = "width") -> BatchResult:
        """Score many candidates (e.g. RRT* edges) in one vectorised call per input shape.

        Returns arrays: ``lower_bound``, ``upper_bound``, ``verdict``; ``result[k]`` is candidate k's
        QueryResult. Pass numpy arrays for the fastest path. ``budget`` (seconds, for the whole call),
        ``tolerance`` and ``stop`` as for ``query``.
        """
        t0 = time.perf_counter()
        check_query_args(threshold)
        check_refine_args(budget, tolerance, stop)
        deadline = t0 + float(budget)
        if not isinstance(params_list, (list, tuple)):
            raise _arg_problem("params_list", D.expect_params_list(), params_list, type_error=True)
        if not (set(map(type, params_list)) <= {dict}
                and set(map(type, itertools.chain.from_iterable(params_list))) <= {str}):
            for k, params in enumerate(params_list):  # something is off: find the first and say what
                _check_params_arg(params, f"candidate {k}")
        n = len(params_list)
        lower = np.zeros(n)
        upper = np.zeros(n)
        methods: list[str] = [""] * n
        notes: list[list[str]] = [[] for _ in range(n)]
        risk_rows: list[tuple[QueryPlan, np.ndarray] | None] = [None] * n
        groups: dict[int, tuple[QueryPlan, list[int]]] = {}
        by_key: dict[Any, list[int]] = {}  # candidates of one shape key share a plan: compiled once per key
        for k, key in enumerate(self._batch_keys(params_list)):
            try:
                hash(key)
            except (TypeError, ValueError):
                key = ("candidate", k)  # unhashable: on its own
            by_key.setdefault(key, []).append(k)
        for idx in by_key.values():
            try:
                qp = self.compiled(params_list[idx[0]])
            except D.CompileError as e:
                raise _in_candidate(e, [idx[0]]) from None
            groups.setdefault(id(qp), (qp, []))[1].extend(idx)
        for _, grouped in groups.values():
            grouped.sort()
        for qp, all_idx in groups.values():
            step = qp.batch_chunk
            for start in range(0, len(all_idx), step):
                idx = all_idx[start:start + step]
                try:
                    vals = qp.evaluate_batch([params_list[k] for k in idx], idx, self.source)
                except D.CompileError as e:
                    e.source = e.source or self.source
                    raise _in_candidate(_in_program(e, qp.ir, self.source), idx) from None
                b = qp.bound_batch(vals, Settings(float(budget), float(tolerance), stop, float(threshold), deadline))
                lower[idx], upper[idx] = b.lower, b.upper
                fail = b.conjunct_fail
                for row, k in enumerate(idx):
                    methods[k] = b.method
                    notes[k] = b.notes
                    risk_rows[k] = (qp, fail[row])
        return BatchResult(lower, upper, threshold, methods, notes, time.perf_counter() - t0, risk_rows, self.name)


_SHAPE = operator.attrgetter("shape")


def _quick_shape(v: object) -> tuple[int, ...]:
    """The shape a cache key needs, read along the first elements only (np.shape would convert a JSON list
    whole): a ragged list gets a key too, and binding its values then says it is ragged."""
    if isinstance(v, np.ndarray):
        return v.shape
    shape = []
    while isinstance(v, (list, tuple)):
        shape.append(len(v))
        if not v:
            break
        v = v[0]
    return tuple(shape)


def _in_candidate(e: D.CompileError, idx: list[int]) -> D.CompileError:
    """Name the batch candidate an error is about in ``str(e)`` and ``e.candidate`` (and in each
    diagnostic's notes): the candidate whose note the error carries, else the only one it can be."""
    notes = {D.in_candidate(k): k for k in idx}
    found = next((notes[n] for d in e.diagnostics for n in d.notes if n in notes), None)
    k = found if found is not None else (idx[0] if len(idx) == 1 else None)
    if k is None:
        return e
    if found is None:
        e.diagnostics = [D.Diagnostic(d.code, d.severity, d.span, d.message, d.notes + (D.in_candidate(k),),
                                      d.help, d.file) for d in e.diagnostics]
    e.candidate = k  # type: ignore[attr-defined]
    e.args = (D.candidate_error(k, str(e.args[0]) if e.args else ""),)
    return e


def _in_program(e: D.CompileError, ir: IRProgram, source: SourceFile | None) -> D.CompileError:
    """Without the source text (a compiled graph), name the program's file and line in each message."""
    if source is None:
        e.diagnostics = [d if d.file is not None else
                         D.Diagnostic(d.code, d.severity, d.span, d.message, d.notes, d.help,
                                      f"{ir.source_name}:{d.span.line}:{d.span.col}")
                         for d in e.diagnostics]
    return e


@dataclass
class BatchResult:
    """The scores of many candidates: arrays, plus per-candidate QueryResults by index."""

    lower_bound: np.ndarray
    upper_bound: np.ndarray
    threshold: float
    methods: list[str]
    notes: list[list[str]]
    seconds: float
    risk_rows: list[tuple[QueryPlan, np.ndarray] | None] = field(default_factory=list, repr=False)
    program: str = ""

    @property
    def verdict(self) -> np.ndarray:
        """Per candidate: "safe", "unsafe" or "undecided" against the threshold."""
        return np.where(self.lower_bound >= self.threshold, "safe",
                        np.where(self.upper_bound < self.threshold, "unsafe", "undecided"))

    @property
    def safe(self) -> np.ndarray:
        """Per candidate: whether the certified lower bound reaches the threshold."""
        return self.lower_bound >= self.threshold

    def __len__(self) -> int:
        return len(self.lower_bound)

    def __getitem__(self, k: int) -> QueryResult:
        """Candidate k's QueryResult, with its riskiest steps as ``query`` gives them (no sampling check)."""
        if not _is_int(k):
            raise _arg_problem("k", D.expect_candidate_index(len(self)), k, type_error=True)
        k = int(k)
        if not -len(self) <= k < len(self):
            raise IndexError(D.candidate_out_of_range(k, len(self)))
        k %= len(self)
        lo, hi = float(self.lower_bound[k]), float(self.upper_bound[k])
        row = self.risk_rows[k] if k < len(self.risk_rows) else None
        risks = _risks(row[0], row[1]) if row is not None else []
        return QueryResult(lo, hi, self.threshold, str(self.verdict[k]), self.methods[k], self.notes[k], None,
                           {"total": self.seconds / max(1, len(self))}, risks, 1.0 - lo,
                           program=self.program)

    def __iter__(self):  # type: ignore[no-untyped-def]
        return (self[k] for k in range(len(self)))


def _risks(comp: QueryPlan, conjunct_fail: np.ndarray, top: int = 10) -> list[Risk]:
    """The ``top`` conjuncts with the highest bound on their failure probability, highest first."""
    risks: list[Risk] = []
    if len(comp.plan.conjuncts) == 0 or comp.plan.negated:
        return risks
    order = np.argsort(-np.nan_to_num(conjunct_fail, nan=-1.0))[:top]
    for i in order:
        q = float(conjunct_fail[i])
        if not np.isfinite(q) or q <= 0:
            continue
        n = comp.ir.nodes[comp.plan.conjuncts[i][1]]
        risks.append(Risk(n.span.line, n.span.col, n.label, comp.ir.context_text(n.ctx), q,
                          dict(comp.ir.contexts[n.ctx])))
    return risks


def _result(comp: QueryPlan, b: BoundResult, threshold: float, sampling: SamplingResult | None,
            timings: dict[str, float], explain: bool) -> QueryResult:
    if b.lower >= threshold:
        verdict = "safe"
    elif b.upper < threshold:
        verdict = "unsafe"
    else:
        verdict = "undecided"
    risks: list[Risk] | Callable[[], list[Risk]] = (lambda: _risks(comp, b.risk_fail())) if explain else []
    disagree = False
    notes = list(b.notes) + (sampling.notes if sampling is not None else [])
    if sampling is not None and sampling.samples > 0:
        # the sampler's alarm interval (1 - 1e-9, invalid runs counted as either outcome): a correct bound
        # falls outside it by chance with probability at most 1e-9, so an alarm is a real disagreement
        disagree = sampling.alarm_high < b.lower - 1e-9 or sampling.alarm_low > b.upper + 1e-9
        if disagree:
            notes.append(D.sampling_disagreement(sampling.alarm_confidence))
    return QueryResult(b.lower, b.upper, threshold, verdict, b.method, notes, sampling, timings, risks,
                       b.fail_upper, disagree, lambda: _components(comp, b))


def _components(comp: QueryPlan, b: BoundResult) -> list[Component]:
    """The widest independent parts of one query's answer, widest first."""
    parts = []
    for pt in b.widest():
        n = comp.ir.nodes[pt.node]
        parts.append(Component(n.span.line, n.span.col, n.label, comp.ir.context_text(n.ctx), pt.conjuncts,
                               pt.method, pt.lower, pt.upper, dict(comp.ir.contexts[n.ctx])))
    return parts


def load(path_or_source: str | Path | None = None, *, source: str | None = None, entry: str | None = None,
         max_unroll: int = DEFAULT_MAX_UNROLL) -> Program:
    """Load a .psp file, a compiled graph (.json from `pspc compile`), or program text.

    A ``Path`` is always a file. A string is a file unless it holds program text (a function has braces, so
    a string without ``{`` is a path: a typo in a file name says the file cannot be read, not that its name
    does not parse). ``source="..."`` passes program text explicitly."""
    if source is not None:
        if path_or_source is not None:
            raise _arg_problem("path_or_source", D.load_one_of_path_or_source(), path_or_source, type_error=True)
        if not isinstance(source, str):
            raise _arg_problem("source", D.load_source_expected(), source, type_error=True)
        return Program(SourceFile("<string>", source), entry=entry, max_unroll=max_unroll)
    if not isinstance(path_or_source, (str, Path)):
        raise _arg_problem("path_or_source", D.load_argument_expected(), path_or_source, type_error=True)
    text = str(path_or_source)
    is_path = isinstance(path_or_source, Path) or (text.strip() != "" and "{" not in text
                                                   and "\n" not in text and len(text) < 4096)
    p = Path(text) if is_path else None
    if p is not None and p.suffix == ".json":  # a missing file is a read error, not program text
        ir = read_graph(str(p), max_unroll)
        if entry is not None and entry != ir.entry:
            raise D.CompileError([D.graph_entry_mismatch(str(p), ir.entry, entry)], None)
        return Program(None, ir, entry=entry)
    if p is not None:
        return Program(driver.read_source(p), entry=entry, max_unroll=max_unroll)
    return Program(SourceFile("<string>", text), entry=entry, max_unroll=max_unroll)
