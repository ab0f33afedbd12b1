"""Branch and bound over cells of a few continuous draws: a component with non-affine atoms in, (p_lo, q_lo) out.

Takes a component with at least one OPAQUE atom (a product of draws, abs, sqrt, sin/cos of an uncertain
heading, atan2, exp, min/max, a squared distance to an uncertain centre...) whose atoms depend on 1 to
MAX_DIMS continuous dimensions (except exactly two Gaussian ones, which ``grid`` bounds as tightly in
less time): scalar Gaussians, the components of Gaussian vectors, Beta, Gamma and Exponential draws.
Each dimension has its own coordinate t: a Gaussian block (a scalar Gaussian, or all read components of
one vector draw) is whitened, its value is X = mu + A z with z ~ N(0, I) and A = diag(sd)
chol(correlation), and t = z; any other family's coordinate is its value. A cell is a box of half-open
sides (a, b] in these coordinates; its mass is a product of 1-D probabilities (normal cdf differences,
the family's ``cdfs``), since the coordinates are independent. The program holds the double R a draw U
rounds to: for U in (a, b] with a, b doubles, R lies in [a, b] (monotone rounding; a Gamma draw below
2^-1075 is 0.0, inside [0, b]), which is the enclosure used, and the cdfs are exact at tiny arguments. On each cell every IR node between the
draws and the atoms is bounded by interval arithmetic in topological order (affine nodes from their
affine form over the box, the others by ``operators.interval``), and each atom, then the formula
(three-valued), is surely true, surely false or undecided there. Rounds split the undecided cells of
largest mass at probability midpoints: in one dimension into up to MAX_PIECES pieces; in several into
two, along the side whose collapse to its midpoint narrows the comparisons' intervals most. A level is a
work budget of about BASE_WORK * 4^level cells per row. Which cells are split, and when a row stops, are
heuristics that do not bear on soundness: a cell whose pieces were all left undecided has its priority
cut (in one dimension it is given up); a cell where a compared value may be NaN or unbounded goes later;
when every row of a call stopped that way, ``levels`` shrinks for the rest of the query. The space
beyond +-ZMAX standard deviations of a Gaussian, and beyond the value whose survival probability is
1e-300 for Gamma/Exponential, is in no cell: its mass is never counted.

Soundness. The cells are disjoint (half-open sides, every split point clipped into its side), so the
mass of the cells where the formula is surely true is at most Pr(formula) (likewise false). (1) Masses:
each 1-D probability is computed as a cdf difference on the side of the smaller tail and lowered by
REL_CDF (1e-14 Gaussian, 1e-10 other families: assumed accuracies of scipy's ndtr and incomplete
beta/gamma functions) times the sum of the two cdf values plus 1e-300; the
product of d of them is lowered by 4 d eps; the sum of n cell masses by (n + 4) eps relative; and
SLACK is subtracted from each total. (2) Values: a draw's value over a side is enclosed exactly (the
whitening is monotone); an affine node offset + sum c_v X_v over the box is centre +- sum |w_k| (b_k -
a_k)/2, widened by gam (|offset| + mag + sum |c_v| |mu_v| + |centre| + sum |w_k| max|t_k| + big
max|X|), gam = 64 eps (terms + 4) (the program's own rounding on the way: Affine.mag and Affine.big, as
in ``convolve``); a node linear in other evaluated nodes (add, sub, neg, scaling by a known value) is
offset + sum c_j [term j], widened by adet + abig max|term j| (accumulated per operation as 4 eps times
the magnitudes it passes through: the program rounds each operation once, and so do we) and by (terms +
2) 4 eps times its magnitude; every other node's interval (``operators.interval``, the real range over
the argument intervals) is widened by 32 eps relative plus 1e-321 absolute (subnormal rounding), which
covers both the program's rounding of the op (a few ulps, libm included) and ours; abs, neg, min, max,
floor and ceil are exact and not widened. A value is trusted only where its interval and all its
arguments' are finite (so a NaN- or inf-producing operation anywhere leaves the cell undecided); a
comparison is decided by comparing interval endpoints directly (no subtraction to round). (3) The
whitening of a Gaussian vector uses a computed Cholesky factor L of the correlation R; the cells then
measure N(0, L L^T) instead of N(0, R); their total variation distance is at most 1.5 ||L^-1 R L^-T -
I||_F (Devroye, Mehrabian and Reddad 2018), computed with an allowance for its own rounding and
subtracted from both bounds (a row where it exceeds MAX_TV is not bounded: (0, 0) with a note). Hence
p_lo <= Pr(true) and q_lo <= Pr(false) for every row.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import special

from .. import diagnostics as D
from ..distributions import DRAW_OPS, FAMILIES
from ..ir.program import RANDOM, Node
from ..operators import OPERATORS
from ..operators import interval as op_interval
from .covariance import cov_node
from .formula import COMPARE_OPS, SLACK, And, AtomRef, DetRef, Formula, Kind, Not, atom_set, det_set, nnf, tree_size
from .grid import grid_vars
from .methods import Bounds, Component, Context
from .plan import Plan

MAX_DIMS = 4  # continuous dimensions a component may depend on
BATCH_NOTE_WIDTH = 1e-3  # a batch whose rows stay wider than this says that rows are refined together
MAX_LIN_TERMS = 200_000  # terms of the linear nodes' forms over materialised nodes, in all
MAX_CONE = 20_000  # IR nodes between the draws and the atoms this method evaluates per cell
MAX_TREE = 200_000  # formula nodes (as a tree) of a component this method looks into
BASE_WORK = 512  # cells evaluated per row at level 0
GROWTH = 4  # each level evaluates about this many times the cells of the one before
LEVELS = 7  # level 6: about 2M cells per row
MAX_ROUND_CELLS = 65_536  # cells evaluated in one numpy pass (memory: a few arrays of this length per live node)
MAX_POOL_CELLS = 2_500_000  # undecided cells held at once over the rows of one chunk
INIT_CELLS = {1: 128, 2: 16, 3: 6, 4: 4}  # initial equal-probability cells per dimension, by dimension count
ZMAX = 40.0  # Gaussian coordinates beyond +-ZMAX are in no cell (mass < 1e-300, never counted)
TAIL = 8.0  # the first cut of a Gaussian coordinate: (-ZMAX, -TAIL], equal-probability cells, (TAIL, ZMAX]
TOP_SF = 1e-300  # Gamma/Exponential values beyond the one with this survival probability are in no cell
EPS = 2.0**-53
REL_OP = 32 * EPS  # widening of every interval-arithmetic result, relative ...
ABS_OP = 1e-321  # ... and absolute (underflow: a subnormal result rounds by at most 2^-1075 = 2.5e-324)
REL_CDF = {"gaussian": 1e-14}  # relative accuracy assumed of a cdf value (others: REL_CDF_OTHER)
REL_CDF_OTHER = 1e-10
MAX_TV = 1e-6  # a Gaussian vector whose whitening is further than this (total variation) is not bounded
DONE_MASS = 1e-6  # a row whose undecided mass is below this (times 10^-level) stops splitting
STALL_ROUNDS = 3  # ... and one whose last rounds decided less than STALL_GAIN of its undecided mass
STALL_GAIN = 1e-3  # (a region no refinement decides: where a value may be NaN, say)
PENALTY = 0.125  # the priority of the pieces of a cell none of which was decided is cut by this
PENALTY_1D = 1 / 4096  # (in one dimension, where a boundary cell's pieces are almost always decided)
NAN_FACTOR = 1 / 8  # ... and that of a cell where some compared value may be NaN or unbounded, by this
MAX_ROUNDS = 48  # rounds of splitting per call, at most
UNDECIDED = 1e-9  # a row whose bounds decide less than this gets the note saying why
PICK_FRACTION = 1e-4  # a round splits only cells of priority at least this times the row's highest
MAX_PIECES = 64  # a cell of one dimension is cut into at most this many pieces at once (of more: in two)
EXACT_OPS = ("abs", "neg", "min", "max", "floor", "ceil")  # their results are exact: no widening
FAMILY_OPS = ("gaussian", "beta", "gamma", "exponential")


@dataclass(frozen=True)
class Leaf:
    """An affine node evaluated over the box: offset + sum coef * X[dim]."""

    ref: int
    offset: int
    mag: int  # -1: none
    big: int  # -1: 1
    coefs: tuple[int, ...]  # det coefficient nodes
    dims: tuple[int, ...]  # the dimension of each coefficient's variable
    gam: float


@dataclass(frozen=True)
class GBlock:
    """A Gaussian block: its dimensions, mean nodes and covariance nodes."""

    dims: tuple[int, ...]
    means: tuple[int, ...]
    cov: tuple[tuple[int, ...], ...]
    line: int


@dataclass(frozen=True)
class ODim:
    """A dimension of another family: its value is the coordinate."""

    dim: int
    family: str
    args: tuple[int, ...]
    line: int


@dataclass
class Branch:
    """Branch and bound over cells of a component's draws (see the module docstring)."""

    plan: Plan
    formula: Formula  # in negation normal form
    d: int
    gblocks: list[GBlock]
    odims: list[ODim]
    leaves: list[Leaf]
    steps: list[tuple[int, int]]  # (kind, ref): 0 = leaf index, 1 = op node, in topological order
    free_after: list[list[int]]  # per step, the refs no longer needed after it
    atoms: list[int]  # atom ids of the formula
    atom_step: dict[int, int]  # atom id -> the step after which its arguments are known
    det_nodes: np.ndarray  # the det nodes read per cell (DetRefs, det arguments of ops and comparisons)
    lin_nodes: list[int]  # nodes linear in materialised nodes (add, sub, neg, scaling), in topological order
    lin_terms: dict[int, tuple[int, ...]]  # each one's terms: the materialised nodes it combines
    name: str = "branch"
    levels: int = LEVELS

    def __post_init__(self) -> None:
        self.det_col = {int(r): j for j, r in enumerate(self.det_nodes)}
        self.atoms_after: dict[int, list[int]] = {}
        for a, st in self.atom_step.items():
            self.atoms_after.setdefault(st, []).append(a)

    def bounds(self, vals: np.ndarray, notes: set[str], level: int) -> Bounds:
        """Lower bounds on Pr(component true) and Pr(component false), one per row of vals."""
        B = vals.shape[0]
        if level == 0:
            self.levels = LEVELS  # a new query: every level may help again
        p, q = np.zeros(B), np.zeros(B)
        work = BASE_WORK * GROWTH ** min(level, self.levels - 1)
        step = max(1, MAX_POOL_CELLS // work)
        stats = _Stats(set(), set(), set())
        for s in range(0, B, step):
            p[s:s + step], q[s:s + step] = self._chunk(vals[s:s + step], notes, work, stats, level)
        if stats.undecided_rows:
            notes.add(self._why_undecided(stats))
        if B > 1 and np.any(1.0 - p - q > BATCH_NOTE_WIDTH):  # (see D.branch_batch_shared)
            notes.add(D.branch_batch_shared())
        return p, q

    # --- per row: the draws' parameters --------------------------------------------------------

    def _setup(self, vals: np.ndarray, notes: set[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per row: the dims' means M (B, d), the map G (B, d, d) with X = M + G t, the total variation
        allowance (B,), and which rows are usable."""
        B, d = vals.shape[0], self.d
        M = np.zeros((B, d))
        G = np.zeros((B, d, d))
        tv = np.zeros(B)
        ok = np.ones(B, dtype=bool)
        with np.errstate(all="ignore"):
            for blk in self.gblocks:
                ix = list(blk.dims)
                m = len(ix)
                mu = vals[:, list(blk.means)]
                S = vals[:, np.array(blk.cov, dtype=np.int64)]  # (B, m, m)
                bad = ~(np.all(np.isfinite(mu), axis=1) & np.all(np.isfinite(S), axis=(1, 2)))
                S = np.where(bad[:, None, None], np.eye(m), S)
                dg = np.diagonal(S, axis1=1, axis2=2)
                neg = np.any(dg < 0, axis=1)
                sd = np.sqrt(np.maximum(dg, 0.0))
                live = sd > 0
                ll = live[:, :, None] & live[:, None, :]
                sds = np.where(live, sd, 1.0)
                R = np.where(ll, S / sds[:, :, None] / sds[:, None, :], 0.0)
                eye = np.broadcast_to(np.eye(m), R.shape)
                R = np.where(ll, R, eye)  # a point-mass component: an independent dummy coordinate
                off = ~ll & (S != 0) & ~eye.astype(bool)
                R = (R + np.swapaxes(R, 1, 2)) / 2
                why = np.where(bad, 1, np.where(neg, 2, np.where(np.any(off, axis=(1, 2)), 3, 0)))
                if m == 1:
                    L = np.ones((B, 1, 1))
                    t = np.zeros(B)
                else:
                    L, t, sing = _whiten(R)
                    why = np.where((why == 0) & sing, 3, why)
                for r in np.flatnonzero(why):
                    text = (D.bound_gaussian_nonfinite(), D.bound_variance_negative(), D.bound_not_psd())[why[r] - 1]
                    notes.add(D.bound_widened_at(blk.line, text))
                ok &= why == 0
                tv += t
                M[:, ix] = np.where(bad[:, None], 0.0, mu)
                G[:, np.array(ix)[:, None], np.array(ix)[None, :]] = sd[:, :, None] * L
            for od in self.odims:
                fam = FAMILIES_BY_OP[od.family]
                args = [vals[:, a] for a in od.args]
                bad, first = fam.invalid(args)
                bad = np.asarray(bad, dtype=bool) | ~np.all(np.isfinite(np.stack(args)), axis=0)
                if bad.any():
                    notes.add(D.bound_widened_at(od.line, first or D.bound_gaussian_nonfinite()))
                ok &= ~bad
                G[:, od.dim, od.dim] = 1.0
        big_tv = tv > MAX_TV
        if big_tv.any():
            notes.add(D.branch_whitening_loose(self.gblocks[0].line if self.gblocks else 0))
        ok &= ~big_tv & np.all(np.isfinite(G), axis=(1, 2)) & np.all(np.isfinite(M), axis=1)
        return M, np.where(ok[:, None, None], G, 0.0), tv, ok

    def _initial(self, vals: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The first cells of every row: lo, hi (d, N) and row (N,)."""
        B, d = vals.shape[0], self.d
        n = INIT_CELLS[d]
        sides: list[tuple[np.ndarray, np.ndarray]] = []  # per dim: (B, c) lo and hi
        gdims = {k for blk in self.gblocks for k in blk.dims}
        ez = special.ndtri(np.linspace(special.ndtr(-TAIL), special.ndtr(TAIL), n + 1))
        ez[0], ez[-1] = -TAIL, TAIL
        ez = np.concatenate([[-ZMAX], ez, [ZMAX]])
        odim = {od.dim: od for od in self.odims}
        for k in range(d):
            if k in gdims:
                e = np.broadcast_to(ez, (B, len(ez)))
            else:
                od = odim[k]
                args = [vals[:, a][:, None] for a in od.args]
                top = _top(od.family, args)
                pr = np.linspace(0.0, 1.0, n + 1)[None, 1:-1]
                with np.errstate(all="ignore"):
                    inner = _quantile(od.family, args, pr)
                e = np.concatenate([np.zeros((B, 1)), inner, top], axis=1)
                e = np.where(np.isfinite(e), e, top)
                e = np.minimum(np.maximum.accumulate(e, axis=1), top)
            sides.append((e[:, :-1], e[:, 1:]))
        counts = [s[0].shape[1] for s in sides]
        idx = np.indices(counts).reshape(d, -1)  # (d, C)
        C = idx.shape[1]
        row = np.repeat(np.arange(B), C)
        lo = np.stack([sides[k][0][:, idx[k]].reshape(-1) for k in range(d)])
        hi = np.stack([sides[k][1][:, idx[k]].reshape(-1) for k in range(d)])
        return lo, hi, row

    # --- the rounds ------------------------------------------------------------------------------

    def _chunk(self, vals: np.ndarray, notes: set[str], work: int, stats: _Stats, level: int) -> Bounds:
        B = vals.shape[0]
        M, G, tv, good = self._setup(vals, notes)
        lin = self._leaf_tables(vals, M, G)
        pforms = self._pforms(vals)
        dets = vals[:, self.det_nodes]
        args = self._family_args(vals)
        lo, hi, row = self._initial(vals)
        keep = good[row]
        lo, hi, row = lo[:, keep], hi[:, keep], row[keep]
        m1 = self._side_mass(lo, hi, row, args)
        p_sum, q_sum, n_sum = np.zeros(B), np.zeros(B), np.zeros(B)
        done = np.zeros(B, dtype=np.int64)
        gains: list[np.ndarray] = []
        pool: tuple[np.ndarray, ...] | None = None
        pen = np.ones(lo.shape[1])  # a cell's priority is its mass times this penalty
        r = 0
        stop_mass = DONE_MASS * 10.0 ** -level
        while True:
            t, f, okc = self._evaluate(lo, hi, row, M, G, lin, dets, pforms, stats)
            dec = t | f
            mass = np.prod(m1, axis=0) * (1.0 - 4 * self.d * EPS)
            gain_t, gain_f = np.bincount(row[t], mass[t], B), np.bincount(row[f], mass[f], B)
            p_sum += gain_t
            q_sum += gain_f
            gains.append(gain_t + gain_f)
            n_sum += np.bincount(row[dec], None, B)
            done += np.bincount(row, None, B).astype(np.int64)
            if r:  # pieces of a cell none of which was decided: that region is put back (a NaN region, say)
                sib = np.repeat(dec.reshape(-1, r).any(axis=1), r)
                pen = np.where(sib, pen, pen * (PENALTY_1D if self.d == 1 else PENALTY))
            und = ~dec
            new = (lo[:, und], hi[:, und], row[und], m1[:, und], mass[und], pen[und], okc[und])
            pool = new if pool is None else tuple(np.concatenate([a, b], axis=-1) for a, b in zip(pool, new))
            plo, phi, prow, pm1, pmass, ppen, pok = pool
            left = np.bincount(prow, pmass, B)
            n_und = np.bincount(prow, None, B).astype(np.int64)
            # a row stops when its work is spent, its undecided mass is small, or splitting stopped deciding
            stalled = np.sum(gains[-STALL_ROUNDS:], axis=0) < np.minimum(STALL_GAIN * left, stop_mass) \
                if len(gains) > STALL_ROUNDS \
                else np.zeros(B, dtype=bool)
            if self.d == 1:  # the mass of cells not yet given up on (a region never decided gets a penalty)
                live = np.bincount(prow, np.where(ppen == 1.0, pmass, 0.0), B)
                active = (done < work) & (live > stop_mass) & (n_und > 0)
                stalled = live <= 0
            else:
                active = (done < work) & (left > stop_mass) & ~stalled & (n_und > 0)
            if not active.any() or len(gains) > MAX_ROUNDS:  # (rounds: below the rounding band, cells stay open)
                futile = bool(np.all(stalled | ~good))
                break
            # this round: at most as many new cells as so far (adaptive), within the level's work
            avail = np.minimum(work - done, np.maximum(done, BASE_WORK))
            pri = pmass * ppen * np.where(pok, 1.0, NAN_FACTOR)  # a value may be NaN or unbounded: later
            top = np.zeros(B)
            np.maximum.at(top, prow, pri)
            eligible = pri >= PICK_FRACTION * top[prow]  # not the cells whose splits keep deciding nothing
            if self.d == 1:
                eligible &= ppen == 1.0
            n_elig = np.bincount(prow[eligible], None, B).astype(np.int64)
            pri = np.where(eligible, pri, -1.0)
            per = MAX_PIECES if self.d == 1 else 2  # one dimension: few cells, many pieces each
            n_pick = np.where(active, np.clip(avail // per, 1, np.maximum(n_elig, 1)), 0)
            r = int(np.clip(np.min((avail // np.maximum(n_pick, 1))[active]), 2, MAX_PIECES if self.d == 1 else 2))
            n_pick = np.minimum(n_pick, max(1, MAX_ROUND_CELLS * 4 // r))
            pick = _top_per_row(prow, pri, n_pick, B)
            rest = np.ones(len(prow), dtype=bool)
            rest[pick] = False
            pool = (plo[:, rest], phi[:, rest], prow[rest], pm1[:, rest], pmass[rest], ppen[rest], pok[rest])
            axis = self._axes(plo[:, pick], phi[:, pick], prow[pick], pm1[:, pick], M, G, lin, dets, pforms)
            lo, hi, row, m1 = self._split(plo[:, pick], phi[:, pick], prow[pick], pm1[:, pick], args, r, axis)
            pen = np.repeat(ppen[pick], r)
        if futile and level + 1 < self.levels:
            self.levels = level + 1  # every row stalled: finer levels would not narrow it (reset at level 0)
        shrink = 1.0 - (n_sum + 4) * EPS
        with np.errstate(all="ignore"):
            p = np.where(good, np.maximum(p_sum * shrink - SLACK - tv, 0.0), 0.0)
            q = np.where(good, np.maximum(q_sum * shrink - SLACK - tv, 0.0), 0.0)
        bad = ~(np.isfinite(p) & np.isfinite(q))
        if np.any(good & ~bad & (p + q < UNDECIDED)):
            stats.undecided_rows = True
        return np.where(bad, 0.0, np.minimum(p, 1.0)), np.where(bad, 0.0, np.minimum(q, 1.0))

    def _family_args(self, vals: np.ndarray) -> dict[int, list[np.ndarray]]:
        return {od.dim: [vals[:, a] for a in od.args] for od in self.odims}

    def _side_mass(self, lo: np.ndarray, hi: np.ndarray, row: np.ndarray,
                   args: dict[int, list[np.ndarray]]) -> np.ndarray:
        """Lower bounds on each side's 1-D probability, (d, N)."""
        out = np.empty_like(lo)
        for k in range(self.d):
            fam = "gaussian" if k not in args else self._family_of(k)
            out[k] = _mass_1d(fam, [a[row] for a in args.get(k, [])], lo[k], hi[k])
        return out

    def _family_of(self, k: int) -> str:
        return next(od.family for od in self.odims if od.dim == k)

    def _split(self, lo: np.ndarray, hi: np.ndarray, row: np.ndarray, m1: np.ndarray,
               args: dict[int, list[np.ndarray]], r: int,
               axis: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Each cell cut into r pieces of (about) equal probability along its side of largest 1-D probability.
        The cut points are made non-decreasing and clipped into the side, so the pieces partition it."""
        n = lo.shape[1]
        k = axis
        cols = np.arange(n)
        a, b = lo[k, cols], hi[k, cols]
        frac = np.arange(1, r) / r
        e = np.empty((n, r + 1))
        e[:, 0], e[:, -1] = a, b
        for j in range(self.d):
            sel = k == j
            if not sel.any():
                continue
            fam = "gaussian" if j not in args else self._family_of(j)
            e[sel, 1:-1] = _cuts(fam, [x[row[sel]] for x in args.get(j, [])], a[sel], b[sel], frac)
        inner = e[:, 1:-1]
        bad = ~np.isfinite(inner)
        inner[bad] = (a[:, None] + (b - a)[:, None] * frac[None, :])[bad]
        e = np.minimum(np.maximum.accumulate(np.clip(e, a[:, None], b[:, None]), axis=1), b[:, None])
        lo2 = np.repeat(lo, r, axis=1)
        hi2 = np.repeat(hi, r, axis=1)
        k2 = np.repeat(k, r)
        c2 = np.arange(n * r)
        lo2[k2, c2] = e[:, :-1].reshape(-1)
        hi2[k2, c2] = e[:, 1:].reshape(-1)
        row2 = np.repeat(row, r)
        m2 = np.repeat(m1, r, axis=1)
        for j in range(self.d):
            sel = np.flatnonzero(k2 == j)
            if len(sel):
                fam = "gaussian" if j not in args else self._family_of(j)
                m2[j, sel] = _mass_1d(fam, [x[row2[sel]] for x in args.get(j, [])], lo2[j, sel], hi2[j, sel])
        return lo2, hi2, row2, m2

    def _axes(self, lo: np.ndarray, hi: np.ndarray, row: np.ndarray, m1: np.ndarray, M: np.ndarray, G: np.ndarray,
              lin: list[tuple[np.ndarray, ...]], dets: np.ndarray, pforms: dict[int, _PForm]) -> np.ndarray:
        """Per cell, the side to cut: the one whose collapse to its midpoint narrows the comparisons' intervals
        most (in several dimensions, for few enough cells), else the side of largest 1-D probability. Only a
        heuristic: any choice is sound."""
        k = np.argmax(m1, axis=0)
        n = lo.shape[1]
        if self.d == 1 or n * (self.d + 1) > MAX_ROUND_CELLS or n == 0:
            return k
        boxes_lo = [lo] + [lo.copy() for _ in range(self.d)]
        boxes_hi = [hi] + [hi.copy() for _ in range(self.d)]
        for j in range(self.d):
            mid = (lo[j] + hi[j]) / 2
            boxes_lo[j + 1][j] = mid
            boxes_hi[j + 1][j] = mid
        w: list[np.ndarray] = []
        self._evaluate_part(np.concatenate(boxes_lo, axis=1), np.concatenate(boxes_hi, axis=1),
                            np.tile(row, self.d + 1), M, G, lin, dets, pforms, _Stats(set(), set(), set()), w)
        if not w:
            return k
        with np.errstate(all="ignore"):
            W = np.stack(w).reshape(len(w), self.d + 1, n)  # (atoms, 1 + d, cells)
            ratio = np.where(np.isfinite(W[:, 1:]) & (W[:, :1] > 0) & np.isfinite(W[:, :1]), W[:, 1:] / W[:, :1], 1.0)
            score = np.sum(ratio, axis=0)  # (d, cells): lower is better
        best = np.argmin(score, axis=0)
        flat = np.all(score == score[:1], axis=0)  # no information: fall back to the probability
        return np.where(flat, k, best)

    # --- interval evaluation -----------------------------------------------------------------------

    def _pforms(self, vals: np.ndarray) -> dict[int, _PForm]:
        """Per row, each linear node as offset + sum c_j (term j), with the program's rounding on the way
        bounded by adet + abig max_j |term j| (see the module docstring)."""
        B = vals.shape[0]
        levels = self.plan.sym.levels
        nodes = self.plan.ir.nodes
        e = 4 * EPS
        zero = np.zeros(B)
        tab: dict[int, tuple[np.ndarray, dict[int, np.ndarray], np.ndarray, np.ndarray]] = {}
        out: dict[int, _PForm] = {}

        def form(x: int) -> tuple[np.ndarray, dict[int, np.ndarray], np.ndarray, np.ndarray]:
            if levels[x] != RANDOM:
                return vals[:, x], {}, zero, zero
            got = tab.get(x)
            return got if got is not None else (zero, {x: np.ones(B)}, zero, zero)

        def total(c: dict[int, np.ndarray]) -> np.ndarray:
            return sum((np.abs(v) for v in c.values()), zero)

        with np.errstate(all="ignore"):
            for r in self.lin_nodes:
                n = nodes[r]
                if n.op in ("add", "sub"):
                    (oa, ca, da, ba), (ob, cb, db, bb) = form(n.args[0]), form(n.args[1])
                    sign = 1.0 if n.op == "add" else -1.0
                    c = dict(ca)
                    for t, v in cb.items():
                        c[t] = c[t] + sign * v if t in c else sign * v
                    f = (oa + sign * ob, c, da + db + e * (np.abs(oa) + np.abs(ob)), ba + bb + e * (total(ca) + total(cb)))
                elif n.op == "neg":
                    oa, ca, da, ba = form(n.args[0])
                    f = (-oa, {t: -v for t, v in ca.items()}, da, ba)
                else:
                    x, y = n.args
                    if n.op == "div":
                        k, a = 1.0 / vals[:, y], x
                    else:
                        k, a = (vals[:, x], y) if levels[x] != RANDOM else (vals[:, y], x)
                    oa, ca, da, ba = form(a)
                    ak = np.abs(k)
                    f = (k * oa, {t: k * v for t, v in ca.items()}, ak * (da + e * np.abs(oa)) * (1 + e),
                         ak * (ba + e * total(ca)) * (1 + e))
                tab[r] = f
                terms = self.lin_terms.get(r)
                if terms is not None:
                    off, c, ad, ab = f
                    cs = np.stack([c.get(t, zero) for t in terms], axis=1) if terms else np.zeros((B, 0))
                    out[r] = _PForm(off, cs, ad, ab)
        return out

    def _leaf_tables(self, vals: np.ndarray, M: np.ndarray, G: np.ndarray) -> list[tuple[np.ndarray, ...]]:
        """Per leaf, per row: the coordinate weights w (B, d), the centre C, the magnitude E0 and big."""
        out: list[tuple[np.ndarray, ...]] = []
        B = vals.shape[0]
        with np.errstate(all="ignore"):
            for lf in self.leaves:
                c = np.zeros((B, self.d))
                for node, k in zip(lf.coefs, lf.dims):
                    c[:, k] += vals[:, node]
                off = vals[:, lf.offset]
                w = np.einsum("bi,bik->bk", c, G)
                C = off + np.sum(c * M, axis=1)
                mag = np.abs(vals[:, lf.mag]) if lf.mag >= 0 else 0.0
                e0 = np.abs(off) + mag + np.sum(np.abs(c) * np.abs(M), axis=1) + np.abs(C)
                big = np.abs(vals[:, lf.big]) if lf.big >= 0 else np.ones(B)
                out.append((w, C, lf.gam * e0, lf.gam * big, np.full(B, lf.gam)))
        return out

    def _evaluate(self, lo: np.ndarray, hi: np.ndarray, row: np.ndarray, M: np.ndarray, G: np.ndarray,
                  lin: list[tuple[np.ndarray, ...]], dets: np.ndarray, pforms: dict[int, _PForm],
                  stats: _Stats) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(surely true, surely false, every comparison's sides finite) on each cell, in chunks."""
        N = lo.shape[1]
        ts, fs, oks = np.zeros(N, dtype=bool), np.zeros(N, dtype=bool), np.zeros(N, dtype=bool)
        for s in range(0, N, MAX_ROUND_CELLS):
            e = slice(s, s + MAX_ROUND_CELLS)
            ts[e], fs[e], oks[e] = self._evaluate_part(lo[:, e], hi[:, e], row[e], M, G, lin, dets, pforms, stats)
        return ts, fs, oks

    def _evaluate_part(self, lo: np.ndarray, hi: np.ndarray, row: np.ndarray, M: np.ndarray, G: np.ndarray,
                       lin: list[tuple[np.ndarray, ...]], dets: np.ndarray, pforms: dict[int, _PForm],
                       stats: _Stats, widths: list[np.ndarray] | None = None) -> tuple[np.ndarray, ...]:
        N = lo.shape[1]
        shape = (N,)
        det_col = self.det_col
        one = dets.shape[0] == 1  # one row: per-row values are scalars (no gathering per cell)

        def per(a: np.ndarray) -> np.ndarray:  # (B, ...) -> per cell (N, ...), or (...) for one row
            return a[0] if one else a[row]  # type: ignore[no-any-return]

        V = per(dets)
        tmax = np.maximum(np.abs(lo), np.abs(hi))  # (d, N)
        with np.errstate(all="ignore"):
            if one:
                xmax = np.max(np.abs(M[0])[:, None] + np.abs(G[0]) @ tmax, axis=0)
            else:
                xmax = np.max(np.abs(M[row]) + np.einsum("nik,kn->ni", np.abs(G[row]), tmax), axis=1)
        vals_iv: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        truth: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        nodes = self.plan.ir.nodes
        levels = self.plan.sym.levels
        okall = np.ones(shape, dtype=bool)

        def get(ref: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            if levels[ref] != RANDOM:
                v = V[..., det_col[ref]]
                return v, v, np.isfinite(v)
            return vals_iv[ref]

        with np.errstate(all="ignore"):
            for a in self.atoms_after.get(-1, []):
                truth[a] = self._atom_truth(a, get, stats, okall)
            for i, (kind, ref) in enumerate(self.steps):
                if kind == 0:
                    w, C, e0, gb = (per(x) for x in lin[ref][:4])
                    lf = self.leaves[ref]
                    wt = w[:, None] if one else w.T
                    wl, wh = wt * lo, wt * hi  # (d, N)
                    xl = C + np.sum(np.minimum(wl, wh), axis=0)
                    xh = C + np.sum(np.maximum(wl, wh), axis=0)
                    err = e0 + lf.gam * np.sum(np.abs(wt) * tmax, axis=0) + gb * xmax + ABS_OP
                    vals_iv[lf.ref] = (xl - err, xh + err, np.isfinite(xl - err) & np.isfinite(xh + err))
                elif kind == 1:
                    n = nodes[ref]
                    parts = [get(r) for r in n.args]
                    xl, xh = op_interval(n.op, [(np.broadcast_to(p[0], shape), np.broadcast_to(p[1], shape))
                                                for p in parts], n.args, shape)
                    if n.op not in EXACT_OPS:
                        xl = xl - REL_OP * np.abs(xl) - ABS_OP
                        xh = xh + REL_OP * np.abs(xh) + ABS_OP
                    okv = np.isfinite(xl) & np.isfinite(xh)
                    for p in parts:
                        okv &= p[2]
                    vals_iv[ref] = (xl, xh, okv)
                    if not okv.all():
                        stats.not_finite.add(ref)
                else:  # a linear combination of materialised nodes
                    pf = pforms[ref]
                    off, cs, adet, abig = per(pf.off), per(pf.coefs), per(pf.adet), per(pf.abig)
                    xl = np.broadcast_to(off, shape).copy()
                    xh = xl.copy()
                    mag = np.abs(xl)
                    tm = np.zeros(shape)
                    okv = np.ones(shape, dtype=bool)
                    for j, t in enumerate(self.lin_terms[ref]):
                        c = cs[..., j]
                        tl, th, to = vals_iv[t]
                        a, b = c * tl, c * th
                        xl = xl + np.minimum(a, b)
                        xh = xh + np.maximum(a, b)
                        am = np.maximum(np.abs(tl), np.abs(th))
                        mag = mag + np.abs(c) * am
                        tm = np.maximum(tm, am)
                        okv &= to
                    err = adet + abig * tm + (len(self.lin_terms[ref]) + 2) * 4 * EPS * mag + ABS_OP
                    xl, xh = xl - err, xh + err
                    vals_iv[ref] = (xl, xh, okv & np.isfinite(xl) & np.isfinite(xh))
                for a in self.atoms_after.get(i, []):
                    truth[a] = self._atom_truth(a, get, stats, okall)
                    if widths is not None:
                        n = nodes[self.plan.atoms[a].node]
                        (xl, xh, _), (yl, yh, _) = get(n.args[0]), get(n.args[1])
                        widths.append(np.broadcast_to((xh - xl) + (yh - yl), shape))
                for r in self.free_after[i]:
                    vals_iv.pop(r, None)
            sure_t, sure_f = _formula_truth(self.formula, truth, V, det_col, shape)
            return sure_t, sure_f, okall

    def _atom_truth(self, a: int, get, stats: _Stats,  # type: ignore[no-untyped-def]
                    okall: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = self.plan.ir.nodes[self.plan.atoms[a].node]
        xl, xh, xo = get(n.args[0])
        yl, yh, yo = get(n.args[1])
        ok = xo & yo
        op = n.op
        if op == "lt":
            t, f = xh < yl, xl >= yh
        elif op == "le":
            t, f = xh <= yl, xl > yh
        elif op == "gt":
            t, f = xl > yh, xh <= yl
        elif op == "ge":
            t, f = xl >= yh, xh < yl
        else:
            same = (xl == xh) & (yl == yh) & (xl == yl)
            apart = (xh < yl) | (xl > yh)
            t, f = (same, apart) if op == "eq" else (apart, same)
        t, f = t & ok, f & ok
        okall &= ok
        if not ok.all() or ok.any():
            if ok.any():
                stats.finite_atoms.add(a)
            if (t | f).any():
                stats.decided_atoms.add(a)
        return t, f

    def _why_undecided(self, stats: _Stats) -> str:
        """The note for a row where no cell was decided: which comparison, and why."""
        nodes = self.plan.ir.nodes
        a = next((x for x in self.atoms if x not in stats.decided_atoms), self.atoms[0])
        node = nodes[self.plan.atoms[a].node]
        cone = self._cone(node.id)
        if a not in stats.finite_atoms:
            culprit = next((r for r in cone if r in stats.not_finite), None)
            op = nodes[culprit].op if culprit is not None else node.op
            return D.branch_undecided_nan(node.span.line, op)
        ops = sorted({nodes[r].op for r in cone if (1, r) in self._step_set()})
        return D.branch_undecided(node.span.line, ops)

    def _step_set(self) -> set[tuple[int, int]]:
        return set(self.steps)

    def _cone(self, ref: int) -> list[int]:
        """The random IR nodes under a node, in topological order."""
        nodes, levels = self.plan.ir.nodes, self.plan.sym.levels
        seen: set[int] = set()
        stack = [ref]
        while stack:
            r = stack.pop()
            if r in seen or r >= len(nodes):
                continue
            seen.add(r)
            stack.extend(x for x in nodes[r].args if levels[x] == RANDOM)
        return sorted(seen)


@dataclass
class _PForm:
    """Per row, a linear node's offset (B,), coefficients (B, terms) and rounding allowances (B,)."""

    off: np.ndarray
    coefs: np.ndarray
    adet: np.ndarray
    abig: np.ndarray


@dataclass
class _Stats:
    """What the evaluation saw, for the note of a component no cell decided."""

    decided_atoms: set[int]
    finite_atoms: set[int]
    not_finite: set[int]
    undecided_rows: bool = False  # some row with valid parameters got (about) [0, 1]


FAMILIES_BY_OP = {f.op: f for f in FAMILIES.values()}


def _formula_truth(f: Formula, truth: dict[int, tuple[np.ndarray, np.ndarray]], V: np.ndarray,
                   det_col: dict[int, int], shape: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """(surely true, surely false) of a formula in three-valued logic, each shared sub-formula once."""
    memo: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def go(g: Formula) -> tuple[np.ndarray, np.ndarray]:
        got = memo.get(id(g))
        if got is not None:
            return got
        if isinstance(g, AtomRef):
            out = truth[g.id]
        elif isinstance(g, DetRef):
            v = np.broadcast_to(V[..., det_col[g.node]], shape)
            out = (v != 0) & ~np.isnan(v), v == 0
        elif isinstance(g, Not):
            t, fl = go(g.child)
            out = fl, t
        else:
            t = np.ones(shape, dtype=bool) if isinstance(g, And) else np.zeros(shape, dtype=bool)
            fl = ~t
            for c in g.children:
                ct, cf = go(c)
                if isinstance(g, And):
                    t, fl = t & ct, fl | cf
                else:
                    t, fl = t | ct, fl & cf
            out = t, fl
        memo[id(g)] = out
        return out

    return go(f)


def _whiten(R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Batched Cholesky factors L of correlations R (B, m, m), a bound on the total variation distance
    between N(0, L L^T) and N(0, R) (see the module docstring), and which rows are (nearly) singular."""
    B, m, _ = R.shape
    L = np.tile(np.eye(m), (B, 1, 1))
    tv = np.zeros(B)
    sing = np.zeros(B, dtype=bool)
    for r in range(B):  # a few dimensions: the per-row cost is small beside the cells
        try:
            Lr = np.linalg.cholesky(R[r])
            Li = np.linalg.inv(Lr)
        except np.linalg.LinAlgError:
            sing[r] = True
            continue
        E = Li @ R[r] @ Li.T - np.eye(m)
        li2 = float(np.sum(Li * Li))
        t = 1.5 * (float(np.sqrt(np.sum(E * E))) + 64 * m * EPS * li2 * float(np.sqrt(np.sum(R[r] * R[r])))) + 1e-15
        if not np.isfinite(t) or t > MAX_TV:
            sing[r] = True
            continue
        L[r], tv[r] = Lr, t
    return L, tv, sing


def _mass_1d(fam: str, args: list[np.ndarray], a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """A lower bound on Pr(a < coordinate <= b) (a standard normal coordinate for "gaussian")."""
    with np.errstate(all="ignore"):
        if fam == "gaussian":
            upper = a + b > 0  # take the difference on the side of the smaller tail
            c1 = np.where(upper, special.ndtr(-a), special.ndtr(b))
            c2 = np.where(upper, special.ndtr(-b), special.ndtr(a))
            rel = REL_CDF["gaussian"]
        else:
            cdfs = FAMILIES_BY_OP[fam].cdfs
            assert cdfs is not None
            _, le_b, gt_b, _ = cdfs(args, b)
            _, le_a, gt_a, _ = cdfs(args, a)
            upper = le_b > 0.5
            c1 = np.where(upper, gt_a, le_b)
            c2 = np.where(upper, gt_b, le_a)
            rel = REL_CDF_OTHER
        m = c1 - c2 - rel * (np.abs(c1) + np.abs(c2)) - 1e-300
    return np.where(np.isfinite(m) & (b > a), np.maximum(m, 0.0), 0.0)


def _quantile(fam: str, args: list[np.ndarray], p: np.ndarray) -> np.ndarray:
    """Some value near the p-quantile of a non-Gaussian family (only a place to cut: any value will do)."""
    if fam == "exponential":
        return -np.log1p(-p) / args[0]  # type: ignore[no-any-return]
    if fam == "gamma":
        return special.gammaincinv(args[0], p) / args[1]  # type: ignore[no-any-return]
    return special.betaincinv(args[0], args[1], p)  # type: ignore[no-any-return]


def _top(fam: str, args: list[np.ndarray]) -> np.ndarray:
    """(B, 1): the top edge of a family's cells (beyond it: survival probability at most TOP_SF)."""
    with np.errstate(all="ignore"):
        if fam == "beta":
            return np.ones_like(args[0])
        if fam == "exponential":
            return -np.log(TOP_SF) / args[0]  # type: ignore[no-any-return]
        return special.gammainccinv(args[0], TOP_SF) / args[1]  # type: ignore[no-any-return]


def _cuts(fam: str, args: list[np.ndarray], a: np.ndarray, b: np.ndarray, frac: np.ndarray) -> np.ndarray:
    """(n, len(frac)): points cutting (a, b] at the given fractions of its probability (NaN where they
    cannot be computed: the caller cuts evenly there). Only places to cut: any values will do."""
    with np.errstate(all="ignore"):
        if fam == "gaussian":
            upper = (a + b > 0)[:, None]
            ua, ub = special.ndtr(-a)[:, None], special.ndtr(-b)[:, None]  # upper tails
            la, lb = special.ndtr(a)[:, None], special.ndtr(b)[:, None]
            return np.where(upper, -special.ndtri(ua + (ub - ua) * frac[None, :]),  # type: ignore[no-any-return]
                            special.ndtri(la + (lb - la) * frac[None, :]))
        cdfs = FAMILIES_BY_OP[fam].cdfs
        assert cdfs is not None
        _, ca, _, _ = cdfs(args, a)
        _, cb, _, _ = cdfs(args, b)
        p = ca[:, None] + (cb - ca)[:, None] * frac[None, :]
        return _quantile(fam, [x[:, None] for x in args], p)


def _top_per_row(row: np.ndarray, mass: np.ndarray, n_pick: np.ndarray, B: int) -> np.ndarray:
    """Indices of the n_pick[r] cells of largest mass of each row r."""
    if B == 1:
        k = int(n_pick[0])
        if k >= len(mass):
            return np.arange(len(mass))
        return np.argpartition(-mass, k - 1)[:k] if k > 0 else np.zeros(0, dtype=np.int64)
    order = np.lexsort((-mass, row))
    srow = row[order]
    first = np.searchsorted(srow, np.arange(B))
    rank = np.arange(len(order)) - first[srow]
    return order[rank < n_pick[srow]]


# --- plan time ------------------------------------------------------------------------------------

def build(ctx: Context, comp: Component) -> Branch | None:
    """A Branch method for a component with a non-affine atom over 1..MAX_DIMS continuous dimensions."""
    plan = ctx.plan
    if plan.formula_only:
        return None
    ids = sorted(atom_set(comp.formula))
    atoms = [plan.atoms[a] for a in ids]
    if not any(a.kind == Kind.OPAQUE for a in atoms):
        return None
    nodes = plan.ir.nodes
    if any(a.kind == Kind.BERN or -1 in a.draws or a.node >= len(nodes) or nodes[a.node].op not in COMPARE_OPS
           for a in atoms):
        return None
    _, dag = tree_size(comp.formula, MAX_TREE)
    if dag > MAX_TREE:
        return None
    levels = plan.sym.levels
    forms = plan.forms
    # the random nodes under the atoms: affine nodes are leaves, the others ops with interval meanings
    need: set[int] = set()
    stack = [r for a in atoms for r in nodes[a.node].args if levels[r] == RANDOM]
    while stack:
        r = stack.pop()
        if r in need:
            continue
        need.add(r)
        if len(need) > MAX_CONE:
            return None
        if r in forms:
            continue
        n = nodes[r]
        if n.op in DRAW_OPS or n.op == "elem" or n.op not in OPERATORS or n.type == "bool":
            return None  # a draw the affine forms do not reach (a random parameter): not ours
        stack.extend(x for x in n.args if levels[x] == RANDOM)
    # the dimensions: one per (draw, component)
    dim_of: dict[tuple[int, int], int] = {}
    base_dim: dict[int, int] = {}
    rep: dict[int, int] = {}  # dim -> a base var
    for r in need:
        if r not in forms:
            continue
        for v, _ in forms[r].terms:
            b = plan.bases[v]
            if b.family not in FAMILY_OPS:
                return None
            key = (b.draw, b.args[1] if b.family == "gaussian" and len(b.args) == 2 else 0)
            if key not in dim_of:
                dim_of[key] = len(dim_of)
                rep[dim_of[key]] = v
            base_dim[v] = dim_of[key]
    d = len(dim_of)
    if not 1 <= d <= MAX_DIMS:
        return None
    gv = grid_vars(plan, comp.formula, ids)
    if gv is not None:
        return None  # one or two Gaussian dimensions: the grid meets the tolerance there in less time
    gblocks: list[GBlock] = []
    odims: list[ODim] = []
    by_draw: dict[int, list[int]] = {}
    for (draw, _), k in sorted(dim_of.items(), key=lambda kv: kv[1]):
        by_draw.setdefault(draw, []).append(k)
    for draw, ks in by_draw.items():
        b0 = plan.bases[rep[ks[0]]]
        line = nodes[draw].span.line
        if b0.family == "gaussian":
            vs = [rep[k] for k in ks]
            gblocks.append(GBlock(tuple(ks), tuple(plan.bases[v].mean for v in vs),
                                  tuple(tuple(cov_node(plan, v1, v2) for v2 in vs) for v1 in vs), line))
        else:
            odims.append(ODim(ks[0], b0.family, b0.args, line))
    def is_lin(n: Node) -> bool:
        if n.op in ("add", "sub", "neg"):
            return True
        if n.op == "mul":
            return (levels[n.args[0]] == RANDOM) != (levels[n.args[1]] == RANDOM)
        return n.op == "div" and levels[n.args[1]] != RANDOM

    order = sorted(need)
    lin_set = {r for r in order if r not in forms and is_lin(nodes[r])}
    terms_of: dict[int, tuple[int, ...]] = {}
    total_terms = 0
    for r in order:
        if r in lin_set:
            ts: set[int] = set()
            for x in nodes[r].args:
                if levels[x] == RANDOM:
                    ts.update(terms_of[x] if x in lin_set else (x,))
            terms_of[r] = tuple(sorted(ts))
            total_terms += len(ts)
    if total_terms > MAX_LIN_TERMS:
        lin_set, terms_of = set(), {}
    shown = {x for r in order if r not in forms and r not in lin_set for x in nodes[r].args if levels[x] == RANDOM}
    shown |= {x for a in atoms for x in nodes[a.node].args if levels[x] == RANDOM}
    leaves: list[Leaf] = []
    steps: list[tuple[int, int]] = []
    for r in order:
        if r in forms:
            f = forms[r]
            gam = 64 * EPS * (len(f.terms) + 4)
            leaves.append(Leaf(r, f.offset, f.mag, f.big, tuple(c for _, c in f.terms),
                               tuple(base_dim[v] for v, _ in f.terms), gam))
            steps.append((0, len(leaves) - 1))
        elif r not in lin_set:
            steps.append((1, r))
        elif r in shown:
            steps.append((2, r))
    pos = {(r if k else leaves[r].ref): i for i, (k, r) in enumerate(steps)}
    last: dict[int, int] = {}
    for i, (k, r) in enumerate(steps):
        uses = nodes[r].args if k == 1 else terms_of[r] if k == 2 else ()
        for x in uses:
            if x in pos:
                last[x] = max(last.get(x, -1), i)
    atom_step: dict[int, int] = {}
    for a in ids:
        args = [x for x in nodes[plan.atoms[a].node].args if x in pos]
        atom_step[a] = max((pos[x] for x in args), default=-1)
        for x in args:
            last[x] = max(last.get(x, -1), atom_step[a])
    free_after: list[list[int]] = [[] for _ in steps]
    for x, i in last.items():
        free_after[i].append(x)
    dets: set[int] = set()
    for k, r in steps:
        if k == 1:
            dets.update(x for x in nodes[r].args if levels[x] != RANDOM)
    for r in lin_set:
        dets.update(x for x in nodes[r].args if levels[x] != RANDOM)
    for a in ids:
        dets.update(x for x in nodes[plan.atoms[a].node].args if levels[x] != RANDOM)
    dets.update(det_set(comp.formula))
    return Branch(plan, nnf(comp.formula), d, gblocks, odims, leaves, steps, free_after, ids, atom_step,
                  np.array(sorted(dets), dtype=np.int64), [r for r in order if r in lin_set],
                  {r: terms_of[r] for k, r in steps if k == 2})
