"""Monte Carlo checking: an IR, deterministic values and a seed in, an estimate with a confidence interval out.

Forward sampling over the whole program, vectorised: every random node is a
row of a (nodes x samples) array, nodes are evaluated in groups of the same
depth and operation, and samples are processed in chunks that bound memory.
Draws are exact, including hierarchical ones (random distribution arguments).
"""

from __future__ import annotations

import sys
import time
from collections import defaultdict
from dataclasses import dataclass

import numpy as np
from scipy import stats

from ..ir.program import RANDOM, IRProgram
from .plan import NP_OPS

CHUNK_ELEMENTS = 4_000_000  # random nodes x samples held at once


@dataclass
class SamplingResult:
    estimate: float
    ci_low: float
    ci_high: float
    samples: int
    successes: int
    confidence: float
    seed: int | None
    seconds: float

    def to_json(self) -> dict[str, object]:
        return {"estimate": self.estimate, "ci_low": self.ci_low, "ci_high": self.ci_high, "samples": self.samples,
                "confidence": self.confidence, "seed": self.seed, "seconds": round(self.seconds, 6)}


def clopper_pearson(k: int, n: int, confidence: float) -> tuple[float, float]:
    alpha = 1 - confidence
    lo = 0.0 if k == 0 else float(stats.beta.ppf(alpha / 2, k, n - k + 1))
    hi = 1.0 if k == n else float(stats.beta.ppf(1 - alpha / 2, k + 1, n - k))
    return lo, hi


class Sampler:
    """A compiled sampling plan for one IR (built once per shape)."""

    def __init__(self, ir: IRProgram) -> None:
        self.ir = ir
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
                self.components[n.args[0]].append((int(n.attr), n.id))  # type: ignore[call-overload]
        depth: dict[int, int] = {}
        groups: dict[tuple[int, str, tuple[bool, ...]], list[int]] = defaultdict(list)
        for n in rand:
            d = 1 + max((depth.get(a, 0) for a in n.args), default=0)
            depth[n.id] = d
            kinds = tuple(nodes[a].level == RANDOM for a in n.args)
            groups[(d, n.op, kinds if n.op != "mvn" else ())].append(n.id)
        self.steps: list[tuple[str, np.ndarray, list[np.ndarray], tuple[bool, ...]]] = []
        for (_d, op, kinds), ids in sorted(groups.items(), key=lambda kv: kv[0][0]):
            if op == "mvn":
                for i in ids:
                    self.steps.append((op, np.array([i]), [], ()))
                continue
            cols = []
            for j, is_rand in enumerate(kinds):
                src = np.array([nodes[i].args[j] for i in ids])
                cols.append(self.row[src] if is_rand else src)
            self.steps.append((op, np.array(ids), cols, kinds))
        self.output = ir.output

    def run(self, vals: np.ndarray, samples: int, seed: int | None, confidence: float = 0.99,
            progress: bool = False) -> SamplingResult:
        t0 = time.perf_counter()
        rng = np.random.default_rng(seed)
        out = self.ir.nodes[self.output]
        if out.level != RANDOM:
            k = samples if vals[self.output] != 0 else 0
        else:
            chunk = max(256, min(samples, CHUNK_ELEMENTS // max(1, self.n_rows)))
            k = 0
            done = 0
            last = t0
            while done < samples:
                m = min(chunk, samples - done)
                k += int(np.count_nonzero(self._chunk(vals, m, rng)))
                done += m
                now = time.perf_counter()
                if progress and now - t0 > 1.0 and now - last > 0.2:
                    sys.stderr.write(f"\rsampling {done:,}/{samples:,} ({100 * done / samples:.0f}%)")
                    sys.stderr.flush()
                    last = now
            if progress and time.perf_counter() - t0 > 1.0:
                sys.stderr.write("\r" + " " * 60 + "\r")
        lo, hi = clopper_pearson(k, samples, confidence) if samples else (0.0, 1.0)
        est = k / samples if samples else float("nan")
        return SamplingResult(est, lo, hi, samples, k, confidence, seed, time.perf_counter() - t0)

    def _chunk(self, vals: np.ndarray, m: int, rng: np.random.Generator) -> np.ndarray:
        M = np.empty((self.n_rows, m))
        with np.errstate(all="ignore"):
            for op, ids, cols, kinds in self.steps:
                rows = self.row[ids]
                if op == "mvn":
                    self._mvn(M, vals, int(ids[0]), m, rng)
                    continue
                if op == "elem":
                    continue  # filled by its mvn
                args = [M[c] if r else vals[c][:, None] for c, r in zip(cols, kinds)]
                if op in NP_OPS:
                    M[rows] = NP_OPS[op](*args)
                else:
                    M[rows] = self._draw(op, args, (len(ids), m), rng)
        return M[self.row[self.output]] != 0

    def _draw(self, op: str, args: list[np.ndarray], shape: tuple[int, int], rng: np.random.Generator) -> np.ndarray:
        a = [np.broadcast_to(x, shape) for x in args]
        if op == "gaussian":
            return a[0] + np.sqrt(np.maximum(a[1], 0.0)) * rng.standard_normal(shape)
        if op == "bernoulli":
            return rng.random(shape) < a[0]
        if op == "beta":
            return rng.beta(a[0], a[1])
        if op == "gamma":
            return rng.gamma(a[0], 1.0 / a[1])
        if op == "exponential":
            return rng.exponential(1.0 / a[0])
        if op == "poisson":
            return rng.poisson(np.maximum(a[0], 0.0)).astype(float)
        raise ValueError(op)

    def _mvn(self, M: np.ndarray, vals: np.ndarray, ref: int, m: int, rng: np.random.Generator) -> None:
        node = self.ir.nodes[ref]
        k = int(node.attr)  # type: ignore[call-overload]
        arg_vals = [M[self.row[a]] if self.ir.nodes[a].level == RANDOM else np.full(m, vals[a]) for a in node.args]
        mu = np.stack(arg_vals[:k])  # (k, m)
        S = np.stack(arg_vals[k:]).reshape(k, k, m)
        z = rng.standard_normal((k, m))
        if all(self.ir.nodes[a].level != RANDOM for a in node.args[k:]):
            L = _sqrt_psd(S[:, :, 0])
            w = mu + L @ z
        else:
            Ls = np.stack([_sqrt_psd(S[:, :, i]) for i in range(m)])
            w = mu + np.einsum("mij,jm->im", Ls, z)
        for j, e in self.components[ref]:
            M[self.row[e]] = w[j]


def _sqrt_psd(S: np.ndarray) -> np.ndarray:
    """A square root L with L L^T = S, for a symmetric positive semidefinite S."""
    S = (S + S.T) / 2
    try:
        return np.linalg.cholesky(S)
    except np.linalg.LinAlgError:
        w, V = np.linalg.eigh(S)
        return V * np.sqrt(np.maximum(w, 0.0))
