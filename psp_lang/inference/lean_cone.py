"""The lean path of a planar cone (every threshold 0, as Figure 1's ``w . x_i > 0``): the two
binding constraints found on the raw coefficient directions, one bivariate normal per row.

Input: a planar component (``planar``) whose literals are ``eps_i c_i . w < 0`` for a bivariate normal
``w ~ N(mu, S)`` (``eps_i = -1`` for ``>``), every threshold 0 (checked per row). Output per
row: (p_lo, q_lo), per-conjunct failure upper bounds (the explain list) and a mask of the rows certified
here; ``planar.planar_bounds`` sends the other rows to the general path (``planar_full``).

Method. The normals ``n_i = eps_i c_i`` are compared on their raw directions: where every ``n_i`` has the
same strict sign in coordinate 0, the key ``n_i1 / n_i0`` is the tangent of ``n_i``'s turn from that axis
(within (-pi/2, pi/2)), increasing counter-clockwise, so its argmin and argmax are the ends ``a``, ``b`` of
the arc the normals lie in (coordinate 1 likewise, key ``-n_i0 / n_i1``; a common sign of all eps_i turns
every normal by pi and keeps the ends). Every ``n_i`` is then ``alpha a + beta b`` with ``alpha, beta >= 0``,
which any invertible linear map keeps: in particular the whitening ``w = mu + L xi``, which maps normals by
``M = L_R^T diag(s)`` (``M^T M = S``, ``det M > 0``: orientation kept). So the cone is the wedge of ``a``
and ``b`` alone; only the explain list needs every literal (Phi(-g_j), computed with ``planar_full``'s
operations). The two ends get ``planar_full``'s whitening (same operations, so the same ``v``, ``g`` and
per-literal allowance ``gerr``) and ``polygon.cone_measure``'s measure and allowances:
``Pr = 1 - Phi(-g_a) - Phi(-g_b) + BVN(fail_a, fail_b; r)``, ``3 TERM_ERR + FLOOR``, ``rho``'s rounding
(``4 eps phi_2``), ``1.2 (gerr_a + gerr_b)`` and ``1.6 max_j gerr_j`` (the program's own rounding of the
other lines). The BVN is Owen's formula (``bvn.owen_lower``, within ``TERM_ERR``; offsets clipped to
``+-H_MAX``, which moves it by < 1e-340, as ``bvn``), and ``r``'s rounding
``R_ERR`` moves it by at most ``R_ERR / (2 pi sqrt(1 - (|r| + R_ERR)^2))`` (the density's bound over the
interval; as ``bvn_bracket``, without its exponential factor, which is <= 1). A one-row query does the
per-row arithmetic on Python floats with the same IEEE operations in the same order, and the same ufuncs
(``ndtr``, ``owens_t``, ``hypot``), so it equals the batch path bit for bit.

Soundness of the angle margin. (1) Raw rounding: a key is one division of moderate doubles (no under- or
overflow), ``k^ = k (1 + e)``, ``|e| <= u = eps / 2``, and ``atan`` moves by at most
``|k e| / (1 + k^2) <= u / 2``; so ``k^_a <= k^_i <= k^_b`` gives for the true turns
``theta_a - u <= theta_i <= theta_b + u``: every true normal lies in the cone of ``a`` turned clockwise and
``b`` counter-clockwise by ``RAW_TURN_ERR = eps``. (2) Condition number: for unit ``p, p'`` at angle ``t``,
``sin angle(Mp, Mp') = det M sin t / (|Mp| |Mp'|) <= kappa sin t`` with ``kappa = sigma_max / sigma_min``
of ``M``, and ``kappa <= tr S / sqrt(det S) = (s_0 / s_1 + s_1 / s_0) / sqrt(1 - rho^2)`` (taken 1 % larger
for its rounding); by continuity the angle stays below pi/2, so it is at most ``phi = (pi / 2) kappa
RAW_TURN_ERR``. The turned lines pass through the apex as all lines do, so the true cone contains the wedge
of the turned ends and differs from the wedge of ``a`` and ``b`` by at most two wedges of angle ``phi`` at
the apex, each of measure ``<= phi (1 / pi + 0.4 |apex|)`` (``polygon.cone_measure``'s bound): added to the
width. The turned arc stays below pi because the whitened arc from ``a`` to ``b`` is required to have
``det > 0`` and ``|r| < 1 - R_FAR`` (an arc in about (1.4e-3, pi - 1.4e-3), while ``2 phi < 1e-12``).
Rows with ``kappa > KAPPA_MAX`` (``phi`` would widen the interval past ~1e-13), a narrower or wider arc,
normals without a common strict sign in either coordinate, or magnitudes outside the moderate range take the
general path. (3) Magnitudes: with ``|S|, |mu|`` in {0} or (1e-100, 1e100), the sign coordinate's ``|c|``
in (1e-100, 1e100) and the other's below 1e100, ``|u_j| >= |c_j,axis| s_axis >= 1e-150`` and
``sd_j = |L_R^T u_j| >= sqrt(1 - |rho|) |u_j| >= 1e-155``: an underflowed product's absolute error (< 1e-320)
is below 1e-160 of ``sd_j``, far inside ``0.5 gamma``; nothing overflows. (4) ``max_j gerr_j``
(``planar_full``'s allowance with threshold 0) is at most ``0.41 gamma (max mag max |f| + max az|f|) +
0.5 gamma + dw (10 + max az|f|)`` with ``az_j = |u_j0 zm_0| + |u_j1 zm_1|`` and ``max |f| = 1 / min sd_j <=
1 / (sqrt(1 - |rho|) min |c_axis| s_axis)`` by (3) (each taken 1e-9 larger for its own rounding); the explain list's ``Phi(-g_j) + max gerr`` is then an upper bound on each literal's failure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import ndtr, owens_t

from .bvn import H_MAX, R_ERR, owen_lower
from .polygon import FLOOR, TERM_ERR

EPS = float(np.finfo(float).eps)
RAW_TURN_ERR = EPS  # bounds the rounding of a raw normal's turn (one division; see the module docstring)
KAPPA_MAX = 1e3  # covariances whose normal map is worse conditioned take the general path
RHO_MARGIN = 1e-10  # as planar: |rho| closer to 1 is degenerate (the general path says so)
GAMMA = 3e-15  # as planar: the relative rounding of one standardisation
_BIG, _TINY = 1e100, 1e-100  # the moderate range (as planar)
CHUNK = 65536  # doubles per (rows, literals) table of a chunk of a batch (about 0.5 MB)
Num = float | np.ndarray  # a row's scalar: a Python float (one row) or a (B, 1) array (a batch)
R_FAR = 1e-6  # ends with |r| closer to 1 (a wedge of nearly 0 or pi) take the general path


@dataclass(frozen=True)
class LeanCone:
    """Plan-time index arrays of a planar cone (see the module docstring)."""

    c0: np.ndarray  # (n,) coefficient nodes of the first variable
    c1: np.ndarray  # (n,) of the second
    small: np.ndarray  # (5,) nodes: S00, S01, S11, mu0, mu1
    eps: np.ndarray  # (n,) +1 where the literal holds below 0, -1 above
    sign: float  # the common eps (0.0 when mixed)
    mag: np.ndarray  # (n,) or (1,) when every literal has the same rounding-magnitude node
    thr: np.ndarray  # the distinct threshold nodes (the path needs every one 0)
    starts: np.ndarray | None  # the first literal of each conjunct (None: one literal each)


def lean_cone_info(coef: np.ndarray, thr: np.ndarray, eps: np.ndarray, mean: np.ndarray, cov: np.ndarray,
                   mag: np.ndarray, conjuncts: int, starts: np.ndarray | None = None) -> LeanCone | None:
    """The lean path's index arrays for a planar component of two or more literals (whether every threshold
    is 0 is checked per query: a row whose thresholds are not takes the general path)."""
    if len(thr) < 2:
        return None
    sign = float(eps[0]) if np.all(eps == eps[0]) else 0.0
    mags = mag[:1] if np.all(mag == mag[0]) else mag
    return LeanCone(coef[:, 0].copy(), coef[:, 1].copy(), np.array([cov[0, 0], cov[0, 1], cov[1, 1], mean[0], mean[1]]),
                    eps.astype(float), sign, mags.copy(), np.unique(thr), None if conjuncts == len(thr) else starts)


def _moderate(x: np.ndarray) -> np.ndarray:
    """Per row: every |x| is 0 or in (1e-100, 1e100) (NaN fails)."""
    a = np.abs(x)
    return ((a < _BIG) & ((a > _TINY) | (a == 0))).all(axis=1)  # type: ignore[no-any-return]


def lean_cone(lc: LeanCone, vals: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """(p_lo, q_lo, conj_fail, ok) per row of vals, certified where ok (see the module docstring); None when
    no row qualifies. A large batch is taken in chunks of rows whose tables stay in cache (every operation is
    per row, so the numbers do not depend on the chunking)."""
    B, n = vals.shape[0], len(lc.c0)
    step = max(1, CHUNK // n)
    if B <= step:
        return _lean_rows(lc, vals)
    parts = [_lean_rows(lc, vals[s:s + step]) for s in range(0, B, step)]
    if all(p is None for p in parts):
        return None
    conj = n if lc.starts is None else len(lc.starts)
    full = [p if p is not None else (np.zeros(m), np.zeros(m), np.ones((m, conj)), np.zeros(m, dtype=bool))
            for p, m in zip(parts, (min(step, B - s) for s in range(0, B, step)))]
    return tuple(np.concatenate([p[i] for p in full]) for i in range(4))  # type: ignore[return-value]


def _lean_rows(lc: LeanCone, vals: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """lean_cone on one chunk of rows."""
    B = vals.shape[0]
    if B == 1:
        v = vals[0]
        if not all(t == 0.0 for t in v.take(lc.thr).tolist()):  # (every threshold 0: a cone)
            return None
        with np.errstate(all="ignore"):
            one = _lean_one(lc, v.take(lc.c0), v.take(lc.c1), v.take(lc.small), np.abs(v.take(lc.mag)))
        if one is not None:
            return one
    zero = (vals.take(lc.thr, axis=1) == 0).all(axis=1)  # every threshold 0: a cone
    if not zero.any():
        return None
    c0, c1 = vals.take(lc.c0, axis=1), vals.take(lc.c1, axis=1)  # (B, n)
    sm = vals.take(lc.small, axis=1)  # (B, 5): S00, S01, S11, mu0, mu1
    M = np.abs(vals.take(lc.mag, axis=1))  # (B, n) or (B, 1)
    n = c0.shape[1]
    with np.errstate(all="ignore"):
        ordered = _ends(lc, c0, c1)
        if ordered is None:
            return None
        ok, ia, ib, lo, axis = ordered
        ok &= zero
        S00, S01, S11 = sm[:, 0], sm[:, 1], sm[:, 2]
        ok &= (S00 > 0) & (S11 > 0) & _moderate(sm)
        s0, s1 = np.sqrt(np.where(ok, S00, 1.0)), np.sqrt(np.where(ok, S11, 1.0))
        rho = S01 / s0 / s1
        ar = np.abs(rho)
        ok &= ar < 1.0 - RHO_MARGIN
        rho = np.where(ok, rho, 0.0)
        ar = np.where(ok, ar, 0.0)
        zm0, zm1 = np.where(ok, sm[:, 3] / s0, 0.0), np.where(ok, sm[:, 4] / s1, 0.0)
        k = np.sqrt(1 - rho * rho)
        sg = 1.0 if lc.sign == 0.0 else lc.sign
        w0, w1, inv, h, q, az, t = _literals(lc, c0, c1, s0[:, None], s1[:, None], rho[:, None], k[:, None],
                                             (sg * zm0)[:, None], (sg * zm1)[:, None])
        tmax = t.max(axis=1)
        fmax = 1.0 / (np.sqrt(1.0 - ar) * lo * np.where(axis == 0, s0, s1)) * (1 + 1e-9)
        dw = 4 * EPS / (1.0 - ar) + 4 * EPS
        gmax = ((0.41 * GAMMA) * (M.max(axis=1) * fmax + tmax) + 0.5 * GAMMA
                + dw * (10.0 + tmax)) * (1 + 1e-9)
        # the two ends: their whitened unit normals, offsets, failures and allowances (as planar_full)
        pair = np.stack([ia, ib], axis=1) + (np.arange(B) * n)[:, None]  # (B, 2) flat indices
        fp = inv.ravel()[pair] * (lc.eps[np.stack([ia, ib], axis=1)] if lc.sign == 0.0 else lc.sign)
        va0, va1 = w0.ravel()[pair] * fp, w1.ravel()[pair] * fp  # (B, 2): columns a, b
        azp, afp = az.ravel()[pair], inv.ravel()[pair]
        Mp = M.ravel()[pair] if M.shape[1] > 1 else M
        gerr = (0.41 * GAMMA) * (Mp + azp) * afp + 0.5 * GAMMA + dw[:, None] * (10.0 + azp * afp)
        hp, qp = h.ravel()[pair], q.ravel()[pair]
        kappa = (s0 / s1 + s1 / s0) / k * 1.01
        ok &= (kappa <= KAPPA_MAX) & np.isfinite(gmax)
        p_lo, q_lo, ok = _wedge(ok, va0, va1, hp, qp, gerr, gmax, kappa)
        lit_fail = np.minimum(q + gmax[:, None], 1.0, out=q)
    conj_fail = lit_fail if lc.starts is None else np.minimum(np.add.reduceat(lit_fail, lc.starts, axis=1), 1.0)
    if not ok.any():
        return None
    return p_lo, q_lo, conj_fail, ok


def _literals(lc: LeanCone, c0: np.ndarray, c1: np.ndarray, s0: Num, s1: Num, rho: Num, k: Num, zm0: Num,
              zm1: Num) -> tuple[np.ndarray, ...]:
    """Every literal's whitening, as planar_full's (moderate: no scaling), for rows of c0, c1 with the rows'
    scalars (Python floats for one row, (B, 1) arrays for a batch: the same operations either way).
    zm0, zm1 carry the common sign of the literals (when there is one). Returns w0, w1 (the whitened
    normals unnormalised), 1 / sd, h = -g (the literal holds where v . xi < g), q = Phi(h) (its failure),
    az = |u_0 zm_0| + |u_1 zm_1| and az / sd."""
    u0, u1 = c0 * s0, c1 * s1
    w0 = rho * u1
    w0 += u0
    w1 = k * u1
    sd = w0 * w0
    sd += w1 * w1
    inv = np.divide(1.0, np.sqrt(sd, out=sd), out=sd)
    uz0 = np.multiply(u0, zm0, out=u0)
    uz1 = np.multiply(u1, zm1, out=u1)
    h = uz0 + uz1
    h *= inv if lc.sign != 0.0 else lc.eps * inv
    q = ndtr(h)
    az = np.abs(uz0, out=uz0)
    az += np.abs(uz1, out=uz1)
    return w0, w1, inv, h, q, az, az * inv


def _ends(lc: LeanCone, c0: np.ndarray, c1: np.ndarray) \
        -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """Per row: whether the raw normals share a strict sign in one coordinate (with moderate magnitudes), the
    clockwise and counter-clockwise ends of their arc, min |c| in that coordinate, and the coordinate."""
    n0, n1 = (c0 * lc.eps, c1 * lc.eps) if lc.sign == 0.0 else (c0, c1)  # a common sign: the same ends
    lo0, hi0 = n0.min(axis=1), n0.max(axis=1)
    pos0 = lo0 > 0
    ax0 = pos0 | (hi0 < 0)
    if ax0.all():
        key = n1 / n0  # tan of the turn from the axis (+-e_0), increasing counter-clockwise
        lo, hi = np.where(pos0, lo0, -hi0), np.where(pos0, hi0, -lo0)  # min and max |n_0|
        axis = np.zeros(len(ax0), dtype=np.int64)
    else:
        lo1, hi1 = n1.min(axis=1), n1.max(axis=1)
        pos1 = lo1 > 0
        ax1 = pos1 | (hi1 < 0)
        if not (ax0 | ax1).any():
            return None
        key = np.where(ax0[:, None], n1 / n0, -n0 / n1)  # (+-e_1: tan is -n_0 / n_1)
        lo = np.where(ax0, np.where(pos0, lo0, -hi0), np.where(pos1, lo1, -hi1))
        hi = np.where(ax0, np.where(pos0, hi0, -lo0), np.where(pos1, hi1, -lo1))
        axis = np.where(ax0, 0, 1)
        ax0 = ax0 | ax1
    ia, ib = key.argmin(axis=1), key.argmax(axis=1)
    rows = np.arange(len(ia))
    # the other coordinate is at most max |key| times max |axis coordinate| (the ends hold the key's extremes)
    other = np.maximum(np.abs(key[rows, ia]), np.abs(key[rows, ib])) * hi * (1 + 4 * EPS)
    ok = ax0 & (lo > _TINY) & (hi < _BIG) & (other < _BIG)
    return ok, ia, ib, lo, axis


def _wedge(ok: np.ndarray, va0: np.ndarray, va1: np.ndarray, hp: np.ndarray, qp: np.ndarray, gerr: np.ndarray,
           gmax: np.ndarray, kappa: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(p_lo, q_lo, ok) of the wedge of the two ends (columns of the (B, 2) arguments), as cone_measure,
    with the angle margin of the raw selection (module docstring (2))."""
    a0, b0, a1, b1 = va0[:, 0], va0[:, 1], va1[:, 0], va1[:, 1]
    ha, hb = hp[:, 0], hp[:, 1]  # -g of each end
    dot = a0 * b0 + a1 * b1
    det = a0 * b1 - a1 * b0  # sin of the arc from a to b (> 0: the whitening keeps the orientation)
    ok = ok & (det > 0) & (np.abs(dot) < 1.0 - R_FAR)
    r = np.where(ok, dot, 0.0)
    x, y = hb * a1 - ha * b1, ha * b0 - hb * a0  # the apex (its distance from the mean)
    apex = np.sqrt(x * x + y * y) / np.where(ok, det, 1.0)
    # Pr(both fail); offsets beyond +-H_MAX clipped (moves it by < 4 Phi(-40) < 1e-340, as bvn)
    mid = owen_lower(np.where(ok, np.clip(ha, -H_MAX, H_MAX), 0.0), np.where(ok, np.clip(hb, -H_MAX, H_MAX), 0.0), r)
    # r known to within R_ERR: dPr/dr is the density phi_2 <= 1 / (2 pi sqrt(1 - rho^2)) over the interval
    top = np.abs(r) + R_ERR
    rerr = R_ERR / (2.0 * np.pi * np.sqrt((1.0 - top) * (1.0 + top))) * (1 + 1e-6)
    qa, qb = qp[:, 0], qp[:, 1]
    dens = 1.0 / (2 * np.pi * np.sqrt(1.0 - r * r))
    turn = (np.pi / 2) * kappa * RAW_TURN_ERR  # module docstring (2)
    allow = (3 * TERM_ERR + FLOOR + 8 * EPS * (1 + qa + qb) + 4 * EPS * dens + 1.2 * (gerr[:, 0] + gerr[:, 1])
             + 1.6 * gmax + 2 * turn * (1 / np.pi + 0.4 * apex) + rerr)
    p_lo = 1.0 - (qa + qb - mid) - allow
    q_lo = qa + qb - mid - allow
    ok &= np.isfinite(p_lo) & np.isfinite(q_lo)
    return np.where(ok, np.clip(p_lo, 0.0, 1.0), 0.0), np.where(ok, np.clip(q_lo, 0.0, 1.0), 0.0), ok


def _lean_one(lc: LeanCone, c0: np.ndarray, c1: np.ndarray, sm: np.ndarray, M: np.ndarray) \
        -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """lean_cone for one row (under the caller's errstate), its per-row arithmetic on Python floats (the same
    operations in the same order, so the same numbers, as the batch path; None where any check fails or an
    edge case would need the batch path's handling: that path then decides the row)."""
    n0, n1 = (c0 * lc.eps, c1 * lc.eps) if lc.sign == 0.0 else (c0, c1)
    lo0, hi0 = float(n0.min()), float(n0.max())
    if lo0 > 0 or hi0 < 0:
        key = n1 / n0
        lo, hi, s_axis = (lo0, hi0, 0) if lo0 > 0 else (-hi0, -lo0, 0)
    else:
        lo1, hi1 = float(n1.min()), float(n1.max())
        if not (lo1 > 0 or hi1 < 0):
            return None
        key = -n0 / n1
        lo, hi, s_axis = (lo1, hi1, 1) if lo1 > 0 else (-hi1, -lo1, 1)
    ia, ib = int(key.argmin()), int(key.argmax())
    other = max(abs(float(key[ia])), abs(float(key[ib]))) * hi * (1 + 4 * EPS)
    S00, S01, S11, m0, m1 = sm.tolist()
    if not (lo > _TINY and hi < _BIG and other < _BIG and S00 > 0 and S11 > 0
            and all(abs(x) < _BIG and (abs(x) > _TINY or x == 0) for x in (S00, S01, S11, m0, m1))):
        return None
    s0, s1 = math.sqrt(S00), math.sqrt(S11)
    rho = S01 / s0 / s1
    ar = abs(rho)
    if not ar < 1.0 - RHO_MARGIN:
        return None
    zm0, zm1 = m0 / s0, m1 / s1
    k = math.sqrt(1 - rho * rho)
    kappa = (s0 / s1 + s1 / s0) / k * 1.01
    if not kappa <= KAPPA_MAX:
        return None
    sg = 1.0 if lc.sign == 0.0 else lc.sign
    w0, w1, inv, h, q, az, t = _literals(lc, c0, c1, s0, s1, rho, k, sg * zm0, sg * zm1)
    fmax = 1.0 / (math.sqrt(1.0 - ar) * lo * (s0 if s_axis == 0 else s1)) * (1 + 1e-9)
    dw = 4 * EPS / (1.0 - ar) + 4 * EPS
    tmax = float(t.max())
    gmax = ((0.41 * GAMMA) * ((float(M[0]) if len(M) == 1 else float(M.max())) * fmax + tmax) + 0.5 * GAMMA + dw * (10.0 + tmax)) * (1 + 1e-9)
    if not math.isfinite(gmax):
        return None
    afa, afb = float(inv[ia]), float(inv[ib])
    fa, fb = (afa * float(lc.eps[ia]), afb * float(lc.eps[ib])) if lc.sign == 0.0 else (afa * sg, afb * sg)
    a0, b0, a1, b1 = float(w0[ia]) * fa, float(w0[ib]) * fb, float(w1[ia]) * fa, float(w1[ib]) * fb
    za, zb = float(az[ia]), float(az[ib])
    Ma, Mb = (float(M[ia]), float(M[ib])) if len(M) > 1 else (float(M[0]), float(M[0]))
    ga = (0.41 * GAMMA) * (Ma + za) * afa + 0.5 * GAMMA + dw * (10.0 + za * afa)
    gb = (0.41 * GAMMA) * (Mb + zb) * afb + 0.5 * GAMMA + dw * (10.0 + zb * afb)
    ha, hb = float(h[ia]), float(h[ib])
    dot = a0 * b0 + a1 * b1
    det = a0 * b1 - a1 * b0
    if not (det > 0 and abs(dot) < 1.0 - R_FAR and ha != 0 and hb != 0):
        return None
    r = dot
    x, y = hb * a1 - ha * b1, ha * b0 - hb * a0
    apex = math.sqrt(x * x + y * y) / det
    mid = _owen_one(min(max(ha, -H_MAX), H_MAX), min(max(hb, -H_MAX), H_MAX), r)
    top = abs(r) + R_ERR
    rerr = R_ERR / (2.0 * np.pi * math.sqrt((1.0 - top) * (1.0 + top))) * (1 + 1e-6)
    qa, qb = float(q[ia]), float(q[ib])
    dens = 1.0 / (2 * np.pi * math.sqrt(1.0 - r * r))
    turn = (np.pi / 2) * kappa * RAW_TURN_ERR
    allow = (3 * TERM_ERR + FLOOR + 8 * EPS * (1 + qa + qb) + 4 * EPS * dens + 1.2 * (ga + gb)
             + 1.6 * gmax + 2 * turn * (1 / np.pi + 0.4 * apex) + rerr)
    p_lo = 1.0 - (qa + qb - mid) - allow
    q_lo = qa + qb - mid - allow
    if not (math.isfinite(p_lo) and math.isfinite(q_lo)):
        return None
    lit_fail = np.minimum(q + gmax, 1.0, out=q)[None]
    conj_fail = lit_fail if lc.starts is None else np.minimum(np.add.reduceat(lit_fail, lc.starts, axis=1), 1.0)
    return (np.array([min(max(p_lo, 0.0), 1.0)]), np.array([min(max(q_lo, 0.0), 1.0)]), conj_fail,
            np.ones(1, dtype=bool))


def _owen_one(h: float, k: float, r: float) -> float:
    """bvn.owen_lower for one nonzero finite (h, k) and |r| < 1, on Python floats (the same operations)."""
    if r >= 0:
        m = 1.0 - r
        s = math.sqrt(m * (2.0 - m))
        ah, ak = ((k - h) / h + m) / s, ((h - k) / k + m) / s
    else:
        m = 1.0 + r
        s = math.sqrt(m * (2.0 - m))
        ah, ak = ((k + h) / h - m) / s, ((h + k) / k - m) / s
    beta = 0.5 if (h < 0 < k) or (k < 0 < h) else 0.0
    return float(0.5 * ndtr(h) + 0.5 * ndtr(k) - owens_t(h, ah) - owens_t(k, ak) - beta)
