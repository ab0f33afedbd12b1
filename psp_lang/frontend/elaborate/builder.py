"""IR node building: operations on node ids in, deduplicated, constant-folded and simplified IR nodes out.

Also counts every operation against the unroll limit (``tick``), and drops the nodes the output does not
read once the program is elaborated (``compact``).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

from ... import diagnostics as D
from ...distributions import DRAW_OPS
from ...ir.program import CONST, DET, RANDOM, Attr, Node, ParamRef
from ...operators import FoldError, fold_value
from ...source import Span
from .state import State
from .values import Fatal

_SIMPLIFIED = frozenset(("and", "or", "not", "add", "sub", "mul", "div"))  # the ops ``simplify`` may rewrite
_SYMBOL = {"add": "+", "sub": "-", "mul": "*", "div": "/", "idiv": "/", "mod": "%"}


class Builder(State):
    """IR node building: constants, parameters and operations, folded, simplified and deduplicated."""
    def tick(self, span: Span, n: int = 1) -> None:
        """Count ``n`` operations (before doing or allocating them); stop at the limit."""
        self.ops += n
        if self.ops > self.max_unroll:
            where = D.elab_unroll_at_line(span.line, self.loop_text())
            self.error(D.unroll_limit(span, self.max_unroll, where))
            raise Fatal()

    def const(self, value: bool | int | float, ty: str) -> int:
        """The node of a constant of the given type (one node per distinct value)."""
        if ty == "int":
            value = int(value)
        elif ty == "double":
            value = float(value)
        key = (ty, value if not (isinstance(value, float) and math.isnan(value)) else "nan")
        ref = self.consts.get(key)
        if ref is None:
            ref = len(self.nodes)
            self.nodes.append(Node(ref, "const", ty, (), CONST, value, Span(1, 1, 1, 1, 0, 0, True), 0, -1))
            self.consts[key] = ref
        return ref

    def param_node(self, name: str, index: int | None, ty: str, span: Span) -> int:
        """The node of a parameter (or one element of an array parameter), one per element."""
        key = (name, index)
        ref = self.param_nodes.get(key)
        if ref is None:
            ref = len(self.nodes)
            self.nodes.append(Node(ref, "param", ty, (), DET, ParamRef(name, index), span, 0, ref))
            self.param_nodes[key] = ref
        return ref

    def node(self, op: str, ty: str, args: tuple[int, ...], span: Span, attr: Attr = None) -> int:
        """The node of an operation: a new draw, a folded constant, a simplified or a shared node."""
        if self.ops >= self.max_unroll:
            self.tick(span)  # stops here
        self.ops += 1  # (``tick``, inline)
        nodes = self.nodes
        if op in DRAW_OPS:
            ref = len(nodes)
            nodes.append(Node(ref, op, ty, args, RANDOM, attr, span, self.ctx, ref))
            self.draws.append(ref)
            return ref
        level, witness = CONST, -1
        if len(args) == 2:  # (the common case, unrolled: the first operand of the highest level gives the witness)
            n, m = nodes[args[0]], nodes[args[1]]
            if m.level > n.level:
                n = m
            if n.level > CONST:
                level, witness = n.level, n.witness
        else:
            for a in args:
                n = nodes[a]
                if n.level > level:
                    level, witness = n.level, n.witness
        if level == CONST:
            return self.const(self.fold(op, ty, [nodes[a].attr for a in args], span), ty)
        if op in _SIMPLIFIED:
            simplified = self.simplify(op, args)
            if simplified is not None:
                return simplified
        key = (op, args, attr)
        got = self.cse.get(key)
        if got is None:
            ref = len(nodes)
            nodes.append(Node(ref, op, ty, args, level, attr, span, self.ctx, witness))
            self.cse[key] = ref
            return ref
        return got

    def fold(self, op: str, ty: str, vals: list[object], span: Span) -> bool | int | float:
        """The value of an operation on constants (``operators.fold_value``: an int result must fit in 64 bits
        and a double result must be finite); where there is none, a located compile-time error."""
        try:
            return fold_value(op, ty, vals)
        except FoldError as err:
            if err.kind == "int_division_by_zero":
                raise self.fail(D.division_by_zero(span)) from None
            text = fold_text(op, vals)
            if err.kind == "domain":
                raise self.fail(D.double_domain(span, D.fold_problem(err.problem), text, self.loop_text())) from None
            if err.kind == "int_overflow":
                raise self.fail(D.int_overflow(span, text, self.loop_text())) from None
            raise self.fail(D.double_overflow(span, text, self.loop_text())) from None

    def simplify(self, op: str, args: tuple[int, ...]) -> int | None:
        """Identities that never change a value: True && x, False || x, !!x, x + 0, x * 1."""
        nodes = self.nodes
        if op in ("and", "or"):
            for a, b in ((args[0], args[1]), (args[1], args[0])):
                n = nodes[a]
                if n.op == "const":
                    if bool(n.attr) == (op == "and"):
                        return b
                    return a
            if args[0] == args[1]:
                return args[0]
        elif op == "not" and nodes[args[0]].op == "not":
            return nodes[args[0]].args[0]
        elif op in ("add", "sub") and nodes[args[1]].op == "const" and nodes[args[1]].attr == 0 \
                and nodes[args[0]].type == "double":
            return args[0]
        elif op in ("mul", "div") and nodes[args[1]].op == "const" and nodes[args[1]].attr == 1 \
                and nodes[args[0]].type == "double":
            return args[0]
        elif op == "mul" and nodes[args[0]].op == "const" and nodes[args[0]].attr == 1 \
                and nodes[args[1]].type == "double":
            return args[1]
        return None

    def draw_name(self, ref: int) -> tuple[str, Span]:
        """The label (or op) and span of the draw a random node depends on, for messages."""
        n = self.nodes[ref]
        if n.op == "elem":
            n = self.nodes[n.args[0]]
        return (n.label or n.op), n.span


def fold_text(op: str, vals: list[object]) -> str:
    """The folded operation as the user would write it, e.g. `log(-1.0)` or `4294967296 * 4294967296`."""
    texts = [repr(v) if isinstance(v, float) else str(v) for v in vals]
    if op in _SYMBOL:
        return f"{texts[0]} {_SYMBOL[op]} {texts[1]}"
    if op == "neg":
        return f"-({texts[0]})"
    return f"{op}({', '.join(texts)})"


def _checkable(nodes: list[Node], n: Node) -> bool:
    """Whether a draw's arguments are checked when the parameters are bound: they depend on parameters and on no
    draw (constant arguments were checked while elaborating; a random argument is the hierarchical model's)."""
    levels = [nodes[a].level for a in n.args]
    return DET in levels and RANDOM not in levels


def compact(nodes: list[Node], output: int, draws: Sequence[int] = ()) -> tuple[list[Node], int]:
    """Drop the nodes the output does not read, renumbering the rest in order (node ids are positions). Of
    ``draws`` (draw nodes), those whose arguments are checked when the parameters are bound are kept even if
    the output does not read them: such a draw still needs valid arguments."""
    live = bytearray(len(nodes))
    live[output] = 1
    for d in draws:
        if _checkable(nodes, nodes[d]):
            live[d] = 1
    for n in reversed(nodes):
        if n.args and live[n.id]:
            for a in n.args:
                live[a] = 1
    out = list(itertools.compress(nodes, live))
    new_id = [-1] * len(nodes)
    for k, n in enumerate(out):
        new_id[n.id] = k
    first_moved = next((k for k, n in enumerate(out) if n.id != k), len(out))
    remap = new_id.__getitem__
    for n in out[first_moved:]:  # before the first dropped node, ids (and so args and witnesses) stay
        n.id = new_id[n.id]
        if n.args:
            n.args = tuple(map(remap, n.args))
        if n.witness >= 0:
            n.witness = new_id[n.witness]
    return out, new_id[output]
