"""Monte Carlo checking: an IR, deterministic values and a seed in, an estimate with a confidence interval out.

Forward sampling over the whole program, vectorised: every random node is a
row of a (nodes x samples) array, nodes are evaluated in groups of the same
depth and operation, and samples are processed in chunks that bound memory
(a chunk's working set, values plus one step's temporaries, is at most
MAX_CHUNK_ELEMENTS doubles, 256 MB; at most MAX_SAMPLES samples, checked first).
Draws are exact, including hierarchical ones (random distribution arguments).

Invalid draws. A distribution argument may be random (or computed), so one run
can ask for, say, a Gaussian with a negative variance, a Bernoulli with p > 1,
a Beta, Gamma or Exponential parameter <= 0, a covariance that is not symmetric
positive semidefinite, or a NaN or infinite parameter (``log`` of a negative
number feeding a mean). The language defines no such distribution, so a run
that draws from one has no defined result; so does a run that asks for a draw
this sampler cannot make exactly (a Poisson rate above numpy's limit, about
9.2e18). Nothing is clamped: such a run is counted in ``invalid`` (attributed
to the first draw that went wrong) and is neither a success nor a failure. The
intervals then cover every way of assigning those runs a result: ``ci_low`` is
the Clopper-Pearson lower limit for the valid runs that returned True,
``ci_high`` the upper limit for those plus the invalid ones (each one-sided at
(1 - confidence) / 2, so the pair holds with the stated confidence).
``estimate`` is the fraction of all runs that returned True. ``notes`` say how
many runs went wrong where. ``alarm_low`` / ``alarm_high`` are the same
interval at confidence ``alarm_confidence`` (1 - 1e-9): a certified interval
disjoint from it is a bug with near certainty, not a 1-in-100 fluke.
"""

from __future__ import annotations

import sys
import time
from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np
from scipy import stats

from .. import diagnostics as D
from ..distributions import BY_OP, Family, family_of_op
from ..ir.program import RANDOM, IRProgram
from ..limits import MAX_SAMPLES
from ..operators import VEC as NP_OPS

CHUNK_ELEMENTS = 4_000_000  # the working set aimed at per chunk, in doubles (32 MB)
MAX_CHUNK_ELEMENTS = 32_000_000  # never more than this at once (256 MB), even for a huge program
MAX_SAMPLE_WORK = 2_000_000_000  # random-node evaluations per query (about 10-30 s): more samples are cut
MIN_CHUNK = 1024  # samples per chunk when MAX_CHUNK_ELEMENTS allows (fewer chunks: less per-step overhead)
ALARM_CONFIDENCE = 1 - 1e-9


@dataclass
class SamplingResult:
    """A Monte Carlo estimate of Pr(True) with its confidence interval and the alarm interval."""

    estimate: float
    ci_low: float
    ci_high: float
    samples: int
    successes: int
    confidence: float
    seed: int | None
    seconds: float
    invalid: int = 0  # runs that drew from an invalid (or undrawable) distribution: no result
    notes: list[str] = field(default_factory=list)
    alarm_low: float = 0.0  # the interval at alarm_confidence, for the cross-check with the certified bound
    alarm_high: float = 1.0
    alarm_confidence: float = ALARM_CONFIDENCE

    def to_json(self) -> dict[str, object]:
        """The sampling result as a JSON-ready dict."""
        return {"estimate": self.estimate, "ci_low": self.ci_low, "ci_high": self.ci_high, "samples": self.samples,
                "confidence": self.confidence, "seed": self.seed, "seconds": round(self.seconds, 6),
                "invalid": self.invalid, "notes": list(self.notes), "alarm_low": self.alarm_low,
                "alarm_high": self.alarm_high, "alarm_confidence": self.alarm_confidence}


def clopper_pearson(k: int, n: int, confidence: float) -> tuple[float, float]:
    """The exact two-sided binomial confidence interval for k successes in n runs."""
    alpha = 1 - confidence
    lo = 0.0 if k == 0 else float(stats.beta.ppf(alpha / 2, k, n - k + 1))
    hi = 1.0 if k == n else float(stats.beta.ppf(1 - alpha / 2, k + 1, n - k))
    return lo, hi


def interval(k: int, invalid: int, n: int, confidence: float) -> tuple[float, float]:
    """Pr(True) with `invalid` of the n runs undefined: [low limit of k, high limit of k + invalid]."""
    if n == 0:
        return 0.0, 1.0
    return clopper_pearson(k, n, confidence)[0], clopper_pearson(k + invalid, n, confidence)[1]


def check_run_arguments(samples: object, confidence: object) -> None:
    """The sampler trusts no caller: a bad count or confidence is a user error naming the limit."""
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 0:
        raise D.CompileError([D.sampling_argument("number of samples", samples, "a whole number >= 0")], None)
    if samples > MAX_SAMPLES:
        raise D.CompileError([D.too_many_samples(int(samples), MAX_SAMPLES)], None)
    if isinstance(confidence, bool) or not isinstance(confidence, (int, float, np.floating)) \
            or not 0 < float(confidence) < 1:
        raise D.CompileError([D.sampling_argument("confidence", confidence, D.expect_open_probability())], None)


class Sampler:
    """A compiled sampling plan for one IR (built once per shape)."""

    def __init__(self, ir: IRProgram) -> None:
        self.ir = ir
        # invalid runs are counted per slot: each argument of a draw, then "undrawable" (the last slot)
        self.slots = 1 + max(f.arity for f in BY_OP.values())
        nodes = ir.nodes
        self.row = np.full(len(nodes), -1, dtype=np.int64)
        rand = [n for n in nodes if n.level == RANDOM]
        for i, n in enumerate(rand):
            self.row[n.id] = i
        self.n_rows = len(rand)
        # the component nodes that read each multivariate draw: (component index, node)
        self.components: dict[int, list[tuple[int, int]]] = defaultdict(list)
        for n in rand:
            if n.op == "elem":
                self.components[n.args[0]].append((n.component, n.id))
        depth: dict[int, int] = {}
        groups: dict[tuple[int, str, tuple[bool, ...]], list[int]] = defaultdict(list)
        for n in rand:
            d = 1 + max((depth.get(a, 0) for a in n.args), default=0)
            depth[n.id] = d
            kinds = tuple(nodes[a].level == RANDOM for a in n.args)
            groups[(d, n.op, kinds if n.op != "mvn" else ())].append(n.id)
        self.steps: list[tuple[str, np.ndarray, list[np.ndarray], tuple[bool, ...]]] = []
        widest = 0  # the most doubles one step holds besides M, per sample
        for (_d, op, kinds), ids in sorted(groups.items(), key=lambda kv: kv[0][0]):
            if op == "mvn":
                for i in ids:
                    self.steps.append((op, np.array([i]), [], ()))
                    k = nodes[i].dim
                    widest = max(widest, 4 * k * k + 4 * k)
                continue
            cols = []
            for j, is_rand in enumerate(kinds):
                src = np.array([nodes[i].args[j] for i in ids])
                cols.append(self.row[src] if is_rand else src)
            self.steps.append((op, np.array(ids), cols, kinds))
            widest = max(widest, (sum(kinds) + 3) * len(ids))  # copies of random arguments, draws, masks
        self.width = self.n_rows + widest
        self.output = ir.output

    def chunk_size(self, samples: int) -> int:
        """Samples per chunk: CHUNK_ELEMENTS random values (at least MIN_CHUNK samples), and never a working
        set (values plus one step's temporaries) above MAX_CHUNK_ELEMENTS doubles."""
        chunk = max(MIN_CHUNK, CHUNK_ELEMENTS // max(1, self.n_rows))
        return max(1, min(samples, chunk, MAX_CHUNK_ELEMENTS // max(1, self.width)))

    def run(self, vals: np.ndarray, samples: int, seed: int | None, confidence: float = 0.99,
            progress: bool = False) -> SamplingResult:
        """Draw `samples` runs from the value table `vals` and estimate Pr(True) with its intervals."""
        check_run_arguments(samples, confidence)
        samples = requested = int(samples)
        if self.n_rows * samples > MAX_SAMPLE_WORK:  # bounded: the work is estimated before it is started
            samples = max(1, MAX_SAMPLE_WORK // self.n_rows)
        t0 = time.perf_counter()
        rng = np.random.default_rng(seed)
        out = self.ir.nodes[self.output]
        counts = np.zeros((self.slots, max(1, self.n_rows)), dtype=np.int64)  # invalid runs, by first bad draw
        if self.n_rows == 0:
            k = samples if vals[self.output] != 0 else 0
            bad = 0
        else:
            chunk = self.chunk_size(samples)
            k = 0
            bad = 0
            done = 0
            last = t0
            while done < samples:
                m = min(chunk, samples - done)
                result, inv = self._chunk(vals, m, rng, counts)
                if out.level != RANDOM:
                    result = np.full(m, vals[self.output] != 0)
                k += int(np.count_nonzero(result & ~inv))
                bad += int(np.count_nonzero(inv))
                done += m
                now = time.perf_counter()
                if progress and now - t0 > 1.0 and now - last > 0.2:
                    rate = done / (now - t0)
                    sys.stderr.write("\r" + D.sampling_progress(done, samples, rate, (samples - done) / rate))
                    sys.stderr.flush()
                    last = now
            if progress and time.perf_counter() - t0 > 1.0:
                sys.stderr.write("\r" + " " * 79 + "\r")
        confidence = float(confidence)
        lo, hi = interval(k, bad, samples, confidence)
        alarm = max(ALARM_CONFIDENCE, confidence)
        alo, ahi = interval(k, bad, samples, alarm)
        est = k / samples if samples else float("nan")
        notes = self._notes(counts, samples)
        if samples < requested:
            notes.insert(0, D.sampling_cut(requested, samples, self.n_rows, MAX_SAMPLE_WORK))
        return SamplingResult(est, lo, hi, samples, k, confidence, seed, time.perf_counter() - t0, bad,
                              notes, alo, ahi, alarm)

    def _notes(self, counts: np.ndarray, samples: int) -> list[str]:
        """One note per (line, distribution, what went wrong), most frequent first."""
        rand_ids = np.flatnonzero(self.row >= 0)
        agg: dict[tuple[int, str, int], list[int]] = {}
        for slot, r in zip(*np.nonzero(counts)):
            node = self.ir.nodes[int(rand_ids[r])]
            key = (node.span.line, node.op, int(slot))
            agg.setdefault(key, [0, node.id, 0])
            agg[key][0] += int(counts[slot, r])
            agg[key][2] += 1
        notes = []
        for (line, op, slot), (c, nid, n_nodes) in sorted(agg.items(), key=lambda kv: (-kv[1][0], kv[0])):
            fam = family_of_op(op)
            assert fam is not None
            if op == "mvn":
                what = D.mvn_problem(int(slot))  # the other families word theirs in distributions.Family
            else:
                what = fam.undrawable_text if slot == self.slots - 1 else fam.invalid_arg_text(int(slot))
            dist = ("an " if fam.name[0] in "AEIOU" else "a ") + fam.name
            ctx = self.ir.context_text(self.ir.nodes[nid].ctx) if n_nodes == 1 else ""
            notes.append(D.invalid_draws_note(c, samples, dist, what, line, ctx))
        return notes

    def _chunk(self, vals: np.ndarray, m: int, rng: np.random.Generator,
               counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The output of m runs, and which runs drew from an invalid distribution (counted into `counts`)."""
        M = np.empty((self.n_rows, m))
        inv = np.zeros(m, dtype=bool)
        with np.errstate(all="ignore"):
            for op, ids, cols, kinds in self.steps:
                rows = self.row[ids]
                if op == "mvn":
                    self._mvn(M, vals, int(ids[0]), m, rng, inv, counts)
                    continue
                if op == "elem":
                    continue  # filled by its mvn
                args = [M[c] if r else vals[c][:, None] for c, r in zip(cols, kinds)]
                if op in NP_OPS:
                    M[rows] = NP_OPS[op](*args)
                else:
                    M[rows] = self._draw(op, args, (len(ids), m), rng, rows, inv, counts)
        return M[self.row[self.output]] != 0 if self.row[self.output] >= 0 else np.zeros(m, dtype=bool), inv

    def _draw(self, op: str, args: list[np.ndarray], shape: tuple[int, int], rng: np.random.Generator,
              rows: np.ndarray, inv: np.ndarray, counts: np.ndarray) -> np.ndarray:
        """Draws for one group; runs whose parameters are invalid get NaN and are recorded as invalid."""
        fam = BY_OP[op]
        bads = _invalid_args(fam, args, self.slots)
        bad = None
        if any(b is not None for b in bads):
            full = [np.broadcast_to(b, shape) if b is not None else np.zeros(shape, dtype=bool) for b in bads]
            bad = np.logical_or.reduce(full)
            args = [np.where(bad, 1.0, x) for x in args]  # a harmless value; the draw is discarded
            _record(full, rows, inv, counts)
        a = [np.broadcast_to(x, shape) for x in args]
        v = np.asarray(fam.sample(rng, a, shape), dtype=np.float64)
        nan = np.isnan(v)
        if bad is not None:
            nan &= ~bad
        if nan.any():  # valid but extreme parameters the family's sampler cannot draw from
            _record([np.zeros(shape, dtype=bool)] * (self.slots - 1) + [nan], rows, inv, counts)
            bad = nan if bad is None else bad | nan
        if bad is not None:
            v[bad] = np.nan
        return v

    def _mvn(self, M: np.ndarray, vals: np.ndarray, ref: int, m: int, rng: np.random.Generator,
             inv: np.ndarray, counts: np.ndarray) -> None:
        node = self.ir.nodes[ref]
        k = node.dim
        nodes = self.ir.nodes

        def stack(ids: tuple[int, ...]) -> np.ndarray:
            if all(nodes[a].level != RANDOM for a in ids):
                return vals[list(ids)][:, None]  # (len, 1)
            return np.stack([M[self.row[a]] if nodes[a].level == RANDOM else np.full(m, vals[a]) for a in ids])

        mu = stack(node.args[:k])  # (k, m) or (k, 1)
        S = stack(node.args[k:])  # (k*k, m) or (k*k, 1)
        L, bad_cov = _sqrt_cov(S.T.reshape(-1, k, k))  # (mS, k, k), (mS,)
        bad_mu = ~np.all(np.isfinite(mu), axis=0)  # (m,) or (1,)
        bad = None
        if bad_mu.any() or bad_cov.any():
            full = [np.broadcast_to(bad_mu, (1, m)), np.broadcast_to(bad_cov, (1, m))]
            full += [np.zeros((1, m), dtype=bool)] * (self.slots - 2)
            _record(full, self.row[[ref]], inv, counts)
            bad = full[0][0] | full[1][0]
            mu = np.where(bad_mu, 0.0, mu)
        z = rng.standard_normal((k, m))
        w = mu + (L[0] @ z if L.shape[0] == 1 else np.einsum("mij,jm->im", L, z))
        if bad is not None:
            w[:, bad] = np.nan
        for j, e in self.components[ref]:
            M[self.row[e]] = w[j]


def _invalid_args(fam: Family, args: list[np.ndarray], slots: int) -> list[np.ndarray | None]:
    """Per slot (each argument, then "undrawable"), where the parameters are bad; None: nowhere."""
    checks: list[np.ndarray | None] = [None] * slots
    for j, bad in enumerate(fam.invalid_args(args)):
        checks[j] = bad
    if fam.undrawable is not None:
        with np.errstate(all="ignore"):
            checks[-1] = fam.undrawable(args)
    return [c if c is not None and c.any() else None for c in checks]


def _record(bads: list[np.ndarray], rows: np.ndarray, inv: np.ndarray, counts: np.ndarray) -> None:
    """Mark runs newly invalid in this step, each counted once at its first bad (slot, draw)."""
    flat = np.concatenate([np.broadcast_to(b, (len(rows), inv.shape[0])) for b in bads])  # (slots * g, m)
    new = flat.any(axis=0) & ~inv
    if not new.any():
        return
    first = flat[:, new].argmax(axis=0)
    g = len(rows)
    n = np.bincount(first, minlength=len(bads) * g).reshape(len(bads), g)
    for s in range(len(bads)):
        np.add.at(counts[s], rows, n[s])
    inv |= new


def _sqrt_cov(S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Square roots L (L L^T = S) of a stack of covariances, and which are invalid (their L is the identity).

    Valid: finite, symmetric to 1e-9 of the largest entry, smallest eigenvalue >= -1e-9 of it (the rule of
    ``covariance_problem``, which rejects a deterministic covariance before sampling).
    """
    n, k, _ = S.shape
    finite = np.all(np.isfinite(S), axis=(1, 2))
    S = np.where(finite[:, None, None], S, np.eye(k))
    scale = np.maximum(1.0, np.max(np.abs(S), axis=(1, 2)))
    S0, S = S, S / scale[:, None, None]  # scale-free: entries near 1e308 would overflow in S + S^T and in eigh
    sym = np.max(np.abs(S - np.transpose(S, (0, 2, 1))), axis=(1, 2)) <= 1e-9
    S = (S + np.transpose(S, (0, 2, 1))) / 2
    w, V = np.linalg.eigh(S)
    bad = ~finite | ~sym | (w[:, 0] < -1e-9)
    L = V * (np.sqrt(np.maximum(w, 0.0))[:, None, :] * np.sqrt(scale)[:, None, None])
    # variances many orders apart (diag(1e-200, 1e200)): scaled by the largest entry the small one underflows
    # to 0; there the correlation matrix's Cholesky factor, scaled back by the standard deviations, is exact
    d = np.sqrt(np.abs(np.diagonal(S0, axis1=1, axis2=2)))
    wide = ~bad & np.all(d > 0, axis=1) & (np.min(d, axis=1) < 1e-6 * np.max(d, axis=1))
    for i in np.flatnonzero(wide):
        R = (S0[i] / d[i][:, None]) / d[i][None, :]
        R = (R + R.T) / 2
        try:
            L[i] = d[i][:, None] * np.linalg.cholesky(R)
        except np.linalg.LinAlgError:
            pass  # semidefinite: the eigen-decomposition's root stands
    if bad.any():
        L[bad] = np.eye(k)
    return L, bad


def _sqrt_psd(S: np.ndarray) -> np.ndarray:
    """A square root L with L L^T = S, for a symmetric positive semidefinite S."""
    scale = max(1.0, float(np.max(np.abs(S)))) if S.size else 1.0
    return np.sqrt(scale) * _sqrt_psd_unit((S / scale + S.T / scale) / 2)


def _sqrt_psd_unit(S: np.ndarray) -> np.ndarray:
    """_sqrt_psd of a symmetric S with entries at most 1 in magnitude."""
    try:
        return np.linalg.cholesky(S)
    except np.linalg.LinAlgError:
        w, V = np.linalg.eigh(S)
        return V * np.sqrt(np.maximum(w, 0.0))
