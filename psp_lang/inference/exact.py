"""Exact bounds: a formula on one scalar variable, or on two correlated Gaussian directions, in; (p_lo, q_lo) out.

On one variable the truth set is a union of intervals between the atoms' break points, measured with the
variable's CDF (point masses included; a non-Gaussian family's through ``Family.cdfs``). On two Gaussian
directions the plane is cut at every break line into cells, measured with the bivariate normal CDF.
"""

from __future__ import annotations

import numpy as np
from scipy import special

from .. import diagnostics as D
from ..distributions import BY_OP
from ..operators import VEC
from .bvn import bvn_lower
from .formula import SLACK, And, AtomRef, DetRef, Formula, Kind, Not, Or
from .moments import TemplateValues
from .templates import Direction

Bounds = tuple[np.ndarray, np.ndarray]


def atom_truth(tv: TemplateValues, f: Formula, truth: dict[int, np.ndarray], shape: tuple[int, ...]) -> np.ndarray:
    """The formula's truth at representative points, given each atom position's truth there."""
    match f:
        case AtomRef(pos):
            return truth[pos]
        case DetRef(pos):
            v = tv.values_at(tv.t.det_ids[:, pos]) != 0
            return np.broadcast_to(v.reshape((-1,) + (1,) * (len(shape) - 1)), shape)
        case Not(child):
            return ~atom_truth(tv, child, truth, shape)
        case And(children) | Or(children):
            vals = [atom_truth(tv, c, truth, shape) for c in children]
            return np.logical_and.reduce(vals) if isinstance(f, And) else np.logical_or.reduce(vals)


def _compare(tv: TemplateValues, p: int, z: np.ndarray) -> np.ndarray:
    """Atom position p's comparison at variable values z (n, ...)."""
    a = tv.plan.atoms[tv.t.atom_ids[0, p]]
    c = tv.coef[:, p].reshape((-1,) + (1,) * (z.ndim - 1))
    t = tv.thr[:, p].reshape((-1,) + (1,) * (z.ndim - 1))
    return VEC[a.op](c * z, t)  # type: ignore[no-any-return]


def _breaks(tv: TemplateValues, pos: list[int]) -> np.ndarray:
    """The atoms' break points (threshold / coefficient) in the variable's units, sorted per row."""
    with np.errstate(all="ignore"):
        b = tv.thr[:, pos] / tv.coef[:, pos]
    b = np.where(np.isfinite(b), b, 0.0)
    return np.sort(b, axis=1)


def _break_mag(tv: TemplateValues, pos: list[int]) -> np.ndarray:
    """Per row, the largest rounding magnitude (Atom.mag) of the atoms, in the variable's units: (n, 1)."""
    with np.errstate(all="ignore"):
        m = np.abs(tv.mag[:, pos] / tv.coef[:, pos])
    m = np.where(tv.coef[:, pos] == 0, 0.0, np.where(np.isnan(m), np.inf, m))  # c = 0: no variable to round
    return np.max(m, axis=1, keepdims=True) if len(pos) else np.zeros((tv.n, 1))


def exact_1d(tv: TemplateValues, f: Formula, pos: list[int], dn: int) -> Bounds:
    """A formula whose atoms all compare one scalar variable (direction dn)."""
    info = tv.t.directions[dn]
    b = _breaks(tv, pos)  # (n, k) sorted break points in the variable's units
    n, k = b.shape
    span = np.abs(b).max(axis=1, keepdims=True) + 1.0
    mids = np.concatenate([b[:, :1] - span, (b[:, :-1] + b[:, 1:]) / 2, b[:, -1:] + span], axis=1)
    reps = np.concatenate([mids, b], axis=1)  # k+1 open intervals, then k points
    truth = {p: _compare(tv, p, reps) for p in pos}
    val = atom_truth(tv, f, truth, reps.shape)
    lt, le, gt, ge, round_err = _cdfs(tv, dn, info, b, _break_mag(tv, pos))
    if info.kind == Kind.GAUSS:
        err = np.sum(round_err, axis=1)  # rounding of the breaks
    else:
        err = _other_rounding(tv, dn, info, b, pos)
    # open intervals: (-inf, b0), (b0, b1), ..., (b_{k-1}, inf); points b_j
    lo_le = np.concatenate([np.zeros((n, 1)), le], axis=1)
    hi_lt = np.concatenate([lt, np.ones((n, 1))], axis=1)
    lo_gt = np.concatenate([np.ones((n, 1)), gt], axis=1)
    hi_ge = np.concatenate([ge, np.zeros((n, 1))], axis=1)
    upper_tail = lo_le > 0.5
    interval = np.where(upper_tail, lo_gt - hi_ge, hi_lt - lo_le)
    point = np.minimum(le - lt, ge - gt) if k else np.zeros((n, 0))
    if k > 1:  # a repeated break point is one point: count its mass once
        repeat = np.concatenate([np.zeros((n, 1), dtype=bool), b[:, 1:] == b[:, :-1]], axis=1)
        point = np.where(repeat, 0.0, point)
    mass = np.maximum(np.concatenate([interval, np.maximum(point, 0.0)], axis=1), 0.0)
    p_lo = np.sum(mass * val, axis=1) - err
    q_lo = np.sum(mass * ~val, axis=1) - err
    return np.maximum(p_lo - SLACK, 0.0), np.maximum(q_lo - SLACK, 0.0)


OTHER_GAMMA = 64 * 2.0**-53  # relative error of a comparison the program computes in a few dozen operations
UNDERFLOW = 64 * 2.0**-1074  # ... and absolute: each operation in the subnormal range may lose up to 2^-1075


def _other_rounding(tv: TemplateValues, dn: int, info: Direction, b: np.ndarray, pos: list[int]) -> np.ndarray | float:
    """For a non-Gaussian variable, the mass the program's double arithmetic may move across a break.
    (1) A continuous draw is held as a double: rounded to the nearest one, so a comparison with a break b is
    decided as the engine decides it outside [b - u, b + u], u = spacing(|b|) + 2^-1074 (Gamma(1e-3, 2) > 0.0
    is False for the half of the draws that round to 0). (2) Where the program computes the comparison
    inexactly (x * 2.0 / 4.0, x * 1e-300 > 0.0), its value of c X differs from the real one by at most
    OTHER_GAMMA (|c X| + mag) + UNDERFLOW, so the band widens by d = OTHER_GAMMA (|b| + m) / (1 - OTHER_GAMMA)
    + UNDERFLOW / |c|. The mass inside the band is subtracted from both bounds. (Overflow of an intermediate
    is not covered: the variable would have to exceed about 1e308 / the largest multiplier.)"""
    fam = BY_OP[info.family]
    inexact = ~tv.t.exact[:, pos]
    if fam.discrete and not inexact.any():
        return 0.0  # counts are exact integers, compared exactly
    rows = np.tile(inexact.any(axis=1), tv.B)
    with np.errstate(all="ignore"):
        d = np.zeros_like(b) if fam.discrete else np.spacing(np.abs(b)) + 2.0**-1074
        if rows.any():
            coef = np.abs(tv.coef[:, pos])
            cmin = np.min(np.where(coef > 0, coef, np.inf), axis=1, keepdims=True)
            extra = OTHER_GAMMA * (np.abs(b) + _break_mag(tv, pos)) / (1 - OTHER_GAMMA) + UNDERFLOW / cmin
            d = d + np.where(rows[:, None], extra, 0.0)
        d = np.where(np.isfinite(d), d, np.inf)
        lo = _cdfs(tv, dn, info, b - d)[0]  # Pr(U < b - d)
        hi = _cdfs(tv, dn, info, b + d)[1]  # Pr(U <= b + d)
    band = np.where(np.isfinite(d), np.maximum(hi - lo, 0.0), 1.0)
    out = np.minimum(np.sum(band, axis=1) + _overflow(tv, dn, info, pos), 1.0)
    if np.max(out, initial=0.0) > 1e-9:
        tv.notes.add(D.bound_other_rounding(float(np.max(out))))
    return out


def _overflow(tv: TemplateValues, dn: int, info: Direction, pos: list[int]) -> np.ndarray:
    """Pr(the program's arithmetic on the way to some atom overflows): an intermediate of magnitude at most
    |offsets| + big |X| can reach the largest double only where |X| >= (max double / 4) / big (offsets
    beyond max double / 4 are already in the rounding band as an infinite magnitude)."""
    with np.errstate(all="ignore"):
        big = np.max(np.abs(tv.values_at(tv.t.big[:, pos])), axis=1, keepdims=True) if pos else np.zeros((tv.n, 1))
        lim = np.where(big > 0, (np.finfo(float).max / 4) / big, np.inf)
        lt = _cdfs(tv, dn, info, -lim)[1]  # Pr(X <= -lim)
        ge = _cdfs(tv, dn, info, lim)[3]  # Pr(X >= lim)
    mass = np.where(np.isfinite(lim), lt + ge, 0.0)[:, 0]
    return np.where(np.isnan(mass), 1.0, mass)  # type: ignore[no-any-return]


def _cdfs(tv: TemplateValues, dn: int, info: Direction, x: np.ndarray,
          mag: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
    """Pr(U < x), Pr(U <= x), Pr(U > x), Pr(U >= x) for the direction's variable, and (Gaussian) the
    rounding allowance of the standardised x. A Gaussian direction is measured scale-free (see moments);
    any other family through its ``cdfs``, after its parameters are checked against its rules."""
    if info.kind == Kind.GAUSS:
        mo = tv.moments(dn)
        h, err = tv.standard_err(dn, x, 1.0, mag)
        if mo.sd.all():  # no point masses
            cdf, sf = special.ndtr(h), special.ndtr(-h)
            return cdf, cdf, sf, sf, err
        s = mo.sd[:, None]
        m = tv.point(dn)[:, None]
        cdf = np.where(s > 0, special.ndtr(h), (m <= x).astype(float))
        cdf_lt = np.where(s > 0, cdf, (m < x).astype(float))
        sf = np.where(s > 0, special.ndtr(-h), (m > x).astype(float))
        sf_ge = np.where(s > 0, sf, (m >= x).astype(float))
        return cdf_lt, cdf, sf, sf_ge, err
    fam = BY_OP[info.family]
    assert fam.cdfs is not None  # affine.py gives a base variable only to families with cdfs
    prm = tv.values_at(info.params)
    args = [prm[:, j:j + 1] for j in range(prm.shape[1])]
    if args:  # the family's rules, and every parameter finite
        broken, _ = fam.invalid(args)
        bad = np.asarray(np.any(broken, axis=1)) | ~np.isfinite(prm).all(axis=1)
        tv.flag(bad, D.bound_family_param_invalid(info.family), info.pos)
    if fam.discrete:  # a count's cdf at k >= 2**52 is evaluated at k + 1, which rounds: not measured exactly
        with np.errstate(invalid="ignore"):
            huge = np.any(np.abs(x) >= 2.0**52, axis=tuple(range(1, x.ndim)))
        tv.flag(np.asarray(huge), D.bound_count_too_large(), info.pos)
    with np.errstate(all="ignore"):
        lt, le, gt, ge = fam.cdfs(args, x)
    return lt, le, gt, ge, np.zeros(0)


def exact_2d(tv: TemplateValues, f: Formula, pos: list[int], d1: int, d2: int) -> Bounds | None:
    """A formula whose atoms compare two Gaussian directions; None when their correlation would cost too
    many covariance entries (the caller combines the parts instead)."""
    s1 = tv.moments(d1).sd
    s2 = tv.moments(d2).sd
    r = tv.corr(d1, d2)
    if r is None:
        return None
    ok = (s1 > 0) & (s2 > 0) & (np.abs(r) < 1 - 1e-12)
    p1 = [p for p in pos if tv.t.dir_of[p] == d1]
    p2 = [p for p in pos if tv.t.dir_of[p] == d2]
    b1, err1 = tv.standard_err(d1, _breaks(tv, p1), 1.0, _break_mag(tv, p1))
    b2, err2 = tv.standard_err(d2, _breaks(tv, p2), 1.0, _break_mag(tv, p2))
    err = np.sum(err1, axis=1) + np.sum(err2, axis=1)  # a break line moved by delta moves <= phi * delta
    b1 = np.nan_to_num(b1, posinf=0.0, neginf=0.0)
    b2 = np.nan_to_num(b2, posinf=0.0, neginf=0.0)
    n = tv.n

    def reps(b: np.ndarray) -> np.ndarray:
        span = np.abs(b).max(axis=1, keepdims=True) + 1.0
        return np.concatenate([b[:, :1] - span, (b[:, :-1] + b[:, 1:]) / 2, b[:, -1:] + span], axis=1)

    r1, r2 = reps(b1), reps(b2)  # (n, k1+1), (n, k2+1)
    z1 = tv.unstandard(d1, r1[:, :, None])
    z2 = tv.unstandard(d2, r2[:, None, :])
    shape = (n, r1.shape[1], r2.shape[1])
    truth = {p: np.broadcast_to(_compare(tv, p, z1), shape) for p in p1}
    truth.update({p: np.broadcast_to(_compare(tv, p, z2), shape) for p in p2})
    val = atom_truth(tv, f, truth, shape)
    inf = np.full((n, 1), np.inf)
    g1 = np.concatenate([-inf, b1, inf], axis=1)
    g2 = np.concatenate([-inf, b2, inf], axis=1)
    H = np.broadcast_to(g1[:, :, None], (n, g1.shape[1], g2.shape[1]))
    K = np.broadcast_to(g2[:, None, :], (n, g1.shape[1], g2.shape[1]))
    R = np.broadcast_to(r[:, None, None], H.shape)
    F = bvn_lower(H, K, R)
    mass = F[:, 1:, 1:] - F[:, :-1, 1:] - F[:, 1:, :-1] + F[:, :-1, :-1]
    mass = np.maximum(mass, 0.0)
    p_lo = np.sum(mass * val, axis=(1, 2))
    q_lo = np.sum(mass * ~val, axis=(1, 2))
    if not np.all(ok):
        tv.notes.add(D.bound_degenerate_pair())
    # r is the rounded correlation: each interior F moves by at most r_err * max phi_2 <= r_err / (2 pi
    # sqrt(1 - r_hi^2)) between r and the true one, and each F enters at most 4 cells' masses
    r_err = tv.corr_err(d1, d2)
    r_hi = np.minimum(np.abs(r) + r_err, 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        err = err + 4.0 * b1.shape[1] * b2.shape[1] * r_err / (2.0 * np.pi * np.sqrt(1.0 - r_hi * r_hi))
    err = np.where(np.isnan(err), np.inf, err)
    p_lo = np.where(ok, np.maximum(p_lo - err - SLACK, 0.0), 0.0)
    q_lo = np.where(ok, np.maximum(q_lo - err - SLACK, 0.0), 0.0)
    return p_lo, q_lo
