"""Every public module, class and function of psp_lang says in one line what it is or does."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "psp_lang"


def _missing(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = [] if ast.get_docstring(tree) else [f"{path.name}: module"]

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                name = child.name
                public = not name.startswith("_") or (name.startswith("__") and name.endswith("__")
                                                      and name not in ("__init__", "__post_init__"))
                dunder = name.startswith("__")
                if public and not dunder and not ast.get_docstring(child):
                    out.append(f"{path.relative_to(PACKAGE)}:{child.lineno}: {prefix}{name}")
                if isinstance(child, ast.ClassDef) and not name.startswith("_"):
                    visit(child, prefix + name + ".")

    visit(tree, "")
    return out


def test_public_names_have_docstrings() -> None:
    missing = [m for p in sorted(PACKAGE.rglob("*.py")) for m in _missing(p)]
    assert not missing, f"{len(missing)} public names without a docstring:\n" + "\n".join(missing)
