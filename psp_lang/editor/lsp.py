"""The language server (`pspc lsp`): one function per editor request, all answers from the driver.

Diagnostics on open and change, hover, document symbols, go to definition, find
references, completion, formatting, and a code lens with the certified bound when
a parameter file sits beside the program (NAME.params.json, or one named in a
first-line comment `// params: FILE`). Nothing is printed to stdout but the protocol.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path
from urllib.parse import unquote, urlparse

from lsprotocol import types as T
from pygls.lsp.server import LanguageServer

from .. import __version__, driver
from .. import diagnostics as D
from ..frontend.parse import parse
from ..ir.program import DRAWS, RANDOM, draw_dependencies
from ..source import SourceFile, Span
from .symbols import Index, build_index

KEYWORDS = ["bool", "int", "double", "for", "return", "True", "False"]
DIST_DOCS = {
    "Gaussian": ("Gaussian(mean, variance)", "A normal draw. The second argument is the VARIANCE (not the standard "
                 "deviation); variance 0 is a point mass. With a vector mean Mu (double[k]) and a covariance "
                 "Sigma (double[k, k], symmetric positive semidefinite) it draws a double[k]."),
    "Bernoulli": ("Bernoulli(p)", "A bool that is True with probability p, 0 <= p <= 1."),
    "Beta": ("Beta(a, b)", "A double in [0, 1] with shape parameters a, b > 0."),
    "Gamma": ("Gamma(shape, rate)", "A positive double with shape > 0 and rate > 0 (mean shape / rate)."),
    "Exponential": ("Exponential(rate)", "A positive double with rate > 0 (mean 1 / rate)."),
    "Poisson": ("Poisson(rate)", "A count (int) with rate >= 0."),
}
BUILTIN_DOCS = {
    "abs": "abs(x)", "sqrt": "sqrt(x)", "exp": "exp(x)", "log": "log(x)", "sin": "sin(x)", "cos": "cos(x)",
    "tan": "tan(x)", "atan2": "atan2(y, x)", "pow": "pow(x, y)", "min": "min(a, b)", "max": "max(a, b)",
    "floor": "floor(x)", "ceil": "ceil(x)", "len": "len(a): the length of a's first dimension",
}


class _Doc:
    """What the server knows about one open document, recomputed on each change."""

    def __init__(self, uri: str, text: str) -> None:
        self.uri = uri
        self.source = SourceFile(_path(uri) or uri, text)
        program, _ = parse(self.source)
        self.index: Index | None = build_index(program) if program is not None else None
        self.diagnostics = driver.check_source(self.source) if text.strip() else []
        self.info = _randomness(self.source) if not self.diagnostics else {}
        self.query: tuple[object, Path | None] | None = None  # filled by _query on first use


def _path(uri: str) -> str | None:
    u = urlparse(uri)
    return unquote(u.path) if u.scheme == "file" else None


def _randomness(source: SourceFile) -> dict[str, tuple[bool, list[str]]]:
    """For each variable name: whether it is random and which draws it depends on (assumed shapes)."""
    try:
        ir = driver.compile_source(source, assume_unknown=True, max_unroll=200_000).ir
    except (D.CompileError, RecursionError):
        return {}
    masks = draw_dependencies(ir)
    names: dict[int, str] = {n.id: (n.label.split("[")[0] or n.op) for n in ir.nodes if n.op in DRAWS}
    out: dict[str, tuple[bool, list[str]]] = {}
    for n in ir.nodes:
        if not n.label:
            continue
        base = n.label.split("[")[0]
        rnd, deps = out.get(base, (False, []))
        if n.level == RANDOM:
            m = masks[n.id]
            ds = sorted({names[i] for i in names if m >> i & 1})
            deps = sorted(set(deps) | set(ds))
            rnd = True
        out[base] = (rnd, deps)
    return out


server = LanguageServer("pspc", __version__)
_docs: dict[str, _Doc] = {}


def _range(doc: _Doc, span: Span) -> T.Range:
    lines = doc.source.text.split("\n")
    # Span columns count code points; LSP counts UTF-16 units: the document's codec converts
    start = T.Position(line=max(span.line - 1, 0), character=max(span.col - 1, 0))
    end = T.Position(line=max(span.end_line - 1, 0), character=max(span.end_col - 1, 0))
    codec = server.workspace.position_codec
    return codec.range_to_client_units(lines, T.Range(start=start, end=end))


def _offset(doc: _Doc, pos: T.Position) -> int:
    lines = doc.source.text.split("\n")
    p = server.workspace.position_codec.position_from_client_units(lines, pos)
    line = min(p.line, len(lines) - 1)
    return sum(len(x) + 1 for x in lines[:line]) + min(p.character, len(lines[line]))


def _refresh(ls: LanguageServer, uri: str, version: int | None) -> _Doc:
    text = ls.workspace.get_text_document(uri).source
    doc = _Doc(uri, text)
    _docs[uri] = doc
    diags = []
    for d in doc.diagnostics:
        if d.file is not None and d.file != doc.source.name:
            continue
        diags.append(T.Diagnostic(range=_range(doc, d.span), message=d.message + (f"\n{d.help}" if d.help else ""),
                                  severity=T.DiagnosticSeverity.Error if d.severity == "error"
                                  else T.DiagnosticSeverity.Warning, code=d.code, source="pspc"))
    diags.extend(_risk_diagnostics(doc))
    ls.text_document_publish_diagnostics(T.PublishDiagnosticsParams(uri=uri, diagnostics=diags, version=version))
    return doc


@server.feature(T.TEXT_DOCUMENT_DID_OPEN)
def did_open(ls: LanguageServer, params: T.DidOpenTextDocumentParams) -> None:
    _refresh(ls, params.text_document.uri, params.text_document.version)


@server.feature(T.TEXT_DOCUMENT_DID_CHANGE)
def did_change(ls: LanguageServer, params: T.DidChangeTextDocumentParams) -> None:
    _refresh(ls, params.text_document.uri, params.text_document.version)


@server.feature(T.TEXT_DOCUMENT_DID_SAVE)
def did_save(ls: LanguageServer, params: T.DidSaveTextDocumentParams) -> None:
    _refresh(ls, params.text_document.uri, None)
    caps = ls.client_capabilities.workspace
    if caps is not None and caps.code_lens is not None and caps.code_lens.refresh_support:
        ls.workspace_code_lens_refresh(None)  # the bound may have moved: ask the editor to re-query lenses


@server.feature(T.TEXT_DOCUMENT_DID_CLOSE)
def did_close(ls: LanguageServer, params: T.DidCloseTextDocumentParams) -> None:
    _docs.pop(params.text_document.uri, None)


def _doc(ls: LanguageServer, uri: str) -> _Doc:
    return _docs.get(uri) or _refresh(ls, uri, None)


@server.feature(T.TEXT_DOCUMENT_HOVER)
def hover(ls: LanguageServer, params: T.HoverParams) -> T.Hover | None:
    doc = _doc(ls, params.text_document.uri)
    if doc.index is None:
        return None
    off = _offset(doc, params.position)
    sym, ref = doc.index.at(off)
    if ref is not None and ref.is_call:
        if ref.name in DIST_DOCS:
            sig, text = DIST_DOCS[ref.name]
            return T.Hover(contents=T.MarkupContent(kind=T.MarkupKind.Markdown, value=f"```psp\n{sig}\n```\n{text}"),
                           range=_range(doc, ref.span))
        if ref.name in BUILTIN_DOCS:
            return T.Hover(contents=T.MarkupContent(kind=T.MarkupKind.Markdown,
                                                    value=f"```psp\n{BUILTIN_DOCS[ref.name]}\n```\nbuilt-in"),
                           range=_range(doc, ref.span))
    if sym is None:
        return None
    lines = [f"```psp\n{sym.type if sym.kind == 'function' else sym.type + ' ' + sym.name}\n```", f"*{sym.kind}*"]
    if sym.kind != "function":
        rnd, deps = doc.info.get(sym.name, (False, []))
        if rnd:
            lines.append("random: depends on the draw" + ("s " if len(deps) > 1 else " ")
                         + ", ".join(f"`{d}`" for d in deps))
        elif sym.name in doc.info or sym.kind == "parameter":
            lines.append("deterministic")
    return T.Hover(contents=T.MarkupContent(kind=T.MarkupKind.Markdown, value="\n\n".join(lines)),
                   range=_range(doc, (ref.span if ref else sym.span)))


@server.feature(T.TEXT_DOCUMENT_DOCUMENT_SYMBOL)
def document_symbol(ls: LanguageServer, params: T.DocumentSymbolParams) -> list[T.DocumentSymbol]:
    doc = _doc(ls, params.text_document.uri)
    if doc.index is None:
        return []
    kinds = {"parameter": T.SymbolKind.Variable, "local": T.SymbolKind.Variable,
             "loop variable": T.SymbolKind.Variable}
    out = []
    for s in doc.index.symbols:
        if s.kind != "function":
            continue
        children = [T.DocumentSymbol(name=c.name, kind=kinds[c.kind], range=_range(doc, c.whole),
                                     selection_range=_range(doc, c.span), detail=f"{c.kind}: {c.type}")
                    for c in doc.index.symbols if c.function == s.name and c.kind != "function"]
        out.append(T.DocumentSymbol(name=s.name, kind=T.SymbolKind.Function, range=_range(doc, s.whole),
                                    selection_range=_range(doc, s.span), detail=s.type, children=children))
    return out


@server.feature(T.TEXT_DOCUMENT_DEFINITION)
def definition(ls: LanguageServer, params: T.DefinitionParams) -> T.Location | None:
    doc = _doc(ls, params.text_document.uri)
    if doc.index is None:
        return None
    sym, _ = doc.index.at(_offset(doc, params.position))
    return T.Location(uri=doc.uri, range=_range(doc, sym.span)) if sym else None


@server.feature(T.TEXT_DOCUMENT_REFERENCES)
def references(ls: LanguageServer, params: T.ReferenceParams) -> list[T.Location]:
    doc = _doc(ls, params.text_document.uri)
    if doc.index is None:
        return []
    sym, _ = doc.index.at(_offset(doc, params.position))
    if sym is None:
        return []
    spans = doc.index.references(sym)
    if not params.context.include_declaration:
        spans = spans[1:]
    return [T.Location(uri=doc.uri, range=_range(doc, s)) for s in spans]


@server.feature(T.TEXT_DOCUMENT_COMPLETION, T.CompletionOptions(trigger_characters=["."]))
def completion(ls: LanguageServer, params: T.CompletionParams) -> T.CompletionList:
    doc = _doc(ls, params.text_document.uri)
    items = [T.CompletionItem(label=k, kind=T.CompletionItemKind.Keyword) for k in KEYWORDS]
    for name, (sig, text) in DIST_DOCS.items():
        args = sig[sig.index("(") + 1:-1].split(", ")
        snippet = name + "(" + ", ".join(f"${{{i + 1}:{a}}}" for i, a in enumerate(args)) + ")"
        items.append(T.CompletionItem(label=name, kind=T.CompletionItemKind.Function, detail=sig, documentation=text,
                                      insert_text=snippet, insert_text_format=T.InsertTextFormat.Snippet))
    for name, sig in BUILTIN_DOCS.items():
        items.append(T.CompletionItem(label=name, kind=T.CompletionItemKind.Function, detail=sig))
    items.append(T.CompletionItem(label="GetLength", kind=T.CompletionItemKind.Method, detail="a.GetLength(d)"))
    items.append(T.CompletionItem(label="Length", kind=T.CompletionItemKind.Property, detail="a.Length"))
    if doc.index is not None:
        fn = doc.index.in_function(_offset(doc, params.position))
        seen = set()
        for s in doc.index.symbols:
            if (s.function == fn or s.kind == "function") and s.name not in seen:
                seen.add(s.name)
                items.append(T.CompletionItem(label=s.name, detail=s.type,
                                              kind=T.CompletionItemKind.Function if s.kind == "function"
                                              else T.CompletionItemKind.Variable))
    return T.CompletionList(is_incomplete=False, items=items)


@server.feature(T.TEXT_DOCUMENT_FORMATTING)
def formatting(ls: LanguageServer, params: T.DocumentFormattingParams) -> list[T.TextEdit] | None:
    doc = _doc(ls, params.text_document.uri)
    try:
        text = driver.format_text(doc.source)
    except D.CompileError:
        return None  # syntax errors: nothing to format (the diagnostics say why)
    if text == doc.source.text:
        return []
    lines = doc.source.text.split("\n")
    end = T.Position(line=len(lines), character=0)
    return [T.TextEdit(range=T.Range(start=T.Position(line=0, character=0), end=end), new_text=text)]


def _params_file(doc: _Doc) -> Path | None:
    path = _path(doc.uri)
    if path is None:
        return None
    p = Path(path)
    m = re.match(r"\s*//\s*params:\s*(\S+)", doc.source.line_text(1))
    if m:
        cand = (p.parent / m.group(1)).resolve()
        return cand if cand.exists() else None
    cand = p.with_name(p.stem + ".params.json")
    return cand if cand.exists() else None


def _query(doc: _Doc):  # type: ignore[no-untyped-def]
    """The query for the parameter file beside the program: computed once per document version
    (the riskiest-step diagnostic and the code lens both read it)."""
    if doc.query is not None:
        return doc.query
    pf = _params_file(doc)
    if pf is None or doc.diagnostics:
        doc.query = (None, pf)
        return doc.query
    from ..api import Program

    try:
        params = json.loads(pf.read_text(encoding="utf-8"))
        doc.query = (Program(doc.source).query(params), pf)
    except (D.CompileError, ValueError, OSError) as e:
        doc.query = (e, pf)
    return doc.query


def _risk_diagnostics(doc: _Doc) -> list[T.Diagnostic]:
    r, _ = _query(doc)
    if r is None or isinstance(r, Exception) or not r.risks:
        return []
    k = r.risks[0]
    line = doc.source.line_text(k.line)
    span = Span(k.line, k.col, k.line, len(line) + 1, 0, 0)
    return [T.Diagnostic(range=_range(doc, span), severity=T.DiagnosticSeverity.Information, source="pspc",
                         message=f"riskiest step: {k}")]


@server.feature(T.TEXT_DOCUMENT_CODE_LENS)
def code_lens(ls: LanguageServer, params: T.CodeLensParams) -> list[T.CodeLens]:
    doc = _doc(ls, params.text_document.uri)
    r, pf = _query(doc)
    if r is None or doc.index is None or not doc.index.functions:
        return []
    fn = list(doc.index.functions.values())[-1]
    if isinstance(r, Exception):
        title = f"pspc: cannot query with {pf.name if pf else 'the parameters'}: " + str(r).splitlines()[0]
    else:
        title = (f"Pr(safe) in {r.interval_text()}: {r.verdict} at {r.threshold:g}"
                 f" ({pf.name if pf else ''})")
    return [T.CodeLens(range=_range(doc, fn.name_span), command=T.Command(title=title, command=""))]


def serve() -> None:
    # stdout carries the protocol: anything else printed there would corrupt it
    real_stdout = sys.stdout
    sys.stdout = sys.stderr
    try:
        server.start_io(sys.stdin.buffer, real_stdout.buffer)
    finally:
        sys.stdout = real_stdout
