"""The interface every certified bound method of a component implements, and what a method is given.

A component is a group of the top-level conjuncts that shares draws with no other group (``bounds``
multiplies the components' bounds). A method module exposes a builder: ``build(ctx, comp)`` returns a
``ComponentMethod`` when the method can take that component (None when it cannot). Builders are tried
in the order of ``bounds.BUILDERS`` before the built-in kinds (whole templates, grid, planar, chain).

A method's ``bounds(vals, notes, level)`` returns two arrays over the batch: a lower bound on
Pr(component true) and a lower bound on Pr(component false). Both must be sound for every row; a row
the method cannot bound gets (0, 0) and a note saying why. ``level`` runs from 0 (the cheapest) to
``levels - 1`` (the finest); the orchestrator refines the widest component to the next level while
the budget and the tolerance allow, so a finer level must never be looser than a coarser one by more
than rounding.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from .formula import Formula
from .plan import Plan

Bounds = tuple[np.ndarray, np.ndarray]  # (p_lo, q_lo) over the batch


class FormulaBounds(Protocol):
    """Bounds of a fixed list of formulas, vectorised over the batch (see ``Context.formula_bounds``)."""

    def bounds(self, plan: Plan, vals: np.ndarray, notes: set[str]) -> Bounds:
        """(B, len(formulas)) arrays of lower bounds on Pr(formula true) and Pr(formula false)."""
        ...


@dataclass(frozen=True)
class Component:
    """One independent component: its conjunct indices, their formula, and the IR nodes they came from."""

    index: int
    members: tuple[int, ...]  # indices into plan.conjuncts
    formula: Formula  # the conjunction of the members (the member itself for one)
    nodes: tuple[int, ...]  # the IR node of each member (for a negated plan: the disjunct it negates)
    negated: bool  # the plan is negated (the program is an OR): each member is NOT its IR node


#: a whole plan's bounds: value tables (B, size) in, (lower, upper, notes) on Pr(its formula) out
PlanBounds = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, list[str]]]


@dataclass(frozen=True)
class Context:
    """What a builder may use: the plan; a way to bound any formulas of it with the built-in template
    evaluator (exact on one scalar or two Gaussian directions, independent products, Frechet otherwise),
    vectorised over the formulas and the batch; and the orchestrator itself for another plan (a
    ``formula_only`` sub-plan: no method of BUILDERS takes its components), built once."""

    plan: Plan
    formula_bounds: Callable[[list[Formula]], FormulaBounds]
    plan_bounds: Callable[[Plan], PlanBounds]


class ComponentMethod(Protocol):
    """A certified method bound to one component (see the module docstring)."""

    name: str  # as shown in `method`, e.g. "discrete"
    levels: int  # refinement levels available (1: nothing to refine)

    def bounds(self, vals: np.ndarray, notes: set[str], level: int) -> Bounds:
        """Lower bounds on Pr(component true) and on Pr(component false), one per row of vals."""
        ...


Builder = Callable[[Context, Component], "ComponentMethod | None"]


def tighten_with(p: np.ndarray, q: np.ndarray, rows: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
    """Where ``rows`` (a mask), raise the lower bounds p on Pr(true) and q on Pr(false), in place, to those a
    second bound gives: an interval [lo, hi] on Pr(true) (a non-finite end gives nothing). Each side keeps the
    better of two valid lower bounds, so the result is valid."""
    p[rows] = np.maximum(p[rows], np.where(np.isfinite(lo), np.clip(lo, 0.0, 1.0), 0.0))
    q[rows] = np.maximum(q[rows], np.where(np.isfinite(hi), np.clip(1.0 - hi, 0.0, 1.0), 0.0))
