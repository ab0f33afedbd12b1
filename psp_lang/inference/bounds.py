"""Certified bounds: a plan and parameter values in, an interval [lower, upper] on Pr(True) out.

Every number here is a bound, never an estimate. The conjuncts of the top-level AND are grouped into
independent components (disjoint draws), whose bounds multiply. A component is bounded
- whole (``templates`` + ``evaluate``): exact on one scalar variable or two Gaussian directions
  (``exact``), products of independent parts and Frechet bounds of dependent ones (``hunter``);
- on a grid (``grid``) when its atoms are not affine but depend on at most two Gaussian dimensions;
- exactly as a convex polygon (``planar``, ``polygon``; the angular Hunter bound where that cannot certify) when
  every conjunct is a Gaussian literal, or a conjunction of them, in one 2-D plane;
- else by Hunter's second-order bound along a maximum-weight spanning forest of candidate pairs of its
  conjuncts (chosen per query from pairs chosen here: near in source order, within and across the unrolled
  source constraints), and second-order lower bounds on the union of failures (``hunter``).
This module decides which (``build_bound_plan``, once per plan) and runs it (``compute_bounds_batch``).
"""

from __future__ import annotations

import math
import time
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import cast

import numpy as np

from .. import diagnostics as D
from ..limits import DEFAULT_BUDGET, DEFAULT_TOLERANCE
from . import blocks, branch, condition, convolve, discrete, hierarchical, markov, markov2, polytope, state2d
from .covariance import CovTables
from .evaluate import GuardedLiteral, TemplateEval
from .formula import (
    EXACT_1D_MAX_ATOMS,
    And,
    Formula,
    Kind,
    Or,
    atom_set,
    independent_groups,
    memo_scope,
    tree_size,
)
from .grid import grid_bounds, grid_vars
from .hunter import candidate_pairs, hunter_tree, worth_extra
from .methods import Builder, Component, ComponentMethod, Context, PlanBounds
from .overflow import OverflowCheck
from .plan import Plan
from .planar import PlanarBounds, PlanarInfo, planar_bounds, planar_info
from .templates import Template, dir_key, formula_draws, make_templates

#: the certified methods tried, in order, on each component before the built-in kinds (see ``methods``)
BUILDERS: list[Builder] = [markov.build, markov2.build, state2d.build, discrete.build, convolve.build, hierarchical.build, branch.build,
                           condition.build, polytope.build, blocks.build]

#: the builders that decline every component ``_gauss_one_dim`` accepts (each needs several directions,
#: non-Gaussian draws or opaque atoms; checked on the whole test suite): those components skip them
_DECLINE_ONE_DIM = frozenset((markov.build, discrete.build, convolve.build, hierarchical.build, branch.build,
                              condition.build, polytope.build, blocks.build))

PAIR_NEGLIGIBLE = 1e-13  # pairs whose failure bounds are below this are not evaluated (costs < 1e-13 each)
MAX_FORMULA_TREE = 2_000_000  # a component whose formula, expanded as a tree, is larger is not templated ...
MAX_SHARED_TREE = 10_000  # ... nor one above this that is more than twice its DAG (sub-formulas read twice)
MAX_PARTS = 10  # components a single query's answer lists (the widest)
REFINE_GROWTH = 4.0  # a level costs about this many times the one before it (methods multiply cells by 4)

Bounds = tuple[np.ndarray, np.ndarray]


@dataclass(frozen=True)
class TemplateSet:
    """Formulas grouped into templates, and where each formula's (p_lo, q_lo) goes: per template, the rows
    to take and the slots to put them in."""

    templates: list[Template]
    parts: list[tuple[int, np.ndarray, np.ndarray]]  # (template, its rows, their slots)
    size: int  # the number of slots
    lean: list[GuardedLiteral | None] = field(default_factory=list)  # per template: its lean form, if any
    direct: bool = False  # one template whose rows fill the slots in order: its (p_lo, q_lo) are the result

    @staticmethod
    def of(plan: Plan, cov: CovTables, formulas: list[Formula], slots: list[int] | None = None,
           size: int | None = None) -> TemplateSet:
        """The templates of some formulas; formula k fills slot slots[k] (default: k) of size slots."""
        templates, where = make_templates(plan, cov, formulas)
        by_t: dict[int, tuple[list[int], list[int]]] = defaultdict(lambda: ([], []))
        for k, (ti, row) in enumerate(where):
            by_t[ti][0].append(row)
            by_t[ti][1].append(slots[k] if slots is not None else k)
        parts = [(ti, np.array(rows, dtype=np.int64), np.array(dest, dtype=np.int64))
                 for ti, (rows, dest) in sorted(by_t.items())]
        n = size if size is not None else len(where)
        direct = len(parts) == 1 and len(parts[0][1]) == n and bool(np.array_equal(parts[0][1], np.arange(n))) \
            and bool(np.array_equal(parts[0][2], np.arange(n)))
        return TemplateSet(templates, parts, n, [GuardedLiteral.of(plan, t) for t in templates], direct)

    def bounds(self, plan: Plan, vals: np.ndarray, notes: set[str],
               need: np.ndarray | None = None, deadline: float | None = None) -> Bounds:
        """(B, size) arrays of p_lo and q_lo. With need, only the slots with need[slot] are evaluated; the
        others get (0, 0), which is always a valid pair of lower bounds. Past ``deadline`` (a
        time.perf_counter()), the templates not yet evaluated are left at (0, 0) too, with a note."""
        B = vals.shape[0]
        if self.direct and need is None:  # the loop below, less its scatter (every row to its own slot)
            return self._one(plan, self.templates[0], self.lean[0] if self.lean else None, vals, notes)
        p = np.zeros((B, self.size))
        q = np.zeros((B, self.size))
        for k, (ti, rows, dest) in enumerate(self.parts):
            if deadline is not None and k and time.perf_counter() > deadline:
                notes.add(D.bound_pairs_cut(len(self.parts) - k, len(self.parts)))
                break
            t = self.templates[ti]
            lean = self.lean[ti] if self.lean else None
            if need is not None:
                sel = need[dest]
                if not sel.any():
                    continue
                if not sel.all():
                    t, lean = t.subset(rows[sel]), None
                    rows, dest = np.arange(int(sel.sum())), dest[sel]
            pr, qr = self._one(plan, t, lean, vals, notes)
            p[:, dest] = pr[:, rows]
            q[:, dest] = qr[:, rows]
        return p, q

    @staticmethod
    def _one(plan: Plan, t: Template, lean: GuardedLiteral | None, vals: np.ndarray, notes: set[str]) -> Bounds:
        """One template's (p_lo, q_lo), (B, instances): by its lean form where that takes the instances,
        one vector expression; the instances it leaves (and a template without one) the general way."""
        B = vals.shape[0]
        if lean is not None:
            pr, qr, rest = lean.run(vals)
            pr, qr = pr.reshape(B, -1), qr.reshape(B, -1)
            if len(rest):
                ps, qs = TemplateEval(plan, t.subset(rest), vals, notes).run()
                pr[:, rest], qr[:, rest] = ps.reshape(B, -1), qs.reshape(B, -1)
            return pr, qr
        pr, qr = TemplateEval(plan, t, vals, notes).run()
        return pr.reshape(B, -1), qr.reshape(B, -1)


@dataclass(frozen=True)
class ChainPart:
    """One component bounded from its single and pair failures (``hunter.hunter_tree``)."""

    comp: int
    mem: np.ndarray  # its conjuncts
    sel: np.ndarray  # its pairs (columns of Chains.pairs)
    la: np.ndarray  # per pair, the position in mem of its first conjunct ...
    lb: np.ndarray  # ... and of its second


@dataclass(frozen=True)
class Chains:
    """The components bounded by Hunter's bound over a maximum-weight forest of candidate pairs of their
    conjuncts (planar components: the source-order chain, a fallback for singular planes)."""

    conjuncts: TemplateSet  # the conjuncts of chained and planar components (slots: conjunct index)
    pairs: TemplateSet  # candidate pairs of those conjuncts, as a OR b (q_lo: both fail; 1 - p_lo: at most)
    pair_a: np.ndarray  # first conjunct of each pair
    pair_b: np.ndarray  # second conjunct of each pair
    chain_edge: np.ndarray  # per pair: it joins consecutive conjuncts of its component (evaluated first)
    members: list[ChainPart]
    any_plain: bool  # some component is chained and not planar (else the chains are planar fallbacks)


@dataclass(frozen=True)
class BoundPlan:
    """What a query reads: independent components of conjuncts and how each is bounded.

    A component is evaluated whole (templates, exact where possible), on a grid (non-affine atoms over at most
    two Gaussian dimensions), as an exact polygon (planar; the angular Hunter bound where that cannot
    certify), or by Hunter's bound along the chain of consecutive conjuncts (also the fallback for a planar
    component whose plane is singular).
    """

    plan: Plan
    comp_members: list[list[int]]  # conjunct indices of each component
    comp_formulas: list[Formula]
    whole: TemplateSet  # the components evaluated whole (slots: component index)
    single_comp: np.ndarray  # one-conjunct whole components ...
    single_conj: np.ndarray  # ... and their conjunct (for --explain)
    chains: Chains
    planar: dict[int, PlanarInfo]  # planar components (polygons): their index arrays
    grids: dict[int, list[int]]  # grid components: their Gaussian variables
    methods: dict[int, ComponentMethod]  # components taken by a method of BUILDERS
    kinds: list[str]  # per component, the name of the method that bounds it
    cut: list[int]  # components too large to template: [0, 1] with a note
    overflow: OverflowCheck | None = None  # the chance that the program's arithmetic overflows
    singles: bool = False  # every component one conjunct, evaluated whole, in conjunct order (the query's
    # lean path: component k is conjunct k, no other kind to run)
    explain_cache: dict[str, TemplateSet] = field(default_factory=dict)  # built on first use (--explain)


def build_bound_plan(plan: Plan) -> BoundPlan:
    """Decide, once per plan, how each independent component of the conjuncts is bounded (see BoundPlan)."""
    with memo_scope():  # the builders and the templates each read the same formulas' atoms and sizes
        return _build_bound_plan(plan)


def _build_bound_plan(plan: Plan) -> BoundPlan:
    conj = [f for f, _ in plan.conjuncts]
    members = independent_groups([formula_draws(plan, f) for f in conj])
    kinds = []
    comp_formulas: list[Formula] = []
    pairs: list[tuple[int, int]] = []
    pair_comp = []
    planar_infos: dict[int, PlanarInfo] = {}
    grids: dict[int, list[int]] = {}
    taken: dict[int, ComponentMethod] = {}
    cov = CovTables.of(plan)
    ctx = Context(plan, lambda fs: TemplateSet.of(plan, cov, fs), _plan_bounds)
    for ci, mem in enumerate(members):
        cf: Formula = conj[mem[0]] if len(mem) == 1 else And(tuple(conj[i] for i in mem))
        comp_formulas.append(cf)
        comp = Component(ci, tuple(mem), cf, tuple(plan.conjuncts[i][1] for i in mem), plan.negated)
        # a component the built-in exact method measures exactly (one Gaussian direction) is not offered to
        # the builders known to decline it (Figure 2's 10,000 one-step components); any other builder is
        offers = [b for b in BUILDERS if b not in _DECLINE_ONE_DIM] if _gauss_one_dim(plan, cf) else BUILDERS
        method = None if plan.formula_only else next((m for m in (b(ctx, comp) for b in offers) if m is not None),
                                                     None)
        if method is not None:
            kinds.append("method")
            taken[ci] = method
            continue
        tree, dag = tree_size(cf, MAX_FORMULA_TREE)
        if tree > MAX_FORMULA_TREE or (tree > MAX_SHARED_TREE and tree > 2 * dag):
            kinds.append("cut")
            continue
        atom_ids = sorted(atom_set(cf))
        atoms = [plan.atoms[a] for a in atom_ids]
        if any(a.kind == Kind.OPAQUE for a in atoms):
            gv = grid_vars(plan, cf, atom_ids)
            if gv is not None:  # not affine, but over at most two Gaussian dimensions: integrate on a grid
                kinds.append("grid")
                grids[ci] = gv
                continue
        dirs = {dir_key(a) for a in atoms}
        one_dim = len(dirs) == 1 and all(a.kind in (Kind.GAUSS, Kind.OTHER) for a in atoms) \
            and len(atoms) <= EXACT_1D_MAX_ATOMS
        planar = planar_info(plan, [conj[i] for i in mem]) if len(mem) > 1 and not one_dim else None
        if len(mem) == 1 or one_dim:
            kinds.append("whole")
        elif planar is not None:
            kinds.append("planar")
            planar_infos[ci] = planar
            for a, b in zip(mem, mem[1:]):  # the source-order chain: a fallback for singular planes
                pairs.append((a, b))
                pair_comp.append(ci)
        else:
            kinds.append("chain")
            for x, y in _chain_candidates(plan, mem):
                pairs.append((mem[x], mem[y]))
                pair_comp.append(ci)
    whole = [comp_formulas[i] for i, k in enumerate(kinds) if k == "whole"]
    whole_ids = [i for i, k in enumerate(kinds) if k == "whole"]
    chained = sorted({i for ci, k in enumerate(kinds) if k in ("chain", "planar") for i in members[ci]})
    singles = [(ci, m[0]) for ci, m in enumerate(members) if len(m) == 1 and kinds[ci] == "whole"]
    single_comp, single_conj = (np.array(v, dtype=np.int64) for v in zip(*singles)) if singles else \
        (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
    pc = np.array(pair_comp, dtype=np.int64)
    pa, pb = np.array([x for x, _ in pairs], dtype=np.int64), np.array([y for _, y in pairs], dtype=np.int64)
    chains = []
    edge = np.zeros(len(pairs), dtype=bool)
    for ci, k in enumerate(kinds):
        if k in ("chain", "planar"):
            mem_a, sel = np.array(members[ci], dtype=np.int64), np.flatnonzero(pc == ci)
            c = ChainPart(ci, mem_a, sel, np.searchsorted(mem_a, pa[sel]), np.searchsorted(mem_a, pb[sel]))
            edge[sel] = c.lb - c.la == 1
            chains.append(c)
    any_plain = "chain" in kinds

    def conj_templates() -> TemplateSet:
        return TemplateSet.of(plan, cov, [conj[i] for i in chained], chained, len(conj))

    def pair_templates() -> TemplateSet:
        return TemplateSet.of(plan, cov, [Or((conj[a], conj[b])) for a, b in pairs])

    # only planar components: their chains are a fallback for a singular plane, built if a query meets one
    chain_plan = Chains(
        conjuncts=conj_templates() if any_plain else _lazy_templates(conj_templates),
        pairs=pair_templates() if any_plain else _lazy_templates(pair_templates),
        pair_a=pa, pair_b=pb, chain_edge=edge, members=chains, any_plain=any_plain)
    return BoundPlan(plan=plan, comp_members=members, comp_formulas=comp_formulas,
                     whole=TemplateSet.of(plan, cov, whole, whole_ids, len(members)), single_comp=single_comp,
                     single_conj=single_conj, chains=chain_plan, planar=planar_infos, grids=grids,
                     methods=taken, kinds=[_kind_name(k, taken.get(i)) for i, k in enumerate(kinds)], cut=[i for i, k in enumerate(kinds) if k == "cut"],
                     overflow=OverflowCheck.of(plan),
                     singles=all(k == "whole" for k in kinds) and len(singles) == len(members) == len(conj)
                     and bool(np.array_equal(single_comp, np.arange(len(members))))
                     and bool(np.array_equal(single_conj, np.arange(len(conj)))))


class _LazyTemplates:
    """A TemplateSet built on first use: reading any of its attributes builds it (once)."""

    def __init__(self, build: Callable[[], TemplateSet]) -> None:
        self._build = build
        self._built: TemplateSet | None = None

    def __getattr__(self, name: str) -> object:
        if self._built is None:
            self._built = self._build()
        return getattr(self._built, name)


def _lazy_templates(build: Callable[[], TemplateSet]) -> TemplateSet:
    """A stand-in for ``build()`` that builds it when first read (see _LazyTemplates)."""
    return cast(TemplateSet, _LazyTemplates(build))


def _gauss_one_dim(plan: Plan, f: Formula) -> bool:
    """Whether the built-in kinds measure f exactly as a "whole" component on one Gaussian direction: every
    atom a Gaussian comparison of one direction (at most EXACT_1D_MAX_ATOMS), the formula not cut for size."""
    tree, dag = tree_size(f, MAX_FORMULA_TREE)
    if tree > MAX_FORMULA_TREE or (tree > MAX_SHARED_TREE and tree > 2 * dag):
        return False
    ids = atom_set(f)
    if not ids or len(ids) > EXACT_1D_MAX_ATOMS:
        return False
    atoms = [plan.atoms[a] for a in ids]
    return all(a.kind == Kind.GAUSS for a in atoms) and len({dir_key(a) for a in atoms}) == 1


def _chain_candidates(plan: Plan, mem: list[int]) -> np.ndarray:
    """Candidate pairs (positions in mem) for a chain component's tree: see ``hunter.candidate_pairs``. A
    conjunct's group is the source constraint it was unrolled from (its IR node's span); its direction class
    the directions its atoms compare."""
    groups = [(plan.ir.nodes[plan.conjuncts[i][1]].span.start, plan.ir.nodes[plan.conjuncts[i][1]].span.end)
              for i in mem]
    dirs = [frozenset(dir_key(plan.atoms[a]) for a in atom_set(plan.conjuncts[i][0])) for i in mem]
    return candidate_pairs(groups, dirs)


def _kind_name(kind: str, method: ComponentMethod | None) -> str:
    if method is not None:
        return method.name
    return {"whole": "exact", "chain": "hunter-chain", "planar": "exact-polygon", "cut": "none"}.get(kind, kind)


@dataclass(frozen=True)
class Part:
    """One independent component of a query's answer: its method and its own interval (for a program that is
    an OR: a group of its disjuncts, and the interval of their OR)."""

    method: str
    lower: float
    upper: float
    node: int  # the IR node of its first conjunct
    conjuncts: int


def _plan_bounds(plan: Plan) -> PlanBounds:
    """A sub-plan's bounds as a function of its value tables (see methods.Context)."""
    bp = build_bound_plan(plan)

    def run(vals: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[str]]:
        b = compute_bounds_batch(bp, vals, Settings(tolerance=1.0))
        return b.lower, b.upper, b.notes

    return run


@dataclass
class BoundResult:
    """The bounds of one query."""

    lower: float
    upper: float
    fail_upper: float  # 1 - lower, computed directly (keeps digits when lower is near 1)
    method: str
    notes: list[str]
    conjunct_fail: np.ndarray  # per conjunct: an upper bound on Pr(that conjunct fails)
    parts: list[Part] = field(default_factory=list)  # the components, widest first (at most MAX_PARTS) ...
    parts_of: Callable[[], list[Part]] | None = field(default=None, repr=False)  # ... or how to list them

    #: the failure bounds of conjuncts the methods did not give one for (NaN in conjunct_fail), on demand
    fail_of: Callable[[], np.ndarray] | None = field(default=None, repr=False)

    def widest(self) -> list[Part]:
        """The components, widest first (at most MAX_PARTS)."""
        return self.parts_of() if self.parts_of is not None and not self.parts else self.parts

    def risk_fail(self) -> np.ndarray:
        """Per conjunct, an upper bound on Pr(it fails), for --explain (NaN: none known)."""
        if self.fail_of is None:
            return self.conjunct_fail
        return np.where(np.isnan(self.conjunct_fail), self.fail_of(), self.conjunct_fail)


@dataclass
class BatchBounds:
    """The bounds of B queries (arrays over the batch)."""

    lower: np.ndarray
    upper: np.ndarray
    fail_upper: np.ndarray
    method: str
    notes: list[str]
    conjunct_fail: np.ndarray  # (B, conjuncts)
    comp_p: np.ndarray | None = None  # (B, components): lower bounds on Pr(component true) ...
    comp_q: np.ndarray | None = None  # ... and on Pr(component false)


@dataclass(frozen=True)
class Settings:
    """When refinement stops: the width is under ``tolerance``, or (``stop="verdict"``) the verdict at
    ``threshold`` is decided, or ``budget`` seconds are spent (then the best interval so far is returned
    with a note). Only methods with several levels refine; the others answer once."""

    budget: float = DEFAULT_BUDGET
    tolerance: float = DEFAULT_TOLERANCE
    stop: str = "width"  # "width" | "verdict"
    threshold: float = 0.95
    deadline: float | None = None  # a time.perf_counter() by which to stop (default: budget from now)


def compute_bounds(bp: BoundPlan, vals: np.ndarray, settings: Settings | None = None) -> BoundResult:
    """Bounds for one value table (1-d). The widest components (``parts``) are listed on first use
    (``BoundResult.widest``), not here: most queries never read them."""
    b = compute_bounds_batch(bp, vals[None, :], settings)
    comp_p, comp_q = b.comp_p, b.comp_q
    return BoundResult(float(b.lower[0]), float(b.upper[0]), float(b.fail_upper[0]), b.method, b.notes,
                       b.conjunct_fail[0], [],
                       (lambda: _widest(bp, comp_p[0], comp_q[0])) if comp_p is not None and comp_q is not None
                       else None, (lambda: _method_conjunct_fail(bp, vals)) if bp.methods else None)


def _method_conjunct_fail(bp: BoundPlan, vals: np.ndarray) -> np.ndarray:
    """Per conjunct of the components a method took, an upper bound on Pr(it fails) from the template
    evaluator (1 - its p_lo; NaN elsewhere), for --explain: the methods bound whole components only.
    The templates are built on first use and kept with the plan."""
    plan = bp.plan
    out = np.full(len(plan.conjuncts), np.nan)
    if plan.negated:  # the conjuncts are negated disjuncts: --explain lists no risks
        return out
    ts = bp.explain_cache.get("conjuncts")
    if ts is None:
        cols = [i for ci in bp.methods if len(bp.comp_members[ci]) > 1 for i in bp.comp_members[ci]]
        small = []  # only conjuncts cheap to template (a state machine's step reads its whole history)
        for i in cols:
            tree, dag = tree_size(plan.conjuncts[i][0], MAX_SHARED_TREE)
            if tree <= MAX_SHARED_TREE and tree <= 2 * dag:
                small.append(i)
        ts = TemplateSet.of(plan, CovTables.of(plan), [plan.conjuncts[i][0] for i in small], small, len(plan.conjuncts))
        bp.explain_cache["conjuncts"] = ts
    cols = [int(c) for _, _, dest in ts.parts for c in dest]
    if not cols:
        return out
    p, _ = ts.bounds(plan, vals[None, :], set())
    out[cols] = np.clip(1.0 - p[0, cols], 0.0, 1.0)
    return out


def _widest(bp: BoundPlan, p: np.ndarray, q: np.ndarray) -> list[Part]:
    """The components of one query, widest first, then the least safe (at most MAX_PARTS)."""
    parts = []
    if bp.plan.negated:
        p, q = q, p  # of the disjuncts
    for ci in np.lexsort((p, np.round(p + q, 12)))[:MAX_PARTS]:
        if p[ci] + q[ci] < 1.0 or len(p) > 1:
            mem = bp.comp_members[ci]
            parts.append(Part(bp.kinds[ci], float(p[ci]), float(1.0 - q[ci]), bp.plan.conjuncts[mem[0]][1],
                              len(mem)))
    return parts


def compute_bounds_batch(bp: BoundPlan, vals: np.ndarray, settings: Settings | None = None) -> BatchBounds:
    """Bounds for B value tables at once: vals has shape (B, det table size)."""
    t0 = time.perf_counter()
    settings = settings or Settings()
    plan = bp.plan
    notes: set[str] = set(plan.cut_notes)
    spent: dict[int, float] = {}
    deadline = settings.deadline if settings.deadline is not None else t0 + settings.budget
    comp_p, comp_q, conj_fail, methods = _components(bp, vals, notes, spent, deadline)
    if bp.methods:
        _refine(bp, vals, comp_p, comp_q, settings, notes, t0, spent)
    if comp_p.size == 1:  # (one value: the same sum and test in Python floats)
        blank = [0] if float(comp_p[0, 0]) + float(comp_q[0, 0]) < 1e-12 else []
    else:
        low = comp_p + comp_q < 1e-12
        blank = np.flatnonzero(np.any(low, axis=0)).tolist() if low.any() else []
    for ci in blank[:MAX_PARTS]:  # a part left [0, 1] always says where, when no note names its line yet
        line = plan.ir.nodes[plan.conjuncts[bp.comp_members[ci][0]][1]].span.line
        if not any(f"line {line}" in n for n in notes):
            notes.add(D.part_unbounded(line, bp.kinds[ci]))
    lower, upper, fail_upper = _combine(plan, comp_p, comp_q, notes)
    if bp.overflow is not None and not bp.overflow.clear(vals):
        lower, upper, fail_upper = _widen_overflow(bp.overflow, vals, lower, upper, fail_upper, comp_p, comp_q,
                                                   notes)
    return BatchBounds(lower, upper, fail_upper, _method_name(frozenset(methods), bool(notes)), sorted(notes),
                       conj_fail, comp_p, comp_q)


_METHOD_NAMES: dict[tuple[frozenset[str], bool], str] = {}


def _method_name(methods: frozenset[str], noted: bool) -> str:
    """The method a query's answer names, from the methods its components used and whether notes widened
    it (kept per pair: a plan's queries name few)."""
    got = _METHOD_NAMES.get((methods, noted))
    if got is not None:
        return got
    hunter = sorted(m for m in methods if m.startswith("hunter"))
    named = sorted(methods - {"exact", "partial", "grid"} - set(hunter))
    if hunter or named or "grid" in methods:
        method = " + ".join(hunter + (["grid"] if "grid" in methods else []) + named) \
            + (" x exact" if "exact" in methods else "")
    else:
        method = "exact" if not noted else "frechet"
    if noted and "partial" not in method:
        method += " (widened)"
    if len(_METHOD_NAMES) < 4096:
        _METHOD_NAMES[(methods, noted)] = method
    return method


def _components(bp: BoundPlan, vals: np.ndarray, notes: set[str], spent: dict[int, float],
                deadline: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, set[str]]:
    """Every component's (p_lo, q_lo), shape (B, components), at the first level of its method; the
    conjuncts' failure bounds (for --explain); the methods used. ``spent`` gets each method's seconds.
    Past ``deadline``, the pairs of Hunter's chains not yet evaluated are left out (sound, noted)."""
    plan = bp.plan
    B = vals.shape[0]
    comp_p, comp_q = bp.whole.bounds(plan, vals, notes)
    if bp.singles:  # what the steps below compute when every component is a single whole conjunct
        return comp_p, comp_q, 1.0 - comp_p, ({"exact" if not notes else "partial"} if bp.whole.templates else set())
    conj_fail = np.full((B, len(plan.conjuncts)), np.nan)
    if len(bp.single_comp):
        conj_fail[:, bp.single_conj] = 1.0 - comp_p[:, bp.single_comp]
    methods = set()
    if bp.whole.templates:
        methods.add("exact" if not notes else "partial")
    planar: dict[int, PlanarBounds] = {}
    for ci, info in bp.planar.items():
        planar[ci] = pb = planar_bounds(info, vals)
        methods.add("exact-polygon")
        if not np.all(pb.exact | pb.degenerate):
            methods.add("hunter-angular")
    ch = bp.chains
    if ch.any_plain or any(bool(np.any(r.degenerate)) for r in planar.values()):
        cp, cq = ch.conjuncts.bounds(plan, vals, notes)
        pp, pq = _chain_pairs(bp, vals, notes, cp, deadline)
    for c in ch.members:
        ci = c.comp
        if ci in planar and not np.any(planar[ci].degenerate):
            continue
        comp_p[:, ci], comp_q[:, ci], conj_fail[:, c.mem] = hunter_tree((cp, cq), (pp, pq), c.mem, c.sel, c.la, c.lb)
        if ci not in planar:
            methods.add("hunter-chain")
    if bp.grids:
        for ci, gv in bp.grids.items():
            for row in range(B):
                comp_p[row, ci], comp_q[row, ci] = grid_bounds(plan, bp.comp_formulas[ci], gv, vals[row], notes)
            if np.any(comp_p[:, ci] + comp_q[:, ci] < 1e-9):  # no cell decided: say which comparison
                atom = plan.atoms[min(atom_set(bp.comp_formulas[ci]))]
                notes.add(D.grid_undecided(plan.ir.nodes[atom.node].span.line))
        methods.add("grid")
    for ci, m in bp.methods.items():
        t0 = time.perf_counter()
        comp_p[:, ci], comp_q[:, ci] = m.bounds(vals, notes, 0)
        spent[ci] = time.perf_counter() - t0
        methods.add(m.name)
    if bp.cut:
        notes.add(D.bound_formula_too_large(MAX_SHARED_TREE))
    for ci, (pl, ql, qs, degenerate, _) in planar.items():
        mem = np.array(bp.comp_members[ci], dtype=np.int64)
        comp_p[:, ci] = np.where(degenerate, comp_p[:, ci], pl)
        comp_q[:, ci] = np.where(degenerate, comp_q[:, ci], ql)
        conj_fail[:, mem] = np.where(degenerate[:, None], conj_fail[:, mem], qs)
    for ci in list(bp.methods) + list(bp.cut):
        if len(bp.comp_members[ci]) == 1:
            conj_fail[:, bp.comp_members[ci][0]] = 1.0 - comp_p[:, ci]
    return comp_p, comp_q, conj_fail, methods


def _chain_pairs(bp: BoundPlan, vals: np.ndarray, notes: set[str], cp: np.ndarray,
                 deadline: float | None = None) -> Bounds:
    """The candidate pairs' (p_lo, q_lo), (B, pairs); those not evaluated get (0, 0). A pair can only tighten
    the bound by Pr(both fail) <= min(q_a, q_b): the negligible ones are skipped. The chains' own pairs
    (consecutive conjuncts) come first; the other candidates then only where they may tighten the tree."""
    ch, plan = bp.chains, bp.plan
    a, b = ch.pair_a, ch.pair_b
    nonnegligible = np.any(np.minimum(1.0 - cp[:, a], 1.0 - cp[:, b]) > PAIR_NEGLIGIBLE, axis=0)
    first = nonnegligible & ch.chain_edge
    pp, pq = ch.pairs.bounds(plan, vals, notes, first, deadline)
    if not ch.chain_edge.all():
        worth = np.zeros(pq.shape, dtype=bool)
        for c in ch.members:
            if c.comp not in bp.planar and not ch.chain_edge[c.sel].all():
                worth[:, c.sel] = worth_extra(np.clip(1.0 - cp[:, c.mem], 0.0, 1.0), np.clip(pq[:, c.sel], 0.0, 1.0),
                                              c.la, c.lb, PAIR_NEGLIGIBLE)
        more = np.any(worth, axis=0)
        if more.any():  # a row keeps only the pairs it asked for: its bounds do not depend on the batch
            p2, q2 = ch.pairs.bounds(plan, vals, notes, more, deadline)
            pp, pq = np.where(worth, p2, pp), np.where(worth, q2, pq)
    return pp, pq


def _combine(plan: Plan, comp_p: np.ndarray, comp_q: np.ndarray, notes: set[str]) -> tuple[np.ndarray, np.ndarray,
                                                                                        np.ndarray]:
    """Independent components multiply: (lower, upper, fail_upper) over the batch, checked and clipped.
    (1 - prod(1 - q) is computed as -expm1(sum log1p(-q)), accurate when the q are tiny, as
    hunter.one_minus_prod_1m; written out here with the ufuncs' own reduce, the query's fixed cost: both
    sums as one reduction over a (2, B, K) block, each row of K contiguous as in a (B, K) array, so numpy
    adds them in the same order; the three results in one (3, B) block, checked and clipped at once.
    Clipping ``max(upper, lower)`` after ``lower`` is the same as before it: the clip is monotone.)"""
    B, K = comp_p.shape
    if B == 1 and K == 1:
        return _combine_one(plan, float(comp_p[0, 0]), float(comp_q[0, 0]), notes)
    out = np.empty((3, B))  # lower, upper, fail_upper
    both = np.empty((2, B, K))
    with np.errstate(divide="ignore", invalid="ignore"):
        np.multiply.reduce(comp_p, axis=1, out=out[0])
        np.minimum(comp_q, 1.0, out=both[0])
        np.subtract(1.0, comp_p, out=both[1])
        np.minimum(both[1], 1.0, out=both[1])
        np.negative(both, out=both)
        np.log1p(both, out=both)
        sums = out[1:]
        np.add.reduce(both, axis=2, out=sums)
        np.expm1(sums, out=sums)
        np.negative(sums, out=sums)  # -expm1: fail_lo in out[1], fail_upper in out[2]
    np.subtract(1.0, out[1], out=out[1])
    if plan.negated:  # the program is an OR: the conjuncts were its negated disjuncts
        lower, upper = 1.0 - out[1], 1.0 - out[0]
        out[0], out[1], out[2] = lower, upper, 1.0 - lower
    # last line of defence (every input was range-checked above): never NaN, never outside [0, 1]
    if math.isnan(np.add.reduce(out, axis=None)):  # (a NaN anywhere makes the sum NaN)
        lower, upper, fail_upper = out
        nan_lo, nan_hi = np.isnan(lower), np.isnan(upper) | np.isnan(fail_upper)
        if nan_lo.any() or nan_hi.any():
            notes.add(D.bound_arith_nan())
        lower, upper = np.where(nan_lo, 0.0, lower), np.where(nan_hi, 1.0, upper)
        out[2] = np.where(nan_lo | np.isnan(fail_upper), 1.0 - lower, fail_upper)
        out[0], out[1] = lower, upper
    np.maximum(out[1], out[0], out=out[1])
    np.maximum(out, 0.0, out=out)
    np.minimum(out, 1.0, out=out)
    return out[0], out[1], out[2]


def _min(a: float, b: float) -> float:
    """np.minimum(a, b) on floats where they are not two zeros of different signs (numpy picks between
    those by its own rule): the smaller, NaN where either is NaN (as NaN, its bits unread)."""
    return a if (a <= b or a != a) else b


def _combine_one(plan: Plan, p: float, q: float, notes: set[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``_combine`` for one candidate and one component, in Python floats: the same operations in the same
    order (IEEE +, - and negation are exact or correctly rounded in Python as in numpy; min(q, 1) and
    min(1 - p, 1) written out (no signed-zero tie: the tie is at 1), where as a choice; a one-element
    product is the element, a one-element sum 0.0 + the element), log1p and expm1 by the same numpy
    ufuncs on a 2-element array, as the (2, 1, 1) block computes them, and the final clip by the very
    numpy calls of ``_combine`` on a (3, 1) block. log1p(-1) is numpy's own -inf, computed once
    (``_LOG1P_M1``): the only input that would raise a warning, so no errstate is needed."""
    a, b = -_min(q, 1.0), -_min(1.0 - p, 1.0)
    la, lb = np.log1p(np.array([a if a != -1.0 else 0.0, b if b != -1.0 else 0.0])).tolist()
    la, lb = (_LOG1P_M1 if a == -1.0 else la) + 0.0, (_LOG1P_M1 if b == -1.0 else lb) + 0.0
    ea, eb = np.expm1(np.array([la, lb])).tolist()
    lower, fail_lo, fail_upper = p, -ea, -eb
    upper = 1.0 - fail_lo
    if plan.negated:
        lower, upper = 1.0 - upper, 1.0 - lower
        fail_upper = 1.0 - lower
    nan_lo, nan_fail = lower != lower, fail_upper != fail_upper
    nan_hi = upper != upper or nan_fail
    if nan_lo or nan_hi:
        notes.add(D.bound_arith_nan())
        lower = 0.0 if nan_lo else lower
        upper = 1.0 if nan_hi else upper
        fail_upper = 1.0 - lower if (nan_lo or nan_fail) else fail_upper
    out = np.array([[lower], [upper], [fail_upper]])  # clipped by the very calls of _combine (numpy's
    np.maximum(out[1], out[0], out=out[1])  # maximum picks between signed zeros by its own rule)
    np.maximum(out, 0.0, out=out)
    np.minimum(out, 1.0, out=out)
    return out[0], out[1], out[2]


with np.errstate(divide="ignore"):
    _LOG1P_M1 = float(np.log1p(np.array([-1.0]))[0])  # numpy's log1p(-1): -inf


def _widen_overflow(check: OverflowCheck, vals: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                    fail_upper: np.ndarray, comp_p: np.ndarray, comp_q: np.ndarray,
                    notes: set[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Widen by the chance that the program's arithmetic overflows where the methods measured an affine
    form (see ``overflow``); nothing changes where that chance is 0 (every ordinary program). The
    components' own intervals (shown as parts) are widened in place by as much."""
    mass = check.mass(vals)
    if not mass.any():
        return lower, upper, fail_upper
    if np.max(mass) > 1e-12:
        notes.add(D.bound_overflow(float(np.max(mass))))
    comp_p[:] = np.maximum(comp_p - mass[:, None], 0.0)
    comp_q[:] = np.maximum(comp_q - mass[:, None], 0.0)
    return (np.maximum(lower - mass, 0.0), np.minimum(upper + mass, 1.0),
            np.minimum(fail_upper + mass, 1.0))


def _refine(bp: BoundPlan, vals: np.ndarray, comp_p: np.ndarray, comp_q: np.ndarray, settings: Settings,
            notes: set[str], t0: float, spent: dict[int, float]) -> None:
    """Refine, in place, the component that contributes most width, level by level, until every row is
    within the tolerance (or decided, for stop="verdict") or the budget would be overrun. Each level's
    (p_lo, q_lo) are lower bounds, so the elementwise max of two levels is one too: refining never loosens."""
    level = {ci: 0 for ci in bp.methods}  # spent: seconds each component's last level took
    deadline = settings.deadline if settings.deadline is not None else t0 + settings.budget
    while True:
        lower, upper, _ = _combine(bp.plan, comp_p, comp_q, set())
        open_rows = upper - lower > settings.tolerance
        if settings.stop == "verdict":
            open_rows &= (lower < settings.threshold) & (upper >= settings.threshold)
        if not open_rows.any():
            return
        width = 1.0 - comp_p[open_rows] - comp_q[open_rows]
        order = np.argsort(-np.max(width, axis=0))
        pick = next((int(ci) for ci in order if int(ci) in level
                     and level[int(ci)] + 1 < bp.methods[int(ci)].levels and np.max(width[:, ci]) > 0), None)
        if pick is None:
            return
        m = bp.methods[pick]
        now = time.perf_counter()
        if now + getattr(m, "refine_growth", REFINE_GROWTH) * spent[pick] > deadline:
            notes.add(D.bound_budget_spent(settings.budget, m.name, level[pick], m.levels,
                                           float(np.max(upper[open_rows] - lower[open_rows]))))
            return
        level[pick] += 1
        rows = np.flatnonzero(open_rows)
        p, q = m.bounds(vals[rows], notes, level[pick])
        comp_p[rows, pick] = np.maximum(comp_p[rows, pick], p)
        comp_q[rows, pick] = np.maximum(comp_q[rows, pick], q)
        spent[pick] = time.perf_counter() - now
