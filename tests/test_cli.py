"""The real `pspc` command: exit codes, stderr format, files written only on success."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from .conftest import EXAMPLES, GOLDEN


def pspc(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "psp_lang", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=120)


def test_compile_example_to_stdout() -> None:
    r = pspc("compile", str(EXAMPLES / "avoid_obstacle.psp"))
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["entry"] == "AvoidObstacle"


def test_compile_with_params_and_output(tmp_path: Path) -> None:
    out = tmp_path / "g.json"
    r = pspc("compile", str(EXAMPLES / "avoid_car_crash.psp"), "--params",
             str(EXAMPLES / "avoid_car_crash.T300.json"), "-o", str(out))
    assert r.returncode == 0 and r.stdout == "" and out.exists()
    g = json.loads(out.read_text())
    assert [p["shape"] for p in g["params"]][:3] == [[300], [300], [300]]


def test_shape_option_and_emit_ir() -> None:
    r = pspc("compile", str(EXAMPLES / "battery_aware_flight.psp"), "--shape", "height=6",
             "--shape", "logbatteryLevel=6", "--emit", "ir")
    assert r.returncode == 0, r.stderr
    assert "gaussian" in r.stdout and r.stdout.rstrip().splitlines()[-1].startswith("return %")


def test_error_exit_status_format_and_no_output(tmp_path: Path) -> None:
    out = tmp_path / "g.json"
    bad = GOLDEN / "errors" / "fig3_as_printed.psp"
    r = pspc("compile", str(bad), "--shape", "x=5", "--shape", "y=5", "--shape", "t=5", "-o", str(out))
    assert r.returncode == 2 and r.stdout == ""
    lines = r.stderr.splitlines()
    assert lines[0].startswith(f"{bad}:24:37: error: expected ';'")
    assert any("undefined name 'time'" in ln for ln in lines) and "did you mean 't'?" in r.stderr
    assert "Traceback" not in r.stderr and not out.exists()


def test_existing_output_is_left_alone_on_error(tmp_path: Path) -> None:
    out = tmp_path / "g.json"
    out.write_text("previous")
    r = pspc("compile", str(GOLDEN / "errors" / "uniform.psp"), "-o", str(out))
    assert r.returncode == 2 and out.read_text() == "previous"


def test_check_reports_without_shapes() -> None:
    ok = pspc("check", str(EXAMPLES / "avoid_car_crash.psp"))
    assert ok.returncode == 0 and ok.stdout == "" and ok.stderr == ""
    bad = pspc("check", str(GOLDEN / "errors" / "uniform.psp"), "--format", "json")
    assert bad.returncode == 2
    assert json.loads(bad.stdout)[0]["code"] == "S202"


def test_missing_file_and_bad_params(tmp_path: Path) -> None:
    r = pspc("compile", str(tmp_path / "nope.psp"))
    assert r.returncode == 2 and "cannot read the file" in r.stderr and "Traceback" not in r.stderr
    p = tmp_path / "p.json"
    p.write_text('{"x": [1, 2')
    r = pspc("compile", str(EXAMPLES / "avoid_obstacle.psp"), "--params", str(p))
    assert r.returncode == 2 and "invalid JSON" in r.stderr
    p.write_text('{"x": [[1, 2]], "Mu": [0, 0], "Sigma": [[1, 0], [0, 1]], "extra": 1}')
    r = pspc("compile", str(EXAMPLES / "avoid_obstacle.psp"), "--params", str(p))
    assert r.returncode == 2 and "unknown parameter 'extra'" in r.stderr and "shape [10, 2]" in r.stderr


def test_bad_shape_option_is_a_usage_error() -> None:
    r = pspc("compile", str(EXAMPLES / "avoid_obstacle.psp"), "--shape", "x300")
    assert r.returncode == 2 and "--shape" in r.stderr and "Traceback" not in r.stderr
