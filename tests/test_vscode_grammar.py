"""The VS Code extension's TextMate grammar: headless snapshot tests (vscode-tmgrammar-test).

Runs where Node and the extension's npm packages are installed (`.ci/run` installs them
when npm is available); skipped with a message otherwise.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

EXT = Path(__file__).resolve().parent.parent / "editors" / "vscode"
SNAP = EXT / "node_modules" / ".bin" / "vscode-tmgrammar-snap"


def test_grammar_and_manifest_are_consistent() -> None:
    pkg = json.loads((EXT / "package.json").read_text())
    grammar = json.loads((EXT / "syntaxes" / "psp.tmLanguage.json").read_text())
    assert pkg["contributes"]["grammars"][0]["scopeName"] == grammar["scopeName"] == "source.psp"
    assert pkg["contributes"]["languages"][0]["extensions"] == [".psp"]
    assert pkg["engines"]["vscode"].lstrip("^") == pkg["devDependencies"]["@types/vscode"], \
        "vsce refuses to package when @types/vscode is newer than engines.vscode"
    for inc in grammar["patterns"]:
        assert inc["include"].lstrip("#") in grammar["repository"]


@pytest.mark.skipif(shutil.which("node") is None or not SNAP.exists(),
                    reason="Node or the extension's npm packages are not installed (cd editors/vscode && npm ci)")
def test_grammar_snapshots() -> None:
    r = subprocess.run([str(SNAP), "-g", "syntaxes/psp.tmLanguage.json", "-s", "source.psp", "test/*.psp"],
                       cwd=EXT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
