"""Order-2 Gauss-Markov chains along a loop: a component whose comparisons read a scalar Y_t of a coupled 2-D
linear-Gaussian state (a double integrator p += v dt, v += noise; a PD controller; an AR(2) process; any 2-D
linear dynamics with one noise input whose constraint reads one direction) in; certified bounds on Pr(every
step's predicate holds) out, by a recursion of sub-densities of (Y_t, Y_{t-1}) on Gauss-Legendre nodes with a
proven remainder.

Why order 2. With noise on one input only, the 2-D state (p, v) has a singular transition kernel, but the pair
(Y_t, Y_{t-1}) of the observed direction is a non-singular Markov state when the system is observable:
Y_t = a_t Y_{t-1} + b_t Y_{t-2} + W_t with W_t Gaussian and independent of the past (p_t = 2 p_{t-1} - p_{t-2} +
dt^2 a_t for the double integrator). The corridor edges are then lines y_t = c and y_{t-1} = c of the grid, so
tensor-product panels between the breaks integrate smooth functions only (the same grid in (p, v) would cut the
discontinuities p - dt v = c at a slant).

Structure. Plan time: every atom of the component is a Gaussian comparison whose linear part lives on one of
T >= 3 strictly nested supports S_0 < ... < S_{T-1} of scalar Gaussian draws; each conjunct reads one step. Query
time, per row, from the coefficient values: Y_t = d_t . Z (d_t the first atom's coefficient vector of step t) and
a_t, b_t the least-squares fit (variance metric) of d_t's part on S_{t-1} by d_{t-1}, d_{t-2}. Then, exactly,
Y_t = a_t Y_{t-1} + b_t Y_{t-2} + W_t + R_t with W_t = d_t|F_t . Z ~ N(mu_t, s_t^2) (F_t = S_t - S_{t-1}: fresh
draws, independent of everything before) and a residual R_t = r_t . Z over S_{t-1} (zero for an order-2 chain;
rounding-sized where the program's coefficients were rounded; large where it is not a chain, e.g. a PD loop's
moving-average term: those rows get the fallback). Atom j of step t reads lam_j Y_t + E_j, lam_j =
<c_j, d_t> / <d_t, d_t>, E_j = (c_j - lam_j d_t) . Z. Every coefficient used is a given value (no recomputed
chain vector, whose rounding bound would compound |a| + |b| per step).

Recursion (0-based steps). F_1(y, x) = A_1(y) A_0(x) phi(x; mu_0, s_0) phi(y - a_1 x - mu_1; s_1) and
F_t(y, x) = A_t(y) A_{t-1}(x) int F_{t-1}(x, z) phi(y - a_t x - b_t z - mu_t; s_t) dz; Pr = int int F_{T-1}.
Each step's true set is cut into elementary intervals between the breaks, clipped to the window m_t +- K s_t of
Y_t's exact marginal, each cut into equal panels with a 6-node Gauss-Legendre rule; the recursion carries a
lower and an upper bound of F_t at every node pair.

Soundness.
(1) Quadrature remainder. For t >= 2 the integrand in z, g(z) = F_{t-1}(x, z) phi_t(y - a_t x - b_t z - mu_t),
is on each elementary interval of step t-2 a mixture, by a measure of mass <= 1 (F_{t-3}(u, r) du dr, or
phi_0(u) du, or a point mass), of products of three Gaussian factors in z: phi_{t-2}(z - a u - b r - mu),
phi_{t-1}(x - a_{t-1} z - b_{t-1} u - mu) and phi_t(...). Such a product is C exp(-tau (z - z0)^2 / 2) with
tau_t = 1/s_{t-2}^2 + a_{t-1}^2/s_{t-1}^2 + b_t^2/s_t^2 (a_0 = 0) and C <= (2 pi)^-3/2 / (s_{t-2} s_{t-1} s_t), so
|g^(n)| <= C tau^(n/2) e_n with Cramer's e_n <= 1.086435 sqrt(n!). The m-point Gauss-Legendre error on a panel
of width H is at most H^(2m+1) (m!)^4 / ((2m+1) ((2m)!)^3) sup |g^(2m)|. The final double integral: inner in
x = y_{T-2} (two factors: tau = 1/s_{T-2}^2 + a_{T-1}^2/s_{T-1}^2, C = 1/(2 pi s_{T-2} s_{T-1})), outer in y (one
factor, tau = 1/s_{T-1}^2). The weights and the kernel are positive, so lower (upper) bounds at the nodes minus
(plus) the summed remainder are lower (upper) bounds at the next step's nodes (lower ones clipped at 0).
(2) Windows. Pr(all A_t) <= Pr(all A_t, Y_t in W_t) + sum_t Pr(Y_t not in W_t) (exact Gaussian tails of
N(d_t . mean, |d_t|^2), with the window shrunk by the rounding of these sums and of its ends); the lower recursion
drops the mass outside the windows (>= 0).
(3) Residuals, model mismatch and the program's rounding. The true transition density of Y_t given the past is
phi_t(y - a x - b z - mu - R_t), so the true F_t is the nominal recursion's image of the true F_{t-1} plus
Delta_t(y, x) with |Delta_t| <= sup |phi_t'| p_{t-1}(x) E[|R_t| | Y_{t-1} = x]. (Y_{t-1}, R_t) is jointly Gaussian,
so inside the window (|x - m| <= K sd) that conditional mean is at most |E R_t| + (K + 1) sd(R_t) <= rho_t =
|r_t . mean| + 30 sd(R_t) (r_t bounded above with its rounding), and p_{t-1} <= 1 / (s_{t-1} sqrt(2 pi)) (W_{t-1}
is independent of S_{t-2}): each node's bounds widen by rho_t e^-1/2 / (2 pi s_t^2 s_{t-1}). R_{t-1}'s dependence
on W_{t-2} (regression slope <= sd(R_{t-1}) / s_{t-2}, the rest independent) tilts the middle factor of (1):
|a_{t-1}| is replaced by |a_{t-1}| + sd(R_{t-1}) / s_{t-2} in tau. With probability >= 1 - 2 Phi(-30) per atom,
|E_j| <= |e_j . mean| + 30 sd(E_j) (both bounded above with the rounding of the subtraction), so
each break b_j = thr_j / lam_j moves by at most delta_j in Y's units; delta_j also holds the program's rounding of
its comparison (Atom.mag, 64 eps relative, as markov.py) and of its state (16 eps (t+2)^2 times the largest
window magnitude so far: an order-2 chain carries an early error along its impulse response, linear in t for a
double integrator). Pr(Y_t within delta_j of b_j) <= 2 delta_j / (sd sqrt(2 pi)) is subtracted from the lower and
added to the upper bound; away from these bands a representative point decides the step's predicate exactly.
(4) Floating point. Each kernel value exp(-z^2/2) / (s sqrt(2 pi)) is computed with relative error at most
g_t = 400 eps R_t + (1600 (n_t + 2) + N + 30) eps (R_t: the largest |y| + |a x| + |b z| + |mu| over s at that
step; n_t fresh draws summed into mu_t and s_t, N nodes summed per value), so the lower bound is multiplied by
1 - 2 sum g and the upper by 1 + 2 sum g (rows
where the sum exceeds 1e-3 or whose magnitudes leave [1e-80, 1e80] go to the built-in bound, with a note).
Node positions move by 4 eps (|left| + |right|): the first-derivative bound times the length is added to the
remainder; underflowed kernel values are below 1e-300 each. ``formula.SLACK`` is subtracted at the end.
(5) Fallback. At the first level, rows left wider than FALLBACK_WIDTH also get the orchestrator's bound of the
same conjuncts (a sub-plan this builder declines: the other methods and the built-in kinds, first level); both
are pairs of lower bounds, so their maxima are.

Work. A step costs N_t N_{t-1} N_{t-2} kernel values; the work is estimated before allocating and capped
(coarser panels at the first level, then the built-in bound with a note when even those cost too much: the
common case for a double integrator whose per-step noise is tiny against its corridor, see the notes).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import special

from .. import diagnostics as D
from . import markov
from .formula import SLACK, And, Formula, Kind, atom_set, tree_size
from .methods import Bounds, Component, Context, PlanBounds, tighten_with

EPS = 2.0**-53
GL_M = 6
_XI, _OMEGA = np.polynomial.legendre.leggauss(GL_M)
GL_C = math.factorial(GL_M) ** 4 / ((2 * GL_M + 1) * math.factorial(2 * GL_M) ** 3)
CRAMER = 1.086435
E_2M = CRAMER * math.sqrt(math.factorial(2 * GL_M)) * (1 + 1e-9)
E_1 = CRAMER * (1 + 1e-9)
RATIOS = (2.0, 1.4, 0.95)  # panel width times sqrt(tau), per level
COARSEST = 3.2  # the first level may coarsen to this ratio to fit its work
K_WINDOW = 8.5
K_MISMATCH = 30.0  # |E_j - mean| <= 30 sd outside a probability 2 Phi(-30) < 1e-196
MISMATCH_TAIL = 1e-196
MAX_MISMATCH = 1e-7  # rows whose largest break move exceeds this (in marginal sds) are not chains
MAX_RESIDUAL = 1e-6  # ... or whose largest transition residual exceeds this (in innovation sds)
MAX_PANELS = 400
MAX_WORK = 40_000_000  # kernel values at one level, all rows
LEVEL0_WORK = 12_000_000
BATCH_ROWS = 8  # a batch's first level may do this many rows' LEVEL0_WORK: up to 8 rows, each as if alone
CHUNK_DOUBLES = 6_000_000
MAX_DENSE = 4_000_000  # coefficient-matrix entries (rows x atoms x draws) built at once (atoms x draws: at most)
MAX_TREE = 200_000
MIN_CONJUNCTS = 3
MIN_STEPS = 3
MODERATE = 1e80
MAX_RHO = 1e-3
FALLBACK_WIDTH = 0.05
SQ2PI = math.sqrt(2 * math.pi)
_DECLINE = "_markov2_declines"  # set on the fallback's sub-plan: this builder does not take its component


@dataclass
class StepGroup:
    """Steps whose predicates share one shape: their indices, atom and det nodes by position."""

    steps: np.ndarray  # (Tg,)
    atoms: np.ndarray  # (Tg, na) atom indices (into the method's atom arrays)
    dets: np.ndarray  # (Tg, nd) det node ids
    ops: tuple[str, ...]
    safe: Formula | None  # AtomRef(pos) / DetRef(pos) leaves; None: true


@dataclass
class Chain2:
    """A component bounded by the order-2 Gauss-Markov recursion (see the module docstring)."""

    T: int
    V: int  # draws (columns), ordered by the step that introduces them
    col_start: np.ndarray  # (T + 1,) first column of each step's fresh draws
    means: np.ndarray  # (V,) mean nodes
    variances: np.ndarray  # (V,) variance nodes
    atom_rows: np.ndarray  # (P,) atom index of each (atom, coefficient) pair
    atom_cols: np.ndarray  # (P,) its column
    atom_coef: np.ndarray  # (P,) its coefficient node
    atom_step: np.ndarray  # (A,)
    base_atom: np.ndarray  # (T,) the atom giving each step's direction
    thr: np.ndarray  # (A,)
    mag: np.ndarray  # (A,) (-1: none)
    groups: list[StepGroup]
    make_fallback: Callable[[], PlanBounds]
    fresh_max: int = 1  # the most fresh draws of one step
    name: str = "markov2"
    levels: int = len(RATIOS)
    fallback: PlanBounds | None = None
    _costly: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))

    def bounds(self, vals: np.ndarray, notes: set[str], level: int) -> Bounds:
        """Lower bounds on Pr(component true) and Pr(component false), one per row of vals; at the first level,
        rows left wide also get the built-in bound of the same conjuncts (the better lower bound each side)."""
        B = vals.shape[0]
        p, q = np.zeros(B), np.zeros(B)
        A = len(self.atom_step)
        step = 1 if B <= BATCH_ROWS else max(1, MAX_DENSE // max(1, A * self.V))  # (a small batch: each row
        self._costly = np.zeros(B, dtype=bool)                                    # on its own grid, as if alone)
        with np.errstate(all="ignore"):
            for s0 in range(0, B, step):
                rows = slice(s0, s0 + step)
                p[rows], q[rows], self._costly[rows] = self._bounds(vals[rows], notes, level)
        if level == 0:  # no finer level is worth asking for when the first could not run on any row
            self.levels = 1 if self._costly.all() else len(RATIOS)
        wide = (1.0 - p - q) > FALLBACK_WIDTH
        if level == 0 and wide.any():
            if self.fallback is None:
                self.fallback = self.make_fallback()
            lo, hi, sub_notes = self.fallback(vals[wide])
            tighten_with(p, q, wide, lo, hi)
            notes.update(sub_notes)
        return p, q

    # --- the chain's coefficients, per row
    def _model(self, vals: np.ndarray) -> dict[str, np.ndarray]:
        B, T, V, A = vals.shape[0], self.T, self.V, len(self.atom_step)
        var = vals[:, self.variances]
        mean = vals[:, self.means]
        bad = ~(np.isfinite(var).all(axis=1) & (var >= 0).all(axis=1) & np.isfinite(mean).all(axis=1))
        var = np.where(bad[:, None], 1.0, var)
        mean = np.where(bad[:, None], 0.0, mean)
        C = np.zeros((B, A, V))
        C[:, self.atom_rows, self.atom_cols] = vals[:, self.atom_coef]
        bad |= ~np.isfinite(C).all(axis=(1, 2))
        C = np.where(bad[:, None, None], 0.0, C)
        cs = self.col_start
        d = C[:, self.base_atom]  # (B, T, V): Y_t = d_t . Z
        # old parts (on S_{t-1}) regressed on d_{t-1} (t = 1) or on d_{t-1}, d_{t-2} (t >= 2), all steps at once
        old = d * (np.arange(V)[None, :] < cs[:T, None])[None]  # cs[0] = 0: step 0 has no old part
        vw = var[:, None, :]
        u, w = d[:, :-1], d[:, :-2]
        uu = np.sum(u * u * vw, axis=2)  # (B, T-1), for t = 1..T-1
        du = np.sum(old[:, 1:] * u * vw, axis=2)
        a1 = np.where(uu > 0, du / np.where(uu > 0, uu, 1.0), 0.0)
        ww = np.sum(w * w * vw, axis=2)  # (B, T-2), for t = 2..T-1
        uw = np.sum(u[:, 1:] * w * vw, axis=2)
        dw = np.sum(old[:, 2:] * w * vw, axis=2)
        uu2, du2 = uu[:, 1:], du[:, 1:]
        det = uu2 * ww - uw * uw
        ok = det > 1e-12 * uu2 * ww
        sdet = np.where(ok, det, 1.0)
        a = np.zeros((B, T))
        b = np.zeros((B, T))
        a[:, 1:] = a1
        a[:, 2:] = np.where(ok, (du2 * ww - dw * uw) / sdet, a1[:, 1:])
        b[:, 2:] = np.where(ok, (dw * uu2 - du2 * uw) / sdet, 0.0)
        au = np.zeros((B, T, V))
        bw = np.zeros((B, T, V))
        au[:, 1:] = a[:, 1:, None] * u
        bw[:, 2:] = b[:, 2:, None] * w
        rr = np.abs(old - au - bw) + 4 * EPS * (np.abs(old) + np.abs(au) + np.abs(bw))  # |R_t|'s coefficients
        rr[:, 0] = 0.0
        grow = 1 + (V + 4) * EPS
        sig_r = np.sqrt(np.sum(rr * rr * var[:, None, :], axis=2)) * grow
        rho_r = (np.sum(rr * np.abs(mean[:, None, :]), axis=2) * grow + K_MISMATCH * sig_r) * (1 + 1e-9)
        # innovations: each step's fresh part (copied exactly)
        steps = np.arange(T)
        colstep = np.repeat(steps, np.diff(cs))
        fc = np.where((colstep[None, :] == steps[:, None])[None], d, 0.0)
        mu = np.sum(fc * mean[:, None, :], axis=2)
        mu_abs = np.sum(np.abs(fc * mean[:, None, :]), axis=2) * (V + 2)
        sig = np.sqrt(np.sum(fc * fc * var[:, None, :], axis=2))
        bad |= ~(sig > 0).all(axis=1) | ~np.isfinite(a).all(axis=1) | ~np.isfinite(b).all(axis=1)
        # exact marginals of Y_t, with their rounding
        M = np.sum(d * mean[:, None, :], axis=2)
        dM = np.sum(np.abs(d * mean[:, None, :]), axis=2) * (V + 2) * EPS
        S_mid = np.sqrt(np.sum(d * d * var[:, None, :], axis=2))
        S_hi, S_lo = S_mid * grow, S_mid * (1 - (V + 4) * EPS)
        bad |= ~(S_lo > 0).all(axis=1)
        # atoms: lam_j and the mismatch's break move
        st = self.atom_step
        cj = d[:, st]  # (B, A, V)
        num = np.sum(C * cj * var[:, None, :], axis=2)
        den = np.sum(cj * cj * var[:, None, :], axis=2)
        lam = num / np.where(den > 0, den, 1.0)
        bad |= ~np.isfinite(lam).all(axis=1) | (lam == 0).any(axis=1)
        lam_safe = np.where(lam == 0, 1.0, lam)
        e = np.abs(C - lam[:, :, None] * cj) + 4 * EPS * (np.abs(C) + np.abs(lam[:, :, None] * cj))
        e_sd = np.sqrt(np.sum(e * e * var[:, None, :], axis=2)) * grow
        e_mean = np.sum(e * np.abs(mean[:, None, :]), axis=2) * grow
        move = (e_mean + K_MISMATCH * e_sd) / np.abs(lam_safe)
        S_at = np.where(S_lo[:, st] > 0, S_lo[:, st], 1.0)
        sg = np.where(sig > 0, sig, 1.0)
        chain = (np.max(move / S_at, axis=1, initial=0.0) <= MAX_MISMATCH) \
            & (np.max(rho_r / sg, axis=1, initial=0.0) <= MAX_RESIDUAL)
        # |a_t| widened by the residual's dependence on the previous step's noise (see the docstring)
        sg_prev = np.concatenate([np.ones((B, 1)), sg[:, :-1]], axis=1)
        a_eff = np.abs(a) + sig_r / sg_prev
        return dict(bad=bad, chain=chain, mu_abs=mu_abs, a=a, b=b, a_eff=a_eff, rho_r=rho_r, mu=mu, sig=sig, M=M,
                    dM=dM, S_mid=S_mid, S_hi=S_hi, S_lo=S_lo, lam=lam, move=move)

    def _bounds(self, vals: np.ndarray, notes: set[str], level: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(p_lo, q_lo, too costly) for some rows."""
        B, T = vals.shape[0], self.T
        m = self._model(vals)
        bad = m["bad"]
        if (~m["chain"] & ~bad).any():
            notes.add(D.markov2_not_a_chain())
        bad = bad | ~m["chain"]
        if bad.all():
            if m["chain"].all():
                notes.add(D.markov_row_unbounded())
            return np.zeros(B), np.zeros(B), np.ones(B, dtype=bool)
        a, bb, mu, sig, lam = m["a"], m["b"], m["mu"], m["sig"], m["lam"]
        M, dM, S_mid, S_hi, S_lo = m["M"], m["dM"], m["S_mid"], m["S_hi"], m["S_lo"]
        thr = vals[:, self.thr]
        mag = np.where(self.mag[None, :] >= 0, np.abs(vals[:, np.maximum(self.mag, 0)]), 0.0)
        big = np.concatenate([np.abs(M) + K_WINDOW * S_mid, sig, np.abs(a), np.abs(bb), np.abs(mu)], axis=1)
        nz = np.where(big == 0, 1.0, big)
        bad |= ~np.isfinite(big).all(axis=1) | (nz.max(axis=1) > MODERATE) | (nz.min(axis=1) < 1.0 / MODERATE) \
            | np.isnan(thr).any(axis=1) | ~np.isfinite(mag).all(axis=1)
        sd = np.where(bad[:, None], 1.0, sig)
        S_mid = np.where(bad[:, None], 1.0, S_mid)
        S_hi = np.where(bad[:, None], 1.0, S_hi)
        S_lo = np.where(bad[:, None], 1.0, S_lo)
        M = np.where(bad[:, None], 0.0, M)
        dM = np.where(bad[:, None], 0.0, dM)
        a = np.where(bad[:, None], 0.0, a)
        bb = np.where(bad[:, None], 0.0, bb)
        mu = np.where(bad[:, None], 0.0, mu)
        lam = np.where(bad[:, None], 1.0, lam)
        w_lo, w_hi = M - K_WINDOW * S_mid, M + K_WINDOW * S_mid
        k_eff = (K_WINDOW * S_mid * (1 - 4 * EPS) - dM - 2 * EPS * (np.abs(M) + K_WINDOW * S_mid)) / S_hi
        escapes = np.sum(2.0 * special.ndtr(-k_eff), axis=1)
        # breaks and their bands
        st = self.atom_step
        b = thr / lam
        b = np.where(np.isfinite(b), b, M[:, st])
        X = np.abs(M) + K_WINDOW * S_mid
        Xrun = np.maximum.accumulate(X, axis=1)
        steps = np.arange(T)
        prog = 16 * EPS * (steps[None, :] + 2.0) ** 2 * Xrun
        delta = m["move"] + 64 * EPS * (np.abs(b) + (mag + np.abs(thr)) / np.abs(lam)) + prog[:, st]
        delta = np.where(bad[:, None], 0.0, delta) * (1 + 1e-9)
        band = np.minimum(2.0 * delta / (S_lo[:, st] * SQ2PI), 1.0)
        bands = np.sum(band, axis=1) + (len(st) + T) * MISMATCH_TAIL
        bad |= ~np.isfinite(bands)
        # intervals per step: (B, T, J)
        parts = [(g, _intervals(g, vals, lam, thr, b, w_lo, w_hi)) for g in self.groups]
        Jm = max(x[0].shape[2] for _, x in parts)
        L, R = np.zeros((B, T, Jm)), np.zeros((B, T, Jm))
        for g, (lg, rg) in parts:
            j = lg.shape[2]
            L[:, g.steps, :j], R[:, g.steps, :j] = lg, rg
        L = np.where(bad[:, None, None], 0.0, L)
        R = np.where(bad[:, None, None], 0.0, R)
        # tau per step (the integration over step t's nodes happens at step t + 2; the last two steps' at the end)
        prec = 1.0 / sd**2
        a_eff = np.where(bad[:, None], 0.0, m["a_eff"])
        a_next = np.concatenate([a_eff[:, 1:], np.zeros((B, 1))], axis=1)
        b_next2 = np.concatenate([bb[:, 2:], np.zeros((B, 2))], axis=1)
        p_next = np.concatenate([prec[:, 1:], np.zeros((B, 1))], axis=1)
        p_next2 = np.concatenate([prec[:, 2:], np.zeros((B, 2))], axis=1)
        sd_next = np.concatenate([sd[:, 1:], np.ones((B, 1))], axis=1)
        sd_next2 = np.concatenate([sd[:, 2:], np.ones((B, 2))], axis=1)
        tau = prec + a_next**2 * p_next + b_next2**2 * p_next2
        c0 = 1.0 / ((2 * math.pi) ** 1.5 * sd * sd_next * sd_next2)
        # the last two steps: T-2 (two factors) and T-1 (one factor)
        tau[:, T - 2] = prec[:, T - 2] + a_eff[:, T - 1] ** 2 * prec[:, T - 1]
        c0[:, T - 2] = 1.0 / (2 * math.pi * sd[:, T - 2] * sd[:, T - 1])
        tau[:, T - 1] = prec[:, T - 1]
        c0[:, T - 1] = 1.0 / (SQ2PI * sd[:, T - 1])
        rt = np.sqrt(tau)
        ln = R - L
        scaled = ln * rt[:, :, None]
        ratio = RATIOS[min(level, len(RATIOS) - 1)]
        for _ in range(8):
            nj = np.where(ln > 0, np.clip(np.ceil(scaled / ratio), 1.0, MAX_PANELS), 0.0)
            P = int(np.max(np.sum(nj, axis=2), initial=1.0))
            N = P * GL_M
            work = B * (T - 2) * float(N) ** 3
            if level > 0 or work <= LEVEL0_WORK * min(B, BATCH_ROWS) or ratio >= COARSEST:
                break
            ratio = min(COARSEST, ratio * 1.1 * (work / (LEVEL0_WORK * min(B, BATCH_ROWS))) ** (1 / 3))
        if np.max(np.ceil(scaled / ratio), initial=0.0) > MAX_PANELS:
            notes.add(D.markov_panels_capped(MAX_PANELS))
        if work > max(MAX_WORK, LEVEL0_WORK * min(B, BATCH_ROWS) if level == 0 else 0) or N**3 > CHUNK_DOUBLES:
            notes.add(D.markov2_too_costly(level + 1, work))
            return np.zeros(B), np.zeros(B), np.ones(B, dtype=bool)
        H = np.where(nj > 0, ln / np.maximum(nj, 1.0), 0.0)
        r13 = np.sum(nj * (H * rt[:, :, None]) ** (2 * GL_M + 1), axis=2)
        length = np.sum(ln, axis=2)
        pos = np.max(np.abs(L) + np.abs(R), axis=2, initial=0.0)
        E = (GL_C * r13 * E_2M / rt + length * rt * E_1 * 4 * EPS * pos + 1e-300 * length) * c0 * (1 + 1e-9)
        # floating point
        wmax = np.maximum(np.abs(w_lo), np.abs(w_hi))
        prev = np.concatenate([np.zeros((B, 1)), wmax[:, :-1]], axis=1)
        prev2 = np.concatenate([np.zeros((B, 2)), wmax[:, :-2]], axis=1)
        Rm = (wmax + np.abs(a) * prev + np.abs(bb) * prev2 + np.abs(mu) + m["mu_abs"]) / sd
        rho = 2.0 * np.sum(400 * EPS * Rm + (1600 * (self.fresh_max + 2) + N + 30) * EPS, axis=1)
        bad |= ~(rho <= MAX_RHO) | ~np.isfinite(E).all(axis=1)
        E = np.where(bad[:, None], 0.0, E)
        # the residual R_t moves each step's kernel by at most rho_r: times sup |phi_t'| and the density of Y_{t-1}
        sd_prev = np.concatenate([np.ones((B, 1)), sd[:, :-1]], axis=1)
        Es = m["rho_r"] * math.exp(-0.5) / (2 * math.pi * sd * sd * sd_prev) * (1 + 1e-9)
        Es[:, 0] = 0.0
        Es = np.where(bad[:, None], 0.0, Es)
        bad |= ~np.isfinite(Es).all(axis=1)
        lo_mass, hi_mass = np.zeros(B), np.ones(B)
        rows_per = max(1, CHUNK_DOUBLES // max(1, N**3))
        for s0 in range(0, B, rows_per):
            rows = slice(s0, s0 + rows_per)
            y, w = _nodes(L[rows], H[rows], nj[rows], P)
            lo_mass[rows], hi_mass[rows] = _run(y, w, a[rows], bb[rows], mu[rows], sd[rows], E[rows], Es[rows])
        lower = lo_mass * (1 - rho) - bands - SLACK
        upper = hi_mass * (1 + rho) + bands + escapes + SLACK
        if bad.any():
            notes.add(D.markov_row_unbounded())
        if np.max(np.where(bad, 0.0, bands), initial=0.0) > 1e-6:
            notes.add(D.markov_rounding_band(min(1.0, float(np.max(np.where(bad, 0.0, bands))))))
        p_lo = np.where(bad, 0.0, np.clip(lower, 0.0, 1.0))
        q_lo = np.where(bad | ~np.isfinite(upper), 0.0, np.clip(1.0 - upper, 0.0, 1.0))
        return p_lo, q_lo, bad


def _same_step(y: np.ndarray, w: np.ndarray, a: np.ndarray, b: np.ndarray, mu: np.ndarray, sd: np.ndarray,
               t: int) -> bool:
    """Whether step t's kernel equals step t-1's (nodes of t, t-1, t-2 and the transition, in every row)."""
    if t < 3:
        return False
    return (np.array_equal(y[:, t - 2:t + 1], y[:, t - 3:t]) and np.array_equal(w[:, t - 2], w[:, t - 3])
            and np.array_equal(a[:, t], a[:, t - 1]) and np.array_equal(b[:, t], b[:, t - 1])
            and np.array_equal(mu[:, t], mu[:, t - 1]) and np.array_equal(sd[:, t], sd[:, t - 1]))


def _run(y: np.ndarray, w: np.ndarray, a: np.ndarray, b: np.ndarray, mu: np.ndarray, sd: np.ndarray,
         E: np.ndarray, Es: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The recursion on nodes y, weights w (B, T, N): (lower, upper) on the final mass. F is (B, j, i, 2): the node
    of the current step, of the previous one, then (lower, upper)."""
    B, T, N = y.shape
    sgn = np.array([-1.0, 1.0])
    z0 = (y[:, 0] - mu[:, :1]) / sd[:, :1]
    f0 = np.exp(-0.5 * z0 * z0) / (sd[:, :1] * SQ2PI)  # (B, i)
    z1 = (y[:, 1, :, None] - a[:, 1, None, None] * y[:, 0, None, :] - mu[:, 1, None, None]) / sd[:, 1, None, None]
    F = np.exp(-0.5 * z1 * z1) / (sd[:, 1, None, None] * SQ2PI) * f0[:, None, :]  # (B, j, i)
    F = np.repeat(F[..., None], 2, axis=3)
    F += Es[:, 1, None, None, None] * sgn
    np.maximum(F[..., 0], 0.0, out=F[..., 0])
    K = None
    for t in range(2, T):
        if K is None or not _same_step(y, w, a, b, mu, sd, t):
            # K[b, i, j, k]: y_j of step t, y_i of step t-1, y_k of step t-2
            d = y[:, t, None, :] - a[:, t, None, None] * y[:, t - 1, :, None] - mu[:, t, None, None]  # (B, i, j)
            z = (d[:, :, :, None] - b[:, t, None, None, None] * y[:, t - 2, None, None, :]) / sd[:, t, None, None, None]
            K = np.exp(-0.5 * z * z)
            K *= (w[:, t - 2, None, None, :] / (sd[:, t, None, None, None] * SQ2PI))
        G = np.matmul(K, F)  # (B, i, j, 2) = sum_k K[b, i, j, k] F[b, i, k, :]
        F = np.ascontiguousarray(np.swapaxes(G, 1, 2))  # (B, j, i, 2)
        F += (E[:, t - 2] + Es[:, t])[:, None, None, None] * sgn
        np.maximum(F[..., 0], 0.0, out=F[..., 0])
    inner = np.einsum("bjic,bi->bjc", F, w[:, T - 2])
    inner += E[:, T - 2, None, None] * sgn
    np.maximum(inner[..., 0], 0.0, out=inner[..., 0])
    mass = np.einsum("bjc,bj->bc", inner, w[:, T - 1])
    e = E[:, T - 1]
    return np.maximum(mass[:, 0] - e, 0.0), mass[:, 1] + e


def _nodes(L: np.ndarray, H: np.ndarray, nj: np.ndarray, P: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights on nj panels of width H from each interval's left end L (B, T, J), P
    panels per step (the unused ones of zero width): (B, T, P m) arrays."""
    B, T, J = L.shape
    if J == 0:
        zero = np.zeros((B, T, P * GL_M))
        return zero, zero
    start = np.cumsum(nj, axis=2) - nj
    k = np.arange(P, dtype=float)
    j = np.sum(k[None, None, :, None] >= start[:, :, None, :], axis=3) - 1
    j = np.clip(j, 0, J - 1)
    left = np.take_along_axis(L, j, axis=2) + (k - np.take_along_axis(start, j, axis=2)) * np.take_along_axis(H, j, axis=2)
    width = np.where(k < np.sum(nj, axis=2, keepdims=True), np.take_along_axis(H, j, axis=2), 0.0)
    y = left[:, :, :, None] + width[:, :, :, None] * (_XI + 1) / 2
    w = width[:, :, :, None] / 2 * _OMEGA
    return y.reshape(B, T, -1), w.reshape(B, T, -1)


def _intervals(g: StepGroup, vals: np.ndarray, lam: np.ndarray, thr: np.ndarray, b: np.ndarray, w_lo: np.ndarray,
               w_hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per row and step of a group, its true elementary intervals clipped to the window, compacted: (B, Tg, J)."""
    bg, truth, dets, shape = markov.step_truths(g.atoms, g.ops, g.dets, vals, lam, thr, b)
    safe = markov._eval(g.safe, truth, dets, shape, True)
    left, right, _ = markov.safe_intervals(bg, safe, w_lo[:, g.steps], w_hi[:, g.steps])
    return left, right


def build(ctx: Context, comp: Component) -> Chain2 | None:
    """A Chain2 method for a component whose comparisons read one direction per step of nested supports of
    scalar Gaussian draws (an order-2 chain is checked per row at query time), else None."""
    plan = ctx.plan
    if plan.formula_only or len(comp.members) < MIN_CONJUNCTS or getattr(plan, _DECLINE, False):
        return None
    atoms = sorted(atom_set(comp.formula))
    if len(atoms) < 2 or any(plan.atoms[a].kind != Kind.GAUSS for a in atoms):
        return None
    bases, nodes, sym = plan.bases, plan.ir.nodes, plan.sym
    zeros = {i for i, op in enumerate(sym.ops) if op == "const" and sym.attrs[i] == 0.0}
    lins: dict[int, dict[int, int]] = {}
    supp: dict[int, frozenset[int]] = {}
    for a in atoms:
        lin = {v: c for v, c in plan.atoms[a].lin if c not in zeros}
        if not lin:
            return None
        lins[a] = lin
        supp[a] = frozenset(lin)
    supports = sorted(set(supp.values()), key=len)
    T = len(supports)
    if T < MIN_STEPS or any(not p < q for p, q in zip(supports, supports[1:])):
        return None
    if any(bases[v].family != "gaussian" or nodes[bases[v].draw].op != "gaussian" for v in supports[-1]):
        return None
    tree, _ = tree_size(comp.formula, MAX_TREE)
    if tree > MAX_TREE or markov.build(ctx, comp) is not None:
        return None  # (a scalar chain is markov's, also where BUILDERS leaves it out)
    step_of_support = {s: t for t, s in enumerate(supports)}
    step_of_atom = {a: step_of_support[supp[a]] for a in atoms}
    safe: list[list[Formula]] = [[] for _ in range(T)]
    for i in comp.members:
        f = plan.conjuncts[i][0]
        steps = {step_of_atom[a] for a in atom_set(f)}
        if len(steps) != 1:
            return None
        safe[steps.pop()].append(f)
    # columns: each step's fresh draws
    cols: list[int] = []
    col_start = [0]
    for t in range(T):
        fresh = sorted(supports[t] - (supports[t - 1] if t else frozenset()))
        cols.extend(fresh)
        col_start.append(len(cols))
    if len(atoms) * len(cols) > MAX_DENSE:
        return None
    col_of = {v: k for k, v in enumerate(cols)}
    index = {a: k for k, a in enumerate(atoms)}
    base_atom = [-1] * T
    for a in atoms:
        if base_atom[step_of_atom[a]] < 0:
            base_atom[step_of_atom[a]] = index[a]
    rows_, cols_, coefs_ = [], [], []
    for a in atoms:
        for v, c in lins[a].items():
            rows_.append(index[a])
            cols_.append(col_of[v])
            coefs_.append(c)
    keys: dict[object, int] = {}
    members: list[tuple[list[int], list[list[int]], list[list[int]]]] = []
    shapes: list[tuple[Formula | None, tuple[str, ...]]] = []
    for t in range(T):
        atom_pos: dict[int, int] = {}
        det_pos: dict[int, int] = {}
        sf = markov._relabel(safe[t][0] if len(safe[t]) == 1 else And(tuple(safe[t])), atom_pos, det_pos, {})
        order = sorted(atom_pos, key=atom_pos.__getitem__)
        ops = tuple(plan.atoms[a].op for a in order)
        key = (sf, ops)
        if key not in keys:
            keys[key] = len(members)
            members.append(([], [], []))
            shapes.append((sf, ops))
        mem = members[keys[key]]
        mem[0].append(t)
        mem[1].append(order)
        mem[2].append(sorted(det_pos, key=det_pos.__getitem__))
    groups = [StepGroup(np.array(ts, dtype=np.int64),
                        np.array([[index[a] for a in row] for row in ats], dtype=np.int64).reshape(len(ts), -1),
                        np.array(dts, dtype=np.int64).reshape(len(ts), -1), ops, sf)
              for (ts, ats, dts), (sf, ops) in zip(members, shapes)]
    pa = [plan.atoms[a] for a in atoms]

    def make_fallback() -> PlanBounds:
        # the same conjuncts through the whole orchestrator (the later methods of BUILDERS too), this one declining
        conj = [plan.conjuncts[i] for i in comp.members]
        sub = replace(plan, formula=And(tuple(f for f, _ in conj)), conjuncts=conj, negated=False)
        setattr(sub, _DECLINE, True)
        return ctx.plan_bounds(sub)

    return Chain2(
        T, len(cols), np.array(col_start, dtype=np.int64),
        means=np.array([bases[v].mean for v in cols], dtype=np.int64),
        variances=np.array([bases[v].args[0] for v in cols], dtype=np.int64),
        atom_rows=np.array(rows_, dtype=np.int64), atom_cols=np.array(cols_, dtype=np.int64),
        atom_coef=np.array(coefs_, dtype=np.int64),
        atom_step=np.array([step_of_atom[a] for a in atoms], dtype=np.int64),
        base_atom=np.array(base_atom, dtype=np.int64),
        thr=np.array([a.threshold for a in pa], dtype=np.int64),
        mag=np.array([a.mag for a in pa], dtype=np.int64),
        groups=groups, make_fallback=make_fallback, fresh_max=int(np.max(np.diff(col_start))))
