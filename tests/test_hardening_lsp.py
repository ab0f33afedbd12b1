"""Hardening of the language server: transport flags, framing limits, JSON-RPC errors, exit status,
never-opened documents, the live query off the message loop, and a fuzz run through a real server.

Every server here is a subprocess with a timeout and an address-space limit."""

from __future__ import annotations

import contextlib
import json
import os
import queue
import random
import re
import resource
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner

from psp_lang.cli import main
from psp_lang.editor import lsp

from .conftest import EXAMPLES

ROOT = Path(__file__).resolve().parents[1]
SERVER = [sys.executable, "-m", "psp_lang", "lsp"]


def _limit() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (2 * 2**30, 2 * 2**30))


class Raw(bytes):
    """Bytes sent as they are (not framed as a message body)."""


def frame(obj: Any) -> bytes:
    body = obj if isinstance(obj, bytes) else json.dumps(obj).encode()
    return b"Content-Length: %d\r\n\r\n" % len(body) + body


def req(i: int, method: str, params: Any = None) -> dict[str, Any]:
    m: dict[str, Any] = {"jsonrpc": "2.0", "id": i, "method": method}
    if params is not None:
        m["params"] = params
    return m


def note(method: str, params: Any = None) -> dict[str, Any]:
    m: dict[str, Any] = {"jsonrpc": "2.0", "method": method}
    if params is not None:
        m["params"] = params
    return m


INIT = [req(0, "initialize", {"capabilities": {}}), note("initialized", {})]
BYE = [req(999_999, "shutdown"), note("exit")]


def frames(out: bytes) -> list[dict[str, Any]]:
    msgs = []
    while out:
        head, _, rest = out.partition(b"\r\n\r\n")
        n = int(re.search(rb"Content-Length: (\d+)", head).group(1))  # type: ignore[union-attr]
        msgs.append(json.loads(rest[:n]))
        out = rest[n:]
    return msgs


def run_server(messages: list[Any], cmd: list[str] = SERVER, timeout: float = 60,
               env: dict[str, str] | None = None) -> tuple[int, list[dict[str, Any]], str]:
    data = b"".join(m if isinstance(m, Raw) else frame(m) for m in messages)
    p = subprocess.run(cmd, input=data, capture_output=True, timeout=timeout, preexec_fn=_limit,
                       env=dict(os.environ, PYTHONPATH=str(ROOT), **(env or {})))
    return p.returncode, frames(p.stdout), p.stderr.decode(errors="replace")


class Client:
    """An interactive client: send a message, wait for the reply to one request (all with timeouts)."""

    def __init__(self, env: dict[str, str] | None = None) -> None:
        self.p = subprocess.Popen(SERVER, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                  preexec_fn=_limit, env=dict(os.environ, PYTHONPATH=str(ROOT), **(env or {})))
        self.msgs: list[dict[str, Any]] = []
        self._q: queue.Queue[dict[str, Any]] = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        out = self.p.stdout
        assert out is not None
        while True:
            head = b""
            while not head.endswith(b"\r\n\r\n"):
                c = out.read(1)
                if not c:
                    return
                head += c
            n = int(re.search(rb"Content-Length: (\d+)", head).group(1))  # type: ignore[union-attr]
            self._q.put(json.loads(out.read(n)))

    def send(self, *msgs: dict[str, Any]) -> None:
        assert self.p.stdin is not None
        for m in msgs:
            self.p.stdin.write(frame(m))
        self.p.stdin.flush()

    def wait(self, i: int, timeout: float = 30) -> dict[str, Any]:
        end = time.monotonic() + timeout
        while True:
            got = next((m for m in self.msgs if m.get("id") == i and "method" not in m), None)
            if got is not None:
                return got
            self.msgs.append(self._q.get(timeout=max(end - time.monotonic(), 0.01)))

    def close(self) -> int:
        with contextlib.suppress(OSError):
            self.send(*BYE)
        try:
            return self.p.wait(timeout=20)
        finally:
            self.p.kill()


def responses(msgs: list[dict[str, Any]]) -> dict[Any, dict[str, Any]]:
    return {m["id"]: m for m in msgs if "id" in m and "method" not in m}


def _no_traceback(resp: dict[str, Any]) -> None:
    err = resp["error"]
    assert "data" not in err or not err["data"]
    assert "Traceback" not in err["message"] and 'File "' not in err["message"]


# --- 1. transport flags -----------------------------------------------------------------------------

@pytest.mark.parametrize("flag", ["--node-ipc", "--socket=6009", "--pipe=/tmp/pspc.sock"])
def test_other_transports_are_refused_clearly(flag: str) -> None:
    r = CliRunner().invoke(main, ["lsp", flag])
    assert r.exit_code == 2
    assert "over stdio only" in r.output and flag.split("=")[0] + " is not supported" in r.output


def test_server_started_exactly_as_the_vscode_extension_does() -> None:
    ts = (ROOT / "editors" / "vscode" / "src" / "extension.ts").read_text()
    assert "transport: TransportKind.stdio" in ts  # vscode-languageclient then appends --stdio
    pkg = json.loads((ROOT / "editors" / "vscode" / "package.json").read_text())
    command = pkg["contributes"]["configuration"]["properties"]["pspc.serverCommand"]["default"]
    assert command == ["pspc", "lsp"] and '["pspc", "lsp"]' in ts
    exe = shutil.which(command[0])
    argv = ([exe] if exe else [sys.executable, "-m", "psp_lang"]) + command[1:] + ["--stdio"]
    init = req(1, "initialize", {"processId": os.getpid(), "capabilities": {}, "rootUri": None})
    rc, msgs, err = run_server([init, note("initialized", {}), req(2, "shutdown"), note("exit")], argv)
    r = responses(msgs)
    assert rc == 0, err
    assert r[1]["result"]["serverInfo"]["name"] == "pspc" and r[1]["result"]["capabilities"]["hoverProvider"]
    assert r[2]["result"] is None


# --- 2. framing limits and JSON-RPC errors ---------------------------------------------------------------

@pytest.mark.parametrize("raw, what", [
    (b"Content-Length: 100000000000\r\n\r\n{}", "over the limit of 64 MiB"),
    (b"Content-Length: " + b"9" * 400 + b"\r\n\r\n", "over the limit of 64 MiB"),
    (b"Content-Length: -5\r\n\r\n", "not a whole number"),
    (b"X-Junk: " + b"a" * 100_000, "longer than 8192 bytes"),
    (b"Content-Type: text/plain\r\n\r\n{}", "no Content-Length"),
    (b"Content-Length 12\r\n\r\n", "malformed header line"),
    (b"A: b\r\n" * 40, "more than 32 header lines"),
], ids=["100GB", "400 digits", "negative", "long line", "no length", "no colon", "many headers"])
def test_bad_framing_is_refused_before_allocating(raw: bytes, what: str) -> None:
    import io

    with pytest.raises(lsp._StreamError, match=what):
        lsp.read_message(io.BytesIO(raw))


def test_absurd_content_length_closes_the_connection_cleanly() -> None:
    t = time.perf_counter()
    rc, msgs, err = run_server(INIT + [Raw(b"Content-Length: 100000000000\r\n\r\n{}")], timeout=30)
    assert rc == 1 and "over the limit of 64 MiB" in err and "Traceback" not in err and "MemoryError" not in err
    shown = [m for m in msgs if m.get("method") == "window/showMessage"]
    assert len(shown) == 1 and "Content-Length 100000000000" in shown[0]["params"]["message"]
    assert 0 in responses(msgs)  # initialize was answered before
    assert time.perf_counter() - t < 20


def test_messages_at_the_limit_are_read() -> None:
    import io

    body = b'{"jsonrpc": "2.0", "method": "x"}' + b" " * 1000
    assert lsp.read_message(io.BytesIO(b"\r\ncontent-length:  %d \r\n\r\n" % len(body) + body)) == body
    assert lsp.read_message(io.BytesIO(b"Content-Length: 10\r\n\r\nabc")) is None  # truncated: end of stream
    assert lsp.read_message(io.BytesIO(b"")) is None


URI = "file:///tmp/pspc_hardening_never_written.psp"
TEXT = "bool F(double x) { return x > 0; }\n"
Session = tuple[int, list[dict[str, Any]], str, float]


def _never_opened() -> list[Any]:
    td = {"textDocument": {"uri": "file:///dev/zero"}}  # reading it would never end
    at = {**td, "position": {"line": 0, "character": 0}}
    return [
        req(101, "textDocument/hover", at), req(102, "textDocument/definition", at),
        req(103, "textDocument/references", {**at, "context": {"includeDeclaration": True}}),
        req(104, "textDocument/completion", at), req(105, "textDocument/documentSymbol", td),
        req(106, "textDocument/codeLens", td),
        req(107, "textDocument/formatting", {**td, "options": {"tabSize": 4, "insertSpaces": True}}),
        note("textDocument/didSave", td),
        note("textDocument/didChange", {"textDocument": {"uri": "file:///dev/zero", "version": 2},
                                        "contentChanges": [{"range": {"start": {"line": 0, "character": 0},
                                                                      "end": {"line": 0, "character": 0}},
                                                            "text": "x"}]}),
        req(108, "textDocument/hover", at),
    ]


@pytest.fixture(scope="module")
def session() -> Session:
    """One server for the malformed-message and never-opened-document tests (each start costs seconds)."""
    uri, text = URI, TEXT
    pos = {"textDocument": {"uri": uri}, "position": {"line": 0, "character": text.index("x >")}}
    sent = [
        req(1, "textDocument/hover", pos),  # before initialize
        *INIT,
        note("textDocument/didOpen", {"textDocument": {"uri": uri, "languageId": "psp", "version": 1, "text": text}}),
        b'{"jsonrpc": "2.0", "id": 2, "method": "textDocument/hover", ',  # truncated JSON
        b"\xff\xfe not utf-8",
        b"[1, 2, 3]",
        b'{"jsonrpc": "2.0", "id": [3], "method": "textDocument/hover"}',
        req(4, "textDocument/hover", {"textDocument": {"uri": uri}, "position": {"line": -1, "character": -5}}),
        req(5, "textDocument/hover", {"textDocument": {"uri": uri}, "position": {"line": "x", "character": 0}}),
        req(6, "textDocument/hover", {"textDocument": 7}),
        req(7, "textDocument/hover"),
        req(8, "no/such/method", {}),
        req(9, "textDocument/definition", {"textDocument": {"uri": uri},
                                           "position": {"line": 2**31 - 1, "character": 2**31 - 1}}),
        req(10, "textDocument/hover", {"textDocument": {"uri": uri}, "position": {"line": 0, "character": 1e400}}),
        req(11, "textDocument/hover", pos),
        *_never_opened(),
        req(12, "shutdown"),
        req(13, "textDocument/hover", pos),
        note("exit"),
    ]
    t = time.perf_counter()
    rc, msgs, err = run_server(sent)
    return rc, msgs, err, time.perf_counter() - t


def test_malformed_messages_get_json_rpc_errors(session: Session) -> None:
    rc, msgs, err, _ = session
    assert rc == 0, err
    r = responses(msgs)
    assert r[12]["result"] is None and r[13]["error"]["code"] == -32600  # requests after shutdown
    assert r[1]["error"]["code"] == -32002
    nulls = [m for m in msgs if m.get("id", 0) is None]
    assert sorted(m["error"]["code"] for m in nulls) == [-32700, -32700, -32600, -32600]
    for i in (4, 5, 6, 7, 10):
        assert r[i]["error"]["code"] == -32602, r[i]
        assert "Invalid params for textDocument/hover" in r[i]["error"]["message"]
    why = r[4]["error"]["message"]
    assert "Position.line should be in range [0:2147483647], but was -1. @ $.params.position" in why
    assert r[8]["error"]["code"] == -32601
    assert r[9]["result"] is None or "uri" in r[9]["result"]  # clamped to the end of the document
    assert r[11]["result"] is not None and "parameter" in r[11]["result"]["contents"]["value"]
    for m in msgs:
        if "error" in m:
            _no_traceback(m)


def test_never_opened_uris_get_null_without_reading_the_file(session: Session) -> None:
    rc, msgs, err, seconds = session
    assert rc == 0, err
    r = responses(msgs)
    assert all(r[i].get("result") is None and "error" not in r[i] for i in range(101, 109)), r
    assert seconds < 20


def test_internal_error_replies_carry_no_traceback() -> None:
    from types import SimpleNamespace

    from pygls.exceptions import JsonRpcInternalError

    out: list[bytes] = []
    proto = lsp.server.protocol
    old = proto.writer
    proto.set_writer(SimpleNamespace(write=out.append, close=lambda: None))
    try:
        try:
            raise ValueError("boom")
        except ValueError:
            err = JsonRpcInternalError.of(sys.exc_info()).to_response_error()
        assert err.data  # pygls would send the traceback
        proto._send_response(5, error=err)
    finally:
        proto.writer = old
    body = json.loads(out[0].partition(b"\r\n\r\n")[2] or out[0])
    assert body["id"] == 5 and body["error"] == {"code": -32603, "message": "ValueError: boom"}


# --- 3. exit status ---------------------------------------------------------------------------------

def test_exit_without_shutdown_is_status_1() -> None:
    # (shutdown then exit is status 0: the other tests end that way); --clientProcessId is accepted
    rc, msgs, err = run_server(INIT + [note("exit")], SERVER + ["--clientProcessId=1"])
    assert rc == 1 and 0 in responses(msgs), err


# --- 4. never-opened documents are not read from disk -------------------------------------------------

# --- 5. the live query: off the message loop, budgeted, stale answers dropped ----------------------------

def _open(tmp_path: Path, text: str, env: dict[str, str] | None = None) -> tuple[Client, str]:
    shutil.copy(EXAMPLES / "avoid_obstacle.params.json", tmp_path / "avoid_obstacle.params.json")
    (tmp_path / "avoid_obstacle.psp").write_text(text)
    uri = (tmp_path / "avoid_obstacle.psp").as_uri()
    c = Client(env)
    c.send(*INIT, note("textDocument/didOpen", {"textDocument": {"uri": uri, "languageId": "psp", "version": 1,
                                                                 "text": text}}))
    return c, uri


def test_query_over_budget_is_abandoned() -> None:
    runner = lsp._QueryRunner()
    runner.budget = 0.3
    # a worker that starts and then never answers (a query that would take forever)
    runner.argv = [sys.executable, "-c", "import sys, time; print('ready', flush=True); time.sleep(60)"]
    try:
        t = time.perf_counter()
        got = runner.submit({"name": "x", "text": "", "params": "p"}, lambda: True).result(timeout=30)
        assert got is not None and "not computed live: over the 0.3 s budget" in got["title"]
        assert runner._proc is None  # the worker was killed; the next query starts a fresh one
        assert time.perf_counter() - t < 10
        assert runner.submit({}, lambda: False).result(timeout=30) is None  # stale before it started
    finally:
        runner.close()


def test_stale_query_results_are_dropped_and_hover_does_not_wait(tmp_path: Path) -> None:
    from psp_lang.api import Program
    from psp_lang.driver import load_params
    from psp_lang.source import SourceFile

    v1 = (EXAMPLES / "avoid_obstacle.psp").read_text()
    v2 = v1.replace("> 0);", "> 1.5);")
    assert v1 != v2
    c, uri = _open(tmp_path, v1)
    try:
        td = {"textDocument": {"uri": uri}}
        c.send(note("textDocument/didChange", {"textDocument": {"uri": uri, "version": 2},
                                               "contentChanges": [{"text": v2}]}),
               req(1, "textDocument/codeLens", td))
        line = next(i for i, ln in enumerate(v2.split("\n")) if "Gaussian" in ln)
        col = v2.split("\n")[line].index("Gaussian") + 1
        c.send(req(2, "textDocument/hover", {**td, "position": {"line": line, "character": col}}))
        assert "VARIANCE" in c.wait(2)["result"]["contents"]["value"]
        (lens,) = c.wait(1)["result"]
    finally:
        assert c.close() == 0
    order = [m.get("id") for m in c.msgs if "id" in m]
    assert order.index(2) < order.index(1)  # the hover was answered while the lens waited on the query
    expected = Program(SourceFile(str(tmp_path / "avoid_obstacle.psp"), v2)).query(
        load_params(tmp_path / "avoid_obstacle.params.json"))
    assert f"Pr(safe) in {expected.interval_text()}" in lens["command"]["title"]
    pubs = [m["params"] for m in c.msgs if m.get("method") == "textDocument/publishDiagnostics"]
    risky = [p for p in pubs if any("riskiest step" in d["message"] for d in p["diagnostics"])]
    assert risky and all(p["version"] == 2 for p in risky)


def test_large_programs_get_no_live_query(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    shutil.copy(EXAMPLES / "avoid_obstacle.params.json", tmp_path / "avoid_obstacle.params.json")
    path = tmp_path / "avoid_obstacle.psp"
    doc = lsp._Doc(path.as_uri(), (EXAMPLES / "avoid_obstacle.psp").read_text(), 1)
    assert doc.nodes > 10 and not doc.diagnostics
    monkeypatch.setattr(lsp, "LIVE_QUERY_MAX_NODES", 10)
    lsp._start_query(None, doc)  # type: ignore[arg-type]
    assert doc.pending is None and doc.query is not None
    assert f"unrolls to {doc.nodes} nodes (over 10)" in doc.query["title"]


def test_an_over_budget_query_is_not_rerun_on_every_keystroke(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from concurrent.futures import Future
    from types import SimpleNamespace

    shutil.copy(EXAMPLES / "avoid_obstacle.params.json", tmp_path / "avoid_obstacle.params.json")
    uri = (tmp_path / "avoid_obstacle.psp").as_uri()
    text = (EXAMPLES / "avoid_obstacle.psp").read_text()
    ls = SimpleNamespace(client_capabilities=SimpleNamespace(workspace=None))
    monkeypatch.setattr(lsp, "_docs", {})
    monkeypatch.setattr(lsp, "_over_budget", {})
    doc = lsp._docs[uri] = lsp._Doc(uri, text, 1)
    fut: Future[Any] = Future()
    fut.set_result({"title": "pspc: ... over the 2 s budget", "risk": None, "timeout": True})
    lsp._query_done(ls, doc, fut)  # type: ignore[arg-type]
    assert doc.query is not None and uri in lsp._over_budget

    def submit(*a: Any) -> None:
        raise LookupError("submitted")

    monkeypatch.setattr(lsp._runner, "submit", submit)
    doc2 = lsp._docs[uri] = lsp._Doc(uri, text + "\n", 2)
    lsp._start_query(ls, doc2)  # type: ignore[arg-type]  # a keystroke: the last answer stands
    assert doc2.query is not None and "over the 2 s budget" in doc2.query["title"] and doc2.pending is None
    with pytest.raises(LookupError):
        lsp._start_query(ls, doc2, retry=True)  # type: ignore[arg-type]  # a save: run it again
    assert uri not in lsp._over_budget


def test_huge_documents_are_not_parsed_on_each_change(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(lsp, "LIVE_ANALYSIS_MAX_CHARS", 100)
    monkeypatch.setattr(lsp.driver, "parse", None)  # must not be called
    text = "bool F(double x) { return x > 0; }\n" * 10
    doc = lsp._Doc("file:///tmp/x.psp", text, 1)
    (d,) = doc.diagnostics
    assert d.severity == "warning" and f"too large to check while editing ({len(text)} characters, over 100)" in d.message
    assert doc.index is None and "pspc check" in (d.help or "")


def test_one_parse_and_one_elaboration_per_change(monkeypatch: pytest.MonkeyPatch) -> None:
    calls = {"parse": 0, "elaborate": 0}
    real_parse, real_elab = lsp.driver.parse, lsp.driver.elaborate

    def parse(*a: Any, **k: Any) -> Any:
        calls["parse"] += 1
        return real_parse(*a, **k)

    def elaborate(*a: Any, **k: Any) -> Any:
        calls["elaborate"] += 1
        return real_elab(*a, **k)

    monkeypatch.setattr(lsp.driver, "parse", parse)  # every stage runs through the driver
    monkeypatch.setattr(lsp.driver, "elaborate", elaborate)
    doc = lsp._Doc("file:///tmp/x.psp", (EXAMPLES / "avoid_car_crash.psp").read_text(), 1)
    assert calls == {"parse": 1, "elaborate": 1} and doc.index is not None and doc.info


# --- 6. fuzz ---------------------------------------------------------------------------------------------

def _junk(rng: random.Random, depth: int = 0) -> Any:
    k = rng.randrange(9 if depth < 3 else 6)
    if k == 0:
        return rng.choice([0, -1, 1, 2**31 - 1, 2**31, -(2**63), 10**30, 7])
    if k == 1:
        return rng.choice([0.5, -1e308, 1e308, float("nan")])
    if k == 2:
        return rng.choice(["", "x", "file:///dev/zero", "file:///tmp/pspc_fuzz.psp", "\u0000", "é😀" * 50])
    if k == 3:
        return rng.choice([None, True, False])
    if k in (4, 5):
        return {"line": _junk(rng, 3), "character": _junk(rng, 3)}
    if k == 6:
        return [_junk(rng, depth + 1) for _ in range(rng.randrange(4))]
    keys = ["textDocument", "position", "uri", "context", "text", "version", "contentChanges", "options", "query"]
    return {rng.choice(keys): _junk(rng, depth + 1) for _ in range(rng.randrange(5))}


METHODS = ["textDocument/hover", "textDocument/definition", "textDocument/references", "textDocument/completion",
           "textDocument/documentSymbol", "textDocument/codeLens", "textDocument/formatting",
           "textDocument/didOpen", "textDocument/didChange", "textDocument/didSave", "textDocument/didClose",
           "workspace/executeCommand", "workspace/symbol", "$/cancelRequest", "$/setTrace", "no/such", "",
           "initialize", "textDocument/semanticTokens/full"]
FUZZ_URI = "file:///tmp/pspc_fuzz_never_written.psp"


def _good(rng: random.Random, i: int) -> dict[str, Any]:
    """A well-formed request with random positions (in and far out of range)."""
    line, char = rng.choice([0, 1, 5, 10**6, 2**31 - 1]), rng.choice([0, 3, 40, 2**31 - 1])
    return req(i, rng.choice(METHODS[:5]), {"textDocument": {"uri": FUZZ_URI},
                                           "position": {"line": line, "character": char},
                                           "context": {"includeDeclaration": True}})


def test_fuzz_random_messages_through_a_real_server() -> None:
    rng = random.Random(20261213)
    text = (EXAMPLES / "avoid_car_crash.psp").read_text()
    sent: list[Any] = INIT + [note("textDocument/didOpen", {"textDocument": {
        "uri": FUZZ_URI, "languageId": "psp", "version": 1, "text": text}})]
    expect_ids: set[int] = set()
    expect_null = 0
    for i in range(1, 400):
        k = rng.randrange(10)
        if k == 0:
            raw = json.dumps(_junk(rng)).encode()
            cut = raw[: rng.randrange(len(raw) + 1)]
            sent.append(cut or b"{")
            try:
                v = json.loads(cut)
                expect_null += 0 if isinstance(v, dict) else 1
            except ValueError:
                expect_null += 1
            continue
        if k in (1, 2):
            sent.append(_good(rng, i))
            expect_ids.add(i)
            continue
        method = rng.choice(METHODS)
        params = _junk(rng)
        if k < 7:
            sent.append(req(i, method, params))
            expect_ids.add(i)
        else:
            sent.append(note(method, params))
    sent.append(req(100_000, "textDocument/hover", {"textDocument": {"uri": FUZZ_URI},
                                                    "position": {"line": 0, "character": 0}}))
    sent += BYE
    rc, msgs, err = run_server(sent, timeout=60)
    assert rc == 0, err[-3000:]
    r = responses(msgs)
    missing = expect_ids - set(r)
    assert not missing, f"no answer to {sorted(missing)[:10]}"
    for i in expect_ids:
        assert ("result" in r[i]) != ("error" in r[i]), r[i]
        if "error" in r[i]:
            assert isinstance(r[i]["error"]["code"], int) and r[i]["error"]["message"]
            _no_traceback(r[i])
    nulls = [m for m in msgs if "id" in m and m["id"] is None]
    assert len(nulls) >= expect_null  # each unparsable body, and each non-object body, got an error
    assert 100_000 in r and 999_999 in r  # still alive at the end
    assert "Traceback" not in err  # no handler failed (and nothing was logged as a crash)
