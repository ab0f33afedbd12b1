"""All user-facing wording lives in psp_lang/diagnostics.py (one function per message).

Any other module holding a sentence-like string literal (four or more words) fails this test, except:
docstrings, click's `help=` texts (the CLI's own documentation), and distributions.py (each family's
hover text and rule messages are part of its table entry).
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "psp_lang"
EXEMPT_MODULES = {"diagnostics.py", "distributions.py"}
WORDS = re.compile(r"[A-Za-z]{2,}")


def _docstring_nodes(tree: ast.AST) -> set[int]:
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                out.add(id(first.value))
    return out


def _help_nodes(tree: ast.AST) -> set[int]:
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.keyword) and node.arg == "help":
            out.update(id(n) for n in ast.walk(node.value))
    return out


def wording_outside_diagnostics() -> list[str]:
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        if path.name in EXEMPT_MODULES and path.parent == PACKAGE:
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"))
        skip = _docstring_nodes(tree) | _help_nodes(tree)
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in skip:
                if " " in node.value and len(WORDS.findall(node.value)) >= 4:
                    found.append(f"{path.relative_to(PACKAGE)}:{node.lineno}: {node.value[:60]!r}")
    return found


def test_user_facing_wording_is_in_diagnostics() -> None:
    found = wording_outside_diagnostics()
    assert not found, f"{len(found)} messages outside diagnostics.py:\n" + "\n".join(found)
