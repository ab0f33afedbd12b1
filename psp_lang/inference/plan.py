"""Query planning: an IR in, a plan out that answers every query of that input shape.

A plan holds (1) a vectorised evaluator of the deterministic nodes (``det_eval``); (2) the affine form of
each random numeric node where it has one, with coefficients as deterministic nodes (``affine``); (3) the
returned bool as a formula over atoms (comparisons of random values, Bernoulli draws; ``formula``),
flattened into n-ary conjunctions. ``bounds`` groups the unrolled instances of each sub-formula into
templates and bounds them with arrays over the instances.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .. import diagnostics as D
from ..distributions import DRAW_OPS
from ..ir.program import RANDOM, IRProgram, Node
from .affine import Affine, BaseVar, SymDet, affine_forms, diff_mag
from .det_eval import DetEval
from .formula import ORDER_OPS, And, Atom, AtomRef, DetRef, Formula, Kind, Not, Or, junction, nnf

MAX_DRAW_VISITS = 300_000  # IR nodes visited to find the draws of non-affine atoms, in all


@dataclass
class Plan:
    """What every query of one input shape reads: the node table, the base variables, the atoms, the formula."""

    ir: IRProgram
    sym: SymDet
    det: DetEval
    bases: list[BaseVar]
    atoms: list[Atom]
    formula: Formula
    conjuncts: list[tuple[Formula, int]] = field(default_factory=list)  # (formula, IR node) of the top AND
    negated: bool = False
    forms: dict[int, Affine] = field(default_factory=dict)  # affine forms of random numeric nodes
    cut_notes: list[str] = field(default_factory=list)  # work limits the plan hit (shown with every bound)
    # a sub-plan whose formula reads extra deterministic inputs (a case of some draws, see ``condition``): its
    # IR no longer says what the formula computes, so only the formula-level methods may bound it
    formula_only: bool = False
    node_formula: dict[int, Formula] = field(default_factory=dict)  # the formula of each random bool node seen


def gauss_literal_ids(plan: Plan, f: Formula) -> list[tuple[int, bool]] | None:
    """The literals of f (after nnf: an AND of them, or one) when each is a Gaussian order comparison: (atom
    id, whether it is negated); None otherwise."""
    g = nnf(f)
    out: list[tuple[int, bool]] = []
    for lit in (g.children if isinstance(g, And) else (g,)):
        neg = isinstance(lit, Not)
        x = lit.child if isinstance(lit, Not) else lit
        if not isinstance(x, AtomRef):
            return None
        a = plan.atoms[x.id]
        if a.kind != Kind.GAUSS or a.op not in ORDER_OPS:
            return None
        out.append((x.id, neg))
    return out


def gauss_literals(plan: Plan, f: Formula) -> tuple[list[Atom], list[bool]] | None:
    """``gauss_literal_ids`` as the atoms themselves and their negations."""
    ids = gauss_literal_ids(plan, f)
    if ids is None:
        return None
    return [plan.atoms[i] for i, _ in ids], [neg for _, neg in ids]


def build_plan(ir: IRProgram) -> Plan:
    """The plan of an IR (see the module docstring)."""
    sym = SymDet(ir)
    forms, bases, why = affine_forms(ir, sym)
    nodes = ir.nodes
    atoms: list[Atom] = []
    atom_of: dict[object, int] = {}
    budget = [MAX_DRAW_VISITS]  # shared by all _draws_of calls; below 0: some draws sets are incomplete

    def supports(lin: tuple[tuple[int, int], ...]) -> frozenset[int]:
        return frozenset(bases[v].draw for v, _ in lin)  # draw node ids: one id space for all atoms

    def make_atom(ref: int, op: str | None = None, x: int | None = None, y: int | None = None) -> int:
        key = ref if op is None else (ref, op, x, y)
        if key in atom_of:
            return atom_of[key]  # type: ignore[index]
        n = nodes[ref]
        if op is not None:
            assert x is not None and y is not None
            a = _compare_atom(ref, op, x, y)
        elif n.op == "bernoulli":
            a = Atom(ref, Kind.BERN, "", (), n.args[0], frozenset([ref]))
            if nodes[n.args[0]].level == RANDOM:
                a = Atom(ref, Kind.OPAQUE, "", (), -1, _draws_of(ir, ref, budget), D.atom_bernoulli_random())
        else:
            a = _compare_atom(ref, n.op, n.args[0], n.args[1])
        atoms.append(a)
        atom_of[key] = len(atoms) - 1  # type: ignore[index]
        return len(atoms) - 1

    def _compare_atom(ref: int, op: str, x: int, y: int) -> Atom:
        fx = forms.get(x) if sym.levels[x] == RANDOM else Affine(x, ())
        fy = forms.get(y) if sym.levels[y] == RANDOM else Affine(y, ())
        if fx is None or fy is None:
            reason = why.get(x) or why.get(y) or D.atom_not_affine()
            return Atom(ref, Kind.OPAQUE, op, (), -1, _draws_of(ir, ref, budget), reason)
        terms = dict(fx.terms)
        for v, c in fy.terms:
            nc = sym.op("neg", c)
            terms[v] = sym.op("add", terms[v], nc) if v in terms else nc
        lin = tuple(sorted(terms.items()))
        thr = sym.op("sub", fy.offset, fx.offset)
        fams = {bases[v].family for v, _ in lin}
        # the engine's own arithmetic is exact on ints (a synthetic node, -t of a split |e| < t, counts as double)
        ints = all(v < len(ir.nodes) and ir.nodes[v].type == "int" for v in (x, y))
        exact = fx.exact and fy.exact and (ints or (
            all(sym.is_const(c, 1.0) or sym.is_const(c, -1.0) for _, c in lin)
            and (sym.is_const(fx.offset, 0.0) or sym.is_const(fy.offset, 0.0))))
        # bounds on the magnitudes the arithmetic on the way passed through (see ``overflow``)
        mag = diff_mag(sym, fx, fy)  # (error variables both sides carry are merged signed first)
        # (the chain maxima of sum |c|, not the path sums Affine.big: those compound through a feedback loop)
        big = sym.op("add", *(g.cbig if g.cbig >= 0 else sym.const(1.0 if g.terms else 0.0) for g in (fx, fy)))
        sides = [g for g in (fx, fy) if g.terms]
        inner = big if len(sides) != 1 else sides[0].cinner if sides[0].cinner >= 0 else sym.const(0.0)
        if fams <= {"gaussian"}:
            return Atom(ref, Kind.GAUSS, op, lin, thr, supports(lin), "", mag, exact, big, inner)
        if len(lin) == 1:
            return Atom(ref, Kind.OTHER, op, lin, thr, supports(lin), "", -1, exact, big, inner)
        return Atom(ref, Kind.OPAQUE, op, lin, thr, supports(lin), D.atom_mixed_draws(), mag, exact, big, inner)

    flip = {"lt": "gt", "le": "ge", "gt": "lt", "ge": "le"}

    def compare(ref: int, op: str, x: int, y: int) -> Formula:
        """x op y as a formula; abs/min/max of random values against a bound become and/or of comparisons."""
        lx, ly, ox, oy = sym.levels[x], sym.levels[y], sym.ops[x], sym.ops[y]
        if lx != RANDOM and ly != RANDOM:  # a part of a split min/max/abs that compares known values
            return DetRef(sym.op(op, x, y))
        if op in flip and ly == RANDOM and oy in ("abs", "min", "max") and lx != RANDOM:
            return compare(ref, flip[op], y, x)
        if op in flip and lx == RANDOM and ox in ("abs", "min", "max") and ly != RANDOM:
            below = op in ("lt", "le")
            if ox == "abs":
                inner = sym.args[x][0]
                neg_y = sym.op("neg", y)
                # |e| < t  <=>  e < t and -e < t  <=> e < t and e > -t  (and |e| > t: either)
                return junction(below, (compare(ref, op, inner, y), compare(ref, flip[op], inner, neg_y)))
            a, b = sym.args[x]
            conj = (ox == "max") == below  # max(a,b) < t: both; min(a,b) < t: either
            # (max(NaN, b) is NaN, which compares false: "either" is the program's meaning only where no
            # operand may be NaN, as an affine form of draws; "both" is false with a NaN either way)
            if conj or all(sym.levels[r] != RANDOM or r in forms for r in (a, b)):
                return junction(conj, (compare(ref, op, a, y), compare(ref, op, b, y)))
        if (x, y) == tuple(nodes[ref].args) and op == nodes[ref].op:
            return AtomRef(make_atom(ref))
        return AtomRef(make_atom(ref, op, x, y))

    memo: dict[int, Formula] = {}

    def formula(ref: int) -> Formula:
        got = memo.get(ref)
        if got is not None:
            return got
        n = nodes[ref]
        if n.level != RANDOM:
            f: Formula = DetRef(ref)
        elif n.op in ("and", "or"):
            # flatten chains of the same operator (the paper's isSafe = isSafe && ...)
            f = junction(n.op == "and", [formula(r) for r in _operands(nodes, ref, n.op)])
        elif n.op == "not":
            f = Not(formula(n.args[0]))
        elif n.op in ("eq", "ne") and nodes[n.args[0]].type == "bool":
            a, b = formula(n.args[0]), formula(n.args[1])
            same = Or((And((a, b)), And((Not(a), Not(b)))))
            f = same if n.op == "eq" else Not(same)
        elif n.op in ("lt", "le", "gt", "ge", "eq", "ne"):
            f = compare(ref, n.op, n.args[0], n.args[1])
        else:
            f = AtomRef(make_atom(ref))
        memo[ref] = f
        return f

    top = formula(ir.output)
    if budget[0] < 0:  # some atom's draws were not traced: treat every atom as dependent on every other
        for i, a in enumerate(atoms):
            atoms[i] = Atom(a.node, a.kind, a.op, a.lin, a.threshold, a.draws | {-1}, a.reason, a.mag, a.exact, a.big,
                            a.inner)
    det = DetEval(sym.ops, sym.args, sym.levels, sym.attrs, {p.name: p.shape for p in ir.params})
    sym.sealed = True  # (Affine.mag of a form no leaf reads would need a new node: refused from now on)
    plan = Plan(ir, sym, det, bases, atoms, top)
    plan.forms = forms
    plan.node_formula = memo
    if budget[0] < 0:
        plan.cut_notes.append(D.plan_draw_trace_cut(MAX_DRAW_VISITS))
    # the conjuncts of the top-level AND, with the IR node each came from (for --explain)
    out = nodes[ir.output]
    if isinstance(top, And):
        plan.conjuncts = [(memo[r], r) for r in _operands(nodes, ir.output, "and")]
    elif isinstance(top, Or):
        plan.negated = True
        plan.conjuncts = [(Not(memo[r]), r) for r in _operands(nodes, ir.output, "or")]
    else:
        plan.conjuncts = [(top, out.id)]
    return plan


def _operands(nodes: list[Node], ref: int, op: str) -> list[int]:
    """The operands of a chain of random and/or nodes of one kind, left to right."""
    out: list[int] = []
    stack = [ref]
    seen: set[int] = set()  # x && x is x: a shared operand (a value read twice) is taken once
    while stack:
        r = stack.pop()
        if r in seen:
            continue
        seen.add(r)
        m = nodes[r]
        if m.op == op and m.level == RANDOM:
            stack.extend(reversed(m.args))
        else:
            out.append(r)
    return out


def _draws_of(ir: IRProgram, ref: int, budget: list[int]) -> frozenset[int]:
    """The draws a node depends on. Each visit costs one unit of budget[0]; once it is spent the answer is
    {-1} (unknown) and the caller makes every atom depend on every other (sound: dependence is never assumed
    away)."""
    out: set[int] = set()
    stack = [ref]
    seen: set[int] = set()
    while stack:
        r = stack.pop()
        if r in seen:
            continue
        seen.add(r)
        budget[0] -= 1
        if budget[0] < 0:
            return frozenset([-1])
        n = ir.nodes[r]
        if n.op in DRAW_OPS:
            out.add(r)
        stack.extend(a for a in n.args if ir.nodes[a].level == RANDOM)
    return frozenset(out)
