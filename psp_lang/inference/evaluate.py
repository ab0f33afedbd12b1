"""Bounding one template: its shape and B value tables in, (p_lo, q_lo) per instance out.

For a formula ``bound_formula`` gives two lower bounds, p_lo <= Pr(true) and q_lo <= Pr(false), so that
probabilities near 1 and near 0 keep their digits: independent parts multiply (``hunter.independent``);
dependent parts go to ``bound_dependent``, which tries, in order, a closed form (one Gaussian literal: Phi;
two on different directions: one bivariate normal call), the exact methods (``exact``), a Bernoulli draw's
probability, and else the Frechet bounds of the parts; atoms with no certified bound get [0, 1], noted.

``GuardedLiteral`` is the lean form of the commonest template (one Gaussian literal, perhaps under
deterministic guards). Its fast paths are sound because they compute what TemplateEval computes, bit for
bit (tests/test_lean_path2.py checks each against its full path on random inputs with NaN, infinities,
signed zeros, huge and tiny magnitudes and point masses): the same IEEE operations on the same doubles in
the same order (+, -, *, / and sqrt are correctly rounded in Python as in numpy, so the one-row path may
use Python floats), Phi, exp and log1p always by the same numpy/scipy ufuncs, and every row the general
path would handle differently (a failed magnitude, finiteness or rounding test) left to TemplateEval.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import special

from .. import diagnostics as D
from .bvn import bvn_bracket
from .exact import exact_1d, exact_2d
from .formula import (
    EXACT_1D_MAX_ATOMS,
    EXACT_2D_MAX_CELLS,
    ORDER_OPS,
    SLACK,
    And,
    AtomRef,
    DetRef,
    Formula,
    Kind,
    Not,
    Or,
    formula_atoms,
    junction,
)
from .hunter import frechet, independent
from .moments import TemplateValues
from .plan import Plan
from .templates import Template

Bounds = tuple[np.ndarray, np.ndarray]


class TemplateEval(TemplateValues):
    """Evaluates one template for a batch of value tables (candidates x instances, flattened)."""

    def run(self) -> Bounds:
        """The template's (p_lo, q_lo); rows with untrusted inputs (or, as a last guard, NaN) get (0, 0)."""
        with np.errstate(all="ignore"):
            p, q = self.bound_formula(self.t.shape)
            nan = np.isnan(p) | np.isnan(q)
        if nan.any() and not self.bad[nan].all():
            self.notes.add(D.bound_eval_nan())
        drop = self.bad | nan
        if drop.any():
            p, q = np.where(drop, 0.0, p), np.where(drop, 0.0, q)
        return np.minimum(np.maximum(p, 0.0), 1.0), np.minimum(np.maximum(q, 0.0), 1.0)

    def bound_formula(self, f: Formula) -> Bounds:
        """(p_lo, q_lo) of a sub-formula of the template's shape."""
        match f:
            case DetRef(pos):
                v = self.values_at(self.t.det_ids[:, pos]) != 0
                return v.astype(float), (~v).astype(float)
            case Not(child):
                quick = self.closed_form(f)
                if quick is not None:
                    return quick
                p, q = self.bound_formula(child)
                return q, p
            case AtomRef():
                return self.bound_dependent(f)
            case And(children, groups) | Or(children, groups):
                conj = isinstance(f, And)
                # the independent groups of the children (fixed per template, see templates._partition)
                comps = [[children[i] for i in g] for g in groups]
                parts = [self.bound_formula(c[0]) if len(c) == 1 else self.bound_dependent(junction(conj, c))
                         for c in comps]
                return independent(conj, parts)

    def _literal(self, f: Formula) -> tuple[int, bool] | None:
        """(atom position, negated) when f is a Gaussian atom or its negation with a strict/weak order op."""
        neg = False
        if isinstance(f, Not):
            f, neg = f.child, True
        if not isinstance(f, AtomRef):
            return None
        a = self.plan.atoms[self.t.atom_ids[0, f.id]]
        if a.kind != Kind.GAUSS or a.op not in ORDER_OPS:
            return None
        return f.id, neg

    def _standard(self, p: int, neg: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The literal as  U < g  with U standard normal: (g, sign of U relative to Z, ok mask, rounding
        allowance)."""
        a = self.plan.atoms[self.t.atom_ids[0, p]]
        dn = self.t.dir_of[p]
        c, t = self.coef[:, p], self.thr[:, p]
        below = a.op in ("lt", "le")
        if neg:
            below = not below
        # literal: c*Z below/above t, i.e. U below/above (t/c - m)/s for c > 0 (flipped for c < 0)
        z, err = self.standard_err(dn, t, c, self.mag[:, p])
        sd = self.moments(dn).sd
        eps = np.sign(c) * (1.0 if below else -1.0)  # U = eps * (Z - m)/s
        g = z * eps
        return g, eps, (sd > 0) & (c != 0) & np.isfinite(g), err

    def closed_form(self, f: Formula) -> Bounds | None:
        """One Gaussian literal (Phi), or the and/or of two on different directions (one BVN call)."""
        lit = self._literal(f)
        if lit is not None:
            g, _, ok, err0 = self._standard(*lit)
            if not np.all(ok):
                return None
            e = err0 + SLACK
            return np.maximum(special.ndtr(g) - e, 0.0), np.maximum(special.ndtr(-g) - e, 0.0)
        if not isinstance(f, (And, Or)) or len(f.children) != 2:
            return None
        l1, l2 = self._literal(f.children[0]), self._literal(f.children[1])
        if l1 is None or l2 is None or self.t.dir_of[l1[0]] == self.t.dir_of[l2[0]]:
            return None
        conj = isinstance(f, And)
        if not conj:  # P(A or B) = 1 - P(not A and not B)
            l1, l2 = (l1[0], not l1[1]), (l2[0], not l2[1])
        g1, e1, ok1, err1 = self._standard(*l1)
        g2, e2, ok2, err2 = self._standard(*l2)
        err = err1 + err2 + SLACK  # Pr(X < h, Y < k) moves by at most phi * |dh| + phi * |dk|
        if not np.all(ok1 & ok2):
            return None  # a point mass: the general path handles it
        rc = self.corr(self.t.dir_of[l1[0]], self.t.dir_of[l2[0]])
        if rc is None:
            return None
        r = rc * e1 * e2
        # one BVN call: where P(A and B) may exceed 1/2, compute its complement
        # P(not A or not B) = P(not A) + P(not B) - P(not A and not B) directly, so neither side loses digits.
        # Near |r| = 1 the value is bracketed (see bvn_bracket) and each side takes its sound end.
        small = np.minimum(g1, g2) <= 0.0
        sgn = np.where(small, 1.0, -1.0)
        f_lo, f_hi = bvn_bracket(sgn * g1, sgn * g2, r)
        na, nb = special.ndtr(-g1), special.ndtr(-g2)
        both = np.where(small, f_lo, 1.0 - (na + nb - f_lo))
        neither = np.where(small, 1.0 - f_hi, na + nb - f_hi)
        p, q = np.maximum(both - err, 0.0), np.maximum(neither - err, 0.0)
        return (p, q) if conj else (q, p)

    def bound_dependent(self, f: Formula) -> Bounds:
        """A formula whose atoms all depend on each other's draws."""
        quick = self.closed_form(f)
        if quick is not None:
            return quick
        pos = formula_atoms(f)
        kinds = {self.plan.atoms[self.t.atom_ids[0, p]].kind for p in pos}
        dirs = sorted({self.t.dir_of[p] for p in pos})
        if kinds <= {Kind.GAUSS, Kind.OTHER} and len(dirs) == 1 and len(pos) <= EXACT_1D_MAX_ATOMS:
            return exact_1d(self, f, pos, dirs[0])
        if kinds == {Kind.GAUSS} and len(dirs) == 2:
            k1 = sum(1 for p in pos if self.t.dir_of[p] == dirs[0])
            if (k1 + 1) * (len(pos) - k1 + 1) <= EXACT_2D_MAX_CELLS:
                got = exact_2d(self, f, pos, dirs[0], dirs[1])
                if got is not None:
                    return got
                if isinstance(f, (And, Or)):  # the correlation costs too much: the parts, combined
                    return frechet(isinstance(f, And), [self.bound_formula(c) for c in f.children])
                z = np.zeros(self.n)
                return z, z
        if kinds == {Kind.BERN} and len(pos) == 1:
            p = self.values_at(self.t.directions[dirs[0]].p)
            with np.errstate(invalid="ignore"):
                self.flag(~((p >= 0) & (p <= 1)), D.bound_bernoulli_out_of_range(), pos[0])
            p = np.clip(np.nan_to_num(p), 0, 1)
            return p, 1 - p
        if isinstance(f, AtomRef):
            a = self.plan.atoms[self.t.atom_ids[0, f.id]]
            self.notes.add(D.bound_uncertified(self.plan.ir.nodes[a.node].span.line, a.reason))
            z = np.zeros(self.n)
            return z, z
        if isinstance(f, Not):
            p, q = self.bound_dependent(f.child)
            return q, p
        assert isinstance(f, (And, Or))
        parts = [self.bound_formula(c) for c in f.children]
        self.notes.add(D.bound_frechet_directions())
        return frechet(isinstance(f, And), parts)



class GuardedLiteral:
    """The lean form of a template whose per-instance formula is one Gaussian literal on one variable
    (``c Z op t``), alone or under an and/or with deterministic guards (Figure 2: ``!flyHigh || good``).

    Built once per template (``of``, None when the shape is anything else); a query evaluates it as one
    vector expression: gather c, t, the mean and variance, one ``ndtr`` per side, the guards' product.
    It computes exactly what ``TemplateEval`` computes on these rows (the moderate-magnitude branch of
    ``moments`` and ``standard_err`` with one term and no point mass, then ``closed_form`` and
    ``independent``), so results are identical; ``run`` returns, besides (p_lo, q_lo), the instances it
    does not take (a magnitude outside [1e-100, 1e100], a non-finite value, material program rounding, a
    point mass near its threshold or compared inexactly): those are bounded by ``TemplateEval`` on a
    subset of the template, as before. Soundness is therefore that of ``closed_form``: Phi of the
    standardised threshold, minus the certified rounding allowance of the standardisation and SLACK; a
    point mass (variance 0) the program compares exactly (Atom.exact, no rounding magnitude) sits at
    c m, and where |c m - t| exceeds 1e-12 (|c m| + |t|), far above the rounding of c m, its side of t
    is certain: (1 - SLACK, 0) or (0, 1 - SLACK), the bounds exact_1d gives it."""

    def __init__(self, t: Template, pos: int, below: bool, conj: bool | None,
                 leaves: list[tuple[int, bool]], order: list[int]) -> None:
        self.t, self.pos, self.below, self.conj, self.leaves = t, pos, below, conj, leaves
        self.order = order  # per child of the and/or, in group order: -1 the literal, else its guard
        info = t.directions[t.dir_of[pos]]
        # one gather: threshold, magnitude, coefficient, mean, variance (5, n), each row contiguous
        self.idx = np.ascontiguousarray(np.stack([t.thr[:, pos], t.mag[:, pos], t.coef[:, pos], info.cmv[:, 1],
                                                  info.cmv[:, 2]]))  # rows 2: are those moments checks
        self.dets = np.ascontiguousarray(t.det_ids[:, [d for d, _ in leaves]].T) if leaves else None
        self.exact = t.exact[:, pos].copy()
        self.idx1 = self.idx[:, 0].copy()  # (one instance: the gather of _run_one)
        # per guard: whether its part's p is the guard's value (not negated under an and, or negated under
        # an or), else its negation
        self.same = [neg == (conj is False) for _, neg in leaves]
        self.n = t.atom_ids.shape[0]

    @staticmethod
    def of(plan: Plan, t: Template) -> GuardedLiteral | None:
        """The lean form of a template, or None when its shape is not a guarded literal."""
        shape = t.shape
        conj: bool | None = None
        children: tuple[Formula, ...] = (shape,)
        if isinstance(shape, (And, Or)):
            if any(len(g) != 1 for g in shape.groups) or len(shape.groups) != len(shape.children):
                return None
            conj, children = isinstance(shape, And), tuple(shape.children[g[0]] for g in shape.groups)
        lit: tuple[int, bool] | None = None
        leaves: list[tuple[int, bool]] = []
        order: list[int] = []  # per child in group order: -1 the literal, else its guard's index
        for c in children:
            neg = isinstance(c, Not)
            leaf = c.child if isinstance(c, Not) else c
            if isinstance(leaf, DetRef):
                order.append(len(leaves))
                leaves.append((leaf.node, neg))
            elif isinstance(leaf, AtomRef) and lit is None:
                lit = (leaf.id, neg)
                order.append(-1)
            else:
                return None
        if lit is None:
            return None
        pos, neg = lit
        a = plan.atoms[t.atom_ids[0, pos]]
        info = t.directions.get(t.dir_of[pos])
        if a.kind != Kind.GAUSS or a.op not in ORDER_OPS or info is None or info.vars.shape[1] != 1 \
                or any(len(plan.atoms[i].lin) != 1 for i in t.atom_ids[:, pos]):
            return None
        below = (a.op in ("lt", "le")) != neg
        return GuardedLiteral(t, pos, below, conj, leaves, order)

    def run(self, vals: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(p_lo, q_lo) per (candidate, instance) row, flattened, and the instances left to TemplateEval.

        Written for few numpy calls, each one the operation of the reference on the same operands (so the
        results are those of the reference bit for bit): the magnitude tests of c, the mean and the variance
        on one gathered block; both sides' Phi as one ``ndtr`` over a (2, rows) block, z and -z being
        h * s and h * (-s) (IEEE rounding is symmetric, so h * (-s) is -(h * s) exactly); and where every
        rounding magnitude is 0 (most programs), the program-rounding terms left out: there m = |0 / c| is 0
        on every row that is taken (a row with c NaN or infinite fails the magnitude test), so ``material``
        is False and ``|a| + m`` is ``|a|`` exactly."""
        B, size = vals.shape
        if B == 1 and self.n == 1 and self.conj is None:
            return self._run_one(vals[0].take(self.idx1).tolist())
        if B == 1:
            g = vals[0].take(self.idx)
            dv = vals[0].take(self.dets) if self.dets is not None else None
        else:  # rows: candidate-major, as TemplateEval's
            flat = vals.reshape(-1)
            off = (np.arange(B) * size)[None, :, None]
            g = flat.take(self.idx[:, None, :] + off).reshape(5, B * self.n)
            dv = flat.take(self.dets[:, None, :] + off).reshape(len(self.leaves), B * self.n) \
                if self.dets is not None else None
        t, mag, c, m, var = g
        with np.errstate(all="ignore"):
            # every row in moments' moderate branch: |c|, |m|, var in [1e-100, 1e100] or 0, and no rounding
            # magnitude; below, h finite everywhere (so c != 0, var >= 0, t finite); per row only when this fails
            cmv = np.abs(g[2:])
            wide = np.where(cmv == 0, 1.0, cmv)  # (its max is below 1e100 exactly when cmv's is: 1 < 1e100)
            live = var > 0
            point = not _ALL(live, axis=None)  # some variance is 0 (Figure 2's first step): decided below
            easy = bool(_MAX(wide, axis=None) < 1e100) and bool(_MIN(wide, axis=None) > 1e-100)
            sd = np.sqrt(np.where(live, var, 1.0) if point else var)
            # moments' u = c sd with the DIRECTION's coefficient: 1 (one variable); the atom's c divides t
            mean = sd * (m / sd)
            absmean = np.abs(mean)
            sdd = np.sqrt(sd * sd)  # (moments' sqrt(max(u u, 0)): u u is >= 0 or NaN, so the max is a no-op)
            a = t / c
            h = (a - mean) / sdd
            if mag.any():  # the program's rounding, as standard_err adds it (m = |mag / c|); rows where it is
                mr = np.where(c == 0, 0.0, np.abs(mag / c))  # material (standard_err notes it) or unknown
                material = ~np.isfinite(mr) | (_GAMMA1 * mr > 1e-9 * sdd)  # go to TemplateEval
                dc = _GAMMA1 * ((np.abs(a) + mr) + absmean) / sdd
                easy = easy and not material.any()
            else:
                material = None
                dc = _GAMMA1 * (np.abs(a) + absmean) / sdd
            easy = easy and bool(_ALL(np.isfinite(h), axis=None))
            if easy:  # (there dc is finite and sdd > 0)
                fine = live if point else None
                err = 0.41 * dc + 0.5 * _GAMMA1
                top = _MAX(np.where(live, err, 0.0), axis=None) if point else _MAX(err, axis=None)
            else:
                fine = (cmv.max(axis=0) < 1e100) & (wide.min(axis=0) > 1e-100) & live & (c != 0) \
                    & ~np.isnan(t) & np.isfinite(h)
                if material is not None:
                    fine &= ~material
                err = np.where(np.isfinite(dc) & (sdd > 0), 0.41 * dc + 0.5 * _GAMMA1, 0.0)
                top = np.max(np.where(fine, err, 0.0), initial=0.0)
            if top > SLACK:
                ah = np.abs(h)
                delta = dc + _GAMMA1 * ah
                tight = delta * np.exp(-0.5 * np.maximum(ah - delta, 0.0) ** 2) * 0.3989422804014327
                err = np.where(np.isfinite(tight), np.minimum(err, tight), err)
            side = _SIDES[0 if self.below else 1]  # (2, 1): the sign of U relative to Z for p, then for q
            pq = special.ndtr(h * (np.sign(c) * side))
            pq -= err + SLACK
            np.maximum(pq, 0.0, out=pq)
            p, q = pq[0], pq[1]
            if fine is not None:
                # a point mass (variance 0) the program compares exactly, clearly on one side of the
                # threshold: decided, as exact_1d decides it (probability 1, less SLACK)
                bad = np.flatnonzero(~fine)
                if len(bad) <= _FEW_ROWS:  # (the test below on those rows only, in Python floats)
                    p, q = self._point_masses(g, bad, p, q, fine)
                else:
                    d = c * m - t
                    ex = self.exact if B == 1 else np.tile(self.exact, B)
                    pm = ~fine & (var == 0) & ex & (mag == 0) & (c != 0) & np.isfinite(d) \
                        & (np.abs(d) > 1e-12 * (np.abs(c * m) + np.abs(t)))
                    if pm.any():
                        true = (d < 0) if self.below else (d > 0)
                        p = np.where(pm, np.where(true, 1.0 - SLACK, 0.0), p)
                        q = np.where(pm, np.where(true, 0.0, 1.0 - SLACK), q)
                        fine |= pm
            if self.conj is not None:
                p, q = self._guards(p, q, dv)
        # (p, q are within [0, 1] on every row taken: TemplateEval's final clip would change nothing)
        if fine is None or _ALL(fine, axis=None):
            return p, q, _NONE
        return p, q, np.flatnonzero(~fine.reshape(B, self.n).all(axis=0))

    def _point_masses(self, g: np.ndarray, bad: np.ndarray, p: np.ndarray, q: np.ndarray,
                      fine: np.ndarray) -> Bounds:
        """run's point-mass decision on its few rows not fine (``bad``), in Python floats (the same
        operations; on the other rows the test is False by its ``~fine``): those it decides get their
        (p, q) and join ``fine`` in place. p and q are copied before they change (they may be views)."""
        if not len(bad):
            return p, q
        rows = bad.tolist()
        took: list[int] = []
        sides: list[bool] = []
        for r, (t, mag, c, m, var) in zip(rows, g[:, bad].T.tolist()):
            d = c * m - t
            if var == 0 and self.exact[r % self.n] and mag == 0 and c != 0 and math.isfinite(d) \
                    and abs(d) > 1e-12 * (abs(c * m) + abs(t)):
                took.append(r)
                sides.append((d < 0) if self.below else (d > 0))
        if took:
            p, q = p.copy(), q.copy()
            true = np.array(sides)
            p[took] = np.where(true, 1.0 - SLACK, 0.0)
            q[took] = np.where(true, 0.0, 1.0 - SLACK)
            fine[took] = True
        return p, q

    def _run_one(self, g: list[float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``run`` on one candidate and one instance without guards (a one-comparison program), in Python
        floats: the same operations on the same doubles in the same order (IEEE +, -, *, / and sqrt are
        correctly rounded, in numpy as in Python; abs and the comparisons are exact), numpy's max / min /
        where / sign written out with their NaN and signed-zero rules, and Phi and exp taken by the same
        numpy ufuncs on 1-element arrays, as ``run`` calls them. A row ``run`` leaves to TemplateEval is
        left here too (on every path that would divide by zero in Python, ``run`` leaves it: c = 0 fails
        ``c != 0``, and sdd > 0 wherever the magnitude test passes)."""
        t, mag, c, m, var = g
        live = var > 0
        wc, wm, wv = abs(c) or 1.0, abs(m) or 1.0, abs(var) or 1.0  # run's wide (abs(x) or 1.0: 1 where 0)
        easy = 1e-100 < wc < 1e100 and 1e-100 < wm < 1e100 and 1e-100 < wv < 1e100  # (False on NaN, as run's)
        if c == 0 or c != c or not (easy or (var == 0 and self.exact[0] and mag == 0)):
            return np.zeros(1), np.zeros(1), _FIRST  # run leaves it (and no point mass can be decided)
        sd = math.sqrt(var if live else 1.0)
        mean = sd * (m / sd)
        absmean = abs(mean)
        sdd = math.sqrt(sd * sd)
        if not sdd > 0:
            return np.zeros(1), np.zeros(1), _FIRST
        a = t / c
        h = (a - mean) / sdd
        if mag != 0:  # (mag NaN included, as mag.any())
            mr = abs(mag / c)
            easy = easy and math.isfinite(mr) and not (_GAMMA1 * mr > 1e-9 * sdd)
            dc = _GAMMA1 * ((abs(a) + mr) + absmean) / sdd
        else:
            dc = _GAMMA1 * (abs(a) + absmean) / sdd
        easy = easy and math.isfinite(h)
        if easy and live:  # run's easy branch, every row fine
            err = 0.41 * dc + 0.5 * _GAMMA1
            if err > SLACK:
                ah = abs(h)
                delta = dc + _GAMMA1 * ah
                x = ah - delta
                x = x if (x >= 0.0 or x != x) else 0.0  # np.maximum(x, 0.0)
                tight = delta * float(np.exp(np.array([-0.5 * (x * x)]))[0]) * 0.3989422804014327
                if math.isfinite(tight):
                    err = err if err <= tight else tight  # np.minimum (err is finite)
            side = 1.0 if (c > 0) == self.below else -1.0  # np.sign(c) * (1 or -1): c is finite, nonzero
            e = err + SLACK
            p, q = (special.ndtr(np.array([h * side, h * -side])) - e).tolist()
            p = p if (p >= 0.0 or p != p) else 0.0
            q = q if (q >= 0.0 or q != q) else 0.0
            return np.array([p]), np.array([q]), _NONE
        # not fine (a point mass, or a failed test): decided when run's point-mass test holds
        d = c * m - t
        if var == 0 and self.exact[0] and mag == 0 and math.isfinite(d) and abs(d) > 1e-12 * (abs(c * m) + abs(t)):
            true = (d < 0) if self.below else (d > 0)
            return (np.array([1.0 - SLACK]), np.zeros(1), _NONE) if true else \
                (np.zeros(1), np.array([1.0 - SLACK]), _NONE)
        return np.zeros(1), np.zeros(1), _FIRST

    def _guards(self, p: np.ndarray, q: np.ndarray, dv: np.ndarray | None) -> Bounds:
        """hunter.independent of the literal and the guards, operation for operation (a product and a
        sum of log1p taken left to right over the parts, as numpy reduces a stacked axis 0). A guard's
        (p, q) is (1, 0) or (0, 1), so its log1p(-min(q, 1)) is one of two constants, computed once with
        the same ufuncs (``_GUARD_LOG``) and picked per row."""
        assert dv is not None
        on = dv != 0  # per guard and row: its value
        prod: np.ndarray | None = None
        logs: np.ndarray | None = None
        for k in self.order:
            if k < 0:
                pk, qk = (p, q) if self.conj else (q, p)
                lk = np.log1p(-np.minimum(qk, 1.0))
            else:
                tk = on[k] if self.same[k] else ~on[k]  # where the guard's part has p = 1 (and q = 0)
                pk, lk = tk.astype(float), np.where(tk, _GUARD_LOG[0], _GUARD_LOG[1])
            prod = pk if prod is None else prod * pk
            logs = lk if logs is None else logs + lk
        assert prod is not None and logs is not None
        q_lo = np.clip(-np.expm1(logs), 0.0, 1.0)
        return (prod, q_lo) if self.conj else (q_lo, prod)


_SIDES = (np.array([[1.0], [-1.0]]), np.array([[-1.0], [1.0]]))  # GuardedLiteral: below, above
_GAMMA1 = 5 * 2.3e-16  # moments.Moments.gamma for one term
_NONE = np.zeros(0, dtype=np.int64)
_FIRST = np.zeros(1, dtype=np.int64)
_MAX, _MIN, _ALL = np.maximum.reduce, np.minimum.reduce, np.logical_and.reduce  # (what .max(), .min(), .all()
# call, without their Python wrappers)
_FEW_ROWS = 16  # GuardedLiteral.run decides at most this many point-mass rows in Python floats  # (instance 0 left to TemplateEval)
with np.errstate(divide="ignore"):  # a guard's log1p(-min(q, 1)) for q = 0 and q = 1, by the same ufuncs
    _GUARD_LOG = tuple(float(x) for x in np.log1p(-np.minimum(np.array([0.0, 1.0]), 1.0)))
