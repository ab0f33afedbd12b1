"""Distribution arguments computed from the parameters: the value table in, a located error out when a
draw's deterministic argument breaks its family's rules (``distributions``) or is not finite.

Random arguments (hierarchical draws) are not checked here: the sampler counts runs that draw invalid
parameters, and the bound engine does not measure such draws exactly.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .. import diagnostics as D
from ..distributions import DRAW_OPS, covariance_problem, family_of_op
from ..ir.program import RANDOM, IRProgram, Node
from ..source import SourceFile

MAX_ERRORS = 5  # reported at once


@dataclass(frozen=True)
class DrawGroup:
    """The draws of one op whose arguments are (at least partly) deterministic."""

    op: str
    ids: np.ndarray  # draw node ids
    cols: list[np.ndarray]  # per argument: its node in the value table (the constant-0 slot where random)
    det: list[np.ndarray]  # per argument: whether it is deterministic


def draw_groups(ir: IRProgram, zero: int) -> list[DrawGroup]:
    """The draws whose arguments the value table holds, grouped by op (built once per plan); ``zero`` is the
    value table's constant-0 slot (``DetEval.zero``), read in place of a random argument."""
    groups: dict[str, list[int]] = {}
    for n in ir.nodes:
        if n.op in DRAW_OPS:
            det = [ir.nodes[a].level != RANDOM for a in n.args]
            if all(det) or (n.op != "mvn" and any(det)):
                groups.setdefault(n.op, []).append(n.id)
    out = []
    for op, ids in groups.items():
        if op == "mvn":
            out.append(DrawGroup(op, np.array(ids), [], []))
            continue
        arity = len(ir.nodes[ids[0]].args)
        dets = [np.array([ir.nodes[ir.nodes[i].args[j]].level != RANDOM for i in ids]) for j in range(arity)]
        cols = [np.where(d, [ir.nodes[i].args[j] for i in ids], zero) for j, d in enumerate(dets)]
        out.append(DrawGroup(op, np.array(ids), cols, dets))
    return out


@dataclass(frozen=True)
class QuickCheck:
    """Every draw argument check of a plan as a few whole-array operations (built once per plan): ``ok``
    says True when every argument is valid; when it says False, ``check`` finds and words the problem.
    It accepts only what ``check`` accepts: finite arguments inside the families' rules, and covariances
    that are symmetric, finite and (by a 1x1 or 2x2 test, or Cholesky) positive definite."""

    finite: np.ndarray  # every deterministic argument of a non-mvn draw
    rules: list[tuple[Callable[[np.ndarray], np.ndarray], np.ndarray]]  # a rule's test and its arguments
    mvn: list[tuple[np.ndarray, np.ndarray]]  # per mvn draw: its mean nodes and its (k, k) covariance nodes
    cols: np.ndarray  # finite, then each rule's arguments: the one gather of ``ok``
    cuts: list[tuple[Callable[[np.ndarray], np.ndarray], int, int]]  # per rule: its test, its span in cols

    @staticmethod
    def of(ir: IRProgram, groups: list[DrawGroup]) -> QuickCheck:
        """The quick check of a plan's draw groups."""
        finite: list[np.ndarray] = []
        rules: list[tuple[Callable[[np.ndarray], np.ndarray], np.ndarray]] = []
        mvn: list[tuple[np.ndarray, np.ndarray]] = []
        for g in groups:
            if g.op == "mvn":
                for i in g.ids:
                    n = ir.nodes[int(i)]
                    k = n.dim
                    mvn.append((np.array(n.args[:k], dtype=np.int64),
                                np.array(n.args[k:], dtype=np.int64).reshape(k, k)))
                continue
            fam = family_of_op(g.op)
            assert fam is not None, g.op
            finite += [c[d] for c, d in zip(g.cols, g.det)]
            rules += [(r.ok, g.cols[r.index][g.det[r.index]]) for r in fam.rules]
        cat = np.concatenate(finite).astype(np.int64) if finite else np.zeros(0, dtype=np.int64)
        kept = [(ok, c.astype(np.int64)) for ok, c in rules if len(c)]
        ends = np.cumsum([len(cat)] + [len(c) for _, c in kept]).tolist()
        cuts = [(ok, ends[j], ends[j + 1]) for j, (ok, _) in enumerate(kept)]
        return QuickCheck(cat, kept, mvn, np.concatenate([cat] + [c for _, c in kept]), cuts)

    def ok(self, v: np.ndarray) -> bool:
        """Whether every draw argument in the value table v (1-d) is valid (False: ask ``check`` why).
        The finite test and the rules read one gather (the same values as a gather each); they are
        comparisons, isfinite and the rules' own errstate, which warn of nothing: the errstate is the mvn
        tests' (products of the covariance's entries)."""
        x = v.take(self.cols)
        if len(self.finite) and not np.isfinite(x[:len(self.finite)]).all():
            return False
        for test, start, end in self.cuts:
            if not test(x[start:end]).all():
                return False
        if not self.mvn:
            return True
        with np.errstate(all="ignore"):
            for mean, cov in self.mvn:
                S = v.take(cov)
                if not (np.isfinite(v.take(mean)).all() and np.isfinite(S).all() and np.array_equal(S, S.T)):
                    return False
                k = len(mean)
                if k == 1:
                    good = S[0, 0] > 0
                elif k == 2:
                    good = S[0, 0] > 0 and S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0] > 0
                else:
                    try:
                        np.linalg.cholesky(S)
                        good = True
                    except np.linalg.LinAlgError:
                        good = False
                if not good:
                    return False
        return True


def _arg_words(name: str) -> str:
    return name if len(name) == 1 else f"the {name}"


def check(ir: IRProgram, groups: list[DrawGroup], vals: np.ndarray, source: SourceFile | None) -> None:
    """Raise a CompileError naming each draw (and the parameter it came from) whose arguments are invalid."""
    errors: list[D.Diagnostic] = []
    for g in groups:
        if g.op == "mvn":
            errors.extend(_check_mvn(ir, g, vals))
            continue
        fam = family_of_op(g.op)
        assert fam is not None, g.op
        nonfinite = False
        for j, pname in enumerate(fam.params):
            v = vals[g.cols[j]]
            bad = ~np.isfinite(v) & g.det[j]
            if np.any(bad):
                i = int(np.argmax(bad))
                errors.append(_arg_error(ir, int(g.cols[j][i]), ir.nodes[int(g.ids[i])],
                                         D.nonfinite_dist_arg(_arg_words(pname), float(v[i]))))
                nonfinite = True
        if nonfinite:
            continue
        for r in fam.rules:
            v = vals[g.cols[r.index]]
            with np.errstate(invalid="ignore"):
                bad = ~r.ok(v) & g.det[r.index]
            if np.any(bad):
                i = int(np.argmax(bad))
                errors.append(_arg_error(ir, int(g.cols[r.index][i]), ir.nodes[int(g.ids[i])],
                                         f"{r.message}, found {v[i]:g}"))
    if errors:
        raise D.CompileError(errors[:MAX_ERRORS], source)


def _check_mvn(ir: IRProgram, g: DrawGroup, vals: np.ndarray) -> list[D.Diagnostic]:
    errors = []
    for i in g.ids:
        n = ir.nodes[int(i)]
        k = n.dim
        mean = vals[list(n.args[:k])]
        if not np.isfinite(mean).all():
            j = int(np.argmin(np.isfinite(mean)))
            errors.append(_arg_error(ir, n.args[j], n, D.nonfinite_dist_arg(f"component {j} of the mean",
                                                                             float(mean[j]))))
            continue
        problem = covariance_problem(vals[list(n.args[k:])].reshape(k, k))
        if problem:
            errors.append(_arg_error(ir, n.args[k], n, problem))
    return errors


def check_batch(ir: IRProgram, groups: list[DrawGroup], vals: np.ndarray, source: SourceFile | None,
                idx: list[int]) -> None:
    """The batch form of ``check``: vector checks over the rows, then the exact error for the first bad one
    (``idx`` numbers the rows in the caller's batch)."""
    bad_rows = np.zeros(len(vals), dtype=bool)
    for g in groups:
        if g.op == "mvn":
            for i in g.ids:
                n = ir.nodes[int(i)]
                k = n.dim
                bad_rows |= ~np.all(np.isfinite(vals[:, list(n.args[:k])]), axis=1)
                S = vals[:, list(n.args[k:])].reshape(-1, k, k)
                sym_ok = np.all(S == np.transpose(S, (0, 2, 1)), axis=(1, 2)) & np.all(np.isfinite(S), axis=(1, 2))
                try:
                    np.linalg.cholesky(np.where(sym_ok[:, None, None], S, np.eye(k)))
                    bad_rows |= ~sym_ok
                except np.linalg.LinAlgError:
                    bad_rows[:] = True  # some matrix is only semidefinite, or not at all: check one by one
            continue
        fam = family_of_op(g.op)
        assert fam is not None, g.op
        for c, d in zip(g.cols, g.det):
            bad_rows |= np.any(~np.isfinite(vals[:, c]) & d, axis=1)
        with np.errstate(invalid="ignore"):
            for r in fam.rules:
                bad_rows |= np.any(~r.ok(vals[:, g.cols[r.index]]) & g.det[r.index], axis=1)
    for row in np.flatnonzero(bad_rows):
        try:
            check(ir, groups, vals[row], source)
        except D.CompileError as e:
            e.diagnostics = [D.Diagnostic(d.code, d.severity, d.span, d.message,
                                          d.notes + (D.in_candidate(idx[row]),), d.help, d.file)
                             for d in e.diagnostics]
            raise


def _arg_error(ir: IRProgram, arg: int, draw: Node, msg: str) -> D.Diagnostic:
    w = ir.nodes[arg].witness
    param = ir.nodes[w].param.name if w >= 0 and ir.nodes[w].op == "param" else None
    fam = family_of_op(draw.op)
    return D.invalid_dist_value(draw.span, f"{fam.name if fam else draw.op}: {msg}",
                                D.draw_origin(param, ir.context_text(draw.ctx)))
