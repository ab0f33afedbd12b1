"""Two coupled Gauss-Markov chains (a 2-D linear-Gaussian state whose two coordinates are checked separately, with
correlated noise: altitude and battery of a climbing drone, two AR(1) processes driven by one MVN per step) in;
certified bounds on Pr(every check holds) out, by Gaussian comparison (Slepian / Plackett) against processes whose
probability is a 1-D Gauss-Markov recursion (``markov``).

Structure (plan time). The component is a pure conjunction of Gaussian order literals (no or, no det bools). Their
linear parts split into two families A and B over disjoint sets of Gaussian variables; within each family the
supports are strictly nested, S_0 < ... < S_{T-1} (T >= 2, the same T for both), and each step's direction
restricted to the previous support is kappa_t times the previous direction (recognised symbolically, as in
``markov``): Y^A_t = kappa^A_t Y^A_{t-1} + W^A_t, the same for B. A block (an MVN draw, or one scalar draw) may feed
both families, but only at one step, and at most one variable of it per family and step: so the innovation pairs
(W^A_t, W^B_t) are independent across steps, each with variances V^A_t, V^B_t and covariance c_t.

Query time, per row. Orient every literal as s_k Y_t > u_k (s_k the sign of its coefficient times +1 for > / >=,
-1 for < / <=, flipped by a negation); the method needs one orientation s_A for all literals of family A and s_B
for B, and kappa^A_t, kappa^B_t > 0. Then the event is an orthant {Z > u} of the 2T-vector Z = (s_A Y^A_t, s_B
Y^B_t), and Cov(Z_A(t), Z_B(t')) = s_A s_B sum over s <= min(t, t') of (kappa products, positive) c_s.

Soundness.
(1) Comparison (Slepian's lemma in Plackett's form). For a nondegenerate Gaussian Z, d Pr(Z > u) / d C_ij >= 0 for
i != j (it is a bivariate density times a conditional probability); along C_theta = (1 - theta) C' + theta C (C
positive definite, C' semidefinite with the same diagonal and the same means) the derivative is sum (C - C')_ij
times those terms. So C' <= C off the diagonal gives Pr_C'(Z > u) <= Pr_C(Z > u) (the open orthant's probability
is lower semicontinuous as theta -> 0), and C' >= C gives Pr_C(Z >= u) <= Pr_C'(Z >= u) (closed: upper
semicontinuous). Z's law is nondegenerate when every pair (W^A_t, W^B_t) is (|c_t|^2 < V^A_t V^B_t, checked with a
margin; else the row is not bounded here), so open and closed orthants have one probability.
(2) The two comparisons. C'' = C with the A-B covariances set to 0: the families independent, Pr = P_A P_B, each a
1-D chain of its own literals, bounded by ``markov``. C' = the A-B covariances made extreme: W'^B_t = mu^B_t + g
(W^A_t - mu^A_t) + eps_t with eps_t ~ N(0, V^B_t - g^2 V^A_t) independent, |g| = r <= min_t sqrt(V^B_t / V^A_t)
(so the variances are the true ones), with r V^A_t >= |c_t| for every t (checked, with margins for the rounding
of V and c) and the sign of g chosen so that every oriented cross covariance moves past the true one (termwise:
the kappa products agree because kappa^A = kappa^B symbolically, a condition of this comparison only). Then
Y'^B_t = M^B_t + g (Y^A_t - M^A_t) + E_t, E_t = sum of kappa products times eps_s, sd sigma_t, and every B literal
is a literal on Y^A_t: a 1-D chain (``markov`` on Y^A with both families' literals). Where E_t is within 40 sigma_t
(Pr of any |E_t| beyond it is below T * 1e-300, charged), the converted literal's threshold is moved by
|lam| 40 sigma_t the unfavourable way (shrinking the set for a lower bound, growing it for an upper).
Oriented cross covariances all <= 0: lower = chain C' (lower), upper = P_A P_B (uppers); all >= 0: lower = P_A P_B
(lowers), upper = chain C' (upper); all 0: both products (independent families).
(3) The program's rounding. On the set W where every Y^A_t, Y^B_t stays in its window M_t +- 8.5 S_t (exact
marginal tails, charged 2 Phi(-8.4) per step and family), the program's values differ from the engine's forms by
at most Delta (``markov``'s in-window allowance for a family's own literals; for converted B literals, computed
here: 64 eps (|thr| + mag + |lam| (|M^B| + |g| |M^A|)) for the comparison, markov's state recursion on B's
magnitudes, the rounding of the means M (8 (t + 2) eps times their magnitudes A_t) and of lam' = lam g (4 eps |g|
times the A window)); so the program's event contains the orthant tightened by Delta and is contained in the one
relaxed by Delta, up to W's complement. ``markov``'s bounds already hold for its literals tightened / relaxed by its
own Delta (it charges the bands); the converted thresholds are moved by the rest here, and the comparison (1)
is applied to the tightened / relaxed orthants (still orthants).
(4) Floating point of the combination: products of bounds multiplied by 1 -+ 4 eps, ``formula.SLACK`` subtracted
/ added; ``markov``'s own recursion carries its certified rounding allowances.
(5) Fallback. Rows left wider than FALLBACK_WIDTH also get the orchestrator's built-in bound of the same conjuncts
(a sub-plan; when the chain has at most FALLBACK_STEPS steps), and the better lower bound on each side is kept
(both are sound).

Work: three 1-D recursions at ``markov``'s first level (its work caps and estimates before allocating); one level
only, as the comparison's gap, not the recursions' remainder, sets the width.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from scipy import special

from .. import diagnostics as D
from .covariance import cov_node
from .formula import SLACK, And, AtomRef, Formula, Kind, Not, atom_set, tree_size
from .markov import (
    MarkovChain,
    Ratio,
    StepGroup,
    _padded,
    _prod,
    step_ratios,
)
from .methods import Bounds, Component, Context, PlanBounds, tighten_with
from .plan import Plan, gauss_literal_ids

EPS = 2.0**-53
MIN_CONJUNCTS = 3
MAX_TREE = 200_000  # formula nodes (as a tree) of a component looked into (markov's limit)
K_WINDOW = 8.5  # markov's windows
ESC_STEP = 2.0 * float(special.ndtr(-8.4))  # a family's window escape per step (K shrunk for rounding)
E_SIGMAS = 40.0  # |E_t| beyond 40 sd has probability below 1e-300
FALLBACK_WIDTH = 2e-3  # rows wider than this also get the built-in bound (one side of the comparison is often
FALLBACK_STEPS = 64  # looser than Hunter's chain on that side) when the chain has at most this many steps
MARGIN = 1e-9  # relative margins on computed variances and covariances (their rounding is a few eps)


@dataclass(frozen=True)
class Family:
    """One scalar chain of the two: its steps' literals and transitions (plan-time node indices)."""

    atoms: list[list[tuple[int, bool]]]  # per step: (atom id, negated)
    lam: dict[int, Ratio]  # atom id -> coefficient relative to the step's direction
    kap: list[Ratio]  # per step (0: unused)
    fc: np.ndarray  # (T, F) coefficient nodes of the fresh variables, -1 padded
    fm: np.ndarray  # (T, F) their means
    fv: np.ndarray  # (T, F) their variances


@dataclass
class CoupledChains:
    """A component bounded by Gaussian comparison against 1-D chains (see the module docstring)."""

    plan: Plan
    T: int
    fam: tuple[Family, Family]
    chain_a: MarkovChain
    chain_b: MarkovChain
    chain_c: MarkovChain | None  # the comparison chain (None: the families' kappas differ)
    b_atoms: np.ndarray  # (nB,) atom ids of family B, in chain C's B order
    b_step: np.ndarray  # (nB,)
    b_op_gt: np.ndarray  # (nB,) literal is of the ">" type (op gt/ge xor negated)
    b_lam_sign: np.ndarray
    b_lam_leaves: np.ndarray
    b_thr: np.ndarray
    b_mag: np.ndarray
    a_lit: tuple[np.ndarray, np.ndarray, np.ndarray]  # family A: (lam sign, lam leaves, ">" type) per atom
    pair_a: np.ndarray  # (T, P) coefficient nodes (A side) of the cross pairs, -1 padded
    pair_b: np.ndarray
    pair_c: np.ndarray  # their covariance nodes
    make_fallback: Callable[[], PlanBounds]
    name: str = "state2d"
    # one level: the comparison's own gap (not the recursions' remainder, 1e-6 at their first level) sets the
    # width, so finer recursions would only spend the budget
    levels: int = 1
    fallback: PlanBounds | None = None

    def bounds(self, vals: np.ndarray, notes: set[str], level: int) -> Bounds:
        """Lower bounds on Pr(component true) and Pr(component false), one per row of vals."""
        with np.errstate(all="ignore"):
            p, q = self._bounds(vals, notes, level)
        wide = (1.0 - p - q) > FALLBACK_WIDTH
        if level == 0 and wide.any() and self.T <= FALLBACK_STEPS:
            if self.fallback is None:
                self.fallback = self.make_fallback()
            lo, hi, sub_notes = self.fallback(vals[wide])
            tighten_with(p, q, wide, lo, hi)
            notes.update(sub_notes)
        return p, q

    def _moments(self, vals: np.ndarray, f: Family, kap_sign: np.ndarray, kap_leaves: np.ndarray
                 ) -> tuple[np.ndarray, ...]:
        """Per row and step of a family: kappa, innovation mean and variance, the means M, sds S, and the
        magnitudes A the means were computed from."""
        B, T = vals.shape[0], self.T
        kap = kap_sign[None, :] * _prod(vals, kap_leaves)
        kap[:, 0] = 0.0
        live = f.fc >= 0
        c = np.where(live, vals[:, np.maximum(f.fc, 0)], 0.0)
        mu = np.sum(c * np.where(live, vals[:, np.maximum(f.fm, 0)], 0.0), axis=2)
        var = np.sum(c * c * np.where(live, vals[:, np.maximum(f.fv, 0)], 0.0), axis=2)
        M, V, A = np.zeros((B, T)), np.zeros((B, T)), np.zeros((B, T))
        M[:, 0], V[:, 0], A[:, 0] = mu[:, 0], var[:, 0], np.abs(mu[:, 0])
        for t in range(1, T):
            M[:, t] = kap[:, t] * M[:, t - 1] + mu[:, t]
            V[:, t] = kap[:, t] ** 2 * V[:, t - 1] + var[:, t]
            A[:, t] = np.abs(kap[:, t]) * A[:, t - 1] + np.abs(mu[:, t])
        return kap, mu, var, M, np.sqrt(V), A

    def _bounds(self, vals: np.ndarray, notes: set[str], level: int) -> Bounds:
        T = self.T
        fa, fb = self.fam
        ca, cb = self.chain_a, self.chain_b
        kA, muA, vA, MA, SA, AA = self._moments(vals, fa, ca.kap_sign, ca.kap_leaves)
        kB, muB, vB, MB, SB, AB = self._moments(vals, fb, cb.kap_sign, cb.kap_leaves)
        live = self.pair_c >= 0
        cross = np.sum(np.where(live, vals[:, np.maximum(self.pair_a, 0)] * vals[:, np.maximum(self.pair_b, 0)]
                                * vals[:, np.maximum(self.pair_c, 0)], 0.0), axis=2)  # (B, T)
        # orientations: one per family
        sa_ = self._orient(vals, *self.a_lit)
        sb_ = self._orient(vals, self.b_lam_sign, self.b_lam_leaves, self.b_op_gt)
        bad = np.isnan(sa_) | np.isnan(sb_)
        bad |= ~np.isfinite(np.concatenate([kA, kB, vA, vB, cross, MA, MB], axis=1)).all(axis=1)
        bad |= ~((kA[:, 1:] > 0).all(axis=1) & (kB[:, 1:] > 0).all(axis=1))
        bad |= ~((vA > 0).all(axis=1) & (vB > 0).all(axis=1))
        bad |= ~(cross * cross < vA * vB * (1 - 1e-6)).all(axis=1)  # each innovation pair nondegenerate
        s = np.where(bad, 0.0, sa_ * sb_)
        oc = s[:, None] * cross  # oriented cross covariances' signs (kappa products are positive)
        neg = (oc <= 0).all(axis=1)
        pos = (oc >= 0).all(axis=1)
        bad |= ~(neg | pos)
        zero = neg & pos
        # the families alone (the independent comparison)
        pa, qa = _run(ca, vals, notes, level)
        pb, qb = _run(cb, vals, notes, level)
        lo_ind = pa * pb * (1 - 4 * EPS)
        hi_ind = (1.0 - qa) * (1.0 - qb) * (1 + 4 * EPS)
        esc = 2 * T * ESC_STEP
        lower = np.where(zero | pos, lo_ind - esc, 0.0)
        upper = np.where(zero | neg, hi_ind + esc, 1.0)
        todo = ~bad & ~zero
        if self.chain_c is not None and todo.any():
            lo_c, hi_c = self._compare(vals, notes, level, todo, neg, s, kA, vA, MA, SA, AA, kB, muB, vB, MB, SB,
                                       AB, cross)
            lower = np.where(todo & neg, lo_c - esc, lower)
            upper = np.where(todo & pos, hi_c + esc, upper)
        elif todo.any():
            notes.add(D.state2d_no_comparison())
        if bad.any():
            notes.add(D.state2d_row_unbounded())
        p = np.where(bad, 0.0, np.clip(lower - SLACK, 0.0, 1.0))
        q = np.where(bad | ~np.isfinite(upper), 0.0, np.clip(1.0 - upper - SLACK, 0.0, 1.0))
        return p, q

    def _orient(self, vals: np.ndarray, lam_sign: np.ndarray, lam_leaves: np.ndarray, gt: np.ndarray
                ) -> np.ndarray:
        """Per row, the one orientation of a family's literals (+1 or -1), NaN when they differ or a
        coefficient is 0 or not finite."""
        lam = lam_sign[None, :] * _prod(vals, lam_leaves)
        o = np.sign(lam) * np.where(gt, 1.0, -1.0)[None, :]
        ok = np.isfinite(lam).all(axis=1) & (o == o[:, :1]).all(axis=1) & (o[:, 0] != 0)
        return np.where(ok, o[:, 0], np.nan)

    def _compare(self, vals: np.ndarray, notes: set[str], level: int, todo: np.ndarray, neg: np.ndarray,
                 s: np.ndarray, kA: np.ndarray, vA: np.ndarray, MA: np.ndarray, SA: np.ndarray, AA: np.ndarray,
                 kB: np.ndarray, muB: np.ndarray, vB: np.ndarray, MB: np.ndarray, SB: np.ndarray, AB: np.ndarray,
                 cross: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The comparison chain's (lower, upper) on the rows ``todo`` (elsewhere (0, 1)): the extreme
        A-B covariance (see the module docstring, (2))."""
        B, T = vals.shape[0], self.T
        assert self.chain_c is not None
        r = np.sqrt(np.min(vB / vA, axis=1) * (1 - MARGIN))
        ok = todo & (r[:, None] * vA * (1 - MARGIN) >= np.abs(cross) * (1 + MARGIN)).all(axis=1)
        g = np.where(neg, -s, s) * r  # the sign that moves every oriented cross covariance past the true one
        e = np.maximum(vB - (g * g)[:, None] * vA, 0.0) + MARGIN * vB  # an upper bound on each eps_t's variance
        sig2 = np.zeros((B, T))
        sig2[:, 0] = e[:, 0]
        for t in range(1, T):
            sig2[:, t] = kB[:, t] ** 2 * sig2[:, t - 1] + e[:, t]
        dE = E_SIGMAS * np.sqrt(sig2) * (1 + 1e-9)
        steps = np.arange(T)
        errA = 8 * (steps + 2) * EPS * AA * (1 + 1e-9)
        errB = 8 * (steps + 2) * EPS * AB * (1 + 1e-9)
        XA = np.abs(MA) + K_WINDOW * SA
        XB = np.abs(MB) + K_WINDOW * SB
        st = self.b_step
        lam = self.b_lam_sign[None, :] * _prod(vals, self.b_lam_leaves)
        thr = vals[:, self.b_thr]
        mag = np.where(self.b_mag[None, :] >= 0, np.abs(vals[:, np.maximum(self.b_mag, 0)]), 0.0)
        # the program's rounding of B's state in its window (markov's recursion, on B's magnitudes)
        lam_safe = np.where(lam == 0, 1.0, np.abs(lam))
        off = np.zeros((T, B))
        np.maximum.at(off, st, (mag / lam_safe).T)
        off = off.T
        prog = np.zeros((B, T))
        prog[:, 0] = 16 * EPS * (XB[:, 0] + np.abs(muB[:, 0]) + off[:, 0])
        for t in range(1, T):
            prog[:, t] = kB[:, t] * prog[:, t - 1] + 16 * EPS * (kB[:, t] * XB[:, t - 1] + np.abs(muB[:, t])
                                                                 + XB[:, t] + off[:, t])
        ga = np.abs(g)[:, None]
        al = np.abs(lam)
        delta = al * (dE[:, st] + errB[:, st] + ga * errA[:, st] + 4 * EPS * ga * XA[:, st] + prog[:, st]) \
            + 64 * EPS * (np.abs(thr) + mag + al * (np.abs(MB[:, st]) + ga * np.abs(MA[:, st])))
        delta = delta * (1 + 1e-6)
        lam_c = lam * g[:, None]
        thr_c = thr - lam * (MB[:, st] - g[:, None] * MA[:, st])
        # a lower bound (negative cross covariances) shrinks each converted set, an upper bound grows it
        sgn = np.where(self.b_op_gt, 1.0, -1.0)[None, :] * np.where(neg, 1.0, -1.0)[:, None]
        thr_c = thr_c + sgn * delta
        good = ok & np.isfinite(thr_c).all(axis=1) & np.isfinite(lam_c).all(axis=1) & (lam_c != 0).all(axis=1)
        if (todo & ~good).any():
            notes.add(D.state2d_no_comparison())
        nB = len(self.b_atoms)
        extra = np.concatenate([np.where(good[:, None], lam_c, 1.0), np.where(good[:, None], thr_c, 0.0),
                                np.zeros((B, nB))], axis=1)
        if vals.shape[1] != self.plan.det.size:  # (the columns appended must follow the plan's table)
            good[:] = False
        ext = np.concatenate([vals, extra], axis=1)
        lo = np.zeros(B)
        hi = np.ones(B)
        if good.any():
            pc, qc = _run(self.chain_c, ext[good], notes, level)
            lo[good] = pc - T * 1e-300
            hi[good] = 1.0 - qc + T * 1e-300
        return lo, hi


def _run(chain: MarkovChain, vals: np.ndarray, notes: set[str], level: int) -> Bounds:
    """A chain's bounds; (0, 0) on every row, with a note, where the recursion raised (markov's work estimate
    fails on a batch in which no row has any true interval at some step: the trivial bound is sound)."""
    try:
        return chain.bounds(vals, notes, level)
    except ValueError:
        notes.add(D.state2d_chain_failed())
        return np.zeros(vals.shape[0]), np.zeros(vals.shape[0])


# --- structure (plan time)


def _family(plan: Plan, supports: list[frozenset[int]], lits: list[tuple[int, bool]],
            lins: dict[int, dict[int, int]]) -> Family | None:
    """A family's chain structure (markov's symbolic ratios), or None."""
    T = len(supports)
    step_of = {s: t for t, s in enumerate(supports)}
    atoms: list[list[tuple[int, bool]]] = [[] for _ in range(T)]
    for a, neg in lits:
        atoms[step_of[frozenset(lins[a])]].append((a, neg))
    memo: dict[int, tuple[float, Counter[int]] | None] = {}
    cache: dict[tuple[int, int], Ratio | None] = {}
    base = [lins[min(a for a, _ in atoms[t])] for t in range(T)]
    got = step_ratios(plan, lins, base, [(a, t) for t in range(T) for a, _ in atoms[t]], memo, cache)
    if got is None:
        return None
    lam, kap = got
    fresh = [sorted(supports[0])] + [sorted(supports[t] - supports[t - 1]) for t in range(1, T)]
    fc = _padded([tuple(base[t][v] for v in fresh[t]) for t in range(T)])
    fm = _padded([tuple(plan.bases[v].mean for v in fresh[t]) for t in range(T)])
    fv = _padded([tuple(cov_node(plan, v, v) for v in fresh[t]) for t in range(T)])
    return Family(atoms, lam, kap, fc, fm, fv)


def _chain(plan: Plan, T: int, steps: list[list[tuple[int, int, float, tuple[int, ...], str, bool]]],
           kap: list[Ratio], f: Family) -> MarkovChain:
    """A markov chain over given literals: per step (threshold node, mag node, lam sign, lam leaves, op, negated)."""
    thr: list[int] = []
    mag: list[int] = []
    lsign: list[float] = []
    leaves: list[tuple[int, ...]] = []
    astep: list[int] = []
    keys: dict[tuple[tuple[str, bool], ...], int] = {}
    members: list[tuple[list[int], list[list[int]]]] = []
    for t, row in enumerate(steps):
        ids = []
        for th, mg, sg, lv, _, _ in row:
            ids.append(len(thr))
            thr.append(th)
            mag.append(mg)
            lsign.append(sg)
            leaves.append(lv)
            astep.append(t)
        key = tuple((op, neg) for *_, op, neg in row)
        if key not in keys:
            keys[key] = len(members)
            members.append(([], []))
        members[keys[key]][0].append(t)
        members[keys[key]][1].append(ids)
    groups = []
    for key, k in keys.items():
        ts, rows = members[k]
        lits: list[Formula] = [Not(AtomRef(p)) if neg else AtomRef(p) for p, (_, neg) in enumerate(key)]
        safe: Formula | None = None if not lits else lits[0] if len(lits) == 1 else And(tuple(lits))
        groups.append(StepGroup(np.array(ts, dtype=np.int64), np.array(rows, dtype=np.int64).reshape(len(ts), -1),
                                np.zeros((len(ts), 0), dtype=np.int64), tuple(op for op, _ in key), safe, None))

    def trivial() -> PlanBounds:
        return lambda v: (np.zeros(v.shape[0]), np.ones(v.shape[0]), [])

    return MarkovChain(plan, T, False, thr=np.array(thr, dtype=np.int64), mag=np.array(mag, dtype=np.int64),
                       lam_sign=np.array(lsign), lam_leaves=_padded(leaves), atom_step=np.array(astep, dtype=np.int64),
                       kap_sign=np.array([k.sign for k in kap]), kap_leaves=_padded([k.leaves for k in kap]),
                       fc=f.fc, fm=f.fm, fv=f.fv, groups=groups, make_fallback=trivial)


def _own_steps(plan: Plan, f: Family) -> list[list[tuple[int, int, float, tuple[int, ...], str, bool]]]:
    return [[(plan.atoms[a].threshold, plan.atoms[a].mag, f.lam[a].sign, f.lam[a].leaves, plan.atoms[a].op, neg)
             for a, neg in row] for row in f.atoms]


def build(ctx: Context, comp: Component) -> CoupledChains | None:
    """A CoupledChains method for a component whose literals read two coupled scalar Gauss-Markov chains."""
    plan = ctx.plan
    if plan.formula_only or len(comp.members) < MIN_CONJUNCTS:
        return None
    # cheap tests first (a formula read as a tree can be exponentially larger than its DAG)
    atoms = atom_set(comp.formula)
    if len(atoms) < MIN_CONJUNCTS or any(plan.atoms[a].kind != Kind.GAUSS for a in atoms):
        return None
    if tree_size(comp.formula, MAX_TREE)[0] > MAX_TREE:
        return None
    lits = gauss_literal_ids(plan, comp.formula)
    if lits is None or len(lits) < MIN_CONJUNCTS:
        return None
    bases, sym = plan.bases, plan.sym
    zeros = {i for i, op in enumerate(sym.ops) if op == "const" and sym.attrs[i] == 0.0}
    lins: dict[int, dict[int, int]] = {}
    for a, _ in lits:
        lin = {v: c for v, c in plan.atoms[a].lin if c not in zeros}
        if not lin or any(bases[v].family != "gaussian" for v in lin):
            return None
        lins[a] = lin
    fams: list[list[frozenset[int]]] = []
    for sp in sorted({frozenset(x) for x in lins.values()}, key=len):
        owners = [k for k, f in enumerate(fams) if f[-1] < sp]
        touch = [k for k, f in enumerate(fams) if not f[-1].isdisjoint(sp)]
        if not touch:
            if len(fams) == 2:
                return None
            fams.append([sp])
        elif len(owners) == 1 and touch == owners:
            fams[owners[0]].append(sp)
        else:
            return None
    if len(fams) != 2 or len(fams[0]) != len(fams[1]) or len(fams[0]) < 2:
        return None
    T = len(fams[0])
    # the blocks: each at one step only, at most one variable per family and step
    where: dict[int, int] = {}
    for sup in fams:
        prev: frozenset[int] = frozenset()
        for t, sp in enumerate(sup):
            blks = [bases[v].block for v in sp - prev]
            if len(set(blks)) != len(blks) or any(where.setdefault(b, t) != t for b in blks):
                return None
            prev = sp
    in_fam = [fams[0][-1], fams[1][-1]]
    fam_lits = [[(a, n) for a, n in lits if frozenset(lins[a]) <= in_fam[k]] for k in (0, 1)]
    fa = _family(plan, fams[0], fam_lits[0], lins)
    fb = _family(plan, fams[1], fam_lits[1], lins)
    if fa is None or fb is None:
        return None
    # the cross pairs (same block, same step)
    pairs: list[tuple[tuple[int, int, int], ...]] = []
    for t in range(T):
        pa_ = fams[0][t] - (fams[0][t - 1] if t else frozenset())
        pb_ = fams[1][t] - (fams[1][t - 1] if t else frozenset())
        base_a = lins[min(a for a, _ in fa.atoms[t])]
        base_b = lins[min(a for a, _ in fb.atoms[t])]
        row = tuple((base_a[u], base_b[v], cov_node(plan, u, v)) for u in sorted(pa_) for v in sorted(pb_)
                    if bases[u].block == bases[v].block)
        pairs.append(row)
    width = max((len(r) for r in pairs), default=0)
    pair_a = np.full((T, width), -1, dtype=np.int64)
    pair_b = np.full((T, width), -1, dtype=np.int64)
    pair_c = np.full((T, width), -1, dtype=np.int64)
    for t, row in enumerate(pairs):
        for j, (x, y, z) in enumerate(row):
            pair_a[t, j], pair_b[t, j], pair_c[t, j] = x, y, z
    chain_a = _chain(plan, T, _own_steps(plan, fa), fa.kap, fa)
    chain_b = _chain(plan, T, _own_steps(plan, fb), fb.kap, fb)
    # the comparison chain on Y^A: family A's literals, and B's converted (columns appended to the value table)
    n0 = plan.det.size  # the value table's width: the comparison chain's columns follow it
    b_list = [(a, n, t) for t, row in enumerate(fb.atoms) for a, n in row]
    nB = len(b_list)
    chain_c = None
    if fa.kap == fb.kap:
        steps_c = _own_steps(plan, fa)
        for k, (a, n, t) in enumerate(b_list):
            steps_c[t].append((n0 + nB + k, -1, 1.0, (n0 + k,), plan.atoms[a].op, n))
        chain_c = _chain(plan, T, steps_c, fa.kap, fa)
    a_list = [(a, n) for row in fa.atoms for a, n in row]

    def gt(a: int, n: bool) -> bool:
        return (plan.atoms[a].op in ("gt", "ge")) != n

    def make_fallback() -> PlanBounds:
        conj = [plan.conjuncts[i] for i in comp.members]
        sub = replace(plan, formula=And(tuple(f for f, _ in conj)), conjuncts=conj, negated=False, formula_only=True)
        return ctx.plan_bounds(sub)

    return CoupledChains(
        plan, T, (fa, fb), chain_a, chain_b, chain_c,
        b_atoms=np.array([a for a, _, _ in b_list], dtype=np.int64),
        b_step=np.array([t for _, _, t in b_list], dtype=np.int64),
        b_op_gt=np.array([gt(a, n) for a, n, _ in b_list], dtype=bool),
        b_lam_sign=np.array([fb.lam[a].sign for a, _, _ in b_list]),
        b_lam_leaves=_padded([fb.lam[a].leaves for a, _, _ in b_list]),
        b_thr=np.array([plan.atoms[a].threshold for a, _, _ in b_list], dtype=np.int64),
        b_mag=np.array([plan.atoms[a].mag for a, _, _ in b_list], dtype=np.int64),
        a_lit=(np.array([fa.lam[a].sign for a, _ in a_list]), _padded([fa.lam[a].leaves for a, _ in a_list]),
               np.array([gt(a, n) for a, n in a_list], dtype=bool)),
        pair_a=pair_a, pair_b=pair_b, pair_c=pair_c, make_fallback=make_fallback)
