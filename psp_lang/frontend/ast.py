"""The abstract syntax tree: frozen dataclasses built by parse.py, each with a span."""

from __future__ import annotations

from dataclasses import dataclass

from ..source import Span


@dataclass(frozen=True)
class TypeRef:
    """A written type: a base type, and for an array its dimensions."""

    base: str  # "bool" | "int" | "double"
    dims: tuple[Expr | None, ...] | None  # None: scalar; (None,): double[]; (10, 2): double[10, 2]
    span: Span

    def __str__(self) -> str:
        if self.dims is None:
            return self.base
        return self.base + "[" + ", ".join(_dim_text(d) for d in self.dims) + "]"


def _dim_text(d: object) -> str:
    if d is None:
        return ""
    if isinstance(d, Num):
        return str(d.value)
    if isinstance(d, Name):
        return d.id
    return "..."


# --- expressions ---------------------------------------------------------------------------

@dataclass(frozen=True)
class Num:
    """A number literal (`is_int` tells an int from a double)."""

    value: int | float
    is_int: bool
    span: Span


@dataclass(frozen=True)
class BoolLit:
    """A boolean literal: `true` or `false` (also `True`, `False`)."""

    value: bool
    span: Span


@dataclass(frozen=True)
class Name:
    """A use of a variable or parameter by name."""

    id: str
    span: Span


@dataclass(frozen=True)
class Unary:
    """A prefix operator applied to one operand."""

    op: str  # "-" | "+" | "!"
    operand: Expr
    span: Span


@dataclass(frozen=True)
class Binary:
    """An infix operator applied to two operands."""

    op: str  # + - * / % < <= > >= == != && ||
    left: Expr
    right: Expr
    span: Span
    op_span: Span


@dataclass(frozen=True)
class Index:
    """An array element: `base[i]` or `base[i, j]`."""

    base: Expr
    indices: tuple[Expr, ...]
    span: Span


@dataclass(frozen=True)
class Call:
    """A call of a function, built-in or distribution by name."""

    func: str
    args: tuple[Expr, ...]
    span: Span
    func_span: Span


@dataclass(frozen=True)
class Member:
    """``x.Length`` (and ``x.GetLength(d)`` when ``args`` is not None)."""

    base: Expr
    name: str
    args: tuple[Expr, ...] | None
    span: Span
    name_span: Span


Expr = Num | BoolLit | Name | Unary | Binary | Index | Call | Member


# --- statements ----------------------------------------------------------------------------

@dataclass(frozen=True)
class VarDecl:
    """A variable declaration, with an optional initial value (`tilde` when written with `~`)."""

    type: TypeRef
    name: str
    init: Expr | None
    tilde: bool
    span: Span
    name_span: Span


@dataclass(frozen=True)
class Assign:
    """An assignment to a variable or array element, plain, compound or a draw (`~`)."""

    target: str
    indices: tuple[Expr, ...]  # () for a plain variable
    op: str  # "=" | "~" | "+=" | "-=" | "*=" | "/="
    value: Expr
    span: Span
    target_span: Span


@dataclass(frozen=True)
class For:
    """A bounded for loop: loop variable, start, condition, step and body."""

    var: str
    declared: bool
    var_span: Span
    start: Expr
    cond: Expr
    step_op: str  # "+=" | "-="
    step: Expr
    body: Stmt
    span: Span
    head_span: Span


@dataclass(frozen=True)
class Return:
    """The return statement that ends a function."""

    value: Expr
    span: Span


@dataclass(frozen=True)
class Block:
    """A braced sequence of statements."""

    stmts: tuple[Stmt, ...]
    span: Span


Stmt = VarDecl | Assign | For | Return | Block


@dataclass(frozen=True)
class Param:
    """A function parameter: its type and name."""

    type: TypeRef
    name: str
    span: Span
    name_span: Span


@dataclass(frozen=True)
class Function:
    """A function definition: return type, name, parameters and body."""

    ret: TypeRef
    name: str
    params: tuple[Param, ...]
    body: Block
    span: Span
    name_span: Span


@dataclass(frozen=True)
class Program:
    """A whole source file: its functions in order."""

    functions: tuple[Function, ...]
    span: Span


def dump(node: object, indent: int = 0) -> str:
    """A deterministic, indented print of an AST (``pspc compile --emit ast``)."""
    pad = "  " * indent
    if isinstance(node, tuple):
        return "".join(dump(n, indent) for n in node)
    if isinstance(node, TypeRef):
        return f"{pad}type {node}\n"
    name = type(node).__name__
    fields = getattr(node, "__dataclass_fields__", {})
    span = getattr(node, "span", None)
    loc = f" @{span.line}:{span.col}" if span is not None else ""
    scalars = []
    children = []
    for f in fields:
        if f in ("span", "op_span", "func_span", "name_span", "target_span", "var_span", "head_span"):
            continue
        v = getattr(node, f)
        if isinstance(v, (str, int, float, bool)) or v is None:
            scalars.append(f"{f}={v!r}")
        elif isinstance(v, tuple) and all(isinstance(x, (str, int, float, bool)) or x is None for x in v):
            scalars.append(f"{f}={v!r}")
        else:
            children.append((f, v))
    out = f"{pad}{name}{loc} " + " ".join(scalars) + "\n"
    for f, v in children:
        if isinstance(v, tuple):
            out += f"{pad}  {f}:\n" + dump(v, indent + 2)
        else:
            out += f"{pad}  {f}:\n" + dump(v, indent + 2)
    return out
