"""Elaboration: an AST plus input shapes in, a checked, inlined and unrolled IR out.

Resolves names, checks types, tracks which values are compile-time constants,
deterministic functions of the parameters, or random; inlines calls, unrolls
loops, folds constants and checks indices. Errors are collected: a statement
that fails is skipped and its target poisoned so that it causes no cascade.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .. import diagnostics as D
from .._gc import paused
from ..ir.program import BUILTINS, CONST, DET, DRAWS, RANDOM, IRProgram, Node, ParamInfo
from ..source import Span
from . import ast as A

DEFAULT_MAX_UNROLL = 1_000_000
INT64_MIN, INT64_MAX = -(2**63), 2**63 - 1  # ints are 64-bit machine integers
MAX_POISSON_RATE = 1e18  # numpy's sampler fails above ~9.2e18; a count must fit in an int64
RECURSION_LIMIT = 5000  # while elaborating: room for ~900 levels of nested expressions, calls or blocks
ASSUMED_LENGTH = 4  # `pspc check` without shapes: unknown lengths are assumed to be this


@dataclass(slots=True)
class Scalar:
    ty: str
    ref: int


@dataclass(slots=True)
class Arr:
    base: str
    shape: tuple[int, ...]
    elems: list[int]  # flat, row-major; -1: a parameter element not read yet
    param: str | None = None  # the entry parameter this array is, if any
    assumed: bool = False  # its shape was assumed (`check` without shapes)


class _Poison:
    pass


POISON = _Poison()
Value = Scalar | Arr | _Poison


@dataclass(slots=True)
class Binding:
    value: Value
    span: Span
    loop_var: bool = False


class _Abort(Exception):
    """Abandon the current statement; its diagnostic is already recorded (or it met poison)."""


class _Fatal(Exception):
    """Stop elaborating altogether (the unroll limit)."""


DIST_SIGNATURES = {
    "Gaussian": "Gaussian(mean, variance) or Gaussian(Mu, Sigma)",
    "Bernoulli": "Bernoulli(p)",
    "Beta": "Beta(a, b)",
    "Gamma": "Gamma(shape, rate)",
    "Exponential": "Exponential(rate)",
    "Poisson": "Poisson(rate)",
}
DIST_ARITY = {"Gaussian": 2, "Bernoulli": 1, "Beta": 2, "Gamma": 2, "Exponential": 1, "Poisson": 1}
DIST_TYPE = {"Gaussian": "double", "Bernoulli": "bool", "Beta": "double", "Gamma": "double",
             "Exponential": "double", "Poisson": "int"}
SIZE_BUILTINS = ("len",)
ARITH_OPS = {"+": "add", "-": "sub", "*": "mul", "/": "div", "%": "mod"}
CMP_OPS = {"<": "lt", "<=": "le", ">": "gt", ">=": "ge", "==": "eq", "!=": "ne"}
FLIP = {"<": ">", "<=": ">=", ">": "<", ">=": "<="}


def _c_idiv(a: int, b: int) -> int:
    q = abs(a) // abs(b)
    return q if (a >= 0) == (b >= 0) else -q


def _c_mod(a: int, b: int) -> int:
    return a - _c_idiv(a, b) * b


class _FoldError(Exception):
    """Constant folding met a value with no finite real result (the message says why)."""


def _fdiv(a: float, b: float) -> float:
    if b == 0:
        raise _FoldError("division by zero")
    return float(a / b)


def _log(a: float) -> float:
    if a <= 0:
        raise _FoldError("log of zero" if a == 0 else "log of a negative number")
    return math.log(a)


def _sqrt(a: float) -> float:
    if a < 0:
        raise _FoldError("sqrt of a negative number")
    return math.sqrt(a)


def _pow(a: float, b: float) -> float:
    if a < 0 and not float(b).is_integer():
        raise _FoldError("pow of a negative number to a non-integer power")
    if a == 0 and b < 0:
        raise _FoldError("pow of zero to a negative power")
    return math.pow(a, b)


FOLD: dict[str, Callable[..., object]] = {
    "add": lambda a, b: a + b, "sub": lambda a, b: a - b, "mul": lambda a, b: a * b,
    "div": _fdiv, "idiv": _c_idiv, "mod": _c_mod, "neg": lambda a: -a,
    "lt": lambda a, b: a < b, "le": lambda a, b: a <= b, "gt": lambda a, b: a > b,
    "ge": lambda a, b: a >= b, "eq": lambda a, b: a == b, "ne": lambda a, b: a != b,
    "and": lambda a, b: a and b, "or": lambda a, b: a or b, "not": lambda a: not a,
    "abs": abs, "sqrt": _sqrt, "exp": math.exp, "log": _log,
    "sin": math.sin, "cos": math.cos, "tan": math.tan, "atan2": math.atan2,
    "pow": _pow, "min": min, "max": max,
    "floor": lambda a: float(math.floor(a)) if math.isfinite(a) else a,
    "ceil": lambda a: float(math.ceil(a)) if math.isfinite(a) else a,
}
_SYMBOL = {"add": "+", "sub": "-", "mul": "*", "div": "/", "idiv": "/", "mod": "%"}


def _fold_text(op: str, vals: list[object]) -> str:
    """The folded operation as the user would write it, e.g. `log(-1.0)` or `4294967296 * 4294967296`."""
    texts = [repr(v) if isinstance(v, float) else str(v) for v in vals]
    if op in _SYMBOL:
        return f"{texts[0]} {_SYMBOL[op]} {texts[1]}"
    if op == "neg":
        return f"-({texts[0]})"
    return f"{op}({', '.join(texts)})"


def _range_len(start: int, stop: int, step: int) -> int:
    """len(range(start, stop, step)), also beyond sys.maxsize."""
    if step > 0:
        return max(0, -((start - stop) // step))
    return max(0, -((stop - start) // -step))


def elaborate(program: A.Program, source_name: str, *, entry: str | None = None,
              shapes: dict[str, object] | None = None, max_unroll: int = DEFAULT_MAX_UNROLL,
              assume_unknown: bool = False) -> tuple[IRProgram | None, list[D.Diagnostic]]:
    """Elaborate ``program`` for the given input shapes (array dims, and values of int parameters)."""
    el = _Elaborator(program, source_name, shapes or {}, max_unroll, assume_unknown)
    old_limit = sys.getrecursionlimit()
    if old_limit < RECURSION_LIMIT:
        sys.setrecursionlimit(RECURSION_LIMIT)  # nesting costs ~5 frames a level; flat chains cost none
    try:
        with paused():
            ir = el.run(entry)
    except RecursionError:  # nesting far deeper than the parser's limit
        el.error(D.statement_too_deep(el.cur_span))
        ir = None
    finally:
        if sys.getrecursionlimit() == RECURSION_LIMIT > old_limit:
            sys.setrecursionlimit(old_limit)
    return (ir if not el.diags else None), el.diags


class _Elaborator:
    def __init__(self, program: A.Program, source_name: str, shapes: dict[str, object],
                 max_unroll: int, assume_unknown: bool) -> None:
        self.program = program
        self.source_name = source_name
        self.shapes = shapes
        self.max_unroll = max_unroll
        self.assume_unknown = assume_unknown
        self.nodes: list[Node] = []
        self.consts: dict[tuple[str, object], int] = {}
        self.cse: dict[tuple[object, ...], int] = {}  # (op, args, attr) -> node
        self.param_nodes: dict[tuple[str, int | None], int] = {}
        self.param_infos: dict[str, ParamInfo] = {}
        self.contexts: list[tuple[tuple[str, int], ...]] = [()]
        self.ctx_index: dict[tuple[tuple[str, int], ...], int] = {(): 0}
        self.ctx = 0
        self.loop_stack: list[tuple[str, int]] = []
        self.ops = 0
        self.diags: list[D.Diagnostic] = []
        self._seen: set[tuple[str, int, int]] = set()
        self.functions: dict[str, A.Function] = {}
        self.scopes: list[dict[str, Binding]] = []
        self.num_cache: dict[int, int] = {}
        self.param_elems = 0  # elements of all array parameters, checked against max_unroll
        self.cur_span = program.span  # the statement being elaborated

    # --- diagnostics --------------------------------------------------------------------

    def error(self, d: D.Diagnostic) -> None:
        key = (d.code, d.span.start, d.span.end)
        if key not in self._seen:
            self._seen.add(key)
            self.diags.append(d)

    def fail(self, d: D.Diagnostic) -> _Abort:
        self.error(d)
        return _Abort()

    def loop_text(self) -> str:
        return ", ".join(f"{k} = {v}" for k, v in self.loop_stack)

    # --- the whole program --------------------------------------------------------------

    def run(self, entry: str | None) -> IRProgram | None:
        self.check_functions()
        if not self.program.functions:
            return None
        if entry is None:
            fn = self.program.functions[-1]
        elif entry in self.functions:
            fn = self.functions[entry]
        else:
            self.error(D.entry_not_found(self.program.functions[-1].name_span, entry, self.functions))
            return None
        if fn.ret.dims is not None or fn.ret.base != "bool":
            self.error(D.entry_not_bool(fn.ret.span, fn.name, str(fn.ret)))
        if self.diags:
            return None
        self.scopes = [{}]
        for p in fn.params:
            self.bind_entry_param(p)
        if self.diags:
            return None
        try:
            result = self.run_body(fn)
        except _Fatal:
            return None
        if self.diags or not isinstance(result, Scalar):
            return None
        params = [self.param_infos[p.name] for p in fn.params]
        nodes, output = _compact(self.nodes, result.ref)
        return IRProgram(self.source_name, fn.name, params, nodes, output, self.contexts)

    def check_functions(self) -> None:
        """Checks that need no unrolling: duplicates, return placement, recursion."""
        for fn in self.program.functions:
            if fn.name in self.functions:
                self.error(D.duplicate_function(fn.name_span, fn.name, self.functions[fn.name].name_span))
                continue
            self.functions[fn.name] = fn
            if fn.name in BUILTINS or fn.name in SIZE_BUILTINS or fn.name in DIST_ARITY:
                kind = "distribution" if fn.name in DIST_ARITY else "function"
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
        ty = p.type
        given = self.shapes.get(p.name)
        try:
            dims = self.dims_of(ty)
        except _Abort:
            return
        if dims is None:
            if ty.base == "int":
                if given is None:
                    if not self.assume_unknown:
                        self.error(D.param_error(p.name_span, p.name,
                                                 "int parameters are fixed at compile time; give its value "
                                                 f"with --params or --shape {p.name}=VALUE"))
                        return
                    given = 1
                if not isinstance(given, int) or isinstance(given, bool):
                    self.error(D.param_error(p.name_span, p.name, f"expected an int value, found {given!r}"))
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
                self.error(D.param_error(p.name_span, p.name, "array sizes must be whole numbers >= 0, found "
                                         + ", ".join("a huge number" if isinstance(g, int) and abs(g) >= 10**30
                                                     else repr(g) for g in items)))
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

    def run_body(self, fn: A.Function) -> Value:
        stmts = fn.body.stmts
        for s in stmts[:-1]:
            self.stmt(s)
        ret = stmts[-1]
        assert isinstance(ret, A.Return)
        self.cur_span = ret.span
        try:
            value = self.expr(ret.value)
        except _Abort:
            return POISON
        return self.convert(value, fn.ret, ret.value.span, f"the return value of '{fn.name}'")

    # --- nodes --------------------------------------------------------------------------

    def tick(self, span: Span, n: int = 1) -> None:
        """Count ``n`` operations (before doing or allocating them); stop at the limit."""
        self.ops += n
        if self.ops > self.max_unroll:
            where = f" at line {span.line}" + (f" ({self.loop_text()})" if self.loop_stack else "")
            self.error(D.unroll_limit(span, self.max_unroll, where))
            raise _Fatal()

    def const(self, value: object, ty: str) -> int:
        if ty == "int":
            value = int(value)  # type: ignore[call-overload]
        elif ty == "double":
            value = float(value)  # type: ignore[arg-type]
        key = (ty, value if not (isinstance(value, float) and math.isnan(value)) else "nan")
        ref = self.consts.get(key)
        if ref is None:
            ref = len(self.nodes)
            self.nodes.append(Node(ref, "const", ty, (), CONST, value, Span(1, 1, 1, 1, 0, 0, True), 0, -1))
            self.consts[key] = ref
        return ref

    def param_node(self, name: str, index: int | None, ty: str, span: Span) -> int:
        key = (name, index)
        ref = self.param_nodes.get(key)
        if ref is None:
            ref = len(self.nodes)
            self.nodes.append(Node(ref, "param", ty, (), DET, (name, index), span, 0, ref))
            self.param_nodes[key] = ref
        return ref

    def node(self, op: str, ty: str, args: tuple[int, ...], span: Span, attr: object = None) -> int:
        self.tick(span)
        nodes = self.nodes
        if op in DRAWS:
            ref = len(nodes)
            nodes.append(Node(ref, op, ty, args, RANDOM, attr, span, self.ctx, ref))
            return ref
        level, witness = CONST, -1
        for a in args:
            n = nodes[a]
            if n.level > level:
                level, witness = n.level, n.witness
        if level == CONST:
            return self.const(self.fold(op, ty, [nodes[a].attr for a in args], span), ty)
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

    def fold(self, op: str, ty: str, vals: list[object], span: Span) -> object:
        """The value of an operation on constants; an int result must fit in 64 bits and a double
        result must be finite (C's undefined behaviour and IEEE's inf/NaN are compile-time errors)."""
        if op in ("idiv", "mod") and vals[1] == 0:
            raise self.fail(D.division_by_zero(span))
        try:
            v = FOLD[op](*vals)
        except _FoldError as err:
            raise self.fail(D.double_domain(span, str(err), _fold_text(op, vals), self.loop_text())) from None
        except OverflowError:
            raise self.fail(D.double_overflow(span, _fold_text(op, vals), self.loop_text())) from None
        except ValueError:
            raise self.fail(D.double_domain(span, "not a real number", _fold_text(op, vals),
                                            self.loop_text())) from None
        if ty == "int":
            if not INT64_MIN <= v <= INT64_MAX:  # type: ignore[operator]
                raise self.fail(D.int_overflow(span, _fold_text(op, vals), self.loop_text()))
        elif ty == "double" and not math.isfinite(v):  # type: ignore[arg-type]
            raise self.fail(D.double_overflow(span, _fold_text(op, vals), self.loop_text()))
        return v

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
        n = self.nodes[ref]
        if n.op == "elem":
            n = self.nodes[n.args[0]]
        return (n.label or n.op), n.span

    # --- scopes -------------------------------------------------------------------------

    def lookup(self, name: str) -> Binding | None:
        for scope in reversed(self.scopes):
            b = scope.get(name)
            if b is not None:
                return b
        return None

    def visible_names(self) -> list[str]:
        names: set[str] = set()
        for scope in self.scopes:
            names.update(scope)
        return sorted(names)

    def declare(self, name: str, value: Value, span: Span) -> None:
        scope = self.scopes[-1]
        if name in scope and not isinstance(scope[name].value, _Poison):
            raise self.fail(D.redeclared(span, name, scope[name].span))
        scope[name] = Binding(value, span)

    def label(self, value: Value, name: str) -> None:
        if isinstance(value, Scalar):
            n = self.nodes[value.ref]
            if n.level > CONST and not n.label:
                n.label = name

    # --- statements ---------------------------------------------------------------------

    def stmt(self, s: A.Stmt) -> None:
        self.cur_span = s.span
        ops_before = self.ops
        try:
            if isinstance(s, A.VarDecl):
                self.stmt_decl(s)
            elif isinstance(s, A.Assign):
                self.stmt_assign(s)
            elif isinstance(s, A.For):
                self.stmt_for(s)
            elif isinstance(s, A.Block):
                self.scopes.append({})
                try:
                    for t in s.stmts:
                        self.stmt(t)
                finally:
                    self.scopes.pop()
            elif isinstance(s, A.Return):
                self.error(D.return_not_last(s.span))
        except _Abort:
            pass
        if self.ops == ops_before:
            self.tick(s.span)  # every statement costs at least one operation, so loops of them are bounded

    def stmt_decl(self, s: A.VarDecl) -> None:
        ty = s.type
        try:
            if s.init is None:
                if s.tilde:
                    raise self.fail(D.tilde_needs_dist(s.span))
                value = self.default_value(ty)
            else:
                value = self.rhs(s.init, s.tilde, s.name)
                value = self.convert(value, ty, s.init.span, f"the initial value of '{s.name}'")
        except _Abort:
            self.scopes[-1].setdefault(s.name, Binding(POISON, s.name_span))
            raise
        self.label(value, s.name)
        self.declare(s.name, value, s.name_span)

    def default_value(self, ty: A.TypeRef) -> Value:
        zero = self.const(False if ty.base == "bool" else 0, ty.base)
        dims = self.dims_of(ty)
        if dims is None:
            return Scalar(ty.base, zero)
        if any(d is None for d in dims):
            raise self.fail(D.type_mismatch(ty.span, "a local array", "a size such as double[10]", str(ty)))
        shape = tuple(int(d) for d in dims if d is not None)
        for d in shape:
            if d <= 0:
                raise self.fail(D.bad_array_size(ty.span, d))
        size = math.prod(shape)
        if self.ops + size > self.max_unroll:  # checked before the elements are allocated
            self.error(D.unroll_limit(ty.span, self.max_unroll, f" (an array of {size:,} elements)"))
            raise _Fatal()
        self.ops += size
        return Arr(ty.base, shape, [zero] * size)

    def rhs(self, e: A.Expr, tilde: bool, target: str) -> Value:
        if isinstance(e, A.Call) and e.func in DIST_ARITY:
            return self.draw(e, target)
        if tilde:
            raise self.fail(D.tilde_needs_dist(e.span))
        return self.expr(e)

    def stmt_assign(self, s: A.Assign) -> None:
        value: Value
        b = self.lookup(s.target)
        if b is not None and b.loop_var:
            raise self.fail(D.assign_loop_var(s.target_span, s.target))
        if b is not None and isinstance(b.value, _Poison):
            raise _Abort()
        if s.op in ("+=", "-=", "*=", "/="):
            if b is None:
                raise self.fail(D.undefined_name(s.target_span, s.target, self.visible_names()))
            cur: A.Expr = A.Name(s.target, s.target_span) if not s.indices else \
                A.Index(A.Name(s.target, s.target_span), s.indices, s.target_span)
            value = self.binary(A.Binary(s.op[0], cur, s.value, s.span, s.span))
        else:
            try:
                value = self.rhs(s.value, s.op == "~", s.target)
            except _Abort:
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
            raise self.fail(D.not_an_array(s.target_span, s.target, self.type_text(arr)))
        flat, sub_shape = self.flat_index(arr, s.indices, s.span)
        if sub_shape:
            raise self.fail(D.index_count(s.span, len(arr.shape), len(s.indices)))
        value = self.convert(value, A.TypeRef(arr.base, None, s.span), s.value.span,
                             f"assignment to an element of '{s.target}'")
        assert isinstance(value, Scalar)
        self.label(value, f"{s.target}[{','.join(map(str, self.unflatten(arr, flat)))}]")
        arr.elems[flat] = value.ref

    def stmt_for(self, s: A.For) -> None:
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
        count = _range_len(start, stop, step)  # counted before anything is unrolled
        if count > self.max_unroll or self.ops + count > self.max_unroll:
            self.error(D.unroll_limit(s.head_span, self.max_unroll,
                                      f" (this loop alone runs {count:,} times)"))
            raise _Fatal()
        if count == 0:
            return
        last = start + (count - 1) * step
        if not INT64_MIN <= last + step <= INT64_MAX:  # the final `i += step` overflows, as in C
            raise self.fail(D.int_overflow(s.step.span if not s.step.span.synthetic else s.head_span,
                                           f"the last step of '{s.var}', "
                                           f"{_fold_text('add' if step > 0 else 'sub', [last, abs(step)])},", ""))
        rng = range(start, stop, step)
        errors_before = len(self.diags)
        outer_ctx = self.ctx
        ops_at_start = self.ops
        for k, v in enumerate(rng):
            if k == 1:
                per_iteration = self.ops - ops_at_start
                if self.ops + per_iteration * (count - 1) > self.max_unroll:
                    self.error(D.unroll_limit(s.head_span, self.max_unroll,
                                              f" ({count:,} iterations of about {per_iteration:,} operations)"))
                    raise _Fatal()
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

    # --- expressions --------------------------------------------------------------------

    def expr(self, e: A.Expr) -> Value:
        return self._dispatch[type(e)](self, e)  # type: ignore[no-any-return]

    def expr_num(self, e: A.Num) -> Value:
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
        return Scalar("bool", self.const(e.value, "bool"))

    def expr_name(self, e: A.Name) -> Value:
        name = e.id
        for scope in reversed(self.scopes):
            b = scope.get(name)
            if b is not None:
                if b.value is POISON:
                    raise _Abort()
                return b.value
        if name in self.functions or name in BUILTINS or name in DIST_ARITY:
            raise self.fail(D.function_as_value(e.span, name))
        raise self.fail(D.undefined_name(e.span, name, self.visible_names()))

    def expr_unary(self, e: A.Unary) -> Value:
        chain = [e]  # `- - - x` or `!!!b`: walked with a loop, not a recursion per operator
        while isinstance(chain[-1].operand, A.Unary):
            chain.append(chain[-1].operand)  # type: ignore[arg-type]
        inner = chain[-1].operand
        v = self.scalar(self.expr(inner), inner.span, f"the operand of '{chain[-1].op}'")
        for u in reversed(chain):
            v = self.unary(u, v)
        return v

    def unary(self, e: A.Unary, v: Scalar) -> Scalar:
        if e.op == "!":
            self.need(v, ("bool",), "!", "a bool", e.span)
            return Scalar("bool", self.node("not", "bool", (v.ref,), e.span))
        self.need(v, ("int", "double"), e.op, "a number", e.span)
        if e.op == "+":
            return v
        return Scalar(v.ty, self.node("neg", v.ty, (v.ref,), e.span))

    _dispatch: dict[type, Callable[..., Value]] = {}

    def need(self, v: Scalar, types: tuple[str, ...], op: str, words: str, span: Span) -> None:
        if v.ty not in types:
            raise self.fail(D.operand_type(span, op, v.ty, words))

    def scalar(self, v: Value, span: Span, what: str) -> Scalar:
        if isinstance(v, Scalar):
            return v
        if isinstance(v, Arr):
            raise self.fail(D.array_as_scalar(span, what, self.type_text(v)))
        raise _Abort()

    def binary(self, e: A.Binary) -> Scalar:
        """A left-deep chain `a + b - c < d ...` with a loop over its operators (no recursion per term),
        in the same order as the recursion: left operand, right operand, operator."""
        if not isinstance(e.left, A.Binary):  # the common case, without the list
            left = self.scalar(self.expr(e.left), e.left.span, f"the left operand of '{e.op}'")
            right = self.scalar(self.expr(e.right), e.right.span, f"the right operand of '{e.op}'")
            return self.combine(e, left, right)
        spine = [e]
        while isinstance(spine[-1].left, A.Binary):
            spine.append(spine[-1].left)  # type: ignore[arg-type]
        first = spine[-1].left
        left = self.scalar(self.expr(first), first.span, f"the left operand of '{spine[-1].op}'")
        for b in reversed(spine):
            right = self.scalar(self.expr(b.right), b.right.span, f"the right operand of '{b.op}'")
            left = self.combine(b, left, right)
        return left

    def combine(self, e: A.Binary, left: Scalar, right: Scalar) -> Scalar:
        op = e.op
        if op in ("&&", "||"):
            for v, sub in ((left, e.left), (right, e.right)):
                if v.ty != "bool":
                    raise self.fail(D.operand_type(sub.span, op, v.ty, "bool operands"))
            return Scalar("bool", self.node("and" if op == "&&" else "or", "bool", (left.ref, right.ref), e.span))
        if op in ("==", "!=") and (left.ty == "bool" or right.ty == "bool"):
            if left.ty != right.ty:
                raise self.fail(D.operand_type(e.op_span, op, f"{left.ty} and {right.ty}", "two bools or two numbers"))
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
        v = self.expr(e)
        if isinstance(v, Scalar):
            n = self.nodes[v.ref]
            if n.op == "const" and v.ty == "int":
                return n.attr  # type: ignore[return-value]
        v = self.scalar(v, e.span, what)
        return self.const_int_of(v, e.span, what)

    def const_int_of(self, v: Scalar, span: Span, what: str) -> int:
        n = self.nodes[v.ref]
        if n.level == RANDOM:
            name, dspan = self.draw_name(n.witness)
            raise self.fail(D.random_compile_time(span, what, name, dspan))
        if n.level == DET:
            w = self.nodes[n.witness]
            raise self.fail(D.runtime_compile_time(span, what, str(w.attr[0])))  # type: ignore[index]
        if v.ty != "int":
            raise self.fail(D.not_integer(span, what, v.ty))
        return int(n.attr)  # type: ignore[call-overload]

    def flat_index(self, arr: Arr, indices: tuple[A.Expr, ...], span: Span) -> tuple[int, tuple[int, ...]]:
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
        out = []
        for n in reversed(arr.shape):
            out.append(flat % n)
            flat //= n
        return out[::-1]

    def element(self, arr: Arr, flat: int, span: Span) -> int:
        ref = arr.elems[flat]
        if ref < 0:
            assert arr.param is not None
            ref = self.param_node(arr.param, flat, arr.base, span)
            arr.elems[flat] = ref
        return ref

    def materialize(self, arr: Arr) -> None:
        for i, r in enumerate(arr.elems):
            if r < 0:
                self.element(arr, i, self.param_infos[arr.param].span if arr.param else Span(1, 1, 1, 1, 0, 0, True))

    def index(self, e: A.Index) -> Value:
        base = self.expr(e.base)
        if isinstance(base, _Poison):
            raise _Abort()
        if not isinstance(base, Arr):
            name = e.base.id if isinstance(e.base, A.Name) else "this value"
            raise self.fail(D.not_an_array(e.base.span, name, self.type_text(base)))
        flat, rest = self.flat_index(base, e.indices, e.span)
        if not rest:
            return Scalar(base.base, self.element(base, flat, e.span))
        size = math.prod(rest)
        self.tick(e.span, size)
        sub = Arr(base.base, rest, [self.element(base, flat + k, e.span) for k in range(size)])
        return sub

    def member(self, e: A.Member) -> Value:
        base = self.expr(e.base)
        if not isinstance(base, Arr):
            raise self.fail(D.not_an_array(e.base.span, e.name, self.type_text(base)))
        if e.name == "Length" and e.args is None:
            return Scalar("int", self.const(math.prod(base.shape), "int"))
        if e.name == "GetLength" and e.args is not None:
            if len(e.args) != 1:
                raise self.fail(D.wrong_arg_count(e.span, "GetLength", "1 argument", len(e.args)))
            d = self.const_int(e.args[0], "the dimension of GetLength")
            if not 0 <= d < len(base.shape):
                raise self.fail(D.bad_dimension(e.args[0].span, d, len(base.shape)))
            return Scalar("int", self.const(base.shape[d], "int"))
        raise self.fail(D.undefined_name(e.name_span, e.name, ["Length", "GetLength"]))

    def call(self, e: A.Call) -> Value:
        if e.func in DIST_ARITY:
            raise self.fail(D.dist_not_here(e.span, e.func))
        b = self.lookup(e.func)
        if b is not None and e.func not in self.functions:
            raise self.fail(D.not_callable(e.func_span, e.func))
        if e.func == "len":
            if len(e.args) != 1:
                raise self.fail(D.wrong_arg_count(e.span, "len", "1 argument", len(e.args)))
            arr = self.expr(e.args[0])
            if not isinstance(arr, Arr):
                raise self.fail(D.not_an_array(e.args[0].span, "the argument of len", self.type_text(arr)))
            return Scalar("int", self.const(arr.shape[0], "int"))
        if e.func in BUILTINS:
            return self.builtin(e)
        fn = self.functions.get(e.func)
        if fn is None:
            candidates = list(self.functions) + list(BUILTINS) + ["len"] + list(DIST_ARITY)
            raise self.fail(D.undefined_function(e.func_span, e.func, candidates))
        return self.inline(fn, e)

    def builtin(self, e: A.Call) -> Scalar:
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
                                                    str(p.type), self.type_text(v)))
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
        if isinstance(result, _Poison):
            raise _Abort()
        return result

    def convert(self, v: Value, ty: A.TypeRef, span: Span, what: str) -> Value:
        """Check that ``v`` can be stored as ``ty`` (int widens to double; nothing else converts)."""
        if isinstance(v, _Poison):
            raise _Abort()
        dims = self.dims_of(ty)
        if dims is None:
            if isinstance(v, Arr):
                raise self.fail(D.type_mismatch(span, what, ty.base, self.type_text(v)))
            if v.ty == ty.base or (v.ty == "int" and ty.base == "double"):
                return Scalar(ty.base, v.ref)
            help = None
            if ty.base == "bool":
                help = "compare to get a bool, e.g. `x > 0`"
            elif ty.base == "int" and v.ty == "double":
                help = "PSP has no implicit narrowing; declare the variable as double"
            raise self.fail(D.type_mismatch(span, what, ty.base, v.ty, help))
        if not isinstance(v, Arr):
            raise self.fail(D.type_mismatch(span, what, str(ty), v.ty))
        if v.base != ty.base or len(v.shape) != len(dims) or any(
                d is not None and d != s for d, s in zip(dims, v.shape)):
            raise self.fail(D.type_mismatch(span, what, str(ty), self.type_text(v)))
        return v

    def type_text(self, v: Value) -> str:
        if isinstance(v, Arr):
            return f"{v.base}[{', '.join(map(str, v.shape))}]"
        if isinstance(v, Scalar):
            return v.ty
        return "an erroneous value"

    # --- draws --------------------------------------------------------------------------

    def draw(self, e: A.Call, target: str) -> Value:
        name = e.func
        if len(e.args) != DIST_ARITY[name]:
            raise self.fail(D.wrong_arg_count(e.span, name, f"{DIST_ARITY[name]} argument"
                                              f"{'s' if DIST_ARITY[name] > 1 else ''} ({DIST_SIGNATURES[name]})",
                                              len(e.args)))
        vals = [self.expr(a) for a in e.args]
        if name == "Gaussian" and isinstance(vals[0], Arr):
            return self.mvn(e, vals, target)
        args: list[Scalar] = []
        for v, a in zip(vals, e.args):
            s = self.scalar(v, a.span, f"an argument of {name}")
            if s.ty == "bool":
                raise self.fail(D.type_mismatch(a.span, f"argument of {name}", "a number", "bool"))
            args.append(s)
        self.check_dist_args(e, name, args)
        ref = self.node(name.lower(), DIST_TYPE[name], tuple(a.ref for a in args), e.span)
        self.nodes[ref].label = target
        return Scalar(DIST_TYPE[name], ref)

    def check_dist_args(self, e: A.Call, name: str, args: list[Scalar]) -> None:
        rules = {
            "Gaussian": [(1, lambda x: x >= 0, "the variance must be >= 0")],
            "Bernoulli": [(0, lambda x: 0 <= x <= 1, "p must be between 0 and 1")],
            "Beta": [(0, lambda x: x > 0, "a must be > 0"), (1, lambda x: x > 0, "b must be > 0")],
            "Gamma": [(0, lambda x: x > 0, "the shape must be > 0"), (1, lambda x: x > 0, "the rate must be > 0"),
                      (1, _finite_inverse, "the rate is so small that 1/rate overflows a double")],
            "Exponential": [(0, lambda x: x > 0, "the rate must be > 0"),
                            (0, _finite_inverse, "the rate is so small that 1/rate overflows a double")],
            "Poisson": [(0, lambda x: x >= 0, "the rate must be >= 0")],
        }
        for i, ok, msg in rules[name]:
            n = self.nodes[args[i].ref]
            if n.op == "const" and not (math.isfinite(float(n.attr)) and ok(n.attr)):  # type: ignore[arg-type]
                raise self.fail(D.dist_arg(e.args[i].span, name, f"{msg}, found {n.attr}"))
        n = self.nodes[args[0].ref]
        if name == "Poisson" and n.op == "const" and n.attr > MAX_POISSON_RATE:  # type: ignore[operator]
            raise self.fail(D.dist_arg_too_large(e.args[0].span, name, "the rate", n.attr, f"{MAX_POISSON_RATE:g}",
                                                 "a count must fit in a 64-bit int"))

    def mvn(self, e: A.Call, vals: list[Value], target: str) -> Value:
        mu, sigma = vals
        assert isinstance(mu, Arr)
        if len(mu.shape) != 1 or mu.base == "bool":
            raise self.fail(D.dist_signature(e.args[0].span, "Gaussian", f"the mean vector must be double[k], "
                                             f"found {self.type_text(mu)}"))
        k = mu.shape[0]
        if not isinstance(sigma, Arr) or sigma.shape != (k, k) or sigma.base == "bool":
            raise self.fail(D.dist_signature(e.args[1].span, "Gaussian",
                                             f"the covariance must be double[{k}, {k}] to match the mean, "
                                             f"found {self.type_text(sigma)}"))
        self.tick(e.span, k * k + k)
        self.materialize(mu)
        self.materialize(sigma)
        cells = [self.nodes[r] for r in sigma.elems]
        if all(c.op == "const" for c in cells):
            m = np.array([float(c.attr) for c in cells]).reshape(k, k)  # type: ignore[arg-type]
            problem = covariance_problem(m)
            if problem:
                raise self.fail(D.dist_arg(e.args[1].span, "Gaussian", problem))
        ref = self.node("mvn", f"double[{k}]", tuple(mu.elems) + tuple(sigma.elems), e.span, k)
        self.nodes[ref].label = target
        elems = []
        for j in range(k):
            self.tick(e.span)
            r = len(self.nodes)
            self.nodes.append(Node(r, "elem", "double", (ref,), RANDOM, j, e.span, self.ctx, ref, f"{target}[{j}]"))
            elems.append(r)
        return Arr("double", (k,), elems)


_Elaborator._dispatch = {
    A.Num: _Elaborator.expr_num, A.BoolLit: _Elaborator.expr_bool, A.Name: _Elaborator.expr_name,
    A.Binary: _Elaborator.binary, A.Unary: _Elaborator.expr_unary, A.Index: _Elaborator.index,
    A.Call: _Elaborator.call, A.Member: _Elaborator.member,
}


def _compact(nodes: list[Node], output: int) -> tuple[list[Node], int]:
    """Drop the nodes the output does not read, renumbering the rest in order."""
    live = bytearray(len(nodes))
    live[output] = 1
    for n in reversed(nodes):
        if live[n.id]:
            for a in n.args:
                live[a] = 1
    new_id = [-1] * len(nodes)
    out: list[Node] = []
    for n in nodes:
        if live[n.id]:
            new_id[n.id] = len(out)
            n.id = len(out)
            out.append(n)
    for n in out:
        n.args = tuple(new_id[a] for a in n.args)
        n.witness = new_id[n.witness] if n.witness >= 0 else -1
    return out, new_id[output]


def _finite_inverse(x: float) -> bool:
    return math.isfinite(1.0 / x)


def covariance_problem(m: np.ndarray) -> str | None:
    """Why a matrix is not a valid covariance (symmetric positive semidefinite), or None."""
    if not np.all(np.isfinite(m)):
        return "the covariance has a non-finite entry"
    if np.array_equal(m, m.T):
        try:
            np.linalg.cholesky(m)
            return None  # positive definite: the common case, checked cheaply
        except np.linalg.LinAlgError:
            pass
    scale = max(1.0, float(np.max(np.abs(m))))
    if not np.allclose(m, m.T, rtol=0, atol=1e-9 * scale):
        i, j = np.unravel_index(int(np.argmax(np.abs(m - m.T))), m.shape)
        return f"the covariance is not symmetric: entry [{i}, {j}] is {m[i, j]} but [{j}, {i}] is {m[j, i]}"
    w = np.linalg.eigvalsh((m + m.T) / 2)
    if w[0] < -1e-9 * scale:
        return f"the covariance is not positive semidefinite (smallest eigenvalue {w[0]:.3g})"
    return None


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
