"""The formatter: golden layout, idempotence, and the formatted program means the same (IR equality)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from psp_lang import driver
from psp_lang.editor.format import format_text
from psp_lang.ir.program import structure

from .conftest import EXAMPLES, GOLDEN, check_golden

FMT = GOLDEN / "fmt"
SOURCES = sorted(EXAMPLES.glob("*.psp")) + sorted(FMT.glob("*.psp")) + sorted(
    p for p in (GOLDEN / "errors").glob("*.fix.psp") if "utf8" not in p.name)


def _fmt(text: str, name: str = "f.psp") -> str:
    return format_text(driver.source_from_bytes(name, text.encode()))


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: p.name)
def test_idempotent_and_meaning_preserving(path: Path) -> None:
    text = path.read_text()
    once = _fmt(text)
    assert _fmt(once) == once
    src_a = driver.source_from_bytes("a.psp", text.encode())
    src_b = driver.source_from_bytes("a.psp", once.encode())
    ca = driver.check_source(src_a)
    cb = driver.check_source(src_b)
    assert [d.message for d in ca] == [d.message for d in cb]
    if not ca:
        a = driver.compile_source(src_a, assume_unknown=True).ir
        b = driver.compile_source(src_b, assume_unknown=True).ir
        assert structure(a) == structure(b)
    # comments survive
    assert text.count("//") == once.count("//") and text.count("/*") == once.count("/*")


def test_golden_layout(update_golden: bool) -> None:
    check_golden(FMT / "messy.expected", _fmt((FMT / "messy.psp").read_text()), update_golden)


def test_fmt_cli_check_and_rewrite(tmp_path: Path) -> None:
    f = tmp_path / "m.psp"
    f.write_text((FMT / "messy.psp").read_text())
    r = subprocess.run([sys.executable, "-m", "psp_lang", "fmt", "--check", str(f)], capture_output=True, text=True)
    assert r.returncode == 1 and "would reformat" in r.stderr
    r = subprocess.run([sys.executable, "-m", "psp_lang", "fmt", str(f)], capture_output=True, text=True)
    assert r.returncode == 0 and f.read_text() == (FMT / "messy.expected").read_text()
    r = subprocess.run([sys.executable, "-m", "psp_lang", "fmt", "--check", str(f)], capture_output=True, text=True)
    assert r.returncode == 0
    bad = tmp_path / "bad.psp"
    bad.write_text("bool F() { return True }\n")
    r = subprocess.run([sys.executable, "-m", "psp_lang", "fmt", str(bad)], capture_output=True, text=True)
    assert r.returncode == 2 and "expected ';'" in r.stderr and bad.read_text() == "bool F() { return True }\n"
