"""Certified grid integration: a formula over at most two Gaussian dimensions in, (p_lo, q_lo) out.

The fallback for comparisons that are not affine in the draws (a Euclidean
distance, a product of draws, abs, sqrt, exp...). The Gaussian variables are
whitened, xi ~ N(0, I); the plane (or line) is cut into cells of equal
probability between -8 and 8 standard deviations; on each cell every value of
the formula is bounded by interval arithmetic through the IR, so each atom is
certainly true, certainly false or unknown there. Cells where the formula is
certainly true add their (exact) mass to p_lo, cells where it is certainly false
to q_lo; unknown cells and the far tails add to neither. Sound by construction;
as tight as the grid is fine.

Rounding. The program computes its draw and each operation in doubles; the grid encloses a Gaussian's
affine value over a cell by the whitened form mu + L xi, which differs from the program's double by the
rounding of both: AFFINE_GAMMA (terms + 4) times the magnitudes involved (the form's ``mag`` included,
and relative to each end, so that an end at 0 of a pure scaling stays at 0) plus ABS_ROUND absolutely
(subnormal results round absolutely) is added on each side (see ``_evaluate.affine``). Every other operation is
``operators.interval`` at the enclosures' ends, i.e. the same vectorised double operation the program
performs (``operators.VEC``), monotone rounding keeping the program's value inside; an operation that may
give NaN or an unbounded value gives [-inf, inf] and leaves its atoms unknown.
"""

from __future__ import annotations

import numpy as np
from scipy import special

from .. import diagnostics as D
from ..ir.program import RANDOM, Node
from ..operators import interval as op_interval
from .affine import Affine
from .covariance import cov_node
from .formula import COMPARE_OPS, SLACK, And, AtomRef, DetRef, Formula, Kind, Not, nnf
from .plan import Plan
from .sampling import _sqrt_psd

CELLS_1D = 1024
CELLS_2D = 48  # per axis, before refinement
SPLIT = 4  # each unknown cell is cut into SPLIT**d cells, REFINE times
REFINE = 3
MAX_CELLS = 400_000
TAIL = 8.0
AFFINE_GAMMA = 64 * float(np.finfo(float).eps)  # relative rounding allowed per operation of an affine value
ABS_ROUND = 1e-321  # ... and absolute (the subnormal range rounds absolutely, 2^-1075 per operation)


def grid_vars(plan: Plan, formula: Formula, atom_ids: list[int]) -> list[int] | None:
    """The Gaussian base variables a formula depends on, if it can be gridded (at most 2 of them)."""
    draws: set[int] = set()
    for a in atom_ids:
        draws |= plan.atoms[a].draws
    by_draw: dict[int, list[int]] = {}
    for b in plan.bases:
        by_draw.setdefault(b.draw, []).append(b.id)
    vars_: list[int] = []
    for d in sorted(draws):
        vs = by_draw.get(d)
        if not vs or any(plan.bases[v].family != "gaussian" for v in vs):
            return None
        vars_.extend(vs)
    if not 1 <= len(vars_) <= 2:
        return None
    # every random numeric node under the atoms must reach the variables through supported operations
    return sorted(set(vars_))


def grid_bounds(plan: Plan, formula: Formula, vars_: list[int], vals: np.ndarray,
                notes: set[str] | None = None) -> tuple[float, float]:
    """(p_lo, q_lo) for one value table (vals is 1-d); (0, 0), noted, when the Gaussian's moments are
    not a valid mean and covariance."""
    bases = plan.bases
    d = len(vars_)
    mu = np.array([vals[bases[v].mean] for v in vars_])
    S = np.array([[vals[cov_node(plan, a, b)] for b in vars_] for a in vars_])
    why = _invalid_moments(mu, S)
    if why:
        if notes is not None:
            line = plan.ir.nodes[bases[vars_[0]].draw].span.line
            notes.add(D.bound_widened_at(line, why))
        return 0.0, 0.0
    # whiten scale-free: L = diag(s) chol(correlation), so tiny or huge variances neither underflow nor overflow
    sd = np.sqrt(np.diag(S))
    live = sd > 0
    R = np.where(np.outer(live, live), S / np.where(live, sd, 1.0)[:, None] / np.where(live, sd, 1.0)[None, :], 0.0)
    L = sd[:, None] * _sqrt_psd(np.clip(R, -1.0, 1.0))  # u = mu + L xi
    edges = special.ndtri(np.linspace(special.ndtr(-TAIL), special.ndtr(TAIL), (CELLS_1D if d == 1 else CELLS_2D) + 1))
    if d == 1:
        lo_box, hi_box = edges[None, :-1], edges[None, 1:]
        mass = np.diff(special.ndtr(edges))
    else:
        A0, A1 = np.meshgrid(edges[:-1], edges[:-1], indexing="ij")
        B0, B1 = np.meshgrid(edges[1:], edges[1:], indexing="ij")
        lo_box, hi_box = np.stack([A0.ravel(), A1.ravel()]), np.stack([B0.ravel(), B1.ravel()])
        mass = np.prod(special.ndtr(hi_box) - special.ndtr(lo_box), axis=0)
    index = {v: i for i, v in enumerate(vars_)}
    forms: dict[int, Affine] = plan.forms
    nodes = plan.ir.nodes
    f_nnf = nnf(formula)
    p_lo = q_lo = 0.0
    for level in range(REFINE + 1):
        t, fl = _evaluate(plan, f_nnf, vals, vars_, index, mu, L, lo_box, hi_box, forms, nodes)
        p_lo += float(np.sum(mass[t]))
        q_lo += float(np.sum(mass[fl]))
        unknown = ~(t | fl)
        if level == REFINE or not unknown.any() or unknown.sum() * SPLIT ** d > MAX_CELLS:
            break
        lo_box, hi_box, mass = _split(lo_box[:, unknown], hi_box[:, unknown], d)
    return max(p_lo - SLACK, 0.0), max(q_lo - SLACK, 0.0)


def _invalid_moments(mu: np.ndarray, S: np.ndarray) -> str:
    """Why (mu, S) is not a usable Gaussian (NaN/infinite entries, a negative variance, a correlation
    outside [-1, 1], not positive semidefinite), or ''."""
    if not (np.all(np.isfinite(S)) and np.all(np.isfinite(mu))):
        return D.bound_gaussian_nonfinite()
    dg = np.diag(S)
    if np.any(dg < 0):
        return D.bound_variance_negative()
    sd = np.sqrt(dg)
    live = sd > 0
    with np.errstate(all="ignore"):
        R = np.where(np.outer(live, live), S / np.where(live, sd, 1.0)[:, None] / np.where(live, sd, 1.0)[None, :], 0.0)
    off = ~np.outer(live, live) & (S != 0)
    if np.any(np.abs(R) > 1 + 1e-9) or np.any(off) or np.min(np.linalg.eigvalsh((R + R.T) / 2)) < -1e-9:
        return D.bound_not_psd()
    return ""


def _split(lo: np.ndarray, hi: np.ndarray, d: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each box cut into SPLIT**d boxes of equal probability (the whitened axes are independent)."""
    j = np.arange(SPLIT + 1) / SPLIT
    axes_lo, axes_hi, axes_mass = [], [], []
    for k in range(d):
        pa, pb = special.ndtr(lo[k]), special.ndtr(hi[k])
        e = special.ndtri(pa[:, None] + (pb - pa)[:, None] * j[None, :])  # (n, SPLIT + 1)
        e[:, 0], e[:, -1] = lo[k], hi[k]
        axes_lo.append(e[:, :-1])
        axes_hi.append(e[:, 1:])
        axes_mass.append(np.diff(special.ndtr(e), axis=1))
    n = lo.shape[1]
    if d == 1:
        return axes_lo[0].reshape(1, -1), axes_hi[0].reshape(1, -1), axes_mass[0].reshape(-1)
    shape = (n, SPLIT, SPLIT)
    lo0 = np.broadcast_to(axes_lo[0][:, :, None], shape).reshape(-1)
    hi0 = np.broadcast_to(axes_hi[0][:, :, None], shape).reshape(-1)
    lo1 = np.broadcast_to(axes_lo[1][:, None, :], shape).reshape(-1)
    hi1 = np.broadcast_to(axes_hi[1][:, None, :], shape).reshape(-1)
    mass = (axes_mass[0][:, :, None] * axes_mass[1][:, None, :]).reshape(-1)
    return np.stack([lo0, lo1]), np.stack([hi0, hi1]), mass


def _evaluate(plan: Plan, formula: Formula, vals: np.ndarray, vars_: list[int], index: dict[int, int],
              mu: np.ndarray, L: np.ndarray, lo_box: np.ndarray, hi_box: np.ndarray, forms: dict[int, Affine],
              nodes: list[Node]) -> tuple[np.ndarray, np.ndarray]:
    """(certainly true, certainly false) of the formula on each box."""
    bases = plan.bases
    d = len(vars_)
    shape = lo_box.shape[1:]
    memo: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    box_max = np.maximum(np.max(np.abs(lo_box), axis=1), np.max(np.abs(hi_box), axis=1)) if lo_box.size else np.zeros(d)

    def affine(ref: int) -> tuple[np.ndarray, np.ndarray]:
        f = forms[ref]
        center = np.full(shape, vals[f.offset])
        lo, hi = center.copy(), center.copy()
        w = np.zeros(d)
        for v, c in f.terms:
            cv = vals[c]
            center_shift = cv * vals[bases[v].mean]
            lo += center_shift
            hi += center_shift
            w += cv * L[index[v]]  # d(value)/d(xi) = c * L[row of v]
        e_lo, e_hi = np.zeros(shape), np.zeros(shape)
        for k in range(d):
            a, b = w[k] * lo_box[k], w[k] * hi_box[k]
            lo += np.minimum(a, b)
            hi += np.maximum(a, b)
            e_lo += np.abs(np.minimum(a, b))
            e_hi += np.abs(np.maximum(a, b))
        # The program computes c X + offset from its draw X (one rounding each), we the whitened form: at a
        # point, the program's value is the real one within gam (K + |c X|) (K: the offset's, the means' and
        # mag's magnitudes; |c X| <= |value| + K for one term, and for several, which may cancel, at most
        # sum |c_v| sum_k |L_vk| max|xi_k|), ours within gam (K + the terms' magnitudes at that end); t - gam |t|
        # is increasing, so the ends move by gam (K + multi + |end| + e_end), plus ABS_ROUND (subnormals)
        K = abs(float(vals[f.offset])) + sum(abs(float(vals[c] * vals[bases[v].mean])) for v, c in f.terms)
        if f.mag >= 0:
            K += abs(float(vals[f.mag]))
        if len(f.terms) > 1:
            K += sum(abs(float(vals[c])) * float(np.dot(np.abs(L[index[v]]), box_max)) for v, c in f.terms)
        gam = AFFINE_GAMMA * (len(f.terms) + 4)
        return lo - gam * (K + np.abs(lo) + e_lo) - ABS_ROUND, hi + gam * (K + np.abs(hi) + e_hi) + ABS_ROUND

    def interval(ref: int) -> tuple[np.ndarray, np.ndarray]:
        got = memo.get(ref)
        if got is not None:
            return got
        n = nodes[ref] if ref < len(nodes) else None
        if plan.sym.levels[ref] != RANDOM:  # deterministic: a point
            v = np.full(shape, vals[ref])
            out = (v, v)
        elif ref in forms:
            out = affine(ref)
        else:
            assert n is not None
            out = op_interval(n.op, [interval(a) for a in n.args], n.args, shape)
        memo[ref] = out
        return out

    def truth(f: Formula) -> tuple[np.ndarray, np.ndarray]:
        """(certainly true, certainly false) per cell."""
        if isinstance(f, DetRef):
            v = bool(vals[f.node] != 0)
            return np.full(shape, v), np.full(shape, not v)
        if isinstance(f, Not):
            t, fl = truth(f.child)
            return fl, t
        if isinstance(f, AtomRef):
            a = plan.atoms[f.id]
            n = nodes[a.node]
            if a.kind == Kind.BERN or n.op not in COMPARE_OPS:
                z = np.zeros(shape, dtype=bool)
                return z, z
            xlo, xhi = interval(n.args[0])
            ylo, yhi = interval(n.args[1])
            lo, hi = xlo - yhi, xhi - ylo  # x - y
            with np.errstate(invalid="ignore"):
                bad = np.isnan(lo) | np.isnan(hi)
                rules = {"lt": (hi < 0, lo >= 0), "le": (hi <= 0, lo > 0), "gt": (lo > 0, hi <= 0),
                         "ge": (lo >= 0, hi < 0), "eq": ((lo == 0) & (hi == 0), (lo > 0) | (hi < 0)),
                         "ne": ((lo > 0) | (hi < 0), (lo == 0) & (hi == 0))}
            t, fl = rules[n.op]
            return t & ~bad, fl & ~bad
        parts = [truth(c) for c in f.children]
        ts = np.array([p[0] for p in parts])
        fs = np.array([p[1] for p in parts])
        if isinstance(f, And):
            return np.asarray(ts.all(axis=0)), np.asarray(fs.any(axis=0))
        return np.asarray(ts.any(axis=0)), np.asarray(fs.all(axis=0))

    return truth(formula)
