"""Elaboration: an AST plus input shapes in, a checked, inlined and unrolled IR out.

Resolves names, checks types, tracks which values are compile-time constants,
deterministic functions of the parameters, or random; inlines calls, unrolls
loops, folds constants and checks indices. Errors are collected: a statement
that fails is skipped and its target poisoned so that it causes no cascade.

One job per module, each a class in one chain of subclasses (``state`` is the first, ``Elaborator`` here
the last): ``builder`` (IR nodes), ``scopes`` (functions, parameters, names), ``expressions``,
``arrays``, ``calls``, ``draws``, ``statements``. This module adds the dispatch on node classes (``expr``,
``stmt``: the elaborator's one ``match`` on them) and the whole-program driver.
"""

from __future__ import annotations

import sys

from ... import diagnostics as D
from ..._gc import paused
from ...ir.program import IRProgram
from .. import ast as A
from .builder import compact
from .statements import Statements
from .values import ASSUMED_LENGTH, DEFAULT_MAX_UNROLL, POISON, Abort, Arr, Binding, Fatal, Scalar, Value

__all__ = ["ASSUMED_LENGTH", "DEFAULT_MAX_UNROLL", "POISON", "RECURSION_LIMIT", "Arr", "Binding", "Elaborator",
           "Scalar", "Value", "elaborate"]

RECURSION_LIMIT = 5000  # while elaborating: room for ~900 levels of nested expressions, calls or blocks


def elaborate(program: A.Program, source_name: str, *, entry: str | None = None,
              shapes: dict[str, object] | None = None, max_unroll: int = DEFAULT_MAX_UNROLL,
              assume_unknown: bool = False) -> tuple[IRProgram | None, list[D.Diagnostic]]:
    """Elaborate ``program`` for the given input shapes (array dims, and values of int parameters)."""
    el = Elaborator(program, source_name, shapes or {}, max_unroll, assume_unknown)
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


class Elaborator(Statements):
    """The whole elaborator: every part's methods, the dispatch on node classes and the driver."""
    def expr(self, e: A.Expr) -> Value:
        """The value of an expression, dispatched on its node class."""
        kind = type(e)  # the commonest kinds first, by identity (cheaper than class patterns)
        if kind is A.Name:
            return self.expr_name(e)  # type: ignore[arg-type]
        if kind is A.Index:
            return self.index(e)  # type: ignore[arg-type]
        if kind is A.Binary:
            return self.binary(e)  # type: ignore[arg-type]
        if kind is A.Num:
            return self.expr_num(e)  # type: ignore[arg-type]
        match e:
            case A.Name():
                return self.expr_name(e)
            case A.Num():
                return self.expr_num(e)
            case A.Index():
                return self.index(e)
            case A.Binary():
                return self.binary(e)
            case A.Call():
                return self.call(e)
            case A.Unary():
                return self.expr_unary(e)
            case A.Member():
                return self.member(e)
            case A.BoolLit():
                return self.expr_bool(e)

    def stmt(self, s: A.Stmt) -> None:
        """Elaborate one statement; a failed one is skipped, and every one costs an operation."""
        self.cur_span = s.span
        ops_before = self.ops
        try:
            match s:
                case A.VarDecl():
                    self.stmt_decl(s)
                case A.Assign():
                    self.stmt_assign(s)
                case A.For():
                    self.stmt_for(s)
                case A.Block():  # here, not in a method: one stack frame per nested block
                    self.scopes.append({})
                    try:
                        for t in s.stmts:
                            self.stmt(t)
                    finally:
                        self.scopes.pop()
                case A.Return():
                    self.error(D.return_not_last(s.span))
        except Abort:
            pass
        if self.ops == ops_before:
            self.tick(s.span)  # every statement costs at least one operation, so loops of them are bounded

    def run(self, entry: str | None) -> IRProgram | None:
        """Elaborate the entry function (the last one, or ``entry``); its IR program, or None on errors."""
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
        except Fatal:
            return None
        if self.diags or not isinstance(result, Scalar):
            return None
        params = [self.param_infos[p.name] for p in fn.params]
        nodes, output = compact(self.nodes, result.ref, self.draws)
        return IRProgram(self.source_name, fn.name, params, nodes, output, self.contexts)

