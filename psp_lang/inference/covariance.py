"""Where the covariances sit: a plan's base variables in, index arrays into the value table out.

Only pairs of variables in one block (one MVN, or one scalar Gaussian with itself) can have a nonzero
covariance; every other pair reads the table's zero slot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .plan import Plan

MAX_COV_ENTRIES = 4_000_000  # covariance entries one template may gather; beyond, Frechet on the marginals


class TooLarge(Exception):
    """More covariance entries than MAX_COV_ENTRIES would be needed (args: how many, the limit)."""


def cov_node(plan: Plan, v1: int, v2: int) -> int:
    """The det node holding Cov(v1, v2) of two Gaussian base variables (the zero node across blocks)."""
    b1, b2 = plan.bases[v1], plan.bases[v2]
    if b1.block != b2.block:
        return plan.det.zero
    if b1.id == b2.id and len(b1.args) == 1:
        return b1.args[0]  # a scalar Gaussian's variance
    k, j1 = b1.args
    _, j2 = b2.args
    mvn = plan.ir.nodes[b1.draw]
    return mvn.args[k + j1 * k + j2]


@dataclass(frozen=True)
class CovTables:
    """Per base variable (index len(bases): a padding variable with no mass, in no block): its block, its
    mean node, and where its covariance entries sit: Cov(a, b) in one block = flat[start[a] + loc[a] * dim[a]
    + loc[b]]."""

    blk: np.ndarray
    start: np.ndarray
    loc: np.ndarray
    dim: np.ndarray
    mean: np.ndarray
    flat: np.ndarray
    zero: int  # the value table's zero slot

    @staticmethod
    def of(plan: Plan) -> CovTables:
        """The tables of a plan's base variables."""
        nb = len(plan.bases)
        blk = np.arange(nb + 1, dtype=np.int64)
        blk[nb] = -1
        start = np.zeros(nb + 1, dtype=np.int64)
        loc = np.zeros(nb + 1, dtype=np.int64)
        dim = np.ones(nb + 1, dtype=np.int64)
        mean = np.full(nb + 1, plan.det.zero, dtype=np.int64)
        flat: list[int] = []
        seen: dict[int, int] = {}
        for b in plan.bases:
            blk[b.id] = b.block
            mean[b.id] = b.mean
            if b.family != "gaussian":
                start[b.id] = len(flat)
                flat.append(plan.det.zero)
            elif len(b.args) == 1:  # a scalar Gaussian: its variance
                start[b.id] = len(flat)
                flat.append(b.args[0])
            else:
                k, j = b.args
                if b.draw not in seen:
                    seen[b.draw] = len(flat)
                    flat.extend(plan.ir.nodes[b.draw].args[k:k + k * k])
                start[b.id], loc[b.id], dim[b.id] = seen[b.draw], j, k
        start[nb] = len(flat)
        return CovTables(blk, start, loc, dim, mean, np.array(flat + [plan.det.zero], dtype=np.int64), plan.det.zero)

    @property
    def padding(self) -> int:
        """The index of the padding variable."""
        return len(self.blk) - 1

    def var_nodes(self, v: np.ndarray) -> np.ndarray:
        """The variance node of each base variable in an index array."""
        return self.flat[self.start[v] + self.loc[v] * (self.dim[v] + 1)]  # type: ignore[no-any-return]


def block_pairs(tb: CovTables, v1: np.ndarray, v2: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The covariance entries that can be nonzero between the terms of two directions, row by row:
    index arrays (n, P) of the term in v1, the term in v2 and the covariance node, padded with the
    zero node. Only pairs in one block (one MVN, or one scalar variable with itself) are listed, so a
    sum of T independent draws costs T entries, not T^2. The work is counted before it is done."""
    n, k1 = v1.shape
    k2 = v2.shape[1]
    nb = len(tb.blk)
    b1, b2 = tb.blk[v1].ravel(), tb.blk[v2].ravel()
    key1 = np.where(b1 < 0, -2, np.repeat(np.arange(n, dtype=np.int64), k1) * nb + b1)  # padding matches nothing
    key2 = np.where(b2 < 0, -3, np.repeat(np.arange(n, dtype=np.int64), k2) * nb + b2)
    o2 = np.argsort(key2, kind="stable")
    s2 = key2[o2]
    lo = np.searchsorted(s2, key1, "left")
    cnt = np.searchsorted(s2, key1, "right") - lo
    total = int(cnt.sum())
    if total > MAX_COV_ENTRIES:
        raise TooLarge(total, MAX_COV_ENTRIES)
    e1 = np.repeat(np.arange(n * k1, dtype=np.int64), cnt)
    first = np.cumsum(cnt) - cnt
    e2 = o2[np.repeat(lo, cnt) + (np.arange(total, dtype=np.int64) - np.repeat(first, cnt))]
    row = e1 // max(k1, 1)
    per_row = np.bincount(row, minlength=n)
    P = int(per_row.max()) if n and total else 0
    col = np.arange(total, dtype=np.int64) - (np.cumsum(per_row) - per_row)[row]
    ii = np.zeros((n, P), dtype=np.int64)
    jj = np.zeros((n, P), dtype=np.int64)
    cc = np.full((n, P), tb.zero, dtype=np.int64)
    va, vb = v1.ravel()[e1], v2.ravel()[e2]
    ii[row, col] = e1 % max(k1, 1)
    jj[row, col] = e2 % max(k2, 1)
    cc[row, col] = tb.flat[tb.start[va] + tb.loc[va] * tb.dim[va] + tb.loc[vb]]
    return ii, jj, cc
