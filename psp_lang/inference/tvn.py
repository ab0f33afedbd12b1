"""Certified trivariate normal orthant probabilities: thresholds and correlations in, an interval out.

``tvn_upper(h, r, target)`` brackets T = Pr(X1 > h1, X2 > h2, X3 > h3) for standard normals with
correlations r = (r12, r13, r23), elementwise over N triples, each to about its own absolute ``target``.

Method and proof. Condition on one variable, X_c = x (c chosen per triple, below; j, k the others):
T = int_{h_c}^inf phi(x) G(x) dx with G(x) = U(c_j(x), c_k(x); rho), U(a, b; rho) = Pr(Y_j > a, Y_k > b) the
bivariate upper orthant (Owen's T, ``bvn.owen_lower``; its limits clipped to +-H_MAX, which moves it by
< Phibar(40)), c_j(x) = (h_j - r_cj x) / s_j, s_j = sqrt(1 - r_cj^2), and rho the partial correlation
(r_jk - r_cj r_ck) / (s_j s_k). The c_j are affine in x, so G'' = sum_{j,k} c_j' c_k' d^2U/dc_j dc_k,
and with dU/da = -phi(a) Phibar((b - rho a) / sigma), sigma = sqrt(1 - rho^2) (the conditioning
variable c is chosen per triple to need the fewest cells):
|d^2U/da^2| = |a phi(a) Phibar(w) - rho phi(a) phi(w) / sigma| <= phi(1) + |rho| / (2 pi sigma) (the same in b)
and |d^2U/da db| = phi2(a, b; rho) <= 1 / (2 pi sigma). Hence |G''| <= K = (c_j'^2 + c_k'^2) (0.2420 + |rho| /
(2 pi sigma)) + 2 |c_j' c_k'| / (2 pi sigma) everywhere. On [lo, hi] = [max(h_c, -XM), max(lo, XM)] split into
cells of width D, the chord L of G through the cell ends satisfies |G - L| <= K D^2 / 8 (interpolation
error), and int phi L over a cell is exact in closed form (int phi = Phi(b) - Phi(a), int x phi = phi(a) - phi(b)).
So |T - S| <= K D^2 / 8 Pr(lo < X_c < hi) + tails, where S is the sum over cells, and the tails are
Pr(X_c < -XM) (when h_c < -XM) and Pr(X_c > hi), each in [0, Phibar(XM)] and added to the upper side only.
In practice [lo, hi] is first cut into PANELS panels, each with its own bound K_p (the same bound with phi(a) and
|a| phi(a) taken at their largest over the panel's range of c_j and c_k, which are monotone in x), and each
panel into n_p cells chosen from target (n_p ~ D_p sqrt(K_p Pr_p PANELS / (8 target))), capped at MAX_CELLS in
all: the bound sum_p K_p (D_p / n_p)^2 / 8 Pr_p is computed from the cells actually used, so a cap only widens
it. Rounding: U's values carry about 1e-16 absolute error (Owen's T; BVN_ERR allows 2e-15);
each cell's closed-form weights carry at most 16 eps (phi(a) + phi(b) + |a| int phi) / D + 16 eps absolute
error (the x phi weight cancels), and the sum adds N eps: all are added to both sides. The
result is clipped to [0, min(Phibar(h_i))], which holds T. A triple whose three conditioning choices all
have s_j = 0 or sigma = 0 (a singular correlation matrix) gets [0, min(Phibar(h_i))].
"""

from __future__ import annotations

import numpy as np
from scipy.special import ndtr

from .bvn import H_MAX, owen_lower

XM = 8.5  # cells cover [-XM, XM]: Phibar(8.5) < 1e-17 of mass beyond each end
MAX_CELLS = 20_000  # per triple
PHI1 = 0.24197072451914337 * (1 + 1e-12)  # max |a phi(a)| = phi(1), rounded up
EPS = 2.0**-53
TAIL = float(ndtr(-XM)) * (1 + 1e-9)
BVN_ERR = 2e-15  # absolute error of one bvn_upper value (Genz's BVNU: about 1e-15)
INV_2PI = 1.0 / (2.0 * np.pi) * (1 + 1e-12)
INV_SQRT_2PI = 1.0 / np.sqrt(2.0 * np.pi) * (1 + 1e-12)
PANELS = 16  # first pass: panels per triple, each with its own curvature bound

# the three ways of picking the conditioning variable c and the other two (j, k); r is (r12, r13, r23)
_PERM = np.array([[0, 1, 2], [1, 0, 2], [2, 0, 1]])
_R_CJ = np.array([0, 0, 1])  # r index of (c, j) for each choice
_R_CK = np.array([1, 2, 2])  # r index of (c, k)
_R_JK = np.array([2, 1, 0])  # r index of (j, k)


def _curvature(rcj: np.ndarray, rck: np.ndarray, rjk: np.ndarray) -> tuple[np.ndarray, ...]:
    """Slopes c_j', c_k', partial correlation rho and the bound K on |G''| (inf where singular)."""
    with np.errstate(all="ignore"):
        sj = np.sqrt(np.maximum(1.0 - rcj * rcj, 0.0))
        sk = np.sqrt(np.maximum(1.0 - rck * rck, 0.0))
        rho = np.clip((rjk - rcj * rck) / (sj * sk), -1.0, 1.0)
        sig = np.sqrt(np.maximum(1.0 - rho * rho, 0.0))
        bj, bk = -rcj / sj, -rck / sk
        K = (bj * bj + bk * bk) * (PHI1 + np.abs(rho) * INV_2PI / sig) + 2 * np.abs(bj * bk) * INV_2PI / sig
        K = K * (1 + 1e-10) + 1e-300
        bad = ~np.isfinite(K) | (sj < 1e-7) | (sk < 1e-7) | (sig < 1e-7)
    return sj, sk, rho, np.where(bad, np.inf, K)


def _mass(x0: np.ndarray, x1: np.ndarray) -> np.ndarray:
    """Phi(x1) - Phi(x0), from the side where it keeps its digits."""
    return np.where(x0 > 0, ndtr(-x0) - ndtr(-x1), ndtr(x1) - ndtr(x0))  # type: ignore[no-any-return]


def _range_max(c0: np.ndarray, c1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """max phi(a) and max |a| phi(a) over a between c0 and c1 (|a| phi(a) peaks at |a| = 1)."""
    lo, hi = np.minimum(c0, c1), np.maximum(c0, c1)
    near = np.where((lo <= 0) & (hi >= 0), 0.0, np.minimum(np.abs(lo), np.abs(hi)))
    pmax = np.exp(-0.5 * near * near) * INV_SQRT_2PI
    apex = ((lo <= 1) & (hi >= 1)) | ((lo <= -1) & (hi >= -1))
    ends = np.maximum(np.abs(lo) * np.exp(-0.5 * lo * lo), np.abs(hi) * np.exp(-0.5 * hi * hi)) * INV_SQRT_2PI
    return pmax, np.where(apex, PHI1, ends)


def _local_k(pe: np.ndarray, hj: np.ndarray, hk: np.ndarray, rj: np.ndarray, rk: np.ndarray, sj: np.ndarray,
             sk: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """Per panel (between consecutive columns of pe): a bound on |G''| from the bounds of the module docstring
    with phi and |a| phi taken at their largest over the panel's range of c_j and c_k."""
    cj = (hj[:, None] - rj[:, None] * pe) / sj[:, None]
    ck = (hk[:, None] - rk[:, None] * pe) / sk[:, None]
    pj, aj = _range_max(cj[:, :-1], cj[:, 1:])
    pk, ak = _range_max(ck[:, :-1], ck[:, 1:])
    sig = np.sqrt(np.maximum(1.0 - rho * rho, 0.0))
    cr = (np.abs(rho) * INV_SQRT_2PI / sig)[:, None]
    c1 = (INV_SQRT_2PI / sig)[:, None]
    bj, bk = (rj / sj)[:, None], (rk / sk)[:, None]
    K = bj * bj * (aj + cr * pj) + bk * bk * (ak + cr * pk) + 2 * np.abs(bj * bk) * c1 * np.minimum(pj, pk)
    return K * (1 + 1e-9) * 1.0001 + 1e-300  # type: ignore[no-any-return]


def tvn_upper(h: np.ndarray, r: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Certified (lo, hi) on Pr(X1 > h1, X2 > h2, X3 > h3), h (N, 3), r (N, 3) = (r12, r13, r23), target (N,)
    the wanted absolute half-width (see the module docstring)."""
    h = np.asarray(h, float)
    r = np.clip(np.asarray(r, float), -1.0, 1.0)
    N = h.shape[0]
    cap = np.min(ndtr(-h), axis=1) * (1 + 1e-12) + 1e-300 if N else np.zeros(0)
    lo_out = np.zeros(N)
    hi_out = cap.copy()
    if N == 0:
        return lo_out, hi_out
    # per choice of conditioning variable: the cells it would need
    hc_all = h[:, _PERM[:, 0]]  # (N, 3)
    rcj, rck, rjk = r[:, _R_CJ], r[:, _R_CK], r[:, _R_JK]
    sj, sk, rho, K = _curvature(rcj, rck, rjk)
    a = np.maximum(hc_all, -XM)
    b = np.maximum(a, XM)
    mass = ndtr(-a)
    with np.errstate(all="ignore"):
        need = (b - a) * np.sqrt(K * mass / (8.0 * np.maximum(target, 1e-300)[:, None]))
    need = np.where(hc_all >= XM, 0.0, need)  # T <= Phibar(h_c) < 1e-17: no cells
    need = np.where(np.isfinite(need), need, np.inf)
    choice = np.argmin(need, axis=1)
    rows = np.arange(N)
    ncell = need[rows, choice]
    ok = np.isfinite(ncell)
    far = ok & (ncell == 0.0)  # h_c >= XM: [0, Phibar(h_c)]
    hi_out[far] = np.minimum(cap[far], ndtr(-hc_all[far, choice[far]]) * (1 + 1e-12))
    live = np.flatnonzero(ok & ~far)
    if len(live) == 0:
        return lo_out, hi_out
    c = choice[live]
    perm = _PERM[c]
    hl = h[live]
    hc, hj, hk = hl[np.arange(len(live)), perm[:, 0]], hl[np.arange(len(live)), perm[:, 1]], \
        hl[np.arange(len(live)), perm[:, 2]]
    al, bl = a[live, c], b[live, c]
    rj, rk, rh = rcj[live, c], rck[live, c], rho[live, c]
    sjl, skl = sj[live, c], sk[live, c]
    # pass 1: PANELS equal panels per triple, each with its own bound on |G''| (``_local_k``)
    nl = len(live)
    P = PANELS
    Dp = (bl - al) / P
    pe = al[:, None] + Dp[:, None] * np.arange(P + 1)[None, :]
    pe[:, -1] = bl
    pk = _local_k(pe, hj, hk, rj, rk, sjl, skl, rh)  # (nl, P)
    pm = _mass(pe[:, :-1], pe[:, 1:])
    with np.errstate(all="ignore"):
        want = Dp[:, None] * np.sqrt(pk * pm * P / (8.0 * np.maximum(target[live], 1e-300)[:, None]))
    n = np.clip(np.ceil(np.where(np.isfinite(want), want, MAX_CELLS)), 1, MAX_CELLS // P).astype(np.int64).ravel()
    # pass 2: each panel cut into n equal cells; nodes a + (panel width / n) i
    x0p, x1p = pe[:, :-1].ravel(), pe[:, 1:].ravel()
    D = (x1p - x0p) / n
    tot = int(np.sum(n + 1))
    owner = np.repeat(np.arange(nl * P), n + 1)
    start = np.cumsum(n + 1) - (n + 1)
    i = np.arange(tot) - start[owner]
    x = x0p[owner] + D[owner] * i
    x = np.where(i == n[owner], x1p[owner], x)
    t_of = owner // P
    # U(a, b; rho) = Pr(Y_j > a, Y_k > b) by Owen's T (|rho| < 1 here); limits clipped to +-H_MAX (see bvn)
    ca = np.clip((hj[t_of] - rj[t_of] * x) / sjl[t_of], -H_MAX, H_MAX)
    cb = np.clip((hk[t_of] - rk[t_of] * x) / skl[t_of], -H_MAX, H_MAX)
    G = np.clip(owen_lower(-ca, -cb, rh[t_of]), 0.0, 1.0)
    left = np.flatnonzero(i < n[owner])
    x0, x1 = x[left], x[left + 1]
    G0, G1 = G[left], G[left + 1]
    cown = t_of[left]
    m0 = _mass(x0, x1)
    p0, p1 = np.exp(-0.5 * x0 * x0) / np.sqrt(2 * np.pi), np.exp(-0.5 * x1 * x1) / np.sqrt(2 * np.pi)
    dx = x1 - x0
    m1 = p0 - p1 - x0 * m0  # int phi(x) (x - x0) dx over the cell
    w1 = m1 / dx
    w0 = m0 - w1
    cell = G0 * w0 + G1 * w1
    rnd = 16 * EPS * ((p0 + p1 + np.abs(x0) * m0) / dx + 1.0)  # the weights' rounding, per unit of G
    S = np.bincount(cown, weights=cell, minlength=nl)
    R = np.bincount(cown, weights=rnd, minlength=nl) + (np.bincount(t_of[left], minlength=nl) + 4) * EPS
    Mass = np.sum(pm, axis=1)
    quad = np.bincount(np.arange(nl * P) // P, weights=pk.ravel() * D * D / 8.0 * pm.ravel() * (1 + 1e-10),
                       minlength=nl)
    err = quad + R + BVN_ERR * (Mass + 1e-3) + 1e-16
    tails = TAIL * (hc < -XM) + ndtr(-bl) * (1 + 1e-12)
    lo_out[live] = np.maximum(S - err, 0.0)
    hi_out[live] = np.minimum(S + err + tails, cap[live])
    return lo_out, hi_out
