"""The deterministic evaluator: parameter values in, the value of every constant and deterministic node out.

Nodes are grouped by depth and operation, so that a query costs a few numpy calls, not one per node; the
operations' meaning is ``operators.VEC``.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from ..ir.program import RANDOM
from ..operators import VEC


class DetEval:
    """Evaluates every constant and deterministic node of a node table for given parameter values."""

    def __init__(self, ops: list[str], args: list[tuple[int, ...]], levels: list[int], attrs: list[object],
                 params: dict[str, tuple[int, ...]]) -> None:
        n = len(ops)
        self.size = n + 1  # the last slot holds a constant 0 for "no such entry"
        self.zero = n
        base = np.zeros(self.size)
        depth = [0] * n
        groups: dict[tuple[int, str], list[int]] = defaultdict(list)
        param_nodes: dict[str, tuple[list[int], list[int]]] = defaultdict(lambda: ([], []))
        for i in range(n):
            op, lv = ops[i], levels[i]
            if lv == RANDOM:
                continue
            if op == "const":
                base[i] = float(attrs[i])  # type: ignore[arg-type]
            elif op == "param":
                pair = attrs[i]
                assert isinstance(pair, tuple)
                name: str = pair[0]
                idx: int | None = pair[1]
                param_nodes[name][0].append(i)
                param_nodes[name][1].append(0 if idx is None else idx)
            else:
                ai = args[i]
                if len(ai) == 2:
                    da, db = depth[ai[0]], depth[ai[1]]
                    d = 1 + (da if da > db else db)
                else:
                    d = 1 + max((depth[a] for a in ai), default=0)
                depth[i] = d
                groups[(d, op)].append(i)
        self.base = base
        self.params = {k: (np.array(v[0]), np.array(v[1])) for k, v in param_nodes.items()}
        self.steps = []
        for (_d, op), ids in sorted(groups.items()):
            arity = len(args[ids[0]])
            cols = [np.array([args[i][j] for i in ids]) for j in range(arity)]
            self.steps.append((VEC[op], np.array(ids), cols))

    def run(self, values: dict[str, np.ndarray]) -> np.ndarray:
        """The value table for one set of parameter values (run_batch's steps on one 1-d table: the same
        operations on the same numbers, with less indexing per step)."""
        vals = self.base.copy()
        for name, (ids, flat) in self.params.items():
            vals[ids] = np.asarray(values[name], dtype=np.float64).reshape(-1)[flat]
        with np.errstate(all="ignore"):
            for f, ids, cols in self.steps:
                vals[ids] = f(*[vals[c] for c in cols])
        return vals

    def run_batch(self, values: dict[str, np.ndarray], rows: int | None = None) -> np.ndarray:
        """Values for B candidates at once: each parameter has a leading batch axis; (B, size) out (B is
        ``rows`` when given: a program without parameters has no axis to read it from)."""
        B = rows if rows is not None else next(iter(values.values())).shape[0] if values else 1
        vals = np.tile(self.base, (B, 1))
        for name, (ids, flat) in self.params.items():
            vals[:, ids] = np.asarray(values[name], dtype=np.float64).reshape(B, -1)[:, flat]
        with np.errstate(all="ignore"):
            for f, ids, cols in self.steps:
                vals[:, ids] = f(*[vals[:, c] for c in cols])
        return vals

