"""Affine atoms over several independent scalar draws: a component in, certified (p_lo, q_lo) out.

Takes a component whose atoms are order comparisons  sum_i c_i X_i + lam G  op  t  of independent scalar
draws X_i of measurable families (Beta, Gamma, Exponential, Poisson, ...) and at most one Gaussian part G
(every atom's Gaussian terms are one fixed direction times a scalar), under any and/or/not.

1. Closed forms (exact rewrites, per row): variables of the Exponential / Gamma families that enter every
   atom together with one coefficient and share one rate are one Gamma(sum of shapes, rate) variable; a row
   is merged only where the rates and coefficients are equal in doubles and the shapes' sum is exact
   (TwoSum), else it takes the general path. The Gaussian part is one N(mu, sigma^2) variable.
2. Cell conditioning: one variable Y is measured exactly through its cdfs, the others are cut into cells
   by quantile edges (equal mass, and geometrically thinner cells in an unbounded tail). Given a cell (a
   box of the conditioned values), each atom is, as a function of Y, surely true on a half-line T and
   surely false on a half-line F (the worst corners of the box); the formula is evaluated in three-valued
   logic on the pieces between the break points, and the pieces' exact masses are summed (one atom: the
   two half-lines' masses directly). Y is the variable of widest spread (weighted by the atoms it enters);
   the conditioned ones get cells in proportion to their spreads.
3. ``levels``: level L uses about 256 * 4^L cells in all (4x that for several conditioned variables),
   within a work limit (a finer level is cut back, with a note; a component that does not fit level 0 is
   left to the other methods).

Soundness sketch. Pr(f) = sum over cells of Pr(cell) Pr(f | cell), and given a cell, Y is independent of
it (independent draws), so Pr(f | cell) >= Pr(Y in S), S = the pieces where f is surely true for every
value of the box (three-valued logic is monotone: "surely true" pieces are true at every point of the
box); likewise for false. Cells partition the conditioned values: cell j holds (e_j, e_{j+1}] and its
value range used is the closed [e_j, e_{j+1}] clipped to the family's support (integer families: edges at
half-integers, range the integers inside). Pieces are the open intervals between sorted breaks and the
breaks themselves; their masses are cdf differences (Pr(Y < b), Pr(Y <= b) from ``Family.cdfs``), so point
masses count exactly once. Rounding: the program computes each side with double operations; its error is
taken as at most gam (|t| + mag + sum |c_i X_i|), gam = 64 eps (terms + 4) (mag: the atoms' deterministic
magnitudes, as Atom.mag). That is folded in exactly: u + gam |u| is monotone in u, so the surely-true test
c_Y y + gam |c_Y y| < t - gam (|t| + mag) - sum_i max_box (c_i x + gam |c_i x|) is again a half-line in y,
whose end is divided out with an outward nudge of 8 eps relative; the surely-false test is its mirror. A
comparison the program computes exactly (as Atom.exact: exact forms, and int sides or +-1 coefficients with
a zero offset) on a discrete Y is decided without
that band when every number involved is an integer below 2^50 (then all of these sums and products are
exact, and a quotient s / c rounds to the correct side of every integer). The Gaussian part's mean and sd
are computed scale-free (``moments.scale_terms``); the cdf at a standardised point b is taken as moved by at
most 0.41 gam (|b| + |mu| + sum |c_i m_i|) / sd + 1e-13 by their rounding (as in ``standard_err``), which
is subtracted twice per break and per cell edge. Each scipy cdf is taken as accurate to 1e-14, and 1e-12 +
1e-14 per summed difference is subtracted from every bound.
Rows with a non-finite or invalid input get (0, 0), with a note.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy import special

from .. import diagnostics as D
from ..distributions import BY_OP, normal_cdfs
from ..ir.program import RANDOM
from .covariance import cov_node
from .formula import SLACK, And, AtomRef, DetRef, Formula, Kind, Not, Or, atom_set, tree_size
from .methods import Bounds, Component, ComponentMethod, Context
from .moments import scale_terms

EPS = 2.220446049250313e-16
CELLS0 = 256  # cells in all at level 0; each level multiplies by 4
LEVELS = 4
MAX_VARS = 4  # variables after closed forms: Y and at most three conditioned ones
MAX_ATOMS = 24
MAX_TREE = 4000  # the formula's size as a tree
MAX_GAUSS_PAIRS = 100_000  # covariance entries of the Gaussian part
MAX_ELEMS = 12_000_000  # array elements one chunk of rows may hold (per big temporary)
TAIL_RATIO = 8.0  # an unbounded tail's cells: each 1/8 of the mass of the one before (1/64 for several
TAIL_RATIO_MANY = 64.0  # conditioned variables, whose cells multiply) ...
TAIL_MASS = 1e-12  # ... down to a last cell of about this mass
CDF_REL = 1e-14  # trusted relative accuracy of one cdf value
ALLOW = 1e-12  # subtracted from every bound (cdf accuracy, sums of masses)
INT_LIMIT = 2.0 ** 50  # below this, integer sums and products of the exact path are exact
ONE = -1  # a coefficient node that means the constant 1
GAUSS = "_gauss"  # the Gaussian part's family name here: params (mean, sd)

Quantile = Callable[[list[np.ndarray], np.ndarray, np.ndarray], np.ndarray]


def _sided(lower: Callable[[np.ndarray], np.ndarray], upper: Callable[[np.ndarray], np.ndarray], q: np.ndarray,
           qc: np.ndarray) -> np.ndarray:
    """lower(q) where q < 1/2, else upper(1 - q) (given accurately as qc); with levels shared by the rows
    (q of shape (1, n)) each side is evaluated on its own columns only."""
    if q.ndim == 2 and q.shape[0] == 1:
        low = q[0] < 0.5
        a, b = lower(q[:, low]), upper(qc[:, ~low])
        rows = np.broadcast_shapes(a.shape[:1], b.shape[:1])[0]
        out = np.empty((rows, q.shape[1]))
        out[:, low] = a
        out[:, ~low] = b
        return out
    return np.where(q < 0.5, lower(q), upper(qc))


def _q_exponential(p: list[np.ndarray], q: np.ndarray, qc: np.ndarray) -> np.ndarray:
    with np.errstate(all="ignore"):
        return -np.log(qc) / p[0]  # type: ignore[no-any-return]


def _q_gamma(p: list[np.ndarray], q: np.ndarray, qc: np.ndarray) -> np.ndarray:
    with np.errstate(all="ignore"):
        x = _sided(lambda v: special.gammaincinv(p[0], v), lambda v: special.gammainccinv(p[0], v), q, qc)
        return x / p[1]  # type: ignore[no-any-return]


def _q_beta(p: list[np.ndarray], q: np.ndarray, qc: np.ndarray) -> np.ndarray:
    with np.errstate(all="ignore"):
        return _sided(lambda v: special.betaincinv(p[0], p[1], v),
                      lambda v: 1.0 - special.betaincinv(p[1], p[0], v), q, qc)


def _q_poisson(p: list[np.ndarray], q: np.ndarray, qc: np.ndarray) -> np.ndarray:
    lam = p[0]
    with np.errstate(all="ignore"):
        z = _sided(special.ndtri, lambda v: -special.ndtri(v), q, qc)
        normal = lam + np.sqrt(lam) * z
        exact = special.pdtrik(q, lam)
        return np.where((lam > 1e6) | np.isnan(exact), normal, exact)  # type: ignore[no-any-return]


def _q_gauss(p: list[np.ndarray], q: np.ndarray, qc: np.ndarray) -> np.ndarray:
    m, s = p
    with np.errstate(all="ignore"):
        z = _sided(special.ndtri, lambda v: -special.ndtri(v), q, qc)
        return np.where(s > 0, m + s * z, m)  # type: ignore[no-any-return]


QUANTILES: dict[str, Quantile] = {"exponential": _q_exponential, "gamma": _q_gamma, "beta": _q_beta,
                                  "poisson": _q_poisson, GAUSS: _q_gauss}


def _cdfs(fam: str, p: list[np.ndarray], x: np.ndarray) -> tuple[np.ndarray, ...]:
    if fam == GAUSS:
        return normal_cdfs(p[0], p[1], x)
    f = BY_OP[fam]
    assert f.cdfs is not None
    with np.errstate(all="ignore"):
        return f.cdfs(p, x)


def _support(fam: str, p: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    if fam == GAUSS:
        m, s = p
        return np.where(s > 0, -np.inf, m), np.where(s > 0, np.inf, m)
    lo, hi = BY_OP[fam].support
    n = p[0].shape
    return np.full(n, lo), np.full(n, hi)


def _is_int(fam: str) -> bool:
    return fam != GAUSS and BY_OP[fam].discrete and BY_OP[fam].result == "int"


def _allocate(total: float, spread: np.ndarray) -> list[int]:
    """Cells per conditioned variable: about total in all, in proportion to each one's spread (the
    conditioning error of a variable is about its spread over its cell count)."""
    m = len(spread)
    if m == 0:
        return []
    w = np.where(np.isfinite(spread) & (spread > 0), spread, 0.0)
    if not (w > 0).all():
        w = np.where(w > 0, w, max(float(w.max()), 1.0) * 1e-3)
    per = total ** (1.0 / m) * w / np.exp(np.mean(np.log(w)))
    return [int(np.clip(round(x), 2, total)) for x in per]


def _ntail(k: int, ratio: float) -> int:
    """The number of geometric cells that cut an unbounded tail of mass 1/k down to about TAIL_MASS."""
    return max(1, int(np.ceil(np.log(1.0 / (k * TAIL_MASS)) / np.log(ratio))))


def _levels(k: int, lo_tail: bool, hi_tail: bool, ratio: float = TAIL_RATIO) -> tuple[np.ndarray, np.ndarray]:
    """Quantile levels q (and 1 - q, accurately) of k equal cells, with each unbounded end's last cell
    cut geometrically (so a tail cell that reaches infinity has a tiny mass)."""
    j = np.arange(k + 1, dtype=np.float64)
    q, qc = j / k, (k - j) / k
    n_tail = _ntail(k, ratio)
    geo = (1.0 / k) * ratio ** -np.arange(1, n_tail + 1, dtype=np.float64)
    if hi_tail and k > 1:
        q = np.concatenate([q[:-1], 1.0 - geo, [1.0]])
        qc = np.concatenate([qc[:-1], geo, [0.0]])
    if lo_tail and k > 1:
        q = np.concatenate([[0.0], geo[::-1], q[1:]])
        qc = np.concatenate([[1.0], 1.0 - geo[::-1], qc[1:]])
    return q, qc


@dataclass(frozen=True)
class _AtomInfo:
    """One atom, read as  sign * (sum c_v X_v + lam G)  <= (or <, strict)  sign * t."""

    coef: dict[int, int]  # non-Gaussian base var -> coef node
    lam: int  # coef node of the Gaussian part (ONE: 1.0; -2: no Gaussian part)
    thr: int
    sign: float
    strict: bool
    mags: tuple[int, ...]  # det nodes whose absolute values bound the program's magnitudes
    exact: bool
    terms: int
    line: int


@dataclass(frozen=True)
class _Group:
    """Exponential / Gamma variables that may merge into one Gamma (same atoms); a part of a larger
    group (the ones that share one rate node) is merged only where the larger group is not."""

    vars: tuple[int, ...]
    parent: int = -1  # the index of the larger group this is a part of


@dataclass
class _EVar:
    """An effective variable of one row structure."""

    fam: str
    params: list[np.ndarray]  # (b,) each
    coef: np.ndarray  # (b, A)
    absmean: np.ndarray | None = None  # the Gaussian part: sum |c_i m_i| (its mean's rounding scale)
    bad: np.ndarray | None = None  # the Gaussian part: rows whose moments cannot be trusted

    def rows(self, sl: slice) -> _EVar:
        """The same variable on some rows."""
        return _EVar(self.fam, [x[sl] for x in self.params], self.coef[sl],
                     None if self.absmean is None else self.absmean[sl], None if self.bad is None else self.bad[sl])


@dataclass
class ConvolveMethod:
    """The cell-conditioning method bound to one component (see the module docstring)."""

    plan_bases: list  # type: ignore[type-arg]
    formula: Formula
    atoms: dict[object, _AtomInfo]  # column key (a plan atom id; (id, 0) and (id, 1) for eq / ne) -> info
    order: list[object]  # column keys, in column order
    nvars: list[int]  # non-Gaussian base vars
    groups: list[_Group]
    gauss: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None
    line: int
    name: str = "convolve"
    levels: int = LEVELS
    single: bool | None = None  # the formula is one atom (False) or its negation (True)
    fnodes: int = 0  # the formula's distinct nodes (each holds two arrays per cell and piece)
    eqs: dict[int, str] = field(default_factory=dict)  # eq / ne atoms: L <= t and -L <= -t, both or not
    _col: dict[object, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self._col = {a: i for i, a in enumerate(self.order)}
        f, neg = self.formula, False
        while isinstance(f, Not):
            f, neg = f.child, not neg
        if isinstance(f, AtomRef) and f.id not in self.eqs:
            self.single = neg
        self.fnodes = tree_size(self.formula, MAX_TREE)[0]

    # --- per row: closed forms -------------------------------------------------------------------
    def _shape_rate(self, vals: np.ndarray, v: int) -> tuple[np.ndarray, np.ndarray]:
        b = self.plan_bases[v]
        if b.family == "exponential":
            return np.ones(vals.shape[0]), vals[:, b.args[0]]
        return vals[:, b.args[0]], vals[:, b.args[1]]

    def _merge_mask(self, vals: np.ndarray, g: _Group) -> tuple[np.ndarray, np.ndarray]:
        """Rows where the group is one Gamma: equal rates, equal nonzero coefficients, an exact shape sum."""
        k0, r0 = self._shape_rate(vals, g.vars[0])
        ok = np.isfinite(r0) & (r0 > 0) & np.isfinite(k0) & (k0 > 0)
        s = k0.copy()
        for v in g.vars[1:]:
            k, r = self._shape_rate(vals, v)
            ok &= (r == r0) & np.isfinite(k) & (k > 0)
            t = s + k
            bb = t - s
            err = (s - (t - bb)) + (k - bb)  # TwoSum: the rounding error of s + k
            ok &= (err == 0) & np.isfinite(t)
            s = t
        for a in self.order:
            info = self.atoms[a]
            nodes = [info.coef.get(v) for v in g.vars]
            if nodes[0] is None:
                continue
            c0 = vals[:, nodes[0]]
            for n in nodes[1:]:
                ok &= vals[:, n] == c0  # type: ignore[index]
        return ok, s

    def _evars(self, vals: np.ndarray, key: np.ndarray, sums: list[np.ndarray]) -> list[_EVar]:
        b, A = vals.shape[0], len(self.order)
        merged: set[int] = set()
        out: list[_EVar] = []

        def coefs(v: int) -> np.ndarray:
            c = np.zeros((b, A))
            for a in self.order:
                n = self.atoms[a].coef.get(v)
                if n is not None:
                    c[:, self._col[a]] = vals[:, n]
            return c

        for gi, g in enumerate(self.groups):
            if key[gi]:
                merged.update(g.vars)
                _, rate = self._shape_rate(vals, g.vars[0])
                out.append(_EVar("gamma", [sums[gi], rate], coefs(g.vars[0])))
        for v in self.nvars:
            if v not in merged:
                bv = self.plan_bases[v]
                out.append(_EVar(bv.family, [vals[:, n] for n in bv.args], coefs(v)))
        if self.gauss is not None:
            m, s, absmean, bad = self._gauss_moments(vals)
            c = np.zeros((b, A))
            for a in self.order:
                lam = self.atoms[a].lam
                if lam != -2:
                    c[:, self._col[a]] = 1.0 if lam == ONE else vals[:, lam]
            out.append(_EVar(GAUSS, [np.where(bad, 0.0, m), np.where(bad, 1.0, s)], c, absmean, bad))
        return out

    def _gauss_moments(self, vals: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Mean and sd of the Gaussian part (scale-free), and the rows where they cannot be trusted."""
        assert self.gauss is not None
        cn, mn, vn, ii, jj, cc = self.gauss
        c = np.where(cn[None, :] == ONE, 1.0, vals[:, np.maximum(cn, 0)])
        m, var = vals[:, mn], vals[:, vn]
        with np.errstate(all="ignore"):
            bad = ~(np.isfinite(c).all(axis=1) & np.isfinite(m).all(axis=1) & np.isfinite(var).all(axis=1)
                    & (var >= 0).all(axis=1))
            c, m, var = (np.where(np.isfinite(x), x, 0.0) for x in (c, m, var))
            var = np.maximum(var, 0.0)
            sd = np.sqrt(var)
            mean = np.sum(c * m, axis=1)
            absmean = np.sum(np.abs(c * m), axis=1)
            E, u = scale_terms(c, sd, c.shape[1])
            cov = vals[:, cc]
            si, sj = sd[:, ii], sd[:, jj]
            live = (si > 0) & (sj > 0)
            rho = np.where(live, cov / np.where(live, si, 1.0) / np.where(live, sj, 1.0), 0.0)
            bad |= ~(np.abs(rho) <= 1.0 + 1e-9).all(axis=1)
            rho = np.clip(np.nan_to_num(rho), -1.0, 1.0)
            r = np.sum(u[:, ii] * u[:, jj] * rho, axis=1)
            bad |= ~(r >= -1e-9 * np.maximum(1.0, np.sum(u * u, axis=1)))
            s = np.ldexp(np.sqrt(np.maximum(r, 0.0)), np.clip(E, -2200, 2200))
            bad |= ~np.isfinite(mean) | ~np.isfinite(s)
        return mean, s, np.where(np.isfinite(absmean), absmean, np.inf), bad

    # --- the query -------------------------------------------------------------------------------
    def bounds(self, vals: np.ndarray, notes: set[str], level: int) -> Bounds:
        """Lower bounds on Pr(component true) and Pr(component false), one per row (see the module)."""
        B = vals.shape[0]
        p, q = np.zeros(B), np.zeros(B)
        masks, sums = [], []
        for g in self.groups:
            ok, s = self._merge_mask(vals, g)
            masks.append(ok)
            sums.append(s)
        for gi, g in enumerate(self.groups):
            if g.parent >= 0:
                masks[gi] = masks[gi] & ~masks[g.parent]
        keys = np.stack(masks, axis=1) if masks else np.zeros((B, 0), dtype=bool)
        uniq = np.unique(keys, axis=0) if B else keys
        for key in uniq:
            rows = np.flatnonzero((keys == key).all(axis=1))
            sub = vals[rows]
            ev = self._evars(sub, key, [s[rows] for s in sums])
            if len(ev) > MAX_VARS:
                notes.add(D.convolve_too_many_vars(self.line, len(ev), MAX_VARS))
                continue
            pp, qq = self._run(sub, ev, level, notes)
            p[rows], q[rows] = pp, qq
        return p, q

    def _run(self, vals: np.ndarray, ev: list[_EVar], level: int, notes: set[str]) -> Bounds:
        b = vals.shape[0]
        A = len(self.order)
        # which variable is measured exactly: the widest spread, weighted by the atoms it enters
        score, spread = [], []
        for e in ev:
            prm = e.params[:2] if e.fam == GAUSS else e.params
            with np.errstate(all="ignore"):
                iqr = QUANTILES[e.fam](prm, np.array(0.75), np.array(0.25)) - \
                    QUANTILES[e.fam](prm, np.array(0.25), np.array(0.75))
                w = iqr * np.max(np.abs(e.coef), axis=1)
            w = np.where(np.isfinite(w), w, 0.0)
            spread.append(float(np.median(w)) if b else 0.0)
            score.append(spread[-1] * (1 + float(np.median(np.sum(e.coef != 0, axis=1))) if b else 0.0))
        yi = int(np.argmax(score))
        cond = [e for i, e in enumerate(ev) if i != yi]
        sp = np.array([s for i, s in enumerate(spread) if i != yi])
        m = len(cond)
        lev = level
        while True:
            ks = _allocate(CELLS0 * 4.0 ** lev * (4.0 if m > 1 else 1.0), sp)
            ratio = TAIL_RATIO if m <= 1 else TAIL_RATIO_MANY
            ncell = int(np.prod([k + 2 * _ntail(k, ratio) for k in ks])) if m else 1
            per_row = ncell * ((2 * A + 2 * self.fnodes) * (4 * A + 1) + A * 4)
            if per_row <= MAX_ELEMS or lev == 0:
                break
            lev -= 1
        if per_row > MAX_ELEMS:
            notes.add(D.convolve_work_limit(self.line, per_row, MAX_ELEMS))
            return np.zeros(b), np.zeros(b)
        if lev < level:
            notes.add(D.convolve_level_cut(self.line, level, lev))
        chunk = max(1, MAX_ELEMS // per_row)
        p, q = np.zeros(b), np.zeros(b)
        for s in range(0, b, chunk):
            sl = slice(s, s + chunk)
            sub = [e.rows(sl) for e in ev]
            p[sl], q[sl] = self._core(vals[sl], sub, yi, ks, notes)
        return p, q

    def _core(self, vals: np.ndarray, ev: list[_EVar], yi: int, ks: list[int], notes: set[str]) -> Bounds:
        b = vals.shape[0]
        A = len(self.order)
        infos = [self.atoms[a] for a in self.order]
        sign = np.array([i.sign for i in infos])
        strict = np.array([i.strict for i in infos])
        gam = np.array([64 * EPS * (i.terms + 4) for i in infos])  # (A,)
        bad = np.zeros(b, dtype=bool)
        why: list[str] = []
        t = vals[:, [i.thr for i in infos]] * sign  # (b, A)
        mag = np.zeros((b, A))
        for j, i in enumerate(infos):
            for n in i.mags:
                mag[:, j] += np.abs(vals[:, n])
        with np.errstate(all="ignore"):
            rowbad = ~np.isfinite(t).all(axis=1) | np.isnan(mag).any(axis=1)
        if rowbad.any():
            bad |= rowbad
            why.append(D.bound_comparison_nonfinite())
        for e in ev:
            e.coef = e.coef * sign
            with np.errstate(all="ignore"):
                cb = ~np.isfinite(e.coef).all(axis=1)
            if cb.any():
                bad |= cb
                why.append(D.bound_coefficient_nonfinite())
            e.coef = np.where(np.isfinite(e.coef), e.coef, 0.0)
            if e.fam == GAUSS:
                assert e.bad is not None
                gbad = e.bad
                if gbad.any():
                    bad |= gbad
                    why.append(D.convolve_gauss_invalid())
            else:
                broken, _ = BY_OP[e.fam].invalid(e.params)
                if np.any(broken):
                    bad |= np.asarray(broken)
                    why.append(D.bound_family_param_invalid(e.fam))
        Y = ev[yi]
        cond = [e for j, e in enumerate(ev) if j != yi]
        ydisc = Y.fam != GAUSS and BY_OP[Y.fam].discrete
        # exact path: an exact comparison on a discrete Y with integer numbers below INT_LIMIT
        exact = np.zeros((b, A), dtype=bool)
        if ydisc:
            ex = np.array([i.exact for i in infos])[None, :] & np.ones((b, 1), dtype=bool)
            with np.errstate(all="ignore"):
                ex &= (np.floor(t) == t) & (np.abs(t) < INT_LIMIT)
                for e in ev:
                    ex &= (np.floor(e.coef) == e.coef) & (np.abs(e.coef) < INT_LIMIT)
                    if e is not Y:
                        ex &= (e.coef == 0) | _is_int(e.fam)
            exact = ex
        g_eff = np.where(exact, 0.0, gam[None, :])  # (b, A)
        # cells of the conditioned variables
        masses, ranges = [], []
        for e, k in zip(cond, ks):
            prm_rows = np.stack(e.params + ([e.absmean] if e.absmean is not None else []), axis=1)
            if b > 1:  # a batch usually varies thresholds, not distributions: cells once per parameter row
                uniq, inv = np.unique(prm_rows, axis=0, return_inverse=True)
                inv = inv.reshape(-1)
            else:
                uniq, inv = prm_rows, np.zeros(1, dtype=np.int64)
            mass, lo, hi, inner, cb = _cells(e.fam, [uniq[:, j] for j in range(uniq.shape[1])], k,
                                             TAIL_RATIO if len(cond) <= 1 else TAIL_RATIO_MANY)
            mass, lo, hi, inner, cb = mass[inv], lo[inv], hi[inv], inner[inv], cb[inv]
            if cb.any():
                bad |= cb
                why.append(D.convolve_cdf_nonfinite(e.fam if e.fam != GAUSS else "gaussian"))
            masses.append(mass)
            ranges.append((lo, hi))
            if np.any(exact):  # the exact path needs every product c x below INT_LIMIT
                with np.errstate(all="ignore"):
                    big = np.max(np.where(np.isfinite(inner), np.abs(inner), 0.0), axis=1, initial=0.0) + 1.0
                    exact &= (e.coef == 0) | (np.abs(e.coef) * big[:, None] < INT_LIMIT)
                g_eff = np.where(exact, 0.0, gam[None, :])
        # box bounds of the conditioned sum per atom: R+ >= max of sum (c x + g |c x|), R- <= min (c x - g |c x|)
        shape = [b, A] + [mk.shape[1] for mk in masses]
        Rp = np.zeros(shape)
        Rm = np.zeros(shape)
        cm = np.ones([b] + [mk.shape[1] for mk in masses])
        for d, (e, mk, (lo, hi)) in enumerate(zip(cond, masses, ranges)):
            c = e.coef[:, :, None]
            gc = g_eff[:, :, None] * np.abs(c)
            with np.errstate(all="ignore"):
                up = np.maximum(_term(lo[:, None, :], c, gc), _term(hi[:, None, :], c, gc))
                dn = np.minimum(_term(lo[:, None, :], c, -gc), _term(hi[:, None, :], c, -gc))
            ex_shape = [b, A] + [1] * len(masses)
            ex_shape[2 + d] = mk.shape[1]
            Rp = Rp + up.reshape(ex_shape)
            Rm = Rm + dn.reshape(ex_shape)
            cs = [b] + [1] * len(masses)
            cs[1 + d] = mk.shape[1]
            cm = cm * mk.reshape(cs)
        N = int(np.prod(shape[2:])) if len(shape) > 2 else 1
        Rp = Rp.reshape(b, A, N)
        Rm = Rm.reshape(b, A, N)
        cm = cm.reshape(b, N)
        with np.errstate(all="ignore"):
            d0 = (g_eff * (np.abs(t) + mag))[:, :, None]
            material = g_eff * mag > 1e-9 * (np.abs(t) + 1.0)
        if np.any(material):  # the program's own rounding is large here: say so (the bound allows for it)
            notes.add(D.bound_program_rounding(float(np.max(np.where(material, mag, 0.0)))))
        with np.errstate(all="ignore"):
            sT = t[:, :, None] - d0 - Rp
            sF = t[:, :, None] + d0 - Rm
            bT, kT, bF, kF = _halflines(sT, sF, Y.coef[:, :, None], g_eff[:, :, None], exact[:, :, None],
                                        strict[None, :, None])
        prm = [x[:, None, None] for x in Y.params]
        if self.single is not None:  # one atom (or its negation): the two half-lines' masses directly
            srt = np.concatenate([bT, bF], axis=1).transpose(0, 2, 1)  # (b, N, 2): for the allowance
            prm2 = [x[:, None] for x in Y.params]
            mT = _halfline_mass(Y.fam, prm2, bT[:, 0, :], kT[:, 0, :])
            mF = _halfline_mass(Y.fam, prm2, bF[:, 0, :], kF[:, 0, :])
            pc, qc_ = (mF, mT) if self.single else (mT, mF)
            with np.errstate(all="ignore"):
                ybad = ~np.isfinite(mT).all(axis=1) | ~np.isfinite(mF).all(axis=1)
            if ybad.any():
                bad |= ybad
                why.append(D.convolve_cdf_nonfinite(Y.fam if Y.fam != GAUSS else "gaussian"))
        else:
            pc, qc_, srt = self._pieces(vals, Y, prm, bT, kT, bF, kF, bad, why)
        allow = ALLOW + SLACK + CDF_REL * (4 * A + 1 + sum(mk.shape[1] for mk in masses))
        if Y.fam == GAUSS:  # the standardisation's rounding: each break's probability moves a little
            s_ = Y.params[1][:, None, None]
            with np.errstate(all="ignore"):
                gerr = 64 * EPS * (np.abs(srt) + np.abs(prm[0]) + Y.absmean[:, None, None]) / s_  # type: ignore[index]
                gerr = np.where(s_ > 0, np.minimum(0.41 * gerr + 1e-13, 1.0), 0.0)
            corr = 2 * np.sum(gerr, axis=2)
            pc = pc - corr
            qc_ = qc_ - corr
        p = np.sum(cm * np.maximum(pc, 0.0), axis=1) - allow
        q = np.sum(cm * np.maximum(qc_, 0.0), axis=1) - allow
        p = np.where(bad | ~np.isfinite(p), 0.0, np.maximum(p, 0.0))
        q = np.where(bad | ~np.isfinite(q), 0.0, np.maximum(q, 0.0))
        for w in why:
            notes.add(D.bound_widened_at(self.line, w))
        return p, q

    def _pieces(self, vals: np.ndarray, Y: _EVar, prm: list[np.ndarray], bT: np.ndarray, kT: np.ndarray,
                bF: np.ndarray, kF: np.ndarray, bad: np.ndarray, why: list[str]) -> tuple[np.ndarray, ...]:
        """Per cell, lower bounds on Pr(formula true) and false from Y's pieces between the break points
        (three-valued truth of the formula on each piece); also the sorted breaks."""
        b, N = bT.shape[0], bT.shape[2]
        A = len(self.order)
        # pieces between the sorted break points, and the formula's three-valued truth on them
        brk = np.concatenate([bT, bF], axis=1).transpose(0, 2, 1)  # (b, N, 2A)
        kinds = np.concatenate([kT, kF], axis=1).transpose(0, 2, 1)
        srt = np.sort(brk, axis=2)
        with np.errstate(all="ignore"):
            mids = srt[:, :, :-1] / 2 + srt[:, :, 1:] / 2
        mid_ok = (mids > srt[:, :, :-1]) & (mids < srt[:, :, 1:])
        inf = np.full((b, N, 1), np.inf)
        reps = np.concatenate([-inf, mids, inf, srt], axis=2)  # (b, N, P): 2A+1 intervals then 2A points
        member = _member(brk[:, :, :, None], kinds[:, :, :, None], reps[:, :, None, :])  # (b, N, 2A, P)
        col = self._col
        cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}

        def tv(f: Formula) -> tuple[np.ndarray, np.ndarray]:
            got = cache.get(id(f))
            if got is not None:
                return got
            match f:
                case AtomRef(i) if i in self.eqs:  # equal: both halves true; false: either false
                    j0, j1 = col[(i, 0)], col[(i, 1)]
                    st = member[:, :, j0, :] & member[:, :, j1, :]
                    sf = member[:, :, A + j0, :] | member[:, :, A + j1, :]
                    r = (st, sf) if self.eqs[i] == "eq" else (sf, st)
                case AtomRef(i):
                    j = col[i]
                    r = (member[:, :, j, :], member[:, :, A + j, :])
                case DetRef(n):
                    v = (vals[:, n] != 0)[:, None, None]
                    r = (np.broadcast_to(v, reps.shape), np.broadcast_to(~v, reps.shape))
                case Not(child):
                    st, sf = tv(child)
                    r = (sf, st)
                case And(children) | Or(children):
                    parts = [tv(c) for c in children]
                    sts = [x[0] for x in parts]
                    sfs = [x[1] for x in parts]
                    if isinstance(f, And):
                        r = (np.logical_and.reduce(sts), np.logical_or.reduce(sfs))
                    else:
                        r = (np.logical_or.reduce(sts), np.logical_and.reduce(sfs))
            cache[id(f)] = r
            return r

        st, sf = tv(self.formula)
        # the pieces' masses under Y
        lt, le, gt, ge = _cdfs(Y.fam, prm, srt)
        zero = np.zeros((b, N, 1))
        one = zero + 1.0
        lo_le = np.concatenate([zero, le], axis=2)
        hi_lt = np.concatenate([lt, one], axis=2)
        lo_gt = np.concatenate([one, gt], axis=2)
        hi_ge = np.concatenate([ge, zero], axis=2)
        interval = np.where(lo_le > 0.5, lo_gt - hi_ge, hi_lt - lo_le)
        interval[:, :, 1:-1] = np.where(mid_ok, interval[:, :, 1:-1], 0.0)
        point = np.minimum(le - lt, ge - gt)
        rep = np.concatenate([np.zeros((b, N, 1), dtype=bool), srt[:, :, 1:] == srt[:, :, :-1]], axis=2)
        point = np.where(rep, 0.0, point)
        pm = np.concatenate([interval, point], axis=2)
        pm = np.maximum(np.nan_to_num(pm, nan=0.0), 0.0)
        with np.errstate(all="ignore"):
            ybad = ~np.isfinite(lt).all(axis=(1, 2)) | ~np.isfinite(gt).all(axis=(1, 2))
        if ybad.any():
            bad |= ybad  # (in place: the caller's array)
            why.append(D.convolve_cdf_nonfinite(Y.fam if Y.fam != GAUSS else "gaussian"))
        pc = np.sum(pm * st, axis=2)
        qc_ = np.sum(pm * sf, axis=2)
        return pc, qc_, srt


def _halfline_mass(fam: str, prm: list[np.ndarray], bk: np.ndarray, kind: np.ndarray) -> np.ndarray:
    """Pr(Y in the half-line (bk, kind)) for each entry."""
    lt, le, gt, ge = _cdfs(fam, prm, bk)
    out = np.where(kind == _ALL, 1.0, 0.0)
    out = np.where(kind == _LT, lt, np.where(kind == _LE, le, out))
    out = np.where(kind == _GT, gt, np.where(kind == _GE, ge, out))
    return np.maximum(out, 0.0)  # type: ignore[no-any-return]


def _cells(fam: str, params: list[np.ndarray], k: int, ratio: float) -> tuple[np.ndarray, ...]:
    """A conditioned variable's cells for each parameter row: masses (lower bounds, summing to at most 1),
    value ranges [lo, hi] (closed supersets of each cell), the interior edges, and the rows whose cdfs are
    not finite. The Gaussian part's params are (mean, sd, absmean)."""
    b = params[0].shape[0]
    base = params[:2] if fam == GAUSS else params
    lo_s, hi_s = _support(fam, base)
    ql, qc = _levels(k, bool(np.any(np.isinf(lo_s))), bool(np.any(np.isinf(hi_s))), ratio)
    prm = [x[:, None] for x in base]
    with np.errstate(all="ignore"):
        edges = QUANTILES[fam](prm, ql[None, :], qc[None, :])  # (b, n+1)
    edges = np.where(np.isnan(edges), -np.inf, edges)
    edges = np.maximum.accumulate(edges, axis=1)
    edges = np.clip(edges, lo_s[:, None], hi_s[:, None])
    inner = edges[:, 1:-1]
    if _is_int(fam):  # edges at half-integers; one integer per cell where the bulk has few values
        inner = np.where(np.isfinite(inner), np.floor(inner) + 0.5, inner)
        first, last = inner[:, :1], inner[:, -1:]
        unit = first + np.arange(inner.shape[1], dtype=np.float64)[None, :]
        fits = np.isfinite(first) & np.isfinite(last) & (last - first < inner.shape[1]) & (first < 2.0 ** 52)
        inner = np.where(fits, unit, inner)
    with np.errstate(all="ignore"):
        lt, le, gt, ge = _cdfs(fam, prm, inner)
    lead = np.zeros((b, 1))
    le_e = np.concatenate([lead, le, lead + 1.0], axis=1)  # Pr(X <= e_j), with e_0 below, e_n above
    gt_e = np.concatenate([lead + 1.0, gt, lead], axis=1)
    upper = le_e[:, :-1] > 0.5
    mass = np.where(upper, gt_e[:, :-1] - gt_e[:, 1:], le_e[:, 1:] - le_e[:, :-1])
    mass = np.maximum(np.nan_to_num(mass, nan=0.0), 0.0)
    with np.errstate(all="ignore"):
        cb = ~np.isfinite(le).all(axis=1) | ~np.isfinite(gt).all(axis=1)
    lo = np.concatenate([lo_s[:, None], inner], axis=1)
    hi = np.concatenate([inner, hi_s[:, None]], axis=1)
    if _is_int(fam):
        lo = np.concatenate([lo_s[:, None], inner + 0.5], axis=1)
        hi = np.concatenate([inner - 0.5, hi_s[:, None]], axis=1)
        hi = np.maximum(hi, lo)  # an empty cell (mass 0): any range
    if fam == GAUSS:  # the sd's and mean's rounding moves each edge's probability a little
        m_, s_, am = params[0][:, None], params[1][:, None], params[2][:, None]
        with np.errstate(all="ignore"):
            gerr = 64 * EPS * (np.abs(inner) + np.abs(m_) + am) / s_
        gerr = np.where(s_ > 0, np.minimum(0.41 * gerr + 1e-13, 1.0), 0.0)
        mass = np.maximum(mass - 2 * np.concatenate([gerr, lead], axis=1), 0.0)
    return mass, lo, hi, inner, cb


def _term(x: np.ndarray, c: np.ndarray, gc: np.ndarray) -> np.ndarray:
    """c x + g |c x| (gc = g |c|, negative for the lower form) without 0 * inf: x (c + gc sign(x))."""
    f = c + gc * np.sign(x)
    return np.where(f == 0, 0.0, x * f)  # type: ignore[no-any-return]


_NONE, _ALL, _LT, _LE, _GT, _GE = range(6)


def _nudge(x: np.ndarray, up: bool) -> np.ndarray:
    """x moved outward by 8 eps relative (and past the smallest normal), in the given direction."""
    d = 8 * EPS * np.abs(x) + 1e-300
    return x + d if up else x - d


def _halflines(sT: np.ndarray, sF: np.ndarray, c: np.ndarray, g: np.ndarray, exact: np.ndarray,
               strict: np.ndarray) -> tuple[np.ndarray, ...]:
    """The half-lines of y where  c y + g|c y| < sT  (surely true) and  c y - g|c y| > sF  (surely
    false); on the exact path (g = 0) the comparison itself (<= or <, strict)."""
    shp = np.broadcast(sT, c).shape
    c = np.broadcast_to(c, shp)
    pos, neg = c > 0, c < 0
    uT = np.where(sT >= 0, sT / (1 + g), sT / (1 - g))
    uF = np.where(sF >= 0, sF / (1 - g), sF / (1 + g))
    cz = np.where(c == 0, 1.0, c)
    yT, yF = uT / cz, uF / cz
    # band path: strict half-lines, ends nudged inward
    bT = np.where(pos, _nudge(yT, False), _nudge(yT, True))
    kT = np.where(pos, _LT, _GT)
    bF = np.where(pos, _nudge(yF, True), _nudge(yF, False))
    kF = np.where(pos, _GT, _LT)
    # exact path: L <= t true where c y <= sT (lt: <); false where c y > sF (lt: >=)
    ekT = np.where(pos, np.where(strict, _LT, _LE), np.where(strict, _GT, _GE))
    ekF = np.where(pos, np.where(strict, _GE, _GT), np.where(strict, _LE, _LT))
    bT = np.where(exact, yT, bT)
    bF = np.where(exact, yF, bF)
    kT = np.where(exact, ekT, kT)
    kF = np.where(exact, ekF, kF)
    # c = 0: the atom does not depend on y
    z = ~pos & ~neg
    trueT = np.where(exact & ~strict, sT >= 0, sT > 0)
    trueF = np.where(exact & strict, sF <= 0, sF < 0)
    kT = np.where(z, np.where(trueT, _ALL, _NONE), kT)
    kF = np.where(z, np.where(trueF, _ALL, _NONE), kF)
    return _clean(bT, kT) + _clean(bF, kF)


def _clean(bk: np.ndarray, kind: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Infinite ends become all / none, NaN ends none; the ends of all / none read 0 (a harmless break)."""
    below = (kind == _LT) | (kind == _LE)
    above = (kind == _GT) | (kind == _GE)
    kind = np.where(np.isnan(bk) & (below | above), _NONE, kind)
    kind = np.where(below & (bk == np.inf), _ALL, kind)
    kind = np.where(below & (bk == -np.inf), _NONE, kind)
    kind = np.where(above & (bk == -np.inf), _ALL, kind)
    kind = np.where(above & (bk == np.inf), _NONE, kind)
    half = (kind >= _LT)
    return np.where(half, bk, 0.0), kind


def _member(bk: np.ndarray, kind: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Whether the points r lie in the half-lines (bk, kind)."""
    out = np.where(kind == _ALL, True, False)
    out = out | ((kind == _LT) & (r < bk)) | ((kind == _LE) & (r <= bk))
    out = out | ((kind == _GT) & (r > bk)) | ((kind == _GE) & (r >= bk))
    return out  # type: ignore[no-any-return]


# --- the builder -----------------------------------------------------------------------------------

_SIGN = {"le": (1.0, False), "lt": (1.0, True), "ge": (-1.0, False), "gt": (-1.0, True)}


def _opaque_rounding(ctx: Context, atom: int) -> tuple[tuple[int, ...], bool] | None:
    """For a comparison the plan left opaque: the mag nodes of the sides it compares (over every split of
    min/max/abs, a sound over-count) and whether the program computes it exactly (as the plan decides
    Atom.exact: exact forms, and int sides or +-1 coefficients with a zero offset); None when unclear."""
    plan = ctx.plan
    sym, ir = plan.sym, plan.ir
    a = plan.atoms[atom]
    n = ir.nodes[a.node]
    if len(n.args) != 2:
        return None
    mags: list[int] = []
    exact = True
    stack = list(n.args)
    seen = 0
    while stack:
        r = stack.pop()
        seen += 1
        if seen > 1000:
            return None
        if sym.levels[r] != RANDOM:
            continue
        if sym.ops[r] in ("abs", "min", "max"):
            exact = False  # a split comparison: its sides are not the node's arguments
            stack.extend(sym.args[r])
            continue
        f = plan.forms.get(r)
        if f is None:
            return None
        exact = exact and f.exact
        if f.mag >= 0:
            mags.append(f.mag)
    if exact:
        x, y = n.args
        ints = ir.nodes[x].type == "int" and ir.nodes[y].type == "int"

        def offset(r: int) -> int:
            f = plan.forms.get(r)
            return f.offset if sym.levels[r] == RANDOM and f is not None else r

        unit = all(sym.is_const(c, 1.0) or sym.is_const(c, -1.0) for _, c in a.lin)
        zero = sym.is_const(offset(x), 0.0) or sym.is_const(offset(y), 0.0)
        exact = ints or (unit and zero)
    return tuple(mags), exact


def build(ctx: Context, comp: Component) -> ComponentMethod | None:
    """The method for a component of affine comparisons of independent scalar draws (and a Gaussian part)
    where some comparison mixes several of them; None otherwise."""
    plan = ctx.plan
    ids = sorted(atom_set(comp.formula))
    if not ids or len(ids) > MAX_ATOMS:
        return None
    mixed = False
    bases = plan.bases
    gparts: list[tuple[tuple[int, int], ...]] = []
    for i in ids:
        a = plan.atoms[i]
        if a.op not in _SIGN and a.op not in ("eq", "ne") or not a.lin or a.threshold < 0:
            return None
        if a.kind == Kind.OPAQUE:
            if a.reason != D.atom_mixed_draws():
                return None
            mixed = True
        elif a.kind not in (Kind.GAUSS, Kind.OTHER):
            return None
        g = tuple((v, c) for v, c in a.lin if bases[v].family == "gaussian")
        if g:
            gparts.append(g)
        for v, _ in a.lin:
            fam = bases[v].family
            if fam != "gaussian" and (fam not in QUANTILES or BY_OP.get(fam) is None or BY_OP[fam].cdfs is None):
                return None
            if fam != "gaussian" and bases[v].block != v:
                return None
    if not mixed or tree_size(comp.formula, MAX_TREE)[0] > MAX_TREE:
        return None
    # the Gaussian part: one direction for every atom
    ref: tuple[tuple[int, int], ...] | None = None
    per_atom_lam: dict[int, int] = {}
    if gparts:
        if all(g == gparts[0] for g in gparts):
            ref = gparts[0]
            mode = "same"
        elif all(len(g) == 1 and g[0][0] == gparts[0][0][0] for g in gparts):
            ref = ((gparts[0][0][0], ONE),)
            mode = "one"
        else:
            return None
        for i in ids:
            g = tuple((v, c) for v, c in plan.atoms[i].lin if bases[v].family == "gaussian")
            per_atom_lam[i] = -2 if not g else (ONE if mode == "same" else g[0][1])
    gauss = None
    if ref is not None:
        vs = [v for v, _ in ref]
        pairs = [(i, j, cov_node(plan, vi, vj)) for i, vi in enumerate(vs) for j, vj in enumerate(vs)
                 if bases[vi].block == bases[vj].block]
        if len(pairs) > MAX_GAUSS_PAIRS:
            return None
        cn = np.array([c for _, c in ref], dtype=np.int64)
        mn = np.array([bases[v].mean for v in vs], dtype=np.int64)
        vn = np.array([cov_node(plan, v, v) for v in vs], dtype=np.int64)
        ii = np.array([p[0] for p in pairs], dtype=np.int64)
        jj = np.array([p[1] for p in pairs], dtype=np.int64)
        cc = np.array([p[2] for p in pairs], dtype=np.int64)
        gauss = (cn, mn, vn, ii, jj, cc)
    infos: dict[object, _AtomInfo] = {}
    eqs: dict[int, str] = {}
    order: list[object] = []
    nvars: list[int] = []
    for i in ids:
        a = plan.atoms[i]
        if a.kind == Kind.OPAQUE:
            r = _opaque_rounding(ctx, i)
            if r is None:
                return None
            mags, exact = r
        else:
            mags, exact = ((a.mag,) if a.mag >= 0 else ()), a.exact
        coef = {v: c for v, c in a.lin if bases[v].family != "gaussian"}
        for v in coef:
            if v not in nvars:
                nvars.append(v)
        line = plan.ir.nodes[a.node].span.line
        halves: list[tuple[object, float, bool]] = [(i, *_SIGN[a.op])] if a.op in _SIGN else \
            [((i, 0), 1.0, False), ((i, 1), -1.0, False)]
        if a.op in ("eq", "ne"):
            eqs[i] = a.op
        for key, sign, strict in halves:
            infos[key] = _AtomInfo(coef, per_atom_lam.get(i, -2), a.threshold, sign, strict, mags, exact,
                                   len(a.lin), line)
            order.append(key)
    nvars.sort()
    # closed forms: Exponential / Gamma variables entering exactly the same atoms
    by_pattern: dict[tuple[int, ...], list[int]] = {}
    for v in nvars:
        if bases[v].family in ("exponential", "gamma"):
            pat = tuple(i for i in ids if v in dict(plan.atoms[i].lin))
            by_pattern.setdefault(pat, []).append(v)
    groups: list[_Group] = []
    for vs in by_pattern.values():
        if len(vs) < 2:
            continue
        whole = len(groups)
        groups.append(_Group(tuple(vs)))
        by_rate: dict[int, list[int]] = {}
        for v in vs:
            by_rate.setdefault(bases[v].args[-1], []).append(v)
        if len(by_rate) > 1:
            groups.extend(_Group(tuple(part), whole) for part in by_rate.values() if len(part) > 1)
    n_min = len(nvars) - sum(len(g.vars) - 1 for g in groups if g.parent < 0) + (1 if gauss is not None else 0)
    if n_min > MAX_VARS:
        return None
    m0 = n_min - 1  # conditioned variables at best; level 0 must fit the work limit
    k0 = max(2, int(round((CELLS0 * (4.0 if m0 > 1 else 1.0)) ** (1.0 / m0)))) if m0 else 1
    ncell = (k0 + 2 * _ntail(k0, TAIL_RATIO if m0 <= 1 else TAIL_RATIO_MANY)) ** m0 if m0 else 1
    nc = len(order)
    if ncell * ((2 * nc + 2 * tree_size(comp.formula, MAX_TREE)[0]) * (4 * nc + 1) + 4 * nc) > MAX_ELEMS:
        return None
    line = plan.ir.nodes[comp.nodes[0]].span.line if comp.nodes else 0
    return ConvolveMethod(bases, comp.formula, infos, order, nvars, groups, gauss, line, eqs=eqs)

