"""The elaborator's shared state: the program, its input shapes and the options in, the diagnostics collected out.

Every part of the elaborator (builder, scopes, expressions, arrays, calls, draws, statements) is a class
in this chain of subclasses, and ``Elaborator`` in ``__init__`` is the last; the few methods that an
earlier part calls but a later part defines are declared here.
"""

from __future__ import annotations

from ... import diagnostics as D
from ...ir.program import Node, ParamInfo
from .. import ast as A
from .values import Abort, Binding, Value


class State:
    """The elaborator's shared state: program, shapes, options, IR nodes so far and diagnostics."""
    def __init__(self, program: A.Program, source_name: str, shapes: dict[str, object],
                 max_unroll: int, assume_unknown: bool) -> None:
        self.program = program
        self.source_name = source_name
        self.shapes = shapes
        self.max_unroll = max_unroll
        self.assume_unknown = assume_unknown
        self.nodes: list[Node] = []
        self.consts: dict[tuple[str, object], int] = {}
        self.draws: list[int] = []  # every draw node, in order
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
        """Record a diagnostic, once per code and span."""
        key = (d.code, d.span.start, d.span.end)
        if key not in self._seen:
            self._seen.add(key)
            self.diags.append(d)

    def fail(self, d: D.Diagnostic) -> Abort:
        """Record a diagnostic; the exception that abandons the current statement."""
        self.error(d)
        return Abort()

    def loop_text(self) -> str:
        """The current loop variables and their values, e.g. `i = 3, j = 0`."""
        return ", ".join(f"{k} = {v}" for k, v in self.loop_stack)

    # --- defined by later parts ---------------------------------------------------------

    def expr(self, e: A.Expr) -> Value:
        """The value of an expression (``Elaborator.expr``)."""
        raise NotImplementedError

    def stmt(self, s: A.Stmt) -> None:
        """Elaborate a statement; a failed one is skipped (``Elaborator.stmt``)."""
        raise NotImplementedError

    def const_int(self, e: A.Expr, what: str) -> int:
        """An expression that must be a compile-time int (``Expressions.const_int``)."""
        raise NotImplementedError

    def run_body(self, fn: A.Function) -> Value:
        """Elaborate a function body in the current scopes; its return value (``Statements.run_body``)."""
        raise NotImplementedError

