"""A conjunction of Gaussian literals in one 2-D Gaussian space in, bounds out: exact, or the angular Hunter bound.

Every literal is a half-plane in the whitened plane of two Gaussian variables (a conjunct may be a
conjunction of several, as a corridor ``lo < x_t && x_t < hi``), so the conjunction is a convex polygon,
measured exactly by ``polygon`` (one normal and one bivariate normal term per edge of the polygon; a cone
like Figure 1's has two edges). Where the polygon code cannot certify a row, Hunter's bound along the
literals sorted by angle (the cycle of angular neighbours minus its weakest edge, a spanning tree, nearly
the best one for half-planes) serves instead; both are sound (see ``polygon`` and ``hunter``), and the
rounding of the whitening is one allowance ``gerr`` per literal on its standardised threshold.

A cone (every threshold 0, as Figure 1's ``w . x_i > 0``) first takes ``lean_cone``: the two binding
constraints found on the raw coefficient directions (an angle margin for the rounding and the covariance's
condition number; its module docstring has the proof), only they whitened and measured. Rows it does not
certify (ill-conditioned covariance, near-parallel ends, no common sign, extreme magnitudes) take the general
path here (``planar_full``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy import special

from .bvn import bvn_bracket
from .covariance import cov_node
from .formula import SLACK, Atom, Formula
from .lean_cone import LeanCone, lean_cone, lean_cone_info
from .moments import scaled_ratio
from .plan import Plan, gauss_literals
from .polygon import cone_measure, polygon_measure

RHO_MARGIN = 1e-10  # planes with |correlation| closer to 1 are degenerate here (the chain bounds them)
EPS = float(np.finfo(float).eps)


@dataclass(frozen=True)
class PlanarInfo:
    """Index arrays of a planar component: per conjunct its two coefficients and threshold, and the plane's
    mean and covariance nodes."""

    coef: np.ndarray  # (n, 2) coefficient nodes
    thr: np.ndarray  # (n,) threshold nodes
    eps: np.ndarray  # (n,) +1 where the literal holds below its threshold, -1 above
    mean: np.ndarray  # (2,) mean nodes
    cov: np.ndarray  # (2, 2) covariance nodes
    mag: np.ndarray  # (n,) nodes bounding the program's rounding of each comparison (Atom.mag)
    starts: np.ndarray  # (conjuncts,) the first literal of each conjunct (its literals are consecutive)
    lean: LeanCone | None = None  # the cone's lean path (``lean_cone``), for rows whose thresholds are all 0


class PlanarBounds(NamedTuple):
    """A planar component's bounds per value table."""

    p_lo: np.ndarray
    q_lo: np.ndarray
    conj_fail: np.ndarray  # (B, conjuncts) upper bounds on each conjunct's failure
    degenerate: np.ndarray  # (B,) where the plane is singular (the caller falls back to the chain)
    exact: np.ndarray  # (B,) where the polygon was measured exactly (else the angular Hunter bound)


def planar_info(plan: Plan, formulas: list[Formula]) -> PlanarInfo | None:
    """Index arrays when every conjunct is a Gaussian literal, or a conjunction of them, over the same two
    Gaussian variables."""
    atoms: list[Atom] = []
    negs: list[bool] = []
    starts: list[int] = []
    for f in formulas:
        starts.append(len(atoms))
        got = gauss_literals(plan, f)
        if got is None:
            return None
        atoms += got[0]
        negs += got[1]
    vars_ = sorted({v for a in atoms for v, _ in a.lin})
    if len(vars_) != 2:
        return None
    zero = plan.det.zero
    coef = np.array([[dict(a.lin).get(v, zero) for v in vars_] for a in atoms], dtype=np.int64)
    below = np.array([(a.op in ("lt", "le")) != neg for a, neg in zip(atoms, negs)])
    thr = np.array([a.threshold for a in atoms], dtype=np.int64)
    eps = np.where(below, 1.0, -1.0)
    mean = np.array([plan.bases[v].mean for v in vars_], dtype=np.int64)
    cov = np.array([[cov_node(plan, v1, v2) for v2 in vars_] for v1 in vars_], dtype=np.int64)
    mag = np.array([a.mag if a.mag >= 0 else zero for a in atoms], dtype=np.int64)
    return PlanarInfo(coef, thr, eps, mean, cov, mag, np.array(starts, dtype=np.int64),
                      lean_cone_info(coef, thr, eps, mean, cov, mag, len(starts),
                                     np.array(starts, dtype=np.int64)))


def planar_bounds(info: PlanarInfo, vals: np.ndarray) -> PlanarBounds:
    """Bounds for a conjunction of Gaussian literals in one 2-D Gaussian space: the cone's lean path
    (``lean_cone``) where it certifies a row, the general path (``planar_full``) for the other rows."""
    if info.lean is None or vals.shape[0] == 0:
        return planar_full(info, vals)
    lean = lean_cone(info.lean, vals)
    if lean is None:
        return planar_full(info, vals)
    p_lo, q_lo, conj_fail, ok = lean
    done = PlanarBounds(p_lo, q_lo, conj_fail, np.zeros(len(ok), dtype=bool), ok.copy())
    if ok.all():
        return done
    rest = np.flatnonzero(~ok)
    full = planar_full(info, vals[rest])
    for mine, theirs in zip(done, full):
        mine[rest] = theirs
    return done


def planar_full(info: PlanarInfo, vals: np.ndarray) -> PlanarBounds:
    """Bounds for a conjunction of Gaussian literals in one 2-D Gaussian space (the general path).

    Hunter's bound along the conjuncts sorted by angle in the whitened plane (the cycle of angular
    neighbours minus its weakest edge: a spanning tree, and nearly the best one for half-planes),
    and for the upper bound the best single or neighbouring-pair failure. Returns p_lo, q_lo, the
    per-conjunct failure probabilities, and a mask of the value tables where the plane is degenerate.
    """
    B = vals.shape[0]
    c = vals[:, info.coef]  # (B, n, 2)
    t = vals[:, info.thr]  # (B, n)
    mu = vals[:, info.mean]  # (B, 2)
    S = vals[:, info.cov]  # (B, 2, 2)
    # scale-free: sd s_k of each variable, their correlation rho, and per conjunct u = c s 2**-E with
    # 2**E the power of two of max |c_k s_k|; the whitened normal is w = L^T u with L L^T = [[1, rho], [rho, 1]].
    # For moderate magnitudes (all in [1e-100, 1e100] or 0; the common case) E = 0 and u = c s directly.
    with np.errstate(all="ignore"):
        ab = np.abs(np.concatenate([c.reshape(B, -1), S.reshape(B, -1), mu, t], axis=1))
        # (a NaN fails the first test; then all are finite too)
        moderate = bool(np.max(ab) < 1e100) and bool(np.all(ab[ab <= 1e-100] == 0))
        good = (S[:, 0, 0] > 0) & (S[:, 1, 1] > 0)
        if not moderate:
            good &= np.all(np.isfinite(S.reshape(B, -1)), axis=1) & np.all(np.isfinite(mu), axis=1) \
                & np.all(np.isfinite(c.reshape(B, -1)), axis=1) & ~np.any(np.isnan(t), axis=1)
        s = np.sqrt(np.where(good[:, None], np.stack([S[:, 0, 0], S[:, 1, 1]], axis=1), 1.0))
        rho = S[:, 0, 1] / s[:, 0] / s[:, 1]
        good &= np.abs(rho) < 1.0 - RHO_MARGIN
        rho = np.where(good, rho, 0.0)
        if moderate:
            E = np.zeros(t.shape, dtype=np.int64)
            u = c * s[:, None, :]
        else:
            mc, ec = np.frexp(np.where(good[:, None, None], c, 0.0))
            ms, es = np.frexp(s)
            um, ue = mc * ms[:, None, :], ec + es[:, None, :]
            nz = um != 0
            E = np.where(nz.any(axis=2), np.max(np.where(nz, ue, -(1 << 30)), axis=2), 0)  # (B, n)
            u = np.ldexp(um, np.maximum(ue - E[..., None], -2200))
        zm = np.where(good[:, None], mu / s, 0.0)  # standardised means
        u0, u1 = u[..., 0], u[..., 1]
        w0, w1 = u0 + rho[:, None] * u1, np.sqrt(1 - rho * rho)[:, None] * u1
        sd = np.sqrt(w0 * w0 + w1 * w1)
        good &= np.all(sd > 0, axis=1)
        f = info.eps[None, :] / np.where(sd > 0, sd, 1.0)  # the literal's sign over its sd
        v = np.stack([w0 * f, w1 * f], axis=2)
        A = t if moderate else scaled_ratio(t, 1.0, E)
        uz0, uz1 = u0 * zm[:, :1], u1 * zm[:, 1:]
        g = (A - (uz0 + uz1)) * f  # success: v . xi < g
        good &= ~np.any(np.isnan(g), axis=1)
        g = np.where(good[:, None], g, 0.0)
        # rounding of g when the threshold or the mean is far from the sd's scale (see TemplateValues.standard_err)
        gamma = 3e-15  # the whitening adds a few roundings to those of TemplateValues.standard_err
        # and the program's own rounding: its double arithmetic passed through magnitudes up to mag (Atom.mag)
        mag = np.abs(vals[:, info.mag])
        M = mag if moderate else np.abs(scaled_ratio(mag, 1.0, E))
        gerr = (0.41 * gamma) * (np.abs(A) + M + np.abs(uz0) + np.abs(uz1)) * np.abs(f) + 0.5 * gamma
        # sqrt(1 - rho^2) from a rounded rho: relative error <= 4 eps / (1 - |rho|) + 4 eps in w1, so v . xi
        # moves by at most that times |xi| (<= 10 inside the polygon code's box) plus the apex's offsets
        dw = (4 * EPS / (1.0 - np.abs(rho)) + 4 * EPS)[:, None]
        gerr = gerr + dw * (10.0 + (np.abs(A) + np.abs(uz0) + np.abs(uz1)) * np.abs(f))
        gerr = np.where(good[:, None] & np.isfinite(gerr), gerr, np.where(good[:, None], 1.0, 0.0))  # per literal
    q = special.ndtr(-g)
    # every line through one point (all thresholds 0, as Figure 1's w . x_i > 0): a cone, two edges
    cone = cone_measure(v, g, gerr) if bool(np.all(t == 0)) else None
    if cone is None:
        poly = polygon_measure(v, g, gerr)
        exact, p_lo, q_lo = poly.ok & good, poly.p_lo, poly.q_lo
    else:
        exact, p_lo, q_lo = cone.ok & good, cone.p_lo, cone.q_lo
        rest = np.flatnonzero(~cone.ok & good)  # rows the cone path does not certify: the general path
        if len(rest):
            poly = polygon_measure(v[rest], g[rest], gerr[rest])
            exact[rest], p_lo[rest], q_lo[rest] = poly.ok, poly.p_lo, poly.q_lo
    if not exact[good].all():  # the angular Hunter bound where the polygon is not certified
        hp, hq = _angular_hunter(v, g, q, 3.0 * np.sum(gerr, axis=1))  # q_i and the pairs move
        p_lo, q_lo = np.where(exact, p_lo, hp), np.where(exact, q_lo, hq)
    lit_fail = np.minimum(q + gerr, 1.0)
    conj_fail = lit_fail if len(info.starts) == len(info.thr) else \
        np.minimum(np.add.reduceat(lit_fail, info.starts, axis=1), 1.0)
    return PlanarBounds(p_lo, q_lo, conj_fail, ~good, exact)


def _angular_hunter(v: np.ndarray, g: np.ndarray, q: np.ndarray, gerr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hunter's bound along the literals sorted by angle (and, above, the best single or neighbouring pair):
    (p_lo, q_lo) per row; gerr bounds how far the rounding of the whitening moves them."""
    B = q.shape[0]
    order = np.argsort(np.arctan2(v[..., 1], v[..., 0]), axis=1)
    vs = np.take_along_axis(v, order[..., None], axis=1)
    gs = np.take_along_axis(g, order, axis=1)
    qs = np.take_along_axis(q, order, axis=1)
    gb, qb = np.roll(gs, -1, axis=1), np.roll(qs, -1, axis=1)
    r = np.sum(vs * np.roll(vs, -1, axis=1), axis=2)
    lo, hi = bvn_bracket(-gs, -gb, r)  # Pr(both fail), bracketed soundly as |r| -> 1
    lo = np.maximum(lo - SLACK, 0.0)
    n = q.shape[1]
    tree = np.sum(lo, axis=1) - np.min(lo, axis=1) if n > 1 else np.zeros(B)
    u_fail = np.minimum(1.0, np.maximum(np.sum(q, axis=1) - tree, np.max(q, axis=1)))
    l_fail = np.max(q, axis=1)
    if n > 1:
        l_fail = np.maximum(l_fail, np.max(qs + qb - hi, axis=1))
    p_lo = np.maximum(0.0, 1.0 - u_fail - gerr - SLACK)
    q_lo = np.maximum(0.0, l_fail - gerr - SLACK)
    return p_lo, q_lo
