"""Independent 2-D Gaussian blocks: a component whose conjuncts each fail on a product of per-block interval
events (Figure 3: fail_t = A_t and B_t, A_t on the other car's x block, B_t on its y block) in, bounds out.

Structure (plan time). The conjuncts are the component's members, each read through negation normal form
(a member that is an AND, such as a negated OR of crashes, gives its children). Every atom is a Gaussian
order comparison. The component's base variables fall into
groups ("blocks"): variables of one MVN draw always share a group, and two groups are joined when an atom
reads both; each group must hold at most two base variables, and there must be at least two groups (one
2-D block alone is the planar/exact methods' case). Each conjunct's failure (its negation in negation
normal form) must be a literal or an AND of literals, and the literals of one block must all compare the
same linear form L_{t,b} = sum c_i Z_i (same variables, same coefficient nodes): then the failure of
conjunct t is  F_t = AND_b {L_{t,b} in I_{t,b}}  with I_{t,b} an interval (intersection of half-lines; the
whole line where the conjunct reads nothing of block b). The blocks have disjoint base variables, hence are
independent, so every probability below factorises over blocks.

Level 0 (the lean path). Per block, the block is whitened (xi ~ N(0, I_2), L = c.mu + w.xi with w the
coefficients times the Cholesky factor) and each event becomes  v.xi in [alpha, beta]  with |v| = 1.
- q_t = Pr(F_t) = prod_b (Phi(beta) - Phi(alpha)) exactly (up to the allowances below).
- Steps with q_t <= NEGLIGIBLE are dropped before any pairwise work; their q_t (upper bounds) are added to
  the upper bound on Pr(union of failures), which is sound by the union bound.
- Candidate pairs: per block, the steps sorted by the angle of v (sign-normalised, ties broken by the
  limits), each joined to its next WINDOW neighbours. The order depends on values only, never on how the
  conjuncts are numbered, so a permuted spec gives the same candidate set and bound.
- Pr(F_s and F_t) = prod_b Pr(v_s.xi in I_s, v_t.xi in I_t): a rectangle of a bivariate normal with
  correlation v_s.v_t: four corner terms by Owen's formula (``bvn.owen_lower``), whose Phi terms cancel
  over the four corners, so a rectangle costs eight Owen T values; within ``bvn.NEAR_ONE`` of |r| = 1 the
  corners are ``bvn.bvn_bracket``'s sound ends (low end for + corners, high end for - corners). Lower
  bounds multiply to a lower bound (all factors >= 0), upper bounds likewise, capped by the marginals.
- Hunter's bound Pr(union) <= sum q_t - sum over the edges of any spanning forest of Pr(F_s and F_t): the
  forest is each step's heaviest candidate edge to a step before it in the first block's angle order
  (every step has at most one parent earlier in a fixed order: no cycle).
- Lower bound on Pr(union): the best single q_t, and over a small subset J of steps (spread along the
  first block's angle order) with all their pairs computed, Kounias' bound sum_J q - sum_{pairs of J}
  Pr(F_s F_t) over the greedy subset of J and the Dawson-Sankoff bound 2 S1/(k+1) - 2 S2/(k(k+1)) (every
  k >= 1 is valid; upper bounds of the pairs are used in S2).

Level 1 (``condition_blocks``; two blocks and at least COND_MIN_STEPS kept steps,
else ``levels`` is 1): one block measured exactly per set of steps (Hunter's chain along the set above,
a sign-change cover below: both exact when each point's steps form one run, as Figure 3's x block), the
other conditioned on one direction with cells, cut along its other direction at the steps' ends; its
cell evaluations are COND_WORK / (kept steps), within COND_CELLS (a work count: the answer never depends
on the machine's speed). Shipped T = 300 scene: [0.7253, 0.8096] at level 0, [0.7402, 0.7425] at level 1
(truth 0.7416). A level's rows that level 0 sent to the fallback get (0, 0) (their level-0 answer
stands), and so do rows with fewer kept steps. Tried before and dropped: a product grid of the two
whitened planes (T = 300: upper 0.810 -> 0.787 in 166 ms), cells of one block with Hunter's bound on the
other block's union (lower 0.709), and cells of one direction per block with unions of boxes in the two
free directions (width 2.2e-2 in 338 ms).

Floating point. (1) The program computes each L in doubles: its comparison may differ from the exact one
only where the exact L is within a rounding band of the threshold. As in ``planar``, the standardised
threshold is known to within delta, and the probability mass of the band is at most
gerr = 0.41 gamma (|thr| + |mag| + sum |c_i mu_i|) / sd + 0.5 gamma (gamma = 3e-15, ``Atom.mag`` the
program's deterministic magnitudes), or, where smaller, 2 delta phi(|h| - delta) with delta = dc + gamma |h|
(the band's width times the density's bound on it: a threshold deep in a tail moves no mass). The
program's failure event of step t and the exact one differ only inside the union of the bands of that
step's literals, of mass at most e_t = 1.5 sum of their gerr. So Pr(program's F_t) is within e_t of q_t, Pr(program's F_s and F_t) within e_s + e_t of the exact
pair, and every bound above is applied to the program's events with those widened terms (q_t + e_t and
pairs minus e_s + e_t in Hunter's bound, q_t - e_t and pairs plus e_s + e_t in the lower bounds); a step
whose widened q_t is negligible is dropped as before.
(2) The engine's own evaluation: Phi is trusted to 1e-15 absolute per interval and the corner terms of
the bivariate normal to 1e-15 each (``bvn`` claims about 1e-15), sums of n terms to n ulps: each step
and pair probability carries an absolute allowance (STEP_TOL, PAIR_TOL per block) taken on the pessimistic
side, and ``formula.SLACK`` is subtracted at the end. The correlation of two directions is a rounded dot
product (error <= R_TOL): a rectangle moves with r by at most 4 R_TOL max phi_2 = 4 R_TOL / (2 pi
sqrt(1 - r^2)), added to that pair's allowance (large only for nearly parallel directions, and nothing
where the two unit vectors are the same doubles: the rotated events are then one family). The directions'
own rounding (a few ulps of rotation) and the standardised limits' rounding move each event by less than
the band allowance of (1), and the same computed numbers are used for every term, so the bounds hold for
one perturbed family of events, each within its band (1) of the program's event.
Rows whose values are non-finite, out of range for the scale-free arithmetic (magnitudes outside
[1e-100, 1e100]), or whose blocks are singular go to the built-in bound of the same component (a sub-plan
without this method), so nothing is ever assumed there.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import special

from .. import diagnostics as D
from .bvn import NEAR_ONE, bvn_bracket
from .condition_blocks import exact_block, exact_fail, self_gap
from .covariance import cov_node
from .formula import ORDER_OPS, SLACK, And, AtomRef, Formula, Kind, Not, nnf, tree_size
from .methods import Bounds, Component, Context, PlanBounds
from .plan import Plan

NEGLIGIBLE = 1e-13  # steps whose failure probability is at most this are dropped before pairwise work
MAX_BLOCKS = 4  # independent blocks a component may have
MAX_LITERALS = 8  # literals of one block in one conjunct's failure
MIN_CONJUNCTS = 2
MAX_TREE = 2_000_000  # formula nodes (expanded as a tree) of a component this method looks into
WINDOW = 1  # candidate pairs: each step and its next WINDOW neighbours in each block's angle order
SUBSET = 8  # steps of the lower bound's subset J (all their pairs computed)
GAMMA = 3e-15  # relative rounding of one standardisation (as planar)
BAND_FACTOR = 1.5  # margin on the bands' mass (as planar's factor on its own)
STEP_TOL = 1e-15  # absolute error allowed per interval probability
PAIR_TOL = 4e-15  # absolute error allowed per rectangle probability (four corner terms)
R_TOL = 2e-15  # absolute rounding error of a correlation v_s.v_t (unit vectors, a few ulps each)
COND_MIN_STEPS = 10  # level 1 (conditioning) only for components with at least this many kept steps
COND_WORK = 9_600  # level 1: cell evaluations x kept steps (``condition_blocks.exact_fail``; ~20 ms CPU at T = 300)
COND_CELLS = (8, 256)  # the level's cell evaluations, at least and at most


@dataclass(frozen=True)
class BlockStructure:
    """Index arrays of a blocks component (see the module docstring): n conjuncts, K blocks, L literals."""

    coef: np.ndarray  # (n, K, 2) coefficient nodes (the zero node where absent)
    lo: np.ndarray  # (n, K, L) lower-limit threshold nodes (L > thr) ...
    lo_on: np.ndarray  # (n, K, L) ... and which are real
    hi: np.ndarray  # (n, K, L) upper-limit nodes (L < thr)
    hi_on: np.ndarray  # (n, K, L)
    mag: np.ndarray  # (n, K, 2L) Atom.mag nodes of every literal (lo's then hi's)
    present: np.ndarray  # (n, K) the failure of conjunct t constrains block b
    mean: np.ndarray  # (K, 2) mean nodes
    cov: np.ndarray  # (K, 2, 2) covariance nodes (S[1, 1], S[0, 1] of a 1-D block are replaced at query time)
    dim2: np.ndarray  # (K,) the block has two variables


@dataclass
class _Std:
    """Standardised events of one row: per step and block, v.xi in [a, b] with |v| = 1."""

    a: np.ndarray  # (n, K)
    b: np.ndarray  # (n, K)
    v: np.ndarray  # (n, K, 2)
    P: np.ndarray  # (n, K) interval probabilities
    e: np.ndarray  # (n,) the mass of each step's rounding bands (see the module docstring, (1))
    mag: float  # the largest Atom.mag of the row (for the note)


@dataclass
class BlocksMethod:
    """A component of conjuncts failing on products of interval events in independent blocks."""

    st: BlockStructure
    fallback_of: Callable[[], PlanBounds]  # the same component without this method (built on first use)
    name: str = "blocks"
    levels: int = 1
    row_doubles: int = 0
    _fallback: PlanBounds | None = field(default=None, repr=False)

    def bounds(self, vals: np.ndarray, notes: set[str], level: int) -> Bounds:
        """Lower bounds on Pr(component true) and Pr(component false), one per row of vals."""
        B = vals.shape[0]
        p = np.zeros(B)
        q = np.zeros(B)
        stds, good = _standardise(self.st, vals)
        if level > 0:  # the fallback's rows were answered at level 0 already: (0, 0) here
            for row in range(B):
                s = stds[row]
                if s is not None:
                    p[row], q[row] = _conditioned(s)
            return np.clip(p, 0.0, 1.0), np.clip(q, 0.0, 1.0)
        for row in range(B):
            s = stds[row]
            if s is None:
                continue
            p[row], q[row] = _level0(s)
            if np.max(s.e, initial=0.0) > 1e-9:
                notes.add(D.bound_program_rounding(s.mag))
        bad = np.flatnonzero(~good)
        if len(bad):
            if self._fallback is None:
                self._fallback = self.fallback_of()
            lo, hi, sub_notes = self._fallback(vals[bad])
            notes.update(sub_notes)
            p[bad], q[bad] = lo, 1.0 - hi
        return np.clip(p, 0.0, 1.0), np.clip(q, 0.0, 1.0)


def build(ctx: Context, comp: Component) -> BlocksMethod | None:
    """A BlocksMethod when the component has the block structure of the module docstring, else None."""
    plan = ctx.plan
    if plan.formula_only:
        return None
    tree, dag = tree_size(comp.formula, MAX_TREE)
    if tree > MAX_TREE or tree > 2 * dag:
        return None  # a formula that only expands as a tree (a value read twice per step): not looked into
    conjuncts: list[Formula] = []  # the component's conjuncts, a negated OR (!crash) read through
    for i in comp.members:
        top = nnf(plan.conjuncts[i][0])
        conjuncts.extend(top.children if isinstance(top, And) else (top,))
    if len(conjuncts) < MIN_CONJUNCTS:
        return None
    fails: list[list[tuple[int, bool]]] = []  # per conjunct: (atom, holds below its threshold) of its failure
    for f in conjuncts:
        lits = _failure_literals(plan, f)
        if lits is None:
            return None
        fails.append(lits)
    groups = _groups(plan, {a for lits in fails for a, _ in lits})
    if groups is None:
        return None
    var_group, group_vars = groups
    K = len(group_vars)
    if not 2 <= K <= MAX_BLOCKS:
        return None
    n = len(fails)
    zero = plan.det.zero
    coef = np.full((n, K, 2), zero, dtype=np.int64)
    present = np.zeros((n, K), dtype=bool)
    per: list[list[tuple[list[int], list[int], list[int]]]] = []
    lin_of: dict[tuple[int, int], tuple[tuple[int, int], ...]] = {}
    for t, lits in enumerate(fails):
        row: list[tuple[list[int], list[int], list[int]]] = [([], [], []) for _ in range(K)]
        for a_id, below in lits:
            a = plan.atoms[a_id]
            g = var_group[a.lin[0][0]]
            if lin_of.setdefault((t, g), a.lin) != a.lin:
                return None  # two directions of one block in one failure: not an interval event
            (row[g][1] if below else row[g][0]).append(a.threshold)
            row[g][2].append(a.mag if a.mag >= 0 else zero)
            present[t, g] = True
            for v, c in a.lin:
                coef[t, g, group_vars[g].index(v)] = c
        if any(len(r[0]) > MAX_LITERALS or len(r[1]) > MAX_LITERALS for r in row):
            return None
        per.append(row)
    if not np.any(present.sum(axis=1) >= 2):
        return None  # no conjunct links two blocks: the component would have split
    L = max(1, max(max(len(r[0]), len(r[1])) for row in per for r in row))
    lo = np.full((n, K, L), zero, dtype=np.int64)
    hi = np.full((n, K, L), zero, dtype=np.int64)
    lo_on = np.zeros((n, K, L), dtype=bool)
    hi_on = np.zeros((n, K, L), dtype=bool)
    mag = np.full((n, K, 2 * L), zero, dtype=np.int64)
    for t, row in enumerate(per):
        for g, (los, his, mags) in enumerate(row):
            lo[t, g, :len(los)], lo_on[t, g, :len(los)] = los, True
            hi[t, g, :len(his)], hi_on[t, g, :len(his)] = his, True
            mag[t, g, :len(mags)] = mags
    mean = np.full((K, 2), zero, dtype=np.int64)
    cov = np.full((K, 2, 2), zero, dtype=np.int64)
    dim2 = np.array([len(vs) == 2 for vs in group_vars])
    for g, vs in enumerate(group_vars):
        for j, v in enumerate(vs):
            mean[g, j] = plan.bases[v].mean
            for k, w in enumerate(vs):
                cov[g, j, k] = cov_node(plan, v, w)
    st = BlockStructure(coef, lo, lo_on, hi, hi_on, mag, present, mean, cov, dim2)

    def fallback() -> PlanBounds:
        conj = [(plan.conjuncts[i][0], plan.conjuncts[i][1]) for i in comp.members]
        sub = replace(plan, formula=And(tuple(f for f, _ in conj)), conjuncts=conj, negated=False,
                      formula_only=True)
        return ctx.plan_bounds(sub)

    levels = 2 if K == 2 and n >= COND_MIN_STEPS else 1
    return BlocksMethod(st, fallback, levels=levels, row_doubles=40 * n * K)


def _failure_literals(plan: Plan, f: Formula) -> list[tuple[int, bool]] | None:
    """The failure of a conjunct as a list of Gaussian order literals (atom, holds below), or None."""
    g = nnf(Not(f))
    kids = g.children if isinstance(g, And) else (g,)
    out = []
    for k in kids:
        neg = isinstance(k, Not)
        if neg:
            k = k.child  # type: ignore[union-attr]
        if not isinstance(k, AtomRef):
            return None
        a = plan.atoms[k.id]
        if a.kind != Kind.GAUSS or a.op not in ORDER_OPS or not a.lin:
            return None
        out.append((k.id, (a.op in ("lt", "le")) != neg))
    return out


def _groups(plan: Plan, atom_ids: set[int]) -> tuple[dict[int, int], list[list[int]]] | None:
    """Base variables grouped (MVN blocks together, joined by atoms), each group of at most two variables."""
    parent: dict[int, int] = {}

    def find(x: int) -> int:
        while parent.setdefault(x, x) != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    used: set[int] = set()
    for a_id in atom_ids:
        a = plan.atoms[a_id]
        if -1 in a.draws:
            return None
        blocks = [plan.bases[v].block for v, _ in a.lin]
        used.update(v for v, _ in a.lin)
        for b in blocks[1:]:
            parent[find(b)] = find(blocks[0])
    by_root: dict[int, list[int]] = {}
    for v in sorted(used):
        if plan.bases[v].family != "gaussian":
            return None
        by_root.setdefault(find(plan.bases[v].block), []).append(v)
    group_vars = list(by_root.values())
    if any(len(vs) > 2 for vs in group_vars):
        return None
    # an MVN block's unused components do not matter (the events read only the used ones), but two groups
    # must not share a block: guaranteed, a block is one root
    var_group = {v: g for g, vs in enumerate(group_vars) for v in vs}
    return var_group, group_vars


def _standardise(st: BlockStructure, vals: np.ndarray) -> tuple[list[_Std | None], np.ndarray]:
    """Per row, the standardised events (None where the row goes to the fallback), and the good mask."""
    B = vals.shape[0]
    with np.errstate(all="ignore"):
        c = vals[:, st.coef]  # (B, n, K, 2)
        mu = vals[:, st.mean]  # (B, K, 2)
        S = vals[:, st.cov]  # (B, K, 2, 2)
        lo = np.where(st.lo_on, vals[:, st.lo], -np.inf)  # (B, n, K, L)
        hi = np.where(st.hi_on, vals[:, st.hi], np.inf)
        mag = vals[:, st.mag]
        raw = np.concatenate([c.reshape(B, -1), mu.reshape(B, -1), S.reshape(B, -1),
                              np.where(st.lo_on, lo, 0.0).reshape(B, -1), np.where(st.hi_on, hi, 0.0).reshape(B, -1)],
                             axis=1)
        ab = np.abs(raw)
        good = np.all((ab < 1e100) & ((ab > 1e-100) | (ab == 0)), axis=1)  # finite, moderate: plain arithmetic
        good &= np.all(np.abs(mag.reshape(B, -1)) < 1e100, axis=1)  # (mag is only added: any small one works)
        s0 = np.sqrt(S[:, :, 0, 0])
        s1 = np.where(st.dim2, np.sqrt(S[:, :, 1, 1]), 1.0)
        good &= np.all((S[:, :, 0, 0] > 0) & np.where(st.dim2, S[:, :, 1, 1] > 0, True), axis=1)
        rho = np.where(st.dim2, S[:, :, 0, 1] / (s0 * s1), 0.0)
        good &= np.all(np.abs(rho) < 1.0 - 1e-6, axis=1)  # nearer 1, sqrt(1 - rho^2) loses digits
        rho = np.where(good[:, None], rho, 0.0)
        u0, u1 = c[..., 0] * s0[:, None, :], c[..., 1] * s1[:, None, :]  # (B, n, K)
        w0, w1 = u0 + rho[:, None, :] * u1, np.sqrt(1.0 - rho * rho)[:, None, :] * u1
        sd = np.hypot(w0, w1)
        good &= np.all((sd > 0) | ~st.present, axis=(1, 2))
        sd = np.where(st.present & (sd > 0), sd, 1.0)
        v = np.stack([np.where(st.present, w0 / sd, 1.0), np.where(st.present, w1 / sd, 0.0)], axis=-1)
        m = c[..., 0] * mu[:, None, :, 0] + c[..., 1] * mu[:, None, :, 1]  # (B, n, K)
        m = np.where(st.present, m, 0.0)
        a = (np.max(lo, axis=3) - m) / sd
        b = (np.min(hi, axis=3) - m) / sd
        a = np.where(st.present, a, -np.inf)
        b = np.where(st.present, b, np.inf)
        empty = a >= b  # an empty interval (also the exact case of equal limits): probability 0
        a, b = np.where(empty, 0.0, a), np.where(empty, 0.0, b)
        # the program's rounding band per literal (see the module docstring, (1))
        cm = np.abs(c[..., 0] * mu[:, None, :, 0]) + np.abs(c[..., 1] * mu[:, None, :, 1])
        thr = np.concatenate([np.where(st.lo_on, np.abs(lo), 0.0), np.where(st.hi_on, np.abs(hi), 0.0)], axis=3)
        on = np.concatenate([st.lo_on, st.hi_on], axis=2)
        dc = GAMMA * (thr + np.abs(mag) + cm[..., None]) / sd[..., None]
        ge = 0.41 * dc + 0.5 * GAMMA
        # a band deep in a tail holds almost no mass: at most 2 delta phi(|h| - delta), delta = dc + gamma |h|
        lim = np.concatenate([np.where(st.lo_on, lo, 0.0), np.where(st.hi_on, hi, 0.0)], axis=3)
        h = np.abs((lim - m[..., None]) / sd[..., None])
        delta = dc + GAMMA * h
        tight = 2.0 * delta * np.exp(-0.5 * np.maximum(h - delta, 0.0) ** 2) * 0.3989422804014327
        ge = np.where(np.isfinite(tight), np.minimum(ge, tight), ge)
        e = BAND_FACTOR * np.sum(np.where(on, ge, 0.0), axis=(2, 3))  # (B, n): each step's bands
        good &= np.all(np.isfinite(e), axis=1) & ~np.any(np.isnan(a) | np.isnan(b), axis=(1, 2))
        P = _interval(a, b)
        magmax = np.max(np.abs(np.where(on, mag, 0.0)).reshape(B, -1), axis=1, initial=0.0)
    out: list[_Std | None] = [(_Std(a[r], b[r], v[r], P[r], e[r], float(magmax[r])) if good[r] else None)
                              for r in range(B)]
    return out, good


def _interval(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Phi(b) - Phi(a), computed in the tail where it is small (a > 0: Phi(-a) - Phi(-b))."""
    upper = a > 0
    return np.maximum(np.where(upper, special.ndtr(-a) - special.ndtr(-b), special.ndtr(b) - special.ndtr(a)), 0.0)


def _canon(v: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The same events with v's sign normalised (v0 > 0, or v0 = 0 and v1 >= 0): v.xi in [a, b] is
    -v.xi in [-b, -a]."""
    flip = (v[..., 0] < 0) | ((v[..., 0] == 0) & (v[..., 1] < 0))
    return np.where(flip[..., None], -v, v), np.where(flip, -b, a), np.where(flip, -a, b)


def _order(s: _Std, keep: np.ndarray, g: int) -> np.ndarray:
    """The kept steps sorted by the angle of their (sign-normalised) direction in block g, ties by limits."""
    v, a, b = _canon(s.v[keep, g], s.a[keep, g], s.b[keep, g])
    ang = np.arctan2(v[:, 1], v[:, 0])
    return keep[np.lexsort((b, a, ang))]  # type: ignore[no-any-return]


def _owen_part(h: np.ndarray, k: np.ndarray, r: np.ndarray) -> np.ndarray:
    """-(T(h, a_h) + T(k, a_k) + beta): ``bvn.owen_lower`` without its Phi(h)/2 + Phi(k)/2 terms (they cancel
    in a rectangle's four corners), for |r| < 1 and finite h, k."""
    h = h + 0.0
    k = k + 0.0
    pos = r >= 0
    m = np.where(pos, 1.0 - r, 1.0 + r)
    s = np.sqrt(m * (2.0 - m))
    both = (h == 0) & (k == 0)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        ah = np.where(pos, (k - h) / h + m, (k + h) / h - m) / s
        ak = np.where(pos, (h - k) / k + m, (h + k) / k - m) / s
        diag = (1.0 - r) / s
        ah, ak = np.where(both, diag, ah), np.where(both, diag, ak)
    opposite = ((h < 0) & (k > 0)) | ((h > 0) & (k < 0))
    beta = np.where(opposite | (((h == 0) | (k == 0)) & (h + k < 0)), 0.5, 0.0)
    return -special.owens_t(np.concatenate([h, k]), np.concatenate([ah, ak])).reshape(2, -1).sum(axis=0) - beta


_SIGN = np.array([1.0, -1.0, -1.0, 1.0])[:, None]


def _rect(s: _Std, i: np.ndarray, j: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds on Pr(F_i and F_j) = prod over blocks of the rectangle probabilities
    Pr(v_i.xi in [a_i, b_i], v_j.xi in [a_j, b_j]): four corners of the bivariate normal with r = v_i.v_j
    (limits clipped to +-40, which moves each by less than 1e-300). For |r| < 1 - bvn.NEAR_ONE the
    corners are Owen's formula (error about 1e-16 per T); nearer +-1, ``bvn_bracket``'s sound ends.
    All blocks and pairs in one vectorised pass."""
    n = len(i) * s.a.shape[1]
    ai, bi = np.clip(s.a[i], -40.0, 40.0).ravel(), np.clip(s.b[i], -40.0, 40.0).ravel()  # (pairs * K,)
    aj, bj = np.clip(s.a[j], -40.0, 40.0).ravel(), np.clip(s.b[j], -40.0, 40.0).ravel()
    vi, vj = s.v[i].reshape(-1, 2), s.v[j].reshape(-1, 2)
    r = np.clip(vi[:, 0] * vj[:, 0] + vi[:, 1] * vj[:, 1], -1.0, 1.0)
    x = np.concatenate([bi, ai, bi, ai])
    y = np.concatenate([bj, bj, aj, aj])
    rr = np.concatenate([r, r, r, r])
    if not np.any(np.abs(r) > 1.0 - NEAR_ONE):
        rl = np.sum(_SIGN * _owen_part(x, y, rr).reshape(4, n), axis=0)
        rh = rl
    else:
        cl, ch = bvn_bracket(x, y, rr)
        cl, ch = cl.reshape(4, n), ch.reshape(4, n)
        rl = np.sum(np.where(_SIGN > 0, cl, -ch), axis=0)
        rh = np.sum(np.where(_SIGN > 0, ch, -cl), axis=0)
    cap = np.minimum(s.P[i], s.P[j]).ravel() + STEP_TOL
    # r is a rounded dot product (|error| <= R_TOL); each corner moves by at most R_TOL phi_2 <=
    # R_TOL / (2 pi sqrt(1 - r^2)) with it (none where the two directions are the same doubles)
    same = np.all(vi == vj, axis=1)
    with np.errstate(divide="ignore"):
        tol = PAIR_TOL + np.where(same, 0.0, 4.0 * R_TOL / (2.0 * np.pi * np.sqrt(np.maximum(1.0 - r * r, 0.0))))
    lo = np.clip(rl - tol, 0.0, 1.0).reshape(len(i), -1)
    hi = np.clip(np.minimum(rh + tol, cap), 0.0, 1.0).reshape(len(i), -1)
    return np.prod(lo, axis=1), np.prod(hi, axis=1)


def _level0(s: _Std) -> tuple[float, float]:
    """(p_lo, q_lo) of one row at level 0 (see the module docstring)."""
    n, K = s.a.shape
    # bounds on the program's own failure probabilities: the exact events' widened by their bands
    q_lo = np.maximum(np.prod(np.maximum(s.P - STEP_TOL, 0.0), axis=1) - s.e, 0.0)
    q_hi = np.minimum(np.prod(np.minimum(s.P + STEP_TOL, 1.0), axis=1) + s.e, 1.0)
    kept = q_hi > NEGLIGIBLE
    keep = np.flatnonzero(kept)
    dropped = float(np.sum(q_hi[~kept]))
    u_fail = float(np.sum(q_hi[keep])) * (1 + n * 2.0**-52) + dropped
    l_fail = float(np.max(q_lo)) if n else 0.0
    m = len(keep)
    if m >= 2:
        orders = [_order(s, keep, g) for g in range(K)]
        pos = np.empty(n, dtype=np.int64)
        pos[orders[0]] = np.arange(m)
        ii = np.concatenate([o[:-d] for o in orders for d in range(1, WINDOW + 1) if d < m])
        jj = np.concatenate([o[d:] for o in orders for d in range(1, WINDOW + 1) if d < m])
        key = np.unique(np.minimum(ii, jj) * n + np.maximum(ii, jj))
        ii, jj = key // n, key % n
        # the subset J: SUBSET steps spread along the first order (the largest q_t among them included)
        spread = orders[0][np.linspace(0, m - 1, min(SUBSET, m)).round().astype(np.int64)].tolist()
        J = np.array(sorted(set(spread) | {int(keep[np.argmax(q_lo[keep])])}), dtype=np.int64)
        ja, jb = np.triu_indices(len(J), 1)
        ia, ib = np.concatenate([ii, J[ja]]), np.concatenate([jj, J[jb]])
        plo, phi = _rect(s, ia, ib)
        plo = np.maximum(plo - s.e[ia] - s.e[ib], 0.0)  # the program's pairs: F_s F_t minus both bands ...
        phi = np.minimum(phi + s.e[ia] + s.e[ib], 1.0)  # ... or plus them
        child = np.where(pos[ii] > pos[jj], ii, jj)  # the later step in the first block's order
        best = np.zeros(n)
        np.maximum.at(best, child, plo[:len(ii)])
        u_fail = max(float(np.max(q_hi)), u_fail - float(np.sum(best)) * (1 - m * 2.0**-52))
        if len(J) >= 2:
            l_fail = max(l_fail, _subset_lower(J, ja, jb, phi[len(ii):], q_lo))
    return max(0.0, 1.0 - min(1.0, u_fail) - SLACK), max(0.0, l_fail - SLACK)


def _conditioned(s: _Std) -> tuple[float, float]:
    """(p_lo, q_lo) of one row by conditioning (``condition_blocks.exact_fail``); (0, 0) for a short window.
    The block measured exactly is the one whose own union is nearer its chain value (``self_gap``); the
    cell evaluations are set by the work count COND_WORK (never by time)."""
    q_hi = np.minimum(np.prod(np.minimum(s.P + STEP_TOL, 1.0), axis=1) + s.e, 1.0)
    keep = np.flatnonzero(q_hi > NEGLIGIBLE)
    if len(keep) < COND_MIN_STEPS or s.a.shape[1] != 2:
        return 0.0, 0.0  # (0, 0): the level adds nothing, the level-0 bound stands
    cells = int(np.clip(COND_WORK // len(keep), *COND_CELLS))
    orders = [_order(s, keep, g) for g in range(2)]
    exs = [exact_block(s.v[o, g], s.a[o, g], s.b[o, g]) for g, o in enumerate(orders)]
    g = int(self_gap(exs[1]) < self_gap(exs[0]))
    lo, hi = exact_fail(exs[g], s.v, s.a, s.b, q_hi, s.e, orders[g], g, cells)
    return max(0.0, 1.0 - hi - SLACK), max(0.0, lo - SLACK)


def _subset_lower(J: np.ndarray, a: np.ndarray, b: np.ndarray, phi: np.ndarray, q_lo: np.ndarray) -> float:
    """A lower bound on Pr(union of F_t, t in J) from upper bounds phi on its pairs (a, b): Kounias over a
    greedy sub-subset and Dawson-Sankoff."""
    k = len(J)
    M = np.zeros((k, k))
    M[a, b] = phi
    M += M.T
    q = q_lo[J]
    rows, ql = M.tolist(), q.tolist()
    # Kounias: add steps in decreasing q while each adds more than its overlap with those chosen
    chosen: list[int] = []
    total = 0.0
    for i in sorted(range(k), key=lambda x: -ql[x]):
        row = rows[i]
        gain = ql[i] - sum(row[c] for c in chosen)
        if gain > 0:
            chosen.append(i)
            total += gain
    S1, S2 = float(np.sum(q)), float(np.sum(phi))
    best = total
    if S1 > 0:
        kk = 1 + int(np.floor(2 * S2 / S1))
        for kx in (kk, kk + 1):
            best = max(best, 2 * S1 / (kx + 1) - 2 * S2 / (kx * (kx + 1)))
    return best * (1 - 4 * k * k * 2.0**-52)
