"""Bounding one template: its shape and B value tables in, (p_lo, q_lo) per instance out.

For a formula ``bound_formula`` gives two lower bounds, p_lo <= Pr(true) and q_lo <= Pr(false), so that
probabilities near 1 and near 0 keep their digits: independent parts multiply (``hunter.independent``);
dependent parts go to ``bound_dependent``, which tries, in order, a closed form (one Gaussian literal: Phi;
two on different directions: one bivariate normal call), the exact methods (``exact``), a Bernoulli draw's
probability, and else the Frechet bounds of the parts; atoms with no certified bound get [0, 1], noted.
"""

from __future__ import annotations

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

