"""Affine forms: the IR's random numeric nodes in, each one's form  offset + sum(coef * base variable)  out.

The base variables are the primitive random scalars (a Gaussian draw, an MVN component, another family's
scalar draw); coefficients and offsets are deterministic nodes that ``SymDet`` adds to the node table.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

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


@dataclass
class Affine:
    """offset + sum(coef * base variable), every node deterministic."""

    offset: int  # det node
    terms: tuple[tuple[int, int], ...]  # (base var id, det coefficient node), sorted by var
    # det node bounding the deterministic magnitudes the program's double arithmetic passed through on the
    # way to this value: its rounding error is at most a few eps times this (x + 1e16 - 1e16 loses x)
    mag: int = -1
    # whether the program computes the random part exactly (draws, int arithmetic, adding an exact 0,
    # multiplying by +-1): only then is a comparison decided at a point mass the way the program decides it
    exact: bool = True
    # det node bounding sum |coef| of this form and of every intermediate form on the way (-1: 1, a draw):
    # the program's intermediates can overflow only where some |variable| >= (max double / 2) / big
    big: int = -1
    # det node bounding sum |coef| of every intermediate strictly before this value (-1: none, a draw or a
    # det value): this value's own overflow is a monotone rounding to +-inf (see ``overflow``)
    inner: int = -1

    def gaussian(self, bases: list[BaseVar]) -> bool:
        """Whether every term is a Gaussian variable."""
        return all(bases[v].family == "gaussian" for v, _ in self.terms)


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
    zero = sym.const(0.0)
    one = sym.const(1.0)

    def det_form(ref: int) -> Affine:
        return Affine(ref, (), zero)

    def mag_of(a: Affine) -> int:
        return a.mag if a.mag >= 0 else zero

    def big_of(a: Affine) -> int:
        return a.big if a.big >= 0 else (one if a.terms else zero)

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
        # this double add/sub rounds by <= eps |result|: its deterministic part is at most |off_a| + |off_b|
        mag = sym.op("add", sym.op("add", mag_of(a), mag_of(b)),
                     sym.op("add", sym.op("abs", a.offset), sym.op("abs", b.offset)))
        return Affine(off, tuple(sorted(terms.items())), mag, a.exact and b.exact,
                      sym.op("add", big_of(a), big_of(b)),  # >= both chains' bounds and sum |c_a + c_b|
                      sym.op("max", big_of(a), big_of(b)))

    def scale(a: Affine, k: int) -> Affine:
        mag = sym.op("mul", sym.op("abs", k), sym.op("add", mag_of(a), sym.op("abs", a.offset)))
        exact = a.exact and (sym.is_const(k, 1.0) or sym.is_const(k, -1.0))
        big = sym.op("mul", big_of(a), sym.op("max", sym.const(1.0), sym.op("abs", k)))
        return Affine(sym.op("mul", a.offset, k), tuple((v, sym.op("mul", c, k)) for v, c in a.terms), mag, exact,
                      big, big_of(a))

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
            if nodes[x].level != RANDOM and form_of(y) is not None:
                f = scale(form_of(y), x)  # type: ignore[arg-type]
            elif nodes[y].level != RANDOM and form_of(x) is not None:
                f = scale(form_of(x), y)  # type: ignore[arg-type]
            if f is not None and n.type == "int":  # an int product is exact
                f.exact = form_of(x).exact and form_of(y).exact  # type: ignore[union-attr]  # (scale's new form)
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
            forms[n.id] = f
            total += len(f.terms)
        else:
            inner = next((why[a] for a in n.args if a in why), None)
            why[n.id] = inner or D.affine_why(op, n.span.line, reason)
    return forms, bases, why

