"""The one place that decides the order of the stages: source -> AST -> IR -> factor graph.

The CLI, the Python API, the language server and the tests all call these
functions; nothing else chains stages. Every failure in the program or its
inputs is raised as ``CompileError`` with its diagnostics.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from . import diagnostics as D
from .frontend import ast as A
from .frontend.elaborate import DEFAULT_MAX_UNROLL, elaborate
from .frontend.parse import parse
from .ir.program import IRProgram
from .source import MAX_SOURCE_BYTES, SourceFile
from .values import ParamValues


@dataclass
class Compiled:
    source: SourceFile
    ast: A.Program
    ir: IRProgram


def read_source(path: str | Path) -> SourceFile:
    """Read a .psp file; a missing file or one that is not UTF-8 is a CompileError."""
    p = Path(path)
    try:
        with p.open("rb") as f:
            data = f.read(MAX_SOURCE_BYTES + 1)  # never more: /dev/zero or a huge file stops here
    except OSError as e:
        raise CompileError([D.input_error(str(path), f"cannot read the file: {e.strerror or e}")], None) from None
    return source_from_bytes(str(path), data)


def source_from_bytes(name: str, data: bytes) -> SourceFile:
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


def parse_source(source: SourceFile, *, keep_repaired: bool = False) -> A.Program:
    """The AST. With keep_repaired, a tree whose only syntax errors were repaired is returned too,
    and its errors are left for the caller (see compile_source)."""
    program, errors = parse(source)
    if program is None or (errors and not keep_repaired):
        raise CompileError(errors, source)
    return program


def entry_function(program: A.Program, entry: str | None) -> A.Function | None:
    if entry is None:
        return program.functions[-1] if program.functions else None
    for fn in program.functions:
        if fn.name == entry:
            return fn
    return None


def compile_source(source: SourceFile, *, entry: str | None = None, shapes: dict[str, Any] | None = None,
                   params: dict[str, Any] | None = None, params_name: str | None = None,
                   max_unroll: int = DEFAULT_MAX_UNROLL, assume_unknown: bool = False) -> Compiled:
    """Parse and elaborate. Shapes come from ``shapes`` (name -> dims, or an int's value) and/or ``params``."""
    from .frontend.shapes import shapes_from_values

    program, syntax_errors = parse(source)
    if program is None:
        raise CompileError(syntax_errors, source)
    all_shapes: dict[str, Any] = {}
    fn = entry_function(program, entry)
    if params is not None and fn is not None:
        found, errors = shapes_from_values(fn, params, params_name)
        if errors:
            raise CompileError(syntax_errors + errors, source)
        all_shapes.update(found)
    if shapes:
        for name, dims in shapes.items():
            decl = next((p for p in fn.params if p.name == name), None) if fn else None
            if decl is None:
                cands = [p.name for p in fn.params] if fn else []
                raise CompileError([D.unknown_param(fn.name_span if fn else source.span(0, 0), name, "--shape",
                                                    cands)], source)
            if decl.type.dims is None and decl.type.base != "int":
                raise CompileError([D.param_error(decl.name_span, name, f"it is a {decl.type.base}, so --shape cannot "
                                                  "set it: --shape gives array sizes and int values")], source)
            if decl.type.dims is None and isinstance(dims, tuple) and len(dims) == 1:
                dims = dims[0]
            all_shapes[name] = dims
    ir, errors = elaborate(program, source.name, entry=entry, shapes=all_shapes, max_unroll=max_unroll,
                           assume_unknown=assume_unknown)
    if syntax_errors or errors or ir is None:
        raise CompileError(syntax_errors + errors or [D.internal("elaboration produced no program")], source)
    return Compiled(source, program, ir)


def check_source(source: SourceFile, *, entry: str | None = None, shapes: dict[str, Any] | None = None,
                 params: dict[str, Any] | None = None, max_unroll: int = DEFAULT_MAX_UNROLL) -> list[D.Diagnostic]:
    """Every error the front end finds. Unknown array lengths are assumed, so no shapes are needed."""
    try:
        compile_source(source, entry=entry, shapes=shapes, params=params, max_unroll=max_unroll,
                       assume_unknown=True)
    except CompileError as e:
        return e.diagnostics
    return []


def parse_shape_option(text: str) -> tuple[str, tuple[int, ...]]:
    """``x=300,2`` -> ("x", (300, 2)); ``N=5`` -> ("N", (5,)); ``N=-5`` -> ("N", (-5,)) (an int's value).

    Every number must be written in digits and fit in a 64-bit int; sizes are checked
    against the declaration (and the unroll limit) when the program is elaborated."""
    name, sep, dims = text.partition("=")
    if not sep or not name.strip():
        raise ValueError(f"--shape expects NAME=N[,M], e.g. x=300,2; got {text!r}")
    values: list[int] = []
    for d in (part.strip() for part in dims.split(",")):
        if not re.fullmatch(r"-?[0-9]+", d):
            hint = ""
            if re.fullmatch(r"[-+]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][-+]?[0-9]+)?", d):
                hint = f" ({d!r} is not a whole number written in digits)"
            raise ValueError(f"--shape expects whole numbers after '=', e.g. x=300,2; got {text!r}{hint}")
        if len(d.lstrip("-")) > 19 or not -(2**63) <= int(d) < 2**63:
            raise ValueError(f"--shape value {d[:30]}{'...' if len(d) > 30 else ''} does not fit in a 64-bit int")
        values.append(int(d))
    if len(values) > 1 and any(v < 0 for v in values):
        raise ValueError(f"--shape sizes cannot be negative; got {text!r}")
    return name.strip(), tuple(values)


MAX_PARAMS_BYTES = 64 * 2**20  # a parameter file larger than this is refused (read at most this + 1 bytes)
MAX_PARAMS_DEPTH = 32  # nesting of lists in a parameter value (a rank-32 array is far beyond any real input)
_INT_LIMIT = 2**63  # JSON integers are 64-bit in every other reader; anything larger is a mistake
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
        raise CompileError([D.input_error(name, f"cannot read the file: {e.strerror or e}")], None) from None
    if len(data) > MAX_PARAMS_BYTES:
        raise CompileError([D.params_too_large(name, MAX_PARAMS_BYTES)], None)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise CompileError([D.input_error(name, "the file is not valid UTF-8")], None) from None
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
            raise fail(e.pos, f"invalid JSON: {e.msg}") from None
        except RecursionError:
            raise fail(i, D.params_too_deep(what, MAX_PARAMS_DEPTH)) from None
        except ValueError as e:
            raise fail(i, f"{what}: {e}") from None

    values = ParamValues(name)
    line, line_at = 1, 0  # the line of offset line_at, advanced member by member (linear in the file)
    i = _WS.match(text, 0).end()  # type: ignore[union-attr]
    if not text.startswith("{", i):
        if i == len(text):
            raise fail(i, "invalid JSON: the file is empty; expected a JSON object mapping parameter names to values")
        decode(i, "the file")  # a JSON error, if any, is the better message
        raise CompileError([D.input_error(name, "expected a JSON object mapping parameter names to values")], None)
    i = _WS.match(text, i + 1).end()  # type: ignore[union-attr]
    if text.startswith("}", i):
        i += 1
    else:
        while True:
            if not text.startswith('"', i):
                raise fail(i, "invalid JSON: Expecting property name enclosed in double quotes")
            key_at = i
            key, i = decode(i, "a key")
            i = _WS.match(text, i).end()  # type: ignore[union-attr]
            if not text.startswith(":", i):
                raise fail(i, "invalid JSON: Expecting ':' delimiter")
            i = _WS.match(text, i + 1).end()  # type: ignore[union-attr]
            if key in values:
                raise fail(key_at, D.params_duplicate_key(key))
            at = i
            value, i = decode(i, f"the value of '{key}'")
            if _depth(value, MAX_PARAMS_DEPTH) > MAX_PARAMS_DEPTH:
                raise fail(at, D.params_too_deep(f"the value of '{key}'", MAX_PARAMS_DEPTH))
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
            raise fail(i, "invalid JSON: Expecting ',' delimiter" if i < len(text) else
                       "invalid JSON: the object is not closed; expected '}'")
    i = _WS.match(text, i).end()  # type: ignore[union-attr]
    if i != len(text):
        raise fail(i, "invalid JSON: Extra data after the object")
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
    raise ValueError(f"{name} is not a number a parameter can take (NaN and infinities are rejected)")


def format_text(source: SourceFile) -> str:
    """The canonical layout; a file with syntax errors is a CompileError (nothing is rewritten)."""
    from .editor.format import format_source

    parse_source(source)
    return format_source(source)
