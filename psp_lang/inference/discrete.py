"""Exact discrete propagation: the forward algorithm over the unrolled program, for components built from
Bernoulli and Poisson draws (and independent boolean tests of private continuous draws).

Plan time (``build``, once per input shape). A random IR node of the component's cone is *enumerable* when
it is a Bernoulli or Poisson draw whose random arguments are enumerable, an operator (logic, comparison,
arithmetic, built-in) whose random arguments are enumerable, or a *pseudo-Bernoulli*: a random bool whose
random ancestors are private to it (read by nothing in the cone but it and each other, none a member of the
component) and hold no discrete draw. A pseudo-Bernoulli is then independent of every other draw the
component reads, and the built-in template engine bounds Pr(it) and Pr(not it) per row (one vectorised
call for all of them). The component is taken when every member is enumerable and a discrete draw is
needed; components the built-in engine already computes exactly (read-once formulas over single draws,
every comparison decided exactly) are left to it. The needed nodes get a schedule in program order: per
step the operator, where its arguments come from (a column of the state table or a deterministic value of
the row), its output column, and which columns are live (columns are reused once dead).

Query time (``DiscreteMethod.bounds``). A table of states: one column per live enumerable node, the batch
row, and a weight. A Bernoulli(p) draw splits each state into (True, w p) and (False, w (1 - p)); a
pseudo-Bernoulli into (True, w p_lo) and (False, w q_lo); a Poisson(lam) draw into the counts k of a window
around lam, weight w pmf(k) (1 - delta_k). Every other node is the program's own operator (``operators.VEC``)
on whole columns, so every comparison is decided exactly as the program decides it, point masses included.
Equal states (same row, same bits in every live column) are merged, their weights added, whenever the table
has doubled since the last merge and a column died. The component's value at the end splits the weights
into a lower bound on Pr(true) and one on Pr(false).

Soundness. Let mu be the true joint law of the component's draws. Each state carries the event "the draws
so far took these values" (a pseudo-Bernoulli's value is its event), and the table is a sub-measure of mu
on those events: a Bernoulli split is exact, a pseudo-Bernoulli split uses lower bounds of its two
probabilities and is independent of everything else in the cone (privacy), a Poisson split keeps a subset
of the counts with weights below their pmf (delta_k bounds the rounding of exp(k log lam - lam -
lgamma(k + 1)) from above), runs whose draw has an invalid parameter (the program has no result there),
states dropped at the table limit and states lighter than WEIGHT_FLOOR after a Poisson split lose their mass, and merging adds disjoint events (two states of one row
with the same bits in every live column have the same future: every later step reads only live columns and
the row's known values). Deterministic nodes are computed exactly as the program computes them, so each
state's final value is the program's value on every run of its event. Hence the weight of the true states is at most Pr(true) and that of the false states at
most Pr(false). Floating point: each weight is a sum of products of factors; every split costs at most two
roundings and a merge of g states g - 1 additions, all of nonnegative numbers, so every weight (and the
final sums) is within (1 + u)^N of its exact value, N counted as the pass runs; (1 + u)^N - 1 < 1.1 N u
while N u < 1e-3 (beyond, the bounds are 0). The result is multiplied by 1 - 1.1 (N + 4) u and an allowance
for subnormal rounding (one half-ulp of the smallest subnormal per value ever computed) is subtracted.
Transcendental built-ins are numpy's, as in the sampler and the deterministic evaluator: that evaluation is
the program's meaning here.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import special

from .. import diagnostics as D
from ..distributions import POISSON_MAX_RATE, family_of_op
from ..ir.program import RANDOM, Node
from ..operators import VEC
from .formula import (
    EXACT_1D_MAX_ATOMS,
    And,
    Atom,
    AtomRef,
    DetRef,
    Formula,
    Kind,
    Not,
    Or,
    atom_set,
    independent_groups,
)
from .methods import Component, ComponentMethod, Context, FormulaBounds
from .plan import Plan
from .templates import dir_key

MAX_CONE = 400_000  # random IR nodes a component's cone may hold (more: not taken)
PRIVACY_BUDGET = 400_000  # node visits for the pseudo-Bernoulli privacy checks, per component
READ_ONCE_LIMIT = 20_000  # formula nodes inspected to see whether the built-in engine is exact
MAX_CELLS = (1 << 22, 1 << 25)  # per level: table cells (states x (columns + 2)) at most, 32 MB / 256 MB
POISSON_TAIL = (1e-17, 1e-20)  # per level: the mass each Poisson window may leave out on either side
MAX_POISSON_SUPPORT = 1 << 17  # counts one Poisson window may hold
WEIGHT_FLOOR = (1e-20, 1e-23)  # per level: states lighter than this after a Poisson split are dropped
PASS_SECONDS = (5.0, 20.0)  # per level: a forward pass stops after this long (its rows keep (0, 0), noted)
MERGE_GROWTH = 2  # merge before a split when the table has grown this much since the last merge
U = 2.0 ** -53  # unit roundoff
SUBNORMAL_HALF_ULP = 2.0 ** -1075

BITS_AT_ONCE = 24  # bool columns folded into one merge key per matrix product
POW2 = 1 << np.arange(BITS_AT_ONCE, dtype=np.int64)

OP, BERN, POIS, PSEUDO = 0, 1, 2, 3
DRAWS = {"bernoulli": BERN, "poisson": POIS}

Arg = tuple[int, int]  # (column slot, -1) for a random argument, (-1, det node) for a known one


@dataclass(frozen=True)
class Step:
    """One scheduled node: its kind, operator, arguments, output column and the columns live before it."""

    kind: int  # OP, BERN, POIS or PSEUDO
    node: int
    fn: Callable[..., Any] | None  # the operator (OP)
    args: tuple[Arg, ...]
    out: int  # the output column
    live: tuple[int, ...]  # columns live before this step (what a merge compares)
    bools: tuple[bool, ...]  # whether each live column holds a bool
    may_merge: bool  # a column died since the previous split
    pseudo: int = -1  # PSEUDO: the index of its formula


class _TooBig(Exception):
    """Several rows together need more states than the table limit."""


class _OutOfTime(Exception):
    """The pass ran past its time limit (PASS_SECONDS)."""


@dataclass
class _Table:
    """The state table of one forward pass."""

    T: np.ndarray  # (columns, states)
    row: np.ndarray  # the batch row of each state
    w: np.ndarray  # the weight of each state
    B: int
    err: int = 0  # roundings so far on any weight, in units of U
    created: int = 0  # weight values ever computed (for the subnormal allowance)
    merged_at: int = 0  # table size after the last merge
    needed: int = 0  # the most states a split needed, when it was above the limit
    lost: float = 0.0  # the weight dropped at the limit
    light: float = 0.0  # the weight of the states dropped as negligible (below WEIGHT_FLOOR)

    def take(self, idx: np.ndarray) -> None:
        """Keep (or repeat) the states idx."""
        self.T, self.row, self.w = self.T[:, idx], self.row[idx], self.w[idx]

    def drop_zero(self, floor: float = 0.0) -> None:
        """Forget the states of weight 0, and those below ``floor`` (their mass is lost: sound, see the module
        docstring; it is at most floor times the states dropped, recorded in ``light``)."""
        keep = self.w > floor
        if not keep.all():
            if floor > 0.0:
                self.light += float(np.sum(self.w, where=~keep))
            self.take(np.flatnonzero(keep))

    def merge(self, live: tuple[int, ...], bools: tuple[bool, ...]) -> None:
        """Merge the states equal in their row and in the bits of every live column."""
        n = len(self.w)
        self.merged_at = n
        if n < 2:
            return
        key = self.row.astype(np.int64)
        radix = self.B
        parts: list[tuple[np.ndarray, int]] = []  # (codes, how many values they take)
        bool_slots = [s for s, b in zip(live, bools) if b]
        for c in range(0, len(bool_slots), BITS_AT_ONCE):  # bool columns: BITS_AT_ONCE bits per matrix product
            chunk = bool_slots[c:c + BITS_AT_ONCE]
            parts.append((POW2[:len(chunk)] @ (self.T[chunk] != 0).astype(np.int64), 1 << len(chunk)))
        for s, is_bool in zip(live, bools):
            if not is_bool:
                u, code = np.unique(np.ascontiguousarray(self.T[s]).view(np.int64), return_inverse=True)
                parts.append((code, len(u)))
        for code, r in parts:
            if r == 1:
                continue
            if radix * r >= 1 << 62:
                u, key = np.unique(key, return_inverse=True)
                radix = len(u)
            key = key * r + code
            radix *= r
        if radix <= 4 * n + 4096:  # few possible keys: count them directly (no sort)
            cnt = np.bincount(key, minlength=radix)
            present = np.flatnonzero(cnt)
            m = len(present)
            if m == n:
                return
            g = int(cnt.max())
            w = np.bincount(key, weights=self.w, minlength=radix)[present]
            rep = np.empty(radix, dtype=np.int64)
            rep[key] = np.arange(n)  # some state of each key (they agree on every live column)
            first = rep[present]
        else:
            _, first, inv = np.unique(key, return_index=True, return_inverse=True)
            m = len(first)
            if m == n:
                return
            g = int(np.bincount(inv).max())
            w = np.bincount(inv, weights=self.w, minlength=m)
        self.err += g - 1  # a key's weights are added one after the other: g - 1 roundings
        self.created += m
        self.w = w
        self.T, self.row = self.T[:, first], self.row[first]
        self.merged_at = m


@dataclass
class DiscreteMethod:
    """The forward pass of one component (see the module docstring)."""

    plan: Plan
    steps: list[Step]
    slots: int
    finals: tuple[Arg, ...]  # the accumulator's column, then the deterministic members
    negated: bool
    pseudo: FormulaBounds | None
    name: str = "discrete"
    levels: int = 2

    def bounds(self, vals: np.ndarray, notes: set[str], level: int) -> tuple[np.ndarray, np.ndarray]:
        """Lower bounds on Pr(component true) and Pr(component false), per row of vals. The rows go through
        the pass together; when they need more states than the limit, they are halved and go through
        again, so the limit only ever cuts a single row's table."""
        level = min(max(level, 0), self.levels - 1)
        B = vals.shape[0]
        pl = ql = np.zeros((B, 0))
        if self.pseudo is not None:
            pl, ql = self.pseudo.bounds(self.plan, vals, notes)
        p, q = np.zeros(B), np.zeros(B)
        todo = [(0, B)] if B else []
        stop_at = time.perf_counter() + PASS_SECONDS[level]
        while todo:
            a, b = todo.pop()
            try:
                p[a:b], q[a:b] = self._pass(vals[a:b], pl[a:b], ql[a:b], notes, level, stop_at)
            except _TooBig:
                m = (a + b) // 2
                todo += [(m, b), (a, m)]
            except _OutOfTime:  # (0, 0) is a valid pair of lower bounds: these rows stay [0, 1]
                notes.add(D.discrete_time_cut(PASS_SECONDS[level]))
                break
        return p, q

    def _pass(self, vals: np.ndarray, pl: np.ndarray, ql: np.ndarray, notes: set[str],
              level: int, stop_at: float = float("inf")) -> tuple[np.ndarray, np.ndarray]:
        """The forward pass over some rows (raises _TooBig when several rows exceed the table limit, and
        _OutOfTime past stop_at, a time.perf_counter())."""
        B = vals.shape[0]
        cap = MAX_CELLS[level] // (self.slots + 3)  # states at most
        tab = _Table(np.zeros((self.slots, B)), np.arange(B), np.ones(B), B, created=B, merged_at=B)
        with np.errstate(all="ignore"):
            for st in self.steps:
                if st.kind == OP:
                    assert st.fn is not None
                    tab.T[st.out] = st.fn(*[self._arg(a, tab, vals) for a in st.args])
                    continue
                if time.perf_counter() > stop_at:
                    raise _OutOfTime
                if st.may_merge and len(tab.w) >= MERGE_GROWTH * tab.merged_at:
                    tab.merge(st.live, st.bools)
                if st.kind == POIS:
                    self._poisson(st, tab, vals, notes, cap, level)
                else:
                    self._split(st, tab, vals, notes, cap, pl, ql)
                if len(tab.w) == 0:
                    break
            if tab.needed:
                notes.add(D.discrete_table_cut(tab.needed, cap, tab.lost))
            ok = np.ones(len(tab.w), dtype=bool)
            ok &= self._arg(self.finals[0], tab, vals) != 0  # the members' literals, ANDed as the pass ran
            for a in self.finals[1:]:
                v = self._arg(a, tab, vals)
                ok &= (v == 0) if self.negated else (v != 0)
        p = np.bincount(tab.row[ok], weights=tab.w[ok], minlength=B)
        q = np.bincount(tab.row[~ok], weights=tab.w[~ok], minlength=B)
        per_row = int(np.bincount(tab.row, minlength=B).max()) if len(tab.w) else 0
        rel = (tab.err + per_row + 4) * U
        rel = 1.1 * rel if rel < 1e-3 else 1.0
        slack = 2.0 * (tab.created + len(tab.w)) * SUBNORMAL_HALF_ULP
        return np.maximum(0.0, p * (1.0 - rel) - slack), np.maximum(0.0, q * (1.0 - rel) - slack)

    @staticmethod
    def _arg(a: Arg, tab: _Table, vals: np.ndarray) -> Any:
        slot, node = a
        if slot >= 0:
            return tab.T[slot]
        return vals[0, node] if tab.B == 1 else vals[tab.row, node]

    def _fit(self, st: Step, tab: _Table, fan: np.ndarray | int, cap: int, notes: set[str]) -> bool:
        """Make room for a split in which state s becomes fan[s] states: merge, then drop the lightest
        states (a note says how many were needed). False when nothing was dropped or merged."""
        need = int(np.sum(fan)) if isinstance(fan, np.ndarray) else fan * len(tab.w)
        if need <= cap:
            return False
        if tab.merged_at != len(tab.w):
            tab.merge(st.live, st.bools)
            return True
        if tab.B > 1:
            raise _TooBig  # the caller halves the rows first
        order = np.argsort(-tab.w, kind="stable")
        f = fan[order] if isinstance(fan, np.ndarray) else np.full(len(order), fan)
        keep = order[np.cumsum(f) <= cap]
        tab.lost += float(tab.w.sum() - tab.w[keep].sum())
        tab.needed = max(tab.needed, need)
        tab.take(np.sort(keep))
        tab.merged_at = len(tab.w)
        return True

    def _split(self, st: Step, tab: _Table, vals: np.ndarray, notes: set[str], cap: int,
               pl: np.ndarray, ql: np.ndarray) -> None:
        """A Bernoulli draw or a pseudo-Bernoulli: every state becomes a True and a False state."""
        while self._fit(st, tab, 2, cap, notes):
            pass
        if st.kind == BERN:
            p = self._arg(st.args[0], tab, vals)
            good = (p >= 0) & (p <= 1)
            if not np.all(good):
                if np.any(~good & (tab.w > 0)):
                    notes.add(D.discrete_invalid_draw("Bernoulli"))
                p = np.where(good, p, 0.0)
            wt, wf = tab.w * p, np.where(good, tab.w * (1.0 - p), 0.0)
            tab.err += 2
        else:
            j = st.pseudo
            pt, pf = (pl[0, j], ql[0, j]) if tab.B == 1 else (pl[tab.row, j], ql[tab.row, j])
            wt, wf = tab.w * pt, tab.w * pf
            tab.err += 1
        n = len(tab.w)
        tab.T = np.concatenate((tab.T, tab.T), axis=1)
        tab.T[st.out, :n] = 1.0
        tab.T[st.out, n:] = 0.0
        tab.row = np.concatenate((tab.row, tab.row))
        tab.w = np.concatenate((wt, wf))
        tab.created += 2 * n
        tab.drop_zero()

    def _poisson(self, st: Step, tab: _Table, vals: np.ndarray, notes: set[str], cap: int, level: int) -> None:
        """A Poisson draw: every state becomes one state per count of a window around its rate."""
        while True:
            lam = np.broadcast_to(np.asarray(self._arg(st.args[0], tab, vals), dtype=np.float64), tab.w.shape)
            good = (lam >= 0) & (lam <= POISSON_MAX_RATE)
            if not np.all(good) and np.any(~good & (tab.w > 0)):
                notes.add(D.discrete_invalid_draw("Poisson"))
            lam = np.where(good, lam, 0.0)
            lo, hi = _poisson_window(lam, POISSON_TAIL[level])
            size = hi - lo + 1
            wide = size > MAX_POISSON_SUPPORT
            if np.any(wide & good & (tab.w > 0)):
                notes.add(D.discrete_poisson_support(MAX_POISSON_SUPPORT))
            use = good & ~wide
            cnt = np.where(use, size, 0).astype(np.int64)
            if not self._fit(st, tab, cnt, cap, notes):
                break
        total = int(cnt.sum())
        idx = np.repeat(np.arange(len(cnt)), cnt)
        start = np.cumsum(cnt) - cnt
        k = (lo[idx] + (np.arange(total) - start[idx])).astype(np.float64)
        lk = lam[idx]
        fac = _poisson_pmf_lower(k, lk)
        fac = np.where(fac >= POISSON_TAIL[level] * 1e-3, fac, 0.0)  # negligible counts: dropped (sound)
        tab.take(idx)
        tab.T[st.out] = k
        tab.w = tab.w * fac
        tab.err += 2
        tab.created += total
        tab.drop_zero(WEIGHT_FLOOR[level])  # else a sum of counts keeps every value it ever reached: O(T^2)


def _poisson_window(lam: np.ndarray, eps: float) -> tuple[np.ndarray, np.ndarray]:
    """Counts [lo, hi] holding all but at most eps of the mass on each side (Bernstein's bound on the right,
    the sub-Gaussian lower tail on the left). Only the tightness of the result depends on it: counts
    outside are simply left out."""
    L = -np.log(eps)
    hi = np.floor(lam + L / 3 + np.sqrt(L * L / 9 + 2 * L * lam))
    lo = np.maximum(0.0, np.ceil(lam - np.sqrt(2 * L * lam)))
    return lo, hi


def _poisson_pmf_lower(k: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """pmf(k; lam), rounded down: exp(x) with x = k log lam - lam - lgamma(k + 1), times 1 - delta, delta
    an upper bound on the relative error of the computed exp(x) (the absolute error of x is at most a few
    ulps of the magnitudes summed; 32 ulps each is allowed, and 4 for exp itself)."""
    a = special.xlogy(k, lam)
    g = special.gammaln(k + 1.0)
    x = a - lam - g
    delta = 32.0 * U * (np.abs(a) + lam + g + 1.0) + 4.0 * U
    delta = np.expm1(np.minimum(delta, 1.0)) * 1.01
    return np.maximum(0.0, np.exp(x) * (1.0 - delta))


# --- plan time ---------------------------------------------------------------------------------------

def _discrete_op(n: Node) -> bool:
    fam = family_of_op(n.op)
    return n.op in DRAWS and fam is not None and fam.discrete


def _scalar(atom: Atom) -> bool:
    """An atom the built-in engine measures exactly on one variable (a comparison of one scalar draw)."""
    return atom.kind in (Kind.GAUSS, Kind.OTHER) and len(atom.lin) == 1 and atom.exact


def _builtin_exact(plan: Plan, comp: Component, ids: set[int]) -> bool:
    """Whether the built-in engine computes the component exactly, so it is left to it: one conjunct that
    is read-once over single draws (children of an and/or that share a draw only when they compare one
    scalar variable, which is measured exactly), every comparison decided exactly; or several conjuncts
    over one scalar variable (what ``bounds`` evaluates whole)."""
    atoms = [plan.atoms[a] for a in ids]
    if any(a.kind == Kind.OPAQUE or not a.exact or len(a.draws) != 1 or -1 in a.draws for a in atoms):
        return False
    if len(comp.members) > 1:
        return all(_scalar(a) for a in atoms) and len({dir_key(a) for a in atoms}) == 1 \
            and len(atoms) <= EXACT_1D_MAX_ATOMS
    memo: dict[int, tuple[frozenset[int], bool]] = {}  # (draws, every atom below is scalar)
    stack: list[tuple[Formula, bool]] = [(comp.formula, False)]
    visits = 0
    while stack:
        g, done = stack.pop()
        if id(g) in memo:
            continue
        visits += 1
        if visits > READ_ONCE_LIMIT:
            return False
        if isinstance(g, AtomRef):
            memo[id(g)] = (plan.atoms[g.id].draws, _scalar(plan.atoms[g.id]))
        elif isinstance(g, DetRef):
            memo[id(g)] = (frozenset(), True)
        else:
            kids = (g.child,) if isinstance(g, Not) else g.children
            if not done:
                stack.append((g, True))
                stack.extend((c, False) for c in kids if id(c) not in memo)
                continue
            ds = [memo[id(c)] for c in kids]
            if isinstance(g, (And, Or)):
                for grp in independent_groups([d for d, _ in ds]):
                    if len(grp) > 1 and (len(frozenset().union(*(ds[i][0] for i in grp))) > 1
                                         or not all(ds[i][1] for i in grp)):
                        return False
            memo[id(g)] = (frozenset().union(*(d for d, _ in ds)), all(sc for _, sc in ds))
    return True


def _cone(nodes: list[Node], roots: tuple[int, ...]) -> list[int] | None:
    """The random nodes the roots depend on (themselves included), ascending; None above MAX_CONE."""
    seen: set[int] = set()
    stack = [r for r in roots if nodes[r].level == RANDOM]
    while stack:
        r = stack.pop()
        if r in seen:
            continue
        seen.add(r)
        if len(seen) > MAX_CONE:
            return None
        stack.extend(a for a in nodes[r].args if nodes[a].level == RANDOM and a not in seen)
    return sorted(seen)


def _classify(plan: Plan, cone: list[int], members: set[int]) -> tuple[set[int], set[int]]:
    """The enumerable nodes of the cone, and which of them are pseudo-Bernoullis."""
    nodes = plan.ir.nodes
    readers: dict[int, list[int]] = {}
    for v in cone:
        for a in nodes[v].args:
            if nodes[a].level == RANDOM:
                readers.setdefault(a, []).append(v)
    enum: set[int] = set()
    pseudo: set[int] = set()
    budget = [PRIVACY_BUDGET]
    for v in cone:
        n = nodes[v]
        rargs = [a for a in n.args if nodes[a].level == RANDOM]
        if (_discrete_op(n) or n.op in VEC) and all(a in enum for a in rargs):
            enum.add(v)
        elif n.type == "bool" and v in plan.node_formula and _private(nodes, v, readers, members, budget):
            enum.add(v)
            pseudo.add(v)
    return enum, pseudo


def _private(nodes: list[Node], v: int, readers: dict[int, list[int]], members: set[int],
             budget: list[int]) -> bool:
    """Whether the random ancestors of v hold no discrete draw and are read only by v and each other (and
    none is a member of the component). Each visit costs budget; once spent, no more are found."""
    anc: set[int] = set()
    stack = [a for a in nodes[v].args if nodes[a].level == RANDOM]
    if not stack:
        return False
    while stack:
        a = stack.pop()
        if a in anc:
            continue
        budget[0] -= 1
        if budget[0] < 0 or _discrete_op(nodes[a]) or a in members:
            return False
        anc.add(a)
        stack.extend(b for b in nodes[a].args if nodes[b].level == RANDOM and b not in anc)
    return all(r == v or r in anc for a in anc for r in readers.get(a, ()))


def build(ctx: Context, comp: Component) -> ComponentMethod | None:
    """The forward pass of a component of Bernoulli and Poisson draws, or None (see the module docstring)."""
    plan = ctx.plan
    nodes = plan.ir.nodes
    ids = atom_set(comp.formula)
    draws = frozenset().union(*(plan.atoms[a].draws for a in ids))
    if -1 not in draws and not any(_discrete_op(nodes[d]) for d in draws if 0 <= d < len(nodes)):
        return None
    if _builtin_exact(plan, comp, ids):
        return None
    cone = _cone(nodes, comp.nodes)
    if cone is None:
        return None
    members = {m for m in comp.nodes if nodes[m].level == RANDOM}
    enum, pseudo = _classify(plan, cone, members)
    if not members <= enum:
        return None
    # the nodes the members need: a pseudo-Bernoulli is a draw of its own, its ancestors are not needed
    needed: set[int] = set()
    stack = sorted(members)
    while stack:
        v = stack.pop()
        if v in needed:
            continue
        needed.add(v)
        if v not in pseudo:
            stack.extend(a for a in nodes[v].args if nodes[a].level == RANDOM and a not in needed)
    order = sorted(needed)
    if not any(_discrete_op(nodes[v]) for v in order):
        return None
    steps, slots, acc = _schedule(plan, order, pseudo, members, comp.negated)
    pseudo_list = [v for v in order if v in pseudo]
    if any(plan.atoms[a].kind == Kind.OPAQUE for v in pseudo_list for a in atom_set(plan.node_formula[v])):
        return None  # a pseudo-Bernoulli the built-in engine cannot bound: another method (hierarchical) may
    fb = ctx.formula_bounds([plan.node_formula[v] for v in pseudo_list]) if pseudo_list else None
    index = {v: i for i, v in enumerate(pseudo_list)}
    steps = [Step(s.kind, s.node, s.fn, s.args, s.out, s.live, s.bools, s.may_merge, index.get(s.node, -1))
             for s in steps]
    finals = ((acc, -1),) + tuple((-1, m) for m in comp.nodes if nodes[m].level != RANDOM)
    return DiscreteMethod(plan, steps, max(1, slots), finals, comp.negated, fb)


def _literal(negated: bool) -> tuple[Callable[..., Any], Callable[..., Any]]:
    """The accumulator's operators: the first member's literal, and acc AND the next member's literal."""
    if negated:
        return (lambda v: v == 0), (lambda acc, v: np.logical_and(acc, v == 0))
    return (lambda v: v != 0), (lambda acc, v: np.logical_and(acc, v != 0))


ACC = -1  # the accumulator's key among the scheduled nodes


def _schedule(plan: Plan, order: list[int], pseudo: set[int], members: set[int],
              negated: bool) -> tuple[list[Step], int, int]:
    """Steps in program order with columns allocated by liveness (a column is reused once its node is
    read for the last time). Right after each random member, an accumulator column takes the AND of the
    members' literals so far, so a member's column dies as soon as the program stops reading it. Returns
    the steps, the number of columns and the accumulator's column."""
    nodes = plan.ir.nodes
    first, more = _literal(negated)
    items: list[int] = []  # node ids; ACC - 1 - m: the accumulator step after member m
    for v in order:
        items.append(v)
        if v in members:
            items.append(ACC - 1 - v)
    end = len(items)
    reads: dict[int, tuple[int, ...]] = {}
    seen_acc = False
    for it in items:
        if it >= 0:
            reads[it] = () if it in pseudo else tuple(nodes[it].args)
        else:
            m = ACC - 1 - it
            reads[it] = (ACC, m) if seen_acc else (m,)
            seen_acc = True
    pos = {it: i for i, it in enumerate(items)}
    last = {it: pos[it] for it in items if it >= 0}
    last[ACC] = end
    for it in items:
        for a in reads[it]:
            if a in last:
                last[a] = max(last[a], pos[it])
    free: list[int] = []
    slots = 0
    slot_of: dict[int, int] = {}
    live: dict[int, int] = {}  # key -> slot, the columns live now
    died = False
    steps: list[Step] = []
    for i, it in enumerate(items):
        key = it if it >= 0 else ACC
        if it >= 0:
            n = nodes[it]
            kind = PSEUDO if it in pseudo else DRAWS.get(n.op, OP)
            fn: Callable[..., Any] | None = VEC[n.op] if kind == OP else None
        else:
            kind, fn = OP, (more if len(reads[it]) == 2 else first)
        args: tuple[Arg, ...] = tuple((slot_of[a], -1) if a == ACC or nodes[a].level == RANDOM else (-1, a)
                                      for a in reads[it])
        cols = sorted(live.items(), key=lambda kv: kv[1]) if kind != OP else []  # what a merge compares
        snap = tuple(s for _, s in cols), tuple(u == ACC or nodes[u].type == "bool" for u, _ in cols)
        may_merge = died and kind != OP
        if kind != OP:
            died = False
        for a in set(reads[it]):
            if a in live and last[a] == i:
                free.append(live.pop(a))
                died = True
        if free:
            out = free.pop()
        else:
            out = slots
            slots += 1
        slot_of[key] = out
        live[key] = out
        steps.append(Step(kind, it, fn, args, out, snap[0], snap[1], may_merge))
    return steps, slots, slot_of.get(ACC, -1)
