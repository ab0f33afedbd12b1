"""Expressions: literals, names, unary and binary operator chains in, typed values (IR node ids) out.

Also the compile-time ints (array sizes, indices, loop bounds): an expression in, its int value or a
located error saying why it is not known at compile time out.
"""

from __future__ import annotations

import math

from ... import diagnostics as D
from ...distributions import FAMILIES
from ...ir.program import DET, RANDOM
from ...operators import BUILTINS, INT64_MAX
from ...source import Span
from .. import ast as A
from .scopes import Scopes
from .values import POISON, Abort, Arr, Scalar, Value, type_text

ARITH_OPS = {"+": "add", "-": "sub", "*": "mul", "/": "div", "%": "mod"}
CMP_OPS = {"<": "lt", "<=": "le", ">": "gt", ">=": "ge", "==": "eq", "!=": "ne"}


class Expressions(Scopes):
    """Literals, names, operators and compile-time ints."""
    def expr_num(self, e: A.Num) -> Value:
        """The constant node of a number literal (checked to fit its type)."""
        ref = self.num_cache.get(id(e))
        if ref is None:
            if e.is_int and e.value > INT64_MAX:
                raise self.fail(D.int_constant_too_large(e.span))
            if not e.is_int and not math.isfinite(e.value):
                raise self.fail(D.double_literal_too_large(e.span))
            ref = self.const(e.value, "int" if e.is_int else "double")
            self.num_cache[id(e)] = ref
        return Scalar("int" if e.is_int else "double", ref)

    def expr_bool(self, e: A.BoolLit) -> Value:
        """The constant node of a bool literal."""
        return Scalar("bool", self.const(e.value, "bool"))

    def expr_name(self, e: A.Name) -> Value:
        """The value a name is bound to in the innermost scope that has it."""
        name = e.id
        for scope in reversed(self.scopes):
            b = scope.get(name)
            if b is not None:
                if b.value is POISON:
                    raise Abort()
                return b.value
        if name in self.functions or name in BUILTINS or name in FAMILIES:
            raise self.fail(D.function_as_value(e.span, name))
        raise self.fail(D.undefined_name(e.span, name, self.visible_names()))

    def expr_unary(self, e: A.Unary) -> Value:
        """The value of a chain of unary operators, walked with a loop."""
        chain = [e]  # `- - - x` or `!!!b`: walked with a loop, not a recursion per operator
        while isinstance(chain[-1].operand, A.Unary):
            chain.append(chain[-1].operand)  # type: ignore[arg-type]
        inner = chain[-1].operand
        v = self.scalar(self.expr(inner), inner.span, f"the operand of '{chain[-1].op}'")
        for u in reversed(chain):
            v = self.unary(u, v)
        return v

    def unary(self, e: A.Unary, v: Scalar) -> Scalar:
        """One unary operator applied to a scalar."""
        if e.op == "!":
            self.need(v, ("bool",), "!", "a bool", e.span)
            return Scalar("bool", self.node("not", "bool", (v.ref,), e.span))
        self.need(v, ("int", "double"), e.op, "a number", e.span)
        if e.op == "+":
            return v
        return Scalar(v.ty, self.node("neg", v.ty, (v.ref,), e.span))

    def need(self, v: Scalar, types: tuple[str, ...], op: str, words: str, span: Span) -> None:
        """Check that an operand has one of the types an operator takes."""
        if v.ty not in types:
            raise self.fail(D.operand_type(span, op, v.ty, words))

    def scalar(self, v: Value, span: Span, what: str) -> Scalar:
        """A value that must be a scalar (an array is an error; poison abandons quietly)."""
        if isinstance(v, Scalar):
            return v
        if isinstance(v, Arr):
            raise self.fail(D.array_as_scalar(span, what, type_text(v)))
        raise Abort()

    def binary(self, e: A.Binary) -> Scalar:
        """A left-deep chain `a + b - c < d ...` with a loop over its operators (no recursion per term),
        in the same order as the recursion: left operand, right operand, operator."""
        if type(e.left) is not A.Binary:  # the common case, without the list
            lv = self.expr(e.left)
            left = lv if type(lv) is Scalar else self.scalar(lv, e.left.span, D.elab_left_operand(e.op))
            rv = self.expr(e.right)
            right = rv if type(rv) is Scalar else self.scalar(rv, e.right.span, D.elab_right_operand(e.op))
            return self.combine(e, left, right)  # type: ignore[arg-type]
        spine = [e]
        while isinstance(spine[-1].left, A.Binary):
            spine.append(spine[-1].left)  # type: ignore[arg-type]
        first = spine[-1].left
        left = self.scalar(self.expr(first), first.span, D.elab_left_operand(spine[-1].op))
        for b in reversed(spine):
            rv = self.expr(b.right)
            right = rv if type(rv) is Scalar else self.scalar(rv, b.right.span, D.elab_right_operand(b.op))
            left = self.combine(b, left, right)  # type: ignore[arg-type]
        return left

    def combine(self, e: A.Binary, left: Scalar, right: Scalar) -> Scalar:
        """One binary operator applied to two scalars, its operand types checked."""
        op = e.op
        lt, rt = left.ty, right.ty
        if lt == "double" and rt == "double":  # the common case: no bool operand, a double result
            opname = ARITH_OPS.get(op) or CMP_OPS.get(op)
            if opname is not None and opname != "mod":
                return Scalar("bool" if op in CMP_OPS else "double",
                              self.node(opname, "bool" if op in CMP_OPS else "double", (left.ref, right.ref), e.span))
        if op in ("&&", "||"):
            for v, sub in ((left, e.left), (right, e.right)):
                if v.ty != "bool":
                    raise self.fail(D.operand_type(sub.span, op, v.ty, "bool operands"))
            return Scalar("bool", self.node("and" if op == "&&" else "or", "bool", (left.ref, right.ref), e.span))
        if op in ("==", "!=") and (left.ty == "bool" or right.ty == "bool"):
            if left.ty != right.ty:
                raise self.fail(D.operand_type(e.op_span, op, f"{left.ty} and {right.ty}", D.elab_bools_or_numbers()))
            return Scalar("bool", self.node(CMP_OPS[op], "bool", (left.ref, right.ref), e.span))
        for v, sub in ((left, e.left), (right, e.right)):
            if v.ty == "bool":
                raise self.fail(D.operand_type(sub.span, op, "bool", "numbers"))
        if op in CMP_OPS:
            return Scalar("bool", self.node(CMP_OPS[op], "bool", (left.ref, right.ref), e.span))
        ty = "int" if left.ty == "int" and right.ty == "int" else "double"
        if op == "%":
            if ty != "int":
                raise self.fail(D.operand_type(e.op_span, "%", "a double", "int operands"))
            return Scalar("int", self.node("mod", "int", (left.ref, right.ref), e.span))
        opname = ARITH_OPS[op]
        if op == "/" and ty == "int":
            opname = "idiv"
        return Scalar(ty, self.node(opname, ty, (left.ref, right.ref), e.span))

    def const_int(self, e: A.Expr, what: str) -> int:
        """An expression that must be a compile-time int: its value."""
        v = self.expr(e)
        if isinstance(v, Scalar):
            n = self.nodes[v.ref]
            if n.op == "const" and v.ty == "int":
                return int(n.value)
        v = self.scalar(v, e.span, what)
        return self.const_int_of(v, e.span, what)

    def const_int_of(self, v: Scalar, span: Span, what: str) -> int:
        """A scalar that must be a compile-time int: its value, or why it is not one."""
        n = self.nodes[v.ref]
        if n.level == RANDOM:
            name, dspan = self.draw_name(n.witness)
            raise self.fail(D.random_compile_time(span, what, name, dspan))
        if n.level == DET:
            w = self.nodes[n.witness]
            raise self.fail(D.runtime_compile_time(span, what, w.param.name))
        if v.ty != "int":
            raise self.fail(D.not_integer(span, what, v.ty))
        return int(n.value)
