"""A return value of the wrong type is a located error (exit 2), never an internal error."""

from __future__ import annotations

import subprocess
import sys

import pytest


@pytest.mark.parametrize("src,col,want", [
    ("bool f() { return 1.0; }", 19, "expected bool, found double"),
    ("bool f(double a) { return a + 1; }", 27, "expected bool, found double"),
    ("double g(double y) { return y > 1.0; }\nbool f(double y) { return g(y) > 0.0; }", 29,
     "expected double, found bool"),
])
def test_wrong_return_type_is_located(tmp_path, src: str, col: int, want: str) -> None:  # type: ignore[no-untyped-def]
    f = tmp_path / "r.psp"
    f.write_text(src)
    out = subprocess.run([sys.executable, "-m", "psp_lang.cli", "check", str(f)], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 2, out.stderr
    assert f"r.psp:1:{col}: error:" in out.stderr and want in out.stderr
    assert "internal" not in out.stderr
