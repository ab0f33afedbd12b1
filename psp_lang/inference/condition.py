"""Conditioning on Bernoulli draws: a component whose parts depend on each other only through a few shared
Bernoulli draws (a mode switch read in both branches, a sensor dropout read at every step) in, its bounds
out, as the weighted sum of the bounds of the component in each case of those draws.

Soundness. Let b_1..b_k be Bernoulli draws with deterministic probabilities p_j, read by the component's
formula F only as atoms (a bool never converts to a number, so no other atom depends on them). By the law
of total probability Pr(F) = sum over the 2^k cases c of w_c Pr(F_c), where w_c = prod_j p_j or 1 - p_j
and F_c is F with each b_j replaced by its value in c; the b_j are independent of every other draw, so
Pr(F_c) is a probability over the other draws alone. Each F_c is bounded by the engine's own methods (on a
sub-plan whose formula carries the case as deterministic inputs): lower_c <= Pr(F_c) <= upper_c. Hence
sum w_c lower_c <= Pr(F) <= sum w_c upper_c. The weights are computed in double arithmetic with relative
error at most (k + 1) eps, and the sum of 2^k terms adds at most 2^k eps relatively: the lower sums are
multiplied by 1 - (k + 2^k + 4) eps before use, which covers both.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .formula import And, AtomRef, DetRef, Formula, Kind, Not, Or, atom_set, junction, nnf, tree_size
from .methods import Bounds, Component, Context, PlanBounds
from .plan import Plan

MAX_CASE_DOUBLES = 4_000_000  # doubles the cases of one candidate hold at once (32 MB)
ROW_DOUBLES_PER_CONJUNCT = 1_000  # doubles the bound evaluation holds per conjunct and row (query.py's estimate)
ROW_DOUBLES_PER_NODE = 100  # ... and per formula node (an atom's moments, its exact measure's break points)
MAX_SHARED = 10  # Bernoulli draws conditioned on at most (1,024 cases)
EPS = 2.0**-53
MAX_TREE = 2_000_000  # formula nodes (expanded as a tree) of a component this method looks into


@dataclass
class Conditioned:
    """A component bounded case by case over its shared Bernoulli draws (see the module docstring)."""

    plan: Plan
    sub: PlanBounds  # the component with the shared draws as deterministic inputs (extra value columns)
    p_nodes: np.ndarray  # per shared draw: the det node of its probability
    cases: np.ndarray  # (2^k, k) 0/1: each case's values of the shared draws
    row_doubles: int  # doubles one candidate's cases hold at once (the batch chunking reads it)
    name: str = "conditioning"
    levels: int = 1

    def bounds(self, vals: np.ndarray, notes: set[str], level: int) -> Bounds:
        """Lower bounds on Pr(component true) and Pr(component false), one per row of vals."""
        B, n = vals.shape
        C, k = self.cases.shape
        sub_lo, sub_hi = np.empty(B * C), np.empty(B * C)
        step = max(1, MAX_CASE_DOUBLES // self.row_doubles)  # candidates per chunk: memory stays bounded
        for start in range(0, B, step):
            rows = vals[start:start + step]
            ext = np.empty((len(rows), C, n + k))
            ext[:, :, :n] = rows[:, None, :]
            ext[:, :, n:] = self.cases[None, :, :]
            lo, hi, sub_notes = self.sub(ext.reshape(-1, n + k))
            sub_lo[start * C:(start + len(rows)) * C], sub_hi[start * C:(start + len(rows)) * C] = lo, hi
            notes.update(sub_notes)
        p = np.clip(vals[:, self.p_nodes], 0.0, 1.0)  # (B, k); checked in [0, 1] before any bound
        w = np.prod(np.where(self.cases[None, :, :] == 1, p[:, None, :], 1.0 - p[:, None, :]), axis=2)  # (B, C)
        shrink = 1.0 - (k + C + 4) * EPS
        lower = np.sum(w * sub_lo.reshape(B, C), axis=1) * shrink
        fail = np.sum(w * (1.0 - sub_hi.reshape(B, C)), axis=1) * shrink
        bad = ~np.isfinite(lower) | ~np.isfinite(fail)
        return np.where(bad, 0.0, np.clip(lower, 0.0, 1.0)), np.where(bad, 0.0, np.clip(fail, 0.0, 1.0))


def build(ctx: Context, comp: Component) -> Conditioned | None:
    """A Conditioned method for a component whose parts share Bernoulli draws, else None."""
    plan = ctx.plan
    tree, dag = tree_size(comp.formula, MAX_TREE)
    if plan.formula_only or tree > MAX_TREE or tree > 2 * dag:
        return None  # a formula that only expands as a tree: not looked into (see bounds.MAX_SHARED_TREE)
    members = [plan.conjuncts[i][0] for i in comp.members]
    atoms = [atom_set(f) for f in members]
    if any(plan.atoms[a].kind == Kind.OPAQUE for s in atoms for a in s):
        return None  # no case makes an opaque atom measurable: the grid or [0, 1] decide those
    if all(plan.atoms[a].kind == Kind.BERN for s in atoms for a in s):
        return None  # only coins: exact elsewhere (or enumerated)
    shared = _shared_bernoullis(plan, members, atoms)
    # per candidate, each case holds a value table and the sub-plan's working arrays (bounds' estimate of
    # ROW_DOUBLES_PER_CONJUNCT doubles per conjunct): above MAX_CASE_DOUBLES, not conditioned
    per_case = plan.det.size + len(shared) + ROW_DOUBLES_PER_CONJUNCT * len(members) + ROW_DOUBLES_PER_NODE * tree
    if not shared or len(shared) > MAX_SHARED or (2 ** len(shared)) * per_case > MAX_CASE_DOUBLES:
        return None
    col = {a: plan.det.size + j for j, a in enumerate(shared)}
    conj = [(_substitute(f, col), node) for f, (node) in zip(members, comp.nodes)]
    top: Formula = conj[0][0] if len(conj) == 1 else And(tuple(f for f, _ in conj))
    sub_plan = replace(plan, formula=top, conjuncts=conj, negated=False, formula_only=True)
    sub = ctx.plan_bounds(sub_plan)
    k = len(shared)
    cases = ((np.arange(2**k)[:, None] >> np.arange(k)[None, :]) & 1).astype(float)
    p_nodes = np.array([plan.atoms[a].threshold for a in shared], dtype=np.int64)
    return Conditioned(plan, sub, p_nodes, cases, (2**k) * per_case)


def _shared_bernoullis(plan: Plan, members: list[Formula], atoms: list[set[int]]) -> list[int]:
    """The Bernoulli atoms that make parts of the component depend on each other: read by two conjuncts,
    or by two children of one and/or (where the engine would otherwise fall back to Frechet bounds)."""
    bern = {a for s in atoms for a in s if plan.atoms[a].kind == Kind.BERN}
    if not bern:
        return []
    shared: set[int] = set()
    seen: dict[int, int] = {}
    for i, s in enumerate(atoms):
        for a in s & bern:
            if a in seen and seen[a] != i:
                shared.add(a)
            seen.setdefault(a, i)
    coins: dict[int, frozenset[int]] = {}  # per sub-formula: the Bernoulli atoms under it (memoised)

    def under(g: Formula) -> frozenset[int]:
        got = coins.get(id(g))
        if got is None:
            match g:
                case AtomRef(i):
                    got = frozenset([i]) if i in bern else frozenset()
                case Not(child):
                    got = under(child)
                case And(children) | Or(children):
                    got = frozenset().union(*(under(c) for c in children))
                case _:
                    got = frozenset()
            coins[id(g)] = got
        return got

    visited: set[int] = set()
    stack = [nnf(f) for f in members]
    while stack:
        g = stack.pop()
        if id(g) in visited:
            continue
        visited.add(id(g))
        if isinstance(g, Not):
            stack.append(g.child)
        elif isinstance(g, (And, Or)):
            count: dict[int, int] = {}
            for c in g.children:
                for a in under(c):
                    count[a] = count.get(a, 0) + 1
            shared.update(a for a, n in count.items() if n > 1)
            stack.extend(g.children)
    return sorted(shared)


def _substitute(f: Formula, col: dict[int, int]) -> Formula:
    """f with each shared Bernoulli atom replaced by a read of its case column."""
    memo: dict[int, Formula] = {}

    def sub(g: Formula) -> Formula:
        got = memo.get(id(g))
        if got is not None:
            return got
        match g:
            case AtomRef(i):
                out: Formula = DetRef(col[i]) if i in col else g
            case Not(child):
                out = Not(sub(child))
            case And(children) | Or(children):
                out = junction(isinstance(g, And), [sub(c) for c in children])
            case _:
                out = g
        memo[id(g)] = out
        return out

    return sub(f)
