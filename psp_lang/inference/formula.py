"""The returned bool as a formula: atoms (comparisons of random values, Bernoulli draws) under and/or/not.

The data types every stage of the bound engine reads (``Formula``, ``Atom``), the normal form they work on
(``nnf``), and the constants the bound methods share (``SLACK``, the exact methods' size limits).
"""

from __future__ import annotations

import threading
from collections import defaultdict
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from enum import StrEnum

SLACK = 1e-13  # subtracted from every computed lower bound: covers quadrature and rounding error
EXACT_1D_MAX_ATOMS = 400  # atoms on one scalar variable measured exactly (the truth set's break points)
EXACT_2D_MAX_CELLS = 4096  # grid cells on two Gaussian directions measured exactly with the bivariate CDF
ORDER_OPS = ("lt", "le", "gt", "ge")  # the comparisons whose truth set on one variable is a half-line
COMPARE_OPS = ORDER_OPS + ("eq", "ne")


@dataclass(frozen=True, slots=True)
class AtomRef:
    """An atom: an index into ``Plan.atoms`` (in a template's shape: the atom's position in the template)."""

    id: int


@dataclass(frozen=True, slots=True)
class DetRef:
    """A deterministic bool node (known once the parameters are): an IR node id, or a position in a template."""

    node: int


@dataclass(frozen=True, slots=True)
class Not:
    """The negation of a formula."""

    child: Formula


@dataclass(frozen=True, slots=True)
class And:
    """A conjunction; in a template's shape, ``groups`` partitions the children into independent groups."""

    children: tuple[Formula, ...]
    groups: tuple[tuple[int, ...], ...] = ()


@dataclass(frozen=True, slots=True)
class Or:
    """A disjunction; ``groups`` as for ``And``."""

    children: tuple[Formula, ...]
    groups: tuple[tuple[int, ...], ...] = ()


Formula = AtomRef | DetRef | Not | And | Or


def junction(conj: bool, children: Iterable[Formula], groups: tuple[tuple[int, ...], ...] = ()) -> And | Or:
    """And (conj) or Or of the children."""
    return And(tuple(children), groups) if conj else Or(tuple(children), groups)


class Kind(StrEnum):
    """What an atom compares, which decides how it can be bounded."""

    GAUSS = "gauss"  # an affine form of Gaussian draws
    OTHER = "other"  # one scalar draw of another family (measured through its cdfs)
    BERN = "bern"  # a Bernoulli draw
    OPAQUE = "opaque"  # anything else: no certified bound of its own (a grid, or [0, 1])


@dataclass
class Atom:
    """A comparison of random values (or a Bernoulli draw), read as  sum(coef * var) op threshold."""

    node: int  # the IR node (a comparison or a Bernoulli draw)
    kind: Kind
    op: str  # for comparisons: lt le gt ge eq ne, read as  L op threshold
    lin: tuple[tuple[int, int], ...]  # the linear part: (base var, coef node)
    threshold: int  # det node: the comparison is  sum(coef * var) op threshold
    draws: frozenset[int]  # base-variable blocks / draw ids it depends on (for independence)
    reason: str = ""
    # det node: a bound on the deterministic magnitudes the program's double arithmetic passed through to
    # compute both sides (-1: none); the comparison's rounding band is a few eps times it
    mag: int = -1
    # whether the program computes both sides exactly (see affine.Affine.exact) and so does the engine's
    # threshold and coefficient: only then may a point mass sitting at the comparison's break be decided
    exact: bool = True
    # det node: for a comparison of one non-Gaussian variable, Affine.big of both sides (-1: not tracked)
    big: int = -1
    # det node (see ``overflow``): with one side deterministic, a bound on sum |coef| of the intermediates
    # before the random side's own value (whose overflow a finite threshold compares correctly); with two
    # random sides, both sides' big (-1: not tracked)
    inner: int = -1


def nnf(f: Formula, neg: bool = False) -> Formula:
    """Negations pushed to the leaves and nested and/or of one kind flattened, so that independent
    parts of a clause (Figure 3's x and y distances) can be grouped and multiplied."""
    match f:
        case Not(child):
            return nnf(child, not neg)
        case AtomRef() | DetRef():
            return Not(f) if neg else f
        case And(children) | Or(children):
            conj = isinstance(f, And) != neg
            kind = And if conj else Or
            out: list[Formula] = []
            for c in children:
                g = nnf(c, neg)
                if isinstance(g, kind):
                    out.extend(g.children)
                else:
                    out.append(g)
            return junction(conj, out) if len(out) != 1 else out[0]


def formula_atoms(f: Formula, out: list[int] | None = None) -> list[int]:
    """The atom ids of a formula, in traversal order (with repeats)."""
    if out is None:
        out = []
    match f:
        case AtomRef(i):
            out.append(i)
        case Not(child):
            formula_atoms(child, out)
        case And(children) | Or(children):
            for g in children:
                formula_atoms(g, out)
    return out


def atom_set(f: Formula) -> set[int]:
    """The atom ids of a formula, each once; shared sub-formulas are visited once (a formula built from a
    value read twice per step is a DAG whose tree is exponentially larger)."""
    return _leaf_ids(f)[0]


def det_set(f: Formula) -> set[int]:
    """The deterministic bool nodes a formula reads (DetRef), each once (shared sub-formulas visited once)."""
    return _leaf_ids(f)[1]


_memo = threading.local()  # .leaves / .trees: the memo of the innermost ``memo_scope`` of this thread, or None


@contextmanager
def memo_scope() -> Iterator[None]:
    """Within the block, ``atom_set``, ``det_set`` and ``tree_size`` remember their answer per formula object
    (formulas are immutable; each memo entry holds its formula, so no id is reused while the block runs): the
    plan-time builders each ask them of the same component formulas. Nested scopes share the outer memo."""
    if getattr(_memo, "leaves", None) is not None:
        yield
        return
    _memo.leaves, _memo.trees = {}, {}
    try:
        yield
    finally:
        _memo.leaves = _memo.trees = None


def _leaf_ids(f: Formula) -> tuple[set[int], set[int]]:
    memo = getattr(_memo, "leaves", None)
    if memo is None:
        return _walk_leaves(f)
    got = memo.get(id(f))
    if got is None or got[0] is not f:
        got = memo[id(f)] = (f, *_walk_leaves(f))
    return set(got[1]), set(got[2])  # copies: callers may change theirs


def _walk_leaves(f: Formula) -> tuple[set[int], set[int]]:
    atoms: set[int] = set()
    dets: set[int] = set()
    seen: set[int] = set()
    stack = [f]
    while stack:
        g = stack.pop()
        if id(g) in seen:
            continue
        seen.add(id(g))
        match g:
            case AtomRef(i):
                atoms.add(i)
            case DetRef(n):
                dets.add(n)
            case Not(child):
                stack.append(child)
            case And(children) | Or(children):
                stack.extend(children)
    return atoms, dets


def _postorder(f: Formula, leaf: int, combine: Callable[[list[int]], int]) -> tuple[int, dict[int, Formula]]:
    """A value computed bottom-up over a formula's DAG, each shared sub-formula once: ``leaf`` at atoms and
    det refs, ``combine(children's values)`` at and/or/not. Returns f's value and the sub-formulas seen."""
    memo: dict[int, int] = {}
    seen: dict[int, Formula] = {}
    stack: list[tuple[Formula, bool]] = [(f, False)]
    while stack:
        g, done = stack.pop()
        if id(g) in memo:
            continue
        seen[id(g)] = g
        kids: tuple[Formula, ...] = (g.child,) if isinstance(g, Not) else \
            g.children if isinstance(g, (And, Or)) else ()
        if not kids:
            memo[id(g)] = leaf
        elif done:
            memo[id(g)] = combine([memo[id(c)] for c in kids])
        else:
            stack.append((g, True))
            stack.extend((c, False) for c in kids if id(c) not in memo)
    return memo[id(f)], seen


def tree_size(f: Formula, limit: int) -> tuple[int, int]:
    """(tree, dag): the number of nodes of a formula expanded as a tree (saturating at limit + 1), and the
    size of its DAG: each distinct and/or/not once, with one per edge to its children (so a leaf read by many
    parents, an atom shared by many steps, counts per read, as in the tree; only shared and/or/not nodes,
    a value read twice per step, make the tree larger). Both are counted on the DAG."""
    # the saturating count is min(limit + 1, the true tree size) (by induction over the DAG), so one count
    # with limit L answers every limit <= L, and every limit if it did not saturate
    memo = getattr(_memo, "trees", None)
    got = memo.get(id(f)) if memo is not None else None
    if got is not None and got[0] is f and (limit <= got[1] or got[2] <= got[1]):
        return min(limit + 1, got[2]), got[3]
    tree, seen = _postorder(f, 1, lambda kids: min(limit + 1, 1 + sum(kids)))
    dag = 1 + sum(1 + len(g.children) if isinstance(g, (And, Or)) else 2 if isinstance(g, Not) else 0
                  for g in seen.values())
    if memo is not None:
        memo[id(f)] = (f, limit, tree, dag)
    return tree, dag


def formula_depth(f: Formula, limit: int) -> int:
    """The nesting depth of a formula (each shared sub-formula visited once), saturating at limit + 1."""
    return _postorder(f, 1, lambda kids: min(limit + 1, 1 + max(kids)))[0]


def independent_groups(draws: list[frozenset[int]]) -> list[list[int]]:
    """Indices grouped so that no two groups share a draw (union-find), in order of first member."""
    parent = list(range(len(draws)))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    owner: dict[int, int] = {}
    for i, ds in enumerate(draws):
        for d in ds:
            if d in owner:
                parent[find(i)] = find(owner[d])
            else:
                owner[d] = i
    groups: dict[int, list[int]] = defaultdict(list)
    for i in range(len(draws)):
        groups[find(i)].append(i)
    return list(groups.values())
