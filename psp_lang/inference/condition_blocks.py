"""Conditioning levels of ``blocks`` (two independent blocks): cells of one direction per block in, the
union of the failures measured exactly given the cell's direction values out, summed over the cells.

Setting (see ``blocks``). Row by row, the component has K = 2 independent blocks, each whitened to
xi_b ~ N(0, I_2) (a 1-D block uses only its first coordinate), and step t fails on
F_t = {v_{t,0}.xi_0 in [a_{t,0}, b_{t,0}]} and {v_{t,1}.xi_1 in [a_{t,1}, b_{t,1}]} (|v| = 1; a block the
step does not read has the whole line). Pr(component false) = Pr(union of F_t).

Conditioning. Per block pick an orthonormal pair (u_b, f_b) (f_b the top eigenvector of
sum_t q_t v_t v_t^T, the steps' dominant direction, u_b perpendicular to it) and write U_b = u_b.xi_b,
W_b = f_b.xi_b: four independent standard normals. Step t's event in block b is
alpha W_b + beta U_b in [a, b] with alpha = v.f_b, beta = v.u_b; given U_b = u it is an interval of W_b,
whose ends (a - beta u) / alpha are linear in u. Cut each U_b into cells [u_k, u_{k+1}] (a block whose
steps all have beta = 0, e.g. a 1-D block, gets one cell, the whole line). On a product cell C of
(U_0, U_1), for every u in C: box_in_t(C) <= F_t(u) <= box_out_t(C), where F_t(u) is the slice of F_t at
U = u (a box in (W_0, W_1)), box_out the hull of the slices over the cell (ends at the cell's corners,
since they are linear in u) and box_in their intersection. Hence, W being independent of U,
  Pr(C) m(union box_in) <= Pr(union F_t and U in C) <= Pr(C) m(union box_out)
with m the standard normal measure on the (W_0, W_1) plane: after the map W -> (Phi(W_0), Phi(W_1)) it is
the area of a union of rectangles in the unit square. The exact area of a union (``union_area``: strips
between the sorted x-edges, in each the y-intervals of the rectangles spanning it merged by the running
maximum of their ends in order of their starts) costs (2m)^2 for m rectangles, so the steps are taken
in a value-determined order (``blocks._order``: by direction, which is time for Figure 3) and cut into
runs of r consecutive ones, U_g the union of a run: the outer union's area is at most area(U_0) + sum_g
[area(U_g or U_{g-1}) - area(U_{g-1})] (a set adds no more to a larger set: ``group_upper``), the inner
union's at least sum_g max(0, area(U_g) - area(U_g and H_g)), H_g the bounding box of the earlier runs
(which holds their union: ``group_lower``); both are exact for a single run. Summed over the cells;
the mass outside the cells (|U_b| > R) counts as failure in the upper bound and as nothing in the lower.
A step whose failure bound is negligible (``blocks.NEGLIGIBLE``) is left out of the boxes: its failure
bound is added to the upper bound. Cells: equal-mass cells of each U_b, then one pass bisecting the
cells of each axis with the largest share of the width sum mass * (out - in); a finer level has more
cells and longer runs (``blocks.COND_LEVELS``).

Floating point. (1) The program's own rounding: Pr(program's union) is within sum_t e_t of the exact
union (``blocks``' bands, per step), subtracted from the lower and added to the upper bound. (2) The
rotation: u_b = (-f1, f0) exactly, so u_b.f_b = 0 exactly and |f_b|^2 = 1 + d with |d| <= 4 eps: (U, W)
are independent N(0, 1 + d), and alpha, beta carry a few ulps; the computed box ends are within
TOL_W (1 + |a| + |b| + |beta| R) / |alpha| (1 + 1 / |alpha|) of the exact ones (a few ulps of every
term, the 1 / alpha of a perturbed alpha), so the outer boxes are widened and the inner ones narrowed by
that much (limits are first clipped to +-40: the clipped event lies in the exact one, which it misses by a
mass below 2 Phi(-40) < 1e-300, added per step as CLIP_MASS to the upper bound). An alpha of
exactly 0 (the event reads U_b only) is decided per cell: the whole line where the cell's [beta u0,
beta u1] lies in [a, b] (inner and outer), empty where it misses it, else outer the line and inner empty.
A box end that comes out NaN is never assumed: outer the line, inner empty (and a block with one cell is
read at U = 0, its betas being 0, never at the cell's infinite ends); a non-finite sum gives [0, 1].
(3) Phi is trusted to 1e-15 absolute, so a cell's mass (a product of two differences) is within MASS_TOL
and a box's Phi-ends within 1e-15; a union's area moves by at most the moves of its rectangles' edges (an
edge moved by d changes it by at most d), and each box enters at most three of the unions of
``group_upper`` / ``group_lower`` (the hulls and clips are exact min / max): 12e-15 per box, and the
rounding of the sweeps' sums (a few ulps of each union's area, at most 2m / r unions of area <= 1) stays
below another 1e-14 per box: a cell's area gets AREA_TOL per step on the pessimistic side, its mass
MASS_TOL, and the sums over cells their count in ulps; ``formula.SLACK`` is subtracted by the caller.
Bounds are clipped to [0, 1].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import special

from .bvn import bvn_bracket

R = 8.3  # conditioning cells cover |U| <= R (the mass beyond, 2 Phi(-8.3) = 1e-16, counts as failure)
TOL_W = 1e-13  # relative allowance of a box end (see the module docstring, (2))
AREA_TOL = 3e-14  # absolute allowance per step of a cell's union area (see the module docstring, (3))
MASS_TOL = 5e-15  # absolute allowance of one cell's mass (four Phi values)
CLIP = 40.0  # limits are clipped here (each event loses a mass below CLIP_MASS) ...
CLIP_MASS = 1e-300  # ... added per step to the upper bound
EPS = 2.0**-52
MAX_ELEMENTS = 1_000_000  # rows x strips x boxes of one sweep pass (8 MB per array, a few arrays at once)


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


def union_area(X0: np.ndarray, X1: np.ndarray, Y0: np.ndarray, Y1: np.ndarray) -> np.ndarray:
    """The area of the union of the rectangles [X0, X1] x [Y0, Y1] of each row (c, n) (empty ones allowed:
    X0 >= X1 or Y0 >= Y1), exactly up to rounding: strips between sorted x-edges, per strip the spanning
    rectangles' y-intervals merged in order of their starts."""
    c, n = X0.shape
    if n == 0 or c == 0:
        return np.zeros(c)
    ok = (X1 > X0) & (Y1 > Y0)
    X0, X1 = np.where(ok, X0, 0.0), np.where(ok, X1, 0.0)
    Y0, Y1 = np.where(ok, Y0, 2.0), np.where(ok, Y1, 2.0)  # empty rectangles: off the square, never spanning
    o = np.argsort(Y0, axis=1)
    X0, X1 = np.take_along_axis(X0, o, 1), np.take_along_axis(X1, o, 1)
    Y0, Y1 = np.take_along_axis(Y0, o, 1), np.take_along_axis(Y1, o, 1)
    xs = np.sort(np.concatenate([X0, X1], axis=1), axis=1)
    lo, hi = xs[:, :-1], xs[:, 1:]
    out = np.zeros(c)
    # boxes on the first axis: the running maximum is then elementwise over contiguous (rows, strips) slabs
    X0, X1, Y0, Y1 = X0.T[:, :, None], X1.T[:, :, None], Y0.T[:, :, None], Y1.T[:, :, None]
    step = max(1, MAX_ELEMENTS // max(1, lo.shape[1] * n))
    for s in range(0, c, step):
        e = slice(s, s + step)
        act = (X0[:, e] <= lo[None, e]) & (X1[:, e] >= hi[None, e])
        top = np.where(act, Y1[:, e], -1.0)  # an inactive rectangle: an interval ending below 0
        run = np.maximum.accumulate(top, axis=0)
        seg = np.maximum(top[1:] - np.maximum(Y0[1:, e], run[:-1]), 0.0).sum(axis=0)
        seg += np.maximum(top[0] - Y0[0, e], 0.0)
        out[e] = np.sum((hi[e] - lo[e]) * seg, axis=1)
    return out


def _phi(x: np.ndarray) -> np.ndarray:
    """Phi, clipped to [0, 1]."""
    return np.clip(special.ndtr(x), 0.0, 1.0)  # type: ignore[no-any-return]


def initial_edges(fr: Frame, k: int) -> np.ndarray:
    """k equal-mass cells of U (the outermost ends at -R, R) for a conditioned block, the whole line otherwise."""
    if not fr.conditioned:
        return np.array([-np.inf, np.inf])
    e = special.ndtri(np.linspace(0.0, 1.0, k + 1))
    e[0], e[-1] = -R, R
    return np.clip(e, -R, R)  # type: ignore[no-any-return]


def conditioned_fail(v: np.ndarray, a: np.ndarray, b: np.ndarray, q_hi: np.ndarray, e: np.ndarray,
                     order: np.ndarray, cells: int, group: tuple[int, int], rounds: int = 2) -> tuple[float, float]:
    """Lower and upper bounds on Pr(union of the failures) of one row (two blocks) with about ``cells``
    product cells (see the module docstring). v (n, 2, 2), a, b (n, 2), q_hi (n,) the steps' failure
    upper bounds, e (n,) their bands; ``order`` the steps measured, in a value-determined order (the
    others' q_hi are added to the upper bound); ``group`` the run lengths of the outer and the inner unions."""
    rest = np.ones(len(q_hi), dtype=bool)
    rest[order] = False
    dropped = float(np.sum(q_hi[rest]))
    band = float(np.sum(e))
    if len(order) == 0:
        return 0.0, min(1.0, dropped + band)
    frames = [frame(v[order, g], a[order, g], b[order, g],
                    q_hi[order] * (np.isfinite(a[order, g]) | np.isfinite(b[order, g]))) for g in range(2)]
    n_cond = sum(fr.conditioned for fr in frames)
    per_axis = max(2, int(round(cells ** (1.0 / max(n_cond, 1)))))
    k0 = max(2, per_axis // 2)
    edges = [initial_edges(fr, k0) for fr in frames]
    lo = hi = 0.0
    for rnd in range(rounds):
        lo, hi, wx, wy = _sum_cells(frames, edges, group)
        if rnd == rounds - 1:
            break
        edges = [_split(ed, wd, fr.conditioned, per_axis) for ed, wd, fr in zip(edges, (wx, wy), frames)]
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return 0.0, 1.0
    n_cells = (len(edges[0]) - 1) * (len(edges[1]) - 1)
    # the sums over cells: n_cells ulps relative
    lo = lo * (1.0 - 4 * n_cells * EPS) - band
    hi = hi * (1.0 + 4 * n_cells * EPS) + dropped + band + CLIP_MASS * len(q_hi)
    return max(0.0, lo), min(1.0, hi)


def _split(edges: np.ndarray, width: np.ndarray, conditioned: bool, most: int) -> np.ndarray:
    """The edges with the widest cells (by their share of the width) bisected, up to ``most`` cells."""
    c = len(edges) - 1
    if not conditioned or c >= most:
        return edges
    pick = np.argsort(-width, kind="stable")[:min(c, most - c)]
    pick = pick[width[pick] > 0]
    return np.sort(np.concatenate([edges, 0.5 * (edges[pick] + edges[pick + 1])]))  # type: ignore[no-any-return]


def _sum_cells(frames: list[Frame], edges: list[np.ndarray], group: tuple[int, int]
               ) -> tuple[float, float, np.ndarray, np.ndarray]:
    """The sums over the product cells of mass * area in and mass * area out (plus the tails), and each
    axis cell's share of the width."""
    per = []
    for fr, ed in zip(frames, edges):
        u0, u1 = ed[:-1], ed[1:]
        if fr.conditioned:
            lo_out, hi_out, lo_in, hi_in = cell_boxes(fr, u0, u1)
            mass = _phi(u1) - _phi(u0)
        else:  # every beta is 0: the events do not read U (one cell, the whole line, read at U = 0)
            lo_out, hi_out, lo_in, hi_in = cell_boxes(fr, np.zeros(1), np.zeros(1))
            mass = np.ones(1)
        tail = 0.0 if not fr.conditioned else float(_phi(np.array(-R)) * 2.0 + 2 * MASS_TOL)
        per.append((_phi(lo_out), _phi(hi_out), _phi(lo_in), _phi(hi_in), mass, tail))
    (xo0, xo1, xi0, xi1, mx, tx), (yo0, yo1, yi0, yi1, my, ty) = per
    cx, cy = len(mx), len(my)
    m = xo0.shape[1]
    out = group_upper(np.repeat(xo0, cy, axis=0), np.repeat(xo1, cy, axis=0), np.tile(yo0, (cx, 1)),
                      np.tile(yo1, (cx, 1)), group[0])
    inn = group_lower(np.repeat(xi0, cy, axis=0), np.repeat(xi1, cy, axis=0), np.tile(yi0, (cx, 1)),
                      np.tile(yi1, (cx, 1)), group[1])
    out = np.minimum(out + AREA_TOL * m, 1.0)
    inn = np.maximum(inn - AREA_TOL * m, 0.0)
    mass = np.repeat(mx, cy) * np.tile(my, cx)
    hi_c = np.minimum(mass + MASS_TOL, 1.0) * out
    lo_c = np.maximum(mass - MASS_TOL, 0.0) * inn
    wid = (hi_c - lo_c).reshape(cx, cy)
    return float(np.sum(lo_c)), float(np.sum(hi_c)) + tx + ty, wid.sum(axis=1), wid.sum(axis=0)


def _groups(z: np.ndarray, r: int, fill: float) -> np.ndarray:
    """(c, m) -> (c, g, r): runs of r consecutive columns, the last padded with fill."""
    c, m = z.shape
    g = -(-m // r)
    if g * r > m:
        z = np.concatenate([z, np.full((c, g * r - m), fill)], axis=1)
    return z.reshape(c, g, r)


def _group_boxes(X0: np.ndarray, X1: np.ndarray, Y0: np.ndarray, Y1: np.ndarray, r: int
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The rectangles in runs of r (c, g, r) (empty ones as [0, 0] x [0, 0]), and the area of each run's
    union (c, g)."""
    ok = (X1 > X0) & (Y1 > Y0)
    G = [_groups(np.where(ok, z, 0.0), r, 0.0) for z in (X0, X1, Y0, Y1)]
    c, g, _ = G[0].shape
    area = union_area(*(z.reshape(c * g, r) for z in G)).reshape(c, g)
    return G[0], G[1], G[2], G[3], area


def group_upper(X0: np.ndarray, X1: np.ndarray, Y0: np.ndarray, Y1: np.ndarray, r: int) -> np.ndarray:
    """An upper bound on the area of the union of the rectangles of each row (c, m), in runs U_g of r
    consecutive ones: area(union) = area(U_0) + sum_g [area(U_0..U_g) - area(U_0..U_{g-1})], and a set adds
    no more to a larger set than to a smaller one, so each term is at most area(U_g or U_{g-1}) -
    area(U_{g-1}) (unions of 2r rectangles, exact). Exact for a single run (r >= m)."""
    A0, A1, B0, B1, area = _group_boxes(X0, X1, Y0, Y1, r)
    c, g, _ = A0.shape
    if g == 1:
        return area[:, 0]
    P = [np.concatenate([z[:, :-1], z[:, 1:]], axis=2).reshape(c * (g - 1), 2 * r) for z in (A0, A1, B0, B1)]
    both = union_area(*P).reshape(c, g - 1)
    return np.clip(area[:, 0] + np.sum(np.maximum(both - area[:, :-1], 0.0), axis=1), 0.0, 1.0)  # type: ignore[no-any-return]


def group_lower(X0: np.ndarray, X1: np.ndarray, Y0: np.ndarray, Y1: np.ndarray, r: int) -> np.ndarray:
    """A lower bound on the area of the union of the rectangles of each row (c, m), in runs U_g of r
    consecutive ones: area(union) = sum_g area(U_g minus the earlier runs) >= sum_g max(0, area(U_g) -
    area(U_g and H_g)), H_g the bounding box of the earlier runs' non-empty rectangles (it holds their
    union); area(U_g and H_g) is the union of U_g's rectangles clipped to H_g. Exact for one run."""
    A0, A1, B0, B1, area = _group_boxes(X0, X1, Y0, Y1, r)
    c, g, _ = A0.shape
    if g == 1:
        return area[:, 0]
    ok = (A1 > A0) & (B1 > B0)
    run = [np.where(ok, A0, np.inf).min(axis=2), np.where(ok, A1, -np.inf).max(axis=2),
           np.where(ok, B0, np.inf).min(axis=2), np.where(ok, B1, -np.inf).max(axis=2)]
    h0x, h1x = np.minimum.accumulate(run[0], axis=1)[:, :-1, None], np.maximum.accumulate(run[1], axis=1)[:, :-1, None]
    h0y, h1y = np.minimum.accumulate(run[2], axis=1)[:, :-1, None], np.maximum.accumulate(run[3], axis=1)[:, :-1, None]
    C = [np.maximum(A0[:, 1:], h0x), np.minimum(A1[:, 1:], h1x), np.maximum(B0[:, 1:], h0y), np.minimum(B1[:, 1:], h1y)]
    C = [np.where(np.isfinite(z), z, 0.0) for z in C]
    clipped = union_area(*(z.reshape(c * (g - 1), -1) for z in C)).reshape(c, g - 1)
    return area[:, 0] + np.sum(np.maximum(area[:, 1:] - clipped, 0.0), axis=1)  # type: ignore[no-any-return]


def _compact(X0: np.ndarray, X1: np.ndarray, Y0: np.ndarray, Y1: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The rows reduced to their non-empty rectangles (padded with empty ones to the longest row)."""
    ok = (X1 > X0) & (Y1 > Y0)
    width = max(1, int(ok.sum(axis=1).max(initial=0)))
    o = np.argsort(~ok, axis=1, kind="stable")[:, :width]
    okc = np.take_along_axis(ok, o, 1)
    X0, X1, Y0, Y1 = (np.where(okc, np.take_along_axis(z, o, 1), 0.0) for z in (X0, X1, Y0, Y1))
    return X0, X1, Y0, Y1


# --- one block exact, one conditioned in one direction (the levels' method since h/fig3long) -------------

PAIR_TOL_E = 4e-15  # absolute error of one rectangle / orthant sum of the exact block (bvn_bracket's ends, ~1e-15 each)
SET_TOL = 1e-14  # absolute allowance per step of one set's chain or sign-change sum (sums of |S| + gaps terms)
PART_TOL = 2e-15  # absolute error of one elementary interval's mass (two Phi values)
MAX_ROWS = 400_000  # elementary intervals x steps of one pass at most (8 bytes each, a few arrays at once)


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


def _corr(v: np.ndarray, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    return np.clip(v[i, 0] * v[j, 0] + v[i, 1] * v[j, 1], -1.0, 1.0)  # type: ignore[no-any-return]


def _rect_lo(ex: Exact, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Lower bounds on Pr(A_i and A_j): the four corners of the bivariate normal, each bracketed."""
    r = _corr(ex.v, i, j)
    bb, _ = bvn_bracket(ex.b[i], ex.b[j], r)
    _, ab = bvn_bracket(ex.a[i], ex.b[j], r)
    _, ba = bvn_bracket(ex.b[i], ex.a[j], r)
    aa, _ = bvn_bracket(ex.a[i], ex.a[j], r)
    return np.maximum(bb - ab - ba + aa - PAIR_TOL_E, 0.0)  # type: ignore[no-any-return]


def _change_hi(ex: Exact, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Upper bounds on Pr(above at i and below at j) + Pr(below at i and above at j)."""
    r = _corr(ex.v, i, j)
    _, hl = bvn_bracket(-ex.b[i], ex.a[j], -r)  # v_i.xi > b_i, v_j.xi < a_j
    _, lh = bvn_bracket(ex.a[i], -ex.b[j], -r)
    return np.minimum(hl + lh + PAIR_TOL_E, 1.0)  # type: ignore[no-any-return]


def _ends_hi(ex: Exact, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Upper bounds on Pr(above at i and at j) + Pr(below at i and at j)."""
    r = _corr(ex.v, i, j)
    _, hh = bvn_bracket(-ex.b[i], -ex.b[j], r)
    _, ll = bvn_bracket(ex.a[i], ex.a[j], r)
    return np.minimum(hh + ll + PAIR_TOL_E, 1.0)  # type: ignore[no-any-return]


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
            val -= np.bincount(gr, weights=_rect_lo(ex, key // m, key % m)[inv], minlength=N)
        val = val + SET_TOL * (size + 2)
        return np.where(size > 0, np.clip(val, 0.0, 1.0), 0.0)  # type: ignore[no-any-return]
    val = 1.0 - adj @ ex.c_hi
    if len(gr):
        key, inv = np.unique(gs * m + gt, return_inverse=True)
        val -= np.bincount(gr, weights=_change_hi(ex, key // m, key % m)[inv], minlength=N)
    if len(rs):
        first_of = np.r_[True, ~same]
        last_of = np.r_[~same, True]
        rows = rs[first_of]
        key, inv = np.unique(ks[first_of] * m + ke[last_of], return_inverse=True)
        val[rows] -= _ends_hi(ex, key // m, key % m)[inv]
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
        keep = live[ce, ee]
        ce, ee, ke = ce[keep], ee[keep], ke[keep]
        o = np.lexsort((ke, ee, ce))
        trip.append((ce[o] * E + ee[o], ke[o]))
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
        w = (_rect_lo if upper else _change_hi)(ex, key // m, key % m)[inv]
        flat_val -= np.bincount(grow, weights=w, minlength=c * E)
    if not upper and len(gs_):
        first_of = np.r_[True, ~same]
        last_of = np.r_[~same, True]
        key, inv = np.unique(ks[first_of] * m + ke_[last_of], return_inverse=True)
        flat_val[gs_[first_of]] -= _ends_hi(ex, key // m, key % m)[inv]
    val = flat_val.reshape(c, E)
    tol = SET_TOL * (cnt + 2.0) + 4.0 * (E + 1) * EPS * scale
    val = np.clip(val + tol if upper else val - tol, 0.0, 1.0)
    return np.sum(np.where(live, mass * val, 0.0), axis=1)  # type: ignore[no-any-return]


def _long_edges(ex: Exact, lo_o: np.ndarray, hi_o: np.ndarray, lo_i: np.ndarray, hi_i: np.ndarray) -> np.ndarray:
    """Per cell: the sum over the elementary intervals of both partitions (inner and outer ends together)
    of mass x the sum of Pr(A_s and A_t) (lower bounds) over the long edges (s, t): consecutive members of
    the inner set with a step of no outer set between them (see the module docstring)."""
    c, m = lo_o.shape
    E = 4 * m + 1
    Z = np.concatenate([np.full((c, 1), -np.inf)]
                       + [np.where(h > lo, lo, np.inf) for lo, h in ((lo_o, hi_o), (lo_i, hi_i))]
                       + [np.where(h > lo, h, np.inf) for lo, h in ((lo_o, hi_o), (lo_i, hi_i))]
                       + [np.full((c, 1), np.inf)], axis=1)
    order = np.argsort(Z, axis=1, kind="stable")
    Zs = np.take_along_axis(Z, order, axis=1)
    pos = np.empty_like(order)
    np.put_along_axis(pos, order, np.broadcast_to(np.arange(4 * m + 2), (c, 4 * m + 2)), axis=1)
    ok_o, ok_i = hi_o > lo_o, hi_i > lo_i
    plo_o, plo_i = np.where(ok_o, pos[:, 1:m + 1], 0), np.where(ok_i, pos[:, m + 1:2 * m + 1], 0)
    phi_o, phi_i = np.where(ok_o, pos[:, 2 * m + 1:3 * m + 1], 0), np.where(ok_i, pos[:, 3 * m + 1:4 * m + 1], 0)
    mass = np.maximum(_phi(Zs[:, 1:]) - _phi(Zs[:, :-1]) - PART_TOL, 0.0) * (Zs[:, 1:] > Zs[:, :-1])
    live = mass > 0
    out = np.zeros(c)
    ko, so, eo = _runs(plo_o, phi_o, live, E)
    ki, si, ei = _runs(plo_i, phi_i, live, E)
    if ko is None or ki is None or len(ko) < 2 or len(ki) < 2:
        return out
    gap = ko[1:] == ko[:-1]  # certainly-out steps: eo[r] + 1 .. so[r + 1] - 1 of one interval
    gk, g0, g1 = ko[1:][gap], eo[:-1][gap] + 1, so[1:][gap] - 1
    end_key, start_key = ki * m + ei, ki * m + si
    j = np.searchsorted(end_key, gk * m + g0, side="left") - 1  # the last inner member before the gap
    k = np.searchsorted(start_key, gk * m + g1, side="right")  # the first inner member after it
    good = (j >= 0) & (k < len(ki))
    j, k, gk = np.where(good, j, 0), np.where(good, k, 0), gk
    good &= (ki[j] == gk) & (ki[k] == gk)
    if not np.any(good):
        return out
    gk, s_, t_ = gk[good], ei[j[good]], si[k[good]]
    edge = np.unique((gk * m + s_) * m + t_)  # one edge per pair of consecutive inner members
    gk, s_, t_ = edge // (m * m), (edge // m) % m, edge % m
    key, inv = np.unique(s_ * m + t_, return_inverse=True)
    w = _rect_lo(ex, key // m, key % m)[inv] * (1.0 - 8 * EPS)
    per = np.bincount(gk, weights=w * mass.ravel()[gk], minlength=c * E).reshape(c, E)
    return np.sum(per, axis=1) * (1.0 - 4 * E * EPS)  # type: ignore[no-any-return]


def _cell_sums(ex: Exact, fr: Frame, u0: np.ndarray, u1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per conditioning cell [u0, u1]: bounds on Pr(union of the failures | U in the cell) (lower, upper)."""
    lo_o, hi_o, lo_i, hi_i = cell_boxes(fr, u0, u1)
    hi_c = _sweep(ex, lo_o, hi_o, True)
    lo_c = _sweep(ex, lo_i, hi_i, False)
    return np.clip(lo_c, 0.0, 1.0), np.clip(hi_c * (1.0 + 1e-12) + 1e-13, 0.0, 1.0)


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
