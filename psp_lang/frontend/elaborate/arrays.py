"""Arrays: indexing and member expressions in, elements (IR node ids) or sub-arrays out.

Indices are compile-time ints checked against the shape; a parameter's elements become ``param`` nodes
only when first read.
"""

from __future__ import annotations

import math

from ... import diagnostics as D
from ...source import Span
from .. import ast as A
from .expressions import Expressions
from .values import Abort, Arr, Poison, Scalar, Value, type_text


class Arrays(Expressions):
    """Indexing and member expressions on arrays."""
    def flat_index(self, arr: Arr, indices: tuple[A.Expr, ...], span: Span) -> tuple[int, tuple[int, ...]]:
        """The row-major offset of constant indices into an array, and the shape left over."""
        if len(indices) > len(arr.shape):
            raise self.fail(D.index_count(span, len(arr.shape), len(indices)))
        flat = 0
        for d, ie in enumerate(indices):
            i = self.const_int(ie, "an array index")
            n = arr.shape[d]
            if not 0 <= i < n:
                if arr.assumed:
                    i = min(max(i, 0), n - 1)  # the real length is unknown: no error
                else:
                    raise self.fail(D.index_out_of_bounds(ie.span, i, n, d, self.loop_text()))
            flat = flat * n + i
        rest = arr.shape[len(indices):]
        return flat * math.prod(rest), rest

    def unflatten(self, arr: Arr, flat: int) -> list[int]:
        """The indices of a row-major offset into an array."""
        out = []
        for n in reversed(arr.shape):
            out.append(flat % n)
            flat //= n
        return out[::-1]

    def element(self, arr: Arr, flat: int, span: Span) -> int:
        """The node of an array element, creating a parameter element's node when first read."""
        ref = arr.elems[flat]
        if ref < 0:
            assert arr.param is not None
            ref = self.param_node(arr.param, flat, arr.base, span)
            arr.elems[flat] = ref
        return ref

    def materialize(self, arr: Arr) -> None:
        """Create the nodes of all the parameter elements of an array not read yet."""
        for i, r in enumerate(arr.elems):
            if r < 0:
                self.element(arr, i, self.param_infos[arr.param].span if arr.param else Span(1, 1, 1, 1, 0, 0, True))

    def index(self, e: A.Index) -> Value:
        """The value of an indexing expression: an element or a sub-array."""
        base = self.expr(e.base)
        if isinstance(base, Poison):
            raise Abort()
        if not isinstance(base, Arr):
            name = e.base.id if isinstance(e.base, A.Name) else "this value"
            raise self.fail(D.not_an_array(e.base.span, name, type_text(base)))
        flat, rest = self.flat_index(base, e.indices, e.span)
        if not rest:
            return Scalar(base.base, self.element(base, flat, e.span))
        size = math.prod(rest)
        self.tick(e.span, size)
        sub = Arr(base.base, rest, [self.element(base, flat + k, e.span) for k in range(size)])
        return sub

    def member(self, e: A.Member) -> Value:
        """The value of `.Length` or `.GetLength(d)` on an array."""
        base = self.expr(e.base)
        if not isinstance(base, Arr):
            raise self.fail(D.not_an_array(e.base.span, e.name, type_text(base)))
        if e.name == "Length" and e.args is None:
            return Scalar("int", self.const(math.prod(base.shape), "int"))
        if e.name == "GetLength" and e.args is not None:
            if len(e.args) != 1:
                raise self.fail(D.wrong_arg_count(e.span, "GetLength", "1 argument", len(e.args)))
            d = self.const_int(e.args[0], D.elab_getlength_dimension())
            if not 0 <= d < len(base.shape):
                raise self.fail(D.bad_dimension(e.args[0].span, d, len(base.shape)))
            return Scalar("int", self.const(base.shape[d], "int"))
        raise self.fail(D.undefined_name(e.name_span, e.name, ["Length", "GetLength"]))
