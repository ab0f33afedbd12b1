"""A draw the result never reads still draws: its arguments must be valid (LANGUAGE.md, Queries and inputs:
invalid distribution parameters are a clear error naming the parameter, and nothing is computed)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

import psp_lang

UNUSED = """bool F(double a, double[] v) {
  double x ~ Gaussian(0.0, 1.0);
  double g ~ Gamma(a, 1.0);
  for (int i = 0; i < len(v); i++) {
    double w ~ Gaussian(0.0, v[i]);
  }
  return x < 1.0;
}
"""


def test_an_unused_draw_with_an_invalid_parameter_is_an_error_naming_it() -> None:
    prog = psp_lang.load(source=UNUSED)
    with pytest.raises(psp_lang.CompileError) as e:
        prog.query({"a": -1.0, "v": [1.0]})
    assert "Gamma: the shape must be > 0, found -1 (from parameter 'a')" in str(e.value)
    with pytest.raises(psp_lang.CompileError) as e:
        prog.query({"a": 1.0, "v": [1.0, -2.0]})
    assert "from parameter 'v'" in str(e.value)


def test_an_unused_draw_with_valid_parameters_changes_nothing() -> None:
    prog = psp_lang.load(source=UNUSED)
    r = prog.query({"a": 2.0, "v": [1.0, 3.0]})
    assert r.lower_bound == pytest.approx(0.8413447460685, abs=1e-12) and r.method == "exact"
    hier = psp_lang.load(source="bool F(double a) {\n  double s ~ Gamma(a, 1.0);\n  double u ~ Gaussian(0.0, s);\n"
                                "  double x ~ Gaussian(0.0, 1.0);\n  return x < 1.0;\n}\n")
    assert hier.query({"a": 2.0}).lower_bound == pytest.approx(0.8413447460685, abs=1e-12)


def test_the_cli_exits_2_with_the_draws_location(tmp_path: Path) -> None:
    p = tmp_path / "unused.psp"
    p.write_text(UNUSED)
    q = tmp_path / "unused.json"
    q.write_text(json.dumps({"a": -1.0, "v": [1.0]}))
    r = subprocess.run([sys.executable, "-m", "psp_lang", "query", str(p), str(q)], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2 and r.stdout == ""
    assert f"{p}:3:14: error: Gamma: the shape must be > 0" in r.stderr and "^^^^" in r.stderr
