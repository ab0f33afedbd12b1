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
  limits; the key is the angle's tangent v1 / v0, increasing on (-pi/2, pi/2]), each joined to its next
  WINDOW neighbours (one order when the blocks' orders agree). The order depends on values only, never on
  how the conjuncts are numbered, so a permuted spec gives the same candidate set and bound.
- Pr(F_s and F_t) = prod_b Pr(v_s.xi in I_s, v_t.xi in I_t): a rectangle of a bivariate normal with
  correlation r = v_s.v_t (r < 0: v_t -> -v_t and I_t -> -I_t, the same event, correlation -r >= 0), the
  signed sum of four corners L(h, k) = Pr(X < h, Y < k), each written as Phi(h)/2 + Phi(k)/2 + O(h, k)
  (the Phi halves cancel over the four corners). A corner is "cheap" when its limits are far apart in
  the conditional sd: with h <= k and s = sqrt(1 - r^2), d = (k - r h) / s >= GAP. Then, writing
  Y = r X + s Z (Z independent of X),  0 <= Phi(h) - L = Pr(X < h, Y >= k) = E[1{X < h} Phi(-(k - r X)/s)]
  <= Phi(h) Phi(-d)  (for X < h and r >= 0, k - r X >= k - r h), so L = Phi(min(h, k)) to within
  Phi(-GAP) (and exactly at r = 1): O = -|Phi(h) - Phi(k)| / 2 to within EPS_GAP, no Owen T at all.
  In Figure 3 about 90% of the corners are cheap: consecutive steps' strips are nearly parallel, and
  only the near-diagonal corners (h close to k) need Owen's formula (``bvn.owen_lower``: two T values).
  Within ``bvn.NEAR_ONE`` of r = 1 the low ends are taken at r = 1 - NEAR_ONE - R_ERR and the high ends
  at r = 1 (L is increasing in r, Slepian), as ``bvn.bvn_bracket`` does; the cheap test is made at that
  low r, and Phi(min) is exact at r = 1. Directions that are the same doubles (or exact negatives) give
  one family of events: r = 1 exactly, every corner cheap. Lower bounds multiply to a lower bound (all
  factors >= 0), upper bounds likewise, capped by the marginals.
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
where the two unit vectors are the same doubles: the rotated events are then one family). The cheap test
is made on computed numbers: k - r h = (k - h) + (1 - r) h with 1 - r exact (Sterbenz, r >= 1/2) has an
absolute error below 3 eps (|k - h| + |m h|) + eps |k - r h| <= 1.1e-13 for limits clipped to +-CLIP, and
s >= 3e-5 outside the near-one zone (and at its low r), so the true d exceeds GAP - 1e-8 whenever the
computed test passes: each cheap corner is within Phi(-(GAP - 1e-8)) = 1.13e-19 <= EPS_GAP of Phi(min),
taken on the pessimistic side (2 EPS_GAP per rectangle, the two corners of each sign); the cheap value's
own rounding (two Phi values to 1e-16 absolute, their difference) is inside PAIR_TOL's 1e-15 per corner.
The directions'
own rounding (a few ulps of rotation) and the standardised limits' rounding move each event by less than
the band allowance of (1), and the same computed numbers are used for every term, so the bounds hold for
one perturbed family of events, each within its band (1) of the program's event.
Rows whose values are non-finite, out of range for the scale-free arithmetic (magnitudes outside
[1e-100, 1e100]), or whose blocks are singular go to the built-in bound of the same component (a sub-plan
without this method), so nothing is ever assumed there.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import special

from .. import diagnostics as D
from .bvn import NEAR_ONE, R_ERR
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
GAP = 9.0  # a corner whose limits are GAP conditional sds apart is Phi(min) to within EPS_GAP
EPS_GAP = 2e-19  # >= Phi(-(GAP - 1e-8)) = 1.13e-19 (the computed gap's error, see the module docstring)
CLIP = 40.0  # limits beyond +-CLIP are clipped for the corners (moves each by less than 1e-300)
R_NEAR = 1.0 - NEAR_ONE - R_ERR  # within NEAR_ONE of r = 1, the corners' low ends are taken at this r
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


@dataclass(frozen=True)
class _Layout:
    """Plan-time layout of the query path: one gather of every node the events read (coefficients, means,
    covariances, limits, magnitudes), where its parts end, and which general cases the structure has at all
    (the common case, one interval per step and block in 2-D blocks read by every step, skips their passes).
    Block-major planes: every per-step quantity is a contiguous (K, n) plane, so the passes and the sums and
    products over blocks run on contiguous arrays."""

    idx: np.ndarray  # node ids: coef (2 K n), mean (2 K), cov (4 K), limits (2L K n: lo's, hi's), mag (2L K n)
    cuts: tuple[int, int, int, int]  # ends of the coef, mean, cov and limit parts of idx
    n: int
    K: int
    L: int
    on: np.ndarray  # (2L, K, n) which limits are real (lo's, then hi's)
    present: np.ndarray  # (K, n)
    dim2: np.ndarray  # (K, 1)
    simple: bool  # L = 1 and every limit real: each step's event in each block is one interval [lo, hi]
    all_on: bool
    all_present: bool
    all_dim2: bool


def _layout(st: BlockStructure) -> _Layout:
    """The query path's layout of a structure (built once per input shape)."""
    n, K, L = st.lo.shape
    lim = np.concatenate([st.lo, st.hi], axis=2).transpose(2, 1, 0)  # (2L, K, n)
    idx = np.concatenate([st.coef.transpose(2, 1, 0).ravel(), st.mean.T.ravel(), st.cov.reshape(K, 4).T.ravel(),
                          lim.ravel(), st.mag.transpose(2, 1, 0).ravel()])
    c1 = 2 * n * K
    c2 = c1 + 2 * K
    c3 = c2 + 4 * K
    c4 = c3 + 2 * L * n * K
    on = np.ascontiguousarray(np.concatenate([st.lo_on, st.hi_on], axis=2).transpose(2, 1, 0))
    all_on = bool(on.all())
    return _Layout(idx.astype(np.intp), (c1, c2, c3, c4), n, K, L, on, np.ascontiguousarray(st.present.T),
                   st.dim2[:, None], all_on and L == 1, all_on, bool(st.present.all()), bool(st.dim2.all()))


@dataclass
class _Rows:
    """Standardised events of every row of a query (see ``_standardise``): per row, block b and step t,
    v.xi in [a, b] with |v| = 1."""

    W: np.ndarray  # (B, 7, K, n): F(a), F(b) (F = Phi), a, b clipped to +-CLIP, v0, v1, P = Phi(b) - Phi(a)
    e: np.ndarray  # (B, n) the mass of each step's rounding bands (see the module docstring, (1))
    q_lo: np.ndarray  # (B, n) bounds on the program's failure probability of each step
    q_hi: np.ndarray  # (B, n)
    ang: np.ndarray  # (B, K, n) the angle order's key (see ``_orders``)
    ab: np.ndarray  # (B, 2, K, n) the standardised limits a, b (unclipped; ties of the angle order)


@dataclass
class BlocksMethod:
    """A component of conjuncts failing on products of interval events in independent blocks."""

    st: BlockStructure
    fallback_of: Callable[[], PlanBounds]  # the same component without this method (built on first use)
    name: str = "blocks"
    levels: int = 1
    refine_growth: float = 60.0  # the conditioning level costs up to ~60x level 0 (the orchestrator's forecast)
    row_doubles: int = 0
    _fallback: PlanBounds | None = field(default=None, repr=False)
    layout: _Layout = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.layout = _layout(self.st)

    def bounds(self, vals: np.ndarray, notes: set[str], level: int) -> Bounds:
        """Lower bounds on Pr(component true) and Pr(component false), one per row of vals."""
        B = vals.shape[0]
        p = np.zeros(B)
        q = np.zeros(B)
        rows, good = _standardise(self.layout, vals)
        if level > 0:  # the fallback's rows were answered at level 0 already: (0, 0) here
            for row in np.flatnonzero(good).tolist():
                p[row], q[row] = _conditioned(rows, row)
            return np.clip(p, 0.0, 1.0), np.clip(q, 0.0, 1.0)
        emax = rows.e.max(axis=1, initial=0.0)
        for row in np.flatnonzero(good).tolist():
            p[row], q[row] = _level0(rows, row)
            if emax[row] > 1e-9:
                notes.add(D.bound_program_rounding(_magmax(self.layout, vals[row])))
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
    per: list[list[tuple[list[int], list[int], list[int], list[int]]]] = []  # lo's, hi's, their mags
    lin_of: dict[tuple[int, int], tuple[tuple[int, int], ...]] = {}
    for t, lits in enumerate(fails):
        row: list[tuple[list[int], list[int], list[int], list[int]]] = [([], [], [], []) for _ in range(K)]
        for a_id, below in lits:
            a = plan.atoms[a_id]
            g = var_group[a.lin[0][0]]
            if lin_of.setdefault((t, g), a.lin) != a.lin:
                return None  # two directions of one block in one failure: not an interval event
            row[g][1 if below else 0].append(a.threshold)
            row[g][3 if below else 2].append(a.mag if a.mag >= 0 else zero)  # next to its own limit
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
        for g, (los, his, mlo, mhi) in enumerate(row):
            lo[t, g, :len(los)], lo_on[t, g, :len(los)] = los, True
            hi[t, g, :len(his)], hi_on[t, g, :len(his)] = his, True
            mag[t, g, :len(mlo)], mag[t, g, L:L + len(mhi)] = mlo, mhi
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


def _standardise(ly: _Layout, vals: np.ndarray) -> tuple[_Rows, np.ndarray]:
    """Every row's standardised events, all rows at once, and the mask of the rows this method answers (the
    others go to the fallback). One gather of the nodes; the passes the layout's general cases need only."""
    B = vals.shape[0]
    n, K, L = ly.n, ly.K, ly.L
    c1, c2, c3, c4 = ly.cuts
    with np.errstate(all="ignore"):
        raw = vals.take(ly.idx, axis=1)  # (vals[:, idx] is not in C order)
        ab = np.abs(raw)
        good = ab.max(axis=1, initial=0.0) < 1e100  # finite (a NaN fails), moderate: plain arithmetic ...
        small = ab[:, :c4].view(np.uint64)  # ... and none in (0, 1e-100] (mag is only added: any small one works)
        good &= ~((small - np.uint64(1)) < _BITS_TINY).any(axis=1)  # (nonnegative doubles order as their bits)
        c = raw[:, :c1].reshape(B, 2, K, n)
        mu = raw[:, c1:c2].reshape(B, 2, K, 1)
        S = raw[:, c2:c3].reshape(B, 4, K, 1)  # S00, S01, S10, S11 (S11, S01 of a 1-D block are not used)
        lim = raw[:, c3:c4].reshape(B, 2 * L, K, n)
        s0 = np.sqrt(S[:, 0])
        if ly.all_dim2:
            s1 = np.sqrt(S[:, 3])
            pd = (S[:, 0] > 0) & (S[:, 3] > 0)
            rho = S[:, 1] / (s0 * s1)
        else:
            s1 = np.where(ly.dim2, np.sqrt(S[:, 3]), 1.0)
            pd = (S[:, 0] > 0) & ((S[:, 3] > 0) | ~ly.dim2)
            rho = np.where(ly.dim2, S[:, 1] / (s0 * s1), 0.0)
        good &= (pd & (np.abs(rho) < 1.0 - 1e-6)).all(axis=(1, 2))  # nearer 1, sqrt(1 - rho^2) loses digits
        c0, c1v = c[:, 0], c[:, 1]
        u1 = c1v * s1
        w0 = c0 * s0 + rho * u1
        w1 = np.sqrt(1.0 - rho * rho) * u1
        sd = np.hypot(w0, w1)
        W = np.empty((B, 7, K, n))
        if ly.all_present:
            good &= (sd > 0).all(axis=(1, 2))
            np.divide(w0, sd, out=W[:, 4])
            np.divide(w1, sd, out=W[:, 5])
        else:
            good &= ((sd > 0) | ~ly.present).all(axis=(1, 2))
            sd = np.where(ly.present & (sd > 0), sd, 1.0)
            W[:, 4] = np.where(ly.present, w0 / sd, 1.0)
            W[:, 5] = np.where(ly.present, w1 / sd, 0.0)
        p0 = c0 * mu[:, 0]
        p1 = c1v * mu[:, 1]
        sdx = sd[:, None]
        z = (lim - (p0 + p1)[:, None]) / sdx  # every standardised limit (B, 2L, K, n)
        if ly.simple:
            emp = z[:, 0] >= z[:, 1]  # an empty interval (also the exact case of equal limits): probability 0
            ab2 = np.where(emp[:, None], 0.0, z) if emp.any() else z
        else:  # (a block a step does not read has no real limit: the whole line)
            a = np.where(ly.on[:L], z[:, :L], -np.inf).max(axis=1)
            b = np.where(ly.on[L:], z[:, L:], np.inf).min(axis=1)
            ab2 = np.where((a >= b)[:, None], 0.0, np.stack([a, b], axis=1))
        # the program's rounding band per literal (see the module docstring, (1)); a band deep in a tail holds
        # almost no mass: at most 2 delta phi(|h| - delta), delta = dc + gamma |h| (|h| - delta clamped at 37:
        # only larger, and no subnormals)
        h = np.abs(z)
        dc = ((ab[:, c3:c4].reshape(B, 2 * L, K, n) + ab[:, c4:].reshape(B, 2 * L, K, n))
              + (np.abs(p0) + np.abs(p1))[:, None]) * (GAMMA / sdx)
        delta = dc + GAMMA * h
        g = np.minimum(np.maximum(h - delta, 0.0), 37.0)  # exp(-g^2 / 2) >= 1e-298
        tight = (BAND_FACTOR * 2.0 * 0.3989422804014327) * delta * np.exp(-0.5 * g * g)
        ge = np.fmin((BAND_FACTOR * 0.41) * dc + (BAND_FACTOR * 0.5 * GAMMA), tight)  # (a non-finite tight: not)
        if not ly.all_on:
            ge = np.where(ly.on, ge, 0.0)
        e = ge.reshape(B, 2 * L * K, n).sum(axis=1)  # (B, n): each step's bands, BAND_FACTOR included
        # Phi(b) - Phi(a), computed in the tail where it is small (a > 0: Phi(-a) - Phi(-b))
        sg = np.where(ab2[:, :1] > 0, -1.0, 1.0)
        Ft = special.ndtr(sg * ab2)
        P = W[:, 6]
        np.maximum(sg[:, 0] * (Ft[:, 1] - Ft[:, 0]), 0.0, out=P)
        W[:, 0:2] = np.where(sg > 0, Ft, 1.0 - Ft)
        np.minimum(np.maximum(ab2, -CLIP), CLIP, out=W[:, 2:4])
        W[:, 2:4] += 0.0  # -0.0 -> 0.0 (see _owen_part)
        # bounds on the program's own failure probabilities: the exact events' widened by their bands
        pl, ph = np.maximum(P - STEP_TOL, 0.0), np.minimum(P + STEP_TOL, 1.0)
        ql, qh = pl[:, 0], ph[:, 0]
        for g_ in range(1, K):
            ql, qh = ql * pl[:, g_], qh * ph[:, g_]
        q_lo = np.maximum(ql - e, 0.0)
        q_hi = np.minimum(qh + e, 1.0)
        good &= np.isfinite(e.sum(axis=1) + q_hi.sum(axis=1))  # bands finite, no NaN limit (e >= 0, q in [0, 1])
        # the angle order's key: the sign-normalised direction's (v0 > 0, or v0 = 0 and v1 > 0) angle in
        # (-pi/2, pi/2], through its tangent v1 / v0 (increasing there; the sign cancels; +inf at v0 = 0)
        v0 = W[:, 4]
        ang = np.where(v0 == 0, np.inf, W[:, 5] / v0)
    return _Rows(W, e, q_lo, q_hi, ang, ab2), good


def _magmax(ly: _Layout, row: np.ndarray) -> float:
    """The largest Atom.mag of one row's literals (for the rounding note)."""
    mag = np.abs(row[ly.idx[ly.cuts[3]:]]).reshape(ly.on.shape)
    return float(np.max(np.where(ly.on, mag, 0.0), initial=0.0))


def _owen_part(h: np.ndarray, k: np.ndarray, m: np.ndarray, s: np.ndarray) -> np.ndarray:
    """-(T(h, a_h) + T(k, a_k) + beta): ``bvn.owen_lower`` without its Phi(h)/2 + Phi(k)/2 terms (they cancel
    in a rectangle's four corners), for finite h <= k (no -0.0: its sign would flip an infinite a) and
    r = 1 - m in [0, 1), s = sqrt(1 - r^2). (With h <= k, ``owen_lower``'s beta = 1/2 exactly when
    h < 0 <= k.)"""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        d = k - h
        ah = (d / h + m) / s  # a_h = (k - r h) / (h s) = ((k - h) / h + (1 - r)) / s
        ak = (m - d / k) / s
    zero = h == 0
    if zero.any():  # h = k = 0 (h <= k): the limit along h = k
        both = zero & (k == 0)
        diag = m / s
        ah, ak = np.where(both, diag, ah), np.where(both, diag, ak)
    beta = np.where((h < 0) & (k >= 0), 0.5, 0.0)
    t = special.owens_t(np.concatenate([h, k]), np.concatenate([ah, ak]))
    n = len(h)
    return -(t[:n] + t[n:]) - beta  # type: ignore[no-any-return]


_TOL_R = 4.0 * R_TOL / (2.0 * np.pi)
_BITS_TINY = np.float64(1e-100).view(np.uint64)  # the bits of 1e-100 (see _standardise)
_TOL0 = PAIR_TOL + 2.0 * EPS_GAP  # a rectangle's allowance: its four corners, and two cheap corners' EPS_GAP


def _rect(W: np.ndarray, i: np.ndarray, j: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds on Pr(F_i and F_j) = prod over blocks of the rectangle probabilities
    Pr(v_i.xi in [a_i, b_i], v_j.xi in [a_j, b_j]) of one row (W: ``_Rows.W`` of the row): four corners of
    the bivariate normal with r = v_i.v_j (r < 0 turned into -r by v_j -> -v_j, exactly), each either
    Phi(min) to within EPS_GAP (its limits GAP conditional sds apart, see the module docstring) or Owen's
    formula (error about 1e-16 per T) at r, or, within ``bvn.NEAR_ONE`` of r = 1, at 1 - NEAR_ONE - R_ERR
    for the low end and Phi(min) (r = 1) for the high end (Slepian: increasing in r). All blocks and pairs
    in one vectorised pass, on contiguous planes."""
    Wi, Wj = W.take(i, axis=2), W.take(j, axis=2)  # (7, K, pairs), C order (W[:, :, i] is not)
    Fj, Lj = Wj[0:2], Wj[2:4]
    r = Wi[4] * Wj[4] + Wi[5] * Wj[5]
    same = (Wi[4] == Wj[4]) & (Wi[5] == Wj[5])
    neg = r < 0
    if neg.any():  # v_j.xi in [a, b] is -v_j.xi in [-b, -a], whose correlation with v_i.xi is -r
        Fj = np.where(neg, 1.0 - Fj[::-1], Fj)
        Lj = np.where(neg, 0.0 - Lj[::-1], Lj)  # (0.0 - x: no -0.0, whose sign would flip an infinite a)
        same |= (Wi[4] == -Wj[4]) & (Wi[5] == -Wj[5])
        r = np.abs(r)
    r = np.minimum(r, 1.0)  # (a dot product of unit vectors: up to a few ulps above 1)
    near = r > 1.0 - NEAR_ONE
    any_near = bool(near.any())
    rl = np.where(near, R_NEAR, r) if any_near else r
    m = 1.0 - rl  # exact (Sterbenz) for r >= 1/2
    s = np.sqrt(m * (2.0 - m))  # sqrt(1 - rl^2), without 1 - rl^2's cancellation
    X, Y = Wi[2:4, None], Lj[None]
    lo, hi = np.minimum(X, Y), np.maximum(X, Y)  # (2, 2, K, pairs): corner (a or b of i, a or b of j)
    cheap = (hi - lo) + m * lo >= GAP * s
    cheap |= same  # one family of events: r = 1 exactly, every corner is Phi(min)
    C = np.empty(lo.shape)  # C order, so that its ravel is a view; the corners less Phi(h)/2 + Phi(k)/2 at r = 1
    np.subtract(Wi[0:2, None], Fj[None], out=C)
    np.abs(C, out=C)
    C *= -0.5
    Chi = C
    idx = np.flatnonzero(~cheap)
    if len(idx):
        pk = idx % m.size
        ow = _owen_part(lo.ravel()[idx], hi.ravel()[idx], m.ravel()[pk], s.ravel()[pk])
        if any_near:  # near r = 1: the high ends stay the r = 1 values
            Chi = C.copy()
            Chi.ravel()[idx] = np.where(near.ravel()[pk], C.ravel()[idx], ow)
        C.ravel()[idx] = ow
    p_lo = (C[0, 0] + C[1, 1]) - (Chi[0, 1] + Chi[1, 0])  # (less 2 EPS_GAP: in tol) ...
    p_hi = (Chi[0, 0] + Chi[1, 1]) - (C[0, 1] + C[1, 0]) if any_near else p_lo  # (plus 2 EPS_GAP)
    cap = np.minimum(Wi[6], Wj[6]) + STEP_TOL  # the marginals
    # r is a rounded dot product (|error| <= R_TOL); each corner moves by at most R_TOL phi_2 <=
    # R_TOL / (2 pi sqrt(1 - r^2)) with it (none where the two directions are the same doubles)
    sr = np.where(near, np.sqrt(np.maximum(1.0 - r * r, 0.0)), s) if any_near else s
    with np.errstate(divide="ignore"):
        tol = np.where(same, _TOL0, _TOL0 + _TOL_R / sr)
    # (the computed p is within 4e-16 of a probability and tol >= PAIR_TOL = 4e-15: p - tol < 1 < p + tol)
    lo_b = np.maximum(p_lo - tol, 0.0)
    hi_b = np.minimum(p_hi + tol, np.minimum(cap, 1.0))
    lo_p, hi_p = lo_b[0], hi_b[0]
    for g in range(1, lo_b.shape[0]):
        lo_p, hi_p = lo_p * lo_b[g], hi_p * hi_b[g]
    return lo_p, hi_p


_TRIU: dict[int, tuple[np.ndarray, np.ndarray, list[int], list[int]]] = {}


def _triu(k: int) -> tuple[np.ndarray, np.ndarray, list[int], list[int]]:
    """np.triu_indices(k, 1), as arrays and as lists, kept once per k."""
    if k not in _TRIU:
        a, b = np.triu_indices(k, 1)
        _TRIU[k] = (a, b, a.tolist(), b.tolist())
    return _TRIU[k]


def _orders(rows: _Rows, row: int, keep: np.ndarray) -> np.ndarray:
    """(K, m): per block, the kept steps sorted by the angle of their (sign-normalised) direction, ties by
    the limits (a lexicographic sort only where two angles are equal)."""
    ang = rows.ang[row].take(keep, axis=1)
    K, m = ang.shape
    o = np.argsort(ang, axis=1)  # (any sort: ties are re-sorted below)
    sa = ang.take(o + np.arange(0, K * m, m)[:, None])
    if (sa[:, 1:] == sa[:, :-1]).any():  # the sign-normalised events' limits: v.xi in [a, b] is -v.xi in [-b, -a]
        a, b = rows.ab[row, 0].take(keep, axis=1), rows.ab[row, 1].take(keep, axis=1)
        v = rows.W[row, 4:6].take(keep, axis=2)
        flip = (v[0] < 0) | ((v[0] == 0) & (v[1] < 0))
        ca, cb = np.where(flip, -b, a), np.where(flip, -a, b)
        o = np.stack([np.lexsort((cb[g], ca[g], ang[g])) for g in range(len(ang))])
    return keep[o]  # type: ignore[no-any-return]


def _level0(rows: _Rows, row: int) -> tuple[float, float]:
    """(p_lo, q_lo) of one row at level 0 (see the module docstring)."""
    q_lo, q_hi, e = rows.q_lo[row], rows.q_hi[row], rows.e[row]
    n = len(q_hi)
    kept = q_hi > NEGLIGIBLE
    keep = np.flatnonzero(kept)
    m = len(keep)
    q_max = float(np.max(q_hi))
    u_fail = float(np.sum(q_hi)) * (1 + n * 2.0**-52)  # (the dropped steps' q_t included: the union bound)
    l_fail = float(np.max(q_lo)) if n else 0.0
    if m >= 2:
        orders = _orders(rows, row, keep)
        pos = np.empty(n, dtype=np.int64)
        pos[orders[0]] = np.arange(m)
        w = min(WINDOW, m - 1)
        if w == 1 and (orders[1:] == orders[0]).all():  # one order: its neighbour pairs are distinct already
            ii, jj = orders[0, :-1], orders[0, 1:]
        else:
            ii = np.concatenate([orders[:, :-d].ravel() for d in range(1, w + 1)])
            jj = np.concatenate([orders[:, d:].ravel() for d in range(1, w + 1)])
            key = np.minimum(ii, jj) * n + np.maximum(ii, jj)
            key.sort()
            key = key[np.concatenate(([True], key[1:] != key[:-1]))]
            ii, jj = np.divmod(key, n)
        # the subset J: SUBSET steps spread along the first order (the largest q_t among them included); the
        # positions round(i (m - 1) / (k - 1)) (no ties: k = m, or k - 1 = 7 odd)
        k = min(SUBSET, m)
        o0 = orders[0]
        spread = {int(o0[(2 * x * (m - 1) + (k - 1)) // (2 * (k - 1))]) for x in range(k)}
        top = int(np.argmax(q_lo))  # the first largest q_lo, which is a kept step's unless none is above 1e-13
        if not kept[top]:
            top = int(keep[np.argmax(q_lo[keep])])
        J = np.array(sorted(spread | {top}), dtype=np.int64)
        ja, jb, la, lb = _triu(len(J))
        ia, ib = np.concatenate([ii, J[ja]]), np.concatenate([jj, J[jb]])
        plo, phi = _rect(rows.W[row], ia, ib)
        ee = e[ia] + e[ib]
        plo = np.maximum(plo - ee, 0.0)  # the program's pairs: F_s F_t minus both bands ...
        phi = np.minimum(phi + ee, 1.0)  # ... or plus them
        nt = len(ii)
        child = np.where(pos[ii] > pos[jj], ii, jj)  # the later step in the first block's order
        best = np.zeros(n)
        np.maximum.at(best, child, plo[:nt])
        u_fail = max(q_max, u_fail - float(np.sum(best)) * (1 - m * 2.0**-52))
        if len(J) >= 2:
            l_fail = max(l_fail, _subset_lower(q_lo[J].tolist(), la, lb, phi[nt:].tolist()))
    return max(0.0, 1.0 - min(1.0, u_fail) - SLACK), max(0.0, l_fail - SLACK)


def _conditioned(rows: _Rows, row: int) -> tuple[float, float]:
    """(p_lo, q_lo) of one row by conditioning (``condition_blocks.exact_fail``); (0, 0) for a short window.
    The block measured exactly is the one whose own union is nearer its chain value (``self_gap``); the
    cell evaluations are set by the work count COND_WORK (never by time)."""
    W = rows.W[row]
    P = W[6].T  # (n, K) interval probabilities
    a, b = rows.ab[row, 0].T, rows.ab[row, 1].T  # (n, K) the standardised limits, unclipped
    v = np.stack([W[4].T, W[5].T], axis=2)  # (n, K, 2) unit directions
    e = rows.e[row]
    q_hi = np.minimum(np.prod(np.minimum(P + STEP_TOL, 1.0), axis=1) + e, 1.0)
    keep = np.flatnonzero(q_hi > NEGLIGIBLE)
    if len(keep) < COND_MIN_STEPS or a.shape[1] != 2:
        return 0.0, 0.0  # (0, 0): the level adds nothing, the level-0 bound stands
    cells = int(np.clip(COND_WORK // len(keep), *COND_CELLS))
    orders = list(_orders(rows, row, keep))
    exs = [exact_block(v[o, g], a[o, g], b[o, g]) for g, o in enumerate(orders)]
    g = int(self_gap(exs[1]) < self_gap(exs[0]))
    lo, hi = exact_fail(exs[g], v, a, b, q_hi, e, orders[g], g, cells)
    return max(0.0, 1.0 - hi - SLACK), max(0.0, lo - SLACK)


def _subset_lower(q: list[float], a: list[int], b: list[int], phi: list[float]) -> float:
    """A lower bound on Pr(union of F_t, t in J) from lower bounds q on the steps' and upper bounds phi on
    the pairs' (a, b) probabilities (J's positions): Kounias over a greedy sub-subset and Dawson-Sankoff."""
    k = len(q)
    M = [[0.0] * k for _ in range(k)]
    for x, y, v in zip(a, b, phi):
        M[x][y] = M[y][x] = v
    # Kounias: add steps in decreasing q while each adds more than its overlap with those chosen
    chosen: list[int] = []
    total = 0.0
    for i in sorted(range(k), key=lambda x: -q[x]):
        row = M[i]
        gain = q[i]
        for c in chosen:
            gain -= row[c]
        if gain > 0:
            chosen.append(i)
            total += gain
    S1, S2 = math.fsum(q), math.fsum(phi)
    best = total
    if S1 > 0:
        kk = 1 + int(math.floor(2 * S2 / S1))
        for kx in (kk, kk + 1):
            best = max(best, 2 * S1 / (kx + 1) - 2 * S2 / (kx * (kx + 1)))
    return best * (1 - 4 * k * k * 2.0**-52)
