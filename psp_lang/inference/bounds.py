"""Certified bounds: a plan and parameter values in, an interval [lower, upper] on Pr(True) out.

Every number here is a bound, never an estimate. The engine works on formula
templates (the unrolled instances of one sub-formula, evaluated together as
arrays). For a formula it computes two lower bounds, p_lo <= Pr(true) and
q_lo <= Pr(false), so that probabilities near 1 and near 0 keep their digits:
- independent parts (disjoint draws) multiply;
- parts on one scalar variable are exact: the truth set is a union of intervals,
  measured with the variable's CDF (point masses included);
- parts on two correlated Gaussian directions are exact: grid cells measured with
  the bivariate normal CDF;
- anything else gets the Frechet bounds of its parts, and atoms that are not
  affine in the draws get [0, 1] with the reason recorded;
- the top-level conjunction over dependent conjuncts uses Hunter's second-order
  bound along the chain of consecutive conjuncts.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import special

from .bvn import bvn_bracket, bvn_lower
from .plan import Atom, Formula, Plan, formula_atoms

SLACK = 1e-13  # subtracted from every computed lower bound: covers quadrature and rounding error
EXACT_1D_MAX_ATOMS = 400
EXACT_2D_MAX_CELLS = 4096
PAIR_NEGLIGIBLE = 1e-13  # pairs whose failure bounds are below this are not evaluated (costs < 1e-13 each)
MAX_PADDED_TERMS = 4_000_000  # a template's padded term arrays; beyond, split by term counts
MAX_COV_ENTRIES = 4_000_000  # covariance entries one template may gather; beyond, Frechet on the marginals
CORR_TOL = 1e-9  # a correlation further than this outside [-1, 1] means the covariance is not valid


# --- templates -----------------------------------------------------------------------------

@dataclass
class Template:
    """Instances of one formula structure; leaves numbered in traversal order."""

    shape: Formula  # ("atom", position) / ("det", position) leaves
    atom_ids: np.ndarray  # (n_instances, n_atom_positions) indices into plan.atoms
    det_ids: np.ndarray  # (n_instances, n_det_positions) det node ids
    groups_draws: list[frozenset[int]]  # canonical draws of each atom position
    dirs: list[Any]  # per atom position: canonical direction id
    data: dict[str, Any] = field(default_factory=dict)
    parent: Template | None = None
    rows: np.ndarray | None = None
    comps: dict[int, list[list[Formula]]] = field(default_factory=dict)  # components of each and/or node

    def subset(self, rows: np.ndarray) -> Template:
        """The same template restricted to some instances (index arrays sliced, caches shared)."""
        def cut(v: Any) -> Any:
            return v[rows] if isinstance(v, np.ndarray) else v
        data = {k: ({dn: {kk: cut(vv) for kk, vv in info.items()} for dn, info in v.items()} if k == "dirs"
                    else cut(v)) for k, v in self.data.items()}
        return Template(self.shape, self.atom_ids[rows], self.det_ids[rows], self.groups_draws, self.dirs, data,
                        self, rows, self.comps)


def _dir_key(a: Atom) -> Any:
    if a.kind in ("gauss", "other") and len(a.lin) == 1:
        return ("var", a.lin[0][0])
    if a.kind == "gauss":
        return ("lin", a.lin)
    return ("atom", a.node)


def nnf(f: Formula, neg: bool = False) -> Formula:
    """Negations pushed to the leaves and nested and/or of one kind flattened, so that independent
    parts of a clause (Figure 3's x and y distances) can be grouped and multiplied."""
    tag = f[0]
    if tag == "not":
        return nnf(f[1], not neg)
    if tag in ("atom", "det"):
        return ("not", f) if neg else f
    op = tag if not neg else ("or" if tag == "and" else "and")
    out: list[Formula] = []
    for c in f[1]:
        g = nnf(c, neg)
        if g[0] == op:
            out.extend(g[1])
        else:
            out.append(g)
    return (op, out) if len(out) != 1 else out[0]


_FAMILY_CODE = {"gaussian": 0, "beta": 1, "gamma": 2, "exponential": 3, "poisson": 4, "bernoulli": 5}


def _partition(plan: Plan, children: list[Formula]) -> tuple[tuple[int, ...], ...]:
    """The children of an and/or grouped so that no two groups share a draw (in order of first member)."""
    draws = [frozenset().union(*(plan.atoms[a].draws for a in formula_atoms(c))) for c in children]
    if len(draws) == 2:
        return ((0, 1),) if not draws[0].isdisjoint(draws[1]) else ((0,), (1,))
    return tuple(tuple(g) for g in independent_groups(draws))


def _signature(plan: Plan, f: Formula) -> tuple[Any, Formula, list[int], list[int], list[frozenset[int]], list[Any]]:
    """The structure of a formula: unrolled instances of one sub-formula get one signature. It holds the
    atoms' kinds, operators and direction pattern and each and/or node's partition into independent
    groups (so every instance of a template has the same independence structure), but not the number
    of terms of a Gaussian direction: instances with different term counts share a template (padded)."""
    atoms_pos: list[int] = []
    dets: list[int] = []
    dir_names: dict[Any, int] = {}
    sig: list[Any] = []
    cdirs: list[Any] = []

    def walk(g: Formula) -> Formula:
        tag = g[0]
        if tag == "atom":
            a = plan.atoms[g[1]]
            pos = len(atoms_pos)
            atoms_pos.append(g[1])
            key = _dir_key(a)
            dn = dir_names.setdefault(key, len(dir_names))
            fam = () if key[0] == "lin" else tuple(_FAMILY_CODE.get(plan.bases[v].family, 9) for v, _ in a.lin)
            sig.append(("a", a.kind, a.op, dn, fam, key[0]))
            cdirs.append(dn)
            return ("atom", pos)
        if tag == "det":
            sig.append(("d",))
            dets.append(g[1])
            return ("det", len(dets) - 1)
        if tag == "not":
            sig.append(("not",))
            return ("not", walk(g[1]))
        groups = _partition(plan, g[1])
        sig.append((tag, len(g[1]), groups))
        return (tag, [walk(c) for c in g[1]], groups)

    shape = walk(f)
    return tuple(sig), shape, atoms_pos, dets, [], cdirs


def make_templates(plan: Plan, formulas: list[Formula]) -> tuple[list[Template], list[tuple[int, int]]]:
    """Group formulas by structure. Returns the templates and, per formula, (template, row)."""
    by_sig: dict[Any, list[int]] = defaultdict(list)
    info = []
    for i, f in enumerate(formulas):
        sig, shape, ap, dp, cd, cdir = _signature(plan, nnf(f))
        info.append((shape, ap, dp, cd, cdir))
        by_sig[sig].append(i)
    templates: list[Template] = []
    where = [(0, 0)] * len(formulas)
    groups: list[list[int]] = []
    for members in by_sig.values():  # padded term arrays must stay small: else split by term counts
        lin_pos = [p for p, a in enumerate(info[members[0]][1]) if _dir_key(plan.atoms[a])[0] == "lin"]
        kv = [tuple(len(plan.atoms[info[m][1][p]].lin) for p in lin_pos) for m in members]
        if lin_pos and len(members) * sum(max(k[j] for k in kv) for j in range(len(lin_pos))) > MAX_PADDED_TERMS:
            split: dict[tuple[int, ...], list[int]] = defaultdict(list)
            for m, k in zip(members, kv):
                split[k].append(m)
            groups.extend(split.values())
        else:
            groups.append(members)
    for members in groups:
        shape, _, _, cd, cdir = info[members[0]]
        atom_ids = np.array([info[m][1] for m in members], dtype=np.int64).reshape(len(members), -1)
        det_ids = np.array([info[m][2] for m in members], dtype=np.int64).reshape(len(members), -1)
        t = Template(shape, atom_ids, det_ids, cd, cdir)
        _prepare(plan, t)
        for row, m in enumerate(members):
            where[m] = (len(templates), row)
        templates.append(t)
    return templates, where


def _cov_node(plan: Plan, v1: int, v2: int) -> int:
    b1, b2 = plan.bases[v1], plan.bases[v2]
    if b1.block != b2.block:
        return plan.det.zero
    if b1.id == b2.id and len(b1.args) == 1:
        return b1.args[0]  # a scalar Gaussian's variance
    k, j1 = b1.args
    _, j2 = b2.args
    mvn = plan.ir.nodes[b1.draw]
    return mvn.args[k + j1 * k + j2]


def _prepare(plan: Plan, t: Template) -> None:
    """Index arrays into the deterministic values, so a query only gathers and computes."""
    n, npos = t.atom_ids.shape
    atoms = plan.atoms
    d: dict[str, Any] = {}
    d["thr"] = np.array([[atoms[a].threshold for a in row] for row in t.atom_ids], dtype=np.int64).reshape(n, npos)
    coef = np.full((n, npos), -1, dtype=np.int64)
    for i, row in enumerate(t.atom_ids):
        for p, a in enumerate(row):
            at = atoms[a]
            coef[i, p] = at.lin[0][1] if len(at.lin) == 1 else plan.sym.const(1.0)
    d["coef"] = coef
    # per canonical direction: mean, covariance index arrays (gauss) or family parameters (other)
    dirs: dict[int, dict[str, Any]] = {}
    for p in range(npos):
        dn = t.dirs[p]
        if dn in dirs:
            continue
        first = atoms[t.atom_ids[0, p]]
        info: dict[str, Any] = {"kind": first.kind, "pos": p}
        if first.kind == "gauss":
            if _dir_key(first)[0] == "var":
                vs = np.array([[atoms[row[p]].lin[0][0]] for row in t.atom_ids], dtype=np.int64).reshape(n, 1)
                cs = np.full((n, 1), plan.sym.const(1.0), dtype=np.int64)
            else:  # rows may have different term counts: padded with a variable that has no mass
                lins = [atoms[row[p]].lin for row in t.atom_ids]
                k = max(len(lin) for lin in lins)
                vs = np.full((n, k), len(plan.bases), dtype=np.int64)
                cs = np.full((n, k), plan.det.zero, dtype=np.int64)
                for i, lin in enumerate(lins):
                    if lin:
                        arr = np.array(lin, dtype=np.int64)
                        vs[i, :len(lin)], cs[i, :len(lin)] = arr[:, 0], arr[:, 1]
            info["vars"], info["coefs"] = vs, cs
            info["means"] = _cov_tables(plan)["mean"][vs]
            info["varn"] = _var_nodes(plan, info["vars"])
            info["cmv"] = np.concatenate([info["coefs"], info["means"], info["varn"]], axis=1)  # one gather
        elif first.kind == "other":
            info["family"] = plan.bases[first.lin[0][0]].family
            info["params"] = np.array([list(plan.bases[atoms[row[p]].lin[0][0]].args) for row in t.atom_ids],
                                      dtype=np.int64)
        elif first.kind == "bern":
            info["p"] = np.array([atoms[row[p]].threshold for row in t.atom_ids], dtype=np.int64)
        dirs[dn] = info
    d["dirs"] = dirs
    t.data = d


def _cov_tables(plan: Plan) -> dict[str, np.ndarray]:
    """Per base variable: its block, and where its covariance entries sit (cov node of (a, b) in one
    block = flat[start[a] + loc[a] * dim[a] + loc[b]]). Built once per plan."""
    got = getattr(plan, "_cov_tables", None)
    if got is not None:
        return got  # type: ignore[no-any-return]
    nb = len(plan.bases)  # index nb: a padding variable (no mass, in no block)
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
    got = {"blk": blk, "start": start, "loc": loc, "dim": dim, "mean": mean,
           "flat": np.array(flat + [plan.det.zero], dtype=np.int64)}
    plan._cov_tables = got  # type: ignore[attr-defined]
    return got


def _var_nodes(plan: Plan, v: np.ndarray) -> np.ndarray:
    """The variance node of each base variable in an index array."""
    tb = _cov_tables(plan)
    return tb["flat"][tb["start"][v] + tb["loc"][v] * (tb["dim"][v] + 1)]  # type: ignore[no-any-return]


def _block_pairs(plan: Plan, v1: np.ndarray, v2: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The covariance entries that can be nonzero between the terms of two directions, row by row:
    index arrays (n, P) of the term in v1, the term in v2 and the covariance node, padded with the
    zero node. Only pairs in one block (one MVN, or one scalar variable with itself) are listed, so a
    sum of T independent draws costs T entries, not T^2. The work is counted before it is done."""
    tb = _cov_tables(plan)
    n, k1 = v1.shape
    k2 = v2.shape[1]
    nb = len(plan.bases) + 1
    b1, b2 = tb["blk"][v1].ravel(), tb["blk"][v2].ravel()
    key1 = np.where(b1 < 0, -2, np.repeat(np.arange(n, dtype=np.int64), k1) * nb + b1)  # padding matches nothing
    key2 = np.where(b2 < 0, -3, np.repeat(np.arange(n, dtype=np.int64), k2) * nb + b2)
    o2 = np.argsort(key2, kind="stable")
    s2 = key2[o2]
    lo = np.searchsorted(s2, key1, "left")
    cnt = np.searchsorted(s2, key1, "right") - lo
    total = int(cnt.sum())
    if total > MAX_COV_ENTRIES:
        raise _TooLarge(total)
    e1 = np.repeat(np.arange(n * k1, dtype=np.int64), cnt)
    first = np.cumsum(cnt) - cnt
    e2 = o2[np.repeat(lo, cnt) + (np.arange(total, dtype=np.int64) - np.repeat(first, cnt))]
    row = e1 // max(k1, 1)
    per_row = np.bincount(row, minlength=n)
    P = int(per_row.max()) if n and total else 0
    col = np.arange(total, dtype=np.int64) - (np.cumsum(per_row) - per_row)[row]
    ii = np.zeros((n, P), dtype=np.int64)
    jj = np.zeros((n, P), dtype=np.int64)
    cc = np.full((n, P), plan.det.zero, dtype=np.int64)
    va, vb = v1.ravel()[e1], v2.ravel()[e2]
    ii[row, col] = e1 % max(k1, 1)
    jj[row, col] = e2 % max(k2, 1)
    cc[row, col] = tb["flat"][tb["start"][va] + tb["loc"][va] * tb["dim"][va] + tb["loc"][vb]]
    return ii, jj, cc


class _TooLarge(Exception):
    """More covariance entries than MAX_COV_ENTRIES would be needed."""


def _pairs_index(plan: Plan, t: Template, d1: int, d2: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    key = f"pairs {d1} {d2}"
    if t.parent is not None and t.rows is not None:  # computed once on the whole template, then sliced
        i, j, c = _pairs_index(plan, t.parent, d1, d2)
        return i[t.rows], j[t.rows], c[t.rows]
    got = t.data.get(key)
    if got is None:
        got = _block_pairs(plan, t.data["dirs"][d1]["vars"], t.data["dirs"][d2]["vars"])
        t.data[key] = got
    return got  # type: ignore[no-any-return]


def _scale_terms(c: np.ndarray, sd: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """2**E = the power of two of max |c_i sd_i| per row, and u = c sd 2**-E, without forming c * sd."""
    mc, ec = np.frexp(c)
    ms, es = np.frexp(sd)
    um, ue = mc * ms, ec + es
    if k == 1:  # one term: u is its mantissa
        return np.where(um[:, 0] != 0, ue[:, 0], 0), um
    E = np.max(np.where(um != 0, ue, -(1 << 30)), axis=1)
    E[E == -(1 << 30)] = 0
    return E, np.ldexp(um, np.maximum(ue - E[:, None], -2200))


def _scaled_ratio(t: np.ndarray, c: np.ndarray | float, E: np.ndarray) -> np.ndarray:
    """(t / c) * 2**-E without intermediate overflow or underflow (powers of two are exact)."""
    mt, et = np.frexp(t)
    mc, ec = np.frexp(c)
    return np.ldexp(mt / mc, np.minimum(np.maximum(et - ec - E, -2200), 2200))  # type: ignore[no-any-return]


# --- evaluation ----------------------------------------------------------------------------

class _Eval:
    """Evaluates one template for a batch of value tables (candidates x instances, flattened)."""

    def __init__(self, plan: Plan, t: Template, vals: np.ndarray, notes: set[str]) -> None:
        self.plan, self.t, self.notes = plan, t, notes
        self.B, size = vals.shape
        self.flat = vals.reshape(-1)
        self.off = np.arange(self.B) * size
        self.n = self.B * t.atom_ids.shape[0]
        self.thr = self.g(t.data["thr"])
        self.coef = self.g(t.data["coef"])
        self._moments: dict[int, dict[str, np.ndarray]] = {}
        self._err = np.zeros(0)  # the last standardisation's rounding bound (see standard_err)
        self.bad = np.zeros(self.n, dtype=bool)  # rows whose inputs cannot be trusted: they get [0, 1]
        if np.isnan(self.thr).any() or not np.isfinite(self.coef).all():
            self.flag(np.isnan(self.thr) | ~np.isfinite(self.coef), "a comparison's coefficient or threshold is NaN "
                      "or infinite")

    def flag(self, bad: np.ndarray, what: str, pos: int | None = None) -> None:
        """Rows (or (rows, positions)) where an input of the bound is out of range: noted, then widened."""
        if bad.ndim == 2:
            cols = np.flatnonzero(bad.any(axis=0))
            bad = np.asarray(bad.any(axis=1))
            pos = int(cols[0]) if len(cols) else pos
        if not bad.any():
            return
        self.bad |= bad
        row = int(np.flatnonzero(bad)[0]) % self.t.atom_ids.shape[0]
        atom = self.plan.atoms[self.t.atom_ids[row, pos if pos is not None else 0]]
        line = self.plan.ir.nodes[atom.node].span.line
        self.notes.add(f"line {line}: {what} at these parameter values; the bound there is widened to [0, 1]")

    def g(self, idx: np.ndarray) -> np.ndarray:
        """Gather det values for index arrays whose first axis is the instance."""
        if self.B == 1:
            return self.flat[idx]
        tiled = idx[None] + self.off.reshape((-1,) + (1,) * idx.ndim)
        return self.flat[tiled].reshape((self.B * idx.shape[0],) + idx.shape[1:])

    def moments(self, dn: int) -> dict[str, np.ndarray]:
        """A Gaussian direction sum_i c_i Z_i, computed scale-free: with s_i the sd of Z_i and 2**E the
        power of two of max |c_i s_i|, the direction is  pt + 2**E (mean + sd U)  with U standard normal,
        u_i = c_i s_i 2**-E in [-1, 1], mean = sum u_i m_i / s_i and sd^2 = sum u_i u_j corr_ij
        (pt: the terms with s_i = 0). No product of two raw magnitudes is ever formed."""
        got = self._moments.get(dn)
        if got is not None:
            return got
        info = self.t.data["dirs"][dn]
        pos = info["pos"]
        cmv = self.g(info["cmv"])
        k = cmv.shape[1] // 3
        c, m, var = cmv[:, :k], cmv[:, k:2 * k], cmv[:, 2 * k:]
        ab = np.abs(cmv)
        mx = ab.max()
        clean = bool(mx < 1e100 and (var >= 0).all())  # (NaN fails the first test)
        # moderate magnitudes (the common case): no scaling needed, products stay far from under/overflow
        moderate = clean and bool(np.where(ab == 0, 1.0, ab).min() > 1e-100)
        if not clean:
            clean = bool(np.isfinite(mx) and (var >= 0).all())
        if not clean:  # (errors are ignored here: run() evaluates under np.errstate(all="ignore"))
            self.flag(~np.isfinite(m).all(axis=1), "a Gaussian mean is NaN or infinite", pos)
            self.flag(~(var >= 0).all(axis=1) | ~np.isfinite(var).all(axis=1),
                      "a Gaussian variance is negative, NaN or infinite", pos)
            self.flag(~np.isfinite(c).all(axis=1), "a coefficient is NaN or infinite", pos)
            var = np.where(np.isfinite(var) & (var > 0), var, 0.0)
            c = np.where(np.isfinite(c), c, 0.0)
            m = np.where(np.isfinite(m), m, 0.0)
        sd = np.sqrt(var)
        if moderate:
            E = np.zeros(self.n, dtype=np.int64)
            u = c * sd
        else:
            E, u = _scale_terms(c, sd, k)
        live = sd > 0
        has_pt = not bool(live.all())
        uz = u * (m / sd if not has_pt else np.where(live, m / np.where(live, sd, 1.0), 0.0))
        if not moderate and not np.isfinite(uz).all():  # m / sd overflowed where u underflowed (0 * inf)
            uz = np.where(u != 0, np.nan_to_num(uz, nan=0.0), 0.0)
        mean = uz[:, 0] if k == 1 else np.sum(uz, axis=1)
        absmean = np.abs(mean) if k == 1 else np.sum(np.abs(uz), axis=1)
        pt = np.sum(np.where(live, 0.0, c * m), axis=1) if has_pt else np.zeros(self.n)
        if not moderate and not (np.isfinite(mean).all() and np.isfinite(pt).all()):
            self.flag(~(np.isfinite(mean) & np.isfinite(pt)), "a Gaussian mean overflows", pos)
            mean, pt, absmean = (np.where(np.isfinite(v), v, 0.0) for v in (mean, pt, absmean))
        out = {"E": E, "pt": pt, "mean": mean, "u": u, "s": sd, "absmean": absmean, "has_pt": has_pt,
               "moderate": moderate,
               "gamma": (c.shape[1] + 4) * 2.3e-16}
        try:
            if u.shape[1] == 1:
                r = u[:, 0] * u[:, 0]
            elif moderate and self.B == 1:  # c^T S c directly: every product is within 1e+-300
                ii, jj, cc = _pairs_index(self.plan, self.t, dn, dn)
                rows = np.arange(self.n)[:, None] * k
                r = np.sum(c.ravel().take(rows + ii) * c.ravel().take(rows + jj) * self.g(cc), axis=1)
            else:
                r = self._corr_terms(dn, dn, out, out)
        except _TooLarge as e:
            self.flag(np.ones(self.n, dtype=bool), f"the variance needs {e.args[0]:,} covariance entries "
                      f"(limit {MAX_COV_ENTRIES:,})", pos)
            r = np.zeros(self.n)
        if u.shape[1] > 1 and not (r >= -CORR_TOL * np.maximum(1.0, np.sum(u * u, axis=1))).all():
            self.flag(~(r >= -CORR_TOL * np.maximum(1.0, np.sum(u * u, axis=1))),
                      "a covariance is not positive semidefinite", pos)
        out["sd"] = np.sqrt(np.maximum(r, 0.0))
        if self.bad.any():
            out["sd"][self.bad] = 1.0  # widened rows: any finite value, the result is replaced
        self._moments[dn] = out
        return out

    def _corr_terms(self, d1: int, d2: int, m1: dict[str, np.ndarray], m2: dict[str, np.ndarray]) -> np.ndarray:
        """sum over covariance entries of u1_i u2_j corr_ij (a covariance in the scaled units)."""
        ii, jj, cc = _pairs_index(self.plan, self.t, d1, d2)
        if ii.shape[1] == 0:
            return np.zeros(self.n)
        cc = self.g(cc)
        k1, k2 = m1["s"].shape[1], m2["s"].shape[1]
        if self.B > 1:
            ii, jj = np.tile(ii, (self.B, 1)), np.tile(jj, (self.B, 1))
        rows = np.arange(self.n)[:, None]
        fi, fj = rows * k1 + ii, rows * k2 + jj  # flat positions: one take per array
        si, sj = m1["s"].ravel().take(fi), m2["s"].ravel().take(fj)
        ok = (si > 0) & (sj > 0)
        rho = np.where(ok, cc / np.where(ok, si, 1.0) / np.where(ok, sj, 1.0), 0.0)
        if not (np.abs(rho) <= 1.0 + CORR_TOL).all():
            self.flag(~(np.abs(rho) <= 1.0 + CORR_TOL) & ok, "a correlation is outside [-1, 1] (the covariance is "
                      "not valid)", self.t.data["dirs"][d1]["pos"])
            rho = np.where(np.isnan(rho), 0.0, rho)
        rho = np.minimum(np.maximum(rho, -1.0), 1.0)
        return np.sum(m1["u"].ravel().take(fi) * m2["u"].ravel().take(fj) * rho, axis=1)  # type: ignore[no-any-return]

    def corr(self, d1: int, d2: int) -> np.ndarray | None:
        """The correlation of two directions; None when it would cost too many covariance entries."""
        m1, m2 = self.moments(d1), self.moments(d2)
        try:
            cov = self._corr_terms(d1, d2, m1, m2)
        except _TooLarge:
            self.notes.add(f"a correlation needed more than {MAX_COV_ENTRIES:,} covariance entries: "
                           "those parts were combined with Frechet bounds")
            return None
        r = cov / m1["sd"] / m2["sd"]
        return np.minimum(np.maximum(np.where(np.isnan(r), 0.0, r), -1.0), 1.0)

    def standard(self, dn: int, x: np.ndarray, c: np.ndarray | float = 1.0) -> np.ndarray:
        """(x / c - mean) / sd of direction dn for thresholds x of  c * Z  (broadcast on the first axis)."""
        return self.standard_err(dn, x, c)[0]

    def standard_err(self, dn: int, x: np.ndarray, c: np.ndarray | float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """The standardised thresholds h and, per threshold, a bound on the probability that the rounding
        error of h can move. h is a difference of terms as large as |x/c| / sd and |mean| / sd: when the
        threshold or the mean is far from the sd's scale (ill-conditioned), h is known only to +-delta with
        delta = dc + gamma |h|, dc = gamma (|x/c| + sum |u_i m_i / s_i|) / sd. The mass within delta of h is
        at most delta * phi(|h| - delta) <= 0.41 dc + 0.5 gamma (max of x phi(x / 2) < 0.5), so that is
        subtracted (no exp needed; for well-conditioned h it is far below SLACK)."""
        mo = self.moments(dn)
        ex = (slice(None),) + (None,) * (np.ndim(x) - 1)
        E, mean, sd = mo["E"][ex], mo["mean"][ex], mo["sd"][ex]
        # E = 0 everywhere: plain division (an overflow to inf or underflow to 0 there is beyond any sd's scale)
        a = (x / c if not isinstance(c, float) or c != 1.0 else x) if mo["moderate"] else _scaled_ratio(x, c, E)
        if mo["has_pt"]:
            b = _scaled_ratio(mo["pt"][ex], 1.0, E)
            a = a - b
            big = np.abs(a) + 2 * np.abs(b)
        else:
            big = np.abs(a)
        h = (a - mean) / sd
        dc = mo["gamma"] * (big + mo["absmean"][ex]) / sd
        err = np.where(np.isfinite(dc) & (sd > 0), 0.41 * dc + 0.5 * mo["gamma"], 0.0)
        if np.max(err, initial=0.0) > SLACK:  # it matters: the exact form (thresholds deep in a tail move no mass)
            ah = np.abs(h)
            delta = dc + mo["gamma"] * ah
            tight = delta * np.exp(-0.5 * np.maximum(ah - delta, 0.0) ** 2) * 0.3989422804014327
            err = np.where(np.isfinite(tight), np.minimum(err, tight), err)
        return h, err

    def point(self, dn: int) -> np.ndarray:
        """The value of direction dn where its sd is 0 (a point mass)."""
        mo = self.moments(dn)
        if mo["moderate"]:
            return mo["pt"] + mo["mean"]  # type: ignore[no-any-return]
        with np.errstate(all="ignore"):
            return mo["pt"] + np.ldexp(mo["mean"], np.clip(mo["E"], -2200, 2200))  # type: ignore[no-any-return]

    def unstandard(self, dn: int, r: np.ndarray) -> np.ndarray:
        """Direction values at standardised positions r (n, ...)."""
        mo = self.moments(dn)
        ex = (slice(None),) + (None,) * (r.ndim - 1)
        with np.errstate(all="ignore"):
            return mo["pt"][ex] + np.ldexp(mo["mean"][ex] + mo["sd"][ex] * r, np.clip(mo["E"], -2200, 2200)[ex])  # type: ignore[no-any-return]

    def run(self) -> tuple[np.ndarray, np.ndarray]:
        """The template's (p_lo, q_lo); rows with untrusted inputs (or, as a last guard, NaN) get (0, 0)."""
        with np.errstate(all="ignore"):
            p, q = self.ev(self.t.shape)
            nan = np.isnan(p) | np.isnan(q)
        if nan.any() and not self.bad[nan].all():
            self.notes.add("a bound evaluated to NaN; that part is widened to [0, 1]")
        drop = self.bad | nan
        if drop.any():
            p, q = np.where(drop, 0.0, p), np.where(drop, 0.0, q)
        return np.minimum(np.maximum(p, 0.0), 1.0), np.minimum(np.maximum(q, 0.0), 1.0)

    # formula -> (p_lo, q_lo)
    def ev(self, f: Formula) -> tuple[np.ndarray, np.ndarray]:
        tag = f[0]
        if tag == "det":
            v = self.g(self.t.det_ids[:, f[1]]) != 0
            return v.astype(float), (~v).astype(float)
        if tag == "not":
            quick = self.fast(f)
            if quick is not None:
                return quick
            p, q = self.ev(f[1])
            return q, p
        if tag == "atom":
            return self.joint(f)
        comps = self.components(f)
        parts = [self.ev(c[0]) if len(c) == 1 else self.joint((tag, c)) for c in comps]
        return _independent(tag, parts)

    def components(self, f: Formula) -> list[list[Formula]]:
        """The independent groups of an and/or node's children (fixed per template, see _partition)."""
        return [[f[1][i] for i in g] for g in f[2]]

    def _literal(self, f: Formula) -> tuple[int, bool] | None:
        """(atom position, negated) when f is a Gaussian atom or its negation with a strict/weak order op."""
        neg = False
        if f[0] == "not":
            f, neg = f[1], True
        if f[0] != "atom":
            return None
        a = self.plan.atoms[self.t.atom_ids[0, f[1]]]
        if a.kind != "gauss" or a.op not in ("lt", "le", "gt", "ge"):
            return None
        return f[1], neg

    def _standard(self, p: int, neg: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The literal as  U < g  with U standard normal: (g, sign of U relative to Z, ok mask)."""
        a = self.plan.atoms[self.t.atom_ids[0, p]]
        dn = self.t.dirs[p]
        c, t = self.coef[:, p], self.thr[:, p]
        below = a.op in ("lt", "le")
        if neg:
            below = not below
        # literal: c*Z below/above t, i.e. U below/above (t/c - m)/s for c > 0 (flipped for c < 0)
        z, err = self.standard_err(dn, t, c)
        sd = self.moments(dn)["sd"]
        eps = np.sign(c) * (1.0 if below else -1.0)  # U = eps * (Z - m)/s
        g = z * eps
        self._err = err
        return g, eps, (sd > 0) & (c != 0) & np.isfinite(g)

    def fast(self, f: Formula) -> tuple[np.ndarray, np.ndarray] | None:
        """One Gaussian literal (Phi), or the and/or of two on different directions (one BVN call)."""
        lit = self._literal(f)
        if lit is not None:
            g, _, ok = self._standard(*lit)
            if not np.all(ok):
                return None
            e = self._err + SLACK
            return np.maximum(special.ndtr(g) - e, 0.0), np.maximum(special.ndtr(-g) - e, 0.0)
        if f[0] not in ("and", "or") or len(f[1]) != 2:
            return None
        l1, l2 = self._literal(f[1][0]), self._literal(f[1][1])
        if l1 is None or l2 is None or self.t.dirs[l1[0]] == self.t.dirs[l2[0]]:
            return None
        if f[0] == "or":  # P(A or B) = 1 - P(not A and not B)
            l1, l2 = (l1[0], not l1[1]), (l2[0], not l2[1])
        g1, e1, ok1 = self._standard(*l1)
        err1 = self._err
        g2, e2, ok2 = self._standard(*l2)
        err = err1 + self._err + SLACK  # Pr(X < h, Y < k) moves by at most phi * |dh| + phi * |dk|
        if not np.all(ok1 & ok2):
            return None  # a point mass: the general path handles it
        rc = self.corr(self.t.dirs[l1[0]], self.t.dirs[l2[0]])
        if rc is None:
            return None
        r = rc * e1 * e2
        # one BVN call: where P(A and B) may exceed 1/2, compute its complement
        # P(not A or not B) = P(not A) + P(not B) - P(not A and not B) directly, so neither side loses digits.
        # Near |r| = 1 the value is bracketed (see bvn_bracket) and each side takes its sound end.
        small = np.minimum(g1, g2) <= 0.0
        sgn = np.where(small, 1.0, -1.0)
        f_lo, f_hi = bvn_bracket(sgn * g1, sgn * g2, r)
        na, nb = special.ndtr(-g1), special.ndtr(-g2)
        both = np.where(small, f_lo, 1.0 - (na + nb - f_lo))
        neither = np.where(small, 1.0 - f_hi, na + nb - f_hi)
        p, q = np.maximum(both - err, 0.0), np.maximum(neither - err, 0.0)
        return (p, q) if f[0] == "and" else (q, p)

    def joint(self, f: Formula) -> tuple[np.ndarray, np.ndarray]:
        """A formula whose atoms all depend on each other's draws."""
        quick = self.fast(f)
        if quick is not None:
            return quick
        pos = formula_atoms(f)
        kinds = {self.plan.atoms[self.t.atom_ids[0, p]].kind for p in pos}
        dirs = sorted({self.t.dirs[p] for p in pos})
        if kinds <= {"gauss", "other"} and len(dirs) == 1 and len(pos) <= EXACT_1D_MAX_ATOMS:
            return self.exact_1d(f, pos, dirs[0])
        if kinds == {"gauss"} and len(dirs) == 2:
            k1 = sum(1 for p in pos if self.t.dirs[p] == dirs[0])
            if (k1 + 1) * (len(pos) - k1 + 1) <= EXACT_2D_MAX_CELLS:
                return self.exact_2d(f, pos, dirs[0], dirs[1])
        if kinds == {"bern"} and len(pos) == 1:
            p = self.g(self.t.data["dirs"][dirs[0]]["p"])
            with np.errstate(invalid="ignore"):
                self.flag(~((p >= 0) & (p <= 1)), "a Bernoulli probability is outside [0, 1] or NaN", pos[0])
            p = np.clip(np.nan_to_num(p), 0, 1)
            return p, 1 - p
        if f[0] == "atom":
            a = self.plan.atoms[self.t.atom_ids[0, f[1]]]
            self.notes.add(f"line {self.plan.ir.nodes[a.node].span.line}: no certified bound for this comparison "
                           f"({a.reason or 'not affine in the draws'}); it contributes [0, 1]")
            z = np.zeros(self.n)
            return z, z
        if f[0] == "not":
            p, q = self.joint(f[1])
            return q, p
        parts = [self.ev(c) for c in f[1]]
        self.notes.add("dependent sub-formulas over several directions were combined with Frechet bounds")
        return _frechet(f[0], parts)

    def _atom_truth(self, f: Formula, truth: dict[int, np.ndarray], shape: tuple[int, ...]) -> np.ndarray:
        tag = f[0]
        if tag == "atom":
            return truth[f[1]]
        if tag == "det":
            v = self.g(self.t.det_ids[:, f[1]]) != 0
            return np.broadcast_to(v.reshape((-1,) + (1,) * (len(shape) - 1)), shape)
        if tag == "not":
            return ~self._atom_truth(f[1], truth, shape)
        vals = [self._atom_truth(c, truth, shape) for c in f[1]]
        return np.logical_and.reduce(vals) if tag == "and" else np.logical_or.reduce(vals)

    def _compare(self, p: int, z: np.ndarray) -> np.ndarray:
        a = self.plan.atoms[self.t.atom_ids[0, p]]
        c = self.coef[:, p].reshape((-1,) + (1,) * (z.ndim - 1))
        t = self.thr[:, p].reshape((-1,) + (1,) * (z.ndim - 1))
        lhs = c * z
        return {"lt": np.less, "le": np.less_equal, "gt": np.greater, "ge": np.greater_equal,
                "eq": np.equal, "ne": np.not_equal}[a.op](lhs, t)

    def _breaks(self, pos: list[int]) -> np.ndarray:
        with np.errstate(all="ignore"):
            b = self.thr[:, pos] / self.coef[:, pos]
        b = np.where(np.isfinite(b), b, 0.0)
        return np.sort(b, axis=1)

    def exact_1d(self, f: Formula, pos: list[int], dn: int) -> tuple[np.ndarray, np.ndarray]:
        info = self.t.data["dirs"][dn]
        b = self._breaks(pos)  # (n, k) sorted break points in the variable's units
        n, k = b.shape
        span = np.abs(b).max(axis=1, keepdims=True) + 1.0
        mids = np.concatenate([b[:, :1] - span, (b[:, :-1] + b[:, 1:]) / 2, b[:, -1:] + span], axis=1)
        reps = np.concatenate([mids, b], axis=1)  # k+1 open intervals, then k points
        truth = {p: self._compare(p, reps) for p in pos}
        val = self._atom_truth(f, truth, reps.shape)
        lt, le, gt, ge = self._cdfs(info, b)
        err = np.sum(self._err, axis=1) if info["kind"] == "gauss" else 0.0  # rounding of the breaks
        # open intervals: (-inf, b0), (b0, b1), ..., (b_{k-1}, inf); points b_j
        lo_le = np.concatenate([np.zeros((n, 1)), le], axis=1)
        hi_lt = np.concatenate([lt, np.ones((n, 1))], axis=1)
        lo_gt = np.concatenate([np.ones((n, 1)), gt], axis=1)
        hi_ge = np.concatenate([ge, np.zeros((n, 1))], axis=1)
        upper_tail = lo_le > 0.5
        interval = np.where(upper_tail, lo_gt - hi_ge, hi_lt - lo_le)
        point = np.minimum(le - lt, ge - gt) if k else np.zeros((n, 0))
        if k > 1:  # a repeated break point is one point: count its mass once
            repeat = np.concatenate([np.zeros((n, 1), dtype=bool), b[:, 1:] == b[:, :-1]], axis=1)
            point = np.where(repeat, 0.0, point)
        mass = np.maximum(np.concatenate([interval, np.maximum(point, 0.0)], axis=1), 0.0)
        p_lo = np.sum(mass * val, axis=1) - err
        q_lo = np.sum(mass * ~val, axis=1) - err
        return np.maximum(p_lo - SLACK, 0.0), np.maximum(q_lo - SLACK, 0.0)

    def _cdfs(self, info: dict[str, Any], x: np.ndarray) -> tuple[np.ndarray, ...]:
        """Pr(U < x), Pr(U <= x), Pr(U > x), Pr(U >= x) for the direction's variable."""
        if info["kind"] == "gauss":
            dn = info["pos_dir"] if "pos_dir" in info else self.t.dirs[info["pos"]]
            mo = self.moments(dn)
            h, self._err = self.standard_err(dn, x)
            if mo["sd"].all():  # no point masses
                cdf, sf = special.ndtr(h), special.ndtr(-h)
                return cdf, cdf, sf, sf
            s = mo["sd"][:, None]
            m = self.point(dn)[:, None]
            cdf = np.where(s > 0, special.ndtr(h), (m <= x).astype(float))
            cdf_lt = np.where(s > 0, cdf, (m < x).astype(float))
            sf = np.where(s > 0, special.ndtr(-h), (m > x).astype(float))
            sf_ge = np.where(s > 0, sf, (m >= x).astype(float))
            return cdf_lt, cdf, sf, sf_ge
        fam = info["family"]
        prm = self.g(info["params"])
        with np.errstate(invalid="ignore"):
            valid = (prm >= 0) if fam == "poisson" else (prm > 0)
            self.flag(~(valid & np.isfinite(prm)).all(axis=1), f"a {fam} parameter is out of range, NaN or infinite",
                      info["pos"])
        if fam == "poisson":
            lam = prm[:, 0:1]
            fl = np.floor(x)
            le = np.where(x >= 0, special.pdtr(np.maximum(fl, 0), lam), 0.0)
            gt = np.where(x >= 0, special.pdtrc(np.maximum(fl, 0), lam), 1.0)
            cm1 = np.ceil(x) - 1
            lt = np.where(cm1 >= 0, special.pdtr(np.maximum(cm1, 0), lam), 0.0)
            ge = np.where(cm1 >= 0, special.pdtrc(np.maximum(cm1, 0), lam), 1.0)
            return lt, le, gt, ge
        if fam == "beta":
            a, bb = prm[:, 0:1], prm[:, 1:2]
            xc = np.clip(x, 0.0, 1.0)
            cdf = special.betainc(a, bb, xc)
            sf = special.betainc(bb, a, 1 - xc)
        elif fam == "gamma":
            k, r = prm[:, 0:1], prm[:, 1:2]
            xc = np.maximum(x, 0.0) * r
            cdf = special.gammainc(k, xc)
            sf = special.gammaincc(k, xc)
        else:  # exponential
            r = prm[:, 0:1]
            xc = np.maximum(x, 0.0) * r
            cdf = -np.expm1(-xc)
            sf = np.exp(-xc)
        return cdf, cdf, sf, sf

    def exact_2d(self, f: Formula, pos: list[int], d1: int, d2: int) -> tuple[np.ndarray, np.ndarray]:
        s1 = self.moments(d1)["sd"]
        s2 = self.moments(d2)["sd"]
        r = self.corr(d1, d2)
        if r is None:
            parts = [self.ev(c) for c in f[1]] if f[0] in ("and", "or") else None
            if parts is None:
                z = np.zeros(self.n)
                return z, z
            return _frechet(f[0], parts)
        ok = (s1 > 0) & (s2 > 0) & (np.abs(r) < 1 - 1e-12)
        p1 = [p for p in pos if self.t.dirs[p] == d1]
        p2 = [p for p in pos if self.t.dirs[p] == d2]
        b1, err1 = self.standard_err(d1, self._breaks(p1))
        b2, err2 = self.standard_err(d2, self._breaks(p2))
        err = np.sum(err1, axis=1) + np.sum(err2, axis=1)  # a break line moved by delta moves <= phi * delta
        b1 = np.nan_to_num(b1, posinf=0.0, neginf=0.0)
        b2 = np.nan_to_num(b2, posinf=0.0, neginf=0.0)
        n = self.n

        def reps(b: np.ndarray) -> np.ndarray:
            span = np.abs(b).max(axis=1, keepdims=True) + 1.0
            return np.concatenate([b[:, :1] - span, (b[:, :-1] + b[:, 1:]) / 2, b[:, -1:] + span], axis=1)

        r1, r2 = reps(b1), reps(b2)  # (n, k1+1), (n, k2+1)
        z1 = self.unstandard(d1, r1[:, :, None])
        z2 = self.unstandard(d2, r2[:, None, :])
        shape = (n, r1.shape[1], r2.shape[1])
        truth = {p: np.broadcast_to(self._compare(p, z1), shape) for p in p1}
        truth.update({p: np.broadcast_to(self._compare(p, z2), shape) for p in p2})
        val = self._atom_truth(f, truth, shape)
        inf = np.full((n, 1), np.inf)
        g1 = np.concatenate([-inf, b1, inf], axis=1)
        g2 = np.concatenate([-inf, b2, inf], axis=1)
        H = np.broadcast_to(g1[:, :, None], (n, g1.shape[1], g2.shape[1]))
        K = np.broadcast_to(g2[:, None, :], (n, g1.shape[1], g2.shape[1]))
        R = np.broadcast_to(r[:, None, None], H.shape)
        F = bvn_lower(H, K, R)
        mass = F[:, 1:, 1:] - F[:, :-1, 1:] - F[:, 1:, :-1] + F[:, :-1, :-1]
        mass = np.maximum(mass, 0.0)
        p_lo = np.sum(mass * val, axis=(1, 2))
        q_lo = np.sum(mass * ~val, axis=(1, 2))
        if not np.all(ok):
            self.notes.add("a degenerate (zero-variance or perfectly correlated) pair was bounded by [0, 1]")
        p_lo = np.where(ok, np.maximum(p_lo - err - SLACK, 0.0), 0.0)
        q_lo = np.where(ok, np.maximum(q_lo - err - SLACK, 0.0), 0.0)
        return p_lo, q_lo


def _independent(tag: str, parts: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """AND / OR of independent parts, each given as (p_lo, q_lo)."""
    if len(parts) == 1:
        return parts[0]
    P = np.stack([p for p, _ in parts])
    Q = np.stack([q for _, q in parts])
    if tag == "or":
        P, Q = Q, P
    # AND: p = prod p_i ; q = 1 - prod(1 - q_i), kept accurate near 0
    p_lo = np.prod(P, axis=0)
    with np.errstate(divide="ignore"):
        q_lo = -np.expm1(np.sum(np.log1p(-np.minimum(Q, 1.0)), axis=0))
    q_lo = np.clip(q_lo, 0.0, 1.0)
    return (p_lo, q_lo) if tag == "and" else (q_lo, p_lo)


def _frechet(tag: str, parts: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    P = np.stack([p for p, _ in parts])
    Q = np.stack([q for _, q in parts])
    if tag == "or":
        P, Q = Q, P
    # AND: Pr >= 1 - sum Pr(not part);  Pr(not AND) >= max Pr(not part)
    p_lo = np.maximum(0.0, 1.0 - np.sum(1.0 - P, axis=0))
    q_lo = np.max(Q, axis=0)
    return (p_lo, q_lo) if tag == "and" else (q_lo, p_lo)


# --- the whole program ---------------------------------------------------------------------

@dataclass
class Gather:
    """Where each formula's result sits: per template, the rows to take and the slots to put them in."""

    parts: list[tuple[int, np.ndarray, np.ndarray]]
    size: int

    @staticmethod
    def of(where: list[tuple[int, int]], slots: list[int] | None = None, size: int | None = None) -> Gather:
        by_t: dict[int, tuple[list[int], list[int]]] = defaultdict(lambda: ([], []))
        for k, (ti, row) in enumerate(where):
            by_t[ti][0].append(row)
            by_t[ti][1].append(slots[k] if slots is not None else k)
        parts = [(ti, np.array(rows, dtype=np.int64), np.array(dest, dtype=np.int64))
                 for ti, (rows, dest) in sorted(by_t.items())]
        return Gather(parts, size if size is not None else len(where))

    def apply_needed(self, plan: Plan, templates: list[Template], vals: np.ndarray, notes: set[str],
                     need: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Like apply, but only the slots with need[slot] are evaluated; the others get (0, 0),
        which is always a valid pair of lower bounds."""
        B = vals.shape[0]
        p = np.zeros((B, self.size))
        q = np.zeros((B, self.size))
        for ti, rows, dest in self.parts:
            sel = need[dest]
            if not sel.any():
                continue
            if sel.all():
                t, rows_t, dest_t = templates[ti], rows, dest
            else:
                t = templates[ti].subset(rows[sel])
                rows_t, dest_t = np.arange(int(sel.sum())), dest[sel]
            pr, qr = _Eval(plan, t, vals, notes).run()
            p[:, dest_t] = pr.reshape(B, -1)[:, rows_t]
            q[:, dest_t] = qr.reshape(B, -1)[:, rows_t]
        return p, q

    def apply(self, results: list[tuple[np.ndarray, np.ndarray]], B: int) -> tuple[np.ndarray, np.ndarray]:
        """(B, size) arrays of p_lo and q_lo."""
        p = np.zeros((B, self.size))
        q = np.zeros((B, self.size))
        for ti, rows, dest in self.parts:
            p[:, dest] = results[ti][0].reshape(B, -1)[:, rows]
            q[:, dest] = results[ti][1].reshape(B, -1)[:, rows]
        return p, q


@dataclass
class BoundPlan:
    """What a query reads: independent components of conjuncts and how each is bounded.

    A component is evaluated whole (templates, exact where possible), on a grid (non-affine atoms over at most
    two Gaussian dimensions), by the angular Hunter bound (planar), or by Hunter's bound along the chain of
    consecutive conjuncts (also the fallback for a planar component whose plane is singular).
    """

    plan: Plan
    comp_members: list[list[int]]  # conjunct indices of each component
    comp_formulas: list[Formula]
    single: list[Template]  # templates of the components evaluated whole
    whole_gather: Gather
    single_comp: np.ndarray  # one-conjunct whole components ...
    single_conj: np.ndarray  # ... and their conjunct (for --explain)
    conj_templates: list[Template]  # conjuncts of chained and planar components
    conj_gather: Gather
    pair_templates: list[Template]  # consecutive pairs of those conjuncts
    pair_gather: Gather
    pair_a: np.ndarray  # first conjunct of each pair
    pair_b: np.ndarray  # second conjunct of each pair
    chains: list[tuple[int, np.ndarray, np.ndarray]]  # (component, its conjuncts, its pairs)
    has_chain: bool  # some component is chained and not planar
    planar: dict[int, dict[str, Any]]  # planar components: their index arrays
    grids: dict[int, list[int]]  # grid components: their Gaussian variables


def independent_groups(draws: list[Any]) -> list[list[int]]:
    """Indices grouped so that no two groups share a draw (union-find), in order of first member."""
    parent = list(range(len(draws)))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    owner: dict[int, int] = {}
    for i, ds in enumerate(draws):
        for d in ds:
            if d in owner:
                parent[find(i)] = find(owner[d])
            else:
                owner[d] = i
    groups: dict[int, list[int]] = defaultdict(list)
    for i in range(len(draws)):
        groups[find(i)].append(i)
    return list(groups.values())


def build_bound_plan(plan: Plan) -> BoundPlan:
    conj = [f for f, _ in plan.conjuncts]
    draws = [frozenset().union(*(plan.atoms[a].draws for a in formula_atoms(f))) for f in conj]
    members = independent_groups(draws)
    kinds = []
    comp_formulas: list[Formula] = []
    pairs: list[tuple[int, int]] = []
    pair_comp = []
    planar_infos: dict[int, dict[str, Any]] = {}
    from .grid import grid_vars

    grids: dict[int, list[int]] = {}
    for ci, mem in enumerate(members):
        cf: Formula = conj[mem[0]] if len(mem) == 1 else ("and", [conj[i] for i in mem])
        comp_formulas.append(cf)
        atom_ids = formula_atoms(cf)
        atoms = [plan.atoms[a] for a in atom_ids]
        if any(a.kind == "opaque" for a in atoms):
            gv = grid_vars(plan, cf, atom_ids)
            if gv is not None:  # not affine, but over at most two Gaussian dimensions: integrate on a grid
                kinds.append("grid")
                grids[ci] = gv
                continue
        dirs = {_dir_key(a) for a in atoms}
        one_dim = len(dirs) == 1 and all(a.kind in ("gauss", "other") for a in atoms) \
            and len(atoms) <= EXACT_1D_MAX_ATOMS
        planar = _planar_info(plan, [conj[i] for i in mem]) if len(mem) > 1 and not one_dim else None
        if len(mem) == 1 or one_dim:
            kinds.append("whole")
        elif planar is not None:
            kinds.append("planar")
            planar_infos[ci] = planar
            for a, b in zip(mem, mem[1:]):  # the source-order chain: a fallback for singular planes
                pairs.append((a, b))
                pair_comp.append(ci)
        else:
            kinds.append("chain")
            for a, b in zip(mem, mem[1:]):
                pairs.append((a, b))
                pair_comp.append(ci)
    whole = [comp_formulas[i] for i, k in enumerate(kinds) if k == "whole"]
    single, single_where = make_templates(plan, whole)
    chained = sorted({i for ci, k in enumerate(kinds) if k in ("chain", "planar") for i in members[ci]})
    conj_templates, cw = make_templates(plan, [conj[i] for i in chained])
    pair_templates, pair_where = make_templates(plan, [("or", [conj[a], conj[b]]) for a, b in pairs])
    whole_ids = [i for i, k in enumerate(kinds) if k == "whole"]
    singles = [(ci, m[0]) for ci, m in enumerate(members) if len(m) == 1 and kinds[ci] == "whole"]
    single_comp, single_conj = (np.array(v, dtype=np.int64) for v in zip(*singles)) if singles else \
        (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
    pc = np.array(pair_comp, dtype=np.int64)
    chains = [(ci, np.array(members[ci], dtype=np.int64), np.flatnonzero(pc == ci))
              for ci, k in enumerate(kinds) if k in ("chain", "planar")]
    return BoundPlan(
        plan, members, comp_formulas, single, Gather.of(single_where, whole_ids, len(members)), single_comp,
        single_conj, conj_templates, Gather.of(cw, chained, len(conj)), pair_templates, Gather.of(pair_where),
        np.array([x for x, _ in pairs], dtype=np.int64), np.array([y for _, y in pairs], dtype=np.int64),
        chains, "chain" in kinds, planar_infos, grids)


def _planar_info(plan: Plan, formulas: list[Formula]) -> dict[str, Any] | None:
    """Index arrays when every conjunct is one Gaussian literal over the same two Gaussian variables."""
    atoms, negs = [], []
    for f in formulas:
        g = nnf(f)
        neg = g[0] == "not"
        if neg:
            g = g[1]
        if g[0] != "atom":
            return None
        a = plan.atoms[g[1]]
        if a.kind != "gauss" or a.op not in ("lt", "le", "gt", "ge"):
            return None
        atoms.append(a)
        negs.append(neg)
    vars_ = sorted({v for a in atoms for v, _ in a.lin})
    if len(vars_) != 2:
        return None
    zero = plan.det.zero
    coef = np.array([[dict(a.lin).get(v, zero) for v in vars_] for a in atoms], dtype=np.int64)
    below = np.array([(a.op in ("lt", "le")) != neg for a, neg in zip(atoms, negs)])
    return {
        "coef": coef, "thr": np.array([a.threshold for a in atoms], dtype=np.int64),
        "eps": np.where(below, 1.0, -1.0),
        "mean": np.array([plan.bases[v].mean for v in vars_], dtype=np.int64),
        "cov": np.array([[_cov_node(plan, v1, v2) for v2 in vars_] for v1 in vars_], dtype=np.int64),
    }


def _planar_bounds(info: dict[str, Any], vals: np.ndarray) -> tuple[np.ndarray, ...]:
    """Bounds for a conjunction of Gaussian literals in one 2-D Gaussian space.

    Hunter's bound along the conjuncts sorted by angle in the whitened plane (the cycle of angular
    neighbours minus its weakest edge: a spanning tree, and nearly the best one for half-planes),
    and for the upper bound the best single or neighbouring-pair failure. Returns p_lo, q_lo, the
    per-conjunct failure probabilities, and a mask of the value tables where the plane is degenerate.
    """
    B = vals.shape[0]
    c = vals[:, info["coef"]]  # (B, n, 2)
    t = vals[:, info["thr"]]  # (B, n)
    mu = vals[:, info["mean"]]  # (B, 2)
    S = vals[:, info["cov"]]  # (B, 2, 2)
    # scale-free: sd s_k of each variable, their correlation rho, and per conjunct u = c s 2**-E with
    # 2**E the power of two of max |c_k s_k|; the whitened normal is w = L^T u with L L^T = [[1, rho], [rho, 1]].
    # For moderate magnitudes (all in [1e-100, 1e100] or 0; the common case) E = 0 and u = c s directly.
    with np.errstate(all="ignore"):
        ab = np.abs(np.concatenate([c.reshape(B, -1), S.reshape(B, -1), mu, t], axis=1))
        moderate = bool(np.all((ab < 1e100) & ((ab > 1e-100) | (ab == 0))))
        good = np.all(np.isfinite(S.reshape(B, -1)), axis=1) & np.all(np.isfinite(mu), axis=1) \
            & np.all(np.isfinite(c.reshape(B, -1)), axis=1) & ~np.any(np.isnan(t), axis=1)
        good &= (S[:, 0, 0] > 0) & (S[:, 1, 1] > 0)
        s = np.sqrt(np.where(good[:, None], np.stack([S[:, 0, 0], S[:, 1, 1]], axis=1), 1.0))
        rho = S[:, 0, 1] / s[:, 0] / s[:, 1]
        good &= np.abs(rho) < 1.0 - 1e-10
        rho = np.where(good, rho, 0.0)
        if moderate:
            E = np.zeros(t.shape, dtype=np.int64)
            u = c * s[:, None, :]
        else:
            mc, ec = np.frexp(np.where(good[:, None, None], c, 0.0))
            ms, es = np.frexp(s)
            um, ue = mc * ms[:, None, :], ec + es[:, None, :]
            nz = um != 0
            E = np.where(nz.any(axis=2), np.max(np.where(nz, ue, -(1 << 30)), axis=2), 0)  # (B, n)
            u = np.ldexp(um, np.maximum(ue - E[..., None], -2200))
        zm = np.where(good[:, None], mu / s, 0.0)  # standardised means
        w = np.stack([u[..., 0] + rho[:, None] * u[..., 1], np.sqrt(1 - rho * rho)[:, None] * u[..., 1]], axis=2)
        sd = np.sqrt(np.sum(w * w, axis=2))
        good &= np.all(sd > 0, axis=1)
        sd = np.where(sd > 0, sd, 1.0)
        eps = info["eps"][None, :]
        v = eps[..., None] * w / sd[..., None]
        A, uz = (t if moderate else _scaled_ratio(t, 1.0, E)), u * zm[:, None, :]
        g = eps * (A - np.sum(uz, axis=2)) / sd  # success: v . xi < g
        good &= ~np.any(np.isnan(g), axis=1)
        g = np.where(good[:, None], g, 0.0)
        # rounding of g when the threshold or the mean is far from the sd's scale (see _Eval.standard_err)
        gamma = 3e-15  # the whitening adds a few roundings to those of _Eval.standard_err
        gerr = (0.41 * gamma) * (np.abs(A) + np.sum(np.abs(uz), axis=2)) / sd + 0.5 * gamma
        gerr = 3.0 * np.sum(np.where(good[:, None] & np.isfinite(gerr), gerr, 0.0), axis=1)  # q_i and pairs move
    q = special.ndtr(-g)
    order = np.argsort(np.arctan2(v[..., 1], v[..., 0]), axis=1)
    vs = np.take_along_axis(v, order[..., None], axis=1)
    gs = np.take_along_axis(g, order, axis=1)
    qs = np.take_along_axis(q, order, axis=1)
    gb, qb = np.roll(gs, -1, axis=1), np.roll(qs, -1, axis=1)
    r = np.sum(vs * np.roll(vs, -1, axis=1), axis=2)
    lo, hi = bvn_bracket(-gs, -gb, r)  # Pr(both fail), bracketed soundly as |r| -> 1
    lo = np.maximum(lo - SLACK, 0.0)
    n = q.shape[1]
    tree = np.sum(lo, axis=1) - np.min(lo, axis=1) if n > 1 else np.zeros(B)
    u_fail = np.minimum(1.0, np.maximum(np.sum(q, axis=1) - tree, np.max(q, axis=1)))
    l_fail = np.max(q, axis=1)
    if n > 1:
        l_fail = np.maximum(l_fail, np.max(qs + qb - hi, axis=1))
    p_lo = np.maximum(0.0, 1.0 - u_fail - gerr - SLACK)
    q_lo = np.maximum(0.0, l_fail - gerr - SLACK)
    return p_lo, q_lo, np.minimum(q + gerr[:, None], 1.0), ~good


@dataclass
class BoundResult:
    lower: float
    upper: float
    fail_upper: float  # 1 - lower, computed directly (keeps digits when lower is near 1)
    method: str
    notes: list[str]
    conjunct_fail: np.ndarray  # per conjunct: an upper bound on Pr(that conjunct fails)


@dataclass
class BatchBounds:
    lower: np.ndarray
    upper: np.ndarray
    fail_upper: np.ndarray
    method: str
    notes: list[str]
    conjunct_fail: np.ndarray  # (B, conjuncts)


def _eval_templates(plan: Plan, templates: list[Template], vals: np.ndarray,
                    notes: set[str]) -> list[tuple[np.ndarray, np.ndarray]]:
    return [_Eval(plan, t, vals, notes).run() for t in templates]


def _one_minus_prod_1m(q: np.ndarray) -> np.ndarray:
    """1 - prod(1 - q) along the last axis, accurate when the q are tiny."""
    with np.errstate(divide="ignore"):
        return -np.expm1(np.sum(np.log1p(-np.minimum(q, 1.0)), axis=-1))


def compute_bounds(bp: BoundPlan, vals: np.ndarray) -> BoundResult:
    b = compute_bounds_batch(bp, vals[None, :])
    return BoundResult(float(b.lower[0]), float(b.upper[0]), float(b.fail_upper[0]), b.method, b.notes,
                       b.conjunct_fail[0])


def compute_bounds_batch(bp: BoundPlan, vals: np.ndarray) -> BatchBounds:
    """Bounds for B value tables at once: vals has shape (B, det table size)."""
    plan = bp.plan
    B = vals.shape[0]
    notes: set[str] = set(plan.cut_notes)
    comp_p, comp_q = bp.whole_gather.apply(_eval_templates(plan, bp.single, vals, notes), B)
    conj_fail = np.full((B, len(plan.conjuncts)), np.nan)
    if len(bp.single_comp):
        conj_fail[:, bp.single_conj] = 1.0 - comp_p[:, bp.single_comp]
    methods = set()
    if bp.single:
        methods.add("exact" if not notes else "partial")
    planar: dict[int, tuple[np.ndarray, ...]] = {}
    for ci, info in bp.planar.items():
        planar[ci] = _planar_bounds(info, vals)
        methods.add("hunter-angular")
    need_chain = bp.has_chain or any(bool(np.any(r[3])) for r in planar.values())
    if need_chain:
        cp, cq = bp.conj_gather.apply(_eval_templates(plan, bp.conj_templates, vals, notes), B)
        a, b = bp.pair_a, bp.pair_b
        # a pair can only tighten the bound by Pr(both fail) <= min(q_a, q_b): skip the negligible ones
        need = np.any(np.minimum(1.0 - cp[:, a], 1.0 - cp[:, b]) > PAIR_NEGLIGIBLE, axis=0)
        pp, pq = bp.pair_gather.apply_needed(plan, bp.pair_templates, vals, notes, need)
    for ci, mem, sel in bp.chains:
        if ci in planar and not np.any(planar[ci][3]):
            continue
        q_hi = 1.0 - cp[:, mem]
        # Hunter: Pr(union of failures) <= sum q_i - sum over the chain of Pr(both fail)
        u_fail = np.sum(q_hi, axis=1) - np.sum(pq[:, sel], axis=1)
        u_fail = np.minimum(1.0, np.maximum(u_fail, np.max(q_hi, axis=1)))
        # lower bounds on the union: any single failure, any pair's union
        l_fail = np.max(cq[:, mem], axis=1)
        if len(sel):
            l_fail = np.maximum(l_fail, np.max(cq[:, a[sel]] + cq[:, b[sel]] - (1.0 - pp[:, sel]), axis=1))
        comp_p[:, ci] = np.maximum(0.0, 1.0 - u_fail - SLACK)
        comp_q[:, ci] = np.maximum(0.0, l_fail - SLACK)
        conj_fail[:, mem] = q_hi
        if ci not in planar:
            methods.add("hunter-chain")
    if bp.grids:
        from .grid import grid_bounds

        for ci, gv in bp.grids.items():
            for row in range(B):
                comp_p[row, ci], comp_q[row, ci] = grid_bounds(plan, bp.comp_formulas[ci], gv, vals[row], notes)
        methods.add("grid")
    for ci, (pl, ql, qs, degenerate) in planar.items():
        mem = np.array(bp.comp_members[ci], dtype=np.int64)
        comp_p[:, ci] = np.where(degenerate, comp_p[:, ci], pl)
        comp_q[:, ci] = np.where(degenerate, comp_q[:, ci], ql)
        conj_fail[:, mem] = np.where(degenerate[:, None], conj_fail[:, mem], qs)
    # independent components multiply
    lower = np.prod(comp_p, axis=1)
    fail_lo = _one_minus_prod_1m(comp_q)
    upper = 1.0 - fail_lo
    fail_upper = _one_minus_prod_1m(1.0 - comp_p)
    if plan.negated:  # the program is an OR: the conjuncts were its negated disjuncts
        lower, upper = 1.0 - upper, 1.0 - lower
        fail_upper = 1.0 - lower
    # last line of defence (every input was range-checked above): never NaN, never outside [0, 1]
    with np.errstate(invalid="ignore"):
        nan_lo, nan_hi = np.isnan(lower), np.isnan(upper) | np.isnan(fail_upper)
    if nan_lo.any() or nan_hi.any():
        notes.add("the bound arithmetic produced NaN; the interval is widened (lower 0 / upper 1 there)")
        lower, upper = np.where(nan_lo, 0.0, lower), np.where(nan_hi, 1.0, upper)
        fail_upper = np.where(nan_lo | np.isnan(fail_upper), 1.0 - lower, fail_upper)
    lower = np.clip(lower, 0.0, 1.0)
    upper = np.clip(np.maximum(upper, lower), 0.0, 1.0)
    fail_upper = np.clip(fail_upper, 0.0, 1.0)
    hunter = sorted(m for m in methods if m.startswith("hunter"))
    if hunter or "grid" in methods:
        method = " + ".join(hunter + (["grid"] if "grid" in methods else [])) + (" x exact" if "exact" in methods else "")
    else:
        method = "exact" if not notes else "frechet"
    if notes and "partial" not in method:
        method += " (widened)"
    return BatchBounds(lower, upper, fail_upper, method, sorted(notes), conj_fail)
