"""The language server (`pspc lsp`): one function per editor request, all answers from the driver.

Diagnostics on open and change, hover, document symbols, go to definition, find
references, completion, formatting, and a code lens with the certified bound when
a parameter file sits beside the program (NAME.params.json, or one named in a
first-line comment `// params: FILE`). Nothing is printed to stdout but the protocol.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import os
import re
import select
import subprocess
import sys
import threading
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any, BinaryIO
from urllib.parse import unquote, urlparse

import cattrs
from cattrs.v import format_exception
from lsprotocol import types as T
from pygls.io_ import StdoutWriter
from pygls.lsp.server import LanguageServer
from pygls.protocol import LanguageServerProtocol

from .. import __version__, driver
from .. import diagnostics as D
from ..source import SourceFile, Span
from .format import format_text
from .hover import BUILTIN_DOCS, KEYWORDS, dist_docs, hover_at, local_types, param_shapes, randomness
from .symbols import Index, build_index, query_worker

LIVE_QUERY_BUDGET = 2.0  # seconds a live (code lens) query may take before it is abandoned
LIVE_QUERY_MAX_NODES = 50_000  # programs unrolling to more nodes get no live query at all
MAX_MESSAGE_BYTES = 64 * 2**20  # a Content-Length over this is refused before anything is allocated
LIVE_ANALYSIS_MAX_CHARS = 2**20  # larger documents are not parsed on each change
MAX_HEADER_LINE = 8192
MAX_HEADERS = 32
SHAPES_MAX_BYTES = 2**20  # parameter files read for the hover's lengths (larger ones are not read per change)


class _Doc:
    """What the server knows about one open document, recomputed on each change:
    one parse and one elaboration (unknown lengths assumed); the query runs elsewhere (_QueryRunner)."""

    def __init__(self, uri: str, text: str, version: int | None = None) -> None:
        self.uri = uri
        self.version = version
        self.source = SourceFile(_path(uri) or uri, text)
        self.index: Index | None = None
        self.diagnostics: list[D.Diagnostic] = []
        self.info: dict[str, tuple[bool, list[str]]] = {}
        self.types: dict[str, str] = {}  # locals declared by first assignment -> their compiled type
        self.shapes: dict[str, str] = {}  # parameters -> their type with the parameter file's lengths
        self.shapes_from = ""
        self.shapes_function = ""
        self.nodes = 0
        self.query: dict[str, Any] | None = None  # {"title", "risk"} once the live query answered
        self.pending: asyncio.Future[Any] | None = None
        self.published: list[T.Diagnostic] = []
        if len(text) > LIVE_ANALYSIS_MAX_CHARS:
            self.diagnostics = [D.lsp_document_too_large(len(text), LIVE_ANALYSIS_MAX_CHARS)]
            return
        try:
            comp = driver.compile(self.source, assume_unknown=True, stop_after="ir" if text.strip() else "ast")
            if comp.ast is not None:
                self.index = build_index(comp.ast)
                self._read_shapes(comp.ast)
            if not text.strip():
                return
            self.diagnostics = comp.diagnostics
            ir = comp.ir
            if ir is not None and not self.diagnostics:
                self.nodes = len(ir.nodes)
                if self.nodes <= 200_000:  # hover's random/deterministic facts: skipped on huge unrolls
                    self.info = randomness(ir)
                    self.types = local_types(ir)
        except RecursionError:
            self.diagnostics = [D.lsp_nests_too_deeply()]


    def _read_shapes(self, ast: Any) -> None:
        """The entry parameters' lengths from the parameter file beside the program (files up to 1 MiB,
        parsed again only when the file changes; one that does not parse is ignored here: the code lens
        reports it)."""
        pf = _params_file(self)
        fn = driver.entry_function(ast, None)
        if pf is None or fn is None:
            return
        try:
            st = pf.stat()
            if st.st_size > SHAPES_MAX_BYTES:
                return
            key = (str(pf), st.st_mtime_ns, st.st_size)
            if _shapes_cache.get("key") != key:
                _shapes_cache.clear()
                _shapes_cache.update(key=key, values=json.loads(pf.read_text(encoding="utf-8")))
            values = _shapes_cache["values"]
        except (OSError, ValueError, RecursionError):
            return
        if isinstance(values, dict):
            self.shapes = param_shapes([(p.name, p.type.base, len(p.type.dims or ())) for p in fn.params], values)
            self.shapes_from = pf.name
            self.shapes_function = fn.name


_shapes_cache: dict[str, Any] = {}  # the last parameter file read for hovers: its (path, mtime, size) and values


def _path(uri: str) -> str | None:
    u = urlparse(uri)
    return unquote(u.path) if u.scheme == "file" else None


class _Protocol(LanguageServerProtocol):
    """pygls' protocol, but error replies never carry a Python traceback (it goes to stderr instead)."""

    def _send_response(self, msg_id: Any, result: Any | None = None, error: T.ResponseError | None = None) -> None:
        if error is not None and error.data is not None:
            error = T.ResponseError(code=error.code, message=error.message.strip().splitlines()[-1][:500])
        super()._send_response(msg_id, result, error)


server = LanguageServer("pspc", __version__, protocol_cls=_Protocol)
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


def _refresh(ls: LanguageServer, uri: str, version: int | None, retry: bool = False) -> _Doc:
    """Recompute an open document: diagnostics are published at once; the live query (if a parameter
    file sits beside the program) runs in the query worker and republishes when it answers."""
    text = ls.workspace.get_text_document(uri).source  # an opened document: pygls holds its text
    doc = _Doc(uri, text, version)
    _docs[uri] = doc
    diags = []
    for d in doc.diagnostics:
        if d.file is not None and d.file != doc.source.name:
            continue
        diags.append(T.Diagnostic(range=_range(doc, d.span), message=d.message + (f"\n{d.help}" if d.help else ""),
                                  severity=T.DiagnosticSeverity.Error if d.severity == "error"
                                  else T.DiagnosticSeverity.Warning, code=d.code, source="pspc"))
    doc.published = diags
    ls.text_document_publish_diagnostics(T.PublishDiagnosticsParams(uri=uri, diagnostics=diags, version=version))
    _start_query(ls, doc, retry)
    return doc


@server.feature(T.TEXT_DOCUMENT_DID_OPEN)
def did_open(ls: LanguageServer, params: T.DidOpenTextDocumentParams) -> None:
    """Check a newly opened document and publish its diagnostics."""
    _refresh(ls, params.text_document.uri, params.text_document.version)


@server.feature(T.TEXT_DOCUMENT_DID_CHANGE)
def did_change(ls: LanguageServer, params: T.DidChangeTextDocumentParams) -> None:
    """Re-check an open document after an edit and publish its diagnostics."""
    if params.text_document.uri in _docs:
        _refresh(ls, params.text_document.uri, params.text_document.version)


@server.feature(T.TEXT_DOCUMENT_DID_SAVE)
def did_save(ls: LanguageServer, params: T.DidSaveTextDocumentParams) -> None:
    """Re-check an open document on save, retrying a live Pr(safe) query that ran over its budget."""
    old = _docs.get(params.text_document.uri)
    if old is None:
        return  # never opened: nothing is read from disk
    _refresh(ls, params.text_document.uri, old.version, retry=True)


@server.feature(T.TEXT_DOCUMENT_DID_CLOSE)
def did_close(ls: LanguageServer, params: T.DidCloseTextDocumentParams) -> None:
    """Forget a closed document."""
    _docs.pop(params.text_document.uri, None)


def _doc(ls: LanguageServer, uri: str) -> _Doc | None:
    """Only opened documents are served: any other URI gets a null answer (nothing is read from disk)."""
    return _docs.get(uri)


@server.feature(T.TEXT_DOCUMENT_HOVER)
def hover(ls: LanguageServer, params: T.HoverParams) -> T.Hover | None:
    """The hover text for the name or distribution under the cursor."""
    doc = _doc(ls, params.text_document.uri)
    if doc is None or doc.index is None:
        return None
    got = hover_at(doc.index, doc.info, _offset(doc, params.position), doc.types, doc.shapes, doc.shapes_from,
                   doc.shapes_function)
    if got is None:
        return None
    text, span = got
    return T.Hover(contents=T.MarkupContent(kind=T.MarkupKind.Markdown, value=text), range=_range(doc, span))


@server.feature(T.TEXT_DOCUMENT_DOCUMENT_SYMBOL)
def document_symbol(ls: LanguageServer, params: T.DocumentSymbolParams) -> list[T.DocumentSymbol] | None:
    """The outline: each function with its parameters and locals."""
    doc = _doc(ls, params.text_document.uri)
    if doc is None:
        return None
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
    """The declaration of the name under the cursor."""
    doc = _doc(ls, params.text_document.uri)
    if doc is None or doc.index is None:
        return None
    sym, _ = doc.index.at(_offset(doc, params.position))
    return T.Location(uri=doc.uri, range=_range(doc, sym.span)) if sym else None


@server.feature(T.TEXT_DOCUMENT_REFERENCES)
def references(ls: LanguageServer, params: T.ReferenceParams) -> list[T.Location] | None:
    """Every use of the name under the cursor (with its declaration when asked)."""
    doc = _doc(ls, params.text_document.uri)
    if doc is None:
        return None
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
def completion(ls: LanguageServer, params: T.CompletionParams) -> T.CompletionList | None:
    """Keywords, distributions, built-ins and the names in scope at the cursor."""
    doc = _doc(ls, params.text_document.uri)
    if doc is None:
        return None
    items = [T.CompletionItem(label=k, kind=T.CompletionItemKind.Keyword) for k in KEYWORDS]
    for name, (sig, text) in dist_docs().items():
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
    """One edit replacing the document with its `pspc fmt` form (nothing if it does not parse)."""
    doc = _doc(ls, params.text_document.uri)
    if doc is None:
        return None
    try:
        text = format_text(doc.source)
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
    try:
        cand = (p.parent / m.group(1)).resolve() if m else p.with_name(p.stem + ".params.json")
        return cand if cand.is_file() else None
    except (OSError, ValueError):
        return None


class _QueryRunner:
    """The live query, run in a separate worker process (started once, killed and restarted when a
    query overruns its budget), driven from one thread so the message loop never waits on it."""

    def __init__(self) -> None:
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="pspc-query")
        self._proc: subprocess.Popen[bytes] | None = None
        self.budget = float(os.environ.get("PSPC_LSP_QUERY_BUDGET", LIVE_QUERY_BUDGET))  # tests shorten it
        self._closed = False
        worker = f"from {query_worker.__module__} import {query_worker.__name__}; {query_worker.__name__}()"
        self.argv = [sys.executable, "-c", worker]

    def submit(self, request: dict[str, Any], current: Callable[[], bool]) -> Future[dict[str, Any] | None]:
        return self._pool.submit(self._run, request, current)

    def _ensure(self) -> subprocess.Popen[bytes] | None:
        if self._proc is not None and self._proc.poll() is None:
            return self._proc
        if self._closed:
            return None
        root = str(Path(__file__).resolve().parents[2])
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [root, os.environ.get("PYTHONPATH")])))
        try:
            proc = subprocess.Popen(self.argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env)
        except OSError:
            return None
        assert proc.stdout is not None
        self._proc = proc  # set now: stop() kills a worker that is still starting
        ready, _, _ = select.select([proc.stdout], [], [], 60)  # imports numpy/scipy once: not in the budget
        if not ready or proc.stdout.readline() != b"ready\n":
            self.stop()
            return None
        return proc

    def _run(self, request: dict[str, Any], current: Callable[[], bool]) -> dict[str, Any] | None:
        if self._closed or not current():
            return None  # a newer version of the document superseded this one before it started
        proc = self._ensure()
        if not current():
            return None  # superseded while the worker was starting
        if proc is None or proc.stdin is None or proc.stdout is None:
            return {"title": D.lsp_worker_failed("cannot be started"), "risk": None}
        try:
            proc.stdin.write(json.dumps(request).encode() + b"\n")
            proc.stdin.flush()
            ready, _, _ = select.select([proc.stdout], [], [], self.budget)
            line = proc.stdout.readline() if ready else b""
        except OSError:
            ready, line = [], b""
        if line:
            with contextlib.suppress(ValueError):
                return json.loads(line)  # type: ignore[no-any-return]
        self.stop()  # over budget (or the worker died): kill it, the next query starts a fresh one
        if ready:
            return {"title": D.lsp_worker_stopped(), "risk": None}
        return {"title": D.lsp_lens_timeout(self.budget), "risk": None, "timeout": True}

    def close(self) -> None:
        """At exit: drop queued queries and kill the worker (the process must not wait on them)."""
        self._closed = True
        self._pool.shutdown(wait=False, cancel_futures=True)
        self.stop()

    def stop(self) -> None:
        proc, self._proc = self._proc, None
        if proc is not None:
            proc.kill()
            proc.wait()


_runner = _QueryRunner()


_over_budget: dict[str, dict[str, Any]] = {}  # uri -> its last query's answer, when that ran over budget


def _start_query(ls: LanguageServer, doc: _Doc, retry: bool = False) -> None:
    pf = _params_file(doc)
    if pf is None or doc.diagnostics:
        return
    if retry:
        _over_budget.pop(doc.uri, None)
    elif doc.uri in _over_budget:  # not again on every keystroke: saving the file retries
        doc.query = _over_budget[doc.uri]
        return
    if doc.nodes > LIVE_QUERY_MAX_NODES:
        doc.query = {"title": D.lsp_lens_skipped(doc.nodes, LIVE_QUERY_MAX_NODES), "risk": None}
        return
    fut = _runner.submit({"name": doc.source.name, "text": doc.source.text, "params": str(pf)},
                         lambda: _docs.get(doc.uri) is doc)
    doc.pending = asyncio.wrap_future(fut)
    doc.pending.add_done_callback(lambda f: _query_done(ls, doc, f))


def _query_done(ls: LanguageServer, doc: _Doc, fut: asyncio.Future[Any]) -> None:
    """On the message loop: keep the answer only if the document has not changed since."""
    if fut.cancelled() or fut.exception() is not None or _docs.get(doc.uri) is not doc or fut.result() is None:
        return
    doc.query = fut.result()
    if doc.query and doc.query.get("timeout"):
        _over_budget[doc.uri] = doc.query
    risk = doc.query.get("risk") if doc.query else None
    if risk:
        line_no, col, message = risk
        line = doc.source.line_text(line_no)
        span = Span(line_no, col, line_no, len(line) + 1, 0, 0)
        diags = doc.published + [T.Diagnostic(range=_range(doc, span), severity=T.DiagnosticSeverity.Information,
                                              source="pspc", message=message)]
        ls.text_document_publish_diagnostics(T.PublishDiagnosticsParams(uri=doc.uri, diagnostics=diags,
                                                                        version=doc.version))
    caps = ls.client_capabilities.workspace
    if caps is not None and caps.code_lens is not None and caps.code_lens.refresh_support:
        ls.workspace_code_lens_refresh(None)  # the bound may have moved: ask the editor to re-query lenses


@server.feature(T.TEXT_DOCUMENT_CODE_LENS)
async def code_lens(ls: LanguageServer, params: T.CodeLensParams) -> list[T.CodeLens] | None:
    """The Pr(safe) lens on the entry function, once its live query has finished."""
    doc = _doc(ls, params.text_document.uri)
    if doc is None:
        return None
    if doc.pending is not None and not doc.pending.done():
        with contextlib.suppress(asyncio.TimeoutError):
            await asyncio.wait_for(asyncio.shield(doc.pending), timeout=90)  # the worker bounds it itself
    if doc.query is None or doc.index is None or not doc.index.functions or _docs.get(doc.uri) is not doc:
        return []
    fn = list(doc.index.functions.values())[-1]
    return [T.CodeLens(range=_range(doc, fn.name_span), command=T.Command(title=doc.query["title"], command=""))]


class _Writer(StdoutWriter):
    """stdout for the protocol; after `exit` closed it, late replies are dropped instead of raising."""

    def __init__(self, stdout: BinaryIO) -> None:
        super().__init__(stdout)
        self.closed = False

    def close(self) -> None:
        self.closed = True
        super().close()

    def write(self, data: bytes) -> None:
        if not self.closed:
            super().write(data)


class _FdReader:
    """Unbuffered reads of a file descriptor with a small buffer of its own: the reader thread may be
    blocked in it when the server exits, and (unlike sys.stdin.buffer) it holds no lock Python needs then."""

    def __init__(self, fd: int) -> None:
        self.fd = fd
        self.buf = bytearray()

    def _fill(self, want: int = 65536) -> bool:
        chunk = os.read(self.fd, max(65536, min(want, 2**20)))
        self.buf += chunk
        return bool(chunk)

    def readline(self, limit: int) -> bytes:
        while True:
            i = self.buf.find(b"\n", 0, limit)
            n = i + 1 if i >= 0 else (limit if len(self.buf) >= limit else 0)
            if n or not self._fill():
                n = n or len(self.buf)
                out = bytes(self.buf[:n])
                del self.buf[:n]
                return out

    def read(self, n: int) -> bytes:
        while len(self.buf) < n and self._fill(n - len(self.buf)):
            pass
        out = bytes(self.buf[:n])
        del self.buf[:n]
        return out


class _StreamError(Exception):
    """A framing error: the message stream cannot be resynchronised."""


def read_message(stream: Any) -> bytes | None:
    """One message body (None at the end of the stream). Header lines and the declared length are
    checked before anything is allocated for the body."""
    length: int | None = None
    headers = 0
    while True:
        line = stream.readline(MAX_HEADER_LINE + 1)
        if not line:
            return None
        if len(line) > MAX_HEADER_LINE:
            raise _StreamError(D.lsp_header_too_long(MAX_HEADER_LINE))
        if not line.strip():
            if length is not None:
                break
            if headers:
                raise _StreamError(D.lsp_no_content_length())
            continue  # a stray blank line between messages
        headers += 1
        if headers > MAX_HEADERS:
            raise _StreamError(D.lsp_too_many_headers(MAX_HEADERS))
        name, sep, value = line.partition(b":")
        if not sep:
            raise _StreamError(D.lsp_malformed_header(line))
        if name.strip().lower() == b"content-length":
            v = value.strip()
            if not v.isdigit():
                raise _StreamError(D.lsp_bad_content_length(v))
            if len(v) > 12 or int(v) > MAX_MESSAGE_BYTES:
                raise _StreamError(D.lsp_message_too_large(v.decode(), MAX_MESSAGE_BYTES))
            length = int(v)
    body = stream.read(length)
    return body if len(body) == length else None


def _reply_error(protocol: LanguageServerProtocol, msg_id: Any, code: int, message: str) -> None:
    # a plain dict: JSON-RPC wants "id": null when the id could not be read (lsprotocol would drop it)
    protocol._send_data({"jsonrpc": "2.0", "id": msg_id, "error": {"code": code, "message": message}})


def _valid_id(v: Any) -> bool:
    return isinstance(v, str) or (isinstance(v, int) and not isinstance(v, bool))


def _why(exc: BaseException, type_: Any) -> str:
    """lsprotocol's range checks say what is wrong ("Position.line should be in range ..."): keep them."""
    if isinstance(exc, ValueError) and "should be" in str(exc):
        return str(exc)
    return format_exception(exc, type_)


def dispatch(protocol: LanguageServerProtocol, body: bytes) -> None:
    """Handle one message body: every request gets a result or a JSON-RPC error, whatever it holds."""
    try:
        data = json.loads(body)
    except (ValueError, RecursionError):
        _reply_error(protocol, None, -32700, D.rpc_parse_error())
        return
    if not isinstance(data, dict):
        _reply_error(protocol, None, -32600, D.rpc_not_object())
        return
    msg_id = data.get("id")
    has_id = "id" in data and msg_id is not None
    method = data.get("method")
    if data.get("jsonrpc") != "2.0" or (has_id and not _valid_id(msg_id)) or ("method" in data and
                                                                          not isinstance(method, str)):
        _reply_error(protocol, msg_id if _valid_id(msg_id) else None, -32600, D.rpc_bad_envelope())
        return
    is_request = has_id and method is not None
    if method is None:
        if not has_id:
            _reply_error(protocol, None, -32600, D.rpc_no_method())
            return  # else a response to one of our requests
    elif protocol._shutdown and method != T.EXIT:
        if is_request:
            _reply_error(protocol, msg_id, -32600, D.rpc_shutting_down())
        return
    elif protocol._workspace is None and method not in (T.INITIALIZE, T.EXIT):
        if is_request:
            _reply_error(protocol, msg_id, -32002, D.rpc_not_initialized())
        return
    try:
        message = protocol.structure_message(data)
    except Exception as e:  # noqa: BLE001 - pygls raises JsonRpcInvalidParams or JsonRpcInternalError
        if is_request:
            cause = e.__cause__
            why = ("; ".join(cattrs.transform_error(cause, format_exception=_why))
                   if isinstance(cause, cattrs.BaseValidationError)
                   else D.rpc_params_shape())
            _reply_error(protocol, msg_id, -32602, D.rpc_invalid_params(method, why))
        return
    try:
        protocol.handle_message(message)
    except Exception:  # noqa: BLE001 - logged; the client still gets an answer
        logging.getLogger(__name__).exception("cannot handle %s", method)
        if is_request:
            _reply_error(protocol, msg_id, -32603, D.rpc_internal_error(method))


async def _serve(stream: Any) -> int:
    loop = asyncio.get_running_loop()
    queue: asyncio.Queue[bytes | _StreamError | None] = asyncio.Queue()
    slots = threading.Semaphore(4)  # at most a few unread messages in memory

    def reader() -> None:
        while True:
            slots.acquire()
            try:
                item: bytes | _StreamError | None = read_message(stream)
            except _StreamError as e:
                item = e
            except (OSError, ValueError):
                item = None
            loop.call_soon_threadsafe(queue.put_nowait, item)
            if not isinstance(item, bytes):
                return

    threading.Thread(target=reader, name="pspc-lsp-reader", daemon=True).start()
    while True:
        item = await queue.get()
        slots.release()
        if item is None:  # the client closed the stream: exit was never sent
            return 0 if server.protocol._shutdown else 1
        if isinstance(item, _StreamError):
            sys.stderr.write(str(item) + "\n")
            with contextlib.suppress(Exception):
                server.protocol.notify(T.WINDOW_SHOW_MESSAGE, T.ShowMessageParams(type=T.MessageType.Error,
                                                                                  message=str(item)))
            return 1
        if server.protocol._shutdown:  # before `exit`: let requests cancelled by shutdown send their replies
            tasks: list[Any] = [f for f in server.protocol._request_futures.values() if isinstance(f, asyncio.Future)]
            if tasks:
                await asyncio.wait(tasks, timeout=1)
            await asyncio.sleep(0)
        dispatch(server.protocol, item)
        await asyncio.sleep(0)  # let finished handlers and worker callbacks run between messages


def _quiet_deserialize(record: logging.LogRecord) -> bool:
    """pygls logs a traceback for every message it cannot structure; the client gets -32602 from
    dispatch, and stderr (the editor's output panel) gets no traceback."""
    return not str(record.msg).startswith(D.pygls_deserialize_log())


def serve() -> int:
    """Serve over stdio until `exit` (status 0 after `shutdown`, else 1, as the LSP specifies)."""
    logging.getLogger("pygls.protocol.json_rpc").addFilter(_quiet_deserialize)
    # stdout carries the protocol: anything else printed there would corrupt it
    real_stdout = sys.stdout
    sys.stdout = sys.stderr
    server.protocol.set_writer(_Writer(real_stdout.buffer))
    code = 1
    try:
        code = asyncio.run(_serve(_FdReader(sys.stdin.fileno())))
    except SystemExit as e:  # pygls' `exit` handler: 0 after shutdown, else 1
        code = e.code if isinstance(e.code, int) else 1
    except BrokenPipeError:
        code = 1
    finally:
        sys.stdout = real_stdout
        _runner.close()
    return code
