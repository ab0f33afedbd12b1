"""Gauss-Markov chains along a loop: a component whose comparisons read a scalar state carried step to step
with fresh Gaussian noise (random walk, AR(1), scalar linear dynamics with drift, an uncertain Gaussian start,
time-varying corridors) in; certified bounds on Pr(every step's predicate holds) out, by a recursion of
sub-densities on Gauss-Legendre nodes with a proven remainder.

Structure (found once per plan, from the affine forms). Every atom of the component is a Gaussian comparison
lambda_j Y_t op thr_j, where Y_1, ..., Y_T are linear forms over scalar Gaussian draws (no MVN component) whose
supports are strictly nested, S_1 < S_2 < ... < S_T, and Y_t restricted to S_{t-1} is kappa_t Y_{t-1}. Both
lambda_j and kappa_t are recognised symbolically: a coefficient node is read as a sign times a product of
deterministic leaf nodes (``mul`` / ``neg`` / constants +-1), and a ratio of two coefficients is accepted only
when the leaves of one are a sub-multiset of the other's, the same for every variable. Then, in the real
arithmetic the program describes, Y_t = kappa_t Y_{t-1} + W_t with W_t = sum over F_t = S_t - S_{t-1} of c_s Z_s,
a Gaussian N(mu_t, sigma_t^2) independent of Y_1..Y_{t-1} (the Z_s of F_t are fresh independent draws): a
Gauss-Markov chain. Each conjunct must read one step only (it becomes part of that step's "safe" predicate
A_t), except one conjunct that is an OR of per-step formulas (the "eventually" part of reach-avoid, goal sets
G_t) and "until" conjuncts (an OR of the goal parts of every earlier step and a part U_t of a later step t:
U_t is required only of paths that have not reached the goal before t). The per-step predicates are boolean formulas of the step's atoms and deterministic bools, so
their truth sets are unions of the open intervals between the atoms' break points thr_j / lambda_j.

Recursion. f_1 = A_1 phi(. ; mu_1, sigma_1) and f_t(y) = A_t(y) int f_{t-1}(x) phi_t(y - kappa_t x - mu_t) dx;
Pr(component) = int f_T. (Reach-avoid: two sub-densities, not yet reached N and reached R:
R_t = A_t (conv R_{t-1} + U_t G_t conv N_{t-1}), N_t = A_t U_t (1 - G_t) conv N_{t-1}, answer int R_T.) Each step's
true set is cut into elementary intervals (between breaks), clipped to the window m_t +- K s_t (m_t, s_t:
the exact unconditional mean and sd of Y_t), and each piece into equal panels with a 10-node Gauss-Legendre
rule. The recursion carries, at every node, a lower and an upper bound on the sub-density there. The kernel of
a step is banded: a block of BLOCK output nodes reads only the source nodes within Z_BAND sd of one of them.

Soundness.
(1) Quadrature remainder. On each elementary interval, f_{t-1} equals a convolution int nu(dz) phi_{sigma}(x -
a(z)) of a measure nu of mass <= 1 (for t - 1 = 1, nu is a unit point mass), so the integrand
g(x) = f_{t-1}(x) phi_{sigma'}(y - kappa x - mu) is a mixture of products of two Gaussian factors in x; such a
product equals C exp(-tau (x - x0)^2 / 2) with tau = 1/sigma^2 + kappa^2/sigma'^2 and C <= 1/(2 pi sigma
sigma'). Hence |g^(n)| <= tau^(n/2) e_n / (2 pi sigma sigma') with e_n = sup |He_n(v)| exp(-v^2/2) <=
1.086435 sqrt(n!) (Cramer's inequality for Hermite functions, using exp(-v^2/2) <= exp(-v^2/4)). The final
mass int f_T uses the same bound with one factor: |f_T^(n)| <= e_n / (sqrt(2 pi) sigma^(n+1)). The m-point
Gauss-Legendre error on a panel of width H is at most H^(2m+1) (m!)^4 / ((2m+1) ((2m)!)^3) sup |g^(2m)|; the
weights are positive, so replacing f_{t-1} at the nodes by lower (upper) bounds and subtracting (adding) the
summed remainder E gives lower (upper) bounds of f_t at every node of step t (lower ones clipped at 0). The
two-density recursion only adds and masks (0/1 on an elementary interval) nonnegative functions: monotone.
(1b) Bands. A kernel entry left out of a block's band has, in the computed scaled coordinates,
|ys_i - xs_j| > Z_BAND / sqrt(2) (the source coordinates xs are monotone in j, a rounded product of ascending
nodes by one number, so the ones kept are a contiguous run found by counting those below and above); the
rounding of those coordinates is below 1e-5 here (rho <= 1e-3), so the exact |z| exceeds Z_TAIL and the exact
entry w_j phi(z) / sd is at most w_j exp(-Z_TAIL^2 / 2) / (sd sqrt(2 pi)). Leaving the entries out lowers the
lower columns (sound); the upper columns get TAIL / sd times sum_j w_j (upper value at j) added at every
output node, which is at least the sum of the entries left out, as every upper value is nonnegative.
Unused panels (padding, weight 0) are read nowhere: as sources they sit at infinity (entries 0), as outputs
after a step's last node of positive weight they are not computed (0).
(2) Windows. Pr(all A_t) <= Pr(all A_t and Y_t in W_t) + sum_t Pr(Y_t not in W_t), and the last terms are
2 Phi(-K') for the exact Gaussian marginal of Y_t (K' shrinks K by the rounding of m_t and s_t). The lower
recursion drops mass outside the windows (it is >= 0).
(3) Break points. The computed breaks b = thr / lambda and the program's own rounding of its comparison
(Atom.mag) and of its state (a few operations per step, each off by eps times the magnitudes in the window
and the offsets, the earlier error carried by |kappa_t|) place each true break within delta of b. Using the
nominal sets changes the probability by at most sum_t Pr(Y_t within delta of some break), each term at most
2 delta / (s_t sqrt(2 pi)) (the marginal density's maximum) and at most the exact N(m_t, s_t^2) mass of
[b - delta, b + delta] (ends pushed out by the rounding of m_t, s_t and of the standardisation): subtracted
from the lower and added to the upper bound. Representative points between breaks decide the predicates
exactly away from these bands.
(4) Floating point. Each kernel value, computed as exp(-(ys - xs)^2) w / (sigma sqrt(2 pi)) with
ys = (y - mu) s, xs = (kappa x) s, s = 1 / (sigma sqrt 2), has relative error at most
rho_t = (640 + 40 L) eps R_t + 1020 eps, R_t the largest |y| + |kappa x| + |mu| over sigma at that step (L: the
leaves of kappa_t's product, whose rounding moves z by at most L eps R_t; the rounding of s, 3 eps relative,
moves the exponent by 6 eps z^2 / 2 <= 120 eps R_t) (|z| <= 40 where
the value matters; below that it underflows and the missed mass is added to E). In a band whose blocks are
narrow (half-width a <= HALF_MAX) the value is computed factored about the block's centre m,
exp(-a^2) exp(2 a b) exp(-b^2) w with a = ys - m, b = xs - m, |b| <= B0 = Z_BAND / sqrt 2 + HALF_MAX + 1
(farther columns are out of the band and set to 0, covered by the tail): the three exponents are at most 16,
2 * 4 * 10.7 and 10.7^2 in size, so their rounding and the exps' add at most 1000 eps relative, and the two
extra subtractions of m move a - b by 2 eps R_t, the exponent by 2 |a - b| 2 eps R_t <= 160 eps R_t;
no factor overflows; exp(-b^2) w underflows only when w / (sigma sqrt(2 pi)) < 1e-258, and such a node carries
a mass below that (f <= 1 / (sigma sqrt(2 pi))): with the products' own underflows (each below 1e-307), far
below SLACK, which is subtracted from the lower and added to the upper bound. Each sum of N_t nonnegative
terms adds N_t eps relatively, node positions move by 4 eps (|a| + |b|) (covered by the first derivative
bound times the interval length). By induction the computed lower bounds are at most prod (1 + rho_t) times
the exact recursion's, the computed upper bounds at least prod (1 + rho_t)^-1 times it, so the final lower
bound is multiplied by 1 - 2 sum rho and the upper by 1 + 2 sum rho (rows where that sum exceeds 1e-3, or whose
magnitudes leave [1e-80, 1e80], are not bounded here: (0, 0) with a note). ``formula.SLACK`` is subtracted
at the end. kappa_t is the exact product of its leaves' values (the rounding of that product is inside
rho_t's |z| allowance through R_t); coefficients are the values of their deterministic nodes, as in every
other method of the engine.

(5) Fallback. At the first level, rows left wider than FALLBACK_WIDTH also get the engine's built-in bound of the
same conjuncts (a sub-plan no method of BUILDERS takes) when the chain has at most FALLBACK_STEPS steps (its
cost grows fast with them) or the recursion could not run at all: both are pairs of lower bounds, so their
maxima are.
(6) Work. A level whose run makes more kernel entries than twice its cap stops and returns the trivial
(lower 0, upper 1) on the mass, which is sound.

Levels refine the panels (panel width times sqrt(tau) = 3.55, 2.8, 2.1, 1.5): the remainder falls by about
the 21st power of that ratio. Work per level (kernel entries, a reused kernel at 1/8, STEP_COST per step) is
estimated before allocating: the first level coarsens its panels (up to MAX_RATIO) until it fits LEVEL0_WORK
(about 0.15 s), a finer level may cost GROWTH times what the level before it did (so the orchestrator's
forecast of the next level's time, bounds.REFINE_GROWTH times the last, holds), else it is skipped with a note;
the work done is also counted as it is done (above). Kernels are made for runs of steps at once, a few MB at a
time, in row chunks of bounded size.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import special

from .. import diagnostics as D
from ..ir.program import RANDOM
from ..operators import VEC
from .formula import SLACK, And, AtomRef, DetRef, Formula, Kind, Not, Or, atom_set, junction, nnf, tree_size
from .methods import Bounds, Component, Context, PlanBounds, tighten_with
from .plan import Plan

EPS = 2.0**-53
GL_M = 10  # Gauss-Legendre nodes per panel
_XI, _OMEGA = np.polynomial.legendre.leggauss(GL_M)
GL_C = math.factorial(GL_M) ** 4 / ((2 * GL_M + 1) * math.factorial(2 * GL_M) ** 3)
CRAMER = 1.086435  # sup |He_n(v)| exp(-v^2/4) <= CRAMER sqrt(n!)
E_2M = CRAMER * math.sqrt(math.factorial(2 * GL_M)) * (1 + 1e-9)
E_1 = CRAMER * (1 + 1e-9)
RATIOS = (3.55, 2.8, 2.1, 1.5)  # panel width times sqrt(tau), per level
K_WINDOW = 8.5  # windows are m_t +- K s_t
Z_BAND = 8.0  # kernel entries with |y - kappa x - mu| > Z_BAND sigma are not made ...
Z_TAIL = 7.95  # ... and each is at most exp(-Z_TAIL^2 / 2) / (sigma sqrt(2 pi)) (margin for rounding)
TAIL = math.exp(-Z_TAIL**2 / 2) / math.sqrt(2 * math.pi) * (1 + 1e-9)
BLOCK = GL_M  # output nodes sharing one band of source nodes (a panel's: N is a multiple)
HALF_MAX = 4.0  # blocks at most this wide (half, in sd sqrt 2) have their entries factored (fewer operations)
MAX_PANELS = 400  # panels of one elementary interval at one step
STEP_COST = 3000  # one step's fixed cost (numpy calls), in kernel entries
MAX_WORK = 40_000_000  # kernel entries made (plus 1/8 per entry reused, plus STEP_COST per step) at one level
BATCH_ROWS = 8  # a batch's first level may do this many rows' LEVEL0_WORK (so small batches match single queries)
LEVEL0_WORK = 25_000_000  # ... at the first level, which always runs (about 0.15 s): coarser panels above this
GROWTH = 3.0  # a finer level may cost this many times the level before it (bounds.REFINE_GROWTH is 4)
MAX_RATIO = 5.0  # the coarsest panels (wider ones leave the remainder useless)
CHUNK_DOUBLES = 4_000_000  # kernel entries held at once (32 MB)
SEGMENT = 262_144  # kernel entries made at once (2 MB: they stay in cache while they are made)
MAX_TREE = 200_000  # formula nodes (as a tree) of a component looked into
MIN_CONJUNCTS = 3  # with two conjuncts Hunter's bound is exact
MODERATE = 1e80  # magnitudes outside [1/MODERATE, MODERATE] are not bounded here
MAX_RHO = 1e-3
FALLBACK_WIDTH = 0.05  # rows wider than this at the first level also get the built-in bound ...
FALLBACK_STEPS = 64  # ... when the chain has at most this many steps (its cost grows fast with them) or the
# first level could not run at all (then its cost is what the engine would spend without this method)
SQ2PI = math.sqrt(2 * math.pi)


@dataclass(frozen=True)
class Ratio:
    """sign * prod(vals[leaves]): a symbolic ratio of two coefficient nodes."""

    sign: float
    leaves: tuple[int, ...]


@dataclass
class StepGroup:
    """Steps whose predicates share one shape: their indices, atom and det nodes by position."""

    steps: np.ndarray  # (Tg,)
    atoms: np.ndarray  # (Tg, na) atom ids (into the method's atom arrays)
    dets: np.ndarray  # (Tg, nd) det node ids
    ops: tuple[str, ...]  # per atom position
    safe: Formula | None  # shape with AtomRef(pos) / DetRef(pos) leaves; None: true
    goal: Formula | None  # None: false (or no goal part at all)
    until: Formula | None = None  # required only before the goal is reached (None: true)


@dataclass
class MarkovChain:
    """A component bounded by the Gauss-Markov recursion (see the module docstring)."""

    plan: Plan
    T: int
    reach: bool  # a goal part: the two-density recursion
    thr: np.ndarray  # (A,) threshold nodes of the atoms
    mag: np.ndarray  # (A,) Atom.mag nodes (-1: none)
    lam_sign: np.ndarray  # (A,)
    lam_leaves: np.ndarray  # (A, L) leaf nodes, -1 padded
    atom_step: np.ndarray  # (A,)
    kap_sign: np.ndarray  # (T,)
    kap_leaves: np.ndarray  # (T, L) -1 padded (row 0 unused)
    fc: np.ndarray  # (T, F) innovation coefficient nodes, -1 padded
    fm: np.ndarray  # (T, F) their means
    fv: np.ndarray  # (T, F) their variances
    groups: list[StepGroup]
    make_fallback: Callable[[], PlanBounds]  # the built-in kinds on the same conjuncts (built on first use)
    name: str = "markov"
    levels: int = len(RATIOS)
    fallback: PlanBounds | None = None
    _spent: dict[int, tuple[float, float]] = field(default_factory=dict)  # per level: (work per row, ratio) last run
    _row_spent: dict[bytes, dict[int, tuple[float, float]]] = field(default_factory=dict)  # ... per row of a small batch

    def bounds(self, vals: np.ndarray, notes: set[str], level: int) -> Bounds:
        """Lower bounds on Pr(component true) and Pr(component false), one per row of vals. At the first level,
        rows the recursion leaves wide (a window far wider than the noise, a level that had to coarsen) also
        get the built-in bound of the same conjuncts, and the better of the two lower bounds on each side."""
        with np.errstate(all="ignore"):
            if 1 < vals.shape[0] <= BATCH_ROWS:  # a small batch: each row on its own grid, as if queried alone
                p, q = np.zeros(vals.shape[0]), np.zeros(vals.shape[0])
                for i in range(vals.shape[0]):
                    key = vals[i].tobytes()  # (refinement passes a subset of the rows: a row is known by its values)
                    self._spent = self._row_spent.setdefault(key, {}) if level > 0 else {}
                    p[i:i + 1], q[i:i + 1] = self._bounds(vals[i:i + 1], notes, level)
                    self._row_spent[key] = self._spent
                    if level == 0 and len(self._row_spent) > 4 * BATCH_ROWS:
                        self._row_spent = {key: self._spent}
            else:
                p, q = self._bounds(vals, notes, level)
        wide = (1.0 - p - q) > FALLBACK_WIDTH
        if level == 0 and wide.any() and (self.T <= FALLBACK_STEPS or self._spent.get(0, (0.0, 0.0))[0] == 0.0):
            if self.fallback is None:
                self.fallback = self.make_fallback()
            lo, hi, sub_notes = self.fallback(vals[wide])
            tighten_with(p, q, wide, lo, hi)
            notes.update(sub_notes)
        return p, q

    def _bounds(self, vals: np.ndarray, notes: set[str], level: int) -> Bounds:
        B = vals.shape[0]
        T = self.T
        lam = self.lam_sign[None, :] * _prod(vals, self.lam_leaves)
        thr = vals[:, self.thr]
        mag = np.where(self.mag[None, :] >= 0, np.abs(vals[:, np.maximum(self.mag, 0)]), 0.0)
        kap = self.kap_sign[None, :] * _prod(vals, self.kap_leaves)
        kap[:, 0] = 0.0
        live = self.fc >= 0
        c = np.where(live, vals[:, np.maximum(self.fc, 0)], 0.0)
        mu = np.sum(c * np.where(live, vals[:, np.maximum(self.fm, 0)], 0.0), axis=2)
        var_raw = np.where(live, vals[:, np.maximum(self.fv, 0)], 0.0)
        bad = ~np.isfinite(lam).all(axis=1) | np.isnan(thr).any(axis=1) | ~np.isfinite(kap).all(axis=1) \
            | ~np.isfinite(mu).all(axis=1) | ~(var_raw >= 0).all(axis=(1, 2)) | ~np.isfinite(var_raw).all(axis=(1, 2))
        var = np.sum(c * c * np.where(np.isfinite(var_raw), var_raw, 0.0), axis=2)
        sig = np.sqrt(var)
        bad |= ~(sig > 0).all(axis=1)
        # unconditional moments of Y_t, and a bound on the magnitudes they were computed from
        M = np.zeros((B, T))
        V = np.zeros((B, T))
        A = np.zeros((B, T))
        M[:, 0], V[:, 0], A[:, 0] = mu[:, 0], var[:, 0], np.abs(mu[:, 0])
        for t in range(1, T):
            M[:, t] = kap[:, t] * M[:, t - 1] + mu[:, t]
            V[:, t] = kap[:, t] ** 2 * V[:, t - 1] + var[:, t]
            A[:, t] = np.abs(kap[:, t]) * A[:, t - 1] + np.abs(mu[:, t])
        S = np.sqrt(V)
        big = np.concatenate([np.abs(M) + K_WINDOW * S, sig, np.abs(kap), np.abs(mu)], axis=1)
        nz = np.where(big == 0, 1.0, big)
        bad |= ~np.isfinite(big).all(axis=1) | (nz.max(axis=1) > MODERATE) | (nz.min(axis=1) < 1.0 / MODERATE)
        sd_ok = np.where(bad[:, None], 1.0, sig)
        S = np.where(bad[:, None], 1.0, S)
        M = np.where(bad[:, None], 0.0, M)
        A = np.where(bad[:, None], 0.0, A)
        kap = np.where(bad[:, None], 0.0, kap)
        mu = np.where(bad[:, None], 0.0, mu)
        steps = np.arange(T)
        rel = 8.0 * (steps[None, :] + 2) * EPS
        e_m = rel * (A + np.abs(M))
        k_eff = (K_WINDOW * S * (1 - rel) - e_m) / (S * (1 + rel))
        escapes = np.sum(2.0 * special.ndtr(-k_eff), axis=1)
        w_lo, w_hi = M - K_WINDOW * S, M + K_WINDOW * S
        # breaks and their rounding bands
        lam_safe = np.where(lam == 0, 1.0, lam)
        b = np.where(lam == 0, M[:, self.atom_step], thr / lam_safe)
        b = np.where(np.isfinite(b), b, M[:, self.atom_step])
        st = self.atom_step
        # the program's own rounding of its state, in Y's units, while the path stays in the windows: a few
        # operations per step, each off by eps times the magnitudes involved (the window's, the offsets' that
        # Atom.mag bounds), and the earlier error carried by kappa
        off = np.zeros((T, B))
        np.maximum.at(off, st, np.where(lam == 0, 0.0, mag / np.abs(lam_safe)).T)
        off = np.where(np.isfinite(off), off, np.inf).T
        X = np.abs(M) + K_WINDOW * S
        prog_err = np.zeros((B, T))
        prog_err[:, 0] = 16 * EPS * (X[:, 0] + np.abs(mu[:, 0]) + off[:, 0])
        for t in range(1, T):
            prog_err[:, t] = np.abs(kap[:, t]) * prog_err[:, t - 1] \
                + 16 * EPS * (np.abs(kap[:, t]) * X[:, t - 1] + np.abs(mu[:, t]) + X[:, t] + off[:, t])
        delta = 64 * EPS * (np.abs(b) + mag / np.abs(lam_safe)) + prog_err[:, st] * (1 + 1e-9)
        delta = np.where(lam == 0, 0.0, delta)
        # Pr(Y_t within delta of b): the density bound, or the exact marginal's mass there (its ends pushed out
        # by the rounding of m_t, s_t and of the standardisation)
        Ms, Ss = M[:, st], S[:, st]
        zh, zl = (b + delta - Ms) / Ss, (b - delta - Ms) / Ss
        eps_z = (8 * EPS * (np.abs(b) + delta + np.abs(Ms)) + e_m[:, st]) / Ss + rel[:, st] * (np.abs(zh) + np.abs(zl)) \
            + 1e-15
        exact = np.maximum(special.ndtr(zh + eps_z) - special.ndtr(zl - eps_z), 0.0) + 4 * EPS
        band = np.where(delta > 0, np.minimum(2.0 * delta / (Ss * SQ2PI), exact), 0.0)
        bands = np.sum(band, axis=1)
        bad |= ~np.isfinite(bands)
        # tau and the remainder constant of integrating over the nodes of each step
        nxt = np.minimum(steps + 1, T - 1)
        last = steps == T - 1
        tau = np.where(last[None, :], 1.0 / sd_ok**2, 1.0 / sd_ok**2 + kap[:, nxt] ** 2 / sd_ok[:, nxt] ** 2)
        c0 = np.where(last[None, :], 1.0 / (SQ2PI * sd_ok), 1.0 / (2 * math.pi * sd_ok * sd_ok[:, nxt]))
        rt = np.sqrt(tau)
        # each step's elementary intervals, clipped to its window: (B, T, J), zero-length padding
        parts = [(g, self._intervals(g, vals, lam, thr, b, w_lo, w_hi)) for g in self.groups]
        Jm = max(1, max(x[0].shape[2] for _, x in parts))  # (1: a zero-length interval when every set is empty)
        L, Rr, G = np.zeros((B, T, Jm)), np.zeros((B, T, Jm)), np.zeros((B, T, Jm))
        for g, (lg, rg, gg) in parts:
            j = lg.shape[2]
            L[:, g.steps, :j], Rr[:, g.steps, :j], G[:, g.steps, :j] = lg, rg, gg
        L = np.where(bad[:, None, None], 0.0, L)
        Rr = np.where(bad[:, None, None], 0.0, Rr)
        ratio = RATIOS[min(level, len(RATIOS) - 1)]
        ln = Rr - L
        scaled = ln * rt[:, :, None]  # each interval's length in units of 1/sqrt(tau)
        if np.max(np.ceil(scaled / ratio), initial=0.0) > MAX_PANELS:
            notes.add(D.markov_panels_capped(MAX_PANELS))
        # the work cap: the first level's is fixed; a finer level may cost GROWTH times what the level before it
        # did (per row), so the orchestrator's forecast (REFINE_GROWTH times the last level's time) holds
        before = self._spent.get(level - 1) if level > 0 else None
        cap = LEVEL0_WORK * min(B, BATCH_ROWS) if level == 0 else MAX_WORK if before is None \
            else min(MAX_WORK, GROWTH * before[0] * B)
        # kernel entries made, and reused (at 1/8 the cost), before any is made: a step whose intervals and
        # transition equal the previous step's reuses its kernel; each output node reads a band of source nodes
        for _ in range(24):  # coarser panels until the level fits its cap (up to MAX_RATIO)
            nj = np.where(ln > 0, np.clip(np.ceil(scaled / ratio), 1.0, MAX_PANELS), 0.0)  # panels per interval
            P = int(np.max(np.sum(nj, axis=2), initial=1.0))  # panels per step, the most any row and step needs
            same = _same(L, Rr, nj, kap, mu, sd_ok)
            work = _work(ln, nj, kap, sd_ok, same, P)
            if work <= cap or ratio > MAX_RATIO or cap <= 0:
                break
            ratio *= min(1.5, max(1.05, math.sqrt(work / cap)))
        N = P * GL_M
        self._spent[level] = (0.0, ratio)
        if work > cap or max(3 * T * N, N * N) > 4 * CHUNK_DOUBLES or (before is not None and ratio > 0.98 * before[1]):
            notes.add(D.markov_too_costly(level + 1, work))
            return np.zeros(B), np.zeros(B)
        # quadrature remainder per step (per row): panels * GL_C * (H sqrt(tau))^(2m+1) * E_2M * c0 / sqrt(tau),
        # node placement (first derivative bound times the length), underflowed kernel values
        H = np.where(nj > 0, ln / np.maximum(nj, 1.0), 0.0)
        r13 = np.sum(nj * (H * rt[:, :, None]) ** (2 * GL_M + 1), axis=2)
        length = np.sum(ln, axis=2)
        pos = np.max(np.abs(L) + np.abs(Rr), axis=2, initial=0.0)
        E = (GL_C * r13 * E_2M / rt + length * rt * E_1 * 4 * EPS * pos) * c0 * (1 + 1e-9) \
            + 1e-300 * length / sd_ok[:, nxt]
        # floating-point allowance
        wmax = np.maximum(np.abs(w_lo), np.abs(w_hi))
        prev = np.concatenate([np.zeros((B, 1)), wmax[:, :-1]], axis=1)
        R = (wmax + np.abs(kap) * prev + np.abs(mu)) / sd_ok
        rho = 2.0 * np.sum((640 + 40 * self.kap_leaves.shape[1]) * EPS * R + (N + 1020) * EPS, axis=1)
        bad |= ~(rho <= MAX_RHO)
        bad |= ~np.isfinite(E).all(axis=1)
        E = np.where(bad[:, None], 0.0, E)
        lo_mass = np.zeros(B)
        hi_mass = np.ones(B)
        step = max(1, CHUNK_DOUBLES // max(1, 3 * T * N, N * N))  # rows per chunk: nodes and one kernel
        budget = [2.0 * cap]  # kernel entries the runs may make (the estimate above is not a bound): then stop
        for s0 in range(0, B, step):
            rows = slice(s0, s0 + step)
            y, w, gf = _nodes(L[rows], H[rows], nj[rows], G[rows], P)
            # the kernel is reused only where the nodes and weights themselves are equal (the estimate above
            # read the intervals)
            reuse = same & _same(y, y, w, kap[rows], mu[rows], sd_ok[rows])
            lo_mass[rows], hi_mass[rows] = self._run(y, w, gf, reuse, kap[rows], mu[rows], sd_ok[rows], E[rows],
                                                     budget)
        self._spent[level] = ((2.0 * cap - budget[0]) / B if budget[0] >= 0 else 0.0, ratio)
        if budget[0] < 0:  # (the estimate was far off: no finer level runs after this one)
            notes.add(D.markov_work_stopped(level + 1))
        lower = lo_mass * (1 - rho) - bands - SLACK
        upper = hi_mass * (1 + rho) + bands + escapes + SLACK
        if bad.any():
            notes.add(D.markov_row_unbounded())
        if np.max(np.where(bad, 0.0, bands), initial=0.0) > 1e-6:
            notes.add(D.markov_rounding_band(min(1.0, float(np.max(np.where(bad, 0.0, bands))))))
        p_lo = np.where(bad, 0.0, np.minimum(np.maximum(lower, 0.0), 1.0))
        q_lo = np.where(bad | ~np.isfinite(upper), 0.0, np.minimum(np.maximum(1.0 - upper, 0.0), 1.0))
        return p_lo, q_lo

    def _intervals(self, g: StepGroup, vals: np.ndarray, lam: np.ndarray, thr: np.ndarray, b: np.ndarray,
                   w_lo: np.ndarray, w_hi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per row and step of a group, its true elementary intervals (clipped to the window), compacted to the
        most any row has, and a code on each (goal + 2 where the until part fails): (B, Tg, J) arrays."""
        bg, truth, dets, shape = step_truths(g.atoms, g.ops, g.dets, vals, lam, thr, b)
        safe = _eval(g.safe, truth, dets, shape, True)
        goal = _eval(g.goal, truth, dets, shape, False)
        until = _eval(g.until, truth, dets, shape, True)
        left, right, order = safe_intervals(bg, safe, w_lo[:, g.steps], w_hi[:, g.steps])
        # per interval one code: 1 where the goal holds, + 2 where the until part fails
        code = goal.astype(float) + 2.0 * ~until
        return left, right, np.take_along_axis(code, order, axis=2)

    def _run(self, y: np.ndarray, w: np.ndarray, gf: np.ndarray, same: np.ndarray, kap: np.ndarray, mu: np.ndarray,
             sd: np.ndarray, E: np.ndarray, budget: list[float]) -> tuple[np.ndarray, np.ndarray]:
        """The recursion for some rows, on nodes y with weights w (B, T, N): (lower, upper) on the final mass.
        The columns carried are the lower bounds, then the upper ones: (lower, upper), or for reach-avoid
        (lower N, lower R, upper N, upper R). Each kernel made or reused is charged to budget[0]; once it is
        spent the rows get the trivial (0, 1)."""
        h = 2 if self.reach else 1
        B = y.shape[0]
        sgn = np.repeat([-1.0, 1.0], h)
        dens = np.exp(-0.5 * ((y[:, 0] - mu[:, :1]) / sd[:, :1]) ** 2) / (sd[:, :1] * SQ2PI)
        vec = np.repeat(dens[:, :, None], 2 * h, axis=2)
        if self.reach:  # node codes: goal + 2 (until fails); not yet reached (N) needs the until part
            u = (gf < 2).astype(float)
            move = u * (gf % 2)
            vec[:, :, [0, 2]] *= (u[:, 0] - move[:, 0])[:, :, None]
            vec[:, :, [1, 3]] *= move[:, 0, :, None]
        mono = bool(np.all(y[:, :, 1:] >= y[:, :, :-1]))  # nodes ascend along each step: bands are contiguous
        made = np.array([t for t in range(1, self.T) if t == 1 or not same[t]], dtype=np.int64)
        kp = _KernelPlan.of(y, w, kap, mu, sd, made, mono)
        N = y.shape[2]
        seg: _Kernels | None = None
        i = -1  # the made step in use, and its place in seg
        k = 0
        c = 2 * h
        for t in range(1, self.T):
            if seg is None or not same[t]:
                i += 1
                k += 1
                if seg is None or k >= seg.K.shape[1]:
                    seg = kp.segment(i)
                    budget[0] -= seg.entries
                    k = 0
            budget[0] -= STEP_COST + seg.entries / seg.K.shape[1] / 8
            if budget[0] < 0:
                return np.zeros(B), np.ones(B)
            if seg.cols is None:
                nxt = np.matmul(seg.K[:, k], vec)
            else:  # the band's source columns (flat over the rows), each block's product, the tail
                vg = np.take(vec.reshape(B * N, c), seg.cols[:, k], axis=0)
                if seg.col is not None and seg.row is not None:
                    vg *= seg.col[:, k, :, :, None]
                    part = (np.matmul(seg.K[:, k], vg) * seg.row[:, k, :, :, None]).reshape(B, -1, c)
                else:
                    part = np.matmul(seg.K[:, k], vg).reshape(B, -1, c)
                if part.shape[1] < N:  # (nodes of weight 0 after these: their values are never read)
                    nxt = np.zeros((B, N, c))
                    nxt[:, :part.shape[1]] = part
                else:
                    nxt = part
                nxt[:, :, h:] += seg.tail[:, k, None, None] * np.matmul(w[:, t - 1, None, :], vec[:, :, h:])
            vec = nxt
            vec += E[:, t - 1, None, None] * sgn
            np.maximum(vec[:, :, :h], 0.0, out=vec[:, :, :h])
            if self.reach:
                moved = move[:, t, :, None] * vec[:, :, [0, 2]]
                vec[:, :, [0, 2]] *= u[:, t, :, None]
                vec[:, :, [0, 2]] -= moved
                vec[:, :, [1, 3]] += moved
        mass = np.sum(vec * w[:, self.T - 1, :, None], axis=1)
        e = E[:, self.T - 1]
        lo, hi = (mass[:, 1], mass[:, 3]) if self.reach else (mass[:, 0], mass[:, 1])
        return np.maximum(lo - e, 0.0), hi + e


@dataclass
class _Kernels:
    """Some steps' transitions on the nodes, weights included: dense (B, S, N, N), or banded (B, S, blocks,
    BLOCK, W) where each block of BLOCK output nodes reads the W source nodes cols (B, S, blocks, W; numbered
    over all rows, row b's node n as b N + n); then
    ``tail`` (B, S) times the source's weighted upper mass bounds the entries not made, at every output node."""

    K: np.ndarray
    cols: np.ndarray | None
    tail: np.ndarray
    entries: int
    row: np.ndarray | None = None  # factored entries: K times row (B, S, blocks, BLOCK) and col (B, S, blocks, W)
    col: np.ndarray | None = None


@dataclass
class _KernelPlan:
    """The kernels of the steps that make one (``made``), built a segment at a time: the entries
    w_j phi((y_i - kappa x_j - mu) / sd) / sd (y: the nodes of step t, x and w: of t - 1). In units of
    sd sqrt(2) the exponent is -(ys_i - xs_j)^2. When the nodes ascend, a block of BLOCK output nodes reads only
    the source nodes whose xs is within Z_BAND / sqrt(2) of one of its ys (xs is monotone in j, so they are a
    contiguous run, found by counting the ones below and above): an entry left out has |z| > Z_BAND less
    rounding. A segment is a run of steps of about the same band width (dense steps apart), within SEGMENT
    entries (or one step)."""

    ys: np.ndarray  # (B, S, N)
    xs: np.ndarray
    wc: np.ndarray
    sd: np.ndarray  # (B, S)
    first: np.ndarray | None  # (B, S, blocks): each block's first source node (None: all dense)
    width: np.ndarray  # (S,) band width, the widest row's (N: dense)
    used: np.ndarray  # (S,) blocks up to the last output node of positive weight, in the row with most
    work: np.ndarray | None = None  # memory for the banded kernels of one segment

    @staticmethod
    def of(y: np.ndarray, w: np.ndarray, kap: np.ndarray, mu: np.ndarray, sd: np.ndarray, made: np.ndarray,
           mono: bool) -> _KernelPlan:
        """The scaled nodes of the made steps and their bands."""
        B, _, N = y.shape
        sd_t = sd[:, made]
        s = 1.0 / (sd_t * math.sqrt(2.0))
        ys = (y[:, made] - mu[:, made, None]) * s[:, :, None]
        # a source node of weight 0 (an unused panel's) sits at infinity: out of every band, its entries 0
        src = np.where(w[:, made - 1] > 0, y[:, made - 1], np.inf)
        xs = np.where(kap[:, made, None] == 0, 0.0, (kap[:, made, None] * src) * s[:, :, None])
        wc = w[:, made - 1] / (sd_t[:, :, None] * SQ2PI)
        S = len(made)
        nb = -(-N // BLOCK)
        width = np.full(S, N, dtype=np.int64)
        asc = (kap[:, made] >= 0)[:, :, None]
        if mono:  # the output nodes ascend, and the source coordinates ascend (kappa >= 0) or descend
            mono = bool(np.all(np.where(asc, xs[:, :, 1:] >= xs[:, :, :-1], xs[:, :, 1:] <= xs[:, :, :-1]))) \
                and bool(np.all(ys[:, :, 1:] >= ys[:, :, :-1]))
        if not (mono and nb > 2):
            return _KernelPlan(ys, xs, wc, sd_t, None, width, np.full(S, nb))
        zc = Z_BAND / math.sqrt(2.0)
        first = np.zeros((B, S, nb), dtype=np.int64)
        step = max(1, CHUNK_DOUBLES // max(1, B * nb * N))
        for a in range(0, S, step):
            z = slice(a, a + step)
            ysb = _blocks(ys[:, z], nb)
            lo, hi = ysb[:, :, :, 0] - zc, ysb[:, :, :, -1] + zc
            below = np.sum(xs[:, z, None, :] < lo[:, :, :, None], axis=3)
            above = np.sum(xs[:, z, None, :] > hi[:, :, :, None], axis=3)
            first[:, z] = np.where(asc[:, z], below, above)
            end = N - np.where(asc[:, z], above, below)
            width[z] = np.maximum(np.max(end - first[:, z], axis=(0, 2)), 1)
        width = np.where(width * nb * BLOCK < 0.7 * N * N, width, N)
        # the output nodes after the last of positive weight (unused panels') are not computed (left 0)
        pos = w[:, made] > 0
        last = np.where(pos.any(axis=2), N - np.argmax(pos[:, :, ::-1], axis=2), 1)
        used = np.minimum(-(-np.max(last, axis=0) // BLOCK), nb)
        return _KernelPlan(ys, xs, wc, sd_t, first, width, used)

    def segment(self, i: int) -> _Kernels:
        """The kernels of made steps i, i + 1, ... (a segment)."""
        B, S, N = self.ys.shape
        nb = -(-N // BLOCK)
        dense = self.first is None or self.width[i] >= N
        rows = N if dense else nb * BLOCK
        j, lo, hi = i + 1, self.width[i], self.width[i]
        while j < S and (self.width[j] >= N) == dense and (j - i + 1) * B * rows * max(hi, self.width[j]) \
                <= SEGMENT and (dense or (max(hi, self.width[j]) <= 1.25 * min(lo, self.width[j]))):
            lo, hi = min(lo, self.width[j]), max(hi, self.width[j])
            j += 1
        z = slice(i, j)
        if dense or self.first is None:
            d = self.ys[:, z, :, None] - self.xs[:, z, None, :]
            np.square(d, out=d)
            np.negative(d, out=d)
            np.exp(d, out=d)
            d *= self.wc[:, z, None, :]
            return _Kernels(d, None, np.zeros((B, j - i)), d.size)
        W = int(hi)
        Sz = j - i
        nb = int(np.max(self.used[z]))  # (the blocks after these hold no output node of positive weight)
        cols = np.clip(self.first[:, z, :nb], 0, N - W)[:, :, :, None] + np.arange(W)  # (B, S', nb, W)
        at = cols + ((np.arange(B)[:, None] * S + np.arange(i, j)) * N)[:, :, None, None]  # into (B S N)
        xg = np.take(self.xs, at)
        wg = np.take(self.wc, at)
        rows_cols = cols + (np.arange(B) * N)[:, None, None, None]  # into (B N) rows
        ysb = _blocks(self.ys[:, z], -(-N // BLOCK))[:, :, :nb]
        d = self._buffer((B, Sz, nb, BLOCK, W))
        # about each block's centre m: exp(-(a - b)^2) = exp(-a^2) exp(2 a b) exp(-b^2), a = ys - m, b = xs - m;
        # a column farther than B0 from the centre (out of the band by more than 1: the tail covers it) gets 0
        m = 0.5 * (ysb[:, :, :, 0] + ysb[:, :, :, -1])
        half = float(np.max(0.5 * (ysb[:, :, :, -1] - ysb[:, :, :, 0]), initial=0.0))
        if half <= HALF_MAX:
            a = ysb - m[:, :, :, None]
            b = xg - m[:, :, :, None]
            b0 = Z_BAND / math.sqrt(2.0) + half + 1.0
            far = np.abs(b) > b0
            b[far] = 0.0
            col = np.exp(-b * b)
            col *= wg
            col[far] = 0.0
            np.multiply((2.0 * a)[:, :, :, :, None], b[:, :, :, None, :], out=d)
            np.exp(d, out=d)
            return _Kernels(d, rows_cols, TAIL / self.sd[:, z], d.size, np.exp(-a * a), col)
        np.subtract(ysb[:, :, :, :, None], xg[:, :, :, None, :], out=d)
        np.square(d, out=d)
        np.negative(d, out=d)
        np.exp(d, out=d)
        d *= wg[:, :, :, None, :]
        return _Kernels(d, rows_cols, TAIL / self.sd[:, z], d.size)

    def _buffer(self, shape: tuple[int, ...]) -> np.ndarray:
        """A work array of that shape, its memory reused from segment to segment (a segment's kernels are done
        with before the next is made): no fresh pages to fault in each time."""
        size = math.prod(shape)
        if self.work is None or self.work.size < size:
            self.work = np.empty(max(size, SEGMENT))
        return self.work[:size].reshape(shape)



def step_truths(atoms: np.ndarray, ops: Sequence[str], det_cols: np.ndarray, vals: np.ndarray, lam: np.ndarray,
                thr: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray], tuple[int, ...]]:
    """Per row and step of a group (its atoms (Tg, na) with their ops, its deterministic members' det columns):
    the sorted breaks bg (B, Tg, na), and at one point inside each of the na + 1 elementary intervals they cut,
    every atom's truth and every deterministic member's value; and that shape."""
    bg = np.sort(b[:, atoms], axis=2)  # (B, Tg, na)
    span = np.abs(bg).max(axis=2, keepdims=True) + 1.0
    reps = np.concatenate([bg[:, :, :1] - span, (bg[:, :, :-1] + bg[:, :, 1:]) / 2, bg[:, :, -1:] + span], axis=2)
    truth = [VEC[op](lam[:, atoms[:, p]][:, :, None] * reps, thr[:, atoms[:, p]][:, :, None])
             for p, op in enumerate(ops)]
    dets = [np.broadcast_to((vals[:, det_cols[:, p]] != 0)[:, :, None], reps.shape) for p in range(det_cols.shape[1])]
    return bg, truth, dets, reps.shape


def safe_intervals(bg: np.ndarray, safe: np.ndarray, w_lo: np.ndarray,
                   w_hi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The elementary intervals of breaks bg (B, Tg, na) where ``safe`` holds, clipped to the window [w_lo, w_hi]
    (B, Tg) and compacted to the most any row and step has (the rest zero-length): left and right ends, and the
    positions (of the na + 1 intervals) they came from, (B, Tg, J) each."""
    inf = np.full(bg[:, :, :1].shape, np.inf)
    left = np.maximum(np.concatenate([-inf, bg], axis=2), w_lo[:, :, None])
    right = np.minimum(np.concatenate([bg, inf], axis=2), w_hi[:, :, None])
    keep = safe & (right > left)
    J = int(np.max(np.sum(keep, axis=2), initial=0))
    order = np.argsort(~keep, axis=2, kind="stable")[:, :, :J]
    left = np.take_along_axis(left, order, axis=2)
    right = np.take_along_axis(right, order, axis=2)
    kept = np.take_along_axis(keep, order, axis=2)
    right = np.where(kept, right, left)
    left = np.where(np.isfinite(left), left, 0.0)
    right = np.where(np.isfinite(right), right, left)
    return left, right, order


def _blocks(ys: np.ndarray, nb: int) -> np.ndarray:
    """(B, S, N) nodes as (B, S, nb, BLOCK) blocks, the last padded with its last node."""
    B, S, N = ys.shape
    pad = np.repeat(ys[:, :, -1:], nb * BLOCK - N, axis=2)
    return np.concatenate([ys, pad], axis=2).reshape(B, S, nb, BLOCK)


def _work(ln: np.ndarray, nj: np.ndarray, kap: np.ndarray, sd: np.ndarray, same: np.ndarray, P: int) -> float:
    """An estimate of the kernel entries a level makes (all rows; a reused kernel at 1/8), plus STEP_COST a
    step: each step's band is the source nodes within Z_BAND sd (and a block's span) of an output node."""
    B, T, _ = ln.shape
    N = P * GL_M
    Np = -(-N // BLOCK) * BLOCK
    if T < 2:
        return 0.0
    with np.errstate(all="ignore"):
        H = np.where(nj > 0, ln / np.maximum(nj, 1.0), 0.0)
        span = np.max(H, axis=2) * (BLOCK / GL_M + 1)  # (B, T): the y-extent of a block of output nodes
        reach = (2 * Z_BAND * sd[:, 1:] + span[:, 1:]) / np.abs(kap[:, 1:])  # (B, T - 1), in source units
        per = np.where(nj[:, :-1] > 0, np.minimum(nj[:, :-1], reach[:, :, None] / np.where(H[:, :-1] > 0, H[:, :-1],
                                                                                            1.0) + 2), 0.0)
        W = np.minimum(N, GL_M * np.sum(per, axis=2))
        W = np.where(np.isfinite(W), W, N)
    Wt = np.max(W, axis=0)  # (T - 1,): the widest row's band
    dense = Wt * Np >= 0.7 * N * N
    rows = np.where(dense, N, np.max(np.sum(nj[:, 1:], axis=2), axis=0) * GL_M)  # output nodes made, per step
    made = np.where(same[1:], 1.0 / 8, 1.0)
    return float(B * np.sum(made * rows * np.where(dense, N, Wt)) + STEP_COST * (T - 1))


def _nodes(L: np.ndarray, H: np.ndarray, nj: np.ndarray, G: np.ndarray, P: int) -> tuple[np.ndarray, np.ndarray,
                                                                                      np.ndarray]:
    """Gauss-Legendre nodes and weights on nj panels of width H from each interval's left end L (B, T, J), P
    panels per step (the unused ones of zero width), and each node's interval code: (B, T, P m) arrays."""
    B, T, J = L.shape
    start = np.cumsum(nj, axis=2) - nj  # each interval's first panel
    k = np.arange(P, dtype=float)
    j = np.sum(k[None, None, :, None] >= start[:, :, None, :], axis=3) - 1 if J else np.zeros((B, T, P), dtype=int)
    j = np.clip(j, 0, max(J - 1, 0))
    if J == 0:
        zero = np.zeros((B, T, P * GL_M))
        return zero, zero, zero
    left = np.take_along_axis(L, j, axis=2) + (k - np.take_along_axis(start, j, axis=2)) * np.take_along_axis(H, j, axis=2)
    width = np.where(k < np.sum(nj, axis=2, keepdims=True), np.take_along_axis(H, j, axis=2), 0.0)
    y = left[:, :, :, None] + width[:, :, :, None] * (_XI + 1) / 2
    w = width[:, :, :, None] / 2 * _OMEGA
    g = np.broadcast_to(np.take_along_axis(G, j, axis=2)[:, :, :, None], y.shape)
    # the unused panels' nodes (weight 0) sit at the step's last node, so the nodes ascend along each step
    y = np.where((width > 0)[:, :, :, None], y, -np.inf).reshape(B, T, -1)
    y = np.maximum.accumulate(y, axis=2)
    y = np.where(np.isfinite(y), y, 0.0)
    return y, w.reshape(B, T, -1), g.reshape(B, T, -1)


def _same(L: np.ndarray, R: np.ndarray, nj: np.ndarray, kap: np.ndarray, mu: np.ndarray, sd: np.ndarray
          ) -> np.ndarray:
    """Per step, whether its intervals and their panel counts (so its nodes and weights), its source step's and
    its transition equal the previous step's in every row: then its kernel is the previous one."""
    T = L.shape[1]
    same = np.zeros(T, dtype=bool)
    if T > 2:
        eq = np.all((L[:, 1:] == L[:, :-1]) & (R[:, 1:] == R[:, :-1]) & (nj[:, 1:] == nj[:, :-1]), axis=(0, 2))
        par = np.all((kap[:, 2:] == kap[:, 1:-1]) & (mu[:, 2:] == mu[:, 1:-1]) & (sd[:, 2:] == sd[:, 1:-1]), axis=0)
        same[2:] = eq[1:] & eq[:-1] & par
    return same


def _prod(vals: np.ndarray, leaves: np.ndarray) -> np.ndarray:
    """Per row, the product of the leaf values of each row of ``leaves`` (-1: none)."""
    if leaves.shape[1] == 0:
        return np.ones((vals.shape[0], leaves.shape[0]))
    v = np.where(leaves[None] >= 0, vals[:, np.maximum(leaves, 0)], 1.0)
    return np.prod(v, axis=2)  # type: ignore[no-any-return]


def _eval(f: Formula | None, atoms: list[np.ndarray], dets: list[np.ndarray], shape: tuple[int, ...],
          empty: bool) -> np.ndarray:
    """A shape formula's truth from its positions' truth arrays (None: ``empty`` everywhere)."""
    if f is None:
        return np.full(shape, empty)
    match f:
        case AtomRef(p):
            return atoms[p]
        case DetRef(p):
            return dets[p]
        case Not(child):
            return ~_eval(child, atoms, dets, shape, empty)
        case And(children) | Or(children):
            vs = [_eval(c, atoms, dets, shape, empty) for c in children]
            return np.logical_and.reduce(vs) if isinstance(f, And) else np.logical_or.reduce(vs)
    raise AssertionError(f)


# --- structure (plan time)


def _sig(plan: Plan, node: int, memo: dict[int, tuple[float, Counter[int]] | None]) -> tuple[float, Counter[int]]:
    """A coefficient node as sign * prod(leaves)."""
    got = memo.get(node)
    if got is not None:
        return got
    sym = plan.sym
    op = sym.ops[node]
    if op == "const" and sym.attrs[node] in (1.0, -1.0):
        out: tuple[float, Counter[int]] = (float(sym.attrs[node]), Counter())  # type: ignore[arg-type]
    elif op == "neg":
        s, c = _sig(plan, sym.args[node][0], memo)
        out = (-s, c)
    elif op == "mul" and all(sym.levels[a] != RANDOM for a in sym.args[node]):
        s1, c1 = _sig(plan, sym.args[node][0], memo)
        s2, c2 = _sig(plan, sym.args[node][1], memo)
        out = (s1 * s2, c1 + c2)
    else:
        out = (1.0, Counter([node]))
    memo[node] = out
    return out



def step_ratios(plan: Plan, lins: dict[int, dict[int, int]], base: list[dict[int, int]],
                atom_steps: list[tuple[int, int]], memo: dict[int, tuple[float, Counter[int]] | None],
                cache: dict[tuple[int, int], Ratio | None]) -> tuple[dict[int, Ratio], list[Ratio]] | None:
    """Each atom's direction as a symbolic multiple of its step's base direction (lam, by atom id, from
    (atom, step) pairs) and each step's base as one of the step before's (kap; the first is 1); None when
    some direction is not such a multiple."""
    lam: dict[int, Ratio] = {}
    for a, t in atom_steps:
        u = base[t]
        r = _ONE if lins[a] is u or lins[a] == u else _ratio(plan, lins[a], u, memo, cache)
        if r is None:
            return None
        lam[a] = r
    kap: list[Ratio] = [_ONE]
    for t in range(1, len(base)):
        r = _ONE if base[t - 1].items() <= base[t].items() else _ratio(plan, base[t], base[t - 1], memo, cache)
        if r is None:
            return None
        kap.append(r)
    return lam, kap


def _ratio(plan: Plan, w: dict[int, int], u: dict[int, int], memo: dict[int, tuple[float, Counter[int]] | None],
           cache: dict[tuple[int, int], Ratio | None]) -> Ratio | None:
    """The symbolic ratio w / u over u's variables (one for all of them), or None."""
    got: Ratio | None = None
    for v, cu in u.items():
        cw = w.get(v)
        if cw is None:
            return None
        r = cache.get((cw, cu), _MISSING) if cw != cu else _ONE
        if r is _MISSING:
            r = _node_ratio(plan, cw, cu, memo)
            cache[(cw, cu)] = r
        if r is None or (got is not None and r != got):
            return None
        got = r
    return got


def _node_ratio(plan: Plan, cw: int, cu: int, memo: dict[int, tuple[float, Counter[int]] | None]) -> Ratio | None:
    """cw / cu as sign * prod(leaves), or None when cu's leaves are not among cw's."""
    su, lu = _sig(plan, cu, memo)
    sw, lw = _sig(plan, cw, memo)
    if any(lw[k] < n for k, n in lu.items()):
        return None
    return Ratio(su * sw, tuple(sorted((lw - lu).elements())))


_ONE = Ratio(1.0, ())
_MISSING = Ratio(0.0, (-1,))


def _is_until(m: dict[int, list[Formula]], goal: dict[int, list[Formula]]) -> bool:
    """Whether an OR (children by step) is "the goal was reached before step t, or a part of step t": its
    children at every step before its last are exactly the goal's children there, and the goal has none at a
    step before its last that it lacks."""
    last = max(m)
    if any(s >= last for s in m if s != last):
        return False
    return all(set(m.get(s, [])) == set(goal[s]) for s in goal if s < last) and all(s in goal for s in m if s < last)


def _padded(rows: list[tuple[int, ...]]) -> np.ndarray:
    width = max((len(r) for r in rows), default=0)
    out = np.full((len(rows), width), -1, dtype=np.int64)
    for i, r in enumerate(rows):
        out[i, :len(r)] = r
    return out


def _relabel(f: Formula, atom_pos: dict[int, int], det_pos: dict[int, int], memo: dict[int, Formula]) -> Formula:
    """f with atoms and det refs renumbered by first appearance (the step's shape)."""
    got = memo.get(id(f))
    if got is not None:
        return got
    match f:
        case AtomRef(i):
            out: Formula = AtomRef(atom_pos.setdefault(i, len(atom_pos)))
        case DetRef(n):
            out = DetRef(det_pos.setdefault(n, len(det_pos)))
        case Not(child):
            out = Not(_relabel(child, atom_pos, det_pos, memo))
        case And(children) | Or(children):
            out = junction(isinstance(f, And), [_relabel(c, atom_pos, det_pos, memo) for c in children])
    memo[id(f)] = out
    return out


def build(ctx: Context, comp: Component) -> MarkovChain | None:
    """A MarkovChain method for a component whose comparisons read a scalar Gauss-Markov state, else None."""
    plan = ctx.plan
    if plan.formula_only or len(comp.members) < MIN_CONJUNCTS:
        return None
    atoms = sorted(atom_set(comp.formula))
    if len(atoms) < 2 or any(plan.atoms[a].kind != Kind.GAUSS for a in atoms):
        return None
    bases, nodes, sym = plan.bases, plan.ir.nodes, plan.sym
    zeros = {i for i, op in enumerate(sym.ops) if op == "const" and sym.attrs[i] == 0.0}
    lins: dict[int, dict[int, int]] = {}
    supp: dict[int, frozenset[int]] = {}
    for a in atoms:
        lin = dict(plan.atoms[a].lin)
        if not zeros.isdisjoint(lin.values()):
            lin = {v: c for v, c in lin.items() if c not in zeros}
        if not lin:
            return None
        lins[a] = lin
        supp[a] = frozenset(lin)
    supports = sorted(set(supp.values()), key=len)
    if len(supports) < 2 or any(len(p) >= len(q) or not p < q for p, q in zip(supports, supports[1:])):
        return None
    if any(bases[v].family != "gaussian" or nodes[bases[v].draw].op != "gaussian" for v in supports[-1]):
        return None  # (nested: the last support holds every variable)
    T = len(supports)
    step_of_support = {s: t for t, s in enumerate(supports)}
    step_of_atom = {a: step_of_support[supp[a]] for a in atoms}
    tree, dag = tree_size(comp.formula, MAX_TREE)
    if tree > MAX_TREE:
        return None
    memo: dict[int, tuple[float, Counter[int]] | None] = {}
    cache: dict[tuple[int, int], Ratio | None] = {}
    base: list[dict[int, int]] = [{}] * T
    for a in atoms:  # the first atom (by id) of each step gives its direction
        if not base[step_of_atom[a]]:
            base[step_of_atom[a]] = lins[a]
    got = step_ratios(plan, lins, base, [(a, step_of_atom[a]) for a in atoms], memo, cache)
    if got is None:
        return None
    lam, kap = got
    # the conjuncts: per-step safe parts; at most one OR of per-step goal parts; "until" parts (an OR of the
    # goal parts of every earlier step and a part of one later step: required until the goal is reached)
    safe: list[list[Formula]] = [[] for _ in range(T)]
    goal: list[list[Formula]] = [[] for _ in range(T)]
    until: list[list[Formula]] = [[] for _ in range(T)]
    multi: list[dict[int, list[Formula]]] = []
    for i in comp.members:
        f = plan.conjuncts[i][0]
        steps = {step_of_atom[a] for a in atom_set(f)}
        if len(steps) == 1:
            safe[steps.pop()].append(f)
            continue
        g = nnf(f)
        if not isinstance(g, Or):
            return None
        by_step: dict[int, list[Formula]] = {}
        for child in g.children:
            cs = {step_of_atom[a] for a in atom_set(child)}
            if len(cs) != 1:
                return None
            by_step.setdefault(cs.pop(), []).append(child)
        multi.append(by_step)
    reach = bool(multi)
    if multi:
        found = next((k for k in range(len(multi)) if all(_is_until(m, multi[k]) for j, m in enumerate(multi)
                                                          if j != k)), None)
        if found is None:
            return None
        for t, children in multi[found].items():
            goal[t] = children
        for j, m in enumerate(multi):
            if j != found:
                last = max(m)
                until[last].append(m[last][0] if len(m[last]) == 1 else Or(tuple(m[last])))
    # step shapes, grouped
    keys: dict[object, int] = {}
    members: list[tuple[list[int], list[list[int]], list[list[int]]]] = []
    shapes: list[tuple[Formula | None, Formula | None, Formula | None, tuple[str, ...]]] = []
    for t in range(T):
        atom_pos: dict[int, int] = {}
        det_pos: dict[int, int] = {}
        rl: dict[int, Formula] = {}
        sf = None if not safe[t] else _relabel(safe[t][0] if len(safe[t]) == 1 else And(tuple(safe[t])),
                                               atom_pos, det_pos, rl)
        gf = None if not goal[t] else _relabel(goal[t][0] if len(goal[t]) == 1 else Or(tuple(goal[t])),
                                               atom_pos, det_pos, rl)
        uf = None if not until[t] else _relabel(until[t][0] if len(until[t]) == 1 else And(tuple(until[t])),
                                                atom_pos, det_pos, rl)
        order = sorted(atom_pos, key=atom_pos.__getitem__)
        ops = tuple(plan.atoms[a].op for a in order)
        key = (sf, gf, uf, ops)
        if key not in keys:
            keys[key] = len(members)
            members.append(([], [], []))
            shapes.append((sf, gf, uf, ops))
        mem = members[keys[key]]
        mem[0].append(t)
        mem[1].append(order)
        mem[2].append(sorted(det_pos, key=det_pos.__getitem__))
    index = {a: k for k, a in enumerate(atoms)}
    groups = []
    for (ts, ats, dts), (sf, gf, uf, ops) in zip(members, shapes):
        groups.append(StepGroup(np.array(ts, dtype=np.int64),
                                np.array([[index[a] for a in row] for row in ats], dtype=np.int64).reshape(len(ts), -1),
                                np.array(dts, dtype=np.int64).reshape(len(ts), -1), ops, sf, gf, uf))
    fresh: list[list[int]] = [sorted(supports[0])] + [sorted(supports[t] - supports[t - 1]) for t in range(1, T)]
    fc = _padded([tuple(base[t][v] for v in fresh[t]) for t in range(T)])
    fm = _padded([tuple(bases[v].mean for v in fresh[t]) for t in range(T)])
    fv = _padded([tuple(bases[v].args[0] for v in fresh[t]) for t in range(T)])
    pa = [plan.atoms[a] for a in atoms]

    def make_fallback() -> PlanBounds:
        conj = [plan.conjuncts[i] for i in comp.members]
        sub = replace(plan, formula=And(tuple(f for f, _ in conj)), conjuncts=conj, negated=False, formula_only=True)
        return ctx.plan_bounds(sub)

    return MarkovChain(
        plan, T, reach,
        thr=np.array([a.threshold for a in pa], dtype=np.int64),
        mag=np.array([a.mag for a in pa], dtype=np.int64),
        lam_sign=np.array([lam[a].sign for a in atoms]),
        lam_leaves=_padded([lam[a].leaves for a in atoms]),
        atom_step=np.array([step_of_atom[a] for a in atoms], dtype=np.int64),
        kap_sign=np.array([k.sign for k in kap]),
        kap_leaves=_padded([k.leaves for k in kap]),
        fc=fc, fm=fm, fv=fv, groups=groups, make_fallback=make_fallback)
