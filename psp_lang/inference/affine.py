"""Affine forms: the IR's random numeric nodes in, each one's form  offset + sum(coef * base variable)  out.

The base variables are the primitive random scalars (a Gaussian draw, an MVN component, another family's
scalar draw); coefficients and offsets are deterministic nodes that ``SymDet`` adds to the node table.

The program's rounding (``Affine.mag``). Write E(x) for the program's computed value of node x minus the
engine's form of x at the same draws, less the rounding of the random part (which the consumers allow for
relatively, as before). Each double operation of the program on the way rounds its result r once,
fl(r) = r (1 + d) + h, |d| <= u = 2^-53, |h| <= 2^-1075 (h only for a product or quotient in the subnormal
range: sums of doubles that land there are exact); the engine's own offset node rounds likewise. So every
operation is an error *source* of at most u times (|its offsets| + 2^-1021), in units of u ("magnitudes"),
and E(x) = sum over sources j of s_xj e_j with s_xj the exact sensitivity of x to source j. The old bound,
|k| (mag + |offset|) per scaling and mag_a + mag_b per sum, is the sum of |s_xj| over every *path* from j to
x: for a feedback loop x_t+1 = A x_t that grows like the path sums of A to the T (PD controller, T = 100:
1e19) even where A is stable, so the allowance swamped the answer. The signed sum needs correlation kept:
(1) Error variables. At a node n whose value has two or more consumers that propagate errors (its error
    may come back together with itself later), its scalar part rho_n (below) becomes a variable e_n with
    |e_n| <= u M_n (M_n = the scalar bound at n), which its consumers carry SIGNED: each form holds terms
    (variable, coefficient node c, abs node a, hops), c scaled and added exactly like the form's own
    coefficients, a the same on absolute values (|k| a, a_1 + a_2), hops the operations since the variable
    was made. Identity: E(x) = sum_j c*_xj e_j + rho_x, c*_xj the exact sensitivity of x to the value at n_j
    (any set of boundary nodes gives such an identity: e_j is the actual error there), rho_x the sources
    since, bounded by the scalar recursion above (no boundary in between: no path from one source reaches x
    twice, so that is the exact worst case). Triangle inequality: |E(x)| <= u (rho bound + sum_j |c*_xj| M_j).
(2) Second order. The program applies each rounding to its error too ((x + e)(1 + d)), and the engine's c
    is c*'s rounded path sum: |c*_xj - c_xj| <= ((1 + u)^2h - 1) a*_xj over the h operations of the
    paths, and the computed a is at least a* (1 - u)^h: so |c*| <= |c| + lam_h a with lam_h = 4 u (h + 1)
    (h <= MAX_HOPS). The scalar part's second order is the old bound's, (1 + u)^L - 1 relative, inside the
    consumers' few-eps factor (3e-15 and more against 2u per operation).
(3) Cost. A form carries at most MAX_ERR_TERMS variables (the oldest, or any older than MAX_HOPS
    operations, are moved into the scalar part with (|c| + lam a) M: still a bound, by the triangle
    inequality): O(1) nodes per operation as before. ``Affine.mag`` is the node  rho + sum (|c| + lam a) M,
    made (``affine_forms``) for every form a method may read as a leaf before the plan's evaluator fixes the
    node table; a comparison's (``diff_mag``) merges its two sides' variables signed first.
(4) Subnormal range. Each rounding product or quotient adds 2^-1021 to the scalar part (the absolute
    2^-1075 of the program and of the engine's offset, in units of u); a form the program computes
    exactly (a bare draw, int arithmetic, scaling by +-1) adds nothing, so its mag stays the constant 0.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from .. import diagnostics as D
from ..distributions import family_of_op
from ..ir.program import CONST, RANDOM, IRProgram
from ..operators import VEC


@dataclass(frozen=True)
class BaseVar:
    """A primitive random scalar: a Gaussian draw, an MVN component, or another family's draw."""

    id: int
    family: str  # the IR op of its family: "gaussian", or a scalar family with cdfs ("beta", "poisson", ...)
    block: int  # Gaussian variables in one block may correlate (an MVN); others are independent
    draw: int  # the IR draw node
    mean: int  # det node of the mean (Gaussians)
    args: tuple[int, ...] = ()  # det nodes of the family's parameters (non-Gaussian)


#: an error variable carried by a form: (variable id, signed coefficient node, abs path-sum node, hops since
#: the variable was made, node of its magnitude M)  (see the module docstring, (1)-(2))
ErrTerm = tuple[int, int, int, int, int]

MAX_ERR_TERMS = 12  # error variables one form carries signed (about four steps of a 2-D state's loop)
MAX_HOPS = 200  # operations an error variable is carried signed before it joins the scalar part
GROW_RESET = 12  # adds of two sides sharing variables after which a form's sum |c| is recomputed exactly


@dataclass
class Affine:
    """offset + sum(coef * base variable), every node deterministic."""

    offset: int  # det node
    terms: tuple[tuple[int, int], ...]  # (base var id, det coefficient node), sorted by var
    # det node bounding the scalar part of the program's rounding error (the sources since the last error
    # variable, see the module docstring): at most a few eps times this (x + 1e16 - 1e16 loses x)
    rmag: int = -1
    # whether the program computes the random part exactly (draws, int arithmetic, adding an exact 0,
    # multiplying by +-1): only then is a comparison decided at a point mass the way the program decides it
    exact: bool = True
    # det node bounding sum |coef| of this form and of every intermediate form on the way (-1: 1, a draw):
    # the program's intermediates can overflow only where some |variable| >= (max double / 2) / big
    big: int = -1
    # det node bounding sum |coef| of every intermediate strictly before this value (-1: none, a draw or a
    # det value): this value's own overflow is a monotone rounding to +-inf (see ``overflow``); the same
    # node as cinner (a chain maximum)
    inner: int = -1
    errs: tuple[ErrTerm, ...] = ()  # error variables carried signed, oldest first
    # for the overflow check (Atom.big, Atom.inner): det nodes bounding sum |coef| of this form (cur), of it
    # and every intermediate on the way (cbig), of every intermediate strictly before it (cinner); -1: a draw
    # or a det value. Unlike ``big`` (a path sum, which compounds through a feedback loop), cbig is a max
    # over the chain; cur is the sum over both sides of an add, recomputed exactly as sum |c| after
    # GROW_RESET adds whose sides share variables (grow counts them), so it cannot compound either.
    cur: int = -1
    cbig: int = -1
    cinner: int = -1
    grow: int = 0
    sym: SymDet | None = field(default=None, repr=False, compare=False)  # where ``mag`` makes its node
    _mag: int = field(default=-1, repr=False, compare=False)

    @property
    def mag(self) -> int:
        """Det node bounding the deterministic magnitudes the program's double arithmetic passed through on
        the way to this value, weighted by their signed sensitivities: its rounding error is at most a few
        eps times this (-1: none)."""
        if not self.errs:
            return self.rmag
        if self._mag < 0:
            assert self.sym is not None
            if self.sym.sealed:  # a node made now would be past the evaluator's table (or alias its zero slot)
                raise RuntimeError(D.affine_mag_after_seal())
            self._mag = _total(self.sym, self.rmag, self.errs)
        return self._mag

    def gaussian(self, bases: list[BaseVar]) -> bool:
        """Whether every term is a Gaussian variable."""
        return all(bases[v].family == "gaussian" for v, _ in self.terms)


U = 2.0**-53  # the unit roundoff of doubles
TINY = 2.0**-1021  # a product's absolute rounding in the subnormal range (program's and engine's), in units of u


def _lam(sym: SymDet, hops: int) -> int:
    """The constant node of lam_h = 4 u (h + 1) (module docstring, (2))."""
    return sym.const(4 * U * (hops + 1))


def _contribution(sym: SymDet, t: ErrTerm) -> int:
    """(|c| + lam_h a) M: a bound on one error variable's part of a form's error, in units of u."""
    _, c, a, h, m = t
    return sym.op("mul", sym.op("add", sym.op("abs", c), sym.op("mul", _lam(sym, h), a)), m)


def _sum(sym: SymDet, refs: list[int]) -> int:
    """The sum of det nodes, pairwise (depth log n)."""
    while len(refs) > 1:
        refs = [sym.op("add", refs[i], refs[i + 1]) if i + 1 < len(refs) else refs[i] for i in range(0, len(refs), 2)]
    return refs[0]


def _total(sym: SymDet, rmag: int, errs: tuple[ErrTerm, ...]) -> int:
    """rho + sum (|c| + lam a) M over the error variables."""
    parts = [_contribution(sym, t) for t in errs]
    return _sum(sym, ([rmag] if rmag >= 0 else []) + parts)


def merge_errs(sym: SymDet, ea: tuple[ErrTerm, ...], eb: tuple[ErrTerm, ...], sign: float,
               hop: int = 1) -> tuple[ErrTerm, ...]:
    """The error variables of a +- b: coefficients added signed, abs path sums added, one more hop."""
    if not eb:
        return tuple((v, c, a, h + hop, m) for v, c, a, h, m in ea) if hop else ea
    out = {v: (v, c, a, h + hop, m) for v, c, a, h, m in ea}
    for v, c, a, h, m in eb:
        cb = c if sign > 0 else sym.op("neg", c)
        got = out.get(v)
        if got is None:
            out[v] = (v, cb, a, h + hop, m)
        else:
            out[v] = (v, sym.op("add", got[1], cb), sym.op("add", got[2], a), max(got[3], h + hop), m)
    return tuple(out[v] for v in sorted(out))


def diff_mag(sym: SymDet, fx: Affine, fy: Affine) -> int:
    """The rounding magnitude of the comparison of x with y: both sides' scalar parts plus their error
    variables merged signed (x - y: a variable both carry may cancel)."""
    zero = sym.const(0.0)
    rx = fx.rmag if fx.rmag >= 0 else zero
    ry = fy.rmag if fy.rmag >= 0 else zero
    if not fx.errs and not fy.errs:
        return sym.op("add", rx, ry)
    errs = merge_errs(sym, fx.errs, fy.errs, -1.0, 0)
    return _total(sym, sym.op("add", rx, ry), errs)


def _fanout(ir: IRProgram) -> list[int]:
    """Per node, how many consumers may carry its rounding error on (affine operations, and comparisons
    of two random sides): where two or more do, the error may meet itself again."""
    nodes = ir.nodes
    count = [0] * len(nodes)
    compare = ("lt", "le", "gt", "ge", "eq", "ne")
    for n in nodes:
        if n.level != RANDOM:
            continue
        if n.op in ("add", "sub", "neg", "mul", "div", "gaussian") or (
                n.op in compare and all(nodes[a].level == RANDOM for a in n.args)):
            for a in n.args:
                if nodes[a].level == RANDOM:
                    count[a] += 1
    return count


def _measurable(op: str) -> bool:
    """A scalar draw of a non-Gaussian family the bound engine measures on its own (through its cdfs)."""
    fam = family_of_op(op)
    return fam is not None and op not in ("gaussian", "mvn") and fam.cdfs is not None


class SymDet:
    """Synthetic deterministic nodes the plan adds (coefficients, offsets), with folding and sharing."""

    def __init__(self, ir: IRProgram) -> None:
        nodes = ir.nodes
        self.ops = [n.op for n in nodes]
        self.args = [n.args for n in nodes]
        self.levels = [n.level for n in nodes]
        self.attrs: list[object] = [n.attr for n in nodes]
        # per node: a constant's value as a double (bools and ints too, as ``is_const`` reads them), else None
        self.cval: list[float | None] = [float(n.attr) if n.op == "const" else None  # type: ignore[arg-type]
                                         for n in nodes]
        self.consts: dict[float, int] = {}
        self.cse: dict[tuple[str, tuple[int, ...]], int] = {}
        self.sealed = False  # set once the plan's evaluator is built on these nodes
        for n in nodes:
            if n.op == "const" and n.type != "bool":
                self.consts.setdefault(float(n.value), n.id)

    def const(self, v: float) -> int:
        """The node of a constant (shared)."""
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
        self.cval.append(float(attr) if op == "const" else None)  # type: ignore[arg-type]
        return len(self.ops) - 1

    def is_const(self, ref: int, v: float) -> bool:
        """Whether a node is the constant v."""
        return self.cval[ref] == v

    def op(self, op: str, *args: int) -> int:
        """The node of op(args): folded when the args are constants, shared when it exists already."""
        key = (op, args)
        ref = self.cse.get(key)
        if ref is None:  # (a given op and args always give the same node: folds are remembered too)
            ref = self.cse[key] = self._op(op, args)
        return ref

    def _op(self, op: str, args: tuple[int, ...]) -> int:
        cv = self.cval
        if len(args) == 2:
            a, b = args
            ca, cb = cv[a], cv[b]
            if op == "mul":
                if ca == 1.0:
                    return b
                if cb == 1.0:
                    return a
                if ca == 0.0 or cb == 0.0:
                    return self.const(0.0)
            elif op in ("add", "sub"):
                if cb == 0.0:
                    return a
                if op == "add" and ca == 0.0:
                    return b
            if ca is None or cb is None:
                la, lb = self.levels[a], self.levels[b]
                return self._add(op, args, la if la > lb else lb)
            vals = [ca, cb]
        elif len(args) == 1:
            c = cv[args[0]]
            if c is None:
                return self._add(op, args, self.levels[args[0]])
            vals = [c]
        else:
            if not all(cv[a] is not None for a in args):
                return self._add(op, args, max(self.levels[a] for a in args))
            vals = [cv[a] for a in args]  # type: ignore[misc]
        quick = _PY_FOLD.get(op)
        if quick is not None:  # IEEE double arithmetic, as numpy's (overflow gives inf, no exception)
            return self.const(quick(*vals))
        with np.errstate(all="ignore"):
            return self.const(float(VEC[op](*vals)))


#: constant folds done in Python floats: the same IEEE double results as VEC's (no NaN ordering, no division)
_PY_FOLD: dict[str, Callable[..., float]] = {
    "add": lambda a, b: a + b, "sub": lambda a, b: a - b, "mul": lambda a, b: a * b,
    "neg": lambda a: -a, "abs": abs,
}

MAX_AFFINE_TERMS = 1_000_000  # terms of all affine forms together (a sum of T draws per step costs T^2 / 2)


def affine_forms(ir: IRProgram, sym: SymDet) -> tuple[dict[int, Affine], list[BaseVar], dict[int, str]]:
    """The affine form of each random numeric node that has one; why the others do not. Once the forms
    would hold more than MAX_AFFINE_TERMS terms in all, further nodes get none (their comparisons are
    then bounded by [0, 1], with that reason)."""
    nodes = ir.nodes
    total = 0
    forms: dict[int, Affine] = {}
    bases: list[BaseVar] = []
    why: dict[int, str] = {}
    nvars = [0]  # error variables made so far (ids in creation order)
    zero = sym.const(0.0)
    one = sym.const(1.0)

    fanout = _fanout(ir)
    tiny = sym.const(TINY)

    def det_form(ref: int) -> Affine:
        return Affine(ref, (), zero)

    def mag_of(a: Affine) -> int:
        return a.rmag if a.rmag >= 0 else zero

    def big_of(a: Affine) -> int:
        return a.big if a.big >= 0 else (one if a.terms else zero)

    def form_of(ref: int) -> Affine | None:
        n = nodes[ref]
        if n.level != RANDOM:
            return det_form(ref)
        return forms.get(ref)

    def cur_of(a: Affine) -> int:
        return a.cur if a.cur >= 0 else (one if a.terms else zero)

    def cbig_of(a: Affine) -> int:
        return a.cbig if a.cbig >= 0 else cur_of(a)

    def combine(a: Affine, b: Affine, sign: float) -> Affine:
        terms = dict(a.terms)
        shared = False
        for v, c in b.terms:
            cb = c if sign > 0 else sym.op("neg", c)
            if v in terms:
                terms[v], shared = sym.op("add", terms[v], cb), True
            else:
                terms[v] = cb
        off = sym.op("add" if sign > 0 else "sub", a.offset, b.offset)
        # this double add/sub rounds by <= eps |result|: its deterministic part is at most |off_a| + |off_b|
        # (and it is exact in the subnormal range)
        mag = sym.op("add", sym.op("add", mag_of(a), mag_of(b)),
                     sym.op("add", sym.op("abs", a.offset), sym.op("abs", b.offset)))
        cur = sym.op("add", cur_of(a), cur_of(b))
        before = sym.op("max", cbig_of(a), cbig_of(b))
        return Affine(off, tuple(sorted(terms.items())), mag, a.exact and b.exact,
                      sym.op("add", big_of(a), big_of(b)),  # >= both chains' bounds and sum |c_a + c_b|
                      before, errs=merge_errs(sym, a.errs, b.errs, sign), sym=sym,  # (inner: as cinner)
                      cur=cur, cbig=sym.op("max", before, cur), cinner=before, grow=max(a.grow, b.grow) + shared)

    def scale(a: Affine, k: int, rounds: bool = True) -> Affine:
        unit = sym.is_const(k, 1.0) or sym.is_const(k, -1.0)
        ak = sym.op("abs", k)
        mag = sym.op("mul", ak, sym.op("add", mag_of(a), sym.op("abs", a.offset)))
        if rounds and not unit:  # a product in the subnormal range rounds absolutely (module docstring, (4))
            mag = sym.op("add", mag, tiny)
        exact = a.exact and unit
        big = sym.op("mul", big_of(a), sym.op("max", sym.const(1.0), ak))
        errs = tuple((v, sym.op("mul", c, k), sym.op("mul", e, ak), h + (0 if unit else 1), m)
                     for v, c, e, h, m in a.errs)
        cur = sym.op("mul", ak, cur_of(a))
        return Affine(sym.op("mul", a.offset, k), tuple((v, sym.op("mul", c, k)) for v, c in a.terms), mag, exact,
                      big, cbig_of(a), errs=errs, sym=sym, cur=cur, cbig=sym.op("max", cbig_of(a), cur),
                      cinner=cbig_of(a), grow=a.grow)

    def boundary(ref: int, f: Affine) -> Affine:
        """Error variables kept signed at most MAX_ERR_TERMS and MAX_HOPS (older ones join the scalar part);
        a node whose error may meet itself again makes its scalar part a variable (module docstring)."""
        errs, rmag = f.errs, mag_of(f)
        room = MAX_ERR_TERMS - (1 if fanout[ref] >= 2 else 0)
        if errs and (len(errs) > room or any(t[3] > MAX_HOPS for t in errs)):
            old = [t for t in errs if t[3] > MAX_HOPS]
            keep = [t for t in errs if t[3] <= MAX_HOPS]
            if len(keep) > room:
                old, keep = old + keep[:len(keep) - room], keep[len(keep) - room:]
            rmag = _sum(sym, [rmag] + [_contribution(sym, t) for t in old])
            errs = tuple(keep)
        if fanout[ref] >= 2 and not sym.is_const(rmag, 0.0):
            errs = errs + ((nvars[0], one, one, 0, rmag),)
            nvars[0] += 1
            rmag = zero
        if f.grow >= GROW_RESET:  # sum |c| exactly (module docstring of the fields cur, cbig)
            cur = _sum(sym, [sym.op("abs", c) for _, c in f.terms]) if f.terms else zero
            before = f.cinner if f.cinner >= 0 else zero
            f = replace(f, cur=cur, cbig=sym.op("max", before, cur), grow=0)
        if errs is f.errs and rmag == mag_of(f):
            return f
        return replace(f, rmag=rmag, errs=errs, sym=sym, _mag=-1)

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
                reason = D.affine_variance_random()
            else:
                mf = form_of(mean)
                if mf is None:
                    reason = D.affine_mean_not_affine()
                else:
                    det_mean = nodes[mean].level != RANDOM
                    bv = BaseVar(len(bases), "gaussian", len(bases), n.id, mean if det_mean else zero, (var,))
                    bases.append(bv)
                    f = Affine(zero, ((bv.id, one),)) if det_mean else combine(mf, Affine(zero, ((bv.id, one),)), 1)
        elif op == "elem":
            mvn = nodes[n.args[0]]
            k = mvn.dim
            if any(nodes[a].level == RANDOM for a in mvn.args):
                reason = D.affine_mvn_random()
            else:
                block = mvn_blocks.setdefault(mvn.id, len(bases))
                j = n.component
                bv = BaseVar(len(bases), "gaussian", block, mvn.id, mvn.args[j], (k, j))
                bases.append(bv)
                f = Affine(zero, ((bv.id, one),))
        elif _measurable(op):
            if any(nodes[a].level == RANDOM for a in n.args):
                reason = D.affine_params_random()
            else:
                bv = BaseVar(len(bases), op, len(bases), n.id, zero, n.args)
                bases.append(bv)
                f = Affine(zero, ((bv.id, one),))
        elif op in ("add", "sub"):
            a, b = form_of(n.args[0]), form_of(n.args[1])
            if a is not None and b is not None:
                f = combine(a, b, 1 if op == "add" else -1)
                zero_side = any(not g.terms and sym.is_const(g.offset, 0.0) for g in (a, b))
                if n.type != "int" and not zero_side:  # a double add rounds (ints are exact)
                    f.exact = False  # (f is combine's new form, read by no one yet)
        elif op == "neg":
            a = form_of(n.args[0])
            if a is not None:
                f = scale(a, sym.const(-1.0))
        elif op == "mul":
            x, y = n.args
            rounds = n.type != "int"  # an int product is exact
            if nodes[x].level != RANDOM and form_of(y) is not None:
                f = scale(form_of(y), x, rounds)  # type: ignore[arg-type]
            elif nodes[y].level != RANDOM and form_of(x) is not None:
                f = scale(form_of(x), y, rounds)  # type: ignore[arg-type]
            if f is not None and not rounds:
                f = replace(f, exact=form_of(x).exact and form_of(y).exact)  # type: ignore[union-attr]
            else:
                reason = D.affine_product_of_random()
        elif op == "div":
            x, y = n.args
            if nodes[y].level != RANDOM and form_of(x) is not None:
                f = scale(form_of(x), sym.op("div", one, y))  # type: ignore[arg-type]
            else:
                reason = D.affine_divides_by_random()
        else:
            reason = D.affine_op_not_affine(op)
        if f is not None and total + len(f.terms) > MAX_AFFINE_TERMS:
            f, reason = None, D.affine_too_many_terms(MAX_AFFINE_TERMS)
        if f is not None:
            forms[n.id] = f = boundary(n.id, f)
            total += len(f.terms)
        else:
            inner = next((why[a] for a in n.args if a in why), None)
            why[n.id] = inner or D.affine_why(op, n.span.line, reason)
    # the mag of every form a method may read as a leaf (an argument of a comparison or of a node with no
    # form) is made now, before the plan's evaluator fixes the node table
    for n in nodes:
        if n.level == RANDOM and n.id not in forms:
            for arg in n.args:
                if arg in forms:
                    _ = forms[arg].mag
    return forms, bases, why

