"""Issue 13: the user documentation lives in the repository (docs/), links only inside it, covers every
public name of psp_lang.api, its program examples compile, and the error-code page is up to date."""

from __future__ import annotations

import inspect
import re
import subprocess
import sys
from pathlib import Path

import pytest

import psp_lang.api as api

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
PAGES = sorted(DOCS.glob("*.md"))
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


def _public_api_names() -> list[str]:
    names = []
    src = inspect.getsource(api)
    for n, o in vars(api).items():
        if n.startswith("_"):
            continue
        if (inspect.isclass(o) or inspect.isfunction(o)) and o.__module__ == api.__name__:
            names.append(n)
            if inspect.isclass(o):
                names += [f"{n}.{m}" for m in vars(o) if not m.startswith("_")
                          and not isinstance(vars(o)[m], (int, float, str, type(None)))]
        elif n.isupper() and re.search(rf"^{n}\s*[:=]", src, re.M):
            names.append(n)
    return names


def test_the_pages_exist_and_the_readme_links_into_them() -> None:
    need = {"index", "tutorial", "language", "cli", "api", "errors", "bounds", "query_result"}
    assert need <= {p.stem for p in PAGES}
    readme = (ROOT / "README.md").read_text()
    assert "docs/index.md" in readme and "docs/tutorial.md" in readme
    assert (ROOT / "LICENSE").read_text().startswith("MIT License")
    assert (ROOT / "CHANGELOG.md").read_text().startswith("# Changelog")
    assert (ROOT / "psp_lang" / "py.typed").exists()


@pytest.mark.parametrize("page", [ROOT / "README.md", ROOT / "CHANGELOG.md", *PAGES], ids=lambda p: p.name)
def test_links_stay_inside_the_repository_and_resolve(page: Path) -> None:
    text = page.read_text()
    assert "/work/" not in text and "shared/spec" not in text
    for target in LINK.findall(text):
        if re.match(r"[a-z]+://", target) or target.startswith("#"):
            continue
        path = (page.parent / target.split("#")[0]).resolve()
        assert path.is_relative_to(ROOT), (page.name, target)
        assert path.exists(), (page.name, target)


def test_every_public_name_of_the_api_is_documented() -> None:
    text = (DOCS / "api.md").read_text()
    missing = [n for n in _public_api_names() if f"`{n}" not in text and f"{n.split('.')[-1]}" not in text]
    assert not missing, missing
    for n in ("load", "Program.query", "Program.query_batch", "QueryResult", "BatchResult", "Risk", "Component",
              "SCHEMA_VERSION", "CompileError"):
        assert f"`{n}" in text, n


@pytest.mark.parametrize("page", ["language.md", "tutorial.md"])
def test_program_examples_compile(page: str, tmp_path: Path) -> None:
    blocks = re.findall(r"```c\n(.*?)```", (DOCS / page).read_text(), re.S)
    assert blocks
    files = []
    for i, b in enumerate(blocks):
        f = tmp_path / f"example{i}.psp"
        f.write_text(b)
        files.append(str(f))
    r = subprocess.run([sys.executable, "-m", "psp_lang", "check", *files], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr


def test_every_distribution_and_builtin_appears_in_the_language_reference() -> None:
    from psp_lang.distributions import FAMILIES
    from psp_lang.editor.hover import BUILTIN_DOCS

    code = "".join(re.findall(r"```c\n(.*?)```", (DOCS / "language.md").read_text(), re.S))
    for name in list(FAMILIES) + list(BUILTIN_DOCS):  # each one used in an example program
        assert re.search(rf"\b{name}\(", code), name
    assert "Gaussian(Mu, Sigma)" in code and ".GetLength(" in code and ".Length" in code


def test_the_error_code_page_is_up_to_date() -> None:
    r = subprocess.run([sys.executable, str(DOCS / "gen_errors.py"), "--check"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, "docs/errors.md is out of date: run python docs/gen_errors.py"
    text = (DOCS / "errors.md").read_text()
    codes = set(re.findall(r'"([A-Z]\d{3})"', (ROOT / "psp_lang" / "diagnostics.py").read_text()))
    assert codes <= set(re.findall(r"^## ([A-Z]\d{3})$", text, re.M))
    assert text.count("Wrong (`") >= 30 and text.count("Fixed:") == text.count("Wrong (`")


def test_the_sdist_ships_what_the_tests_read() -> None:
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())
    include = cfg["tool"]["hatch"]["build"]["targets"]["sdist"]["include"]
    for need in ("psp_lang", "grammar", "examples", "tests", "docs", "editors/vscode", "LICENSE"):
        assert need in include
    assert any("node_modules" in x for x in cfg["tool"]["hatch"]["build"]["targets"]["sdist"]["exclude"])
