"""What elaboration computes with: a source-level value (scalar node, array of nodes, or poison) in, its type text out.

Also the limits every part of the elaborator shares, and the two exceptions that stop a statement or everything.
"""

from __future__ import annotations

from dataclasses import dataclass

from ...source import Span

DEFAULT_MAX_UNROLL = 1_000_000
ASSUMED_LENGTH = 4  # `pspc check` without shapes: unknown lengths are assumed to be this


@dataclass(slots=True)
class Scalar:
    """A scalar value: its type and the node holding it."""
    ty: str
    ref: int


@dataclass(slots=True)
class Arr:
    """An array value: element type, shape and its elements' nodes."""
    base: str
    shape: tuple[int, ...]
    elems: list[int]  # flat, row-major; -1: a parameter element not read yet
    param: str | None = None  # the entry parameter this array is, if any
    assumed: bool = False  # its shape was assumed (`check` without shapes)


class Poison:
    """The value of a variable whose statement failed: reading it abandons the reader quietly (no cascade)."""


POISON = Poison()
Value = Scalar | Arr | Poison


@dataclass(slots=True)
class Binding:
    """What a name is bound to: its value, where it was declared, whether it is a loop variable."""
    value: Value
    span: Span
    loop_var: bool = False


class Abort(Exception):
    """Abandon the current statement; its diagnostic is already recorded (or it met poison)."""


class Fatal(Exception):
    """Stop elaborating altogether (the unroll limit)."""


def type_text(v: Value) -> str:
    """The type of a value as a message shows it: `double`, `int[3, 2]`."""
    if isinstance(v, Arr):
        return f"{v.base}[{', '.join(map(str, v.shape))}]"
    if isinstance(v, Scalar):
        return v.ty
    return "an erroneous value"
