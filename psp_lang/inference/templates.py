"""Templates: unrolled formulas in, groups of instances of one structure out, with their index arrays.

The unrolled instances of one sub-formula (one per loop step, say) share a template: a shape whose leaves
are atom and det positions, and per position an index array over the instances. A query then gathers each
template's values and bounds all its instances with a few numpy calls.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

from .covariance import CovTables, block_pairs
from .formula import (
    And,
    Atom,
    AtomRef,
    DetRef,
    Formula,
    Kind,
    Not,
    atom_set,
    independent_groups,
    junction,
    nnf,
)
from .plan import Plan

MAX_PADDED_TERMS = 4_000_000  # a template's padded term arrays; beyond, split by term counts

DirKey = tuple[str, int] | tuple[str, tuple[tuple[int, int], ...]]


def _ints(shape: tuple[int, ...] = (0, 0)) -> np.ndarray:
    return np.zeros(shape, dtype=np.int64)


@dataclass
class Direction:
    """One canonical direction of a template (the linear part its atoms compare), as index arrays over the
    instances: for a Gaussian direction its variables, coefficients, means and variances; for another
    family's variable the family and its parameters; for a Bernoulli draw its probability."""

    kind: Kind  # the atoms' kind
    pos: int  # the first atom position on it
    vars: np.ndarray = field(default_factory=_ints)  # (n, k) base variables (gauss)
    coefs: np.ndarray = field(default_factory=_ints)  # (n, k) their coefficient nodes
    means: np.ndarray = field(default_factory=_ints)  # (n, k) their mean nodes
    cmv: np.ndarray = field(default_factory=_ints)  # (n, 3k) coefficients, means, variances: one gather
    family: str = ""  # the family's IR op (other)
    params: np.ndarray = field(default_factory=_ints)  # (n, arity) its parameter nodes (other)
    p: np.ndarray = field(default_factory=lambda: _ints((0,)))  # (n,) the probability node (bern)

    def subset(self, rows: np.ndarray) -> Direction:
        """The same direction restricted to some instances."""
        def cut(a: np.ndarray) -> np.ndarray:
            return a[rows] if len(a) else a
        return Direction(self.kind, self.pos, cut(self.vars), cut(self.coefs), cut(self.means), cut(self.cmv),
                         self.family, cut(self.params), cut(self.p))


@dataclass
class Template:
    """Instances of one formula structure; leaves numbered in traversal order."""

    shape: Formula  # AtomRef / DetRef leaves hold positions; And / Or hold their independent groups
    atom_ids: np.ndarray  # (n_instances, n_atom_positions) indices into plan.atoms
    det_ids: np.ndarray  # (n_instances, n_det_positions) det node ids
    dir_of: list[int]  # per atom position: its canonical direction
    cov: CovTables
    thr: np.ndarray = field(default_factory=_ints)  # (n, positions) threshold nodes
    coef: np.ndarray = field(default_factory=_ints)  # (n, positions) coefficient nodes (1 for a sum)
    mag: np.ndarray = field(default_factory=_ints)  # (n, positions) nodes bounding the program's rounding (Atom.mag)
    exact: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), dtype=bool))  # (n, positions) Atom.exact
    big: np.ndarray = field(default_factory=_ints)  # (n, positions) nodes of Atom.big (the zero slot: untracked)
    directions: dict[int, Direction] = field(default_factory=dict)
    parent: Template | None = None  # a subset's whole template (its pair tables are computed there)
    rows: np.ndarray | None = None  # a subset's rows in the parent
    pairs: dict[tuple[int, int], tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=dict)

    def subset(self, rows: np.ndarray) -> Template:
        """The same template restricted to some instances (index arrays sliced, caches shared)."""
        return Template(self.shape, self.atom_ids[rows], self.det_ids[rows], self.dir_of, self.cov,
                        self.thr[rows], self.coef[rows], self.mag[rows], self.exact[rows], self.big[rows],
                        {d: v.subset(rows) for d, v in self.directions.items()},
                        self, rows)

    def pairs_index(self, d1: int, d2: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The covariance entries between two directions (see covariance.block_pairs), computed once."""
        if self.parent is not None and self.rows is not None:  # computed once on the whole template, then sliced
            i, j, c = self.parent.pairs_index(d1, d2)
            return i[self.rows], j[self.rows], c[self.rows]
        got = self.pairs.get((d1, d2))
        if got is None:
            got = block_pairs(self.cov, self.directions[d1].vars, self.directions[d2].vars)
            self.pairs[(d1, d2)] = got
        return got


def dir_key(a: Atom) -> DirKey:
    """What an atom compares: one variable, a Gaussian linear combination, or (opaque, bern) itself."""
    if a.kind in (Kind.GAUSS, Kind.OTHER) and len(a.lin) == 1:
        return ("var", a.lin[0][0])
    if a.kind == Kind.GAUSS:
        return ("lin", a.lin)
    return ("atom", a.node)


_NO_DRAWS: frozenset[int] = frozenset()


def formula_draws(plan: Plan, f: Formula) -> frozenset[int]:
    """The draws a formula depends on."""
    while isinstance(f, Not):
        f = f.child
    if isinstance(f, AtomRef):  # (the common case, per child of every and/or of every template instance)
        return plan.atoms[f.id].draws
    if isinstance(f, DetRef):
        return _NO_DRAWS
    return frozenset().union(*(plan.atoms[a].draws for a in atom_set(f)))


def _partition(plan: Plan, children: tuple[Formula, ...]) -> tuple[tuple[int, ...], ...]:
    """The children of an and/or grouped so that no two groups share a draw (in order of first member)."""
    draws = [formula_draws(plan, c) for c in children]
    if len(draws) == 2:
        return ((0, 1),) if not draws[0].isdisjoint(draws[1]) else ((0,), (1,))
    return tuple(tuple(g) for g in independent_groups(draws))


@dataclass
class _Signature:
    key: tuple[object, ...]
    shape: Formula
    atoms: list[int]
    dets: list[int]
    dir_of: list[int]


def _signature(plan: Plan, f: Formula) -> _Signature:
    """The structure of a formula: unrolled instances of one sub-formula get one signature. It holds the
    atoms' kinds, operators and direction pattern and each and/or node's partition into independent
    groups (so every instance of a template has the same independence structure), but not the number
    of terms of a Gaussian direction: instances with different term counts share a template (padded)."""
    atoms_pos: list[int] = []
    dets: list[int] = []
    dir_names: dict[DirKey, int] = {}
    sig: list[object] = []
    dir_of: list[int] = []

    def walk(g: Formula) -> Formula:
        if isinstance(g, AtomRef):
            a = plan.atoms[g.id]
            pos = len(atoms_pos)
            atoms_pos.append(g.id)
            key = dir_key(a)
            dn = dir_names.setdefault(key, len(dir_names))
            fam = () if key[0] == "lin" else tuple(plan.bases[v].family for v, _ in a.lin)
            sig.append(("a", a.kind, a.op, dn, fam, key[0]))
            dir_of.append(dn)
            return AtomRef(pos)
        if isinstance(g, DetRef):
            sig.append(("d",))
            dets.append(g.node)
            return DetRef(len(dets) - 1)
        if isinstance(g, Not):
            sig.append(("not",))
            return Not(walk(g.child))
        groups = _partition(plan, g.children)
        conj = isinstance(g, And)
        sig.append(("and" if conj else "or", len(g.children), groups))
        return junction(conj, [walk(c) for c in g.children], groups)

    shape = walk(f)
    return _Signature(tuple(sig), shape, atoms_pos, dets, dir_of)


def make_templates(plan: Plan, cov: CovTables, formulas: list[Formula]) -> tuple[list[Template], list[tuple[int, int]]]:
    """Group formulas by structure. Returns the templates and, per formula, (template, row)."""
    by_sig: dict[tuple[object, ...], list[int]] = defaultdict(list)
    info: list[_Signature] = []
    for i, f in enumerate(formulas):
        s = _signature(plan, nnf(f))
        info.append(s)
        by_sig[s.key].append(i)
    templates: list[Template] = []
    where = [(0, 0)] * len(formulas)
    groups: list[list[int]] = []
    for members in by_sig.values():  # padded term arrays must stay small: else split by term counts
        lin_pos = [p for p, a in enumerate(info[members[0]].atoms) if dir_key(plan.atoms[a])[0] == "lin"]
        kv = [tuple(len(plan.atoms[info[m].atoms[p]].lin) for p in lin_pos) for m in members]
        if lin_pos and len(members) * sum(max(k[j] for k in kv) for j in range(len(lin_pos))) > MAX_PADDED_TERMS:
            split: dict[tuple[int, ...], list[int]] = defaultdict(list)
            for m, k in zip(members, kv):
                split[k].append(m)
            groups.extend(split.values())
        else:
            groups.append(members)
    for members in groups:
        first = info[members[0]]
        atom_ids = np.array([info[m].atoms for m in members], dtype=np.int64).reshape(len(members), -1)
        det_ids = np.array([info[m].dets for m in members], dtype=np.int64).reshape(len(members), -1)
        t = Template(first.shape, atom_ids, det_ids, first.dir_of, cov)
        _prepare(plan, t)
        for row, m in enumerate(members):
            where[m] = (len(templates), row)
        templates.append(t)
    return templates, where


def _prepare(plan: Plan, t: Template) -> None:
    """Index arrays into the deterministic values, so a query only gathers and computes."""
    n, npos = t.atom_ids.shape
    atoms = plan.atoms
    rows = t.atom_ids.tolist()  # Python ints: indexing the atom list with numpy scalars is slow
    t.thr = np.array([[atoms[a].threshold for a in row] for row in rows], dtype=np.int64).reshape(n, npos)
    zero = plan.det.zero  # the value table's constant-0 slot
    t.mag = np.array([[atoms[a].mag if atoms[a].mag >= 0 else zero for a in row] for row in rows],
                     dtype=np.int64).reshape(n, npos)
    t.exact = np.array([[atoms[a].exact for a in row] for row in rows], dtype=bool).reshape(n, npos)
    t.big = np.array([[atoms[a].big if atoms[a].big >= 0 else zero for a in row] for row in rows],
                     dtype=np.int64).reshape(n, npos)
    one = plan.sym.const(1.0)
    t.coef = np.array([[atoms[a].lin[0][1] if len(atoms[a].lin) == 1 else one for a in row] for row in rows],
                      dtype=np.int64).reshape(n, npos)
    # per canonical direction: mean, covariance index arrays (gauss) or family parameters (other)
    for p in range(npos):
        dn = t.dir_of[p]
        if dn in t.directions:
            continue
        first = atoms[rows[0][p]]
        d = Direction(first.kind, p)
        if first.kind == Kind.GAUSS:
            if dir_key(first)[0] == "var":
                vs = np.array([[atoms[row[p]].lin[0][0]] for row in rows], dtype=np.int64).reshape(n, 1)
                cs = np.full((n, 1), one, dtype=np.int64)
            else:  # rows may have different term counts: padded with a variable that has no mass
                lins = [atoms[row[p]].lin for row in rows]
                k = max(len(lin) for lin in lins)
                pad_v, pad_c = [t.cov.padding] * k, [plan.det.zero] * k
                vs = np.array([[v for v, _ in lin] + pad_v[len(lin):] for lin in lins], dtype=np.int64).reshape(n, k)
                cs = np.array([[c for _, c in lin] + pad_c[len(lin):] for lin in lins], dtype=np.int64).reshape(n, k)
            d.vars, d.coefs, d.means = vs, cs, t.cov.mean[vs]
            d.cmv = np.concatenate([cs, d.means, t.cov.var_nodes(vs)], axis=1)  # one gather
        elif first.kind == Kind.OTHER:
            d.family = plan.bases[first.lin[0][0]].family
            d.params = np.array([list(plan.bases[atoms[row[p]].lin[0][0]].args) for row in rows],
                                dtype=np.int64)
        elif first.kind == Kind.BERN:
            d.p = np.array([atoms[row[p]].threshold for row in rows], dtype=np.int64)
        t.directions[dn] = d

