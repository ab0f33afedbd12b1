"""The exact Gaussian measure of a convex polygon: half-planes of a standard 2-D normal in, an interval out.

Input, per row of a batch: unit outward normals ``v_i`` and offsets ``g_i`` of half-planes
``H_i = {xi : v_i . xi < g_i}`` of a standard bivariate normal ``xi`` (the whitened plane of ``planar``).
Output: lower and upper bounds on ``Pr(xi in P)``, ``P = intersection of the H_i`` (bounded or not, a
wedge, a strip, empty or the whole plane), and a mask of the rows where they are certified.

Two paths. ``cone_measure``: when every line passes through one point (all thresholds 0, as Figure 1's
``w . x_i > 0``) the polygon is the wedge of the two normals at the ends of their arc, found in O(T)
(see its docstring for its proof). ``polygon_measure``, for any half-planes, below.

Method. The polygon is clipped to the box ``|xi_1|, |xi_2| <= R_BOX = 10`` (four more half-planes), which moves
the measure by at most ``Pr(outside the box) <= 4 Phi(-10) < 3.1e-23``; so ``Q = P intersect box`` is a
bounded convex polygon. Its edges, in counter-clockwise order, are found by cutting planes on a few
candidate constraints ``K`` (seeded with the deepest cut and the normals turned furthest either way
from it -- for a cone, such as Figure 1's, the two binding constraints -- in O(T), no sort): on each line of
``K + box`` a 1-D linear programme (vectorised over rows and lines, O(|K|^2)) gives the segment the
other lines leave; lines with a segment of positive length are the edges, and the line that ends an
edge's segment is its successor. Every constraint is then checked at the vertices (O(T |K|)); the most
violated one at each vertex joins ``K`` and the round repeats (at most ``MAX_ROUNDS``
and ``MAX_CANDIDATES`` more; rows that do not settle are not
certified and the caller falls back to the angular Hunter bound). With many lines (more than ``SCAN_MIN``, as a
curved corridor's 2T at T = 300, most of them edges) the seeds also include the lines left by the classical
half-plane intersection scan over the lines sorted by angle (a deque, O(n log n) per row, in plain floats): a
guess only, checked by the same vertex test, so its rounding and its degenerate cases cost no soundness, and the
cutting planes start from (nearly) the true edge set instead of doubling up to it.

Measure. For a convex polygon with edges ``e_1 .. e_m`` in cyclic order, a point outside violates exactly
a contiguous run of ``k >= 1`` edges (the edges visible from it; not all of them, since ``Q`` is not
empty), so it is counted ``k - (k - 1) = 1`` times by ``sum_i Pr(fail_i) - sum_i Pr(fail_i and
fail_{i+1})``. Hence the identity ``Pr(Q) = 1 - sum_i Phi(-g_i) + sum_i BVN(fail_i, fail_{i+1};
rho = v_i . v_{i+1})``: one normal and one bivariate normal term per edge. Box edges' terms are below
``Phi(-10)`` each and are dropped (with the mass outside the box: ``BOX_MASS``).

Soundness (with rounding). (a) Upper bound: ``P`` is a subset of ``Q_A`` for any subset ``A`` of the
constraints, so ``Pr(Q_A) + Pr(outside box)`` bounds ``Pr(P)`` above, whichever edges were selected, as
long as the identity is evaluated on a true edge cycle of ``Q_A``. The cycle is verified per row: the
successor map turns counter-clockwise by less than pi at every vertex and the turns add up to exactly one
full turn (one closed convex polygon), else the row is not certified. (b) Lower bound: let ``delta`` bound,
over every constraint ``j`` and every vertex ``x`` of ``Q_A``, ``v_j . x - g_j`` (computed, plus the
rounding of the vertex and of the product, plus ``gerr_j``: the program's own line may lie that much
further in). Every point of ``Q_A`` that violates some ``j`` then lies
within ``delta`` of ``Q_A``'s boundary, i.e. in ``Q_A`` minus ``Q_A`` with every offset lowered by
``delta``, whose measure is at most ``|A| phi(0) delta``; so ``Pr(P) >= Pr(Q_A) - 0.4 |A| delta -
Pr(outside box)``. Near-ties in the selection (several lines through one vertex, as all of Figure 1's do)
therefore cost only ``0.4 |A|`` times the rounding of one vertex, never a sum over all T constraints.
(c) Each normal term is within ``TERM_ERR`` (scipy's ``ndtr``), each bivariate term is bracketed by
``bvn_bracket`` (sound as ``|rho| -> 1``) and within ``TERM_ERR`` (see ``bvn``), ``rho``'s own rounding
moves it by at most ``4 eps phi_2`` (the density bounds the derivative in ``rho``), and the caller's
per-constraint allowance ``gerr`` on ``g_i`` moves each of the three terms an edge is in by at most
``0.4 gerr_i``. All of these are added to the width, so the interval is certified; it is ~1e-13 wide and
does not grow with the number of constraints. Edges meeting at nearly 0 or pi (``|rho|`` within 1e-9 of
1) get ``bvn_bracket``'s wider interval: sound, but not 1e-13.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import ndtr

from .bvn import bvn_bracket

R_BOX = 10.0  # the box clipping the plane (standard units): Pr(outside) <= 4 Phi(-10) < 3.1e-23
BOX_MASS = 1e-22  # bounds the mass outside the box plus the dropped box edges' terms (8 Phi(-10))
MAX_ROUNDS = 12  # cutting-plane rounds before a row is left to the fallback ...
MAX_CANDIDATES = 64  # ... or candidate constraints
SCAN_MIN = 24  # above this many lines, the angle-sorted scan proposes the edges (else cutting planes alone)
SCAN_TOL = 1e-11  # the scan drops a line that passes this close to a vertex already found (many lines through
# one point, as a straight corridor's, stay one vertex despite rounding; the cutting planes check the result)
PARALLEL_ANGLE = 1e-13  # the scan keeps the tighter of two lines whose angles differ by less
MAX_WORK = 4_000_000  # doubles of the (rows, lines, candidates) tables processed at once
TERM_ERR = 5e-15  # absolute error allowed for each normal / bivariate normal term
EPS = 2.0 ** -52
FLOOR = 8 * EPS  # added to every allowance: no bound rounds to 0 or 1 when the truth is only near it
LENGTH_TOL = 1e-12  # segments shorter than this are not edges (the vertex check measures the difference)
CUT_TOL = 1e-9  # a constraint violated by more than this at a vertex joins the candidates
_BOX_V = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])


@dataclass(frozen=True)
class PolygonMeasure:
    """Per row: bounds on Pr(P) and on Pr(not P), and where they are certified (``ok``)."""

    p_lo: np.ndarray
    q_lo: np.ndarray
    ok: np.ndarray
    edges: np.ndarray  # (B,) how many constraints are edges of the polygon (for tests and diagnostics)


@dataclass(frozen=True)
class _Cycle:
    """The edge cycle of the polygon of some candidate lines (see ``_cycle``)."""

    active: np.ndarray  # (B, m) the line is an edge
    succ: np.ndarray  # (B, m) its successor (counter-clockwise)
    x: np.ndarray  # (B, m, 2) the vertex where it meets its successor
    xerr: np.ndarray  # (B, m) a bound on that vertex's rounding
    valid: np.ndarray  # (B,) the successor map is one counter-clockwise turn
    empty: np.ndarray  # (B,) every line's segment is clearly empty


def _cycle(V: np.ndarray, G: np.ndarray, alive: np.ndarray) -> _Cycle:
    """Edges of the polygon {V_i . x < G_i} (lines that are not alive are ignored), per row."""
    B, m, _ = V.shape
    V0, V1 = V[..., 0], V[..., 1]
    # line i is p_i + s d_i with p_i = G_i V_i and d_i = (-V1_i, V0_i) (counter-clockwise); line j's
    # constraint reads a_ij s <= b_ij with a_ij = d_i . V_j (the cross product) and b_ij = G_j - G_i V_i . V_j
    a = V0[:, :, None] * V1[:, None, :] - V1[:, :, None] * V0[:, None, :]
    c = V0[:, :, None] * V0[:, None, :] + V1[:, :, None] * V1[:, None, :]
    b = G[:, None, :] - G[:, :, None] * c
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        s = b / a
    live_j = alive[:, None, :]
    pos = (a > 0) & live_j
    s_hi = np.min(np.where(pos, s, np.inf), axis=2)
    s_lo = np.max(np.where((a < 0) & live_j, s, -np.inf), axis=2)
    # parallel lines: a tighter one (or a coincident one of lower index) empties the line
    tie = (c > 0) & (b == 0) & (np.arange(m)[None, None, :] < np.arange(m)[None, :, None])
    killed = np.any((a == 0) & live_j & ((b < 0) | tie) & ~np.eye(m, dtype=bool)[None], axis=2)
    length = s_hi - s_lo
    active = alive & ~killed & (length > LENGTH_TOL)
    empty = np.all(~alive | killed | (length < -LENGTH_TOL), axis=1)
    sc = np.where(pos & active[:, None, :], s, np.inf)
    succ = np.argmin(sc, axis=2)
    ss = np.min(sc, axis=2)
    found = np.isfinite(ss)
    ss = np.where(found, ss, 0.0)
    x = np.stack([G * V0 - ss * V1, G * V1 + ss * V0], axis=2)
    # rounding of the vertex: b and a are sums of two products, s their ratio, x = p + s d
    at = succ[..., None]
    aa = np.take_along_axis(a, at, axis=2)[..., 0]  # sin of the turn at the vertex (> 0 by choice)
    cc = np.take_along_axis(c, at, axis=2)[..., 0]  # its cos
    ag = np.abs(np.take_along_axis(G, succ, axis=1)) + np.abs(G)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        serr = 4 * EPS * (ag + np.abs(ss) * (1.0 + aa)) / np.where(aa > 0, aa, 1.0) + 2 * EPS * np.abs(ss)
    xerr = np.where(active, serr + 4 * EPS * (np.abs(G) + np.abs(ss)), 0.0)
    # one counter-clockwise turn: every edge has an edge as successor, each once, turns adding up to 2 pi
    total = np.sum(np.where(active, np.arctan2(aa, cc), 0.0), axis=1)
    hits = np.sum((succ[:, :, None] == np.arange(m)[None, None, :]) & active[:, :, None], axis=1)
    valid = np.all(~active | found, axis=1) & np.all(hits == active, axis=1) \
        & (np.abs(total - 2 * np.pi) < 1e-6) & np.all(np.isfinite(x), axis=(1, 2))
    return _Cycle(active, succ, x, xerr, valid, empty)


def _seeds(v: np.ndarray, g: np.ndarray) -> np.ndarray:
    """(B, 3) candidate constraints, in O(T) without a sort: the deepest cut (the smallest offset) and the
    normals turned furthest either way from it (for a cone, such as Figure 1's, its two binding
    constraints: their normals are the ends of the arc the normals lie in)."""
    B = v.shape[0]
    rows = np.arange(B)
    deep = np.argmin(g, axis=1)
    vd = v[rows, deep]
    turn = np.arctan2(vd[:, None, 0] * v[..., 1] - vd[:, None, 1] * v[..., 0],
                      vd[:, None, 0] * v[..., 0] + vd[:, None, 1] * v[..., 1])
    return np.stack([np.argmin(turn, axis=1), np.argmax(turn, axis=1), deep], axis=1)


def _scan_row(order: list[int], ang: list[float], v0: list[float], v1: list[float], g: list[float],
              n: int) -> list[int]:
    """The lines (indices below n, the rest are the box's) left by the half-plane intersection scan of one row's
    angle-sorted lines (a deque; lines through a vertex already found are dropped): a guess at the edges,
    verified by the caller, so its rounding and its degenerate cases (empty, parallel) cost no soundness."""
    dq: list[int] = []
    px: list[float] = []  # px[k], py[k]: the vertex of dq[k - 1] and dq[k] (k > head)
    py: list[float] = []
    head = 0
    last = -10.0
    for i in order:
        if ang[i] - last < PARALLEL_ANGLE:  # (nearly) parallel to the previous line: sorted tighter first
            continue
        last = ang[i]
        a0, a1, gi = v0[i], v1[i], g[i] - SCAN_TOL
        while len(dq) - head >= 2 and a0 * px[-1] + a1 * py[-1] >= gi:
            dq.pop()
            px.pop()
            py.pop()
        while len(dq) - head >= 2 and a0 * px[head + 1] + a1 * py[head + 1] >= gi:
            head += 1
        if len(dq) > head:
            j = dq[-1]
            d = v0[j] * a1 - v1[j] * a0
            if d <= 0.0:  # a turn of pi or more: empty, or left to the caller's cutting planes
                return []
            px.append((g[j] * a1 - g[i] * v1[j]) / d)
            py.append((v0[j] * g[i] - a0 * g[j]) / d)
        else:
            px.append(0.0)
            py.append(0.0)
        dq.append(i)
    while len(dq) - head >= 3:
        j = dq[head]
        if v0[j] * px[-1] + v1[j] * py[-1] < g[j] - SCAN_TOL:
            break
        dq.pop()
        px.pop()
        py.pop()
    while len(dq) - head >= 3:
        k, h1 = dq[-1], head + 1
        if v0[k] * px[h1] + v1[k] * py[h1] < g[k] - SCAN_TOL:
            break
        head += 1
    return [i for i in dq[head:] if i < n]


def _scan_seeds(v: np.ndarray, g: np.ndarray) -> np.ndarray:
    """(B, k) candidate constraints from the angle sort: the lines the half-plane intersection scan keeps
    (O(n log n) per row: the sort, then a linear scan in plain floats), padded with repeats."""
    B, n, _ = v.shape
    V = np.concatenate([v, np.broadcast_to(_BOX_V, (B, 4, 2))], axis=1)
    G = np.concatenate([g, np.full((B, 4), R_BOX)], axis=1)
    ang = np.arctan2(V[..., 1], V[..., 0])
    out = []
    for b in range(B):
        order = np.lexsort((G[b], ang[b])).tolist()
        out.append(_scan_row(order, ang[b].tolist(), V[b, :, 0].tolist(), V[b, :, 1].tolist(), G[b].tolist(), n)
                   or [0])
    k = max(len(x) for x in out)
    return np.array([x + [x[0]] * (k - len(x)) for x in out], dtype=np.int64).reshape(B, k)


def polygon_measure(v: np.ndarray, g: np.ndarray, gerr: np.ndarray) -> PolygonMeasure:
    """Bounds on Pr(v_i . xi < g_i for all i) for a standard bivariate normal xi (see the module docstring).

    v: (B, n, 2) unit normals; g: (B, n) offsets (finite or +-inf); gerr: (B, n) allowances on g.
    Rows are processed in chunks that keep the (rows, n, candidates) tables under MAX_WORK doubles.
    """
    B, n, _ = v.shape
    if B == 0:
        return _measure_rows(v, g, gerr)
    k_est = 8 if n <= SCAN_MIN else min(n, 4 * int(np.sqrt(n)) + 16)  # edges of a smooth polygon ~ sqrt(n)
    step = max(1, MAX_WORK // max(1, (n + k_est) * (k_est + 4 + MAX_CANDIDATES)))
    if step >= B:
        return _measure_rows(v, g, gerr)
    parts = [_measure_rows(v[s:s + step], g[s:s + step], gerr[s:s + step]) for s in range(0, B, step)]
    return PolygonMeasure(*(np.concatenate([getattr(p, f) for p in parts]) for f in ("p_lo", "q_lo", "ok", "edges")))


def _measure_rows(v: np.ndarray, g: np.ndarray, gerr: np.ndarray) -> PolygonMeasure:
    """polygon_measure on one chunk of rows."""
    B, n, _ = v.shape
    rows = np.arange(B)[:, None]
    g = np.clip(g, -2 * R_BOX, 2 * R_BOX)  # changes no constraint within the box (|xi| <= R_BOX sqrt 2)
    K = _seeds(v, g)
    if n > SCAN_MIN and B:  # many lines: the angle-sorted scan's guess at the edges joins the seeds
        K = np.concatenate([K, _scan_seeds(v, g)], axis=1)
    max_k = K.shape[1] + MAX_CANDIDATES
    boxV = np.broadcast_to(_BOX_V, (B, 4, 2))
    boxG = np.full((B, 4), R_BOX)
    done = np.zeros(B, dtype=bool)
    empty_rows = np.zeros(B, dtype=bool)
    delta = np.zeros(B)
    fields = ("active", "succ", "x", "xerr", "valid", "empty")
    result: _Cycle | None = None
    Kf = K
    for _ in range(MAX_ROUNDS):
        k = K.shape[1]
        alive = np.ones((B, k + 4), dtype=bool)  # the box lines first, then the candidates (duplicates dead)
        alive[:, 4:] = ~np.any((K[:, :, None] == K[:, None, :]) & np.tri(k, k, -1, dtype=bool)[None], axis=2)
        V = np.concatenate([boxV, v[rows, K]], axis=1)
        G = np.concatenate([boxG, g[rows, K]], axis=1)
        cyc = _cycle(V, G, alive)
        # every constraint at every vertex
        # (B, n, m): constraint j at vertex i (the vertices of lines that are not edges: a copy of one that is)
        first = np.argmax(cyc.active, axis=1)
        xv = np.where(cyc.active[..., None], cyc.x, cyc.x[rows[:, 0], first][:, None, :])
        vmax, jv = _worst(v, g, xv)  # (B, m): per vertex the largest violation and its constraint
        wmax = np.max(vmax, axis=1)
        settled = cyc.empty | (cyc.valid & (wmax <= CUT_TOL))
        new = settled & ~done
        if result is None or new.all():
            result, Kf = cyc, K
        elif new.any():  # keep each row's settling round (earlier rounds padded with dead lines)
            result = _Cycle(*(np.where(_expand(new, getattr(cyc, f)), getattr(cyc, f), _pad(getattr(result, f), k + 4))
                              for f in fields))
            Kf = np.where(new[:, None], K, _pad(Kf, k))
        if np.any(new):
            ax = np.max(np.where(cyc.active[..., None], np.abs(cyc.x), 0.0), axis=(1, 2))
            xe = np.max(cyc.xerr, axis=1)
            # bounds max_j (worst_j + its rounding + gerr_j: the program's own line may sit gerr_j further in)
            dl = wmax + 4 * EPS * (ax + np.max(np.abs(g), axis=1)) + xe + np.max(gerr, axis=1)
            delta = np.where(new, np.maximum(dl, 0.0), delta)
            empty_rows |= new & cyc.empty
        done |= settled
        if done.all() or K.shape[1] >= max_k:
            break
        # the most violated constraint at each vertex joins (columns no open row needs are dropped)
        cut = ~done[:, None] & cyc.active & (vmax > CUT_TOL)
        cols = np.flatnonzero(np.any(cut, axis=0))
        if not len(cols):
            break
        K = np.concatenate([K, np.where(cut[:, cols], jv[:, cols], K[:, :1])], axis=1)
    assert result is not None
    ok = done & result.valid & ~empty_rows
    return _measure(result, Kf, v, g, gerr, ok, empty_rows, delta)


def _worst(v: np.ndarray, g: np.ndarray, xv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per row and vertex (xv: (B, m, 2)): the largest v_j . x - g_j over all constraints j and its j, computed
    in slices of constraints so that no table exceeds about MAX_WORK doubles."""
    B, n, _ = v.shape
    m = xv.shape[1]
    step = max(1, MAX_WORK // max(1, B * m))
    best = np.full((B, m), -np.inf)
    arg = np.zeros((B, m), dtype=np.int64)
    for j0 in range(0, n, step):
        vs, gs = v[:, j0:j0 + step], g[:, j0:j0 + step]
        viol = xv[:, :, None, 0] * vs[:, None, :, 0] + xv[:, :, None, 1] * vs[:, None, :, 1] - gs[:, None, :]
        # (B, m, slice): vertex i, constraint j (no BLAS: its threads contend on a shared machine)
        a = np.argmax(viol, axis=2)
        w = np.take_along_axis(viol, a[:, :, None], axis=2)[:, :, 0]
        better = (~np.isnan(best) & ((w > best) | np.isnan(w))) | (j0 == 0)  # a NaN sticks, as in one max
        best, arg = np.where(better, w, best), np.where(better, a + j0, arg)
    return best, arg


CONE_MARGIN = 1e-8  # a cone's normals must span an arc in (CONE_MARGIN, pi - CONE_MARGIN) for cone_measure
ANGLE_ERR = 16 * EPS  # bounds the rounding of a normal's computed turn (the whitening's and arctan2's)


def cone_measure(v: np.ndarray, g: np.ndarray, gerr: np.ndarray) -> PolygonMeasure:
    """The polygon's measure for rows whose lines all pass through one point (a cone, as Figure 1's
    w . x_i > 0), in O(T): two constraints and one bivariate normal per row. Rows whose normals do not
    clearly span an arc in (0, pi) are not certified here (``ok`` False; use ``polygon_measure``).

    Sound: in exact arithmetic every normal is a nonnegative combination of the two at the ends of the
    arc (which is shorter than pi), so the cone is the wedge of those two. Rounding: a normal may lie
    outside the computed arc by at most ANGLE_ERR, so the cone differs from the wedge by at most two
    wedges of that angle at the apex a, each of measure <= ANGLE_ERR (1/pi + |a| / sqrt(2 pi)) (in polar
    coordinates about a, the radial integral of the density is at most that per radian); a line shifted
    by its gerr_j (the program's own rounding) cuts off only points within 2 gerr_j of one of the wedge's
    edges (a normal in the arc has a coefficient >= 1/2 on one end), of measure <= 2 * 0.4 * 2 gerr_j.
    """
    B = v.shape[0]
    rows = np.arange(B)
    a0, a1 = v[:, :1, 0], v[:, :1, 1]
    turn = np.arctan2(a0 * v[..., 1] - a1 * v[..., 0], a0 * v[..., 0] + a1 * v[..., 1])  # from the first normal
    ia, ib = np.argmin(turn, axis=1), np.argmax(turn, axis=1)
    alpha = turn[rows, ib] - turn[rows, ia]
    va, vb, ga, gb = v[rows, ia], v[rows, ib], g[rows, ia], g[rows, ib]
    r = np.clip(va[:, 0] * vb[:, 0] + va[:, 1] * vb[:, 1], -1.0, 1.0)
    det = va[:, 0] * vb[:, 1] - va[:, 1] * vb[:, 0]  # sin(alpha) > 0
    ok = (alpha > CONE_MARGIN) & (alpha < np.pi - CONE_MARGIN) & np.isfinite(ga) & np.isfinite(gb)
    with np.errstate(all="ignore"):
        apex = np.hypot(ga * vb[:, 1] - gb * va[:, 1], gb * va[:, 0] - ga * vb[:, 0]) / np.where(ok, det, 1.0)
        plo, phi = bvn_bracket(-ga, -gb, r)  # Pr(both fail)
        qa, qb = ndtr(-ga), ndtr(-gb)
        dens = 1.0 / (2 * np.pi * np.sqrt(np.maximum(1.0 - r * r, 1e-18)))
        allow = (3 * TERM_ERR + FLOOR + 8 * EPS * (1 + qa + qb) + 4 * EPS * dens + 1.2 * (gerr[rows, ia] + gerr[rows, ib])
                 + 1.6 * np.max(gerr, axis=1) + 2 * ANGLE_ERR * (1 / np.pi + 0.4 * apex))
        p_lo = 1.0 - (qa + qb - plo) - allow
        q_lo = qa + qb - phi - allow
    ok &= np.isfinite(p_lo) & np.isfinite(q_lo)
    return PolygonMeasure(np.where(ok, np.clip(p_lo, 0.0, 1.0), 0.0), np.where(ok, np.clip(q_lo, 0.0, 1.0), 0.0),
                          ok, np.where(ok, 2, 0))


def _expand(mask: np.ndarray, like: np.ndarray) -> np.ndarray:
    return mask.reshape(mask.shape + (1,) * (like.ndim - 1))


def _pad(old: np.ndarray, width: int) -> np.ndarray:
    """old (B,) or (B, w, ...) padded with zeros (dead lines) along axis 1 to width."""
    if old.ndim == 1 or old.shape[1] == width:
        return old
    fill = np.zeros((old.shape[0], width - old.shape[1]) + old.shape[2:], dtype=old.dtype)
    return np.concatenate([old, fill], axis=1)


def _measure(cyc: _Cycle, K: np.ndarray, v: np.ndarray, g: np.ndarray, gerr: np.ndarray, ok: np.ndarray,
             empty: np.ndarray, delta: np.ndarray) -> PolygonMeasure:
    """The identity on each certified row's edge cycle (module docstring), with its allowances."""
    B = v.shape[0]
    rows = np.arange(B)[:, None]
    act = cyc.active[:, 4:]  # edges that are constraints (not box lines)
    gi = g[rows, K]
    q = np.where(act, ndtr(-gi), 0.0)
    sj = cyc.succ[:, 4:]
    pair = act & (sj >= 4) & np.take_along_axis(cyc.active, sj, axis=1)
    sjk = np.where(pair, sj - 4, 0)
    kj = np.take_along_axis(K, sjk, axis=1)
    vi, vj = v[rows, K], v[rows, kj]
    r = np.clip(np.sum(vi * vj, axis=2), -1.0, 1.0)
    gj = g[rows, kj]
    sel = np.flatnonzero(pair.ravel())
    plo = np.zeros(pair.size)
    phi = np.zeros(pair.size)
    if len(sel):
        lo, hi = bvn_bracket(-gi.ravel()[sel], -gj.ravel()[sel], r.ravel()[sel])
        plo[sel], phi[sel] = lo, hi
    plo, phi = plo.reshape(pair.shape), phi.reshape(pair.shape)
    fail_mid = np.sum(q, axis=1)
    f_lo = fail_mid - np.sum(phi, axis=1)
    f_hi = fail_mid - np.sum(plo, axis=1)
    nact = np.sum(act, axis=1)
    npair = np.sum(pair, axis=1)
    dens = 1.0 / (2 * np.pi * np.sqrt(np.maximum(1.0 - r * r, 1e-18)))
    rerr = np.sum(np.where(pair, 4 * EPS * dens, 0.0), axis=1)
    ge = np.where(act, gerr[rows, K], 0.0)
    allow = (TERM_ERR * (nact + npair) + 4 * EPS * (1.0 + fail_mid) * (nact + npair) + rerr
             + 1.2 * np.sum(ge, axis=1) + 0.4 * nact * delta + BOX_MASS + FLOOR)
    p_lo = np.clip(1.0 - f_hi - allow, 0.0, 1.0)
    q_lo = np.clip(f_lo - allow, 0.0, 1.0)
    # an empty polygon (every candidate line's segment clearly empty): Pr(P) <= Pr(outside the box) < 1.1e-16,
    # the largest failure lower bound below 1 (1 - BOX_MASS would round to 1)
    p_lo = np.where(empty, 0.0, p_lo)
    q_lo = np.where(empty, np.nextafter(1.0, 0.0), q_lo)
    good = (ok | empty) & np.isfinite(p_lo) & np.isfinite(q_lo)
    return PolygonMeasure(np.where(good, p_lo, 0.0), np.where(good, q_lo, 0.0), good, np.where(good, nact, 0))
