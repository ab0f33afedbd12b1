"""The IR: a straight-line, single-assignment program over parameters, constants and draws.

Built by the frontend's elaborate package, read by factor_graph.py and the inference runtime. Every
node is a scalar (one exception: a multivariate Gaussian draw, whose components
are read by ``elem`` nodes). Nodes are in topological order: a node's inputs
always have smaller ids. The op tables below are derived from ``operators.OPERATORS`` and
``distributions.FAMILIES``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

from ..distributions import DRAW_OPS, FAMILIES
from ..operators import BUILTINS as OPERATOR_BUILTINS
from ..operators import OPERATORS
from ..source import Span

CONST, DET, RANDOM = 0, 1, 2
LEVEL_NAMES = {CONST: "const", DET: "det", RANDOM: "random"}

ARITH = tuple(name for name, o in OPERATORS.items() if o.kind == "arith")  # add sub mul div idiv mod neg
COMPARE = tuple(name for name, o in OPERATORS.items() if o.kind == "compare")  # lt le gt ge eq ne
LOGIC = tuple(name for name, o in OPERATORS.items() if o.kind == "logic")  # and or not
BUILTINS = OPERATOR_BUILTINS  # name -> arity
DRAWS = DRAW_OPS  # every op that draws; a live set: distributions.register() adds to it
OPS = (("const", "param", "elem") + ARITH + COMPARE + LOGIC + tuple(BUILTINS)
       + tuple(f.op for f in FAMILIES.values()) + ("mvn",))  # the ops known when this module was imported
MAX_GRAPH_NODES = 1_000_000  # the most nodes a graph file may hold: frontend.elaborate.DEFAULT_MAX_UNROLL


class ParamRef(NamedTuple):
    """A parameter element a ``param`` node reads: the parameter's name and flat index (None: a scalar)."""

    name: str
    flat: int | None


Attr = bool | int | float | ParamRef | None  # what Node.attr holds; read it through the typed properties


@dataclass(slots=True)
class Node:
    """One IR operation. ``attr`` holds, by op: a const's ``value``, a param's ``param`` (a ParamRef),
    an elem's ``component`` j, an mvn's ``dim`` k; nothing for the others. Read it through those properties."""

    id: int
    op: str
    type: str  # "bool" | "int" | "double" (an mvn draw: "double[k]")
    args: tuple[int, ...]
    level: int  # CONST, DET (depends on parameters only) or RANDOM (depends on a draw)
    attr: Attr
    span: Span
    ctx: int  # index into IRProgram.contexts: the loop indices that produced this node
    witness: int  # a param or draw node this value depends on (-1 for constants)
    label: str = ""  # the source variable first assigned this value

    @property
    def value(self) -> bool | int | float:
        """A const node's value."""
        assert self.op == "const" and isinstance(self.attr, (bool, int, float)), self.op
        return self.attr

    @property
    def param(self) -> ParamRef:
        """The parameter element a param node reads."""
        assert self.op == "param" and isinstance(self.attr, ParamRef), self.op
        return self.attr

    @property
    def component(self) -> int:
        """The component j of its mvn draw that an elem node reads."""
        assert self.op == "elem" and isinstance(self.attr, int), self.op
        return self.attr

    @property
    def dim(self) -> int:
        """The dimension k of an mvn draw."""
        assert self.op == "mvn" and isinstance(self.attr, int), self.op
        return self.attr


@dataclass(frozen=True)
class ParamInfo:
    """An entry-function parameter as compiled: base type, shape, and for an int scalar its value."""

    name: str
    base: str  # "bool" | "int" | "double"
    shape: tuple[int, ...]  # () for a scalar
    span: Span
    value: int | None = None  # int scalars are compile-time: their value is part of the input shape

    @property
    def size(self) -> int:
        """The number of elements (1 for a scalar)."""
        n = 1
        for d in self.shape:
            n *= d
        return n


@dataclass
class IRProgram:
    """A compiled program: its parameters, nodes in topological order, output node and loop contexts."""

    source_name: str
    entry: str
    params: list[ParamInfo]
    nodes: list[Node]
    output: int
    contexts: list[tuple[tuple[str, int], ...]] = field(default_factory=lambda: [()])

    def context_text(self, ctx: int) -> str:
        """The loop indices of a context for messages, e.g. `i = 3, j = 0`."""
        return ", ".join(f"{k} = {v}" for k, v in self.contexts[ctx])

    def shape_key(self) -> tuple[tuple[str, tuple[int, ...], int | None], ...]:
        """The input shape this IR was compiled for: each parameter's name, shape and int value."""
        return tuple((p.name, p.shape, p.value) for p in self.params)

    def draws(self) -> list[Node]:
        """The draw nodes, in order."""
        return [n for n in self.nodes if n.op in DRAWS]


def draw_dependencies(prog: IRProgram) -> list[int]:
    """For each node, a bitmask (Python int) of the draw nodes it depends on."""
    masks = [0] * len(prog.nodes)
    for n in prog.nodes:
        m = 0
        for a in n.args:
            m |= masks[a]
        if n.op in DRAWS:
            m |= 1 << n.id
        masks[n.id] = m
    return masks


def _bits(mask: int) -> list[int]:
    out = []
    while mask:
        low = mask & -mask
        out.append(low.bit_length() - 1)
        mask ^= low
    return out


def format_const(value: object) -> str:
    """A constant's value as the IR text shows it."""
    if isinstance(value, bool):
        return "True" if value else "False"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def dump(prog: IRProgram) -> str:
    """A deterministic text form of the IR (``pspc compile --emit ir``)."""
    out = [f"; entry {prog.entry} from {prog.source_name}\n"]
    for p in prog.params:
        shape = "" if not p.shape else "[" + ", ".join(map(str, p.shape)) + "]"
        val = "" if p.value is None else f" = {p.value}"
        out.append(f"param {p.base}{shape} {p.name}{val}\n")
    masks = draw_dependencies(prog)
    for n in prog.nodes:
        if n.op == "const":
            rhs = f"const {format_const(n.attr)}"
        elif n.op == "param":
            name, idx = n.param
            rhs = f"param {name}[{idx}]" if idx is not None else f"param {name}"
        else:
            extra = f" #{n.attr}" if n.op == "elem" else ""
            rhs = f"{n.op} " + ", ".join(f"%{a}" for a in n.args) + extra
        info = f"{n.type} {LEVEL_NAMES[n.level]}"
        if n.level == RANDOM:
            deps = _bits(masks[n.id])
            info += " draws{" + (",".join(f"%{d}" for d in deps) if len(deps) <= 8 else f"{len(deps)} draws") + "}"
        loc = f"@{n.span.line}:{n.span.col}"
        ctx = prog.context_text(n.ctx)
        tail = loc + (f" [{ctx}]" if ctx else "") + (f" '{n.label}'" if n.label else "")
        out.append(f"%{n.id} = {rhs} : {info} {tail}\n")
    out.append(f"return %{prog.output}\n")
    return "".join(out)


def structure(prog: IRProgram) -> list[tuple[object, ...]]:
    """The IR without source positions: equal for two programs that mean the same thing."""
    return [(n.op, n.type, n.args, n.level, n.attr, prog.contexts[n.ctx]) for n in prog.nodes] + [("out", prog.output)]
