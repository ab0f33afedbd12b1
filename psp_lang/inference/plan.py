"""Query planning: an IR in, a plan out that answers every query of that input shape.

A plan holds (1) a vectorised evaluator of the deterministic nodes, grouped by
depth and operation so that a query costs a few numpy calls, not one per node;
(2) the affine-Gaussian form of each random numeric node where it has one,
with coefficients as deterministic nodes; (3) the returned bool as a formula over
atoms (comparisons of random values, Bernoulli draws), flattened into n-ary
conjunctions, with the unrolled instances of each sub-formula grouped into
templates of identical structure so that bounds are computed per template with
arrays over the instances.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..ir.program import CONST, DRAWS, RANDOM, IRProgram, Node


def _trunc_div(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.trunc(a / b)


NP_OPS: dict[str, Any] = {
    "add": np.add, "sub": np.subtract, "mul": np.multiply, "div": np.divide, "idiv": _trunc_div,
    "mod": np.fmod, "neg": np.negative, "lt": np.less, "le": np.less_equal, "gt": np.greater,
    "ge": np.greater_equal, "eq": np.equal, "ne": np.not_equal, "and": np.logical_and, "or": np.logical_or,
    "not": np.logical_not, "abs": np.abs, "sqrt": np.sqrt, "exp": np.exp, "log": np.log, "sin": np.sin,
    "cos": np.cos, "tan": np.tan, "atan2": np.arctan2, "pow": np.power, "min": np.minimum, "max": np.maximum,
    "floor": np.floor, "ceil": np.ceil,
}


# --- the deterministic evaluator -----------------------------------------------------------

class DetEval:
    """Evaluates every constant and deterministic node of a node table for given parameter values."""

    def __init__(self, ops: list[str], args: list[tuple[int, ...]], levels: list[int], attrs: list[object],
                 params: dict[str, tuple[int, ...]]) -> None:
        n = len(ops)
        self.size = n + 1  # the last slot holds a constant 0 for "no such entry"
        self.zero = n
        base = np.zeros(self.size)
        depth = np.zeros(n, dtype=np.int64)
        groups: dict[tuple[int, str], list[int]] = defaultdict(list)
        param_nodes: dict[str, tuple[list[int], list[int]]] = defaultdict(lambda: ([], []))
        for i in range(n):
            op, lv = ops[i], levels[i]
            if lv == RANDOM:
                continue
            if op == "const":
                base[i] = float(attrs[i])  # type: ignore[arg-type]
            elif op == "param":
                pair = attrs[i]
                assert isinstance(pair, tuple)
                name: str = pair[0]
                idx: int | None = pair[1]
                param_nodes[name][0].append(i)
                param_nodes[name][1].append(0 if idx is None else idx)
            else:
                d = 1 + max((depth[a] for a in args[i]), default=0)
                depth[i] = d
                groups[(int(d), op)].append(i)
        self.base = base
        self.params = {k: (np.array(v[0]), np.array(v[1])) for k, v in param_nodes.items()}
        self.steps = []
        for (_d, op), ids in sorted(groups.items()):
            arity = len(args[ids[0]])
            cols = [np.array([args[i][j] for i in ids]) for j in range(arity)]
            self.steps.append((NP_OPS[op], np.array(ids), cols))

    def run(self, values: dict[str, np.ndarray]) -> np.ndarray:
        return self.run_batch({k: np.asarray(v, dtype=np.float64)[None] for k, v in values.items()})[0]

    def run_batch(self, values: dict[str, np.ndarray]) -> np.ndarray:
        """Values for B candidates at once: each parameter has a leading batch axis; (B, size) out."""
        B = next(iter(values.values())).shape[0] if values else 1
        vals = np.tile(self.base, (B, 1))
        for name, (ids, flat) in self.params.items():
            vals[:, ids] = np.asarray(values[name], dtype=np.float64).reshape(B, -1)[:, flat]
        with np.errstate(all="ignore"):
            for f, ids, cols in self.steps:
                vals[:, ids] = f(*[vals[:, c] for c in cols])
        return vals


# --- affine forms --------------------------------------------------------------------------

@dataclass(frozen=True)
class BaseVar:
    """A primitive random scalar: a Gaussian draw, an MVN component, or another family's draw."""

    id: int
    family: str  # "gaussian" | "beta" | "gamma" | "exponential" | "poisson" | "bernoulli"
    block: int  # Gaussian variables in one block may correlate (an MVN); others are independent
    draw: int  # the IR draw node
    mean: int  # det node of the mean (Gaussians)
    args: tuple[int, ...] = ()  # det nodes of the family's parameters (non-Gaussian)


@dataclass
class Affine:
    offset: int  # det node
    terms: tuple[tuple[int, int], ...]  # (base var id, det coefficient node), sorted by var

    def gaussian(self, bases: list[BaseVar]) -> bool:
        return all(bases[v].family == "gaussian" for v, _ in self.terms)


class SymDet:
    """Synthetic deterministic nodes the plan adds (coefficients, offsets), with folding and sharing."""

    def __init__(self, ir: IRProgram) -> None:
        self.ops = [n.op for n in ir.nodes]
        self.args = [n.args for n in ir.nodes]
        self.levels = [n.level for n in ir.nodes]
        self.attrs: list[object] = [n.attr for n in ir.nodes]
        self.consts: dict[float, int] = {}
        self.cse: dict[tuple[str, tuple[int, ...]], int] = {}
        for n in ir.nodes:
            if n.op == "const" and n.type != "bool":
                self.consts.setdefault(float(n.attr), n.id)  # type: ignore[arg-type]

    def const(self, v: float) -> int:
        ref = self.consts.get(v)
        if ref is None:
            ref = self._add("const", (), CONST, v)
            self.consts[v] = ref
        return ref

    def _add(self, op: str, args: tuple[int, ...], level: int, attr: object = None) -> int:
        self.ops.append(op)
        self.args.append(args)
        self.levels.append(level)
        self.attrs.append(attr)
        return len(self.ops) - 1

    def is_const(self, ref: int, v: float) -> bool:
        return self.ops[ref] == "const" and float(self.attrs[ref]) == v  # type: ignore[arg-type]

    def op(self, op: str, *args: int) -> int:
        if op == "mul":
            a, b = args
            if self.is_const(a, 1.0):
                return b
            if self.is_const(b, 1.0):
                return a
            if self.is_const(a, 0.0) or self.is_const(b, 0.0):
                return self.const(0.0)
        if op in ("add", "sub") and self.is_const(args[1], 0.0):
            return args[0]
        if op == "add" and self.is_const(args[0], 0.0):
            return args[1]
        if all(self.ops[a] == "const" for a in args):
            vals = [float(self.attrs[a]) for a in args]  # type: ignore[arg-type]
            with np.errstate(all="ignore"):
                return self.const(float(NP_OPS[op](*vals)))
        key = (op, args)
        ref = self.cse.get(key)
        if ref is None:
            level = max(self.levels[a] for a in args)
            ref = self._add(op, args, level)
            self.cse[key] = ref
        return ref


MAX_AFFINE_TERMS = 1_000_000  # terms of all affine forms together (a sum of T draws per step costs T^2 / 2)
MAX_DRAW_VISITS = 300_000  # IR nodes visited to find the draws of non-affine atoms, in all


def affine_forms(ir: IRProgram, sym: SymDet) -> tuple[dict[int, Affine], list[BaseVar], dict[int, str]]:
    """The affine form of each random numeric node that has one; why the others do not. Once the forms
    would hold more than MAX_AFFINE_TERMS terms in all, further nodes get none (their comparisons are
    then bounded by [0, 1], with that reason)."""
    nodes = ir.nodes
    total = 0
    forms: dict[int, Affine] = {}
    bases: list[BaseVar] = []
    why: dict[int, str] = {}
    zero = sym.const(0.0)
    one = sym.const(1.0)

    def det_form(ref: int) -> Affine:
        return Affine(ref, ())

    def form_of(ref: int) -> Affine | None:
        n = nodes[ref]
        if n.level != RANDOM:
            return det_form(ref)
        return forms.get(ref)

    def combine(a: Affine, b: Affine, sign: float) -> Affine:
        terms = dict(a.terms)
        for v, c in b.terms:
            cb = c if sign > 0 else sym.op("neg", c)
            terms[v] = sym.op("add", terms[v], cb) if v in terms else cb
        off = sym.op("add" if sign > 0 else "sub", a.offset, b.offset)
        return Affine(off, tuple(sorted(terms.items())))

    def scale(a: Affine, k: int) -> Affine:
        return Affine(sym.op("mul", a.offset, k), tuple((v, sym.op("mul", c, k)) for v, c in a.terms))

    mvn_blocks: dict[int, int] = {}
    for n in nodes:
        if n.level != RANDOM or n.type == "bool" or n.op == "mvn":
            continue
        op = n.op
        f: Affine | None = None
        reason = ""
        if op == "gaussian":
            mean, var = n.args
            if nodes[var].level == RANDOM:
                reason = "its variance is random"
            else:
                mf = form_of(mean)
                if mf is None:
                    reason = "its mean is not affine in Gaussian draws"
                else:
                    det_mean = nodes[mean].level != RANDOM
                    bv = BaseVar(len(bases), "gaussian", len(bases), n.id, mean if det_mean else zero, (var,))
                    bases.append(bv)
                    f = Affine(zero, ((bv.id, one),)) if det_mean else combine(mf, Affine(zero, ((bv.id, one),)), 1)
        elif op == "elem":
            mvn = nodes[n.args[0]]
            k = int(mvn.attr)  # type: ignore[call-overload]
            if any(nodes[a].level == RANDOM for a in mvn.args):
                reason = "its mean or covariance is random"
            else:
                block = mvn_blocks.setdefault(mvn.id, len(bases))
                j = int(n.attr)  # type: ignore[call-overload]
                bv = BaseVar(len(bases), "gaussian", block, mvn.id, mvn.args[j], (k, j))
                bases.append(bv)
                f = Affine(zero, ((bv.id, one),))
        elif op in ("beta", "gamma", "exponential", "poisson"):
            if any(nodes[a].level == RANDOM for a in n.args):
                reason = "its parameters are random"
            else:
                bv = BaseVar(len(bases), op, len(bases), n.id, zero, n.args)
                bases.append(bv)
                f = Affine(zero, ((bv.id, one),))
        elif op in ("add", "sub"):
            a, b = form_of(n.args[0]), form_of(n.args[1])
            if a is not None and b is not None:
                f = combine(a, b, 1 if op == "add" else -1)
        elif op == "neg":
            a = form_of(n.args[0])
            if a is not None:
                f = scale(a, sym.const(-1.0))
        elif op == "mul":
            x, y = n.args
            if nodes[x].level != RANDOM and form_of(y) is not None:
                f = scale(form_of(y), x)  # type: ignore[arg-type]
            elif nodes[y].level != RANDOM and form_of(x) is not None:
                f = scale(form_of(x), y)  # type: ignore[arg-type]
            else:
                reason = "it multiplies two random values"
        elif op == "div":
            x, y = n.args
            if nodes[y].level != RANDOM and form_of(x) is not None:
                f = scale(form_of(x), sym.op("div", one, y))  # type: ignore[arg-type]
            else:
                reason = "it divides by a random value"
        else:
            reason = f"'{op}' is not affine"
        if f is not None and total + len(f.terms) > MAX_AFFINE_TERMS:
            f, reason = None, f"its affine form would take the forms past {MAX_AFFINE_TERMS:,} terms in all (the limit)"
        if f is not None:
            forms[n.id] = f
            total += len(f.terms)
        else:
            inner = next((why[a] for a in n.args if a in why), None)
            why[n.id] = inner or f"{op} at line {n.span.line}: {reason or 'an input is not affine'}"
    return forms, bases, why


# --- formulas ------------------------------------------------------------------------------

# A formula is a nested tuple: ("and", [f...]) | ("or", [f...]) | ("not", f) | ("atom", i) | ("det", node)
Formula = tuple[Any, ...]


@dataclass
class Atom:
    node: int  # the IR node (a comparison or a Bernoulli draw)
    kind: str  # "gauss" | "other" | "bern" | "opaque"
    op: str  # for comparisons: lt le gt ge eq ne, read as  L op threshold
    lin: tuple[tuple[int, int], ...]  # the linear part: (base var, coef node)
    threshold: int  # det node: the comparison is  sum(coef * var) op threshold
    draws: frozenset[int]  # base-variable blocks / draw ids it depends on (for independence)
    reason: str = ""


@dataclass
class Plan:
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


def build_plan(ir: IRProgram) -> Plan:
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
            a = Atom(ref, "bern", "", (), n.args[0], frozenset([ref]))
            if nodes[n.args[0]].level == RANDOM:
                a = Atom(ref, "opaque", "", (), -1, _draws_of(ir, ref, budget), "its probability is random")
        else:
            a = _compare_atom(ref, n.op, n.args[0], n.args[1])
        atoms.append(a)
        atom_of[key] = len(atoms) - 1  # type: ignore[index]
        return len(atoms) - 1

    def _compare_atom(ref: int, op: str, x: int, y: int) -> Atom:
        if True:
            fx, fy = (forms.get(x) if sym.levels[x] == RANDOM else Affine(x, ())), \
                     (forms.get(y) if sym.levels[y] == RANDOM else Affine(y, ()))
            if fx is None or fy is None:
                reason = why.get(x) or why.get(y) or "not affine"
                a = Atom(ref, "opaque", op, (), -1, _draws_of(ir, ref, budget), reason)
            else:
                terms = dict(fx.terms)
                for v, c in fy.terms:
                    nc = sym.op("neg", c)
                    terms[v] = sym.op("add", terms[v], nc) if v in terms else nc
                lin = tuple(sorted(terms.items()))
                thr = sym.op("sub", fy.offset, fx.offset)
                fams = {bases[v].family for v, _ in lin}
                if fams <= {"gaussian"}:
                    a = Atom(ref, "gauss", op, lin, thr, supports(lin))
                elif len(lin) == 1:
                    a = Atom(ref, "other", op, lin, thr, supports(lin))
                else:
                    a = Atom(ref, "opaque", op, lin, thr, supports(lin),
                             "it mixes a non-Gaussian draw with other draws")
        return a

    flip = {"lt": "gt", "le": "ge", "gt": "lt", "ge": "le"}

    def compare(ref: int, op: str, x: int, y: int) -> Formula:
        """x op y as a formula; abs/min/max of random values against a bound become and/or of comparisons."""
        lx, ly, ox, oy = sym.levels[x], sym.levels[y], sym.ops[x], sym.ops[y]
        if op in flip and ly == RANDOM and oy in ("abs", "min", "max") and lx != RANDOM:
            return compare(ref, flip[op], y, x)
        if op in flip and lx == RANDOM and ox in ("abs", "min", "max") and ly != RANDOM:
            below = op in ("lt", "le")
            if ox == "abs":
                inner = sym.args[x][0]
                neg_y = sym.op("neg", y)
                if below:  # |e| < t  <=>  e < t and -e < t  <=> e < t and e > -t
                    return ("and", [compare(ref, op, inner, y), compare(ref, flip[op], inner, neg_y)])
                return ("or", [compare(ref, op, inner, y), compare(ref, flip[op], inner, neg_y)])
            a, b = sym.args[x]
            conj = (ox == "max") == below  # max(a,b) < t: both; min(a,b) < t: either
            return ("and" if conj else "or", [compare(ref, op, a, y), compare(ref, op, b, y)])
        if (x, y) == tuple(nodes[ref].args) and op == nodes[ref].op:
            return ("atom", make_atom(ref))
        return ("atom", make_atom(ref, op, x, y))

    memo: dict[int, Formula] = {}

    def formula(ref: int) -> Formula:
        got = memo.get(ref)
        if got is not None:
            return got
        n = nodes[ref]
        if n.level != RANDOM:
            f: Formula = ("det", ref)
        elif n.op in ("and", "or"):
            # flatten chains of the same operator (the paper's isSafe = isSafe && ...)
            f = (n.op, [formula(r) for r in _operands(nodes, ref, n.op)])
        elif n.op == "not":
            f = ("not", formula(n.args[0]))
        elif n.op in ("eq", "ne") and nodes[n.args[0]].type == "bool":
            a, b = formula(n.args[0]), formula(n.args[1])
            same = ("or", [("and", [a, b]), ("and", [("not", a), ("not", b)])])
            f = same if n.op == "eq" else ("not", same)
        elif n.op in ("lt", "le", "gt", "ge", "eq", "ne"):
            f = compare(ref, n.op, n.args[0], n.args[1])
        else:
            f = ("atom", make_atom(ref))
        memo[ref] = f
        return f

    top = formula(ir.output)
    if budget[0] < 0:  # some atom's draws were not traced: treat every atom as dependent on every other
        for i, a in enumerate(atoms):
            atoms[i] = Atom(a.node, a.kind, a.op, a.lin, a.threshold, a.draws | {-1}, a.reason)
    det = DetEval(sym.ops, sym.args, sym.levels, sym.attrs, {p.name: p.shape for p in ir.params})
    plan = Plan(ir, sym, det, bases, atoms, top)
    plan.forms = forms
    if budget[0] < 0:
        plan.cut_notes.append(f"tracing the draws of non-affine comparisons stopped at {MAX_DRAW_VISITS:,} IR nodes "
                              "(the limit): all comparisons were treated as dependent")
    # the conjuncts of the top-level AND, with the IR node each came from (for --explain)
    out = nodes[ir.output]
    if top[0] == "and":
        plan.conjuncts = [(memo[r], r) for r in _operands(nodes, ir.output, "and")]
    elif top[0] == "or":
        plan.negated = True
        plan.conjuncts = [(("not", memo[r]), r) for r in _operands(nodes, ir.output, "or")]
    else:
        plan.conjuncts = [(top, out.id)]
    return plan


def _operands(nodes: list[Node], ref: int, op: str) -> list[int]:
    """The operands of a chain of random and/or nodes of one kind, left to right."""
    out: list[int] = []
    stack = [ref]
    while stack:
        r = stack.pop()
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
        if n.op in DRAWS:
            out.add(r)
        stack.extend(a for a in n.args if ir.nodes[a].level == RANDOM)
    return frozenset(out)


def formula_atoms(f: Formula, out: list[int] | None = None) -> list[int]:
    if out is None:
        out = []
    tag = f[0]
    if tag == "atom":
        out.append(f[1])
    elif tag == "not":
        formula_atoms(f[1], out)
    elif tag in ("and", "or"):
        for g in f[1]:
            formula_atoms(g, out)
    return out

