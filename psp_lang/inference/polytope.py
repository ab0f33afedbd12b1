"""Gaussian polytopes: a component that is a conjunction of Gaussian half-spaces spanning 3 or more dimensions in,
certified bounds out (the face-lattice identity of Naiman and Wynn's abstract tubes in 3-D; cells along one
direction with that identity inside in 4-D, beside a t-cherry tree bound; the t-cherry bound alone above 4-D).

Model. The component is AND_i (c_i . X < t_i) (each literal a GAUSS atom, turned to "below" form), X a Gaussian
vector over m base variables with covariance S. With D = diag(sqrt(S_jj)), R = D^-1 S D^-1 = L L^T (Cholesky)
and xi standard, c_i . X = c_i . mu + u_i . xi with u_i = L^T D c_i. An SVD of the rows u_i gives an
orthonormal basis V_k of their span (k = the singular values above SV_RANK of the largest), Z = V_k^T xi is
standard in R^k, and u_i . xi = A_i . Z + r_i . xi with r_i the part of u_i outside the span.

Soundness, step by step.
1. Rounding of the model. The computed factor differs from an exact Cholesky factor by at most
   (4 m^2 kappa + 4 m) eps |L| (Cholesky's backward error, magnified at most kappa(R) times; rows with
   kappa > MAX_KAPPA are not taken), the products and the SVD add O(m eps |u_i|): every deviation of the computed
   direction from the exact one, and the residual r_i, is a Gaussian term N_i = d_i . xi of standard deviation at
   most sigma_i (an explicit bound, ``_front``). On the event |N_i| <= R_W sigma_i (probability of its failure
   <= 2 Phibar(R_W) each, added to both sides), literal i holds when A_i . Z < t_i - c_i . mu - R_W sigma_i and
   fails when A_i . Z >= ... + R_W sigma_i. The thresholds' own rounding (the program's, through Atom.mag,
   and ours) adds an explicit absolute allowance. Dividing by |A_i| gives unit normals a_i and thresholds g_i
   with a widening e_i (each literal is first scaled by a power of two, exactly, so that any magnitude works):
   the true polytope lies between P(g - e) and P(g + e), and
   Pr(P(g + e)) - Pr(P(g - e)) <= 2 sum_i e_i phi(0) (each threshold moves a density <= phi(0)).
2b. A half-space implied by two others (``drop_concurrent``: a_i = s a_j + t a_k + r, s, t >= 0, g_i >= s g_j +
   t g_k - tau0) is replaced by a copy of a_j, g_j with its widening grown by tau = tau0 + |r| sqrt(d) RB (+
   rounding): on the box, a_j . Z < g_j and a_k . Z < g_k give a_i . Z < g_i + tau, so the dropped face moves Pr
   by at most phi(0) tau, inside 1.'s widening; the copy is then merged by 2. Witnesses are never dropped.
2. Clipping g to [-GC, GC] moves Pr by at most n Phibar(GC). Constraints with (nearly) equal normals are merged
   into the one with the smallest threshold, widened by e_j + R_W |a_j - a_i| (the same Gaussian-term argument:
   on its event, a_j . Z < g_j - e_j holds where a_i . Z < g_i - e_j - R_W |a_j - a_i|, as g_i <= g_j).
3. 3-D identity. With the box B = [-RB, RB]^3 added (6 more half-spaces; Pr(Z not in B) <= 6 Phibar(RB)),
   P_B = P cap B is a bounded polyhedron. Each triple of its constraints is classified with explicit error
   margins (Cramer's rule: |v - v_exact| <= 64 eps (|g| + |v|) / |det|, near-singular triples by the line of their
   best-conditioned pair) as a vertex (the three tight, every other constraint slack by more than the margin),
   not a vertex, or undecided; a row with an undecided triple gets 5. and Hunter's chain instead.
   With every triple decided, P_B is simple, its facets, edges and vertices are the constraints, pairs and
   triples of the accepted vertices, and for Z outside P_B the facets violated by Z (those visible from Z) cover a
   contractible set whose nerve is exactly the faces all of whose facets Z violates; so by the nerve theorem
   (Euler characteristic 1), 1[Z not in P_B] = sum_facets 1[viol i] - sum_edges 1[viol i, j] + sum_vertices
   1[viol i, j, k] (0 = 0 inside). Taking expectations gives an exact identity in 1-, 2- and 3-variate normal
   orthants; the faces involving a box side are each in [0, Phibar(RB)]. No vertex at all (every triple
   decided) means P_B is empty. Univariate terms are ndtr, bivariate bvn_upper (absolute error ~1e-15,
   BVN_ERR per term), trivariate tvn.tvn_upper (a certified bracket, see tvn).
3b. Many half-spaces in 3-D (more than MAX_LITERALS): for candidates K (cutting planes from the smallest
   thresholds), P_K cap B is the convex hull of its vertices, certified by 3. (with |v - v_exact| <= errv); if
   every other half-space j has a_j . v <= g_j + tau_j at each (true slack >= computed - errv - rounding), then
   P_K cap B lies in {a_j . Z < g_j + tau_j}, so P cap B lies between P_K(g - e) cap B minus the slabs
   {g_j - e_j <= a_j . Z < g_j + tau_j} and P_K(g + e): Pr moves by at most phi(0) sum_j (tau_j + e_j) beyond
   3.'s bracket for K (plus Phibar(GC) per clipped j; a j with g_j >= GC is dropped outright for Phibar(g_j) <=
   Phibar(GC)). Rows whose cuts do not settle take 5.'s fallback.
4. 4-D: Z = (z, Y) with z one coordinate, Y standard in 3-D and independent. On a cell z in [z0, z1] the slice
   {Y: b_i . Y < (g_i - alpha_i z) / nu_i} lies between the slices with the thresholds' minimum and maximum over
   the cell's ends (affine in z), each a 3-D polytope bounded by 3.; Pr(P) lies between sum_cells Pr(cell) times
   the inner lower bound and sum_cells Pr(cell) times the outer upper bound plus the mass beyond the outer cells.
   z is the direction orthogonal to the three likeliest violated half-spaces (an orthogonal change of basis
   from an SVD: its rounding is a direction error of at most 64 eps, widened as in 1.).
5. Any dimension (rows of more than 4 dimensions, 4-D rows, rows the face lattice left undecided): with the
   unit directions u_i / |u_i| in the whitened variables (step 1 without the projection), the t-cherry tree
   bound. A 2-tree over the half-spaces (an edge, then each new vertex joined to both ends of an existing
   edge) has as its triangles exactly the cherries, so for the set S of half-spaces a point violates, the
   induced complex is the clique complex of a chordal graph: each component contractible, Euler characteristic
   = components >= 1 when S is nonempty. Hence 1[some violated] <= sum_i 1[viol i] - sum_edges 1[viol i, j] +
   sum_cherries 1[viol i, j, k] pointwise, and Pr(P) >= 1 - (S1 - sum_edges p_ij + sum_cherries p_ijk), computed
   at the thresholds g - e (Hunter's bound on the 2-tree's spanning tree also holds; the smaller is used).
   Above, Pr(not P) >= the best single, cherry-triple union (inclusion-exclusion, exact up to the trivariate
   bracket) and Dawson-Sankoff's 2 S1 / (k + 1) - 2 S2 / (k (k + 1)) (valid for every integer k), at g + e.
Refinement levels make the trivariate quadrature finer (3-D) or the cells finer (4-D): each level is sound on its
own; the orchestrator keeps the best of all levels.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from itertools import combinations

import numpy as np
from scipy.special import ndtr

from .. import diagnostics as D
from .bvn import bvn_upper
from .covariance import cov_node
from .formula import SLACK, And, Formula, Or, atom_set, nnf, tree_size
from .hunter import candidate_pairs, hunter_tree
from .methods import Bounds, Component, Context, FormulaBounds
from .plan import Plan, gauss_literals
from .templates import dir_key
from .tvn import tvn_upper

MAX_LITERALS = 24  # half-spaces of one component (its triples are enumerated: C(30, 3) = 4060 with the box)
MAX_LITERALS_3D = 4096  # ... over three variables, where the active facets are found first (step 3b)
ACTIVE_START = 1  # step 3b: the candidates start with the half-space of smallest threshold ...
ACTIVE_ADD = 1  # ... and grow by the deepest cut, one per round (two at once may meet in one vertex) ...
ACTIVE_ROUNDS = 15  # ... for at most this many rounds ...
MAX_ACTIVE = 15  # ... and candidates (C(21, 3) = 1330 triples; more active faces: the chain instead)
HOPELESS_AFTER, HOPELESS = 6, 64  # after this many candidates, rows with more cutting faces than this many per
# candidate left give up early
TAU_CUT = 1e-10  # a half-space cutting P_K cap B deeper than this joins K (shallower ones are paid for, step 3b)
MAX_VARS = 32  # base variables of one component
MAX_KAPPA = 1e10  # condition number of the variables' correlation matrix
SV_RANK = 1e-9  # singular values of the directions below this (relative) are taken as rounding
EPS = 2.0**-53
R_W = 10.0  # Gaussian rounding terms are bounded by R_W standard deviations (2 Phibar(10) = 1.5e-23 each)
TAIL_W = 2 * float(ndtr(-R_W)) * (1 + 1e-9)
GC = 9.0  # thresholds are clipped to [-GC, GC] (moves Pr by at most Phibar(9) = 1.1e-19 each)
CLIP = float(ndtr(-GC)) * (1 + 1e-9)
RB = 10.0  # the box [-RB, RB]^3 that makes the polytope bounded
BOX = float(ndtr(-RB)) * (1 + 1e-9)
GDROP = 3 * RB  # a merged constraint is moved to this threshold: outside the box, never a face
DUP = 1e-7  # normals closer than this are merged
DMIN = 1e-12  # triples with |det| below this are decided by the line of their best pair
PAIR_MIN = 1e-6  # ... whose cross product must be at least this
PHI0 = 0.3989422804014327 * (1 + 1e-12)
TVN_TARGET = 2e-4  # total trivariate quadrature error of one 3-D query at level 0 (4x smaller per level)
LEVELS_3D = 3
CELLS_4D = 16  # cells of the 4-D method at level 0 (doubled per level)
LEVELS_4D = 5
TVN_TARGET_4D = 1e-3  # per slice
XM = 8.5  # 4-D cells cover [-XM, XM]
MAX_WORK = 3_000_000  # doubles of the triple-slack table processed at once
DROP_RES = 1e-12  # a half-space is implied by two others (step 2b) when its normal is their combination to this ...
DROP_TOL = 1e-12  # ... and its threshold moves by at most this


@dataclass(frozen=True)
class PolyInfo:
    """Index arrays of a polytope component: per literal its coefficients (over the component's variables),
    threshold, side and rounding magnitude; the variables' means and covariance nodes."""

    coef: np.ndarray  # (n, m) coefficient nodes (the zero node where a literal does not read a variable)
    thr: np.ndarray  # (n,) threshold nodes
    sign: np.ndarray  # (n,) +1 where the literal holds below its threshold, -1 above
    mag: np.ndarray  # (n,) Atom.mag nodes
    mean: np.ndarray  # (m,) mean nodes
    cov: np.ndarray  # (m, m) covariance nodes


def _cross(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The cross product along the last axis (of size 3), without numpy's axis bookkeeping."""
    out = np.empty(np.broadcast_shapes(x.shape, y.shape))
    out[..., 0] = x[..., 1] * y[..., 2] - x[..., 2] * y[..., 1]
    out[..., 1] = x[..., 2] * y[..., 0] - x[..., 0] * y[..., 2]
    out[..., 2] = x[..., 0] * y[..., 1] - x[..., 1] * y[..., 0]
    return out


_BOX_NORMALS = np.concatenate([np.eye(3), -np.eye(3)])


@lru_cache(maxsize=64)
def _lattice(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Shape-only tables for n literals plus the 6 box sides: the triples (T, 3), whether each triple is all
    literals, the membership mask (T, n + 6), the pairs of literals (P, 2), and the incidences of triples on
    literals (T, n) and on pairs of literals (T, P)."""
    N = n + 6
    tri = np.array(list(combinations(range(N), 3)), dtype=np.int64).reshape(-1, 3)
    real = np.all(tri < n, axis=1)
    own = np.zeros((len(tri), N), dtype=bool)
    own[np.arange(len(tri))[:, None], tri] = True
    pairs = np.array(list(combinations(range(n), 2)), dtype=np.int64).reshape(-1, 2)
    pid = {tuple(p): k for k, p in enumerate(pairs.tolist())}
    inc_f = own[:, :n].astype(float)
    inc_e = np.zeros((len(tri), len(pairs)))
    for t, (x, y, z) in enumerate(tri.tolist()):
        for p in ((x, y), (x, z), (y, z)):
            if p in pid:
                inc_e[t, pid[p]] = 1.0
    return tri, real, own, pairs, inc_f, inc_e


def _merge(A: np.ndarray, g: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Constraints with nearly equal normals merged into the one with the smallest threshold (step 2): the others
    move to GDROP, the kept one is widened. Returns g, e and the number merged per row."""
    B, n, _ = A.shape
    dist = np.linalg.norm(A[:, :, None, :] - A[:, None, :, :], axis=3)  # (B, n, n)
    near = dist <= DUP
    if not np.any(near.sum(axis=2) > 1):
        return g, e, np.zeros(B)
    rep = np.argmin(np.where(near, g[:, None, :], np.inf), axis=2)  # the smallest threshold (first on ties)
    for _ in range(n):
        nxt = np.take_along_axis(rep, rep, axis=1)
        if np.array_equal(nxt, rep):
            break
        rep = nxt
    idx = np.arange(n)[None, :]
    dropped = rep != idx
    d = np.linalg.norm(A - np.take_along_axis(A, rep[:, :, None], axis=1), axis=2) * R_W * (1 + 1e-12)
    w = np.zeros((B, n))
    rows = np.repeat(np.arange(B), n)
    np.maximum.at(w, (rows, rep.ravel()), np.where(dropped, d + e, 0.0).ravel())  # a merged one's own widening too
    return np.where(dropped, GDROP, g), np.where(dropped, 0.0, e + w), dropped.sum(axis=1).astype(float)


def poly3_fail(A: np.ndarray, g: np.ndarray, e: np.ndarray, target: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bounds on Pr(Z not in P) for the polytopes P = {z: a_i . z < g_i} (widened by e_i, step 1) in R^3, Z
    standard: A (B, n, 3) unit normals, g, e (B, n), target (B,) the trivariate terms' total error. Returns
    fail_lo, fail_hi and whether each row was decided (steps 2-3 of the module docstring)."""
    B, n, _ = A.shape
    g = np.clip(g, -GC, GC)
    g, e, merged = _merge(A, g, e)
    tri, real, own, pairs, inc_f, inc_e = _lattice(n)
    box = _BOX_NORMALS
    AN = np.concatenate([A, np.broadcast_to(box, (B, 6, 3))], axis=1)  # (B, N, 3)
    gN = np.concatenate([g, np.full((B, 6), RB)], axis=1)
    N = n + 6
    T = len(tri)
    vert = np.zeros((B, T), dtype=bool)
    amb = np.zeros(B, dtype=bool)
    step = max(1, MAX_WORK // max(1, T * N))
    for s0 in range(0, B, step):
        sl = slice(s0, min(B, s0 + step))
        v_, a_ = _vertices(AN[sl], gN[sl], tri, own)
        vert[sl], amb[sl] = v_, a_
    ok = ~amb
    V = vert & real[None, :]
    facet = (vert.astype(float) @ inc_f) > 0  # (B, n)
    edge = (vert.astype(float) @ inc_e) > 0  # (B, P)
    F1 = np.sum(np.where(facet, ndtr(-g), 0.0), axis=1)
    F2: np.ndarray = np.zeros(B)
    rb, pb = np.nonzero(edge)
    if len(rb):
        i, j = pairs[pb, 0], pairs[pb, 1]
        r = np.sum(A[rb, i] * A[rb, j], axis=1)
        F2 = np.bincount(rb, weights=bvn_upper(g[rb, i], g[rb, j], r), minlength=B)
    F3lo: np.ndarray = np.zeros(B)
    F3hi: np.ndarray = np.zeros(B)
    rt, tt = np.nonzero(V)
    if len(rt):
        nv = np.maximum(V.sum(axis=1), 1)
        x, y, z = tri[tt, 0], tri[tt, 1], tri[tt, 2]
        h = np.stack([g[rt, x], g[rt, y], g[rt, z]], axis=1)
        rr = np.stack([np.sum(A[rt, x] * A[rt, y], axis=1), np.sum(A[rt, x] * A[rt, z], axis=1),
                       np.sum(A[rt, y] * A[rt, z], axis=1)], axis=1)
        lo3, hi3 = tvn_upper(h, rr, target[rt] / nv[rt])
        F3lo = np.bincount(rt, weights=lo3, minlength=B)
        F3hi = np.bincount(rt, weights=hi3, minlength=B)
    nbox = 7 * np.sum(vert & ~real[None, :], axis=1) + 6
    err = (facet.sum(axis=1) + edge.sum(axis=1)) * 2e-15 + nbox * BOX + 1e-15
    none = ~np.any(vert, axis=1)
    lo = np.where(none, 1.0, F1 - F2 + F3lo - err) - 6 * BOX
    hi = np.where(none, 1.0, F1 - F2 + F3hi + err)
    widen = 2 * PHI0 * np.sum(e, axis=1) + n * CLIP + merged * TAIL_W
    lo = np.clip(lo - widen - SLACK, 0.0, 1.0)
    hi = np.clip(hi + widen + SLACK, 0.0, 1.0)
    return np.where(ok, lo, 0.0), np.where(ok, hi, 1.0), ok


def _vertices(AN: np.ndarray, gN: np.ndarray, tri: np.ndarray, own: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per row and triple: whether it is a vertex of P_B (decided with margins), and per row whether some
    triple is undecided (step 3)."""
    accept, amb, _, _ = _vertices_at(AN, gN, tri, own)
    return accept, amb


def _vertices_at(AN: np.ndarray, gN: np.ndarray, tri: np.ndarray, own: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per row and triple: whether it is a vertex of P_B (decided with margins), and per row whether some
    triple is undecided (step 3)."""
    a, b, c = AN[:, tri[:, 0]], AN[:, tri[:, 1]], AN[:, tri[:, 2]]  # (B, T, 3)
    ga, gb, gc = gN[:, tri[:, 0]], gN[:, tri[:, 1]], gN[:, tri[:, 2]]
    bc, ca, ab = _cross(b, c), _cross(c, a), _cross(a, b)
    det = np.sum(a * bc, axis=2)
    gmax = np.maximum(np.maximum(np.abs(ga), np.abs(gb)), np.abs(gc))
    big = np.abs(det) >= DMIN
    with np.errstate(all="ignore"):
        v = (ga[..., None] * bc + gb[..., None] * ca + gc[..., None] * ab) / np.where(big, det, 1.0)[..., None]
    v = np.where(big[..., None], v, 0.0)
    vn = np.linalg.norm(v, axis=2)
    errv = 64 * EPS * (gmax + vn) / np.where(big, np.abs(det), 1.0)
    s = gN[:, None, :] - np.einsum("btk,bnk->btn", v, AN)
    delta = 2 * errv[..., None] + 16 * EPS * (np.abs(gN)[:, None, :] + vn[..., None]) + 1e-14
    other = ~own[None, :, :]
    accept = big & np.all(~other | (s > delta), axis=2)
    reject = big & np.any(other & (s < -delta), axis=2)
    # near-singular triples: the line where the best-conditioned pair is tight, against the third plane
    sing = ~big
    decided = np.zeros_like(sing)
    rs, ts = np.nonzero(sing)
    if len(rs):
        sub = [x[rs, ts] for x in (a, b, c, ga, gb, gc, bc, ca, ab, det)]
        decided[rs, ts] = _line_test(*sub)
    undecided = (big & ~accept & ~reject) | (sing & ~decided)
    return accept, np.any(undecided, axis=1), v, errv


def _line_test(a: np.ndarray, b: np.ndarray, c: np.ndarray, ga: np.ndarray, gb: np.ndarray, gc: np.ndarray,
               bc: np.ndarray, ca: np.ndarray, ab: np.ndarray, det: np.ndarray) -> np.ndarray:
    """Near-singular triples (arrays over them) with no point of the box on all three planes (so not a vertex),
    decided with margins: along the line of the pair with the largest cross product, the third plane's offset
    exceeds its slope times the box's radius sqrt(3) RB."""
    crosses = np.stack([np.linalg.norm(bc, axis=-1), np.linalg.norm(ca, axis=-1), np.linalg.norm(ab, axis=-1)])
    best = np.argmax(crosses, axis=0)  # 0: pair (b, c), third a; 1: (c, a), third b; 2: (a, b), third c
    k3 = np.arange(len(best))
    V = np.stack([a, b, c])  # (3, S, 3)
    Gs = np.stack([ga, gb, gc])
    NR = np.stack([bc, ca, ab])
    ip, iq, io = (best + 1) % 3, (best + 2) % 3, best
    p, q, o = V[ip, k3], V[iq, k3], V[io, k3]
    gp, gq, go = Gs[ip, k3], Gs[iq, k3], Gs[io, k3]
    nrm = NR[best, k3]
    nu = crosses[best, k3]
    with np.errstate(all="ignore"):
        nu2 = np.where(nu > 0, nu * nu, 1.0)
        p0 = (gp[:, None] * _cross(q, nrm) + gq[:, None] * _cross(nrm, p)) / nu2[:, None]
        off = np.sum(o * p0, axis=1) - go
        slope = np.abs(det) / np.where(nu > 0, nu, 1.0)
        marg = 64 * EPS * (np.abs(gp) + np.abs(gq) + np.abs(go) + np.linalg.norm(p0, axis=1)) / nu2 + 1e-12
    out = (nu >= PAIR_MIN) & (np.abs(off) > slope * np.sqrt(3.0) * RB * (1 + 1e-9) + marg)
    # (nearly) parallel normals q ~ s p: a common point z of the box has g_q - s g_p = (q - s p) . z
    for x, y, gx, gy in ((a, b, ga, gb), (a, c, ga, gc), (b, c, gb, gc)):
        sgn = np.where(np.sum(x * y, axis=1) >= 0, 1.0, -1.0)
        dev = np.linalg.norm(y - sgn[:, None] * x, axis=1)
        gap = np.abs(gy - sgn * gx)
        out |= gap > dev * np.sqrt(3.0) * RB * (1 + 1e-9) + 16 * EPS * (np.abs(gx) + np.abs(gy)) + 1e-12
    return out  # type: ignore[no-any-return]


def drop_concurrent(A: np.ndarray, g: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Step 2b of the module docstring: a half-space implied by two others (its normal a nonnegative combination
    a_i = s a_j + t a_k, up to a residual r, with g_i >= s g_j + t g_k; as the three walls of one linear motion at
    several times, which meet in one face and leave no face lattice decidable) becomes a copy of a_j, g_j (merged
    later by step 2), its widening grown by tau = max(0, s g_j + t g_k - g_i) + |r| sqrt(d) RB plus rounding.
    Returns A, g, e and the mask of copies, per row. Sound: on the box, H_j cap H_k lies in {a_i . Z < g_i + tau},
    so dropping i moves Pr by at most phi(0) tau, which the widening e_i pays; witnesses are never dropped."""
    B, n, d = A.shape
    dropped = np.zeros((B, n), dtype=bool)
    if n < 3:
        return A, g, e, dropped
    G = np.einsum("bid,bjd->bij", A, A)
    A, g, e = A.copy(), g.copy(), e.copy()
    pj, pk = np.array(list(combinations(range(n), 2))).T  # (P,)
    gjj, gkk, gjk = G[:, pj, pj], G[:, pk, pk], G[:, pj, pk]  # (B, P)
    det = gjj * gkk - gjk * gjk
    okd = det > 1e-6
    dd = np.where(okd, det, 1.0)
    bj, bk = G[:, :, pj], G[:, :, pk]  # (B, n, P): a_i . a_j, a_i . a_k
    sj = (gkk[:, None] * bj - gjk[:, None] * bk) / dd[:, None]
    sk = (gjj[:, None] * bk - gjk[:, None] * bj) / dd[:, None]
    res = A[:, :, None, :] - sj[..., None] * A[:, None, pj, :] - sk[..., None] * A[:, None, pk, :]  # (B, n, P, d)
    rn = np.sqrt(np.sum(res * res, axis=3))
    sg = sj * g[:, None, pj] + sk * g[:, None, pk]
    tau = np.maximum(sg - g[:, :, None], 0.0) + rn * np.sqrt(d) * RB * (1 + 1e-9) \
        + 16 * EPS * (np.abs(sj * g[:, None, pj]) + np.abs(sk * g[:, None, pk]) + np.abs(g)[:, :, None] + 1.0)
    own = (np.arange(n)[:, None] == pj[None, :]) | (np.arange(n)[:, None] == pk[None, :])  # (n, P)
    hits = okd[:, None, :] & ~own[None] & (sj >= 0) & (sk >= 0) & (rn <= DROP_RES) & (tau <= DROP_TOL)
    cand = [(i, int(pj[q]), int(pk[q]), hits[:, i, q], tau[:, i, q]) for i, q in
            zip(*np.nonzero(np.any(hits, axis=0)))]
    for i, j, k, hit, tau in cand:  # in order; a witness is never dropped, a dropped one never witnesses
        use = hit & ~dropped[:, i] & ~dropped[:, j] & ~dropped[:, k]
        if np.any(use):
            dropped[:, i] |= use
            A[:, i] = np.where(use[:, None], A[:, j], A[:, i])
            e[:, i] = np.where(use, e[:, i] + tau, e[:, i])
            g[:, i] = np.where(use, g[:, j], g[:, i])
    return A, g, e, dropped


def poly3_active(A: np.ndarray, g: np.ndarray, e: np.ndarray, target: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """poly3_fail for many half-spaces in R^3 (step 3b of the module docstring): cutting planes find a few
    candidates K whose polytope P_K cap B every other half-space contains up to tau_j (checked at P_K cap B's
    certified vertices), then the face lattice of K, widened by phi(0) sum_j (tau_j + e_j) and the clipping.
    Rows whose cuts do not settle (ok False) still get K's failure lower bound (P lies in P_K), else 0."""
    B, n, _ = A.shape
    rows = np.arange(B)[:, None]
    gc = np.clip(g, -GC, GC)
    far = g >= GC  # dropped outright: Pr moves by at most Phibar(g_j) <= Phibar(GC) each (the CLIP below)
    K = np.argsort(gc, axis=1)[:, :ACTIVE_START]
    box = np.broadcast_to(_BOX_NORMALS, (B, 6, 3))
    ok = np.zeros(B, dtype=bool)
    tau = np.zeros((B, n))
    for _ in range(ACTIVE_ROUNDS):
        k = K.shape[1]
        tri, _, own, _, _, _ = _lattice(k)
        AN = np.concatenate([A[rows, K], box], axis=1)
        gN = np.concatenate([gc[rows, K], np.full((B, 6), RB)], axis=1)
        acc, amb, xv, errv = _vertices_at(AN, gN, tri, own)
        # the accepted vertices first (padded with flagged copies), then every half-space at each of them:
        # true slack >= computed - its rounding - the vertex's error
        nv = max(1, int(np.max(np.sum(acc, axis=1))))
        pick = np.argsort(~acc, axis=1, kind="stable")[:, :nv]
        av = np.take_along_axis(acc, pick, axis=1)
        xa, ea = np.take_along_axis(xv, pick[..., None], axis=1), np.take_along_axis(errv, pick, axis=1)
        s = gc[:, None, :] - np.einsum("btk,bnk->btn", xa, A)
        marg = ea[..., None] + 16 * EPS * (np.abs(gc)[:, None, :] + np.linalg.norm(xa, axis=2)[..., None]) + 1e-14
        low = np.min(np.where(av[..., None], s - marg, np.inf), axis=1)  # (B, n)
        inK = np.zeros((B, n), dtype=bool)
        inK[rows, K] = True
        tau = np.where(inK | far, 0.0, np.maximum(-low, 0.0))
        need = ~amb & np.any(tau > TAU_CUT, axis=1)
        cutting = np.sum(tau > TAU_CUT, axis=1)
        if k >= HOPELESS_AFTER and np.all(~need | (cutting > HOPELESS * (MAX_ACTIVE - k))):
            ok = ~amb & ~need
            break  # far more faces still cut than candidates are left: the chain instead (not a soundness matter)
        ok = ~amb & ~need
        if not need.any() or k + ACTIVE_ADD > MAX_ACTIVE:
            break
        worst = np.argsort(-tau, axis=1)[:, :ACTIVE_ADD]  # the half-spaces cutting deepest join (others repeat)
        K = np.concatenate([K, np.where(need[:, None], worst, K[:, :1])], axis=1)
    lo, hi, dec = poly3_fail(A[rows, K], g[rows, K], e[rows, K], target)
    inK = np.zeros((B, n), dtype=bool)
    inK[rows, K] = True
    w = PHI0 * np.sum(np.where(inK, 0.0, tau + e), axis=1) + np.sum(~inK, axis=1) * CLIP
    # where the cuts did not settle, P still lies in P_K: K's failure lower bound holds for P (fail_lo only)
    part = dec & ~ok
    ok &= dec & np.isfinite(w)
    fail_lo = np.where(ok, np.clip(lo - w, 0.0, 1.0), np.where(part, lo, 0.0))
    return fail_lo, np.where(ok, np.clip(hi + w, 0.0, 1.0), 1.0), ok


def poly4_fail(A: np.ndarray, g: np.ndarray, e: np.ndarray, cells: int, target: float,
               dropped: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bounds on Pr(Z not in P) in R^4 (step 4): cells along the coordinate that leaves every normal the
    largest part in the other three, each cell's inner and outer slices bounded by ``poly3_fail``."""
    B, n, _ = A.shape
    # rotate so that the first coordinate is orthogonal to the three most likely violated half-spaces (they
    # then do not move with the cells); the rotation's rounding is a direction error of at most 64 eps
    gs = g if dropped is None else np.where(dropped, np.inf, g)  # (copies of a kept one: step 2b)
    top = np.argsort(gs, axis=1)[:, :3] if n >= 3 else np.zeros((B, 0), dtype=np.int64)
    if top.shape[1] == 3:
        T3 = np.take_along_axis(A, top[:, :, None], axis=1)  # (B, 3, 4)
        Q = np.linalg.svd(np.concatenate([T3, np.zeros((B, 1, 4))], axis=1))[2]  # rows: an orthonormal basis
        Q = np.concatenate([Q[:, 3:], Q[:, :3]], axis=1)  # the null direction first
        Ar = np.einsum("bnk,bjk->bnj", A, Q)
        Ar = Ar / np.linalg.norm(Ar, axis=2)[..., None]
        rot_ok = np.min(np.sqrt(np.maximum(1.0 - Ar[:, :, 0] ** 2, 0.0)), axis=1) >= 1e-2
        A = np.where(rot_ok[:, None, None], Ar, A)
        e = e + np.where(rot_ok[:, None], R_W * 64 * EPS, 0.0)
    else:
        rot_ok = np.zeros(B, dtype=bool)
    nu_all = np.sqrt(np.maximum(1.0 - A * A, 0.0))  # (B, n, 4): per coordinate, the part left in the others
    coord = np.where(rot_ok, 0, np.argmax(np.min(nu_all, axis=1), axis=1))  # (B,)
    alpha = np.take_along_axis(A, coord[:, None, None], axis=2)[..., 0]  # (B, n)
    keep = np.array([[j for j in range(4) if j != c] for c in range(4)])[coord]  # (B, 3)
    Y = np.take_along_axis(A, keep[:, None, :], axis=2)  # (B, n, 3)
    nu = np.linalg.norm(Y, axis=2)
    ok = np.min(nu, axis=1) >= 1e-3
    nus = np.where(nu > 0, nu, 1.0)
    bY = Y / nus[..., None]
    edges = np.concatenate([[-XM], -np.flip(_ndtri_grid(cells)), [XM]]) if cells > 1 else np.array([-XM, XM])
    edges = np.sort(edges)
    z0, z1 = edges[:-1], edges[1:]
    mass = np.where(z0 > 0, ndtr(-z0) - ndtr(-z1), ndtr(z1) - ndtr(z0)) * (1 - 4 * EPS)  # (M,)
    M = len(z0)
    t0 = (g[:, None, :] - alpha[:, None, :] * z0[None, :, None]) / nus[:, None, :]  # (B, M, n)
    t1 = (g[:, None, :] - alpha[:, None, :] * z1[None, :, None]) / nus[:, None, :]
    rnd = 8 * EPS * (np.abs(g)[:, None, :] + np.abs(alpha)[:, None, :] * XM) / nus[:, None, :]
    ee = (e / nus)[:, None, :] * (1 + 1e-12) + rnd + 8 * EPS * XM
    inner, outer = np.minimum(t0, t1), np.maximum(t0, t1)
    normals = np.broadcast_to(bY[:, None], (B, M, n, 3)).reshape(B * M, n, 3)
    both_g = np.concatenate([inner.reshape(B * M, n), outer.reshape(B * M, n)])
    both_e = np.concatenate([np.broadcast_to(ee, (B, M, n)).reshape(B * M, n)] * 2)
    flo, fhi, dec = poly3_fail(np.concatenate([normals, normals]), both_g, both_e, np.full(2 * B * M, target))
    in_hi, out_lo = fhi[:B * M].reshape(B, M), flo[B * M:].reshape(B, M)
    dec2 = dec[:B * M].reshape(B, M) & dec[B * M:].reshape(B, M)
    p_lo = np.sum(mass[None, :] * (1.0 - in_hi), axis=1)
    p_hi = np.sum(mass[None, :] * (1.0 - out_lo), axis=1) + 2 * float(ndtr(-XM)) * (1 + 1e-9) + M * 4 * EPS
    ok &= np.all(dec2, axis=1)
    p_hi = p_hi + n * TAIL_W
    p_lo = p_lo - n * TAIL_W
    fail_lo = np.clip(1.0 - p_hi, 0.0, 1.0)
    fail_hi = np.clip(1.0 - p_lo + M * 4 * EPS, 0.0, 1.0)
    return np.where(ok, fail_lo, 0.0), np.where(ok, fail_hi, 1.0), ok


def _ndtri_grid(cells: int) -> np.ndarray:
    """The cell edges of equal normal mass, inner ones only (ascending)."""
    from scipy.special import ndtri
    return np.asarray(ndtri(np.arange(1, cells) / cells), dtype=float)


def cherry_union(A: np.ndarray, g: np.ndarray, target: float) -> tuple[np.ndarray, np.ndarray]:
    """Bounds on Pr(some a_i . Z >= g_i) for unit normals A (B, n, d), any d, Z standard (step 5 of the
    module docstring): above, the t-cherry tree bound S1 - sum_edges p_ij + sum_cherries p_ijk (and Hunter's on
    its spanning tree); below, the best single, cherry triple (inclusion-exclusion) and Dawson-Sankoff."""
    B, n, _ = A.shape
    q = ndtr(-g)
    Rm = np.einsum("bid,bjd->bij", A, A)
    iu, ju = np.triu_indices(n, 1)
    p2 = np.zeros((B, n, n))
    vals2 = bvn_upper(g[:, iu], g[:, ju], np.clip(Rm[:, iu, ju], -1.0, 1.0))
    p2[:, iu, ju] = vals2
    p2[:, ju, iu] = vals2
    rows = np.arange(B)
    first = np.argmax(vals2, axis=1)
    eu, ew = [iu[first]], [ju[first]]
    inside = np.zeros((B, n), dtype=bool)
    inside[rows, iu[first]] = True
    inside[rows, ju[first]] = True
    cher: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    tree_w = vals2[rows, first].copy()
    for _ in range(n - 2):  # add the vertex and tree edge whose two new edges weigh most
        U_, W_ = np.stack(eu, axis=1), np.stack(ew, axis=1)  # (B, E)
        score = np.take_along_axis(p2, U_[:, None, :].repeat(n, 1), axis=2) \
            + np.take_along_axis(p2, W_[:, None, :].repeat(n, 1), axis=2)  # (B, n, E)
        score = np.where(inside[:, :, None], -np.inf, score)
        best = np.argmax(score.reshape(B, -1), axis=1)
        v, ed = best // U_.shape[1], best % U_.shape[1]
        u, w = U_[rows, ed], W_[rows, ed]
        cher.append((v, u, w))
        eu += [v, v]
        ew += [u, w]
        inside[rows, v] = True
        tree_w += np.maximum(p2[rows, v, u], p2[rows, v, w])
    E_sum = np.sum(p2[rows[:, None], np.stack(eu, 1), np.stack(ew, 1)], axis=1)
    S1 = np.sum(q, axis=1)
    c_hi = np.zeros(B)
    best_tri = np.zeros(B)
    if cher:
        V, Uc, Wc = (np.stack(x, axis=1) for x in zip(*cher))  # (B, C)
        C = V.shape[1]
        rr = rows[:, None]
        h = np.stack([g[rr, V], g[rr, Uc], g[rr, Wc]], axis=2).reshape(-1, 3)
        r3 = np.stack([Rm[rr, V, Uc], Rm[rr, V, Wc], Rm[rr, Uc, Wc]], axis=2).reshape(-1, 3)
        lo3, hi3 = tvn_upper(h, r3, np.full(len(h), target / max(C, 1)))
        lo3, hi3 = lo3.reshape(B, C), hi3.reshape(B, C)
        c_hi = hi3.sum(axis=1)
        tri = q[rr, V] + q[rr, Uc] + q[rr, Wc] - p2[rr, V, Uc] - p2[rr, V, Wc] - p2[rr, Uc, Wc] + lo3
        best_tri = np.max(tri, axis=1)
    err = (n * n) * 2e-15 + 1e-15
    upper = np.minimum(np.minimum(S1 - E_sum + c_hi, S1 - tree_w) + err, 1.0)
    S2 = np.sum(vals2, axis=1)
    kds = 1.0 + np.floor(2 * S2 / np.maximum(S1, 1e-300))
    ds = 2 * S1 / (kds + 1) - 2 * S2 / (kds * (kds + 1))
    lower = np.maximum(np.maximum(np.max(q, axis=1), best_tri), ds) - err
    return np.clip(lower, 0.0, 1.0), np.clip(np.maximum(upper, lower), 0.0, 1.0)


@dataclass
class Polytope:
    """A component bounded as a Gaussian polytope (see the module docstring)."""

    plan: Plan
    info: PolyInfo
    conj: FormulaBounds  # the members, for the fallback chain
    pairs: FormulaBounds  # candidate pairs of members (as a OR b; hunter.candidate_pairs, as the engine's chain)
    n_members: int
    la: np.ndarray  # (pairs,) the pairs' members
    lb: np.ndarray
    name: str = "polytope"
    levels: int = LEVELS_4D

    def bounds(self, vals: np.ndarray, notes: set[str], level: int) -> Bounds:
        """Lower bounds on Pr(component true) and on Pr(component false), one per row of vals."""
        B = vals.shape[0]
        md = _front(self.info, vals)
        A, g, e, tail, k, good = md.A, md.g, md.e, md.tail, md.k, md.good
        fail_lo, fail_hi = np.zeros(B), np.ones(B)
        done = np.zeros(B, dtype=bool)
        three = good & (k <= 3)
        if np.any(three) and level < LEVELS_3D:
            r = np.flatnonzero(three)
            f3 = poly3_fail if A.shape[1] <= MAX_LITERALS else poly3_active
            lo, hi, ok = f3(A[r, :, :3], g[r], e[r], np.full(len(r), TVN_TARGET * 4.0**-level))
            fail_lo[r], fail_hi[r], done[r] = lo, hi, ok
        four = good & (k == 4)
        if np.any(four):
            r = np.flatnonzero(four)
            A4, g4, e4, dropped = drop_concurrent(A[r, :, :4], g[r], e[r])
            lo, hi, ok = poly4_fail(A4, g4, e4, CELLS_4D * 2**level, TVN_TARGET_4D * 2.0**-level, dropped)
            fail_lo[r], fail_hi[r], done[r] = lo, hi, ok
        # the cherry-tree bound: rows of more than 4 dimensions, 4-D rows (the better of the two), and rows the
        # face lattice left undecided; level 0 only (it does not refine)
        ch = md.goodf & ((md.kf >= 4) | ~done) if level == 0 and A.shape[1] <= MAX_LITERALS else np.zeros(B, dtype=bool)
        if np.any(ch):
            r = np.flatnonzero(ch)
            R = len(r)
            gg = np.concatenate([md.gf[r] - md.ef[r], md.gf[r] + md.ef[r]])
            ul, uh = cherry_union(np.concatenate([md.Af[r]] * 2), gg, TVN_TARGET)
            widen = md.tail[r]
            c_hi, c_lo = np.minimum(uh[:R] + widen, 1.0), np.maximum(ul[R:] - widen, 0.0)
            was = done[r]
            fail_lo[r] = np.where(was, np.maximum(fail_lo[r], c_lo), c_lo)
            fail_hi[r] = np.where(was, np.minimum(fail_hi[r], c_hi), c_hi)
            done[r] = True
            if np.any(md.kf[r] > 4):
                notes.add(D.polytope_high_dim(int(np.max(md.kf[r]))))
        fail_lo = np.maximum(fail_lo - tail, 0.0)
        fail_hi = np.minimum(fail_hi + tail, 1.0)
        # (undecided rows carry fail_lo 0, or step 3b's P_K bound, which holds without the face lattice of P)
        p_lo, q_lo = np.where(done, 1.0 - fail_hi, 0.0), fail_lo
        if np.any(~done):
            notes.add(D.polytope_degenerate() if A.shape[1] <= MAX_LITERALS else D.polytope_many_faces(MAX_ACTIVE))
        # rows the face lattice does not decide also get Hunter's chain (the engine's answer without this
        # method), and keep the better of the two bounds on each side: both are sound
        rest = np.flatnonzero(~done | ((md.kf > 4) & md.goodf)) if level == 0 else np.zeros(0, dtype=np.int64)
        if len(rest):  # a finer level keeps level 0's answer for these (the orchestrator's max)
            pl, ql = self._chain(vals[rest], notes)
            p_lo[rest], q_lo[rest] = np.maximum(p_lo[rest], pl), np.maximum(q_lo[rest], ql)
        return np.clip(p_lo, 0.0, 1.0), np.clip(q_lo, 0.0, 1.0)

    def _chain(self, vals: np.ndarray, notes: set[str]) -> Bounds:
        """Hunter's bound on a maximum-weight forest of the candidate pairs (what the engine gives without this
        method; the candidates include the source-order chain)."""
        cp, cq = self.conj.bounds(self.plan, vals, notes)
        mem = np.arange(self.n_members)
        if len(self.la):
            pp, pq = self.pairs.bounds(self.plan, vals, notes)
        else:
            pp = pq = np.zeros((vals.shape[0], 0))
        p, q, _ = hunter_tree((cp, cq), (pp, pq), mem, np.arange(len(self.la)), self.la, self.lb)
        return p, q


@dataclass(frozen=True)
class Model:
    """Step 1 of the module docstring, per row: the standardised half-spaces in the span's first 3 or 4
    coordinates, and (for the cherry-tree bound, any dimension) in the variables' whitened space."""

    A: np.ndarray  # (B, n, 4) unit normals in the span's coordinates (zero-padded)
    g: np.ndarray  # (B, n) thresholds
    e: np.ndarray  # (B, n) widenings
    tail: np.ndarray  # (B,) the rounding terms' tail
    k: np.ndarray  # (B,) the span's dimension (0 where not modelled)
    good: np.ndarray  # (B,) rows this model holds for
    Af: np.ndarray  # (B, n, m) unit normals in the whitened variables
    gf: np.ndarray
    ef: np.ndarray
    goodf: np.ndarray
    kf: np.ndarray


def _front(info: PolyInfo, vals: np.ndarray) -> Model:
    """Step 1 of the module docstring: the models of the component on each row (see Model)."""
    B = vals.shape[0]
    n, m = info.coef.shape
    c = vals[:, info.coef] * info.sign[None, :, None]  # (B, n, m)
    t = vals[:, info.thr] * info.sign[None, :]
    mu = vals[:, info.mean]
    S = vals[:, info.cov]
    mag = np.abs(vals[:, info.mag])
    with np.errstate(all="ignore"):
        good = np.all(np.isfinite(c.reshape(B, -1)), axis=1) & np.all(np.isfinite(t), axis=1) \
            & np.all(np.isfinite(mu), axis=1) & np.all(np.isfinite(S.reshape(B, -1)), axis=1) \
            & np.all(np.isfinite(mag), axis=1)
        dS = np.diagonal(S, axis1=1, axis2=2)
        good &= np.all(dS > 0, axis=1)
        sd = np.sqrt(np.where(good[:, None], dS, 1.0))
        Rm = np.where(good[:, None, None], S / sd[:, :, None] / sd[:, None, :], np.eye(m)[None])
        Rm = 0.5 * (Rm + np.swapaxes(Rm, 1, 2))
        lam = np.linalg.eigvalsh(Rm)
        kappa = lam[:, -1] / np.where(lam[:, 0] > 0, lam[:, 0], 1e-300)
        good &= (lam[:, 0] > 0) & (kappa < MAX_KAPPA)
        Rm = np.where(good[:, None, None], Rm, np.eye(m)[None])
        L = np.linalg.cholesky(Rm)
        # each literal scaled by a power of two (exact) so that its largest |c_ij sd_j| is in [1/4, 1): any
        # magnitude of coefficients, means and variances; the products are formed from mantissas and exponents
        mc_, ec_ = np.frexp(np.where(good[:, None, None], c, 0.0))
        ms_, es_ = np.frexp(sd)
        ecs = ec_ + es_[:, None, :]
        nz = mc_ != 0
        E = np.where(nz.any(axis=2), np.max(np.where(nz, ecs, -(1 << 30)), axis=2), 0)  # (B, n)
        Cs = np.ldexp(mc_ * ms_[:, None, :], np.maximum(ecs - E[..., None], -2200))
        mm_, em_ = np.frexp(np.where(good[:, None], mu, 0.0))
        cmu = np.ldexp(mc_ * mm_[:, None, :], np.clip(ec_ + em_[:, None, :] - E[..., None], -2200, 2200))
        t = np.ldexp(t, np.clip(-E, -2200, 2200))
        mag = np.ldexp(mag, np.clip(-E, -2200, 2200))
        U = np.einsum("bnm,bmk->bnk", Cs, L)  # rows u_i = L^T D c_i
        cn = np.linalg.norm(Cs, axis=2)
        Lnorm = np.sqrt(lam[:, -1])
        eta = ((4 * m * m * kappa + 4 * m) * EPS * Lnorm)[:, None] * cn * 2  # step 1: the factor's rounding
        _, sv, Vt = np.linalg.svd(U, full_matrices=False)
        k = np.sum(sv > SV_RANK * sv[:, :1], axis=1)
        kk = min(4, Vt.shape[1])
        Vk = Vt[:, :kk, :]  # (B, kk, m)
        Ak = np.einsum("bnm,bkm->bnk", U, Vk)
        if kk < 4:
            Ak = np.concatenate([Ak, np.zeros((B, n, 4 - kk))], axis=2)
        # the part outside the first min(k, 3) or 4 coordinates is a rounding term (step 1)
        use = np.where(k <= 3, 3, 4)
        Ause = np.where((np.arange(4)[None, None, :] < use[:, None, None]), Ak, 0.0)
        un = np.linalg.norm(U, axis=2)
        res = np.linalg.norm(U - np.einsum("bnk,bkm->bnm", Ause[:, :, :kk], Vk), axis=2)
        sig = eta + res + 32 * m * EPS * un
        num = t - np.sum(cmu, axis=2)
        numerr = 16 * (m + 2) * EPS * (np.abs(t) + mag + np.sum(np.abs(cmu), axis=2)
                                       + R_W * np.sum(np.abs(Cs), axis=2)) + 1e-300
        # the full model (any k): unit directions u_i / |u_i| in R^m, for the cherry-tree bound
        sigf = eta + 32 * m * EPS * un
        goodf = good & np.all(un > 0, axis=1) & np.all(un > 1e3 * sigf, axis=1)
        uns = np.where(un > 0, un, 1.0)
        gf = num / uns
        ef = (numerr + R_W * sigf) / uns * (1 + 1e-9) + 8 * EPS * np.abs(gf)
        goodf &= np.all(np.isfinite(gf), axis=1) & np.all(np.isfinite(ef), axis=1)
        Uf = U / uns[..., None]
        an = np.linalg.norm(Ause, axis=2)
        good = goodf & np.all(an > 0, axis=1) & np.all(an > 1e3 * sig, axis=1)
        an = np.where(an > 0, an, 1.0)
        A = Ause / an[..., None]
        g = num / an
        e = (numerr + R_W * sig) / an * (1 + 1e-9) + 8 * EPS * np.abs(g)
        good &= np.all(np.isfinite(g), axis=1) & np.all(np.isfinite(e), axis=1)
    tail = (n + m) * TAIL_W * np.ones(B)
    z = np.zeros_like(g)
    return Model(A, np.where(good[:, None], g, 0.0), np.where(good[:, None], e, z), tail,
                 np.where(good, k, 0), good, np.where(goodf[:, None, None], Uf, 0.0),
                 np.where(goodf[:, None], gf, 0.0), np.where(goodf[:, None], ef, z), goodf, np.where(goodf, k, 0))


def poly_info(plan: Plan, f: Formula) -> PolyInfo | None:
    """The index arrays of a conjunction of at least three Gaussian literals over at least three variables in
    three or more distinct directions, else None."""
    g = nnf(f)
    n_lits = len(g.children) if isinstance(g, And) else 1
    if n_lits < 3 or n_lits > MAX_LITERALS_3D:
        return None
    got = gauss_literals(plan, g)
    if got is None:
        return None
    atoms, negs = got
    vars_ = sorted({v for a in atoms for v, _ in a.lin})
    if len(vars_) < 3 or len(vars_) > MAX_VARS or len({dir_key(a) for a in atoms}) < 3:
        return None
    if len(atoms) > MAX_LITERALS and len(vars_) != 3:  # many half-spaces: three variables only (step 3b)
        return None
    zero = plan.det.zero
    coef = np.array([[dict(a.lin).get(v, zero) for v in vars_] for a in atoms], dtype=np.int64)
    below = np.array([(a.op in ("lt", "le")) != neg for a, neg in zip(atoms, negs)])
    return PolyInfo(coef, np.array([a.threshold for a in atoms], dtype=np.int64), np.where(below, 1.0, -1.0),
                    np.array([a.mag if a.mag >= 0 else zero for a in atoms], dtype=np.int64),
                    np.array([plan.bases[v].mean for v in vars_], dtype=np.int64),
                    np.array([[cov_node(plan, v1, v2) for v2 in vars_] for v1 in vars_], dtype=np.int64))


def build(ctx: Context, comp: Component) -> Polytope | None:
    """A Polytope method for a conjunction of 3 to MAX_LITERALS Gaussian half-spaces over at least three
    variables, else None (quickly: the members are counted before anything is built)."""
    plan = ctx.plan
    if plan.formula_only or len(comp.members) > MAX_LITERALS_3D:
        return None
    tree, _ = tree_size(comp.formula, 8 * MAX_LITERALS_3D)
    if tree > 8 * MAX_LITERALS_3D:
        return None
    info = poly_info(plan, comp.formula)
    if info is None:
        return None
    members = [plan.conjuncts[i][0] for i in comp.members]
    conj = ctx.formula_bounds(members)
    spans = [plan.ir.nodes[plan.conjuncts[i][1]].span for i in comp.members]
    dirs = [frozenset(dir_key(plan.atoms[a]) for a in atom_set(m)) for m in members]
    cand = candidate_pairs([(sp.start, sp.end) for sp in spans], dirs)
    pairs = ctx.formula_bounds([Or((members[a], members[b])) for a, b in cand.tolist()])
    return Polytope(plan, info, conj, pairs, len(members), np.asarray(cand[:, 0], dtype=np.int64),
                    np.asarray(cand[:, 1], dtype=np.int64),
                    levels=LEVELS_4D if len(info.thr) <= MAX_LITERALS else 1)  # (step 3b does not refine)
