"""A query: an IR and parameter values in, a certified interval (and a sampling estimate) out.

``QueryPlan`` is everything built once per input shape: the query plan (``plan``), the bound plan
(``bounds``), the draw-argument checks (``draw_args``) and, on first use, the sampler. Its methods are the
query's steps, in order: ``evaluate`` (bind the values, run the deterministic nodes, check the draws'
arguments), ``bound``, ``sample``; ``*_batch`` forms score many candidates of one shape at once.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .._deep import run_deep
from .._gc import paused
from ..ir.program import IRProgram
from ..source import SourceFile
from . import draw_args
from .bounds import (
    BatchBounds,
    BoundPlan,
    BoundResult,
    Settings,
    build_bound_plan,
    compute_bounds,
    compute_bounds_batch,
)
from .formula import formula_depth
from .params import bind_batch, bind_values
from .plan import Plan, build_plan
from .sampling import Sampler, SamplingResult

SHALLOW_DEPTH = 150  # formulas nested deeper than this are bounded in a thread with a deep stack (_deep)
BATCH_BYTES = 256 * 2**20  # query_batch keeps each chunk's value tables and temporaries under this
_BATCH_TABLE_COPIES = 4  # the value table, its tiled templates and their temporaries (measured on examples/)
_BATCH_PER_CONJUNCT = 1000  # doubles per conjunct the bound evaluation holds per candidate (measured)


class QueryPlan:
    """Everything built once per input shape; see the module docstring."""

    def __init__(self, ir: IRProgram) -> None:
        self.ir = ir
        # the plan and its formulas are built by recursion as deep as the program's nesting after unrolling
        # (the plan allocates a few small acyclic objects per node: the cyclic collector would rescan them
        # again and again, about doubling the plan time at T = 10,000)
        with paused():
            self.plan: Plan = run_deep(lambda: build_plan(ir))
            self.bounds: BoundPlan = run_deep(lambda: build_bound_plan(self.plan))
            self.deep = formula_depth(self.plan.formula, SHALLOW_DEPTH) > SHALLOW_DEPTH  # queries recurse as deep
            self.draws = draw_args.draw_groups(ir, self.plan.det.zero)
            self.draw_quick = draw_args.QuickCheck.of(ir, self.draws)
        self._sampler: Sampler | None = None

    @property
    def sampler(self) -> Sampler:
        """The Monte Carlo sampler, built on first use."""
        if self._sampler is None:
            self._sampler = Sampler(self.ir)
        return self._sampler

    @property
    def batch_chunk(self) -> int:
        """How many candidates are scored at once, so a chunk stays under BATCH_BYTES."""
        methods = sum(int(getattr(m, "row_doubles", 0)) for m in self.bounds.methods.values())
        per = 8 * (_BATCH_TABLE_COPIES * self.plan.det.size
                   + _BATCH_PER_CONJUNCT * max(1, len(self.plan.conjuncts)) + methods)
        return max(1, BATCH_BYTES // per)

    def evaluate(self, params: dict[str, Any], params_name: str | None, source: SourceFile | None) -> np.ndarray:
        """The value table for one candidate: parameters checked and bound, deterministic nodes evaluated,
        the draws' arguments checked (a CompileError for anything invalid)."""
        vals = self.plan.det.run(bind_values(self.ir, params, params_name))
        if not self.draw_quick.ok(vals):
            draw_args.check(self.ir, self.draws, vals, source)
        return vals

    def evaluate_batch(self, candidates: Sequence[dict[str, Any]], numbers: list[int],
                       source: SourceFile | None) -> np.ndarray:
        """The value tables of many candidates, one row each (messages name candidate k as ``numbers[k]``)."""
        vals = self.plan.det.run_batch(bind_batch(self.ir, list(candidates), numbers), len(candidates))
        draw_args.check_batch(self.ir, self.draws, vals, source, numbers)
        return vals

    def bound(self, vals: np.ndarray, settings: Settings | None = None) -> BoundResult:
        """The certified interval for one value table (refined within settings' budget and tolerance)."""
        if self.deep:
            return run_deep(lambda: compute_bounds(self.bounds, vals, settings))
        return compute_bounds(self.bounds, vals, settings)

    def bound_batch(self, vals: np.ndarray, settings: Settings | None = None) -> BatchBounds:
        """The certified intervals for many value tables (one per row)."""
        if self.deep:
            return run_deep(lambda: compute_bounds_batch(self.bounds, vals, settings))
        return compute_bounds_batch(self.bounds, vals, settings)

    def sample(self, vals: np.ndarray, samples: int, seed: int | None, confidence: float,
               progress: bool = False) -> SamplingResult:
        """The Monte Carlo estimate for one value table."""
        return self.sampler.run(vals, samples, seed, confidence, progress)
