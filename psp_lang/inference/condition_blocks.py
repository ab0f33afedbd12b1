"""The conditioning level of ``blocks`` (two independent blocks): one block measured exactly per set of
steps, the other conditioned on one direction with cells, its other direction cut at the steps' ends.

Setting (see ``blocks``). Row by row, the component has two independent blocks, each whitened to
xi ~ N(0, I_2) (a 1-D block uses only its first coordinate); step k fails on F_k = A_k and B_k,
A_k = {v_k.xi_E in [a_k, b_k]} in the exact block E, B_k = {w_k.xi_C in [c_k, d_k]} in the conditioned
block C (|v| = |w| = 1; a block the step does not read has the whole line). Pr(component false) =
Pr(union F_k) = E over xi_C of g(S(xi_C)), S(xi_C) = {k : xi_C in B_k}, g(S) = Pr(union_{k in S} A_k).
The blocks are chosen per row: E is the block whose own union is nearer its chain value (``self_gap``: in
Figure 3, the x block, whose windows never re-enter); the steps are taken in E's value-determined order
(``blocks._order``: by direction, i.e. time for Figure 3).

Bounds on g(S) for any set S = {k_1 < ... < k_n} (``set_bounds``, ``_sweep``):
- above, Hunter's bound along the path k_1 - k_2 - ... - k_n (a spanning tree of S):
  g(S) <= sum_S Pr(A_k) - sum_l Pr(A_{k_l} and A_{k_{l+1}}) (lower bounds of the pairs: rectangles of a
  bivariate normal, ``bvn_bracket``'s sound ends);
- below, a sign-change cover: with H_k = {v_k.xi > b_k}, L_k = {v_k.xi < a_k} (disjoint, H_k or L_k is
  the complement of A_k up to a null set), a point in no A_k of S has a sign H/L at each k_l: either
  the same sign at k_1 and k_n, or the sign changes between some k_l and k_{l+1}. So
  1 - g(S) <= Pr(H_{k_1} H_{k_n}) + Pr(L_{k_1} L_{k_n}) + sum_l [Pr(H_{k_l} L_{k_{l+1}}) + Pr(L_{k_l} H_{k_{l+1}})]
  (upper bounds of the orthants), and g(S) >= max_S Pr(A_k) too. Both hold for any events; they
  coincide (the bounds are exact) when each point's steps in A form one run of the order and its sign
  changes at most once (Figure 3's x block: the distance is affine in t for each point).
Consecutive members that are neighbours in the order use pair terms computed once per row (``Exact``);
the others (gaps) and the (k_1, k_n) ends are computed once per distinct pair of a call.

Conditioning. Per row, C's frame (u, f) (``frame``: f the steps' dominant direction, u perpendicular) gives
independent standard normals U = u.xi_C, W = f.xi_C; given U = u, B_k is an interval of W with ends
linear in u. On a cell [u0, u1] of U, ``cell_boxes`` gives per step an outer interval (holding B_k's slice
for every u of the cell) and an inner one (held by every slice). Sort the 2m outer ends: between two
consecutive ends every step's outer interval either holds the whole elementary interval or misses its
interior, so on it the outer set S_out is constant and holds S(u, w) for every (u, w) of cell x
elementary interval; likewise the inner set S_in (from the inner ends) is held by S(u, w). g is
monotone, so with W independent of U:
  sum_e Pr(W in e) g_lo(S_in(e)) <= Pr(union F and U in cell) / Pr(U in cell) <= sum_e Pr(W in e) g_hi(S_out(e)).
``_sweep`` computes these sums without forming the sets: each step covers a range of elementary intervals
(the ranks of its ends), so counts and sums over the set (of Pr(A_k), of the neighbour pairs' terms) are
difference arrays, and the runs' starts and ends (where k is in and k - 1 resp. k + 1 is out: at most two
rank ranges per step) are listed, giving each set's first and last member and gaps. Cells: rounds of
bisection (``_adaptive``) of the cells contributing most mass x (upper - lower), starting from equal
N(0, 2)-mass cells of [-R, R], the cell evaluations fixed by a work count (``blocks.COND_WORK``), never by
time. The mass of |U| > R (2 Phi(-R) < 1e-16) counts as failure in the upper bound and as nothing in the lower.
Steps dropped as negligible (``blocks.NEGLIGIBLE``) add their failure bounds to the upper bound.

Floating point. (1) The program's own rounding: Pr(program's union) is within sum_k e_k of the exact
union (``blocks``' bands, per step), subtracted from the lower and added to the upper bound. (2) The
rotation: u = (-f1, f0) exactly, so u.f = 0 exactly and |f|^2 = 1 + d with |d| <= 4 eps: (U, W) are
independent N(0, 1 + d), and the coefficients carry a few ulps; ``cell_boxes`` widens the outer and
narrows the inner intervals by TOL_W (1 + |a| + |b| + |beta| R) / |alpha| (1 + 1 / |alpha|), more than
those errors move an end (limits are first clipped to +-40: each clipped event misses a mass below
2 Phi(-40) < 1e-300, added per step as CLIP_MASS to the upper bound; the exact block's limits likewise).
A coefficient alpha of exactly 0 (the event reads U only) is decided per cell (the whole line, or empty,
or outer the line and inner empty); a NaN end is never assumed (outer the line, inner empty). (3) Phi is
trusted to 1e-15 absolute: an elementary interval's mass to PART_TOL, a cell's mass to MASS_TOL, each
taken on the pessimistic side; each bivariate normal end to 1e-15 (``bvn_bracket``, which also covers the
rounding of the correlation of two unit directions), so a rectangle or a pair of orthants to PAIR_TOL_E;
a set's bound moves by at most SET_TOL per member plus 4 (E + 1) eps times the sum of its terms'
magnitudes (the difference arrays' cumulative sums), allowed on the pessimistic side; sums over cells
and intervals carry their count in ulps; ``formula.SLACK`` is subtracted by the caller. A non-finite
result gives [0, 1]; the runs' starts and ends must pair up, else the trivial bound is used (never
assumed). Bounds are clipped to [0, 1].
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy import special

from .bvn import bvn_bracket

R = 8.3  # conditioning cells cover |U| <= R (the mass beyond, 2 Phi(-8.3) = 1e-16, counts as failure)
TOL_W = 1e-13  # relative allowance of a box end (see the module docstring, (2))
MASS_TOL = 5e-15  # absolute allowance of one cell's mass (four Phi values)
CLIP = 40.0  # limits are clipped here (each event loses a mass below CLIP_MASS) ...
CLIP_MASS = 1e-300  # ... added per step to the upper bound
EPS = 2.0**-52


@dataclass(frozen=True)
class Frame:
    """One block's conditioning frame for one row: per step alpha (on W) and beta (on U), the clipped
    limits, and whether the block's events depend on U at all."""

    alpha: np.ndarray  # (m,)
    beta: np.ndarray  # (m,)
    a: np.ndarray  # (m,)
    b: np.ndarray  # (m,)
    conditioned: bool


def frame(v: np.ndarray, a: np.ndarray, b: np.ndarray, w: np.ndarray) -> Frame:
    """The frame of one block: v (m, 2) unit directions, [a, b] (m,) limits, w (m,) weights."""
    M00, M01, M11 = float(np.sum(w * v[:, 0] ** 2)), float(np.sum(w * v[:, 0] * v[:, 1])), float(np.sum(w * v[:, 1] ** 2))
    psi = 0.5 * np.arctan2(2.0 * M01, M00 - M11)
    f0, f1 = np.cos(psi), np.sin(psi)
    alpha = v[:, 0] * f0 + v[:, 1] * f1
    beta = v[:, 0] * (-f1) + v[:, 1] * f0
    return Frame(alpha, beta, np.clip(a, -CLIP, CLIP), np.clip(b, -CLIP, CLIP), bool(np.any(beta != 0.0)))


def cell_boxes(fr: Frame, u0: np.ndarray, u1: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per cell [u0, u1] (c,) and step: the outer and inner W-intervals (lo_out, hi_out, lo_in, hi_in),
    each (c, m), rounding allowances included (see the module docstring, (2)); an empty inner interval
    has lo_in >= hi_in."""
    al, be, a, b = fr.alpha[None, :], fr.beta[None, :], fr.a[None, :], fr.b[None, :]
    U0, U1 = u0[:, None], u1[:, None]
    zero = al == 0.0
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        s = np.where(zero, 1.0, al)
        ends = [(a - be * U0) / s, (a - be * U1) / s, (b - be * U0) / s, (b - be * U1) / s]
        lo_a, lo_b = np.minimum(ends[0], ends[1]), np.maximum(ends[0], ends[1])  # the a-end over the cell
        hi_a, hi_b = np.minimum(ends[2], ends[3]), np.maximum(ends[2], ends[3])  # the b-end over the cell
        neg = al < 0  # dividing by a negative alpha swaps the ends
        lo_out = np.where(neg, hi_a, lo_a)
        hi_out = np.where(neg, lo_b, hi_b)
        lo_in = np.where(neg, hi_b, lo_b)
        hi_in = np.where(neg, lo_a, hi_a)
        ab = np.abs(s)
        tol = TOL_W * (1.0 + np.abs(a) + np.abs(b) + np.abs(be) * np.maximum(np.abs(U0), np.abs(U1))) / ab * (1.0 + 1.0 / ab)
        lo_out, hi_out = lo_out - tol, hi_out + tol
        lo_in, hi_in = lo_in + tol, hi_in - tol
        # alpha == 0: the event reads U only, decided per cell
        x0, x1 = np.minimum(be * U0, be * U1), np.maximum(be * U0, be * U1)
        inside = (x0 > a) & (x1 < b)
        miss = (x1 < a) | (x0 > b) | (a >= b)
        lo_out = np.where(zero, np.where(miss, 0.0, -np.inf), lo_out)
        hi_out = np.where(zero, np.where(miss, 0.0, np.inf), hi_out)
        lo_in = np.where(zero, np.where(inside, -np.inf, 0.0), lo_in)
        hi_in = np.where(zero, np.where(inside, np.inf, 0.0), hi_in)
        bad = np.isnan(lo_out) | np.isnan(hi_out) | np.isnan(lo_in) | np.isnan(hi_in)  # never assumed: the line
        lo_out, hi_out = np.where(bad, -np.inf, lo_out), np.where(bad, np.inf, hi_out)
        lo_in, hi_in = np.where(bad, 0.0, lo_in), np.where(bad, 0.0, hi_in)
        empty = a >= b  # an empty event (blocks sets a = b = 0 there)
        lo_out, hi_out = np.where(empty, 0.0, lo_out), np.where(empty, 0.0, hi_out)
        lo_in, hi_in = np.where(empty, 0.0, lo_in), np.where(empty, 0.0, hi_in)
    return lo_out, hi_out, lo_in, hi_in


def _phi(x: np.ndarray) -> np.ndarray:
    """Phi, clipped to [0, 1]."""
    return np.clip(special.ndtr(x), 0.0, 1.0)  # type: ignore[no-any-return]


PAIR_TOL_E = 4e-15  # absolute error of one rectangle / orthant sum of the exact block (bvn_bracket's ends, ~1e-15 each)
SET_TOL = 1e-14  # absolute allowance per step of one set's chain or sign-change sum (sums of |S| + gaps terms)
PART_TOL = 2e-15  # absolute error of one elementary interval's mass (two Phi values)


@dataclass(frozen=True)
class Exact:
    """The exact block's per-step numbers, in the measuring order: the clipped limits and directions, the
    interval probabilities (lower, upper), the adjacent rectangles' lower bounds and the adjacent sign
    changes' upper bounds."""

    v: np.ndarray  # (m, 2)
    a: np.ndarray  # (m,)
    b: np.ndarray  # (m,)
    q_lo: np.ndarray  # (m,)
    q_hi: np.ndarray  # (m,)
    p_lo: np.ndarray  # (m - 1,) Pr(A_k and A_{k+1}) >=
    c_hi: np.ndarray  # (m - 1,) Pr(sign change between k and k + 1) <=
    cache: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict, compare=False, repr=False)


def _cached(ex: Exact, kind: str, key: np.ndarray, fn: Callable[[Exact, np.ndarray, np.ndarray], np.ndarray]
            ) -> np.ndarray:
    """fn(ex, key // m, key % m) for sorted distinct pair keys, each pair computed once per Exact (the
    values of one pair are the same numbers whichever call asks)."""
    m = len(ex.a)
    have_k, have_v = ex.cache.get(kind, (np.zeros(0, dtype=np.int64), np.zeros(0)))
    at = np.minimum(np.searchsorted(have_k, key), max(len(have_k) - 1, 0))
    hit = (have_k[at] == key) if len(have_k) else np.zeros(len(key), dtype=bool)
    out = np.empty(len(key))
    out[hit] = have_v[at[hit]]
    new = key[~hit]
    if len(new):
        out[~hit] = fn(ex, new // m, new % m)
        k2 = np.concatenate([have_k, new])
        o = np.argsort(k2, kind="stable")
        ex.cache[kind] = (k2[o], np.concatenate([have_v, out[~hit]])[o])
    return out


def _corr(v: np.ndarray, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    return np.clip(v[i, 0] * v[j, 0] + v[i, 1] * v[j, 1], -1.0, 1.0)  # type: ignore[no-any-return]


def _brackets(h: list[np.ndarray], k: list[np.ndarray], r: list[np.ndarray]) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """``bvn_bracket`` of several equal-length argument lists in one call: (lower ends, upper ends) per list."""
    n = len(h[0])
    lo, hi = bvn_bracket(np.concatenate(h), np.concatenate(k), np.concatenate(r))
    return [lo[i * n:(i + 1) * n] for i in range(len(h))], [hi[i * n:(i + 1) * n] for i in range(len(h))]


def _rect_lo(ex: Exact, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Lower bounds on Pr(A_i and A_j): the four corners of the bivariate normal, each bracketed."""
    r = _corr(ex.v, i, j)
    lo, hi = _brackets([ex.b[i], ex.a[i], ex.b[i], ex.a[i]], [ex.b[j], ex.b[j], ex.a[j], ex.a[j]], [r, r, r, r])
    return np.maximum(lo[0] - hi[1] - hi[2] + lo[3] - PAIR_TOL_E, 0.0)  # type: ignore[no-any-return]


def _change_hi(ex: Exact, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Upper bounds on Pr(above at i and below at j) + Pr(below at i and above at j)."""
    r = _corr(ex.v, i, j)
    # v_i.xi > b_i and v_j.xi < a_j: (-v_i.xi < -b_i, v_j.xi < a_j), correlation -r; and the mirror
    _, hi = _brackets([-ex.b[i], ex.a[i]], [ex.a[j], -ex.b[j]], [-r, -r])
    return np.minimum(hi[0] + hi[1] + PAIR_TOL_E, 1.0)  # type: ignore[no-any-return]


def _ends_hi(ex: Exact, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Upper bounds on Pr(above at i and at j) + Pr(below at i and at j)."""
    r = _corr(ex.v, i, j)
    _, hi = _brackets([-ex.b[i], ex.a[i]], [-ex.b[j], ex.a[j]], [r, r])
    return np.minimum(hi[0] + hi[1] + PAIR_TOL_E, 1.0)  # type: ignore[no-any-return]


def exact_block(v: np.ndarray, a: np.ndarray, b: np.ndarray) -> Exact:
    """The exact block's numbers for steps already in the measuring order (v (m, 2), limits (m,))."""
    a, b = np.clip(a, -CLIP, CLIP), np.clip(b, -CLIP, CLIP)
    b = np.maximum(a, b)
    q = np.where(a > 0, special.ndtr(-a) - special.ndtr(-b), special.ndtr(b) - special.ndtr(a))
    q_lo, q_hi = np.clip(q - 1e-15, 0.0, 1.0), np.clip(q + 1e-15, 0.0, 1.0)
    ex = Exact(v, a, b, q_lo, q_hi, np.zeros(0), np.zeros(0))
    i = np.arange(len(a) - 1)
    return Exact(v, a, b, q_lo, q_hi, _rect_lo(ex, i, i + 1), _change_hi(ex, i, i + 1))


def set_bounds(ex: Exact, S: np.ndarray, upper: bool) -> np.ndarray:
    """Per row of S (N, m) (a set of steps), a bound on Pr(union of A_k, k in the set): the upper bound by
    Hunter's chain along the set (consecutive members joined), or the lower bound by the sign-change cover
    (see the module docstring); 0 for an empty set. Pairs are computed once per distinct pair."""
    N, m = S.shape
    out = np.zeros(N)
    if N == 0 or m == 0:
        return out
    adj = (S[:, :-1] & S[:, 1:]).astype(float)
    size = S.sum(axis=1)
    pad = np.zeros((N, 1), dtype=bool)
    d = np.diff(np.concatenate([pad, S, pad], axis=1).astype(np.int8), axis=1)
    rs, ks = np.nonzero(d == 1)  # run starts (row-major: sorted by row, then step)
    _, ke = np.nonzero(d == -1)
    ke = ke - 1  # run ends
    same = rs[1:] == rs[:-1]
    gr, gs, gt = rs[1:][same], ke[:-1][same], ks[1:][same]  # gaps: a run's end and the next run's start
    if upper:
        val = S.astype(float) @ ex.q_hi - adj @ ex.p_lo
        if len(gr):
            key, inv = np.unique(gs * m + gt, return_inverse=True)
            val -= np.bincount(gr, weights=_cached(ex, "rect", key, _rect_lo)[inv], minlength=N)
        val = val + SET_TOL * (size + 2)
        return np.where(size > 0, np.clip(val, 0.0, 1.0), 0.0)  # type: ignore[no-any-return]
    val = 1.0 - adj @ ex.c_hi
    if len(gr):
        key, inv = np.unique(gs * m + gt, return_inverse=True)
        val -= np.bincount(gr, weights=_cached(ex, "change", key, _change_hi)[inv], minlength=N)
    if len(rs):
        first_of = np.r_[True, ~same]
        last_of = np.r_[~same, True]
        rows = rs[first_of]
        key, inv = np.unique(ks[first_of] * m + ke[last_of], return_inverse=True)
        val[rows] -= _cached(ex, "ends", key, _ends_hi)[inv]
    qmax = np.max(np.where(S, ex.q_lo[None, :], 0.0), axis=1)
    val = np.maximum(val - SET_TOL * (size + 2), qmax)
    return np.where(size > 0, np.clip(val, 0.0, 1.0), 0.0)  # type: ignore[no-any-return]


def _ranged(start: np.ndarray, stop: np.ndarray, w: np.ndarray | float, E: int) -> np.ndarray:
    """Per cell (rows of start/stop, (c, k)): sum of w over the ranges [start, stop) covering each of the
    E positions, by a difference array and a cumulative sum: (c, E)."""
    c = start.shape[0]
    base = (np.arange(c) * (E + 1))[:, None]
    wt = np.broadcast_to(w, start.shape).ravel()
    d = np.bincount((base + start).ravel(), weights=wt, minlength=c * (E + 1))
    d -= np.bincount((base + stop).ravel(), weights=wt, minlength=c * (E + 1))
    return np.cumsum(d.reshape(c, E + 1), axis=1)[:, :E]  # type: ignore[no-any-return]


def _expand(cell: np.ndarray, start: np.ndarray, stop: np.ndarray, k: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The (cell, position, step) triples of the ranges [start, stop) (flat arrays, empty ranges skipped)."""
    n = np.maximum(stop - start, 0)
    tot = int(n.sum())
    idx = np.repeat(np.arange(len(n)), n)
    off = np.arange(tot) - np.repeat(np.cumsum(n) - n, n)
    return cell[idx], start[idx] + off, k[idx]


def _ranks(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The sorted ends of each cell's W-intervals (c, m) with -inf and inf added (c, 2m + 2), and each step's
    range of elementary intervals [plo, phi) (empty, [0, 0), for an empty interval); interval e lies
    between sorted ends e and e + 1."""
    c, m = lo.shape
    ok = hi > lo  # (NaN ends were made the line or empty by cell_boxes)
    Z = np.concatenate([np.full((c, 1), -np.inf), np.where(ok, lo, np.inf), np.where(ok, hi, np.inf),
                        np.full((c, 1), np.inf)], axis=1)
    order = np.argsort(Z, axis=1, kind="stable")
    Zs = np.take_along_axis(Z, order, axis=1)
    pos = np.empty_like(order)
    np.put_along_axis(pos, order, np.broadcast_to(np.arange(2 * m + 2), (c, 2 * m + 2)), axis=1)
    plo = np.where(ok, pos[:, 1:m + 1], 0)
    phi = np.where(ok, pos[:, m + 1:2 * m + 1], 0)
    return Zs, plo, phi, ok


def _runs(plo: np.ndarray, phi: np.ndarray, live: np.ndarray, E: int
          ) -> tuple[np.ndarray | None, np.ndarray, np.ndarray]:
    """The runs of the sets of the live elementary intervals (live (c, E)), each step k covering [plo, phi)
    of its cell: (key = cell * E + e, start, end) per run, sorted by key then start; key None if the starts
    and ends do not pair up (never assumed)."""
    c, m = plo.shape
    # the runs: k starts one where k is in and k - 1 out (I_k minus I_{k-1}: two rank ranges), ends one
    # where k + 1 is out
    cells = np.broadcast_to(np.arange(c)[:, None], (c, m))
    steps = np.broadcast_to(np.arange(m)[None, :], (c, m))
    trip = []
    for nb in (-1, 1):
        if nb < 0:
            plo_n = np.concatenate([np.zeros((c, 1), plo.dtype), plo[:, :-1]], axis=1)
            phi_n = np.concatenate([np.zeros((c, 1), phi.dtype), phi[:, :-1]], axis=1)
        else:
            plo_n = np.concatenate([plo[:, 1:], np.zeros((c, 1), plo.dtype)], axis=1)
            phi_n = np.concatenate([phi[:, 1:], np.zeros((c, 1), phi.dtype)], axis=1)
        empty_n = phi_n <= plo_n
        r1 = (plo, np.where(empty_n, plo, np.minimum(phi, plo_n)))
        r2 = (np.where(empty_n, plo, np.maximum(plo, phi_n)), phi)
        parts = [_expand(cells.ravel(), r[0].ravel(), np.maximum(r[0], r[1]).ravel(), steps.ravel()) for r in (r1, r2)]
        ce = np.concatenate([parts[0][0], parts[1][0]])
        ee = np.concatenate([parts[0][1], parts[1][1]])
        ke = np.concatenate([parts[0][2], parts[1][2]])
        g = ce * E + ee
        keep = live.ravel()[g]
        key = np.sort(g[keep] * m + ke[keep])
        trip.append((key // m, key % m))
    (gs_, ks), (ge_, ke_) = trip
    if len(gs_) != len(ge_) or not np.array_equal(gs_, ge_):
        return None, ks, ke_
    return gs_, ks, ke_


def _sweep(ex: Exact, lo: np.ndarray, hi: np.ndarray, upper: bool) -> np.ndarray:
    """Per cell (rows of lo, hi: (c, m) the steps' W-intervals), the sum over the elementary intervals of the
    W line (between the sorted ends: on each, every step is in or out) of mass x the set's bound
    (``set_bounds``' chain above, sign-change cover below), without forming the sets: each step covers a
    range of elementary intervals (of its ends' ranks); counts and sums by difference arrays, and the runs'
    starts and ends (the ranges where k is in and k - 1 / k + 1 out) listed, few per interval."""
    c, m = lo.shape
    E = 2 * m + 1
    Zs, plo, phi, ok = _ranks(lo, hi)
    mass = np.maximum(_phi(Zs[:, 1:]) - _phi(Zs[:, :-1]), 0.0)  # (c, E)
    mass = np.where(upper, mass + PART_TOL, np.maximum(mass - PART_TOL, 0.0)) * (Zs[:, 1:] > Zs[:, :-1])
    cnt = _ranged(plo, phi, 1.0, E)
    a0 = np.maximum(plo[:, :-1], plo[:, 1:])
    a1 = np.minimum(phi[:, :-1], phi[:, 1:])
    a1 = np.maximum(a0, a1)
    nadj = _ranged(a0, a1, 1.0, E)
    if upper:
        val = _ranged(plo, phi, ex.q_hi[None, :], E) - _ranged(a0, a1, ex.p_lo[None, :], E)
        scale = float(np.sum(ex.q_hi) + np.sum(ex.p_lo))
    else:
        val = 1.0 - _ranged(a0, a1, ex.c_hi[None, :], E)
        scale = 1.0 + float(np.sum(ex.c_hi))
    live = (mass > 0) & (cnt > 0.5)
    gs_, ks, ke_ = _runs(plo, phi, live, E)
    nr = cnt - nadj
    flat_val = val.ravel()
    if gs_ is None or len(gs_) != int(np.sum(np.where(live, nr, 0.0)) + 0.5):
        return np.where(upper, np.sum(mass, axis=1), 0.0)  # never assumed: an inconsistent sweep gives the trivial bound
    same = gs_[1:] == gs_[:-1]
    grow, gs, gt = gs_[1:][same], ke_[:-1][same], ks[1:][same]  # gaps: a run's end and the next run's start
    if len(grow):
        key, inv = np.unique(gs * m + gt, return_inverse=True)
        w = (_cached(ex, "rect", key, _rect_lo) if upper else _cached(ex, "change", key, _change_hi))[inv]
        flat_val -= np.bincount(grow, weights=w, minlength=c * E)
    if not upper and len(gs_):
        first_of = np.r_[True, ~same]
        last_of = np.r_[~same, True]
        key, inv = np.unique(ks[first_of] * m + ke_[last_of], return_inverse=True)
        flat_val[gs_[first_of]] -= _cached(ex, "ends", key, _ends_hi)[inv]
    val = flat_val.reshape(c, E)
    tol = SET_TOL * (cnt + 2.0) + 4.0 * (E + 1) * EPS * scale
    val = np.clip(val + tol if upper else val - tol, 0.0, 1.0)
    return np.sum(np.where(live, mass * val, 0.0), axis=1)  # type: ignore[no-any-return]


def _cell_sums(ex: Exact, fr: Frame, u0: np.ndarray, u1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per conditioning cell [u0, u1]: bounds on Pr(union of the failures | U in the cell) (lower, upper)."""
    lo_o, hi_o, lo_i, hi_i = cell_boxes(fr, u0, u1)
    hi_c = _sweep(ex, lo_o, hi_o, True)
    lo_c = _sweep(ex, lo_i, hi_i, False)
    # the sums over the elementary intervals: far fewer than 1e12 / 4 terms, so 1e-12 relative covers them
    return np.clip(lo_c * (1.0 - 1e-12), 0.0, 1.0), np.clip(hi_c * (1.0 + 1e-12) + 1e-13, 0.0, 1.0)


def self_gap(ex: Exact) -> float:
    """How far the union of one block's events is from its chain value along the order: the upper bound
    minus the lower bound of ``set_bounds`` on all the steps (0 where each point's steps form one run)."""
    S = np.ones((1, len(ex.a)), dtype=bool)
    return float(set_bounds(ex, S, True)[0] - set_bounds(ex, S, False)[0])


SPREAD = 1.4142135623730951  # cells are placed by the masses of N(0, SPREAD^2): wider than U's own in the tails
FIRST = 2  # the first round evaluates cells / FIRST cells; each later round splits the widest


def _split_points(u0: np.ndarray, u1: np.ndarray) -> np.ndarray:
    """The mass midpoint of each cell under N(0, SPREAD^2) (finite cells within [-R, R])."""
    return SPREAD * special.ndtri(0.5 * (_phi(u0 / SPREAD) + _phi(u1 / SPREAD)))  # type: ignore[no-any-return]


def _adaptive(ex: Exact, fr: Frame, cells: int) -> tuple[float, float, int]:
    """Bounds on Pr(union of the failures) from about ``cells`` cell evaluations of U in [-R, R]: cells / FIRST
    cells of equal N(0, SPREAD^2) mass, then rounds bisecting the cells of largest mass x width, each round
    at most half the cells and half the evaluations left. Returns (lower, upper, cells summed); the mass
    beyond +-R counts as failure in the upper bound."""
    k0 = max(2, cells // FIRST)
    e = SPREAD * special.ndtri(np.linspace(0.0, 1.0, k0 + 1))
    e[0], e[-1] = -R, R
    e = np.clip(e, -R, R)
    u0, u1 = e[:-1], e[1:]
    lo_c, hi_c = _cell_sums(ex, fr, u0, u1)
    left = cells - k0
    while left >= 2:
        mass = _phi(u1) - _phi(u0)
        width = mass * (hi_c - lo_c)
        k = min((len(u0) + 1) // 2, left // 2)
        pick = np.argsort(-width, kind="stable")[:k]
        pick = pick[width[pick] > 0]
        if len(pick) == 0:
            break
        mid = _split_points(u0[pick], u1[pick])
        keep = np.ones(len(u0), dtype=bool)
        keep[pick] = False
        n0, n1 = np.concatenate([u0[pick], mid]), np.concatenate([mid, u1[pick]])
        lo_n, hi_n = _cell_sums(ex, fr, n0, n1)
        u0, u1 = np.concatenate([u0[keep], n0]), np.concatenate([u1[keep], n1])
        lo_c, hi_c = np.concatenate([lo_c[keep], lo_n]), np.concatenate([hi_c[keep], hi_n])
        left -= 2 * len(pick)
    M = _phi(u1) - _phi(u0)
    lo = float(np.sum(np.maximum(M - MASS_TOL, 0.0) * lo_c))
    hi = float(np.sum(np.minimum(M + MASS_TOL, 1.0) * hi_c)) + 2.0 * float(_phi(np.array(-R))) + 2 * MASS_TOL
    return lo, hi, len(M)


def exact_fail(ex: Exact, v: np.ndarray, a: np.ndarray, b: np.ndarray, q_hi: np.ndarray, e: np.ndarray,
               order: np.ndarray, exact_g: int, cells: int) -> tuple[float, float]:
    """Lower and upper bounds on Pr(union of the failures) of one row (two blocks): block ``exact_g``
    measured exactly per set of steps, the other conditioned on one direction in about ``cells`` cells,
    given its other direction the elementary intervals of the line (see the module docstring).
    ``order``: the steps measured, in a value-determined order (the others' q_hi are added to the upper
    bound); ``ex`` the exact block's numbers for those steps in that order (``exact_block``)."""
    rest = np.ones(len(q_hi), dtype=bool)
    rest[order] = False
    dropped = float(np.sum(q_hi[rest]))
    band = float(np.sum(e))
    if len(order) == 0:
        return 0.0, min(1.0, dropped + band)
    cg = 1 - exact_g
    fr = frame(v[order, cg], a[order, cg], b[order, cg],
               q_hi[order] * (np.isfinite(a[order, cg]) | np.isfinite(b[order, cg])))
    if fr.conditioned:
        lo, hi, n_cells = _adaptive(ex, fr, cells)
    else:  # the conditioned block's events do not read U: one cell, the whole line, read at U = 0
        lo_c, hi_c = _cell_sums(ex, fr, np.zeros(1), np.zeros(1))
        lo, hi, n_cells = float(lo_c[0]), float(hi_c[0]), 1
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return 0.0, 1.0
    lo = lo * (1.0 - 4 * n_cells * EPS) - band
    hi = hi * (1.0 + 4 * n_cells * EPS) + dropped + band + CLIP_MASS * len(q_hi)
    return max(0.0, lo), min(1.0, hi)
