"""Combining bounds of parts: (p_lo, q_lo) of the parts in, (p_lo, q_lo) of their and/or out.

Independent parts multiply; dependent parts get the Frechet bounds; a conjunction of dependent conjuncts
along a chain gets Hunter's second-order bound from the pairs of consecutive conjuncts.
"""

from __future__ import annotations

import numpy as np

from .formula import SLACK

Bounds = tuple[np.ndarray, np.ndarray]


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


def hunter_chain(conj: Bounds, pairs: Bounds, mem: np.ndarray, sel: np.ndarray, pair_a: np.ndarray,
                 pair_b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The conjunction of the conjuncts ``mem`` (columns of conj's (B, conjuncts) arrays), given the bounds of
    the disjunctions of failures of its consecutive pairs ``sel`` (columns of pairs' arrays; pair k joins
    conjuncts pair_a[k] and pair_b[k]). Returns p_lo, q_lo and the per-conjunct failure upper bounds."""
    cp, cq = conj
    pp, pq = pairs
    q_hi = 1.0 - cp[:, mem]
    # Hunter: Pr(union of failures) <= sum q_i - sum over the chain of Pr(both fail)
    u_fail = np.sum(q_hi, axis=1) - np.sum(pq[:, sel], axis=1)
    u_fail = np.minimum(1.0, np.maximum(u_fail, np.max(q_hi, axis=1)))
    # lower bounds on the union: any single failure, any pair's union
    l_fail = np.max(cq[:, mem], axis=1)
    if len(sel):
        a, b = pair_a[sel], pair_b[sel]
        l_fail = np.maximum(l_fail, np.max(cq[:, a] + cq[:, b] - (1.0 - pp[:, sel]), axis=1))
    return np.maximum(0.0, 1.0 - u_fail - SLACK), np.maximum(0.0, l_fail - SLACK), q_hi
