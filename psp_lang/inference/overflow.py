"""Overflow of the program's own arithmetic: a plan in, per query the probability that it may overflow.

The affine methods measure each comparison as the exact affine form of its draws, ``offset + sum c_v X_v``.
The program computes the same value in doubles through a chain of intermediates; ``Affine.big`` bounds
sum |c| of every intermediate form on the way (``Atom.big``: both sides of the comparison), and the
deterministic magnitudes on the way are bounded by ``Atom.mag``. So an intermediate's magnitude is at most
``mag + big * max_v |X_v|``, and none overflows where every ``|X_v| < lim = (M - mag) / big``, M = max
double (1 - 2^-40) (the margin covers the intermediates' rounding).

When one side of the comparison is deterministic with a finite value t, the random side's own (last) value
may overflow harmlessly: IEEE rounding is monotone, so a last operation rounded to +inf (-inf) compares
with t as its unrounded value (beyond the largest double) does. Only the intermediates before it count,
bounded by ``Atom.inner``, which replaces ``big`` for such an atom in rows where t is finite.

Where no intermediate that counts overflows, the program's comparison is the one the methods measure (its
rounding aside, which the methods widen for). Outside that event E the program and the model agree, so
``|Pr_program - Pr_model| <= Pr(E) <= sum_v Pr(|X_v| >= lim)``: widening the lower bound down and the
upper bound up by that sum keeps both sound. It is computed with each family's exact one-sided
probabilities, rounded up (relative 1e-12, absolute 1e-300); a Gaussian variable whose mean is 40
standard deviations or more inside ``lim`` contributes at most 2 Phi(-40) < 1e-300, so the sum is only
evaluated where some variable comes within 40 standard deviations of ``lim`` (never on ordinary programs).
Any NaN in the inputs makes the probability 1 (the other checks then say why).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..distributions import BY_OP
from .covariance import cov_node
from .plan import Plan

SAFE_MAX = float(np.finfo(float).max) * (1 - 2.0**-40)  # below it, a rounded result is finite
SLACK_REL = 1e-12
OTHER_CAP = 1e300  # other families are measured beyond min(lim, this)
SLACK_ABS = 1e-300
_FEW = 16  # a single row with at most this many quick-check values is tested in Python floats


@dataclass(frozen=True)
class OverflowCheck:
    """Index arrays (built once per plan): per affine atom its ``big``, ``inner`` and threshold nodes; the
    ``mag`` nodes; and per base variable its family and parameter nodes."""

    big: np.ndarray  # per atom: sum |coef| on the way, the atom's sides included
    inner: np.ndarray  # per atom: the same before a random side's own value (Atom.inner)
    thr: np.ndarray  # per atom: its threshold (a finite one compares an overflowed side correctly)
    mag: np.ndarray  # nodes bounding the deterministic magnitudes on the way
    gauss_mean: np.ndarray  # Gaussian base variables: mean nodes ...
    gauss_var: np.ndarray  # ... and variance nodes
    others: list[tuple[str, np.ndarray]]  # other base variables: (family op, parameter nodes)
    quick: np.ndarray  # gauss_mean, gauss_var, big and mag in one array: the common case's one gather

    @staticmethod
    def of(plan: Plan) -> OverflowCheck | None:
        """The check of a plan, or None when no atom is an affine form of draws."""
        atoms = [a for a in plan.atoms if a.lin and a.big >= 0]
        if not atoms:
            return None
        mag = sorted({a.mag for a in atoms if a.mag >= 0})
        gauss = [b for b in plan.bases if b.family == "gaussian"]
        others = [(b.family, np.array(b.args, dtype=np.int64)) for b in plan.bases
                  if b.family != "gaussian" and BY_OP[b.family].cdfs is not None]

        def nodes(xs: list[int]) -> np.ndarray:
            return np.array(xs, dtype=np.int64)

        big, means, var = nodes([a.big for a in atoms]), nodes([b.mean for b in gauss]), \
            nodes([cov_node(plan, b.id, b.id) for b in gauss])
        return OverflowCheck(big, nodes([a.inner if a.inner >= 0 else a.big for a in atoms]),
                             nodes([a.threshold for a in atoms]), nodes(mag), means, var, others,
                             np.concatenate([means, var, big, nodes(mag)]))

    def clear(self, vals: np.ndarray) -> bool:
        """True when ``mass`` is certainly 0 by its common case's test on one row of a few values (False
        says nothing: then ask ``mass``)."""
        return vals.shape[0] == 1 and not self.others and len(self.gauss_mean) > 0 and len(self.quick) <= _FEW \
            and self._few_clear(vals[0].take(self.quick).tolist())

    def _few_clear(self, a: list[float]) -> bool:
        """The common case's test (below) for one row of a few values, in Python floats: the same
        operations (abs, sqrt, + and * are correctly rounded in Python as in numpy), and False on any NaN,
        where numpy's max propagates it and the comparison fails. Infinities compare as in numpy."""
        if any(map(math.isnan, a)):
            return False
        g, nb = len(self.gauss_mean), len(self.big)
        a = list(map(abs, a))
        reach = -math.inf
        for i in range(g):
            r = a[i] + 40.0 * math.sqrt(a[g + i])
            reach = r if r > reach else reach
        top = max(a[2 * g:2 * g + nb])
        mag0 = max(a[2 * g + nb:]) if len(self.mag) else 0.0
        return reach * top + mag0 < SAFE_MAX

    def mass(self, vals: np.ndarray) -> np.ndarray:
        """Per row of vals, an upper bound on Pr(the program's arithmetic on the way to an affine atom
        overflows where that can change the atom's value)."""
        B = vals.shape[0]
        if self.clear(vals):
            return np.zeros(1)
        with np.errstate(all="ignore"):
            if not self.others and len(self.gauss_mean):  # the common case, in one gather and a few ufuncs:
                # every Gaussian 40 sd inside lim (a variance is >= 0, so |var| is var; NaN fails the test)
                g, nb = len(self.gauss_mean), len(self.big)
                a = np.abs(vals[0].take(self.quick) if B == 1 else vals[:, self.quick])
                reach = np.maximum.reduce(a[..., :g] + 40.0 * np.sqrt(a[..., g:2 * g]), axis=-1)
                top = np.maximum.reduce(a[..., 2 * g:2 * g + nb], axis=-1)
                mag0 = np.maximum.reduce(a[..., 2 * g + nb:], axis=-1) if len(self.mag) else 0.0
                if B == 1:  # (three numbers: the same test in Python floats, False on NaN)
                    if float(reach) * float(top) + float(mag0) < SAFE_MAX:
                        return np.zeros(B)
                elif np.logical_and.reduce(reach * top + mag0 < SAFE_MAX, axis=None):
                    return np.zeros(B)
            big_full = np.abs(vals[:, self.big])
            mag = np.maximum.reduce(np.abs(vals[:, self.mag]), axis=1) if len(self.mag) else np.zeros(B)
            # an atom with a finite threshold needs only its intermediates before the random side's value
            per_atom = np.where(np.isfinite(vals[:, self.thr]), np.abs(vals[:, self.inner]), big_full)
            big = np.max(per_atom, axis=1)
            huge = np.isnan(big) | ~(mag < SAFE_MAX) | np.isnan(big_full).any(axis=1)
            lim = np.where(big > 0, (SAFE_MAX - np.where(huge, 0.0, mag)) / big, np.inf)
            m = vals[:, self.gauss_mean]
            s = np.sqrt(vals[:, self.gauss_var])
            near = np.abs(m) + 40.0 * s >= lim[:, None]
            huge |= np.isnan(m).any(axis=1) | np.isnan(s).any(axis=1)
            out = np.zeros(B)
            rows = np.flatnonzero(near.any(axis=1))
            if len(rows):
                fam = BY_OP["gaussian"]
                assert fam.cdfs is not None
                L = lim[rows, None]
                lt = fam.cdfs([m[rows], s[rows] ** 2], -L)[1]  # Pr(X <= -lim)
                ge = fam.cdfs([m[rows], s[rows] ** 2], L)[3]  # Pr(X >= lim)
                out[rows] = np.sum(np.where(near[rows], lt + ge, 0.0), axis=1)
            for op, args in self.others:
                fam = BY_OP[op]
                assert fam.cdfs is not None
                prm = [vals[:, a] for a in args]
                cap = np.minimum(lim, OTHER_CAP)  # Pr(X >= cap) >= Pr(X >= lim): an over-count, and the cdfs
                lt = fam.cdfs(prm, -cap)[1]  # of counts are NaN near the largest double
                ge = fam.cdfs(prm, cap)[3]
                out += np.where(np.isfinite(lim), lt + ge, 0.0)
            out = out * (1 + SLACK_REL) + np.where(out > 0, SLACK_ABS, 0.0)
        return np.where(huge | np.isnan(out), 1.0, np.minimum(out, 1.0))  # type: ignore[no-any-return]
