"""Hierarchical draws: a component in which one scalar draw U feeds another draw's argument, bounded by
splitting U's distribution into cells and bounding the conditional probability over each cell.

Detection (plan time). An *outer* draw U is a continuous scalar draw (a family with ``cdfs``, not discrete)
with deterministic arguments that some other draw's argument depends on (through deterministic operations). The IR is
copied with U's node replaced by a ``param`` node of a pseudo-parameter (node ids kept, levels recomputed:
U's descendants become deterministic where U was their only random input) and with the component's
conjunction as output; its ``Plan`` is built. The method takes the component only when every atom of that
plan is then a Gaussian comparison over scalar Gaussian draws, a comparison of one scalar draw of another
family, or a Bernoulli draw (order operators; == and != also on one scalar draw), i.e. the component *given U = u* is one the engine
bounds well, with every coefficient, threshold and draw parameter a deterministic function of (u, params).

Cells (query time). U's support is cut at quantiles j / K (and at 10^-j, 1 - 10^-j in both tails, so the
cells reaching +-inf carry negligible mass); the mass of cell k is computed from U's exact cdf at its
edges, so the edges need not be exact quantiles. Pr(F) = sum_k Pr(U in cell k) E[Pr(F | U) | cell k].

Per cell, a certified range of Pr(F | U = u) over u in the cell (route (a): interval evaluation).
1. The transformed deterministic nodes are evaluated with interval arithmetic (``operators.interval``;
   comparisons and logic three-valued) over u in [lo_k, hi_k]; the other nodes are the value table's.
   Every interval end is widened by 4 ulps relative after each operation. The program's own operations on
   a box are evaluated at its extreme points with the same double operations, and round-to-nearest is
   monotone, so the program's value lies inside; the widening covers library functions that are a few
   ulps off and the engine's own synthetic nodes. An operation with no interval meaning gives [-inf, inf].
2. Each atom's probability is bounded over the box of its inputs. The one-sided probabilities are
   monotone in each input separately, for any fixed values of the others, so the extremes over a box are
   at its corners (move one coordinate at a time to the end that does not increase / decrease the value):
   - Gaussian direction L = sum c_i Z_i (independent scalar draws), mean M = sum c_i m_i, variance
     V = sum c_i^2 v_i: Pr(L < T) = Pr(N(0, V) < D), D = T - M, is non-decreasing in D and, for fixed D,
     monotone in V (non-increasing when D > 0, non-decreasing when D <= 0, point mass V = 0 included: for
     D = 0 it is 0 at V = 0 and 1/2 above, or 1 and 1/2 for <=). So the range over the box is spanned by
     D's ends at V's ends. Above-type atoms likewise with the survival function.
   - One scalar draw X of family f compared as c X op T: with c of one sign on the cell, X op' b with
     b = T / c; Pr(X <= b) is non-decreasing in b, and for fixed b monotone in each parameter: Gamma
     non-increasing in the shape and non-decreasing in the rate (X = G / rate, G stochastically increasing
     in the shape); Exponential non-decreasing in the rate; Beta(a, b) non-increasing in a and
     non-decreasing in b (stochastically increasing in a, decreasing in b); Poisson non-increasing in the
     rate. So evaluating the family's exact ``cdfs`` at the 2^arity corners and b's ends spans the range.
   - X == b on one scalar draw: Pr(X <= b) - Pr(X < b); over the box its sup is at most sup Pr(X <= b_hi)
     - inf Pr(X < b_lo) and (b known exactly) its inf at least inf Pr(X <= b) - sup Pr(X < b); != is 1 - ==.
   - A Bernoulli draw: Pr(true) = p, in p's interval.
   The program's rounding (``Atom.exact`` false) moves the threshold by at most gamma (|T| + |M| + mag)
   (the engine's own allowance, see ``moments.standard_err``): the lower bound uses the threshold moved
   inward by that band, the upper bound outward. A parameter interval that reaches outside its family's
   rules or is not finite (the program could draw from an invalid distribution there) gives the cell
   [0, 1], with a note.
3. Atoms combine by the formula: children of and/or with disjoint draws are independent given u (their
   bounds multiply; U is the only shared randomness and it is fixed); dependent children get Frechet
   bounds, intersected for two Gaussian literals on different directions with the bivariate normal over
   the box of their standardised thresholds and correlation (see ``_bvn_pair``); literals that all
   compare one scalar variable L, whose conjunction is an intersection of
   half-lines: Pr = max(0, min Pr(above) + min Pr(below) - 1) exactly (two opposite half-lines cover the
   line or are disjoint), a function non-decreasing in each literal's probability.
4. lower = sum_k m_k lo_k and (lower bound on Pr(false)) sum_k m_k (1 - hi_k), each minus an allowance for
   the masses' and sums' rounding: the cdfs are trusted to 1e-14 absolute per edge (as the engine trusts
   them to ``SLACK``), so 2 (K + 1) 1e-14 + SLACK plus 1e-15 per formula node is subtracted.

Closed forms, as one cell of mass 1:
- U = Beta(a, b) read only by one Bernoulli draw, as its p: given u, Pr(F | u) is affine in u (F depends on
  u only through that Bernoulli, independent of every other draw), so E Pr(F | U) = Pr(F | u = a / (a + b)):
  the cell is [a/(a+b)] widened by 4 ulps.
- U = Gamma(k, rate) read only by one Poisson draw, as its rate: the count is marginally negative binomial,
  Pr(N <= n) = I_p(k, n + 1) with p = rate / (1 + rate) (regularized incomplete beta, monotone in p; p is
  widened by 4 ulps), and the atom on it is measured with that cdf.
- U = Gamma(a, b) read only by c / U, read only as the variance of X = Gaussian(m, c / U) (m, c
  deterministic), X compared alone in every atom: X = m + sqrt(c b / a) T_2a (Student-t; s widened 8 ulps),
  measured with ``scipy.special.stdtr``; its one-sided probabilities are monotone in the threshold, in m,
  in s (with the sign of t - m) and in the degrees of freedom (likewise), so corners apply again.
A closed form's atom is bounded under the marginal law of its draw; the formula's rules hold for any law.

The program's doubles (draws that underflow or round to a support's end). The program holds the double R a
draw U rounds to, not U. (a) Cells: the edges are doubles, so U in [lo, hi] gives R in [lo, hi] (rounding is
monotone): 0.0 and +inf lie in the end cells. For Gamma, Exponential and Beta the rounded ends are point
cells: {0} with mass Pr(U < 2^-1075) and, for Beta, {1} with mass Pr(U > 1 - 2^-54) (``rounded_end_masses``),
the other cells losing those ranges and starting at 2^-1074 (ending at 1 - 2^-53); a mass that cannot be
computed leaves the cells as they were. The cdfs are exact at tiny arguments (``distributions``: the
series' first term from log x). (b) Other-family atoms compare R: R <= b only if U <= b + spacing(b), R >= b
only if U >= b - spacing(b) (spacing(0) = 2^-1074 added), so b's ends move out by that before the cdfs; the
point masses at the ends then bound the atom directly (``_end_clamps``). (c) Gaussian atoms are divided by a
power of two 2^e near their largest coefficient (exact), so that tiny coefficients neither underflow when
squared nor lose digits; sums of T terms are widened by T eps of their magnitudes, products or squares
below 2^-1022 by 2^-1074 (2^-1022 for an underflowed variance term) each, and an inexact atom's band adds
UNDERFLOW_OPS 2^-1074 (in the scaled units; also for other-family atoms, divided by min |c|): each of the
program's operations in the subnormal range may lose 2^-1075 absolutely (an amplification of such a loss by
later huge factors is the affine forms' allowance, as everywhere in the engine). A variance of exactly 0 is
a point mass, compared as the program compares it (< and <= differ there). (d) The Student closed form is
U's law, but where c / R overflows (R < 2 |c| / max double, or 0 / 0) the run is undefined: Pr(U <= 4 |c| /
max double + 2^-1073) >= Pr of those runs is subtracted from both bounds, with a note.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import special

from .. import diagnostics as D
from ..distributions import BY_OP, DRAW_OPS, family_of_op, rounded_end_masses
from ..ir.program import CONST, DET, RANDOM, IRProgram, Node, ParamInfo, ParamRef
from ..operators import interval as op_interval
from .affine import BaseVar, SymDet
from .bvn import bvn_lower
from .formula import (
    COMPARE_OPS,
    ORDER_OPS,
    SLACK,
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
    nnf,
    tree_size,
)
from .grid import grid_vars
from .methods import Bounds, Component, Context
from .plan import build_plan

PSEUDO = "__hierarchical_u"  # the pseudo-parameter that stands for the outer draw
LEVEL_CELLS = (64, 256, 1024, 4096)  # cells of U per level (plus the tail cells)
TAIL_DIGITS = 30  # tail edges at 10^-j, j = 1..TAIL_DIGITS, on each infinite or heavy side
CELL_CACHE = 64  # argument sets of U whose cells are kept
MAX_CANDIDATES = 4  # outer draws tried per component
MAX_SLOTS = 200_000  # deterministic nodes evaluated per cell
MAX_FORMULA = 20_000  # formula nodes
CHUNK_DOUBLES = 24_000_000  # doubles held at once per chunk of rows (see HierarchicalMethod._per_row)
CDF_TRUST = 1e-14  # absolute accuracy trusted of each cdf value at an edge
WIDEN = 4 * np.finfo(float).eps
EPS = float(np.finfo(float).eps)
_NORMAL = 2.0**-1022  # the smallest normal double: below it, rounding is absolute (2^-1075), not relative
UNDERFLOW_OPS = 64  # operations of the program's on the way to an atom, each allowed 2^-1075 absolute
CONTINUOUS_OUTER = ("gaussian", "beta", "gamma", "exponential")
OTHER_FAMILIES = ("beta", "gamma", "exponential", "poisson")
_BELOW = ("lt", "le")


# --- detection ------------------------------------------------------------------------------------


def _ancestors(ir: IRProgram, roots: list[int]) -> set[int]:
    keep: set[int] = set()
    stack = list(roots)
    while stack:
        r = stack.pop()
        if r in keep:
            continue
        keep.add(r)
        stack.extend(ir.nodes[r].args)
    return keep


def _transform(ir: IRProgram, u: int, comp: Component, keep: set[int]) -> IRProgram:
    """The IR with node u a pseudo-parameter, nodes outside ``keep`` constants, output the component."""
    nodes: list[Node] = []
    levels: list[int] = []
    for n in ir.nodes:
        if n.id not in keep:
            m = replace(n, op="const", args=(), level=CONST, attr=False if n.type == "bool" else 0.0, witness=-1)
        elif n.id == u:
            m = replace(n, op="param", args=(), level=DET, attr=ParamRef(PSEUDO, None))
        elif n.op == "const":
            m = n
        elif n.op == "param":
            m = replace(n, level=DET)
        elif n.op in DRAW_OPS:
            m = replace(n, level=RANDOM)
        else:
            m = replace(n, level=max((levels[a] for a in n.args), default=CONST))
        nodes.append(m)
        levels.append(m.level)
    parts = list(comp.nodes)
    if comp.negated:
        for r in list(parts):
            nodes.append(replace(nodes[r], id=len(nodes), op="not", type="bool", args=(r,), attr=None,
                                 level=nodes[r].level))
        parts = list(range(len(nodes) - len(parts), len(nodes)))
    out = parts[0]
    for r in parts[1:]:
        nodes.append(replace(nodes[r], id=len(nodes), op="and", type="bool", args=(out, r), attr=None,
                             level=max(nodes[out].level, nodes[r].level)))
        out = len(nodes) - 1
    span = ir.nodes[u].span
    return IRProgram(ir.source_name, ir.entry, list(ir.params) + [ParamInfo(PSEUDO, "double", (), span)],
                     nodes, out, ir.contexts)


@dataclass
class _Spec:
    """Everything a query needs, built once (see the module docstring)."""

    u: int  # the outer draw's IR node
    u_family: str
    u_args: tuple[int, ...]  # its det argument nodes (value-table columns)
    closed: str  # "" (cells), "mean" (beta-Bernoulli), "nbinom" (gamma-Poisson)
    line: int
    # interval evaluator: slots, fixed slots, steps
    n_slots: int
    fixed_cols: np.ndarray  # value-table columns of the fixed slots
    fixed_slots: np.ndarray
    const_slots: np.ndarray
    const_vals: np.ndarray
    u_slot: int
    steps: list[tuple[str, np.ndarray, list[np.ndarray], tuple[int, int], bool]]  # op, out, args, refs, bool
    zero_slot: int
    # atoms (positions into the formula's atom list)
    gauss: dict[str, np.ndarray] = field(default_factory=dict)
    other: list[dict[str, object]] = field(default_factory=list)
    bern: dict[str, np.ndarray] = field(default_factory=dict)
    n_atoms: int = 0
    formula: object = None  # the compiled formula (see _compile)
    student_num: int = -1  # closed "student": the value-table column of c in X = Gaussian(m, c / U)
    atom_line: list[int] = field(default_factory=list)
    size: int = 1  # formula nodes


def _candidates(ir: IRProgram, draws: frozenset[int], keep: set[int], opaque: frozenset[int]) -> list[int]:
    """The component's continuous scalar draws with deterministic arguments that some other draw's
    argument depends on (through deterministic operations on random values), in node order; then those
    an opaque atom reads (``opaque``: the draws of the component's opaque atoms)."""
    if any(d < 0 for d in draws):
        return []
    feeds: set[int] = set()  # draws some draw's argument reads
    budget = MAX_SLOTS
    for n in sorted(keep):
        if ir.nodes[n].op not in DRAW_OPS:
            continue
        stack = [a for a in ir.nodes[n].args if ir.nodes[a].level == RANDOM]
        seen: set[int] = set()
        while stack and budget > 0:
            r = stack.pop()
            if r in seen:
                continue
            seen.add(r)
            budget -= 1
            if ir.nodes[r].op in DRAW_OPS:
                feeds.add(r)
                continue
            stack.extend(a for a in ir.nodes[r].args if ir.nodes[a].level == RANDOM)
    out = []
    # then the draws an opaque atom reads directly (s * z with s ~ Gamma, v * v / decel): fixed to a cell,
    # they leave an affine (or deterministic) comparison just as an argument's draw does
    for d in sorted(feeds & draws) + sorted((opaque & draws) - feeds):
        node = ir.nodes[d]
        fam = family_of_op(node.op)
        if node.op not in CONTINUOUS_OUTER or fam is None or fam.cdfs is None:
            continue
        if any(ir.nodes[a].level == RANDOM for a in node.args):
            continue
        out.append(d)
    return out[:MAX_CANDIDATES]


def build(ctx: Context, comp: Component) -> HierarchicalMethod | None:
    """The method for a component whose only obstacle is an outer draw feeding other draws' arguments."""
    plan = ctx.plan
    ids = atom_set(comp.formula)
    if not any(plan.atoms[a].kind == Kind.OPAQUE for a in ids):
        return None
    draws = frozenset().union(*(plan.atoms[a].draws for a in ids))
    ir = plan.ir
    keep = _ancestors(ir, list(comp.nodes))
    opaque = frozenset().union(*(plan.atoms[a].draws for a in ids if plan.atoms[a].kind == Kind.OPAQUE))
    if grid_vars(plan, comp.formula, sorted(ids)) is not None:
        opaque = frozenset()  # at most two Gaussian dimensions: the grid refines those adaptively
    for u in _candidates(ir, draws, keep, opaque):
        spec = _try(ir, u, comp, keep)
        if spec is not None:
            return HierarchicalMethod(spec)
    return None


def _try(ir: IRProgram, u: int, comp: Component, keep: set[int]) -> _Spec | None:
    ir2 = _transform(ir, u, comp, keep)
    plan2 = build_plan(ir2)
    if plan2.cut_notes:
        return None
    tree, dag = tree_size(plan2.formula, MAX_FORMULA)
    if tree > MAX_FORMULA or tree > 2 * dag:  # checked before nnf, which expands the formula as a tree
        return None
    f = nnf(plan2.formula)
    readers = [r for r in keep if u in ir.nodes[r].args]
    closed = ""
    un = ir.nodes[u]
    if len(readers) == 1:
        rd = ir.nodes[readers[0]]
        if un.op == "beta" and rd.op == "bernoulli" and rd.args[0] == u:
            closed = "mean"
        elif un.op == "gamma" and rd.op == "poisson" and rd.args[0] == u:
            closed = "nbinom"
    atoms = plan2.atoms
    bases = plan2.bases
    used = sorted(atom_set(f))
    for a in used:
        at = atoms[a]
        if at.kind == Kind.GAUSS:
            if at.op not in ORDER_OPS or any(ir2.nodes[bases[v].draw].op != "gaussian" for v, _ in at.lin):
                return None
        elif at.kind == Kind.OTHER:
            fam = BY_OP.get(bases[at.lin[0][0]].family)
            if at.op not in COMPARE_OPS or fam is None or fam.op not in OTHER_FAMILIES:
                return None
            if fam.discrete and not at.exact:
                return None
        elif at.kind != Kind.BERN:
            return None
    student_var = _student_var(ir, u, readers, keep, bases, [atoms[a] for a in used]) if not closed else None
    if student_var is not None:
        closed = "student"
    pos = {a: i for i, a in enumerate(used)}
    sym = plan2.sym
    n_ir = len(ir.nodes)
    zero = sym.const(0.0)
    roots: list[int] = [zero]
    dets: list[int] = []

    def renumber(g: Formula) -> Formula:
        match g:
            case AtomRef(i):
                return AtomRef(pos[i])
            case DetRef(n):
                dets.append(n)
                return DetRef(n)
            case Not(c):
                return Not(renumber(c))
            case And(cs) | Or(cs):
                return type(g)(tuple(renumber(c) for c in cs))
        raise AssertionError(g)

    shape = renumber(f)
    roots.extend(dets)
    g_rows: list[tuple[int, list[int], list[int], list[int], int, int, bool, str]] = []
    o_rows: list[tuple[int, str, list[int], int, int, bool, str, int]] = []
    b_rows: list[tuple[int, int]] = []
    for a in used:
        at = atoms[a]
        if at.kind == Kind.GAUSS and student_var is not None and at.lin[0][0] == student_var:
            x = ir.nodes[bases[student_var].draw]
            d = ir.nodes[x.args[1]]
            prm = [un.args[0], un.args[1], d.args[0], x.args[0]]  # shape, rate, the variance's numerator, mean
            mag = at.mag if at.mag >= 0 else zero
            o_rows.append((pos[a], "student", prm, at.lin[0][1], at.threshold, at.exact, at.op, mag))
            roots.extend(prm + [at.lin[0][1], at.threshold, mag])
        elif at.kind == Kind.GAUSS:
            cs = [c for _, c in at.lin]
            ms = [bases[v].mean for v, _ in at.lin]
            vs = [bases[v].args[0] for v, _ in at.lin]
            mag = at.mag if at.mag >= 0 else zero
            g_rows.append((pos[a], cs, ms, vs, at.threshold, mag, at.exact, at.op))
            roots.extend(cs + ms + vs + [at.threshold, mag])
        elif at.kind == Kind.OTHER:
            bv = bases[at.lin[0][0]]
            prm = list(bv.args)
            fam_op = bv.family
            if closed == "nbinom" and ir.nodes[bv.draw].args[0] == u:
                fam_op, prm = "nbinom", list(un.args)
            o_rows.append((pos[a], fam_op, prm, at.lin[0][1], at.threshold, at.exact, at.op, zero))
            roots.extend(prm + [at.lin[0][1], at.threshold])
        else:
            b_rows.append((pos[a], at.threshold))
            roots.append(at.threshold)
    ev = _evaluator(ir, sym, n_ir, u, roots)
    if ev is None:
        return None
    slot, n_slots, fixed_cols, fixed_slots, const_slots, const_vals, steps = ev
    spec = _Spec(u, un.op, tuple(un.args), closed, un.span.line, n_slots, fixed_cols, fixed_slots, const_slots,
                 const_vals, slot[u] if u in slot else n_slots, steps, slot[zero])
    if u not in slot:  # u itself is not read by any evaluated node (a closed form): a spare slot
        spec.n_slots += 1
    if closed == "student":
        spec.student_num = ir.nodes[readers[0]].args[0]
    spec.n_atoms = len(used)
    spec.atom_line = [ir2.nodes[atoms[a].node].span.line for a in used]
    spec.size = tree_size(shape, MAX_FORMULA)[0]
    if g_rows:
        T = max(len(r[1]) for r in g_rows)

        def pad(cols: list[list[int]]) -> np.ndarray:
            return np.array([[slot[x] for x in c] + [slot[zero]] * (T - len(c)) for c in cols], dtype=np.int64)
        spec.gauss = {"pos": np.array([r[0] for r in g_rows]), "c": pad([r[1] for r in g_rows]),
                      "m": pad([r[2] for r in g_rows]), "v": pad([r[3] for r in g_rows]),
                      "t": np.array([slot[r[4]] for r in g_rows]), "mag": np.array([slot[r[5]] for r in g_rows]),
                      "inexact": np.array([not r[6] for r in g_rows]),
                      "below": np.array([r[7] in _BELOW for r in g_rows]),
                      "strict": np.array([r[7] in ("lt", "gt") for r in g_rows]), "terms": np.array([T])}
    by_fam: dict[str, list[tuple[int, list[int], int, int, bool, str, int]]] = defaultdict(list)
    for r in o_rows:
        by_fam[r[1]].append((r[0], r[2], r[3], r[4], r[5], r[6], r[7]))
    for fam_op, rows in by_fam.items():
        spec.other.append({"family": fam_op, "pos": np.array([r[0] for r in rows]),
                           "prm": np.array([[slot[x] for x in r[1]] for r in rows], dtype=np.int64),
                           "c": np.array([slot[r[2]] for r in rows]), "t": np.array([slot[r[3]] for r in rows]),
                           "inexact": np.array([not r[4] for r in rows]),
                           "below": np.array([r[5] in _BELOW for r in rows]),
                           "strict": np.array([r[5] in ("lt", "gt") for r in rows]),
                           "eq": np.array([r[5] in ("eq", "ne") for r in rows]),
                           "ne": np.array([r[5] == "ne" for r in rows]),
                           "mag": np.array([slot[r[6]] for r in rows])})
    if b_rows:
        spec.bern = {"pos": np.array([r[0] for r in b_rows]), "p": np.array([slot[r[1]] for r in b_rows])}
    spec.formula = _compile(shape, atoms, used, slot, {r[0]: i for i, r in enumerate(g_rows)})
    return spec


def _evaluator(ir: IRProgram, sym: SymDet, n_ir: int, u: int, roots: list[int]) -> tuple | None:  # type: ignore[type-arg]
    """Slots and vectorised steps evaluating ``roots`` (det nodes of the transformed plan) over a cell."""
    ops, args, levels, attrs = sym.ops, sym.args, sym.levels, sym.attrs
    slot: dict[int, int] = {}
    fixed: list[int] = []
    consts: list[tuple[int, float]] = []
    evals: list[int] = []
    seen: set[int] = set()
    stack = list(dict.fromkeys(roots))
    order: list[int] = []
    while stack:  # the closure, stopping at nodes the value table holds
        r = stack.pop()
        if r in seen:
            continue
        seen.add(r)
        if levels[r] == RANDOM:
            return None
        order.append(r)
        if r == u or ops[r] == "const" or (r < n_ir and ir.nodes[r].level != RANDOM):
            continue
        stack.extend(args[r])
        if len(seen) > MAX_SLOTS:
            return None
    for r in sorted(order):
        slot[r] = len(slot)
        if r == u:
            continue
        if ops[r] == "const":
            consts.append((slot[r], float(attrs[r])))  # type: ignore[arg-type]
        elif r < n_ir and ir.nodes[r].level != RANDOM:
            fixed.append(r)
        else:
            evals.append(r)
    depth: dict[int, int] = {}
    groups: dict[tuple[int, str, bool], list[int]] = defaultdict(list)
    for r in sorted(evals):
        d = 1 + max((depth.get(a, 0) for a in args[r]), default=0)
        depth[r] = d
        same = len(args[r]) == 2 and args[r][0] == args[r][1]
        groups[(d, ops[r], same)].append(r)
    steps = []
    for (_d, op, same), rs in sorted(groups.items()):
        arity = len(args[rs[0]])
        cols = [np.array([slot[args[r][j]] for r in rs], dtype=np.int64) for j in range(arity)]
        is_bool = ops[rs[0]] in ("lt", "le", "gt", "ge", "eq", "ne", "and", "or", "not")
        steps.append((op, np.array([slot[r] for r in rs], dtype=np.int64), cols, (0, 0) if same else (0, 1),
                      is_bool))
    return (slot, len(slot), np.array([r for r in fixed], dtype=np.int64),
            np.array([slot[r] for r in fixed], dtype=np.int64),
            np.array([s for s, _ in consts], dtype=np.int64), np.array([v for _, v in consts]), steps)


# --- the formula, compiled -------------------------------------------------------------------------


@dataclass(frozen=True)
class _Pair:
    """Two dependent Gaussian literals on different directions: their rows in the Gaussian arrays, whether
    each is negated, and the term indices (in each atom's terms) of the base variables they share."""

    rows: tuple[int, int]
    neg: tuple[bool, bool]
    t1: np.ndarray
    t2: np.ndarray


@dataclass(frozen=True)
class _Junction:
    """An and/or: its independent groups; per group, how its dependent members combine."""

    conj: bool
    groups: tuple[tuple[object, ...], ...]  # per group: its compiled members
    half: tuple[tuple[bool, ...] | None, ...]  # per group: per literal, "above" (the half-line rule), or None
    pairs: tuple[_Pair | None, ...] = ()  # per group: two Gaussian literals (bivariate normal), or None


def _compile(shape: Formula, atoms: list[Atom], used: list[int], slot: dict[int, int],
             grow: dict[int, int]) -> object:
    """The formula as nested tuples the query walks: ("a", pos), ("d", slot), ("n", child), _Junction."""

    def draws(g: Formula) -> frozenset[int]:
        return frozenset().union(*(atoms[used[i]].draws for i in atom_set(g)))

    def literal(g: Formula) -> tuple[tuple[int, ...], bool] | None:
        neg = isinstance(g, Not)
        h = g.child if isinstance(g, Not) else g
        if not isinstance(h, AtomRef):
            return None
        at = atoms[used[h.id]]
        if at.kind not in (Kind.GAUSS, Kind.OTHER) or at.op not in ORDER_OPS:
            return None
        return tuple(x for pair in at.lin for x in pair), (at.op not in _BELOW) != neg

    def pair(members: list[Formula]) -> _Pair | None:
        ids, negs = [], []
        for c in members:
            h = c.child if isinstance(c, Not) else c
            if not isinstance(h, AtomRef) or h.id not in grow or atoms[used[h.id]].op not in ORDER_OPS:
                return None
            ids.append(h.id)
            negs.append(isinstance(c, Not))
        v1 = [v for v, _ in atoms[used[ids[0]]].lin]
        v2 = [v for v, _ in atoms[used[ids[1]]].lin]
        shared = sorted(set(v1) & set(v2))
        if not shared:
            return None
        return _Pair((grow[ids[0]], grow[ids[1]]), (negs[0], negs[1]), np.array([v1.index(v) for v in shared]),
                     np.array([v2.index(v) for v in shared]))

    def walk(g: Formula) -> object:
        match g:
            case AtomRef(i):
                return ("a", i)
            case DetRef(n):
                return ("d", slot[n])
            case Not(c):
                return ("n", walk(c))
            case And(cs) | Or(cs):
                parts = independent_groups([draws(c) for c in cs])
                groups, half, pairs = [], [], []
                for p in parts:
                    members = [cs[i] for i in p]
                    lits = [literal(c) for c in members]
                    h = None
                    if len(members) > 1 and all(x is not None for x in lits) and len({x[0] for x in lits}) == 1:  # type: ignore[index]
                        h = tuple(x[1] for x in lits)  # type: ignore[index]
                    groups.append(tuple(walk(c) for c in members))
                    half.append(h)
                    pairs.append(pair(members) if h is None and len(members) == 2 else None)
                return _Junction(isinstance(g, And), tuple(groups), tuple(half), tuple(pairs))
        raise AssertionError(g)

    return walk(shape)


# --- the query ------------------------------------------------------------------------------------


def _widen(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    with np.errstate(all="ignore"):
        lo2 = np.where(np.isfinite(lo), lo - np.abs(lo) * WIDEN, lo)
        hi2 = np.where(np.isfinite(hi), hi + np.abs(hi) * WIDEN, hi)
    return np.where(np.isnan(lo2), -np.inf, lo2), np.where(np.isnan(hi2), np.inf, hi2)


def _bool_interval(op: str, a: tuple[np.ndarray, ...], b: tuple[np.ndarray, ...] | None) -> tuple[np.ndarray, np.ndarray]:
    """Three-valued comparisons and logic on intervals (0/1 ends)."""
    al, ah = a
    if op == "not":
        return 1.0 - ah, 1.0 - al
    assert b is not None
    bl, bh = b
    if op == "and":
        return np.minimum(al, bl), np.minimum(ah, bh)
    if op == "or":
        return np.maximum(al, bl), np.maximum(ah, bh)
    sure = {"lt": ah < bl, "le": ah <= bl, "gt": al > bh, "ge": al >= bh,
            "eq": (al == ah) & (bl == bh) & (al == bl), "ne": (ah < bl) | (al > bh)}[op]
    never = {"lt": al >= bh, "le": al > bh, "gt": ah <= bl, "ge": ah < bl,
             "eq": (ah < bl) | (al > bh), "ne": (al == ah) & (bl == bh) & (al == bl)}[op]
    unknown = np.isnan(al) | np.isnan(ah) | np.isnan(bl) | np.isnan(bh)
    return np.where(sure & ~unknown, 1.0, 0.0), np.where(never & ~unknown, 0.0, 1.0)


def _cells(spec: _Spec, args: np.ndarray, K: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per row of U's arguments (B, arity): cell ends lo, hi and masses, (B, C) each."""
    B = args.shape[0]
    prm = [args[:, j:j + 1] for j in range(args.shape[1])]
    fam = BY_OP[spec.u_family]
    assert fam.cdfs is not None
    if spec.closed == "mean":  # a / (a + b) from the halves (no overflow); 4 ulps and 1e-300 (underflow) added
        a, b = prm
        with np.errstate(all="ignore"):
            m = (a * 0.5) / (a * 0.5 + b * 0.5)
        lo = np.clip(m * (1 - WIDEN) - 1e-300, 0.0, 1.0)
        hi = np.clip(m * (1 + WIDEN) + 1e-300, 0.0, 1.0)
        return np.where(np.isnan(lo), 0.0, lo), np.where(np.isnan(hi), 1.0, hi), np.ones((B, 1))
    if spec.closed in ("nbinom", "student"):
        return np.zeros((B, 1)), np.full((B, 1), np.inf), np.ones((B, 1))
    q = np.arange(1, K) / K
    t = 10.0 ** -np.arange(1, TAIL_DIGITS + 1)
    t = t[t < 1.0 / K]
    with np.errstate(all="ignore"):
        if spec.u_family == "gaussian":
            m, v = prm
            s = np.sqrt(v)
            inner = m + s * special.ndtri(q)
            low = m + s * special.ndtri(t)
            high = m - s * special.ndtri(t)
        elif spec.u_family == "beta":
            a, b = prm
            inner = special.betaincinv(a, b, q)
            low = special.betaincinv(a, b, t)
            high = 1.0 - special.betaincinv(b, a, t)
        elif spec.u_family == "gamma":
            k, r = prm
            inner = special.gammaincinv(k, q) / r
            low = special.gammaincinv(k, t) / r
            high = special.gammainccinv(k, t) / r
        else:
            (r,) = prm
            inner = -np.log1p(-q) / r
            low = -np.log1p(-t) / r
            high = -np.log(t) / r
    s_lo, s_hi = fam.support
    edges = np.concatenate([np.full((B, 1), s_lo), low, inner, high, np.full((B, 1), s_hi)], axis=1)
    edges = np.clip(edges, s_lo, s_hi)
    if spec.u_family == "gaussian":  # a point mass (variance 0): one cell at it
        pt = ~(prm[1] > 0)
        edges = np.where(pt, prm[0], edges)
    bad = np.isnan(edges).any(axis=1, keepdims=True)
    edges = np.where(bad, np.concatenate([np.full((B, edges.shape[1] - 1), s_lo), np.full((B, 1), s_hi)], axis=1),
                     edges)
    edges = np.sort(edges, axis=1)
    with np.errstate(all="ignore"):
        _, le, gt, _ = fam.cdfs(prm, edges)
    le = np.where(edges == -np.inf, 0.0, np.where(edges == np.inf, 1.0, le))
    gt = np.where(edges == -np.inf, 1.0, np.where(edges == np.inf, 0.0, gt))
    le[:, -1], gt[:, -1] = 1.0, 0.0
    if spec.u_family == "gaussian":
        le[:, 0] = np.where(pt[:, 0], 0.0, le[:, 0])  # the mass sits in the cell [m, m]
        gt[:, 0] = np.where(pt[:, 0], 1.0, gt[:, 0])
    else:
        le[:, 0], gt[:, 0] = 0.0, 1.0  # continuous: no mass at (or below) the support's lower end
    ends = rounded_end_masses(spec.u_family, [p[:, 0] for p in prm])
    if ends is None:
        mass = np.where(le[:, :-1] < 0.5, le[:, 1:] - le[:, :-1], gt[:, :-1] - gt[:, 1:])
        mass = np.where(np.isfinite(mass), np.maximum(mass, 0.0), np.nan)
        return edges[:, :-1], edges[:, 1:], mass
    return _point_cells(edges, le, gt, ends)


def _point_cells(edges: np.ndarray, le: np.ndarray, gt: np.ndarray,
                 ends: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The cells of a draw whose program value rounds to a support end with positive probability: the point
    cells {0} (mass m0 = Pr(U < 2^-1075)) and, for Beta, {1} (m1 = Pr(U > 1 - 2^-54)), then each cell
    (e_k, e_k+1] less those ranges, whose program values lie in [max(e_k, 2^-1074), min(e_k+1, 1 - 2^-53)]
    (rounding is monotone and 2^-1074, 1 - 2^-53 are the doubles next to the ends). Where an end's mass is
    not computed (NaN) or not needed, the cells keep their ends (they contain the rounded values anyway)."""
    m0, m1 = (np.asarray(e, dtype=float).reshape(-1, 1) for e in ends)
    top = edges[:, -1:] == 1.0  # Beta
    use0, use1 = np.isfinite(m0) & (m0 > 0), np.isfinite(m1) & (m1 > 0) & top
    m0, m1 = np.where(use0, m0, 0.0), np.where(use1, m1, 0.0)
    lo, hi = edges[:, :-1], edges[:, 1:]
    lo = np.where(use0, np.maximum(lo, 2.0**-1074), lo)
    hi = np.where(use1, np.minimum(hi, 1.0 - 2.0**-53), hi)
    by_le = np.minimum(le[:, 1:], 1.0 - m1) - np.maximum(le[:, :-1], m0)
    by_gt = np.minimum(gt[:, :-1], 1.0 - m0) - np.maximum(gt[:, 1:], m1)
    mass = np.where(le[:, :-1] < 0.5, by_le, by_gt)
    mass = np.where(np.isfinite(mass), np.maximum(mass, 0.0), np.nan)
    lo = np.where(hi < lo, hi, lo)  # an empty cell (mass 0): any point of it
    zero, one = np.zeros_like(m0), np.ones_like(m1)
    return (np.concatenate([zero, lo, np.where(use1, one, 0.0)], axis=1),
            np.concatenate([zero, hi, np.where(use1, one, 0.0)], axis=1),
            np.concatenate([m0, mass, m1], axis=1))


class HierarchicalMethod:
    """A component bounded over cells of its outer draw (see the module docstring)."""

    name = "hierarchical"

    def __init__(self, spec: _Spec) -> None:
        self.spec = spec
        self.levels = 1 if spec.closed else len(LEVEL_CELLS)
        self._cache: dict[tuple[int, tuple[float, ...]], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def bounds(self, vals: np.ndarray, notes: set[str], level: int) -> Bounds:
        """Lower bounds on Pr(component true) and Pr(component false), per row (see the module docstring)."""
        spec = self.spec
        want = LEVEL_CELLS[min(level, len(LEVEL_CELLS) - 1)]
        K = want
        while K > LEVEL_CELLS[0] and self._per_row(K) > CHUNK_DOUBLES:
            K //= 4
        if self._per_row(K) > CHUNK_DOUBLES:
            notes.add(D.hier_too_large(spec.line, self._per_row(K)))
            z = np.zeros(vals.shape[0])
            return z, z
        if K < want:
            notes.add(D.hier_cells_capped(spec.line, K))
        rows = max(1, CHUNK_DOUBLES // self._per_row(K))
        p_out, q_out = np.zeros(vals.shape[0]), np.zeros(vals.shape[0])
        for s in range(0, vals.shape[0], rows):
            p_out[s:s + rows], q_out[s:s + rows] = self._chunk(vals[s:s + rows], K, notes)
        return p_out, q_out

    def _cells(self, args: np.ndarray, K: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The cells of U for each row; for a few distinct argument sets (hyperparameters are often
        constants), computed once per set and kept (at most CELL_CACHE sets)."""
        uniq, inv = np.unique(args, axis=0, return_inverse=True)
        if len(uniq) > 8:
            return _cells(self.spec, args, K)
        parts = []
        for row in uniq:
            key = (K, tuple(float(x) for x in row))
            got = self._cache.get(key)
            if got is None:
                got = _cells(self.spec, row[None, :], K)
                if len(self._cache) >= CELL_CACHE:
                    self._cache.pop(next(iter(self._cache)))
                self._cache[key] = got
            parts.append(got)
        idx = np.asarray(inv).reshape(-1)
        return tuple(np.concatenate([p[j] for p in parts], axis=0)[idx] for j in range(3))  # type: ignore[return-value]

    def _per_row(self, K: int) -> int:
        """Doubles one row of the batch holds at K cells: the interval table, the Gaussian terms, the atoms."""
        spec = self.spec
        cells = 1 if spec.closed else K + 2 * TAIL_DIGITS + 4  # (and the point cells at the support's ends)
        terms = int(spec.gauss["c"].size) if spec.gauss else 0
        return cells * (2 * spec.n_slots + 12 * terms + 24 * spec.n_atoms + 8)

    def _chunk(self, vals: np.ndarray, K: int, notes: set[str]) -> Bounds:
        spec = self.spec
        B = vals.shape[0]
        with np.errstate(all="ignore"):
            ulo, uhi, mass = self._cells(vals[:, list(spec.u_args)], K)
            C = ulo.shape[1]
            LO = np.zeros((B, spec.n_slots, C))
            HI = np.zeros((B, spec.n_slots, C))
            LO[:, spec.fixed_slots, :] = vals[:, spec.fixed_cols][:, :, None]
            HI[:, spec.fixed_slots, :] = vals[:, spec.fixed_cols][:, :, None]
            LO[:, spec.const_slots, :] = spec.const_vals[None, :, None]
            HI[:, spec.const_slots, :] = spec.const_vals[None, :, None]
            if spec.u_slot < spec.n_slots:
                LO[:, spec.u_slot, :], HI[:, spec.u_slot, :] = ulo, uhi
            for op, out, cols, refs, is_bool in spec.steps:
                a = [(LO[:, c, :], HI[:, c, :]) for c in cols]
                if is_bool:
                    lo, hi = _bool_interval(op, a[0], a[1] if len(a) > 1 else None)
                else:
                    lo, hi = op_interval(op, a, refs, a[0][0].shape)
                    lo, hi = _widen(lo, hi)
                LO[:, out, :], HI[:, out, :] = lo, hi
            plo = np.zeros((B, spec.n_atoms, C))
            phi = np.ones((B, spec.n_atoms, C))
            bad = np.zeros((B, spec.n_atoms, C), dtype=bool)
            gx: dict[str, np.ndarray] = {}
            if spec.gauss:
                gx = self._gauss(LO, HI, plo, phi, bad)
            for grp in spec.other:
                self._other(grp, LO, HI, plo, phi, bad)
            if spec.bern:
                g = spec.bern
                pl, ph = LO[:, g["p"], :], HI[:, g["p"], :]
                ok = (pl >= 0) & (ph <= 1) & (pl <= ph)
                plo[:, g["pos"], :], phi[:, g["pos"], :] = pl, ph
                bad[:, g["pos"], :] |= ~ok
            bad |= np.isnan(plo) | np.isnan(phi)
            if bad.any():
                weight = np.where(np.isnan(mass), 1.0, mass)[:, None, :]
                hit = (bad * weight).sum(axis=(0, 2)) > SLACK  # (a tail cell of mass 1e-30: no note)
                for i in np.flatnonzero(hit)[:1]:
                    notes.add(D.hier_cell_widened(spec.atom_line[int(i)]))
                plo = np.where(bad, 0.0, plo)
                phi = np.where(bad, 1.0, phi)
            plo, phi = np.clip(plo, 0.0, 1.0), np.clip(phi, 0.0, 1.0)
            lo, hi = _eval(spec.formula, plo, phi, LO, HI, gx)
            nan_mass = np.isnan(mass).any(axis=1)
            m = np.where(np.isnan(mass), 0.0, mass)
            allow = SLACK + 2 * (C + 1) * CDF_TRUST + 1e-15 * (spec.size + C)
            p = np.sum(m * lo, axis=1) - allow
            q = np.sum(m * (1.0 - hi), axis=1) - allow
            if spec.closed == "student":  # the runs where c / U is inf or NaN: undefined, either outcome
                w = self._student_overflow(vals)
                p, q = p - w, q - w
                if np.nanmax(w, initial=0.0) > 1e-9:
                    notes.add(D.hier_student_overflow(spec.line, float(np.nanmax(w))))
            bad_row = nan_mass | np.isnan(p) | np.isnan(q)
        if bad_row.any():
            notes.add(D.hier_cell_widened(spec.line))
        p = np.where(bad_row, 0.0, np.maximum(p, 0.0))
        q = np.where(bad_row, 0.0, np.maximum(q, 0.0))
        return np.minimum(p, 1.0), np.minimum(q, 1.0)

    def _student_overflow(self, vals: np.ndarray) -> np.ndarray:
        """An upper bound on Pr(the program's c / U is inf or NaN): fl(U) >= 2 |c| / max double keeps
        |c / U| <= max double / 2, and fl(U) <= x only if U <= x + spacing(x), so Pr(U <= x') with
        x' = 4 |c| / max double + 2^-1073 bounds it (U's exact cdf; NaN parameters give NaN, declined)."""
        spec = self.spec
        fam = BY_OP[spec.u_family]
        assert fam.cdfs is not None
        c = np.abs(vals[:, spec.student_num])
        x = 4.0 * (c / np.finfo(float).max) + 2.0**-1073
        x = np.where(np.isfinite(x), x, np.inf)
        return fam.cdfs([vals[:, a] for a in spec.u_args], x)[1]  # type: ignore[no-any-return]

    def _gauss(self, LO: np.ndarray, HI: np.ndarray, plo: np.ndarray, phi: np.ndarray,
               bad: np.ndarray) -> dict[str, np.ndarray]:
        g = self.spec.gauss
        cl, ch = LO[:, g["c"], :], HI[:, g["c"], :]  # (B, A, T, C)
        ml, mh = LO[:, g["m"], :], HI[:, g["m"], :]
        vl, vh = LO[:, g["v"], :], HI[:, g["v"], :]
        # the atom divided by 2^e, 2^e ~ its largest coefficient (exact: a power of two), so that tiny
        # coefficients (a cell of an outer draw near 0) neither underflow when squared nor lose digits
        Tl, Th = LO[:, g["t"], :], HI[:, g["t"], :]
        mag = HI[:, g["mag"], :]
        with np.errstate(all="ignore"):
            cmax = np.max(np.maximum(np.abs(cl), np.abs(ch)), axis=2)
            extreme = bool(np.any((cmax < 2.0**-400) & (cmax > 0)) or np.any(cmax > 2.0**400))
            # (B, A, C): cmax / 2^e in [1, 2); moderate coefficients need no scaling (0: the identity)
            e = np.where(np.isfinite(cmax) & (cmax > 0), np.frexp(cmax)[1] - 1, 0) if extreme \
                else np.zeros(cmax.shape, dtype=np.int64)
        if extreme and e.any():
            cl, ch = np.ldexp(cl, -e[:, :, None, :]), np.ldexp(ch, -e[:, :, None, :])
            Tl, Th, mag = np.ldexp(Tl, -e), np.ldexp(Th, -e), np.ldexp(mag, -e)
        prods = np.stack([cl * ml, cl * mh, ch * ml, ch * mh])
        terms = int(g["terms"][0])
        # each product or square of the engine's own that is subnormal or underflows may be off by 2^-1075
        # absolutely (beyond the relative widening): counted per term
        cm = np.maximum(np.abs(cl), np.abs(ch))
        aprods = np.abs(prods)
        small_p = np.min(aprods, axis=0) < _NORMAL
        lost_m: np.ndarray | float = 0.0
        if small_p.any():  # (products that are exactly 0 lose nothing)
            lost_m = np.sum((cm > 0) & (np.maximum(np.abs(ml), np.abs(mh)) > 0) & small_p, axis=2) * 2.0**-1074
        # a sum of T terms is off by at most T eps times the sum of their magnitudes (signs may cancel)
        sum_err = terms * EPS * np.sum(np.max(aprods, axis=0), axis=2) + lost_m
        Ml, Mh = _widen(np.sum(np.min(prods, axis=0), axis=2) - sum_err, np.sum(np.max(prods, axis=0), axis=2) + sum_err)
        sql = np.where((cl <= 0) & (ch >= 0), 0.0, np.minimum(cl * cl, ch * ch))
        sqh = np.maximum(cl * cl, ch * ch)
        th = sqh * vh
        tl_ = sql * vl
        lost_v: np.ndarray | float = 0.0
        small_v = th < _NORMAL
        if small_v.any():  # c^2 v below 2^-1022: that much, at most, per term
            lost_v = np.sum((cm > 0) & (vh > 0) & small_v, axis=2) * _NORMAL
        Vl, Vh = _widen(np.sum(tl_, axis=2), np.sum(th, axis=2) + lost_v)
        Vl, Vh = Vl * (1 - terms * EPS), Vh * (1 + terms * EPS)  # (sums of T non-negative terms)
        small_l = tl_ < _NORMAL
        if small_l.any():
            Vl = np.maximum(Vl - np.sum((sql != 1.0) & (vl > 0) & small_l, axis=2) * 2.0**-1074, 0.0)
        Dl, Dh = _widen(Tl - Mh, Th - Ml)
        sub = (np.abs(Dl) < _NORMAL) | (np.abs(Dh) < _NORMAL)  # a subnormal difference: 2^-1075 absolute
        Dl, Dh = np.where(sub & (Dl != 0), Dl - 2.0**-1074, Dl), np.where(sub & (Dh != 0), Dh + 2.0**-1074, Dh)
        gamma = (terms + 4) * 2.3e-16
        # the program's rounding: relative (gamma), and absolute in the subnormal range (each of its
        # operations may lose 2^-1075; UNDERFLOW_OPS of them, in the atom's scaled units)
        zero = (cmax == 0) & (Tl == 0) & (Th == 0) & (mag == 0) & (Ml == 0) & (Mh == 0)  # every value 0: exact
        band = np.where(g["inexact"][None, :, None] & ~zero,
                        gamma * (np.maximum(np.abs(Tl), np.abs(Th)) + np.maximum(np.abs(Ml), np.abs(Mh)) + mag)
                        + (np.ldexp(np.full(e.shape, (terms + UNDERFLOW_OPS) * 2.0**-1074), -e) if extreme
                           else (terms + UNDERFLOW_OPS) * 2.0**-1074), 0.0)
        finite = np.isfinite(cl).all(axis=2) & np.isfinite(ch).all(axis=2) & np.isfinite(ml).all(axis=2) \
            & np.isfinite(mh).all(axis=2) & np.isfinite(vh).all(axis=2) & np.isfinite(Tl) & np.isfinite(Th) \
            & np.isfinite(band) & np.isfinite(Vh) & np.isfinite(Ml) & np.isfinite(Mh) & np.isfinite(Dl) \
            & np.isfinite(Dh)  # the squared or scaled coefficients may overflow though each input is finite
        bad[:, g["pos"], :] |= ~finite | ~(vl >= 0).all(axis=2)
        below = g["below"][None, :, None]
        # lower: Pr(Z < x_lo) (the inner event), upper: Pr(Z <= x_hi) (the outer one), Z ~ N(0, V); an
        # above-type atom Pr(Z > d) is Pr(-Z < -d), by symmetry
        x_lo = np.where(below, Dl - band, -(Dh + band))
        x_hi = np.where(below, Dh + band, -(Dl - band))
        strict = g["strict"][None, :, None]
        lows, highs = [], []
        for V in (Vl, Vh):
            s = np.sqrt(V)
            live = s > 0
            sl = np.where(live, s, 1.0)
            # V = 0: Z = 0, and the atom is 0 < x (strict) or 0 <= x, with x_lo <= x <= x_hi
            lows.append(np.where(live, special.ndtr(x_lo / sl), np.where(strict, x_lo > 0, x_lo >= 0).astype(float)))
            highs.append(np.where(live, special.ndtr(x_hi / sl), np.where(strict, x_hi > 0, x_hi >= 0).astype(float)))
        plo[:, g["pos"], :] = np.minimum(*lows)
        phi[:, g["pos"], :] = np.maximum(*highs)
        return {"x_lo": x_lo, "x_hi": x_hi, "Vl": Vl, "Vh": Vh, "cl": cl, "ch": ch, "vl": vl, "vh": vh,
                "below": g["below"]}

    def _other(self, g: dict[str, object], LO: np.ndarray, HI: np.ndarray, plo: np.ndarray, phi: np.ndarray,
               bad: np.ndarray) -> None:
        fam_op = str(g["family"])
        pos, prm, cs, ts = (np.asarray(g[k]) for k in ("pos", "prm", "c", "t"))
        inexact, below = np.asarray(g["inexact"]), np.asarray(g["below"])
        cl, ch = LO[:, cs, :], HI[:, cs, :]
        tl, th = LO[:, ts, :], HI[:, ts, :]
        pos_c, neg_c = cl > 0, ch < 0
        bl = np.where(pos_c, np.minimum(tl / cl, tl / ch), np.minimum(th / cl, th / ch))
        bh = np.where(pos_c, np.maximum(th / cl, th / ch), np.maximum(tl / cl, tl / ch))
        point = (tl == th) & (cl == ch)  # known values: the engine's own break t / c, as exact_1d takes it
        wl, wh = _widen(bl, bh)
        bl, bh = np.where(point, bl, wl), np.where(point, bh, wh)
        mag = HI[:, np.asarray(g["mag"]), :] / np.minimum(np.abs(cl), np.abs(ch))
        with np.errstate(all="ignore"):  # relative, and absolute in the subnormal range (as in _gauss), in b's units
            under = (UNDERFLOW_OPS * 2.0**-1074) / np.minimum(np.abs(cl), np.abs(ch))
        band = np.where(inexact[None, :, None],
                        8 * np.finfo(float).eps * (np.maximum(np.abs(bl), np.abs(bh)) + np.where(mag > 0, mag, 0.0))
                        + under, 0.0)
        bl, bh = bl - band, bh + band
        b0l, b0h = bl, bh  # the threshold's range, before the draw's own rounding
        if fam_op not in ("nbinom", "poisson"):  # a continuous draw is held as its nearest double R: R <= b only
            # if U < b + spacing(b), R >= b only if U > b - spacing(b) (spacing(0) = 2^-1074 included)
            bl = bl - (np.spacing(np.abs(bl)) + 2.0**-1074)
            bh = bh + (np.spacing(np.abs(bh)) + 2.0**-1074)
        below_x = np.where(pos_c, below[None, :, None], ~below[None, :, None])  # c < 0 flips the comparison
        pl = [LO[:, prm[:, j], :] for j in range(prm.shape[1])]
        ph = [HI[:, prm[:, j], :] for j in range(prm.shape[1])]
        ok = (pos_c | neg_c) & np.isfinite(bl) & np.isfinite(bh)
        for j in range(prm.shape[1]):
            ok &= np.isfinite(pl[j]) & np.isfinite(ph[j])
        cdfs = {"nbinom": _nbinom_cdfs, "student": _student_cdfs}.get(fam_op) or BY_OP[fam_op].cdfs
        assert cdfs is not None
        if fam_op == "nbinom":
            pl, ph = _nbinom_params(pl, ph)
        elif fam_op == "student":
            ok &= pl[2] >= 0  # a negative variance: every run is invalid
            pl, ph = _student_params(pl, ph)
        else:
            fam = BY_OP[fam_op]
            for ends in (pl, ph):
                broken, _ = fam.invalid(ends)
                ok &= ~np.asarray(broken)
        strict = np.asarray(g["strict"])[None, :, None]
        lows, highs = [], []
        point_mass: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        dims = [j for j in range(len(pl)) if not np.array_equal(pl[j], ph[j])]  # known values: one corner
        same_b = np.array_equal(bl, bh)
        for corner in range(1 << len(dims)):
            args = list(pl)
            for i, j in enumerate(dims):
                if corner >> i & 1:
                    args[j] = ph[j]
            q_lo = cdfs(args, bl)  # (lt, le, gt, ge) at the lower break end
            q_hi = q_lo if same_b else cdfs(args, bh)
            # below-type X op b (lt/le): non-decreasing in b; above-type (gt/ge): non-increasing
            lows.append(np.where(below_x, np.where(strict, q_lo[0], q_lo[1]), np.where(strict, q_hi[2], q_hi[3])))
            highs.append(np.where(below_x, np.where(strict, q_hi[0], q_hi[1]), np.where(strict, q_lo[2], q_lo[3])))
            point_mass.append((q_lo[1], q_lo[0], q_hi[1]))  # Pr(X <= b_lo), Pr(X < b_lo), Pr(X <= b_hi)
        lo_all, hi_all = np.minimum.reduce(lows), np.maximum.reduce(highs)
        if fam_op in ("gamma", "exponential", "beta"):
            lo_all, hi_all = _end_clamps(fam_op, pl, ph, dims, b0l, b0h, below_x, strict, lo_all, hi_all)
        eq = np.asarray(g["eq"])
        if eq.any():  # X == b: Pr(X <= b) - Pr(X < b); over the box, sup <= sup - inf and inf >= inf - sup
            le_lo = np.minimum.reduce([c[0] for c in point_mass])
            lt_lo = np.minimum.reduce([c[1] for c in point_mass])
            lt_hi = np.maximum.reduce([c[1] for c in point_mass])
            le_hi = np.maximum.reduce([c[2] for c in point_mass])
            e_lo = np.where(bl == bh, np.maximum(le_lo - lt_hi, 0.0), 0.0)
            e_hi = np.minimum(np.maximum(le_hi - lt_lo, 0.0), 1.0)
            ne = np.asarray(g["ne"])[None, :, None]
            lo_all = np.where(eq[None, :, None], np.where(ne, 1.0 - e_hi, e_lo), lo_all)
            hi_all = np.where(eq[None, :, None], np.where(ne, 1.0 - e_lo, e_hi), hi_all)
        plo[:, pos, :], phi[:, pos, :] = lo_all, hi_all
        bad[:, pos, :] |= ~ok


def _end_clamps(fam_op: str, pl: list[np.ndarray], ph: list[np.ndarray], dims: list[int], b0l: np.ndarray,
                b0h: np.ndarray, below_x: np.ndarray, strict: np.ndarray, lo: np.ndarray,
                hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The point masses of the program's double R at the support's ends (``rounded_end_masses``: m0 =
    Pr(R = 0), and for Beta m1 = Pr(R = 1)), their smallest values over the parameter box's corners, bound
    the atom R op b for every b in [b0l, b0h]: R <= b holds when R = 0 (b >= 0), R < b too (b > 0); R > b,
    R >= b fail there (b >= 0, resp. b > 0); symmetrically at 1 for b < 1 (resp. b <= 1). So lows rise to
    m0 (m1) and highs fall to 1 - m0 (1 - m1) where those hold; the band-widened cdfs miss exactly these."""
    if fam_op == "exponential":
        return lo, hi  # m0 = rate 2^-1075 < 1e-15 for every finite rate: nothing to gain
    shape = lo.shape
    below = np.broadcast_to(below_x, shape)
    st = np.broadcast_to(strict, shape)
    at0 = np.where(st, b0l > 0, b0l >= 0)  # below: R = 0 satisfies it for every b
    not0 = np.where(st, b0l >= 0, b0l > 0)  # above: R = 0 fails it for every b
    at1 = np.where(st, b0h < 1, b0h <= 1)  # above: R = 1 satisfies it
    not1 = np.where(st, b0h <= 1, b0h < 1)  # below: R = 1 fails it
    # where an end can hold 1e-15 or more (a small shape; skipping a clamp is only looser): m0 <~ (2^-1075
    # scale)^k, scale = rate (Gamma) or a + b (Beta); m1 <~ (2^-54 (a + b))^b
    with np.errstate(all="ignore"):
        scale = np.log(ph[1]) if fam_op == "gamma" else np.log(ph[0] + ph[1] + 1.0)
        small0 = pl[0] * (745.2 - scale) < 40.0
        small1 = pl[1] * (37.5 - scale) < 40.0 if fam_op == "beta" else np.zeros(shape, dtype=bool)
    need = np.broadcast_to(small0, shape) & ((below & at0) | (~below & not0)) \
        | np.broadcast_to(small1, shape) & ((~below & at1) | (below & not1))
    if not need.any():
        return lo, hi
    m0 = np.ones(int(need.sum()))
    m1 = np.ones_like(m0)
    for corner in range(1 << len(dims)):
        args = list(pl)
        for i, j in enumerate(dims):
            if corner >> i & 1:
                args[j] = ph[j]
        ends = rounded_end_masses(fam_op, [np.broadcast_to(a, shape)[need] for a in args])
        assert ends is not None
        m0 = np.minimum(m0, np.where(np.isfinite(ends[0]), ends[0], 0.0))
        m1 = np.minimum(m1, np.where(np.isfinite(ends[1]), ends[1], 0.0))
    lo, hi = lo.copy(), hi.copy()
    b, a0, n0 = below[need], at0[need], not0[need]
    lo[need] = np.where(b & a0, np.maximum(lo[need], np.clip(m0, 0.0, 1.0)), lo[need])
    hi[need] = np.where(~b & n0, np.minimum(hi[need], 1.0 - np.clip(m0, 0.0, 1.0)), hi[need])
    if fam_op == "beta":
        a1, n1 = at1[need], not1[need]
        lo[need] = np.where(~b & a1, np.maximum(lo[need], np.clip(m1, 0.0, 1.0)), lo[need])
        hi[need] = np.where(b & n1, np.minimum(hi[need], 1.0 - np.clip(m1, 0.0, 1.0)), hi[need])
    return lo, hi


def _nbinom_cdfs(args: list[np.ndarray], x: np.ndarray) -> tuple[np.ndarray, ...]:
    """The negative binomial's one-sided probabilities from (k, p, q = 1 - p) (see ``_nbinom_params``):
    Pr(N <= n) = I_p(k, n + 1) reads only p (non-decreasing in p, non-increasing in k), Pr(N > n) =
    I_q(n + 1, k) reads only q (non-decreasing in q, in k): monotone in each argument, as corners need."""
    k, p, q = args
    fl, cm1 = np.floor(x), np.ceil(x) - 1

    def le(n: np.ndarray) -> np.ndarray:
        return np.where(n >= 0, special.betainc(k, np.maximum(n, 0.0) + 1, p), 0.0)

    def gt(n: np.ndarray) -> np.ndarray:
        return np.where(n >= 0, special.betainc(np.maximum(n, 0.0) + 1, k, q), 1.0)

    return le(cm1), le(fl), gt(fl), gt(cm1)


def _student_var(ir: IRProgram, u: int, readers: list[int], keep: set[int], bases: list[BaseVar],
                 atoms: list[Atom]) -> int | None:
    """The base variable of X in  g = Gamma(a, b); X = Gaussian(m, c / g)  (g read only there, c / g read
    only as X's variance, m and c deterministic), when every atom reads X alone; else None."""
    nodes = ir.nodes
    if nodes[u].op != "gamma" or len(readers) != 1:
        return None
    d = nodes[readers[0]]
    if d.op != "div" or d.args[1] != u or nodes[d.args[0]].level == RANDOM:
        return None
    xs = [r for r in keep if d.id in nodes[r].args]
    if len(xs) != 1 or nodes[xs[0]].op != "gaussian" or nodes[xs[0]].args != (nodes[xs[0]].args[0], d.id):
        return None
    x = nodes[xs[0]]
    if nodes[x.args[0]].level == RANDOM:
        return None
    xv = next((b.id for b in bases if b.draw == x.id), None)
    if xv is None or any(xv in {v for v, _ in a.lin} and len(a.lin) != 1 for a in atoms):
        return None
    return xv


def _student_params(pl: list[np.ndarray], ph: list[np.ndarray]) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """(a, b, c, m) intervals to (nu, loc, s): X = loc + s T_nu with nu = 2 a, s = sqrt(c b / a) (s is
    non-decreasing in c and b, non-increasing in a; four correctly rounded operations, widened 8 ulps)."""
    (al, bl, cl, ml), (ah, bh, ch, mh) = pl, ph
    s_lo = np.sqrt(np.maximum(cl, 0.0) * bl / ah) * (1 - 2 * WIDEN)
    s_hi = np.sqrt(np.maximum(ch, 0.0) * bh / al) * (1 + 2 * WIDEN)
    return [2.0 * al, ml, s_lo], [2.0 * ah, mh, s_hi]


def _student_cdfs(args: list[np.ndarray], x: np.ndarray) -> tuple[np.ndarray, ...]:
    """Pr(X < x), Pr(X <= x), Pr(X > x), Pr(X >= x) for X = loc + s T_nu (s = 0: a point mass at loc).
    Each is monotone in x, in loc, in s (with the sign of x - loc) and in nu (likewise): corners apply."""
    nu, loc, s = args
    live = s > 0
    z = (x - loc) / np.where(live, s, 1.0)
    cdf = np.where(live, special.stdtr(nu, z), (loc <= x).astype(float))
    sf = np.where(live, special.stdtr(nu, -z), (loc > x).astype(float))
    lt = np.where(live, cdf, (loc < x).astype(float))
    ge = np.where(live, sf, (loc >= x).astype(float))
    return lt, cdf, sf, ge


def _nbinom_params(pl: list[np.ndarray], ph: list[np.ndarray]) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """(k, rate) intervals to (k, p, q) intervals, p = rate / (1 + rate) and q = 1 / (1 + rate) (monotone in
    the rate; two correctly rounded operations each, widened by 4 ulps relative)."""
    (kl, rl), (kh, rh) = pl, ph
    p_lo, p_hi = rl / (1.0 + rl) * (1 - WIDEN), np.minimum(rh / (1.0 + rh) * (1 + WIDEN), 1.0)
    q_lo, q_hi = 1.0 / (1.0 + rh) * (1 - WIDEN), np.minimum(1.0 / (1.0 + rl) * (1 + WIDEN), 1.0)
    return [kl, p_lo, q_lo], [kh, p_hi, q_hi]


def _eval(node: object, plo: np.ndarray, phi: np.ndarray, LO: np.ndarray, HI: np.ndarray,
          gx: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) of Pr(formula true | U in cell), (B, C) each."""
    if isinstance(node, tuple):
        kind = node[0]
        if kind == "a":
            return plo[:, node[1], :], phi[:, node[1], :]
        if kind == "d":
            return (LO[:, node[1], :] > 0.5).astype(float), (HI[:, node[1], :] > 0.5).astype(float)
        lo, hi = _eval(node[1], plo, phi, LO, HI, gx)
        return 1.0 - hi, 1.0 - lo
    assert isinstance(node, _Junction)
    conj = node.conj
    glo, ghi = [], []
    pairs = node.pairs or (None,) * len(node.groups)
    for members, half, pair in zip(node.groups, node.half, pairs):
        parts = [_eval(m, plo, phi, LO, HI, gx) for m in members]
        if len(parts) == 1:
            lo, hi = parts[0]
        elif half is not None:
            lo, hi = _half(parts, half, conj)
        elif conj:
            lo = np.maximum(np.sum([p[0] for p in parts], axis=0) - (len(parts) - 1), 0.0)
            hi = np.minimum.reduce([p[1] for p in parts])
        else:
            lo = np.maximum.reduce([p[0] for p in parts])
            hi = np.minimum(np.sum([p[1] for p in parts], axis=0), 1.0)
        if pair is not None:  # both bounds are sound: keep the tighter of each
            b_lo, b_hi = _bvn_pair(pair, gx, conj)
            lo, hi = np.maximum(lo, b_lo), np.minimum(hi, b_hi)
        glo.append(lo)
        ghi.append(hi)
    if conj:
        return np.prod(glo, axis=0), np.prod(ghi, axis=0)
    return 1.0 - np.prod([1.0 - x for x in glo], axis=0), 1.0 - np.prod([1.0 - x for x in ghi], axis=0)


def _bvn_pair(pr: _Pair, gx: dict[str, np.ndarray], conj: bool) -> tuple[np.ndarray, np.ndarray]:
    """Two Gaussian literals eps_i Z_i < x_i (Z_i = L_i - M_i): Pr(both) = BVN(h1, h2, rho), h_i = x_i / sd_i,
    rho = eps1 eps2 Cov(L1, L2) / (sd1 sd2), is non-decreasing in h1, h2 and rho (Slepian), so the box of
    (h1, h2, rho) gives [BVN(lower ends), BVN(upper ends)] (bvn_lower's 1e-15 error: 1e-14 added). An or
    is 1 - Pr(both negations). Cells where an sd may be 0 or a value is not finite get [0, 1]."""
    (r1, r2), (n1, n2) = pr.rows, pr.neg
    if not conj:
        n1, n2 = not n1, not n2
    below = gx["below"]

    def lit(r: int, neg: bool) -> tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        eps = 1.0 if below[r] else -1.0
        x_in, x_out = gx["x_lo"][:, r], gx["x_hi"][:, r]
        if neg:
            eps, x_in, x_out = -eps, -x_out, -x_in
        s_lo, s_hi = _widen(np.sqrt(gx["Vl"][:, r]), np.sqrt(gx["Vh"][:, r]))
        s_lo = np.maximum(s_lo, 0.0)
        return eps, x_in, x_out, s_lo, s_hi

    e1, xi1, xo1, sl1, sh1 = lit(r1, n1)
    e2, xi2, xo2, sl2, sh2 = lit(r2, n2)
    ok = (sl1 > 0) & (sl2 > 0)
    with np.errstate(all="ignore"):
        h1 = _widen(np.minimum(xi1 / sl1, xi1 / sh1), np.maximum(xo1 / sl1, xo1 / sh1))
        h2 = _widen(np.minimum(xi2 / sl2, xi2 / sh2), np.maximum(xo2 / sl2, xo2 / sh2))
        a_l, a_h = gx["cl"][:, r1][:, pr.t1], gx["ch"][:, r1][:, pr.t1]  # (B, S, C)
        b_l, b_h = gx["cl"][:, r2][:, pr.t2], gx["ch"][:, r2][:, pr.t2]
        vl, vh = gx["vl"][:, r1][:, pr.t1], gx["vh"][:, r1][:, pr.t1]  # one variable: one variance
        ps = np.stack([a_l * b_l, a_l * b_h, a_h * b_l, a_h * b_h])
        p_lo, p_hi = np.min(ps, axis=0), np.max(ps, axis=0)
        t_lo, t_hi = np.minimum(p_lo * vl, p_lo * vh), np.maximum(p_hi * vl, p_hi * vh)
        # a sum of n terms of either sign: off by at most n eps times their magnitudes, plus 2^-1074 each
        # where a product is subnormal
        n_sh = t_lo.shape[1]
        c_err = n_sh * EPS * np.sum(np.maximum(np.abs(t_lo), np.abs(t_hi)), axis=1) + n_sh * 2.0**-1074
        cov_lo, cov_hi = _widen(np.sum(t_lo, axis=1) - c_err, np.sum(t_hi, axis=1) + c_err)
        d_lo, d_hi = _widen(sl1 * sl2, sh1 * sh2)
        rs = np.stack([cov_lo / d_lo, cov_lo / d_hi, cov_hi / d_lo, cov_hi / d_hi])
        rho_lo, rho_hi = _widen(np.min(rs, axis=0), np.max(rs, axis=0))
        if e1 * e2 < 0:
            rho_lo, rho_hi = -rho_hi, -rho_lo
        rho_lo, rho_hi = np.clip(rho_lo, -1.0, 1.0), np.clip(rho_hi, -1.0, 1.0)
        ok &= np.isfinite(h1[0]) & np.isfinite(h1[1]) & np.isfinite(h2[0]) & np.isfinite(h2[1]) \
            & ~np.isnan(rho_lo) & ~np.isnan(rho_hi)
        z = np.zeros_like(h1[0])
        lo = bvn_lower(np.where(ok, h1[0], z), np.where(ok, h2[0], z), np.where(ok, rho_lo, z)) - 1e-14
        hi = bvn_lower(np.where(ok, h1[1], z), np.where(ok, h2[1], z), np.where(ok, rho_hi, z)) + 1e-14
    lo, hi = np.where(ok, np.maximum(lo, 0.0), 0.0), np.where(ok, np.minimum(hi, 1.0), 1.0)
    return (lo, hi) if conj else (1.0 - hi, 1.0 - lo)


def _half(parts: list[tuple[np.ndarray, np.ndarray]], above: tuple[bool, ...], conj: bool) -> tuple[np.ndarray, np.ndarray]:
    """Literals on one scalar variable: the conjunction of half-lines (an or through its complement)."""
    if not conj:  # or = not (and of the negations): a negated literal flips its side and its bounds
        lo, hi = _half([(1.0 - h, 1.0 - lo_) for lo_, h in parts], tuple(not a for a in above), True)
        return 1.0 - hi, 1.0 - lo
    one = np.ones_like(parts[0][0])
    a_lo = np.minimum.reduce([p[0] for p, a in zip(parts, above) if a] or [one])
    a_hi = np.minimum.reduce([p[1] for p, a in zip(parts, above) if a] or [one])
    b_lo = np.minimum.reduce([p[0] for p, a in zip(parts, above) if not a] or [one])
    b_hi = np.minimum.reduce([p[1] for p, a in zip(parts, above) if not a] or [one])
    return np.maximum(a_lo + b_lo - 1.0, 0.0), np.maximum(a_hi + b_hi - 1.0, 0.0)
