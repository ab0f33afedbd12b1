"""The language server end to end, through a real LSP client over stdio (pytest-lsp)."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import pytest
import pytest_lsp
from lsprotocol import types as T
from pytest_lsp import ClientServerConfig, LanguageClient

from .conftest import EXAMPLES, GOLDEN


@pytest_lsp.fixture(config=ClientServerConfig(server_command=[sys.executable, "-m", "psp_lang", "lsp"]))
async def client(lsp_client: LanguageClient):  # type: ignore[no-untyped-def]
    await lsp_client.initialize_session(T.InitializeParams(capabilities=T.ClientCapabilities()))
    yield
    await lsp_client.shutdown_session()


async def _open(client: LanguageClient, path: Path, text: str | None = None) -> str:
    uri = path.resolve().as_uri()
    client.text_document_did_open(T.DidOpenTextDocumentParams(text_document=T.TextDocumentItem(
        uri=uri, language_id="psp", version=1, text=text if text is not None else path.read_text())))
    await client.wait_for_notification(T.TEXT_DOCUMENT_PUBLISH_DIAGNOSTICS)
    return uri


@pytest.mark.asyncio
async def test_no_errors_on_examples(client: LanguageClient) -> None:
    for name in ("avoid_car_crash", "battery_aware_flight", "lane_keeping"):
        uri = await _open(client, EXAMPLES / f"{name}.psp")
        errors = [d for d in client.diagnostics[uri] if d.severity == T.DiagnosticSeverity.Error]
        assert len(errors) == 0


@pytest.mark.asyncio
async def test_diagnostics_at_the_right_range(client: LanguageClient) -> None:
    uri = await _open(client, GOLDEN / "errors" / "fig3_as_printed.psp")
    diags = client.diagnostics[uri]
    assert len(diags) == 2
    semi = next(d for d in diags if "';'" in d.message)
    assert (semi.range.start.line, semi.range.start.character) == (23, 36)
    time = next(d for d in diags if "time" in d.message)
    assert (time.range.start.line, time.range.start.character, time.range.end.character) == (17, 34, 38)
    assert "did you mean 't'?" in time.message


@pytest.mark.asyncio
async def test_utf16_columns(client: LanguageClient) -> None:
    text = "bool F(double x) {\n  /* é😀 */ return y > 0;\n}\n"
    uri = await _open(client, Path("/tmp/pspc_utf16.psp"), text)
    (d,) = client.diagnostics[uri]
    # 'y' is code point 18 on its line, but 19 UTF-16 units (the emoji is a surrogate pair)
    assert d.range.start.character == 19 and d.range.end.character == 20


@pytest.mark.asyncio
async def test_edit_sequence_ends_with_the_right_diagnostics(client: LanguageClient) -> None:
    path = Path("/tmp/pspc_edit.psp")
    uri = await _open(client, path, "bool F(double x) { return x > 0; }\n")
    assert len(client.diagnostics[uri]) == 0
    for version, text in ((2, "bool F(double x) { return x > 0 }\n"), (3, "bool F(double x) { return z > 0; }\n")):
        client.text_document_did_change(T.DidChangeTextDocumentParams(
            text_document=T.VersionedTextDocumentIdentifier(uri=uri, version=version),
            content_changes=[T.TextDocumentContentChangeWholeDocument(text=text)]))
        await client.wait_for_notification(T.TEXT_DOCUMENT_PUBLISH_DIAGNOSTICS)
    (d,) = client.diagnostics[uri]
    assert "undefined name 'z'" in d.message and d.range.start.character == 26


@pytest.mark.asyncio
async def test_hover_symbols_definition_references(client: LanguageClient) -> None:
    uri = await _open(client, EXAMPLES / "avoid_car_crash.psp")
    text = (EXAMPLES / "avoid_car_crash.psp").read_text().split("\n")
    line = next(i for i, ln in enumerate(text) if "Xdistance = x[i]" in ln)
    col = text[line].index("x_other")
    h = await client.text_document_hover_async(T.HoverParams(
        text_document=T.TextDocumentIdentifier(uri=uri), position=T.Position(line=line, character=col + 1)))
    assert h is not None and "random" in h.contents.value and "`x_other`" in h.contents.value
    g = next(i for i, ln in enumerate(text) if "Gaussian(mu_x" in ln)
    h = await client.text_document_hover_async(T.HoverParams(
        text_document=T.TextDocumentIdentifier(uri=uri), position=T.Position(line=g, character=text[g].index("Gaussian") + 2)))
    assert h is not None and "VARIANCE" in h.contents.value
    p = text[line].index("x[i]")
    h = await client.text_document_hover_async(T.HoverParams(
        text_document=T.TextDocumentIdentifier(uri=uri), position=T.Position(line=line, character=p)))
    assert h is not None and "double[] x" in h.contents.value and "parameter" in h.contents.value
    syms = await client.text_document_document_symbol_async(T.DocumentSymbolParams(
        text_document=T.TextDocumentIdentifier(uri=uri)))
    assert [s.name for s in syms] == ["AvoidCarCrash"]
    assert {"x", "Thresh", "x_other", "isSafe", "i"} <= {c.name for c in syms[0].children}
    d = await client.text_document_definition_async(T.DefinitionParams(
        text_document=T.TextDocumentIdentifier(uri=uri), position=T.Position(line=line, character=col + 1)))
    decl = next(i for i, ln in enumerate(text) if ln.strip().startswith("x_other"))
    assert d.range.start.line == decl
    refs = await client.text_document_references_async(T.ReferenceParams(
        text_document=T.TextDocumentIdentifier(uri=uri), position=T.Position(line=line, character=col + 1),
        context=T.ReferenceContext(include_declaration=True)))
    assert len(refs) == 2


@pytest.mark.asyncio
async def test_completion_and_formatting(client: LanguageClient) -> None:
    uri = await _open(client, GOLDEN / "fmt" / "messy.psp")
    c = await client.text_document_completion_async(T.CompletionParams(
        text_document=T.TextDocumentIdentifier(uri=uri), position=T.Position(line=7, character=4)))
    labels = {i.label for i in c.items}
    assert {"Gaussian", "Bernoulli", "for", "sqrt", "ok", "w", "Helper"} <= labels
    gauss = next(i for i in c.items if i.label == "Gaussian")
    assert "variance" in gauss.detail
    edits = await client.text_document_formatting_async(T.DocumentFormattingParams(
        text_document=T.TextDocumentIdentifier(uri=uri), options=T.FormattingOptions(tab_size=4, insert_spaces=True)))
    assert len(edits) == 1 and edits[0].new_text == (GOLDEN / "fmt" / "messy.expected").read_text()


@pytest.mark.asyncio
async def test_code_lens_with_the_bound(client: LanguageClient, tmp_path: Path) -> None:
    shutil.copy(EXAMPLES / "avoid_obstacle.psp", tmp_path / "avoid_obstacle.psp")
    shutil.copy(EXAMPLES / "avoid_obstacle.params.json", tmp_path / "avoid_obstacle.params.json")
    uri = await _open(client, tmp_path / "avoid_obstacle.psp")
    lenses = await client.text_document_code_lens_async(T.CodeLensParams(text_document=T.TextDocumentIdentifier(uri=uri)))
    assert len(lenses) == 1 and "Pr(safe) in [0.99999" in lenses[0].command.title and ": safe at" in lenses[0].command.title
    info = [d for d in client.diagnostics[uri] if d.severity == T.DiagnosticSeverity.Information]
    assert len(info) == 1 and "riskiest step" in info[0].message


@pytest.mark.asyncio
async def test_save_recomputes_the_bound(client: LanguageClient, tmp_path: Path) -> None:
    src = tmp_path / "avoid_obstacle.psp"
    shutil.copy(EXAMPLES / "avoid_obstacle.psp", src)
    shutil.copy(EXAMPLES / "avoid_obstacle.params.json", tmp_path / "avoid_obstacle.params.json")
    uri = await _open(client, src)
    first = await client.text_document_code_lens_async(T.CodeLensParams(text_document=T.TextDocumentIdentifier(uri=uri)))
    # make the classifier stricter: the bound must move after the edit is saved
    text = src.read_text().replace("> 0);", "> 1.5);")
    src.write_text(text)
    client.text_document_did_change(T.DidChangeTextDocumentParams(
        text_document=T.VersionedTextDocumentIdentifier(uri=uri, version=2),
        content_changes=[T.TextDocumentContentChangeWholeDocument(text=text)]))
    await client.wait_for_notification(T.TEXT_DOCUMENT_PUBLISH_DIAGNOSTICS)
    client.text_document_did_save(T.DidSaveTextDocumentParams(text_document=T.TextDocumentIdentifier(uri=uri)))
    await client.wait_for_notification(T.TEXT_DOCUMENT_PUBLISH_DIAGNOSTICS)
    second = await client.text_document_code_lens_async(T.CodeLensParams(text_document=T.TextDocumentIdentifier(uri=uri)))
    assert first[0].command.title != second[0].command.title
