"""Statements: declarations, assignments, blocks and for loops in, updated scopes and IR nodes out.

Loops are unrolled: their bounds are compile-time ints, and the iteration count (and the work of one
iteration) is checked against the unroll limit before the loop runs.
"""

from __future__ import annotations

import math

from ... import diagnostics as D
from ...distributions import FAMILIES
from ...operators import INT64_MAX, INT64_MIN
from .. import ast as A
from .builder import fold_text
from .draws import Draws
from .values import POISON, Abort, Arr, Binding, Fatal, Poison, Scalar, Value, type_text

FLIP = {"<": ">", "<=": ">=", ">": "<", ">=": "<="}


class Statements(Draws):
    """Declarations, assignments, blocks and unrolled for loops."""
    def run_body(self, fn: A.Function) -> Value:
        """Elaborate a function body in the current scopes; its return value."""
        stmts = fn.body.stmts
        for s in stmts[:-1]:
            self.stmt(s)
        ret = stmts[-1]
        assert isinstance(ret, A.Return)
        self.cur_span = ret.span
        try:
            value = self.expr(ret.value)
            return self.convert(value, fn.ret, ret.value.span, D.elab_return_value(fn.name))
        except Abort:  # its diagnostic is recorded (a return value of the wrong type, say)
            return POISON

    def stmt_decl(self, s: A.VarDecl) -> None:
        """Elaborate a declaration, with or without an initial value."""
        ty = s.type
        try:
            if s.init is None:
                if s.tilde:
                    raise self.fail(D.tilde_needs_dist(s.span))
                value = self.default_value(ty)
            else:
                value = self.rhs(s.init, s.tilde, s.name)
                if ty.dims is None and type(value) is Scalar and _stores(value.ty, ty.base):
                    value = Scalar(ty.base, value.ref)  # (``convert``'s answer, without building its message)
                else:
                    value = self.convert(value, ty, s.init.span, D.elab_initial_value(s.name))
        except Abort:
            self.scopes[-1].setdefault(s.name, Binding(POISON, s.name_span))
            raise
        self.label(value, s.name)
        self.declare(s.name, value, s.name_span)

    def default_value(self, ty: A.TypeRef) -> Value:
        """The zero value of a declared type (an array's elements counted first)."""
        zero = self.const(False if ty.base == "bool" else 0, ty.base)
        dims = self.dims_of(ty)
        if dims is None:
            return Scalar(ty.base, zero)
        if any(d is None for d in dims):
            raise self.fail(D.type_mismatch(ty.span, "a local array", D.elab_local_array_size(), str(ty)))
        shape = tuple(int(d) for d in dims if d is not None)
        for d in shape:
            if d <= 0:
                raise self.fail(D.bad_array_size(ty.span, d))
        size = math.prod(shape)
        if self.ops + size > self.max_unroll:  # checked before the elements are allocated
            self.error(D.unroll_limit(ty.span, self.max_unroll, D.elab_unroll_array(size)))
            raise Fatal()
        self.ops += size
        return Arr(ty.base, shape, [zero] * size)

    def rhs(self, e: A.Expr, tilde: bool, target: str) -> Value:
        """The value of the right-hand side of a declaration or assignment (a draw or an expression)."""
        if isinstance(e, A.Call) and e.func in FAMILIES:
            return self.draw(e, target)
        if tilde:
            raise self.fail(D.tilde_needs_dist(e.span))
        return self.expr(e)

    def stmt_assign(self, s: A.Assign) -> None:
        """Elaborate an assignment to a variable or an array element (plain, compound or ~)."""
        value: Value
        b = self.lookup(s.target)
        if b is not None and b.loop_var:
            raise self.fail(D.assign_loop_var(s.target_span, s.target))
        if b is not None and isinstance(b.value, Poison):
            raise Abort()
        if s.op in ("+=", "-=", "*=", "/="):
            if b is None:
                raise self.fail(D.undefined_name(s.target_span, s.target, self.visible_names()))
            cur: A.Expr = A.Name(s.target, s.target_span) if not s.indices else \
                A.Index(A.Name(s.target, s.target_span), s.indices, s.target_span)
            value = self.binary(A.Binary(s.op[0], cur, s.value, s.span, s.span))
        else:
            try:
                value = self.rhs(s.value, s.op == "~", s.target)
            except Abort:
                if b is None and not s.indices:
                    self.scopes[-1][s.target] = Binding(POISON, s.target_span)
                raise
        if not s.indices:
            if b is None:
                self.label(value, s.target)
                self.declare(s.target, value, s.target_span)
                return
            target = b.value
            if isinstance(target, Scalar):
                if type(value) is Scalar and _stores(value.ty, target.ty):
                    value = Scalar(target.ty, value.ref)  # (``convert``'s answer, without its type and message)
                else:
                    value = self.convert(value, A.TypeRef(target.ty, None, s.span), s.value.span,
                                         f"assignment to '{s.target}'")
            elif isinstance(target, Arr):
                value = self.convert(value, A.TypeRef(target.base, tuple(target.shape), s.span),  # type: ignore[arg-type]
                                     s.value.span,
                                     f"assignment to '{s.target}'")
                assert isinstance(value, Arr)
                self.tick(s.span, len(value.elems))
                value = Arr(value.base, value.shape, list(value.elems), value.param, value.assumed)
                self.materialize(value)
            self.label(value, s.target)
            b.value = value
            return
        if b is None:
            raise self.fail(D.undefined_name(s.target_span, s.target, self.visible_names()))
        arr = b.value
        if not isinstance(arr, Arr):
            raise self.fail(D.not_an_array(s.target_span, s.target, type_text(arr)))
        flat, sub_shape = self.flat_index(arr, s.indices, s.span)
        if sub_shape:
            raise self.fail(D.index_count(s.span, len(arr.shape), len(s.indices)))
        value = self.convert(value, A.TypeRef(arr.base, None, s.span), s.value.span,
                             D.elab_element_assignment(s.target))
        assert isinstance(value, Scalar)
        self.label(value, f"{s.target}[{','.join(map(str, self.unflatten(arr, flat)))}]")
        arr.elems[flat] = value.ref

    def stmt_for(self, s: A.For) -> None:
        """Unroll a for loop with compile-time bounds, its iteration count checked first."""
        start = self.const_int(s.start, "the loop start")
        cond = s.cond
        if not (isinstance(cond, A.Binary) and cond.op in FLIP):
            raise self.fail(D.loop_condition(cond.span, s.var))
        op = cond.op
        if isinstance(cond.left, A.Name) and cond.left.id == s.var:
            bound_expr = cond.right
        elif isinstance(cond.right, A.Name) and cond.right.id == s.var:
            bound_expr, op = cond.left, FLIP[op]
        else:
            raise self.fail(D.loop_condition(cond.span, s.var))
        bound = self.const_int(bound_expr, "the loop bound")
        step = self.const_int(s.step, "the loop step")
        if s.step_op == "-=":
            step = -step
        if step == 0:
            raise self.fail(D.zero_step(s.step.span if not s.step.span.synthetic else s.head_span))
        stop = {"<": bound, "<=": bound + 1, ">": bound, ">=": bound - 1}[op]
        if (step > 0) != (op in ("<", "<=")):
            holds = {"<": start < bound, "<=": start <= bound, ">": start > bound, ">=": start >= bound}[op]
            if holds:
                raise self.fail(D.step_direction(s.head_span, s.var))
            return
        count = range_len(start, stop, step)  # counted before anything is unrolled
        if count > self.max_unroll or self.ops + count > self.max_unroll:
            self.error(D.unroll_limit(s.head_span, self.max_unroll,
                                      D.elab_unroll_loop_count(count)))
            raise Fatal()
        if count == 0:
            return
        last = start + (count - 1) * step
        if not INT64_MIN <= last + step <= INT64_MAX:  # the final `i += step` overflows, as in C
            raise self.fail(D.int_overflow(s.step.span if not s.step.span.synthetic else s.head_span,
                                           D.elab_last_step(s.var, fold_text('add' if step > 0 else 'sub', [last, abs(step)])), ""))
        rng = range(start, stop, step)
        errors_before = len(self.diags)
        outer_ctx = self.ctx
        ops_at_start = self.ops
        for k, v in enumerate(rng):
            if k == 1:
                per_iteration = self.ops - ops_at_start
                if self.ops + per_iteration * (count - 1) > self.max_unroll:
                    self.error(D.unroll_limit(s.head_span, self.max_unroll,
                                              D.elab_unroll_iterations(count, per_iteration)))
                    raise Fatal()
            self.loop_stack.append((s.var, v))
            key = tuple(self.loop_stack)
            ctx = self.ctx_index.get(key)
            if ctx is None:
                ctx = len(self.contexts)
                self.contexts.append(key)
                self.ctx_index[key] = ctx
            self.ctx = ctx
            self.scopes.append({s.var: Binding(Scalar("int", self.const(v, "int")), s.var_span, True)})
            try:
                self.tick(s.head_span)
                if isinstance(s.body, A.Block):
                    self.scopes.append({})
                    try:
                        for t in s.body.stmts:
                            self.stmt(t)
                    finally:
                        self.scopes.pop()
                else:
                    self.stmt(s.body)
            finally:
                self.scopes.pop()
                self.loop_stack.pop()
                self.ctx = outer_ctx
            if len(self.diags) > errors_before:
                break  # the same error would repeat in every iteration


def _stores(have: str, want: str) -> bool:
    """Whether a scalar of type ``have`` is stored as ``want`` unchanged (int widens to double)."""
    return have == want or (have == "int" and want == "double")


def range_len(start: int, stop: int, step: int) -> int:
    """len(range(start, stop, step)), also beyond sys.maxsize."""
    if step > 0:
        return max(0, -((start - stop) // step))
    return max(0, -((stop - start) // -step))
