"""Calls: a call expression in, its value out (``len``, a built-in function's node, or the inlined body).

Also the conversions a value goes through when it is stored, passed or returned (int widens to double;
nothing else converts).
"""

from __future__ import annotations

from ... import diagnostics as D
from ...distributions import FAMILIES
from ...operators import BUILTINS
from ...source import Span
from .. import ast as A
from .arrays import Arrays
from .values import Abort, Arr, Binding, Poison, Scalar, Value, type_text


class Calls(Arrays):
    """Calls to len, built-in functions and user functions, and conversions of stored values."""
    def call(self, e: A.Call) -> Value:
        """The value of a call expression."""
        if e.func in FAMILIES:
            raise self.fail(D.dist_not_here(e.span, e.func))
        b = self.lookup(e.func)
        if b is not None and e.func not in self.functions:
            raise self.fail(D.not_callable(e.func_span, e.func))
        if e.func == "len":
            if len(e.args) != 1:
                raise self.fail(D.wrong_arg_count(e.span, "len", "1 argument", len(e.args)))
            arr = self.expr(e.args[0])
            if not isinstance(arr, Arr):
                raise self.fail(D.not_an_array(e.args[0].span, D.elab_len_argument(), type_text(arr)))
            return Scalar("int", self.const(arr.shape[0], "int"))
        if e.func in BUILTINS:
            return self.builtin(e)
        fn = self.functions.get(e.func)
        if fn is None:
            candidates = list(self.functions) + list(BUILTINS) + ["len"] + list(FAMILIES)
            raise self.fail(D.undefined_function(e.func_span, e.func, candidates))
        return self.inline(fn, e)

    def builtin(self, e: A.Call) -> Scalar:
        """The value of a call to a built-in numeric function (abs, min, max, exp, log, ...)."""
        arity = BUILTINS[e.func]
        if len(e.args) != arity:
            raise self.fail(D.wrong_arg_count(e.span, e.func, f"{arity} argument{'s' if arity > 1 else ''}",
                                              len(e.args)))
        vals: list[Scalar] = []
        for a in e.args:  # a loop, not a comprehension: one stack frame fewer per nested call
            vals.append(self.scalar(self.expr(a), a.span, f"an argument of {e.func}"))
        for v, a in zip(vals, e.args):
            if v.ty == "bool":
                raise self.fail(D.type_mismatch(a.span, f"argument of {e.func}", "a number", "bool"))
        if e.func in ("abs", "min", "max") and all(v.ty == "int" for v in vals):
            ty = "int"
        else:
            ty = "double"
        return Scalar(ty, self.node(e.func, ty, tuple(v.ref for v in vals), e.span))

    def inline(self, fn: A.Function, e: A.Call) -> Value:
        """The value of a call to a user function: its body inlined with the arguments bound."""
        if len(e.args) != len(fn.params):
            raise self.fail(D.wrong_arg_count(e.span, fn.name, f"{len(fn.params)} argument"
                                              f"{'' if len(fn.params) == 1 else 's'}", len(e.args)))
        scope: dict[str, Binding] = {}
        for p, a in zip(fn.params, e.args):
            v = self.expr(a)
            pdims = self.dims_of(p.type)
            if isinstance(v, Arr) and pdims is not None:
                if v.base != p.type.base or len(v.shape) != len(pdims) or any(
                        d is not None and d != s for d, s in zip(pdims, v.shape)):
                    raise self.fail(D.type_mismatch(a.span, f"argument '{p.name}' of '{fn.name}'",
                                                    str(p.type), type_text(v)))
            else:
                v = self.convert(v, p.type, a.span, f"argument '{p.name}' of '{fn.name}'")
            scope[p.name] = Binding(v, p.name_span)
        self.tick(e.span)  # a call is an operation: nested calls multiply even when they compute nothing
        saved = self.scopes
        self.scopes = [scope]
        try:
            result = self.run_body(fn)
        finally:
            self.scopes = saved
        if isinstance(result, Poison):
            raise Abort()
        return result

    def convert(self, v: Value, ty: A.TypeRef, span: Span, what: str) -> Value:
        """Check that ``v`` can be stored as ``ty`` (int widens to double; nothing else converts)."""
        if isinstance(v, Poison):
            raise Abort()
        dims = self.dims_of(ty)
        if dims is None:
            if isinstance(v, Arr):
                raise self.fail(D.type_mismatch(span, what, ty.base, type_text(v)))
            if v.ty == ty.base or (v.ty == "int" and ty.base == "double"):
                return Scalar(ty.base, v.ref)
            help = None
            if ty.base == "bool":
                help = D.elab_help_compare_for_bool()
            elif ty.base == "int" and v.ty == "double":
                help = D.elab_help_no_narrowing()
            raise self.fail(D.type_mismatch(span, what, ty.base, v.ty, help))
        if not isinstance(v, Arr):
            raise self.fail(D.type_mismatch(span, what, str(ty), v.ty))
        if v.base != ty.base or len(v.shape) != len(dims) or any(
                d is not None and d != s for d, s in zip(dims, v.shape)):
            raise self.fail(D.type_mismatch(span, what, str(ty), type_text(v)))
        return v
