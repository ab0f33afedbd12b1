"""Names: the program's functions and the entry's parameters in, checked function table and bound scopes out.

Checks that need no unrolling (duplicates, where returns are, recursion), binds the entry parameters to
their shapes, and keeps the stack of scopes (lookup, declaration, labels of values).
"""

from __future__ import annotations

import math

from ... import diagnostics as D
from ...distributions import FAMILIES
from ...ir.program import CONST, ParamInfo
from ...operators import BUILTINS, INT64_MAX, INT64_MIN
from ...source import Span
from .. import ast as A
from .builder import Builder
from .values import ASSUMED_LENGTH, Abort, Arr, Binding, Poison, Scalar, Value

SIZE_BUILTINS = ("len",)


class Scopes(Builder):
    """The function table, the entry's parameters and the stack of scopes."""
    def check_functions(self) -> None:
        """Checks that need no unrolling: duplicates, return placement, recursion."""
        for fn in self.program.functions:
            if fn.name in self.functions:
                self.error(D.duplicate_function(fn.name_span, fn.name, self.functions[fn.name].name_span))
                continue
            self.functions[fn.name] = fn
            if fn.name in BUILTINS or fn.name in SIZE_BUILTINS or fn.name in FAMILIES:
                kind = "distribution" if fn.name in FAMILIES else "function"
                self.error(D.builtin_redefined(fn.name_span, fn.name, kind))
            seen: set[str] = set()
            for p in fn.params:
                if p.name in seen:
                    self.error(D.duplicate_param(p.name_span, p.name))
                seen.add(p.name)
            stmts = fn.body.stmts
            if not stmts or not isinstance(stmts[-1], A.Return):
                self.error(D.missing_return(fn.name_span, fn.name))
            for s in stmts[:-1]:
                for r in _returns_in(s):
                    self.error(D.return_not_last(r.span))
            if stmts and not isinstance(stmts[-1], A.Return):
                for r in _returns_in(stmts[-1]):
                    self.error(D.return_not_last(r.span))
        calls = {name: _calls_in(fn.body) for name, fn in self.functions.items()}
        reported: set[frozenset[str]] = set()
        for name in self.functions:
            cycle = _find_cycle(name, calls)
            if cycle and frozenset(cycle) not in reported:
                reported.add(frozenset(cycle))
                span = _call_span(self.functions[cycle[0]].body, cycle[1]) or self.functions[cycle[0]].name_span
                self.error(D.recursion(span, cycle))

    def dims_of(self, ty: A.TypeRef) -> tuple[int | None, ...] | None:
        """The type's dimensions as compile-time ints (None for an open dimension)."""
        if ty.dims is None:
            return None
        out: list[int | None] = []
        for d in ty.dims:
            if d is None or isinstance(d, int):
                out.append(d)
            else:
                out.append(self.const_int(d, "an array size"))
        return tuple(out)

    def bind_entry_param(self, p: A.Param) -> None:
        """Bind an entry parameter to its given (or declared, or assumed) value or shape."""
        ty = p.type
        given = self.shapes.get(p.name)
        try:
            dims = self.dims_of(ty)
        except Abort:
            return
        if dims is None:
            if ty.base == "int":
                if given is None:
                    if not self.assume_unknown:
                        self.error(D.param_error(p.name_span, p.name,
                                                 D.elab_param_int_needs_value(p.name)))
                        return
                    given = 1
                if not isinstance(given, int) or isinstance(given, bool):
                    self.error(D.param_error(p.name_span, p.name, D.elab_param_expected_int(given)))
                    return
                if not INT64_MIN <= given <= INT64_MAX:
                    self.error(D.int_param_range(p.name_span, p.name, given))
                    return
                info = ParamInfo(p.name, "int", (), p.span, given)
                ref = self.const(given, "int")
            else:
                info = ParamInfo(p.name, ty.base, (), p.span)
                ref = self.param_node(p.name, None, ty.base, p.span)
            self.param_infos[p.name] = info
            self.scopes[0][p.name] = Binding(Scalar(ty.base, ref), p.name_span)
            return
        assumed = False
        if given is None:
            if all(d is not None for d in dims):
                shape = tuple(int(d) for d in dims if d is not None)
                for d in shape:
                    if d < 0:
                        self.error(D.bad_array_size(ty.span, d))
                        return
            elif self.assume_unknown:
                shape = tuple(ASSUMED_LENGTH if d is None else d for d in dims)
                assumed = True
            else:
                self.error(D.unknown_shape(p.name_span, p.name))
                return
        else:
            if isinstance(given, int) and not isinstance(given, bool):
                given = (given,)
            if not isinstance(given, tuple) or any(isinstance(g, bool) or not isinstance(g, int) or g < 0
                                                   for g in given):
                items = given if isinstance(given, tuple) else (given,)
                self.error(D.param_error(p.name_span, p.name, D.elab_param_array_sizes(items)))
                return
            if (not isinstance(given, tuple) or len(given) != len(dims)
                    or any(d is not None and d != g for d, g in zip(dims, given))):
                self.error(D.shape_mismatch(p.type.span, p.name, dims,
                                            given if isinstance(given, tuple) else ()))
                return
            shape = given
        size = math.prod(shape)
        self.param_elems += size
        if self.param_elems > self.max_unroll:  # checked before the element list is allocated
            self.error(D.param_too_large(p.name_span, p.name, size, self.param_elems, self.max_unroll))
            return
        self.param_infos[p.name] = ParamInfo(p.name, ty.base, shape, p.span)
        self.scopes[0][p.name] = Binding(Arr(ty.base, shape, [-1] * size, p.name, assumed), p.name_span)

    def lookup(self, name: str) -> Binding | None:
        """The binding of a name in the innermost scope that has it, or None."""
        for scope in reversed(self.scopes):
            b = scope.get(name)
            if b is not None:
                return b
        return None

    def visible_names(self) -> list[str]:
        """All the names visible in the current scopes, sorted (for suggestions)."""
        names: set[str] = set()
        for scope in self.scopes:
            names.update(scope)
        return sorted(names)

    def declare(self, name: str, value: Value, span: Span) -> None:
        """Bind a new name in the innermost scope (a redeclaration is an error)."""
        scope = self.scopes[-1]
        if name in scope and not isinstance(scope[name].value, Poison):
            raise self.fail(D.redeclared(span, name, scope[name].span))
        scope[name] = Binding(value, span)

    def label(self, value: Value, name: str) -> None:
        """Name a scalar's non-constant node after the variable it is stored in, if unnamed."""
        if isinstance(value, Scalar):
            n = self.nodes[value.ref]
            if n.level > CONST and not n.label:
                n.label = name


def _returns_in(s: A.Stmt) -> list[A.Return]:
    if isinstance(s, A.Return):
        return [s]
    if isinstance(s, A.Block):
        return [r for t in s.stmts for r in _returns_in(t)]
    if isinstance(s, A.For):
        return _returns_in(s.body)
    return []


def _walk_exprs(node: object) -> list[A.Call]:
    out: list[A.Call] = []
    stack = [node]
    while stack:
        n = stack.pop()
        if isinstance(n, tuple):
            stack.extend(n)
        elif isinstance(n, A.Call):
            out.append(n)
            stack.extend(n.args)
        elif hasattr(n, "__dataclass_fields__") and not isinstance(n, (A.TypeRef,)):
            for f in n.__dataclass_fields__:  # type: ignore[union-attr]
                v = getattr(n, f)
                if isinstance(v, (tuple, A.Call, A.Block, A.Binary, A.Unary, A.Index, A.Member, A.Name,
                                  A.VarDecl, A.Assign, A.For, A.Return, A.Num, A.BoolLit)):
                    stack.append(v)
    return out


def _calls_in(body: A.Block) -> list[str]:
    return sorted({c.func for c in _walk_exprs(body)})


def _call_span(body: A.Block, name: str) -> Span | None:
    calls = sorted((c for c in _walk_exprs(body) if c.func == name), key=lambda c: c.span.start)
    return calls[0].func_span if calls else None


def _find_cycle(start: str, calls: dict[str, list[str]]) -> list[str] | None:
    """A call path start -> ... -> start, if there is one."""
    stack: list[tuple[str, list[str]]] = [(start, [start])]
    seen: set[str] = set()
    while stack:
        name, path = stack.pop()
        for callee in calls.get(name, []):
            if callee == start:
                return path + [start]
            if callee in calls and callee not in seen:
                seen.add(callee)
                stack.append((callee, path + [callee]))
    return None
