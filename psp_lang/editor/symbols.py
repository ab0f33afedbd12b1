"""An editor's index: an AST in, declarations and references with spans out (hover, go to, find, complete)."""

from __future__ import annotations

from dataclasses import dataclass, field

from .. import diagnostics as D
from ..distributions import FAMILIES
from ..frontend import ast as A
from ..source import Span


@dataclass
class Symbol:
    """A declared name: a function, parameter, local or loop variable, with its type and spans."""

    name: str
    kind: str  # "function" | "parameter" | "local" | "loop variable"
    type: str
    span: Span  # the name at its declaration
    function: str  # the enclosing function ("" for functions)
    whole: Span  # the whole declaration
    inferred: bool = False  # a local declared by its first assignment: its type comes from the compiled IR


@dataclass
class Ref:
    """One use of a name, resolved to the symbol it refers to (None if undeclared)."""

    name: str
    span: Span
    function: str
    is_call: bool
    symbol: Symbol | None = None


@dataclass
class Index:
    """The symbols and references of one program, for editor look-ups by text offset."""

    symbols: list[Symbol] = field(default_factory=list)
    refs: list[Ref] = field(default_factory=list)
    calls: list[A.Call] = field(default_factory=list)
    functions: dict[str, A.Function] = field(default_factory=dict)

    def at(self, offset: int) -> tuple[Symbol | None, Ref | None]:
        """The symbol declared at, or referenced at, a 0-based text offset."""
        for s in self.symbols:
            if s.span.start <= offset <= s.span.end:
                return s, None
        for r in self.refs:
            if r.span.start <= offset <= r.span.end:
                return r.symbol, r
        return None, None

    def in_function(self, offset: int) -> str | None:
        """The name of the function whose text contains a 0-based offset, or None."""
        for name, fn in self.functions.items():
            if fn.span.start <= offset <= fn.span.end:
                return name
        return None

    def references(self, sym: Symbol) -> list[Span]:
        """The spans of a symbol's declaration and of every reference to it."""
        return [sym.span] + [r.span for r in self.refs if r.symbol is sym]


def build_index(program: A.Program) -> Index:
    """Collect the declarations and references of a program into an Index."""
    ix = Index()
    for fn in program.functions:
        ix.functions.setdefault(fn.name, fn)
        ix.symbols.append(Symbol(fn.name, "function", f"{fn.ret} {fn.name}("
                                 + ", ".join(f"{p.type} {p.name}" for p in fn.params) + ")", fn.name_span, "", fn.span))
    fsyms = {s.name: s for s in ix.symbols}
    for fn in program.functions:
        scope: dict[str, Symbol] = {}
        for p in fn.params:
            s = Symbol(p.name, "parameter", str(p.type), p.name_span, fn.name, p.span)
            ix.symbols.append(s)
            scope.setdefault(p.name, s)
        _walk_stmt(fn.body, fn.name, scope, ix)
    for r in ix.refs:
        if r.is_call and r.symbol is None:
            r.symbol = fsyms.get(r.name)
    return ix


def _declare(ix: Index, scope: dict[str, Symbol], name: str, kind: str, ty: str, span: Span, whole: Span,
             fn: str, inferred: bool = False) -> None:
    s = Symbol(name, kind, ty, span, fn, whole, inferred)
    ix.symbols.append(s)
    scope.setdefault(name, s)


def _walk_stmt(s: A.Stmt, fn: str, scope: dict[str, Symbol], ix: Index) -> None:
    if isinstance(s, A.VarDecl):
        if s.init is not None:
            _walk_expr(s.init, fn, scope, ix)
        _declare(ix, scope, s.name, "local", str(s.type), s.name_span, s.span, fn)
    elif isinstance(s, A.Assign):
        _walk_expr(s.value, fn, scope, ix)
        for e in s.indices:
            _walk_expr(e, fn, scope, ix)
        if s.target in scope:
            ix.refs.append(Ref(s.target, s.target_span, fn, False, scope[s.target]))
        else:
            ty = _dist_type(s.value) or D.inferred_type()
            _declare(ix, scope, s.target, "local", ty, s.target_span, s.span, fn, inferred=True)
    elif isinstance(s, A.For):
        for e in (s.start, s.cond, s.step):
            _walk_expr(e, fn, scope | ({} if s.var in scope else {}), ix)
        if s.declared or s.var not in scope:
            _declare(ix, scope, s.var, "loop variable", "int", s.var_span, s.head_span, fn)
        _walk_expr(s.cond, fn, scope, ix)
        _walk_stmt(s.body, fn, scope, ix)
    elif isinstance(s, A.Block):
        for t in s.stmts:
            _walk_stmt(t, fn, scope, ix)
    elif isinstance(s, A.Return):
        _walk_expr(s.value, fn, scope, ix)


def _dist_type(e: A.Expr) -> str | None:
    if isinstance(e, A.Call) and e.func in FAMILIES:
        return FAMILIES[e.func].result
    return None


def _walk_expr(e: A.Expr, fn: str, scope: dict[str, Symbol], ix: Index) -> None:
    stack: list[A.Expr] = [e]
    while stack:
        x = stack.pop()
        if isinstance(x, A.Name):
            if not any(r.span == x.span for r in ix.refs[-4:]):
                ix.refs.append(Ref(x.id, x.span, fn, False, scope.get(x.id)))
        elif isinstance(x, A.Call):
            ix.calls.append(x)
            ix.refs.append(Ref(x.func, x.func_span, fn, True))
            stack.extend(x.args)
        elif isinstance(x, A.Binary):
            stack.extend((x.left, x.right))
        elif isinstance(x, A.Unary):
            stack.append(x.operand)
        elif isinstance(x, A.Index):
            stack.append(x.base)
            stack.extend(x.indices)
        elif isinstance(x, A.Member):
            stack.append(x.base)
            stack.extend(x.args or ())


WORKER_MEMORY = 4 * 2**30  # address-space limit of the live-query worker process


def query_worker() -> None:
    """The language server's query worker process (see lsp._QueryRunner): one JSON request a line on
    stdin, one JSON answer a line on stdout. It lives here so that the process imports neither pygls
    nor lsprotocol (a second or more of start-up)."""
    import json
    import sys
    from pathlib import Path

    from .. import driver
    from ..source import SourceFile

    try:
        import resource

        resource.setrlimit(resource.RLIMIT_AS, (WORKER_MEMORY, WORKER_MEMORY))
    except (ImportError, ValueError, OSError):
        pass
    from ..api import Program  # numpy, scipy: imported once per worker

    out = sys.stdout.buffer
    sys.stdout = sys.stderr
    out.write(b"ready\n")
    out.flush()
    for line in sys.stdin.buffer:
        req = json.loads(line)
        pf = Path(req["params"])
        risk = None
        try:
            r = Program(SourceFile(req["name"], req["text"])).query(driver.load_params(pf))
            title = f"Pr(safe) in {r.interval_text()}: {r.verdict} at {r.threshold:g} ({pf.name})"
            if r.risks:
                k = r.risks[0]
                risk = [k.line, k.col, f"riskiest step: {k}"]
        except (D.CompileError, ValueError, OSError, MemoryError, RecursionError) as e:
            title = D.lens_query_failed(pf.name, (str(e).strip().splitlines() or [type(e).__name__])[0])
        except Exception as e:  # noqa: BLE001 - a bug in the engine must not take the worker down
            title = D.lens_internal_error(e)
        out.write(json.dumps({"title": title, "risk": risk}).encode() + b"\n")
        out.flush()
