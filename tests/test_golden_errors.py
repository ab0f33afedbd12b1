"""Every error class of the spec: the exact diagnostic a user sees, and the smallest fix compiles."""

from __future__ import annotations

import shlex
from pathlib import Path

import pytest
from click.testing import CliRunner

from psp_lang.cli import main

from .conftest import GOLDEN, check_golden

ERRORS = GOLDEN / "errors"
CASES = sorted(p.name[: -len(".psp")] for p in ERRORS.glob("*.psp") if not p.name.endswith(".fix.psp"))


def _args(name: str) -> list[str]:
    f = ERRORS / f"{name}.args"
    return shlex.split(f.read_text()) if f.exists() else []


def _run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, file: str, args: list[str]):  # type: ignore[no-untyped-def]
    monkeypatch.chdir(ERRORS)
    out = tmp_path / "graph.json"
    result = CliRunner().invoke(main, ["compile", file, *args, "-o", str(out)], catch_exceptions=False)
    return result, out


@pytest.mark.parametrize("name", CASES)
def test_error_is_reported(name: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, update_golden: bool) -> None:
    result, out = _run(tmp_path, monkeypatch, f"{name}.psp", _args(name))
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.stderr
    assert not out.exists(), "nothing may be written on error"
    first = result.stderr.splitlines()[0]
    assert first.startswith(f"{name}.psp:") and ": error: " in first
    check_golden(ERRORS / f"{name}.expected", result.stderr, update_golden)


@pytest.mark.parametrize("name", CASES)
def test_smallest_fix_compiles(name: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    fix = ERRORS / f"{name}.fix.psp"
    assert fix.exists(), f"{name} needs a {name}.fix.psp"
    args = _args(f"{name}.fix") if (ERRORS / f"{name}.fix.args").exists() else _args(name)
    result, out = _run(tmp_path, monkeypatch, fix.name, args)
    assert result.exit_code == 0, result.stderr
    assert out.exists()
