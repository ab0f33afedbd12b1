"""Gathered values and Gaussian moments: a template and B value tables in, its instances' numbers out.

``TemplateValues`` gathers a template's thresholds, coefficients and parameters for a batch of value tables
(rows: candidates x instances, flattened), and computes each Gaussian direction's moments scale-free (no
product of two raw magnitudes is formed), the correlations between directions, and standardised thresholds
with a certified allowance for their rounding error. Rows whose inputs cannot be trusted are flagged
(noted, and widened to [0, 1] by the caller).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import diagnostics as D
from ..distributions import BY_OP
from .covariance import TooLarge
from .formula import SLACK, Kind
from .plan import Plan
from .templates import Template

EPS = 2.3e-16  # a little above the unit roundoff 2**-53 (1.11e-16) times 2

CORR_TOL = 1e-9  # a correlation further than this outside [-1, 1] means the covariance is not valid


def scale_terms(c: np.ndarray, sd: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """2**E = the power of two of max |c_i sd_i| per row, and u = c sd 2**-E, without forming c * sd."""
    mc, ec = np.frexp(c)
    ms, es = np.frexp(sd)
    um, ue = mc * ms, ec + es
    if k == 1:  # one term: u is its mantissa
        return np.where(um[:, 0] != 0, ue[:, 0], 0), um
    E = np.max(np.where(um != 0, ue, -(1 << 30)), axis=1)
    E[E == -(1 << 30)] = 0
    return E, np.ldexp(um, np.maximum(ue - E[:, None], -2200))


def scaled_ratio(t: np.ndarray, c: np.ndarray | float, E: np.ndarray) -> np.ndarray:
    """(t / c) * 2**-E without intermediate overflow or underflow (powers of two are exact)."""
    mt, et = np.frexp(t)
    mc, ec = np.frexp(c)
    return np.ldexp(mt / mc, np.minimum(np.maximum(et - ec - E, -2200), 2200))  # type: ignore[no-any-return]


@dataclass
class Moments:
    """A Gaussian direction  sum_i c_i Z_i  per row, as  pt + 2**E (mean + sd U)  with U standard normal."""

    E: np.ndarray  # the power of two of max |c_i s_i| (s_i: the sd of Z_i); 0 for moderate magnitudes
    pt: np.ndarray  # the terms with s_i = 0 (point masses), in raw units
    mean: np.ndarray  # sum u_i m_i / s_i with u_i = c_i s_i 2**-E
    u: np.ndarray  # (n, k) the scaled terms u_i
    s: np.ndarray  # (n, k) the sds s_i
    absmean: np.ndarray  # sum |u_i m_i / s_i| (for the rounding allowance)
    has_pt: bool  # some term has s_i = 0
    moderate: bool  # every magnitude within [1e-100, 1e100] (or 0): E = 0 and plain arithmetic
    gamma: float  # the relative rounding error of one standardisation
    sd: np.ndarray  # sqrt(sum u_i u_j corr_ij)


class TemplateValues:
    """One template's gathered values for a batch of value tables (see the module docstring)."""

    def __init__(self, plan: Plan, t: Template, vals: np.ndarray, notes: set[str]) -> None:
        self.plan, self.t, self.notes = plan, t, notes
        self.B, size = vals.shape
        self.flat = vals.reshape(-1)
        self.off = np.arange(self.B) * size
        self.n = self.B * t.atom_ids.shape[0]
        self.thr = self.values_at(t.thr)
        self.coef = self.values_at(t.coef)
        self.mag = self.values_at(t.mag)
        self._moments: dict[int, Moments] = {}
        self.bad = np.zeros(self.n, dtype=bool)  # rows whose inputs cannot be trusted: they get [0, 1]
        if np.isnan(self.thr).any() or not np.isfinite(self.coef).all():
            self.flag(np.isnan(self.thr) | ~np.isfinite(self.coef), D.bound_comparison_nonfinite())
        if t.exact.size and not t.exact.all():
            self._flag_inexact_point_masses()

    def flag(self, bad: np.ndarray, what: str, pos: int | None = None) -> None:
        """Rows (or (rows, positions)) where an input of the bound is out of range: noted, then widened."""
        if bad.ndim == 2:
            cols = np.flatnonzero(bad.any(axis=0))
            bad = np.asarray(bad.any(axis=1))
            pos = int(cols[0]) if len(cols) else pos
        if not bad.any():
            return
        self.bad |= bad
        row = int(np.flatnonzero(bad)[0]) % self.t.atom_ids.shape[0]
        atom = self.plan.atoms[self.t.atom_ids[row, pos if pos is not None else 0]]
        line = self.plan.ir.nodes[atom.node].span.line
        self.notes.add(D.bound_widened_at(line, what))

    def _flag_inexact_point_masses(self) -> None:
        """Rows where a comparison the program computes inexactly (x / 10.0 <= 0.3) meets a point mass (a
        discrete family, a Gaussian of variance 0): the program may decide the mass at the break either way,
        so the engine's own arithmetic cannot decide it: those rows are widened to [0, 1], with a note."""
        inexact = np.tile(~self.t.exact, (self.B, 1))  # (n, positions)
        for p in np.flatnonzero(inexact.any(axis=0)):
            dn = self.t.dir_of[p]
            info = self.t.directions[dn]
            if info.kind == Kind.GAUSS:
                rows = inexact[:, p] & ~(self.moments(dn).sd > 0)
            elif info.kind == Kind.OTHER:
                fam = BY_OP.get(info.family)
                rows = inexact[:, p] & (fam is None or fam.discrete)
            else:
                continue
            self.flag(rows, D.bound_point_mass_inexact(), int(p))

    def values_at(self, idx: np.ndarray) -> np.ndarray:
        """Gather det values for index arrays whose first axis is the instance."""
        if self.B == 1:
            return self.flat[idx]
        tiled = idx[None] + self.off.reshape((-1,) + (1,) * idx.ndim)
        return self.flat[tiled].reshape((self.B * idx.shape[0],) + idx.shape[1:])

    def moments(self, dn: int) -> Moments:
        """A Gaussian direction sum_i c_i Z_i, computed scale-free: with s_i the sd of Z_i and 2**E the
        power of two of max |c_i s_i|, the direction is  pt + 2**E (mean + sd U)  with U standard normal,
        u_i = c_i s_i 2**-E in [-1, 1], mean = sum u_i m_i / s_i and sd^2 = sum u_i u_j corr_ij
        (pt: the terms with s_i = 0). No product of two raw magnitudes is ever formed."""
        got = self._moments.get(dn)
        if got is not None:
            return got
        info = self.t.directions[dn]
        pos = info.pos
        cmv = self.values_at(info.cmv)
        k = cmv.shape[1] // 3
        c, m, var = cmv[:, :k], cmv[:, k:2 * k], cmv[:, 2 * k:]
        ab = np.abs(cmv)
        mx = ab.max()
        clean = bool(mx < 1e100 and (var >= 0).all())  # (NaN fails the first test)
        # moderate magnitudes (the common case): no scaling needed, products stay far from under/overflow
        moderate = clean and bool(np.where(ab == 0, 1.0, ab).min() > 1e-100)
        if not clean:
            clean = bool(np.isfinite(mx) and (var >= 0).all())
        if not clean:  # (errors are ignored here: the caller evaluates under np.errstate(all="ignore"))
            self.flag(~np.isfinite(m).all(axis=1), D.bound_mean_nonfinite(), pos)
            self.flag(~(var >= 0).all(axis=1) | ~np.isfinite(var).all(axis=1),
                      D.bound_variance_invalid(), pos)
            self.flag(~np.isfinite(c).all(axis=1), D.bound_coefficient_nonfinite(), pos)
            var = np.where(np.isfinite(var) & (var > 0), var, 0.0)
            c = np.where(np.isfinite(c), c, 0.0)
            m = np.where(np.isfinite(m), m, 0.0)
        sd = np.sqrt(var)
        if moderate:
            E = np.zeros(self.n, dtype=np.int64)
            u = c * sd
        else:
            E, u = scale_terms(c, sd, k)
        live = sd > 0
        has_pt = not bool(live.all())
        uz = u * (m / sd if not has_pt else np.where(live, m / np.where(live, sd, 1.0), 0.0))
        if not moderate and not np.isfinite(uz).all():  # m / sd overflowed where u underflowed (0 * inf)
            uz = np.where(u != 0, np.nan_to_num(uz, nan=0.0), 0.0)
        mean = uz[:, 0] if k == 1 else np.sum(uz, axis=1)
        absmean = np.abs(mean) if k == 1 else np.sum(np.abs(uz), axis=1)
        pt = np.sum(np.where(live, 0.0, c * m), axis=1) if has_pt else np.zeros(self.n)
        if not moderate and not (np.isfinite(mean).all() and np.isfinite(pt).all()):
            self.flag(~(np.isfinite(mean) & np.isfinite(pt)), "a Gaussian mean overflows", pos)
            mean, pt, absmean = (np.where(np.isfinite(v), v, 0.0) for v in (mean, pt, absmean))
        try:
            if u.shape[1] == 1:
                r = u[:, 0] * u[:, 0]
            elif moderate and self.B == 1:  # c^T S c directly: every product is within 1e+-300
                ii, jj, cc = self.t.pairs_index(dn, dn)
                rows = np.arange(self.n)[:, None] * k
                r = np.sum(c.ravel().take(rows + ii) * c.ravel().take(rows + jj) * self.values_at(cc), axis=1)
            else:
                r = self._corr_terms(dn, dn, u, sd, u, sd)
        except TooLarge as e:
            self.flag(np.ones(self.n, dtype=bool), D.bound_variance_too_large(e.args[0], e.args[1]), pos)
            r = np.zeros(self.n)
        if u.shape[1] > 1 and not (r >= -CORR_TOL * np.maximum(1.0, np.sum(u * u, axis=1))).all():
            self.flag(~(r >= -CORR_TOL * np.maximum(1.0, np.sum(u * u, axis=1))),
                      D.bound_not_psd(), pos)
        out = Moments(E, pt, mean, u, sd, absmean, has_pt, moderate, (c.shape[1] + 4) * 2.3e-16,
                      np.sqrt(np.maximum(r, 0.0)))
        if self.bad.any():
            out.sd[self.bad] = 1.0  # widened rows: any finite value, the result is replaced
        self._moments[dn] = out
        return out

    def _corr_terms(self, d1: int, d2: int, u1: np.ndarray, s1: np.ndarray, u2: np.ndarray,
                    s2: np.ndarray, absolute: bool = False) -> np.ndarray:
        """sum over covariance entries of u1_i u2_j corr_ij (a covariance in the scaled units); with
        ``absolute``, the sum of the terms' absolute values."""
        ii, jj, cc = self.t.pairs_index(d1, d2)
        if ii.shape[1] == 0:
            return np.zeros(self.n)
        cc = self.values_at(cc)
        k1, k2 = s1.shape[1], s2.shape[1]
        if self.B > 1:
            ii, jj = np.tile(ii, (self.B, 1)), np.tile(jj, (self.B, 1))
        rows = np.arange(self.n)[:, None]
        fi, fj = rows * k1 + ii, rows * k2 + jj  # flat positions: one take per array
        si, sj = s1.ravel().take(fi), s2.ravel().take(fj)
        ok = (si > 0) & (sj > 0)
        rho = np.where(ok, cc / np.where(ok, si, 1.0) / np.where(ok, sj, 1.0), 0.0)
        if not (np.abs(rho) <= 1.0 + CORR_TOL).all():
            self.flag(~(np.abs(rho) <= 1.0 + CORR_TOL) & ok, D.bound_correlation_invalid(), self.t.directions[d1].pos)
            rho = np.where(np.isnan(rho), 0.0, rho)
        rho = np.minimum(np.maximum(rho, -1.0), 1.0)
        terms = u1.ravel().take(fi) * u2.ravel().take(fj) * rho
        return np.sum(np.abs(terms) if absolute else terms, axis=1)  # type: ignore[no-any-return]

    def corr(self, d1: int, d2: int) -> np.ndarray | None:
        """The correlation of two directions; None when it would cost too many covariance entries."""
        m1, m2 = self.moments(d1), self.moments(d2)
        try:
            cov = self._corr_terms(d1, d2, m1.u, m1.s, m2.u, m2.s)
        except TooLarge as e:
            self.notes.add(D.bound_correlation_too_large(e.args[1]))
            return None
        r = cov / m1.sd / m2.sd
        return np.minimum(np.maximum(np.where(np.isnan(r), 0.0, r), -1.0), 1.0)

    def corr_err(self, d1: int, d2: int) -> np.ndarray:
        """A bound on the rounding error of ``corr(d1, d2)`` per row. The covariance is a sum of P products,
        off by at most (P + 2) eps times the sum of their absolute values; each sd is off by its ``gamma``
        relatively; the quotient adds 3 eps. Call after ``corr`` (which reports a covariance too large)."""
        m1, m2 = self.moments(d1), self.moments(d2)
        absolute = self._corr_terms(d1, d2, m1.u, m1.s, m2.u, m2.s, absolute=True)
        pairs = self.t.pairs_index(d1, d2)[0].shape[1]
        with np.errstate(all="ignore"):
            rel = absolute / m1.sd / m2.sd
            err = (pairs + 2) * EPS * rel + (m1.gamma + m2.gamma + 3 * EPS) * np.minimum(rel, 1.0)
        return np.where(np.isfinite(err), err, np.inf)  # type: ignore[no-any-return]

    def standard_err(self, dn: int, x: np.ndarray, c: np.ndarray | float = 1.0,
                     mag: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The standardised thresholds h and, per threshold, a bound on the probability that the rounding
        error of h can move. h is a difference of terms as large as |x/c| / sd and |mean| / sd: when the
        threshold or the mean is far from the sd's scale (ill-conditioned), h is known only to +-delta with
        delta = dc + gamma |h|, dc = gamma (|x/c| + sum |u_i m_i / s_i|) / sd. The mass within delta of h is
        at most delta * phi(|h| - delta) <= 0.41 dc + 0.5 gamma (max of x phi(x / 2) < 0.5), so that is
        subtracted (no exp needed; for well-conditioned h it is far below SLACK). ``mag`` (the atoms'
        Atom.mag, in x's units times c) adds the program's own rounding: its double arithmetic passed through
        magnitudes that large (x + 1e16 - 1e16), so its comparison is known only to a few eps times mag."""
        mo = self.moments(dn)
        ex = (slice(None),) + (None,) * (np.ndim(x) - 1)
        E, mean, sd = mo.E[ex], mo.mean[ex], mo.sd[ex]
        # E = 0 everywhere: plain division (an overflow to inf or underflow to 0 there is beyond any sd's scale)
        a = (x / c if not isinstance(c, float) or c != 1.0 else x) if mo.moderate else scaled_ratio(x, c, E)
        if mo.has_pt:
            b = scaled_ratio(mo.pt[ex], 1.0, E)
            a = a - b
            big = np.abs(a) + 2 * np.abs(b)
        else:
            big = np.abs(a)
        m_bad = None
        if mag is not None and np.any(mag):  # (zero where the program's offsets are all zero: nothing to add)
            with np.errstate(all="ignore"):
                m = np.abs(mag / c if not isinstance(c, float) or c != 1.0 else mag) if mo.moderate \
                    else np.abs(scaled_ratio(mag, c, E))
            if not isinstance(c, float):  # a zero coefficient: the comparison does not depend on the variable
                m = np.where(c == 0, 0.0, m)
            m_bad = ~np.isfinite(m)  # the program's rounding is unknown there: all of its mass may move
            big = big + np.where(m_bad, 0.0, m)
            with np.errstate(all="ignore"):
                material = m_bad | (mo.gamma * np.where(m_bad, 0.0, m) > 1e-9 * sd)
            if np.any(material):
                self.notes.add(D.bound_program_rounding(float(np.max(np.abs(np.where(m_bad, np.inf, mag))))))
        h = (a - mean) / sd
        dc = mo.gamma * (big + mo.absmean[ex]) / sd
        err = np.where(np.isfinite(dc) & (sd > 0), 0.41 * dc + 0.5 * mo.gamma, 0.0)
        if np.max(err, initial=0.0) > SLACK:  # it matters: the exact form (thresholds deep in a tail move no mass)
            ah = np.abs(h)
            delta = dc + mo.gamma * ah
            tight = delta * np.exp(-0.5 * np.maximum(ah - delta, 0.0) ** 2) * 0.3989422804014327
            err = np.where(np.isfinite(tight), np.minimum(err, tight), err)
        if m_bad is not None and m_bad.any():
            err = np.where(m_bad, 1.0, err)
        return h, err

    def point(self, dn: int) -> np.ndarray:
        """The value of direction dn where its sd is 0 (a point mass)."""
        mo = self.moments(dn)
        if mo.moderate:
            return mo.pt + mo.mean  # type: ignore[no-any-return]
        with np.errstate(all="ignore"):
            return mo.pt + np.ldexp(mo.mean, np.clip(mo.E, -2200, 2200))  # type: ignore[no-any-return]

    def unstandard(self, dn: int, r: np.ndarray) -> np.ndarray:
        """Direction values at standardised positions r (n, ...)."""
        mo = self.moments(dn)
        ex = (slice(None),) + (None,) * (r.ndim - 1)
        with np.errstate(all="ignore"):
            return mo.pt[ex] + np.ldexp(mo.mean[ex] + mo.sd[ex] * r, np.clip(mo.E, -2200, 2200)[ex])  # type: ignore[no-any-return]
