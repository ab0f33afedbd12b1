"""Combining bounds of parts: (p_lo, q_lo) of the parts in, (p_lo, q_lo) of their and/or out.

Independent parts multiply; dependent parts get the Frechet bounds; a conjunction of dependent conjuncts
gets second-order bounds from its single and pair failures (``hunter_tree``): Hunter's upper bound on the
union of failures along a maximum-weight spanning forest of candidate pairs (``candidate_pairs``, chosen
once per plan), and second-order lower bounds on that union (Bonferroni over a greedy subset,
Dawson-Sankoff).

Soundness. Let F_i be "conjunct i fails", q_i = Pr(F_i), q_ij = Pr(F_i and F_j). We are given
qhi_i >= q_i (1 - p_lo of the conjunct), qlo_i <= q_i (its q_lo), and for each candidate pair (i, j) a
lower bound wlo_ij <= q_ij (q_lo of the pair's formula "a OR b": both fail) and an upper bound
whi_ij = 1 - p_lo(a OR b) >= q_ij; for a pair not evaluated, whi_ij = min(qhi_i, qhi_j) >= q_ij.
- Hunter (1976): for ANY forest E of pairs, Pr(U F_i) <= sum q_i - sum_E q_ij (the events' indicator
  satisfies 1[m >= 1] <= m - (edges of E inside the m events that occur), since a forest on m nodes has at
  most m - 1 edges; take expectations). The coefficients of q_i are +1 and of q_ij are -1, so replacing
  them by qhi_i and wlo_ij only increases the right side: sound for every forest, in particular the
  maximum-weight forest of the per-query weights wlo_ij (the tree may depend on the values: the inequality
  holds for each forest, hence for the chosen one). Over a candidate set containing the source-order chain
  the maximum-weight forest weighs at least the chain's (the chain is a forest; greedy is optimal on the
  graphic matroid), so the bound is never looser than the chain's.
- Bonferroni on a subset S: Pr(U F_i) >= Pr(U_S F_i) >= sum_S q_i - sum_{i<j in S} q_ij
  >= sum_S qlo_i - sum_{i<j in S} whi_ij.  Dawson-Sankoff: for every integer k >= 1,
  1[m >= 1] >= 2m/(k+1) - 2 C(m, 2)/(k(k+1)) (the right side is m(2k + 1 - m)/(k(k+1)) <= 1, and 0 at
  m = 0), so Pr(U_S F) >= 2 S1/(k+1) - 2 S2/(k(k+1)) with S1 = sum_S q_i, S2 = sum_S q_ij; positive
  coefficient on S1, negative on S2: replacing them by sum qlo and sum whi keeps it a lower bound, and k may
  be chosen from those values.
- Rounding: sums of n terms in doubles are off by at most n * eps * (sum of magnitudes); that allowance
  and ``SLACK`` are added on the safe side of every result.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import minimum_spanning_tree

from .formula import SLACK

Bounds = tuple[np.ndarray, np.ndarray]

NEAR = 1  # candidate pairs: each conjunct with the next NEAR in source order (the chain) ...
GROUP_NEAR = 1  # ... and with the next GROUP_NEAR of its own group (one source constraint, unrolled) ...
MAX_CROSS_GROUPS = 8  # ... and, between groups (all pairs of groups up to this many, else neighbouring groups),
# the instances at the same relative position (step t of one constraint with step t of another)
MAX_CANDIDATES_PER_CONJUNCT = 10  # a cap on the candidates beyond the source-order ones
EXTRA_REL = 1e-3  # an extra (non-chain) pair is evaluated only if it may gain this share of the failure bound
UNION_SUBSET = 16  # the union's lower bound looks at this many of the largest failures
UNION_ROWS = 2048  # ... for this many rows at a time
EPS = float(np.finfo(float).eps)


def one_minus_prod_1m(q: np.ndarray) -> np.ndarray:
    """1 - prod(1 - q) along the last axis, accurate when the q are tiny."""
    with np.errstate(divide="ignore"):
        return -np.expm1(np.sum(np.log1p(-np.minimum(q, 1.0)), axis=-1))  # type: ignore[no-any-return]


def independent(conj: bool, parts: list[Bounds]) -> Bounds:
    """AND (conj) / OR of independent parts, each given as (p_lo, q_lo)."""
    if len(parts) == 1:
        return parts[0]
    P = np.stack([p for p, _ in parts])
    Q = np.stack([q for _, q in parts])
    if not conj:
        P, Q = Q, P
    # AND: p = prod p_i ; q = 1 - prod(1 - q_i), kept accurate near 0
    p_lo = np.prod(P, axis=0)
    with np.errstate(divide="ignore"):
        q_lo = -np.expm1(np.sum(np.log1p(-np.minimum(Q, 1.0)), axis=0))
    q_lo = np.clip(q_lo, 0.0, 1.0)
    return (p_lo, q_lo) if conj else (q_lo, p_lo)


def frechet(conj: bool, parts: list[Bounds]) -> Bounds:
    """AND (conj) / OR of parts whose dependence is unknown."""
    P = np.stack([p for p, _ in parts])
    Q = np.stack([q for _, q in parts])
    if not conj:
        P, Q = Q, P
    # AND: Pr >= 1 - sum Pr(not part);  Pr(not AND) >= max Pr(not part)
    p_lo = np.maximum(0.0, 1.0 - np.sum(1.0 - P, axis=0))
    q_lo = np.max(Q, axis=0)
    return (p_lo, q_lo) if conj else (q_lo, p_lo)


def candidate_pairs(groups: Sequence[Hashable], dirs: Sequence[Hashable] | None = None) -> np.ndarray:
    """The pairs (i, j), i < j, of n conjuncts in source order that Hunter's tree may use, as an (m, 2) array:
    the source-order neighbours (always, so the tree is never looser than the chain), neighbours within a
    group (``groups[i]``: e.g. the source constraint an unrolled conjunct came from) and within a direction
    class (``dirs[i]``), and between groups the instances at the same relative position. Near linear in n."""
    n = len(groups)
    if n < 2:
        return np.zeros((0, 2), dtype=np.int64)
    idx = np.arange(n, dtype=np.int64)
    base = [np.stack([idx[:-d], idx[d:]], axis=1) for d in range(1, min(NEAR, n - 1) + 1)]
    extra: list[np.ndarray] = []
    classes = _classes(groups)
    for members in classes:
        for d in range(1, min(GROUP_NEAR, len(members) - 1) + 1):
            extra.append(np.stack([members[:-d], members[d:]], axis=1))
    if dirs is not None:
        for members in _classes(dirs):
            if len(members) > 1:
                extra.append(np.stack([members[:-1], members[1:]], axis=1))
    G = len(classes)
    links = [(x, y) for x in range(G) for y in range(x + 1, G)] if G <= MAX_CROSS_GROUPS else \
        [(x, x + d) for x in range(G) for d in (1, 2) if x + d < G]
    for x, y in links:
        A, Bm = classes[x], classes[y]
        if len(A) < len(Bm):
            A, Bm = Bm, A
        r = np.rint(np.arange(len(A)) * ((len(Bm) - 1) / max(len(A) - 1, 1))).astype(np.int64)
        extra.append(np.stack([A, Bm[r]], axis=1))
    pairs = np.concatenate(base)
    if extra:
        more = np.sort(np.concatenate(extra), axis=1)
        more = more[more[:, 0] != more[:, 1]]
        more = more[more[:, 1] - more[:, 0] > NEAR]  # the near ones are in already
        more = np.unique(more[:, 0] * n + more[:, 1])
        more = more[:MAX_CANDIDATES_PER_CONJUNCT * n]
        pairs = np.concatenate([pairs, np.stack([more // n, more % n], axis=1)])
    return pairs


def _classes(keys: Sequence[Hashable]) -> list[np.ndarray]:
    """The positions of each distinct key, in order of first appearance (each in source order)."""
    by: dict[Hashable, list[int]] = {}
    for i, k in enumerate(keys):
        by.setdefault(k, []).append(i)
    return [np.array(v, dtype=np.int64) for v in by.values()]


def worth_extra(q_hi: np.ndarray, w: np.ndarray, la: np.ndarray, lb: np.ndarray, floor: float) -> np.ndarray:
    """Which extra pairs may tighten the tree, per row (B, m) of one component: the chain's pairs (lb = la + 1)
    are evaluated first (their weights in w, 0 where not evaluated). An extra pair (i, j) can enter the
    maximum forest only by displacing the lightest chain edge on the path from i to j, and its weight is at
    most min(qhi_i, qhi_j): that difference is what it may gain. The pairs that may gain the least are left
    out while their gains sum to at most EXTRA_REL of the failure bound (and each is above floor), so the
    forest loses at most about that. (This only decides what to compute: any choice is sound.)"""
    B, n = q_hi.shape
    chain = lb - la == 1
    cw = np.zeros((B, max(n - 1, 1)))
    cw[:, la[chain]] = w[:, chain]
    gain = np.where(chain[None, :], 0.0, np.minimum(q_hi[:, la], q_hi[:, lb]) - _range_min(cw, la, lb))
    u = np.clip(np.sum(q_hi, axis=1) - np.sum(cw, axis=1), 0.0, 1.0)
    order = np.argsort(gain, axis=1)
    r_ = np.arange(B)[:, None]
    left_out = np.empty((B, len(la)), dtype=bool)
    left_out[r_, order] = np.cumsum(np.maximum(gain[r_, order], 0.0), axis=1) <= EXTRA_REL * u[:, None]
    return (gain > floor) & ~left_out & ~chain[None, :]  # type: ignore[no-any-return]


def _range_min(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """min(x[:, lo[k]:hi[k]]) for each k (a sparse table over the columns; lo < hi)."""
    out = np.empty((x.shape[0], len(lo)))
    span = hi - lo
    level = np.floor(np.log2(np.maximum(span, 1))).astype(np.int64)
    table = x
    for k in range(int(level.max(initial=0)) + 1):
        at = np.flatnonzero(level == k)
        if len(at):
            out[:, at] = np.minimum(table[:, lo[at]], table[:, hi[at] - (1 << k)])
        if table.shape[1] > (1 << k):
            table = np.minimum(table[:, :-(1 << k)], table[:, (1 << k):])
    return out


def max_forest_weight(w: np.ndarray, la: np.ndarray, lb: np.ndarray, n: int) -> np.ndarray:
    """Per row of w (B, m): the weight of a maximum-weight spanning forest of the graph on n nodes whose
    edge k joins la[k] and lb[k] with weight w[row, k] (edges of weight <= 0 are left out). One call for
    the whole batch: the rows' graphs are disjoint blocks of one graph."""
    B, m = w.shape
    out = np.zeros(B)
    if m == 0:
        return out
    off_chain = lb - la != 1
    if not off_chain.any():  # a path of distinct (i, i + 1) edges: every set of its edges is a forest
        return np.sum(np.maximum(w, 0.0), axis=1)  # type: ignore[no-any-return]
    rows, ks = np.nonzero(w > 0.0)
    if len(rows) == 0:
        return out
    cyc = np.any(w[:, off_chain] > 0.0, axis=1)  # rows where some positive edge is off the chain
    if not cyc.all():  # rows whose positive edges lie on the chain: as above
        out[~cyc] = np.sum(np.where(w[~cyc] > 0.0, w[~cyc], 0.0), axis=1)
        if not cyc.any():
            return out
        rows, ks = np.nonzero((w > 0.0) & cyc[:, None])
    off = rows * n
    g = csr_matrix((-w[rows, ks], (off + la[ks], off + lb[ks])), shape=(B * n, B * n))
    t = minimum_spanning_tree(g).tocoo()
    np.add.at(out, t.row // n, -t.data)
    return out


def hunter_tree(conj: Bounds, pairs: Bounds, mem: np.ndarray, sel: np.ndarray, la: np.ndarray,
                lb: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The conjunction of the conjuncts ``mem`` (columns of conj's (B, conjuncts) arrays), given the bounds of
    the disjunctions of failures of its candidate pairs ``sel`` (columns of pairs' arrays; pair k of sel
    joins mem[la[k]] and mem[lb[k]]). Returns p_lo, q_lo and the per-conjunct failure upper bounds (see the
    module docstring for why each is sound)."""
    cp, cq = conj
    pp, pq = pairs
    n = len(mem)
    q_hi = np.clip(1.0 - cp[:, mem], 0.0, 1.0)
    q_lo = np.clip(cq[:, mem], 0.0, 1.0)
    w_lo = np.clip(pq[:, sel], 0.0, 1.0)  # Pr(both fail) >= w_lo
    tree = max_forest_weight(w_lo, la, lb, n)
    s1 = np.sum(q_hi, axis=1)
    u_fail = s1 - tree + (n + 1) * EPS * (s1 + tree)
    u_fail = np.minimum(1.0, np.maximum(u_fail, np.max(q_hi, axis=1)))
    l_fail = union_lower(q_lo, q_hi, np.clip(1.0 - pp[:, sel], 0.0, 1.0), la, lb, u_fail)
    return np.maximum(0.0, 1.0 - u_fail - SLACK), np.maximum(0.0, l_fail - SLACK), q_hi


def union_lower(q_lo: np.ndarray, q_hi: np.ndarray, w_hi: np.ndarray, la: np.ndarray, lb: np.ndarray,
                u_fail: np.ndarray | None = None) -> np.ndarray:
    """A lower bound on Pr(some conjunct fails), per row: the best single failure, the best pair union, and
    Bonferroni / Dawson-Sankoff over the largest failures (pairs not evaluated: min(qhi_i, qhi_j)). The last
    are skipped where they cannot gain more than rounding: the union is already pinned within 1e-12 by
    u_fail (an upper bound on it), or the other failures sum to less than that."""
    B, n = q_lo.shape
    if B > UNION_ROWS:  # bounded memory: (rows, UNION_SUBSET, UNION_SUBSET) tables, a chunk of rows at a time
        return np.concatenate([union_lower(q_lo[i:i + UNION_ROWS], q_hi[i:i + UNION_ROWS], w_hi[i:i + UNION_ROWS],
                                           la, lb, None if u_fail is None else u_fail[i:i + UNION_ROWS])
                               for i in range(0, B, UNION_ROWS)])
    best = np.max(q_lo, axis=1)
    if len(la):
        w2 = np.minimum(w_hi, np.minimum(q_hi[:, la], q_hi[:, lb]))
        best = np.maximum(best, np.max(q_lo[:, la] + q_lo[:, lb] - w2, axis=1))
    M = min(n, UNION_SUBSET)
    if M < 3 or not len(la):
        return best  # type: ignore[no-any-return]
    room = np.sum(q_lo, axis=1) - best  # what any subset's first-order sum can add
    if u_fail is not None:
        room = np.minimum(room, u_fail - best)
    if np.all(room <= 1e-12):
        return best  # type: ignore[no-any-return]
    order = np.argsort(-q_lo, axis=1)[:, :M]  # per row, its M largest failures
    r_ = np.arange(B)[:, None]
    ql, qh = q_lo[r_, order], q_hi[r_, order]
    U = np.minimum(qh[:, :, None], qh[:, None, :])  # (B, M, M) upper bounds on the pairs' joint failure
    rank = np.full((B, n), M, dtype=np.int64)
    rank[r_, order] = np.arange(M)
    ra, rb = rank[:, la], rank[:, lb]
    rows, ks = np.nonzero((ra < M) & (rb < M))
    if len(rows):
        x, y = ra[rows, ks], rb[rows, ks]
        v = np.minimum(U[rows, x, y], w_hi[rows, ks])
        U[rows, x, y] = v
        U[rows, y, x] = v
    # greedy Bonferroni: take the next largest failure when it adds more than its overlaps with those taken
    s1, s2 = _greedy(ql, U)
    best = np.maximum(best, _dawson_sankoff(s1, s2, M))
    # Dawson-Sankoff over every prefix of the largest failures
    C = np.cumsum(np.cumsum(U, axis=1), axis=2)
    diag = np.diagonal(U, axis1=1, axis2=2)
    s2p = 0.5 * (np.diagonal(C, axis1=1, axis2=2) - np.cumsum(diag, axis=1))  # pairs within the first m + 1
    best = np.maximum(best, np.max(_dawson_sankoff(np.cumsum(ql, axis=1), s2p, M), axis=1))
    return best  # type: ignore[no-any-return]


def _greedy(ql: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per row: walk the failures in order (largest first) and keep each one whose lower bound exceeds its
    summed overlaps (U) with those kept; returns (sum of the kept q_lo, sum of U over pairs of kept ones)."""
    B, M = ql.shape
    if B == 1:  # one query: plain floats are faster than numpy on 16 numbers
        u, qv = U[0].tolist(), ql[0].tolist()
        over, t1, t2 = list(u[0]), qv[0], 0.0
        for m in range(1, M):
            if qv[m] > over[m]:
                t1 += qv[m]
                t2 += over[m]
                over = [x + y for x, y in zip(over, u[m])]
        return np.array([t1]), np.array([t2])
    acc = U[:, 0, :].copy()
    s1, s2 = ql[:, 0].copy(), np.zeros(B)
    for m in range(1, M):
        take = ql[:, m] > acc[:, m]
        s1 += np.where(take, ql[:, m], 0.0)
        s2 += np.where(take, acc[:, m], 0.0)
        acc += take[:, None] * U[:, m, :]
    return s1, s2


def _dawson_sankoff(s1: np.ndarray, s2: np.ndarray, m: int) -> np.ndarray:
    """max over integers k >= 1 of 2 s1/(k+1) - 2 s2/(k(k+1)) (a lower bound on the union when s1 is a lower
    bound on the singles' sum and s2 an upper bound on the pairs' sum, over m events), less rounding."""
    k = np.clip(np.floor(2.0 * s2 / np.maximum(s1, 1e-300)) + 1.0, 1.0, float(max(m, 1)))
    val = 2.0 * s1 / (k + 1.0) - 2.0 * s2 / (k * (k + 1.0))
    return val - 4.0 * m * m * EPS * (s1 + s2)  # type: ignore[no-any-return]
