"""The one place that decides the order of the stages: source -> AST -> IR -> factor graph.

The CLI, the Python API, the language server and the tests all call these
functions; nothing else chains stages. Every failure in the program or its
inputs is raised as ``CompileError`` with its diagnostics.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from . import diagnostics as D
from .frontend import ast as A
from .frontend.elaborate import DEFAULT_MAX_UNROLL, elaborate
from .frontend.parse import parse
from .frontend.shapes import shapes_from_values
from .inference.params import locate_values
from .ir.program import IRProgram
from .limits import INT_LIMIT as _INT_LIMIT
from .source import MAX_SOURCE_BYTES, SourceFile
from .values import ParamValues

if TYPE_CHECKING:
    from .inference.query import QueryPlan


def read_source(path: str | Path) -> SourceFile:
    """Read a .psp file; a missing file or one that is not UTF-8 is a CompileError."""
    p = Path(path)
    try:
        with p.open("rb") as f:
            data = f.read(MAX_SOURCE_BYTES + 1)  # never more: /dev/zero or a huge file stops here
    except OSError as e:
        raise CompileError([D.file_unreadable(str(path), str(e.strerror or e))], None) from None
    return source_from_bytes(str(path), data)


def source_from_bytes(name: str, data: bytes) -> SourceFile:
    """Decode a program's bytes as UTF-8 (dropping a BOM); a located error if too large or not UTF-8."""
    if len(data) > MAX_SOURCE_BYTES:
        raise CompileError([D.source_too_large(name, MAX_SOURCE_BYTES)], None)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        good = data[: e.start].decode("utf-8", errors="replace")
        src = SourceFile(name, good)
        sp = src.span(len(good), len(good))
        raise CompileError([D.not_utf8(sp, e.start)], src) from None
    if text.startswith("\ufeff"):
        text = text[1:]
    return SourceFile(name, text)


CompileError = D.CompileError


def entry_function(program: A.Program, entry: str | None) -> A.Function | None:
    """The function named `entry` (default: the last one in the file), or None if there is none."""
    if entry is None:
        return program.functions[-1] if program.functions else None
    for fn in program.functions:
        if fn.name == entry:
            return fn
    return None


@dataclass
class Compilation:
    """One program compiled for one input shape: what each stage produced, and every diagnostic.

    ``ast`` is None when the text could not be parsed, ``ir`` when it could not be elaborated (or was not
    asked for); ``diagnostics`` holds every error found. The query plan is built on first use.
    """

    source: SourceFile
    ast: A.Program | None
    ir: IRProgram | None
    diagnostics: list[D.Diagnostic]
    _query_plan: QueryPlan | None = field(default=None, repr=False)

    @property
    def ok(self) -> bool:
        """No errors."""
        return not self.diagnostics

    def raise_errors(self) -> Compilation:
        """Raise the diagnostics as a CompileError, if there are any; else return self."""
        if self.diagnostics:
            raise CompileError(self.diagnostics, self.source)
        return self

    @property
    def query_plan(self) -> QueryPlan:
        """The query plan (inference), built on first use; a compilation with errors has none."""
        if self._query_plan is None:
            from .inference.query import QueryPlan  # here: compiling alone (the CLI, the editor) needs no scipy

            self.raise_errors()
            assert self.ir is not None
            self._query_plan = QueryPlan(self.ir)
        return self._query_plan


def compile(source: SourceFile, *, entry: str | None = None, shapes: dict[str, Any] | None = None,
            params: dict[str, Any] | None = None, params_name: str | None = None,
            max_unroll: int = DEFAULT_MAX_UNROLL, assume_unknown: bool = False,
            stop_after: str = "ir") -> Compilation:
    """Parse and (unless ``stop_after="ast"``) elaborate, collecting every diagnostic; never raises for
    errors in the program or its shapes. Shapes come from ``shapes`` (name -> dims, or an int's value)
    and/or ``params``; with ``assume_unknown``, unknown array lengths are assumed (``pspc check``)."""
    program, syntax_errors = parse(source)
    if program is None or stop_after == "ast":
        return Compilation(source, program, None, syntax_errors)
    all_shapes, shape_errors = _shapes(source, program, entry, shapes, params, params_name)
    if shape_errors:
        return Compilation(source, program, None, _located(syntax_errors + shape_errors, source, params))
    ir, errors = elaborate(program, source.name, entry=entry, shapes=all_shapes, max_unroll=max_unroll,
                           assume_unknown=assume_unknown)
    diagnostics = syntax_errors + errors
    if ir is None and not diagnostics:
        diagnostics = [D.elaboration_empty()]
    return Compilation(source, program, ir if not diagnostics else None, _located(diagnostics, source, params))


def _located(diagnostics: list[D.Diagnostic], source: SourceFile, params: dict[str, Any] | None) -> list[D.Diagnostic]:
    """Errors about values read from a parameter file point into the file (file:line:col)."""
    if params is None or not diagnostics:
        return diagnostics
    return locate_values(CompileError(diagnostics, source), params).diagnostics


def _shapes(source: SourceFile, program: A.Program, entry: str | None, shapes: dict[str, Any] | None,
            params: dict[str, Any] | None, params_name: str | None) -> tuple[dict[str, Any], list[D.Diagnostic]]:
    """The entry's array shapes and int values, from a parameter object and/or ``--shape`` options."""
    all_shapes: dict[str, Any] = {}
    fn = entry_function(program, entry)
    if params is not None and fn is not None:
        found, errors = shapes_from_values(fn, params, params_name)
        if errors:
            return {}, errors
        all_shapes.update(found)
    for name, dims in (shapes or {}).items():
        decl = next((p for p in fn.params if p.name == name), None) if fn else None
        if decl is None:
            cands = [p.name for p in fn.params] if fn else []
            return {}, [D.unknown_param(fn.name_span if fn else source.span(0, 0), name, "--shape", cands)]
        if decl.type.dims is None and decl.type.base != "int":
            return {}, [D.shape_of_scalar(decl.name_span, name, decl.type.base)]
        if decl.type.dims is None and isinstance(dims, tuple) and len(dims) == 1:
            dims = dims[0]
        all_shapes[name] = dims
    return all_shapes, []


def compile_source(source: SourceFile, **options: Any) -> Compilation:
    """``compile``, raising the diagnostics as a CompileError when there are any."""
    return compile(source, **options).raise_errors()


def check_source(source: SourceFile, *, entry: str | None = None, shapes: dict[str, Any] | None = None,
                 params: dict[str, Any] | None = None, max_unroll: int = DEFAULT_MAX_UNROLL) -> list[D.Diagnostic]:
    """Every error the front end finds. Unknown array lengths are assumed, so no shapes are needed."""
    return compile(source, entry=entry, shapes=shapes, params=params, max_unroll=max_unroll,
                   assume_unknown=True).diagnostics


def parse_shape_option(text: str) -> tuple[str, tuple[int, ...]]:
    """``x=300,2`` -> ("x", (300, 2)); ``N=5`` -> ("N", (5,)); ``N=-5`` -> ("N", (-5,)) (an int's value).

    Every number must be written in digits and fit in a 64-bit int; sizes are checked
    against the declaration (and the unroll limit) when the program is elaborated."""
    name, sep, dims = text.partition("=")
    if not sep or not name.strip():
        raise ValueError(D.shape_option_form(text))
    values: list[int] = []
    for d in (part.strip() for part in dims.split(",")):
        if not re.fullmatch(r"-?[0-9]+", d):
            number = re.fullmatch(r"[-+]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][-+]?[0-9]+)?", d)
            raise ValueError(D.shape_option_not_whole(text, d if number else None))
        if len(d.lstrip("-")) > 19 or not -(2**63) <= int(d) < 2**63:
            raise ValueError(D.shape_option_range(d))
        values.append(int(d))
    if len(values) > 1 and any(v < 0 for v in values):
        raise ValueError(D.shape_option_negative(text))
    return name.strip(), tuple(values)


MAX_PARAMS_BYTES = 64 * 2**20  # a parameter file larger than this is refused (read at most this + 1 bytes)
MAX_PARAMS_DEPTH = 32  # nesting of lists in a parameter value (a rank-32 array is far beyond any real input)
_WS = re.compile(r"[ \t\n\r]*")
_BIG_NUMBER = re.compile(r"[0-9]{19}|[eE]\+?0*[1-9][0-9]{2}")  # a literal that may reach 2**63 or overflow


def load_params(path: str | Path) -> ParamValues:
    """Read a parameter file: one JSON object. Bad JSON is a CompileError pointing at the file.

    The object is read member by member so that each parameter's value keeps its position
    (``ParamValues.positions``): later errors about a value point at ``file:line:col``.
    Limits: MAX_PARAMS_BYTES, MAX_PARAMS_DEPTH, integers below 2**63 in magnitude, finite numbers,
    no duplicate keys.
    """
    name = str(path)
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_PARAMS_BYTES + 1)
    except OSError as e:
        raise CompileError([D.file_unreadable(name, str(e.strerror or e))], None) from None
    if len(data) > MAX_PARAMS_BYTES:
        raise CompileError([D.params_too_large(name, MAX_PARAMS_BYTES)], None)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise CompileError([D.input_error(name, D.file_not_utf8())], None) from None
    if text.startswith("\ufeff"):
        text = " " + text[1:]  # keep offsets (and so columns) of the rest
    def position(offset: int) -> tuple[int, int]:
        return text.count("\n", 0, offset) + 1, offset - text.rfind("\n", 0, offset)

    def fail(offset: int, message: str) -> CompileError:
        line, col = position(offset)
        return CompileError([D.input_error(f"{name}:{line}:{col}", message)], None)

    def dup_hook(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for k, v in pairs:
            if k in out:
                raise ValueError(D.params_duplicate_key(k))
            out[k] = v
        return out

    # the range checks are Python calls per number: used only when the text has a number that needs them
    big = _BIG_NUMBER.search(text) is not None
    decoder = json.JSONDecoder(parse_constant=_reject_constant, parse_int=_parse_int if big else None,
                               parse_float=_parse_float if big else None, object_pairs_hook=dup_hook)

    def decode(i: int, what: str) -> tuple[Any, int]:
        try:
            return decoder.raw_decode(text, i)
        except json.JSONDecodeError as e:
            raise fail(e.pos, D.params_invalid_json(e.msg)) from None
        except RecursionError:
            raise fail(i, D.params_too_deep(what, MAX_PARAMS_DEPTH)) from None
        except ValueError as e:
            raise fail(i, f"{what}: {e}") from None

    values = ParamValues(name)
    line, line_at = 1, 0  # the line of offset line_at, advanced member by member (linear in the file)
    i = _WS.match(text, 0).end()  # type: ignore[union-attr]
    if not text.startswith("{", i):
        if i == len(text):
            raise fail(i, D.params_empty())
        decode(i, "the file")  # a JSON error, if any, is the better message
        raise CompileError([D.input_error(name, D.params_not_object())], None)
    i = _WS.match(text, i + 1).end()  # type: ignore[union-attr]
    if text.startswith("}", i):
        i += 1
    else:
        while True:
            if not text.startswith('"', i):
                raise fail(i, D.params_expect_key())
            key_at = i
            key, i = decode(i, "a key")
            i = _WS.match(text, i).end()  # type: ignore[union-attr]
            if not text.startswith(":", i):
                raise fail(i, D.params_expect_colon())
            i = _WS.match(text, i + 1).end()  # type: ignore[union-attr]
            if key in values:
                raise fail(key_at, D.params_duplicate_key(key))
            at = i
            value, i = decode(i, D.params_value_of(key))
            if _depth(value, MAX_PARAMS_DEPTH) > MAX_PARAMS_DEPTH:
                raise fail(at, D.params_too_deep(D.params_value_of(key), MAX_PARAMS_DEPTH))
            values[key] = value
            line += text.count("\n", line_at, at)
            line_at = at
            values.positions[key] = (line, at - text.rfind("\n", 0, at))
            i = _WS.match(text, i).end()  # type: ignore[union-attr]
            if text.startswith(",", i):
                i = _WS.match(text, i + 1).end()  # type: ignore[union-attr]
                continue
            if text.startswith("}", i):
                i += 1
                break
            raise fail(i, D.params_expect_comma() if i < len(text) else D.params_not_closed())
    i = _WS.match(text, i).end()  # type: ignore[union-attr]
    if i != len(text):
        raise fail(i, D.params_extra_data())
    return values


def _parse_int(s: str) -> int:
    if len(s.lstrip("-")) > 19 or abs(v := int(s)) >= _INT_LIMIT:
        raise ValueError(D.params_number_range(s if len(s) <= 40 else s[:20] + "..." + s[-8:]))
    return v


def _parse_float(s: str) -> float:
    v = float(s)
    if v in (float("inf"), float("-inf")):
        raise ValueError(D.params_number_range(s if len(s) <= 40 else s[:20] + "..." + s[-8:]))
    return v


def _depth(v: Any, limit: int) -> int:
    """The nesting depth of lists/objects in v, exploring at most limit + 1 levels (each element once)."""
    d = 0
    level = [v]
    while d <= limit:
        nxt: list[Any] = []
        found = False
        for y in level:
            t = type(y)
            if t is list:
                nxt += y
                found = True
            elif t is dict:
                nxt += y.values()
                found = True
        if not found:
            return d
        d += 1
        level = nxt
    return d


def _reject_constant(name: str) -> None:
    raise ValueError(D.params_constant(name))
