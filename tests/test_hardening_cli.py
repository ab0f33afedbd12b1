"""Hardening of the `pspc` command line: output files, option values, strict JSON, hostile arguments,
broken pipes and Ctrl-C. Each class of problem runs the real CLI in a subprocess with a timeout; the
argument fuzzer runs in-process through click's CliRunner (plus a few real subprocesses)."""

from __future__ import annotations

import json
import os
import resource
import signal
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from psp_lang import cli

PROGRAM = """bool Safe(double[] x, double s) {
    bool ok = True;
    for (int i = 0; i < len(x); i++) {
        double v ~ Gaussian(x[i], s);
        ok = ok && v < 3.0;
    }
    return ok;
}
"""
PARAMS = {"x": [0.0, 0.5], "s": 1.0}


def pspc(*args: str, timeout: float = 60, **kw: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "psp_lang", *args], capture_output=True, text=True,
                          timeout=timeout, **kw)  # type: ignore[call-overload]


def clean(r: subprocess.CompletedProcess[str]) -> None:
    assert "Traceback" not in r.stderr and "internal compiler error" not in r.stderr, r.stderr


def run(*args: str) -> subprocess.CompletedProcess[str]:
    """The same command in-process (click's CliRunner), for speed; the result looks like a subprocess's."""
    r = CliRunner().invoke(cli.main, list(args))
    assert r.exception is None or isinstance(r.exception, SystemExit), (args, r.exception)
    return subprocess.CompletedProcess(list(args), r.exit_code, r.stdout, r.stderr)


@pytest.fixture
def prog(tmp_path: Path) -> tuple[Path, Path]:
    p = tmp_path / "safe.psp"
    p.write_text(PROGRAM)
    q = tmp_path / "safe.params.json"
    q.write_text(json.dumps(PARAMS))
    return p, q


def _umask_022() -> None:
    os.umask(0o022)


# --- 1. output files ----------------------------------------------------------------------

def test_output_regular_file_mode_symlink_and_hard_link(prog: tuple[Path, Path], tmp_path: Path) -> None:
    p, q = prog
    new = tmp_path / "new.json"
    r = pspc("compile", str(p), "--params", str(q), "-o", str(new), preexec_fn=_umask_022)
    assert r.returncode == 0, r.stderr
    assert stat.S_IMODE(new.stat().st_mode) == 0o644  # the umask's mode, not mkstemp's 0600
    assert json.loads(new.read_text())["entry"] == "Safe"

    shared = tmp_path / "shared.txt"  # 0664 stays 0664 across the atomic replace
    shared.write_text("old")
    shared.chmod(0o664)
    link = tmp_path / "link.json"  # a symlink updates the file it points to
    link.symlink_to(shared)
    r = pspc("compile", str(p), "--params", str(q), "-o", str(link))
    assert r.returncode == 0, r.stderr
    assert link.is_symlink() and json.loads(shared.read_text())["entry"] == "Safe"
    assert stat.S_IMODE(shared.stat().st_mode) == 0o664

    hard = tmp_path / "hard.txt"  # a hard-linked file is written through: both names see the output
    os.link(shared, hard)
    r = run("compile", str(p), "--params", str(q), "--emit", "ir", "-o", str(hard))
    assert r.returncode == 0, r.stderr
    assert shared.stat().st_nlink == 2 and shared.read_text() == hard.read_text()
    assert shared.read_text().startswith("; entry Safe")
    assert not [f for f in os.listdir(tmp_path) if f.startswith(".pspc-")]


def test_output_devices_and_fifo_are_written_to(prog: tuple[Path, Path], tmp_path: Path) -> None:
    p, q = prog
    before = os.stat("/dev/null")
    if not stat.S_ISCHR(before.st_mode):
        pytest.skip("/dev/null on this machine is not a device (something replaced it)")
    r = pspc("compile", str(p), "--params", str(q), "-o", "/dev/null")
    assert r.returncode == 0 and r.stdout == "", r.stderr
    after = os.stat("/dev/null")
    assert stat.S_ISCHR(after.st_mode) and after.st_rdev == before.st_rdev

    r = pspc("compile", str(p), "--params", str(q), "--emit", "ir", "-o", "/dev/stdout")
    assert r.returncode == 0 and r.stdout.startswith("; entry Safe"), r.stderr

    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    got: list[bytes] = []

    def read() -> None:
        with open(fifo, "rb") as f:
            got.append(f.read())

    t = threading.Thread(target=read, daemon=True)
    t.start()
    r = run("compile", str(p), "--params", str(q), "--emit", "ir", "-o", str(fifo))
    t.join(30)
    assert r.returncode == 0, r.stderr
    assert stat.S_ISFIFO(fifo.stat().st_mode) and got and got[0].startswith(b"; entry Safe")


def test_output_equal_to_an_input_is_refused(prog: tuple[Path, Path], tmp_path: Path) -> None:
    p, q = prog
    alias = tmp_path / "alias.psp"
    alias.symlink_to(p)
    for out, call in ((p, pspc), (alias, run)):
        r = call("compile", str(p), "--params", str(q), "-o", str(out))
        assert r.returncode == 2 and "would overwrite the input" in r.stderr, r.stderr
    r = run("query", str(p), str(q), "--samples", "0", "--format", "json", "-o", str(q))
    assert r.returncode == 2 and "would overwrite the input" in r.stderr
    assert p.read_text() == PROGRAM and json.loads(q.read_text()) == PARAMS


def _small_files() -> None:
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (100, 100))


def test_output_errors_are_clear_and_leave_nothing(prog: tuple[Path, Path], tmp_path: Path) -> None:
    p, q = prog
    for out, words in [(str(tmp_path / "missing" / "g.json"), "does not exist"), (str(tmp_path), "is a directory"),
                       ("/dev/full", "no space left"), (str(tmp_path / "new") + "/", "not a file name")]:
        r = run("compile", str(p), "--params", str(q), "-o", out)
        assert r.returncode == 2 and f"{out}: error: cannot write the output" in r.stderr, r.stderr
        assert words in r.stderr
        clean(r)
    old = tmp_path / "old.json"  # a write that fails half-way (file size limit): old content kept, no temp left
    old.write_text("previous")
    r = pspc("compile", str(p), "--params", str(q), "-o", str(old), preexec_fn=_small_files)
    assert r.returncode == 2 and "cannot write the output" in r.stderr, r.stderr
    clean(r)
    assert old.read_text() == "previous"
    assert sorted(os.listdir(tmp_path)) == ["old.json", "safe.params.json", "safe.psp"]


def test_fmt_reports_a_broken_file_and_formats_the_others(tmp_path: Path) -> None:
    a, b, c = tmp_path / "a.psp", tmp_path / "b.psp", tmp_path / "c.psp"
    ugly = "bool  S(double y){return y>0;}\n"
    a.write_text(ugly)
    a.chmod(0o640)
    b.write_text("bool S(double y) { return y > ; }\n")
    c.write_text(ugly)
    r = pspc("fmt", str(a), str(b), str(tmp_path / "nope.psp"), str(c), "/dev/zero")
    assert r.returncode == 2
    assert f"{b}:1:31: error" in r.stderr and "nope.psp: error: cannot read the file" in r.stderr
    assert "/dev/zero: error: not a regular file" in r.stderr
    assert a.read_text() == c.read_text() != ugly and f"reformatted {c}" in r.stderr
    assert stat.S_IMODE(a.stat().st_mode) == 0o640
    clean(r)


# --- 2. option validation -----------------------------------------------------------------

BAD_OPTIONS = [
    (["--threshold", "nan"], "--threshold"), (["--threshold", "inf"], "--threshold"),
    (["--threshold", "1.5"], "--threshold"), (["--threshold", "-0.1"], "--threshold"),
    (["--confidence", "nan"], "--confidence"), (["--confidence", "1"], "--confidence"),
    (["--confidence", "0"], "--confidence"), (["--samples", str(10**30)], "100000000"),
    (["--samples", "-5"], "--samples"), (["--seed", "-1"], "--seed"), (["--max-unroll", "0"], "--max-unroll"),
    (["--max-unroll", "-3"], "--max-unroll"), (["--samples", "ten"], "--samples"),
]


@pytest.mark.parametrize("args,words", BAD_OPTIONS)
def test_bad_option_values_are_usage_errors(prog: tuple[Path, Path], args: list[str], words: str) -> None:
    p, q = prog
    r = CliRunner().invoke(cli.main, ["query", str(p), str(q), *args])
    assert r.exit_code == 2 and "Invalid value" in r.stderr and words in r.stderr, r.stderr


def test_bad_option_value_in_a_real_subprocess(prog: tuple[Path, Path]) -> None:
    p, q = prog
    r = pspc("query", str(p), str(q), "--threshold", "nan", "--samples", "100")
    assert r.returncode == 2 and "nan is not a number" in r.stderr and r.stdout == ""
    clean(r)
    r = run("compile", str(p), "--params", str(q), "--max-unroll", "0")
    assert r.returncode == 2 and "--max-unroll" in r.stderr


# --- 3. strict JSON -----------------------------------------------------------------------

def _strict(text: str) -> object:
    def no(name: str) -> None:
        raise AssertionError(f"{name} in JSON output")
    return json.loads(text, parse_constant=no)


def test_json_output_is_strict(prog: tuple[Path, Path], tmp_path: Path) -> None:
    obj = _strict(cli._json_text({"lower_bound": float("nan"), "x": [1.0, float("inf")], "notes": []}))
    assert obj["lower_bound"] is None and obj["x"] == [1.0, None]  # type: ignore[index]
    assert "lower_bound, x[1]" in obj["notes"][0]  # type: ignore[index]

    p, q = prog
    r = run("query", str(p), str(q), "--format", "json", "--samples", "1000")
    assert r.returncode == 0, r.stderr
    assert 0 <= _strict(r.stdout)["lower_bound"] <= 1  # type: ignore[index]

    inf = tmp_path / "inf.psp"  # an overflowing literal: a located error, not `"value": Infinity`
    inf.write_text("bool S(double y) {\n    double big = 1e309;\n    double z ~ Gaussian(y, 1.0);\n"
                   "    return z < big;\n}\n")
    r = run("compile", str(inf))
    assert r.returncode == 2 and r.stdout == "" and f"{inf}:2:18: error: the number 1e309 is too large" in r.stderr
    clean(r)


# --- 4. hostile arguments, broken pipes, Ctrl-C --------------------------------------------

def _limit_memory() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (768 << 20, 768 << 20))  # small, so /dev/zero fails fast


def test_hostile_paths_are_exit_2(prog: tuple[Path, Path], tmp_path: Path) -> None:
    p, q = prog
    for args in (["compile", "/dev/zero"], ["query", str(p), "/dev/zero"]):  # endless inputs
        r = pspc(*args, preexec_fn=_limit_memory)
        assert r.returncode == 2, (args, r.stderr)
        clean(r)
    empty = tmp_path / "empty"  # a directory stands for its .psp files (issue 13); with none it is an error
    empty.mkdir()
    for args in (["query", str(tmp_path / "nope.psp"), str(q)], ["query", str(tmp_path / "nope.json"), str(q)],
                 ["query", str(p), str(tmp_path)], ["check", str(empty)], ["fmt", str(empty)],
                 ["compile", str(p), "--params", str(tmp_path / "nope.json")],
                 ["query", str(p), str(q), "--entry", "Nope", "--samples", "0"]):
        r = run(*args)
        assert r.returncode == 2, (args, r.stderr)
        clean(r)
    r = run("query", str(tmp_path / "nope.psp"), str(q))  # a missing file, not its name parsed as a program
    assert "nope.psp: error: cannot read the file" in r.stderr


def test_broken_pipe_is_quiet(prog: tuple[Path, Path]) -> None:
    p, q = prog
    for args, code in ([["compile", str(p), "--params", str(q)], 0],
                       [["check", "--format", "json", str(p), "/nonexistent.psp"], 2]):
        proc = subprocess.Popen([sys.executable, "-m", "psp_lang", *args], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE)
        assert proc.stdout is not None
        proc.stdout.close()  # the reader is gone before pspc writes (`pspc compile x.psp | head -c 0`)
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == code and err == b"", err.decode()


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def test_ctrl_c_is_one_line_and_exit_130(tmp_path: Path) -> None:
    p = tmp_path / "long.psp"
    p.write_text(PROGRAM)
    q = tmp_path / "long.json"
    q.write_text(json.dumps({"x": [0.0] * 50, "s": 1.0}))
    proc = subprocess.Popen([sys.executable, "-m", "psp_lang", "query", str(p), str(q), "--samples", "100000000"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while _cpu_seconds(proc.pid) < 1.2 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)  # imports are done well before 1.2 s of CPU: pspc is sampling
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 130 and err == "pspc: interrupted\n" and out == "", err



def test_ctrl_c_while_the_modules_load_is_one_line_and_exit_130(tmp_path: Path) -> None:
    """Early Ctrl-C (numpy and scipy still importing): one line and 130, never a traceback or status -2, and
    never lost (C code in a module's initialisation can swallow the KeyboardInterrupt)."""
    p = tmp_path / "long.psp"
    p.write_text(PROGRAM)
    q = tmp_path / "long.json"
    q.write_text(json.dumps({"x": [0.0] * 50, "s": 1.0}))
    for cpu in (0.15, 0.25, 0.35):  # past the interpreter's own start (~0.05 s), before the imports end (~0.6 s)
        proc = subprocess.Popen([sys.executable, "-m", "psp_lang", "query", str(p), str(q), "--samples",
                                 "100000000"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            deadline = time.monotonic() + 60
            while _cpu_seconds(proc.pid) < cpu and proc.poll() is None and time.monotonic() < deadline:
                time.sleep(0.005)
            proc.send_signal(signal.SIGINT)
            out, err = proc.communicate(timeout=30)
        finally:
            proc.kill()
        assert proc.returncode == 130 and err == "pspc: interrupted\n" and out == "", (cpu, proc.returncode, err)

# --- 5. argument fuzzing ------------------------------------------------------------------

def _number_text() -> st.SearchStrategy[str]:
    return st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr),
                     st.integers(-10**40, 10**40).map(str),
                     st.sampled_from(["", "nan", "-inf", "1e999", "0x10", "one", "0.5", "1", "0"]))


_FUZZ_DIR: dict[str, Path] = {}


def _fuzz_files(tmp_path_factory: pytest.TempPathFactory) -> Path:
    if "d" not in _FUZZ_DIR:
        d = tmp_path_factory.mktemp("fuzz")
        (d / "safe.psp").write_text(PROGRAM)
        (d / "safe.json").write_text(json.dumps(PARAMS))
        (d / "bad.json").write_text('{"x": "no"}')
        (d / "sub").mkdir()
        _FUZZ_DIR["d"] = d
    return _FUZZ_DIR["d"]


@pytest.fixture(scope="module")
def fuzz_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _fuzz_files(tmp_path_factory)


def _paths(d: Path) -> st.SearchStrategy[str]:
    return st.sampled_from([str(d / "safe.psp"), str(d / "safe.json"), str(d / "bad.json"), str(d / "sub"),
                            str(d / "nope.psp"), "/dev/null", "-", str(d / "sub" / "out.json"), str(d / "missing" / "o")])


@st.composite
def _query_args(draw: st.DrawFn, d: Path) -> list[str]:
    args = ["query", draw(st.sampled_from([str(d / "safe.psp"), str(d / "nope.psp")])),
            draw(st.sampled_from([str(d / "safe.json"), str(d / "bad.json"), "/dev/null", str(d / "sub")]))]
    for opt in draw(st.lists(st.sampled_from(["--threshold", "--confidence", "--seed", "--max-unroll",
                                              "--samples", "--entry", "--format", "-o", "--explain",
                                              "--no-sampling"]), max_size=5)):
        if opt in ("--explain", "--no-sampling"):
            args.append(opt)
        elif opt == "--samples":  # valid counts stay small so a case stays fast
            args += [opt, draw(st.one_of(st.integers(0, 300).map(str), st.integers(10**8 + 1, 10**40).map(str),
                                         st.integers(-10**9, -1).map(str), st.just("x")))]
        elif opt == "--format":
            args += [opt, draw(st.sampled_from(["json", "text", "dot", ""]))]
        elif opt == "--entry":
            args += [opt, draw(st.sampled_from(["Safe", "Nope", "", "1"]))]
        elif opt == "-o":
            args += [opt, draw(_paths(d))]
        else:
            args += [opt, draw(_number_text())]
    return args


@st.composite
def _compile_args(draw: st.DrawFn, d: Path) -> list[str]:
    args = ["compile", draw(st.sampled_from([str(d / "safe.psp"), str(d / "nope.psp"), "/dev/null"]))]
    if draw(st.booleans()):
        args += ["--params", draw(st.sampled_from([str(d / "safe.json"), str(d / "bad.json"), str(d / "sub")]))]
    for _ in range(draw(st.integers(0, 2))):
        args += ["--shape", draw(st.one_of(st.sampled_from(["x=2", "x=0", "s=1", "x=2,2", "x", "=3", "x=-1",
                                                            "x=12", "nope=2"]),
                                           st.text(max_size=8)))]
    args += ["--emit", draw(st.sampled_from(["graph", "ir", "ast"]))]
    if draw(st.booleans()):
        args += ["--max-unroll", draw(_number_text())]
    if draw(st.booleans()):
        args += ["-o", draw(_paths(d))]
    return args


@st.composite
def _check_args(draw: st.DrawFn, d: Path) -> list[str]:
    files = draw(st.lists(st.sampled_from([str(d / "safe.psp"), str(d / "nope.psp"), "/dev/null",
                                           str(d / "safe.json")]), min_size=1, max_size=3))
    args = ["check", *files, "--format", draw(st.sampled_from(["text", "json"]))]
    if draw(st.booleans()):
        args += ["--params", draw(st.sampled_from([str(d / "safe.json"), str(d / "bad.json"), str(d / "nope")]))]
    if draw(st.booleans()):
        args += ["--shape", draw(st.one_of(st.sampled_from(["x=2", "x", "s=1", "q=1"]), st.text(max_size=6)))]
    if draw(st.booleans()):
        args += ["--entry", draw(st.sampled_from(["Safe", "Nope"]))]
    return args


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                   HealthCheck.function_scoped_fixture],
          derandomize=True)
@given(data=st.data())
def test_fuzz_cli_arguments(fuzz_dir: Path, data: st.DataObject) -> None:
    args = data.draw(st.one_of(_query_args(fuzz_dir), _compile_args(fuzz_dir), _check_args(fuzz_dir)))
    r = CliRunner().invoke(cli.main, args)
    assert r.exit_code in (0, 2), (args, r.exit_code, r.stderr, r.exception)
    assert r.exception is None or isinstance(r.exception, SystemExit), (args, r.exception)
    assert "Traceback" not in r.stderr and "internal compiler error" not in r.stderr, (args, r.stderr)
    assert (fuzz_dir / "safe.psp").read_text() == PROGRAM  # never overwritten


@pytest.mark.parametrize("args", [
    ["query", "{d}/safe.psp", "{d}/safe.json", "--threshold", "1e999", "--samples", "7"],
    ["query", "{d}/safe.psp", "{d}/safe.json", "--seed", "123456789012345678901234567890", "--samples", "50",
     "--format", "json", "-o", "/dev/stdout"],
])
def test_fuzz_cases_in_a_real_subprocess(fuzz_dir: Path, args: list[str]) -> None:
    r = pspc(*[a.format(d=fuzz_dir) for a in args])
    assert r.returncode in (0, 2), r.stderr
    clean(r)
    if "json" in args:
        assert _strict(r.stdout)["sampling"]["seed"] == 123456789012345678901234567890  # type: ignore[index]


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.function_scoped_fixture],
          derandomize=True)
@given(text=st.text(alphabet="bool S(double y){return y>0;}/* \n", max_size=60), check=st.booleans())
def test_fuzz_fmt(fuzz_dir: Path, text: str, check: bool) -> None:
    f = fuzz_dir / "fmt_case.psp"
    f.write_text(text)
    r = CliRunner().invoke(cli.main, ["fmt", *(["--check"] if check else []), str(f)])
    allowed = (0, 1, 2) if check else (0, 2)
    assert r.exit_code in allowed, (text, r.exit_code, r.stderr, r.exception)
    assert r.exception is None or isinstance(r.exception, SystemExit), (text, r.exception)
