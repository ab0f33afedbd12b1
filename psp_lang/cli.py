"""The `pspc` command: a thin click layer over driver.py. Exit codes live here.

0: success; 1: `fmt --check` would change a file, or a query's verdict is not
"safe" with --fail-unsafe; 2: an error in the program or its inputs; 3: an
internal error (a bug in pspc).
"""

from __future__ import annotations

import functools
import json
import math
import os
import stat
import sys
import tempfile
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import click

from . import diagnostics as D
from . import driver
from .driver import DEFAULT_MAX_UNROLL
from .editor.format import LINE_LENGTH
from .interrupt import Interrupted, raise_if_interrupted, write_interrupted
from .limits import CLI_BUDGET, DEFAULT_BUDGET, DEFAULT_TOLERANCE, MAX_SAMPLES, MAX_UNROLL_CEILING
from .source import SourceFile

EXIT_OK, EXIT_CHANGED, EXIT_USER, EXIT_INTERNAL = 0, 1, 2, 3
F = TypeVar("F", bound=Callable[..., Any])
STDIN = "-"  # a FILE argument that reads standard input
STDIN_NAME = "<stdin>"
SKIP_DIRS = {"node_modules", "__pycache__", ".git", ".hg", ".svn", ".venv", "venv", ".tox"}


def _read_source(file: str) -> SourceFile:
    """A program from a file, or from standard input for ``-`` (named ``<stdin>`` in messages)."""
    if file != STDIN:
        if os.path.isdir(file):  # only a directory without .psp files under it is left by _expand
            raise D.CompileError([D.input_error(file, D.no_psp_files())], None)
        return driver.read_source(file)
    from .source import MAX_SOURCE_BYTES

    return driver.source_from_bytes(STDIN_NAME, sys.stdin.buffer.read(MAX_SOURCE_BYTES + 1))


def _expand(files: Sequence[str]) -> list[str]:
    """FILE arguments with each directory replaced by the .psp files under it (sorted; hidden directories,
    node_modules and virtual environments skipped). ``-`` stays ``-``; a missing path stays, to be reported."""
    out: list[str] = []
    for f in files:
        if f == STDIN or not os.path.isdir(f):
            out.append(f)
            continue
        found: list[str] = []
        for root, dirs, names in os.walk(f):
            dirs[:] = sorted(d for d in dirs if d not in SKIP_DIRS and not d.startswith("."))
            found.extend(os.path.join(root, n) for n in names if n.endswith(".psp"))
        out.extend(sorted(found) or [f])  # no .psp file under it: the directory itself, reported as such
    return out




def _guard(f: F) -> F:
    """Run a command; user errors become diagnostics (exit 2), anything else an internal error (exit 3)."""
    @functools.wraps(f)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return f(*args, **kwargs)
        except D.CompileError as e:
            _report(e)
            sys.exit(EXIT_USER)
        except click.exceptions.Exit:
            raise
        except click.ClickException:
            raise
        except (KeyboardInterrupt, BrokenPipeError):
            raise  # handled once, for every command, in _Main.invoke
        except MemoryError:
            sys.stderr.write(D.render(D.out_of_memory("pspc"), None))
            sys.exit(EXIT_USER)
        except RecursionError:
            sys.stderr.write(D.render(D.nests_too_deeply("pspc"), None))
            sys.exit(EXIT_USER)
        except Exception as e:  # noqa: BLE001 - the one place internal errors are caught
            sys.stderr.write(D.render(D.internal(f"{type(e).__name__}: {e}"), None))
            if os.environ.get("PSPC_DEBUG"):
                raise
            sys.exit(EXIT_INTERNAL)
    return wrapper  # type: ignore[return-value]


def _report(e: D.CompileError) -> None:
    sys.stderr.write(e.render())
    n = len(e.diagnostics)
    if n > 1:
        sys.stderr.write(f"{n} errors\n")


class _Main(click.Group):
    """The `pspc` group: Ctrl-C is one line and exit 130; a reader that went away ends the output quietly."""

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except KeyboardInterrupt:
            write_interrupted()
            raise Interrupted() from None
        except BrokenPipeError:
            _silence_stdout()
            sys.exit(EXIT_OK)


def _silence_stdout() -> None:
    """After EPIPE: point stdout at /dev/null so the flush at exit cannot fail again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):
        pass


def _emit(text: str) -> None:
    """Write to stdout. If the reader has gone (`pspc ... | head`), the rest is dropped silently and the
    command ends with its usual exit status."""
    out = sys.stdout
    if out is None:  # started with stdout closed (`pspc ... >&-`)
        return
    try:
        try:
            out.write(text)
        except UnicodeEncodeError:  # a terminal that cannot show a name: the bytes are UTF-8, like -o FILE
            out.flush()
            out.buffer.write(text.encode("utf-8"))
        out.flush()
    except BrokenPipeError:
        _silence_stdout()


class _FiniteRange(click.FloatRange):
    """A FloatRange that also rejects NaN (which compares false with both ends, so it slips through)."""

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        rv = super().convert(value, param, ctx)
        if not math.isfinite(rv):
            self.fail(D.option_not_finite(rv), param, ctx)
        return rv


def _json_text(obj: Any, **kw: Any) -> str:
    """Strict JSON (never NaN/Infinity): a non-finite number becomes null, named in "notes" when there is one."""
    bad: list[str] = []

    def clean(v: Any, path: str) -> Any:
        if isinstance(v, float) and not math.isfinite(v):
            bad.append(path)
            return None
        if isinstance(v, dict):
            return {k: clean(x, f"{path}.{k}" if path else str(k)) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [clean(x, f"{path}[{i}]") for i, x in enumerate(v)]
        return v

    obj = clean(obj, "")
    if bad and isinstance(obj, dict) and isinstance(obj.get("notes"), list):
        obj["notes"].append(D.json_not_finite(bad))
    return json.dumps(obj, allow_nan=False, **kw) + "\n"


def _shapes(values: tuple[str, ...]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for v in values:
        try:
            name, dims = driver.parse_shape_option(v)
        except ValueError as e:
            raise click.BadParameter(str(e), param_hint="--shape") from None
        if name in out:
            raise click.BadParameter(D.shape_repeated(name), param_hint="--shape")
        out[name] = dims
    return out


def _check_output(output: str | None, inputs: Sequence[str | None]) -> None:
    """Before any work: an output that is one of the inputs, a directory, or in a missing directory is an error."""
    if output is None or output == "-":
        return
    if output == "" or output.endswith(os.sep):
        raise D.CompileError([D.output_error(output or "''", "not a file name", "give a file name")], None)
    try:
        ost = os.stat(output)
    except OSError:
        parent = os.path.dirname(os.path.realpath(output))
        if not os.path.isdir(parent):
            raise D.CompileError([D.output_dir_missing(output, parent)], None) from None
        return
    if stat.S_ISDIR(ost.st_mode):
        raise D.CompileError([D.output_error(output, "it is a directory", "give a file name")], None)
    if not stat.S_ISREG(ost.st_mode):
        return
    for inp in inputs:
        if inp is None:
            continue
        try:
            ist = os.stat(inp)
        except OSError:
            continue
        if (ist.st_dev, ist.st_ino) == (ost.st_dev, ost.st_ino):
            raise D.CompileError([D.output_is_input(output, inp)], None)


def _write_output(text: str, output: str | None) -> None:
    """stdout, or a file. An OS error (missing directory, permission, full disk) is a CompileError."""
    if output is None or output == "-":
        _emit(text)
        return
    try:
        _write_file(text.encode("utf-8"), output)
    except OSError as e:
        raise D.CompileError([D.output_error(output, (e.strerror or str(e)).lower())], None) from None


def _write_file(data: bytes, path: str) -> None:
    """A regular file is replaced whole (temporary file in its directory, then os.replace), keeping its
    permission bits; a new file gets the umask's mode. A symlink updates the file it points to. A FIFO, a
    device, /dev/stdout and a file with several hard links are written through in place."""
    try:
        st: os.stat_result | None = os.stat(path)
    except FileNotFoundError:
        st = None  # a new file (or a dangling symlink: its target is created)
    if st is not None and stat.S_ISDIR(st.st_mode):
        raise IsADirectoryError(21, "it is a directory")
    absolute = os.path.abspath(path)
    if st is not None and (not stat.S_ISREG(st.st_mode) or st.st_nlink > 1
                           or absolute.startswith(("/dev/", "/proc/"))):
        _write_in_place(data, path)
        return
    target = os.path.realpath(path)
    if st is not None:
        mode = stat.S_IMODE(st.st_mode)
    else:
        umask = os.umask(0)
        os.umask(umask)
        mode = 0o666 & ~umask
    try:
        fd, tmp = tempfile.mkstemp(dir=os.path.dirname(target), prefix=".pspc-", suffix=".tmp")
    except PermissionError:
        if st is not None and os.access(path, os.W_OK):
            _write_in_place(data, path)  # a writable file in a directory we cannot create files in
            return
        raise
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, mode)
        if st is not None and (st.st_uid, st.st_gid) != (os.getuid(), os.getgid()):
            try:
                os.chown(tmp, st.st_uid, st.st_gid)
            except OSError:
                pass
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def _write_in_place(data: bytes, path: str) -> None:
    with open(path, "wb") as f:
        f.write(data)


_common = [
    click.option("--entry", metavar="NAME", help="The entry function (default: the last one in the file)."),
    click.option("--params", "params_file", metavar="FILE", type=click.Path(dir_okay=False),
                 help="A JSON file of parameter values; the shapes are taken from it."),
    click.option("--shape", "shape", metavar="NAME=N[,M]", multiple=True,
                 help="The shape of an array parameter (x=300,2) or the value of an int parameter (N=5); repeatable."),
    click.option("--max-unroll", type=click.IntRange(min=1, max=MAX_UNROLL_CEILING), default=DEFAULT_MAX_UNROLL,
                 show_default=True,
                 help="Stop with an error when unrolling exceeds this many operations."),
]


def common(f: F) -> F:
    """Add the options every program-reading command shares (--entry, --params, --shape, --max-unroll)."""
    for opt in reversed(_common):
        f = opt(f)
    return f


@click.group(cls=_Main, context_settings={"help_option_names": ["-h", "--help"]}, epilog=D.exit_status_help())
@click.version_option(package_name="psp-lang", prog_name="pspc")
def main() -> None:
    """pspc: compile Probabilistic Safety Programs and bound Pr(program returns True)."""


@main.command("compile", epilog=D.exit_status_help())
@click.argument("file", type=click.Path(dir_okay=False, allow_dash=True))
@common
@click.option("--emit", type=click.Choice(["ast", "ir", "graph"]), default="graph", show_default=True,
              help="Which stage to print.")
@click.option("--format", "fmt", type=click.Choice(["json", "dot"]), default="json", show_default=True,
              help="The graph's format (with --emit graph).")
@click.option("-o", "--output", metavar="FILE", help="Write to FILE instead of stdout (only on success).")
@_guard
def compile_cmd(file: str, entry: str | None, params_file: str | None, shape: tuple[str, ...], max_unroll: int,
                emit: str, fmt: str, output: str | None) -> None:
    """Unroll FILE into its graphical model (JSON on stdout, or -o FILE). FILE `-` reads standard input."""
    from .frontend import ast as astnodes
    from .ir import factor_graph
    from .ir.program import dump as dump_ir

    _check_output(output, [None if file == STDIN else file, params_file])
    source = _read_source(file)
    params = driver.load_params(params_file) if params_file else None
    compiled = driver.compile(source, entry=entry, shapes=_shapes(shape), params=params, params_name=params_file,
                              max_unroll=max_unroll, stop_after="ast" if emit == "ast" else "ir").raise_errors()
    if emit == "ast":
        assert compiled.ast is not None
        _write_output(astnodes.dump(compiled.ast), output)
        return
    assert compiled.ir is not None
    if emit == "ir":
        text = dump_ir(compiled.ir)
    elif fmt == "dot":
        text = factor_graph.to_dot(compiled.ir)
    else:
        _check_finite_graph(compiled)
        text = factor_graph.to_json(compiled.ir)
    _write_output(text, output)


def _check_finite_graph(compiled: driver.Compilation) -> None:
    """JSON has no infinity or NaN: a constant that overflowed (1e309) is a located error, not invalid JSON
    (nor a null that would change the program when the graph is loaded)."""
    assert compiled.ir is not None
    nodes = compiled.ir.nodes
    bad = {n.id: n.attr for n in nodes if n.op == "const" and isinstance(n.attr, float) and not math.isfinite(n.attr)}
    if bad:
        # constants are shared and carry no span: point at the operations that use them
        users = [(n.span, bad[a]) for n in nodes for a in n.args if a in bad]
        diags = [D.graph_not_finite(span, v) for span, v in users[:5]]
        raise D.CompileError(diags or [D.graph_not_finite(nodes[next(iter(bad))].span, next(iter(bad.values())))],
                             compiled.source)


@main.command("check", epilog=D.exit_status_help())
@click.argument("files", nargs=-1, required=True, type=click.Path(allow_dash=True))
@common
@click.option("--format", "fmt", type=click.Choice(["text", "json"]), default="text", show_default=True)
@_guard
def check_cmd(files: tuple[str, ...], entry: str | None, params_file: str | None, shape: tuple[str, ...],
              max_unroll: int, fmt: str) -> None:
    """Report every error in FILES; print nothing else. Unknown array lengths are assumed.

    A directory stands for the .psp files under it; `-` reads standard input."""
    params = driver.load_params(params_file) if params_file else None
    all_diags: list[tuple[D.Diagnostic, SourceFile | None, str]] = []
    failed = False
    for file in _expand(files):
        try:
            source = _read_source(file)
        except D.CompileError as e:
            failed = True
            all_diags.extend((d, e.source, STDIN_NAME if file == STDIN else file) for d in e.diagnostics)
            continue
        diags = driver.check_source(source, entry=entry, shapes=_shapes(shape), params=params,
                                    max_unroll=max_unroll)
        failed = failed or bool(diags)
        all_diags.extend((d, source, source.name) for d in diags)
    if fmt == "json":
        _emit(_json_text([d.to_json(name) for d, _, name in all_diags], indent=1))
    else:
        for d, src, _ in all_diags:
            sys.stderr.write(D.render(d, src))
        if len(all_diags) > 1:
            sys.stderr.write(f"{len(all_diags)} errors\n")
    if failed:
        sys.exit(EXIT_USER)


def _refine_options(budget: float, budget_help: str) -> Callable[[F], F]:
    """--budget (with its default and help), --tolerance and --stop: how long and how far a bound refines."""
    opts = [
        click.option("--budget", type=_FiniteRange(1e-3, 1e6), default=budget, show_default=True,
                     metavar="SECONDS", help=budget_help),
        click.option("--tolerance", type=_FiniteRange(0, 1), default=DEFAULT_TOLERANCE, show_default=True,
                     metavar="W", help=D.option_tolerance_text()),
        click.option("--stop", type=click.Choice(["width", "verdict"]), default="width", show_default=True,
                     help=D.option_stop_text()),
    ]

    def apply(f: F) -> F:
        for o in reversed(opts):
            f = o(f)
        return f
    return apply


@main.command("query", epilog=D.exit_status_help(query=True))
@click.argument("file", type=click.Path(dir_okay=False, allow_dash=True))
@click.argument("params_file", metavar="PARAMS.json", type=click.Path(dir_okay=False))
@click.option("--entry", metavar="NAME", help="The entry function (default: the last one in the file).")
@click.option("--threshold", type=_FiniteRange(0, 1), default=0.95, show_default=True,
              help="Deemed safe when the certified lower bound reaches this.")
@click.option("--samples", type=click.IntRange(0, MAX_SAMPLES), default=10_000, show_default=True,
              help=f"Monte Carlo samples for the sampling check (0 skips it; at most {MAX_SAMPLES:,}).")
@click.option("--no-sampling", is_flag=True, help="Skip the sampling check (same as --samples 0).")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help="Seed of the sampling check.")
@click.option("--confidence", type=_FiniteRange(0.5, 0.999999), default=0.99, show_default=True,
              help="Confidence of the sampling interval (Clopper-Pearson).")
@click.option("--format", "fmt", type=click.Choice(["text", "json"]), default="text", show_default=True)
@click.option("--explain", is_flag=True, help="List the steps that carry most of the failure probability.")
@click.option("--max-unroll", type=click.IntRange(min=1, max=MAX_UNROLL_CEILING), default=DEFAULT_MAX_UNROLL,
              show_default=True, help="Stop with an error when unrolling exceeds this many operations.")
@_refine_options(CLI_BUDGET, D.option_budget_text())
@click.option("--fail-unsafe", is_flag=True, help=D.option_fail_unsafe_text())
@click.option("-o", "--output", metavar="FILE", help="Write the result to FILE instead of stdout.")
@_guard
def query_cmd(file: str, params_file: str, entry: str | None, threshold: float, samples: int, no_sampling: bool,
              seed: int, confidence: float, fmt: str, explain: bool, max_unroll: int, budget: float,
              tolerance: float, stop: str, fail_unsafe: bool, output: str | None) -> None:
    """Bound Pr(FILE returns True) for the parameters in PARAMS.json. FILE is a .psp or a compiled graph;
    `-` reads the program from standard input."""
    _check_output(output, [None if file == STDIN else file, params_file])
    from .api import Program, load

    raise_if_interrupted()

    if file.endswith(".json"):
        if not os.path.exists(file):
            driver.read_source(file)  # the usual "cannot read the file" error, not the name parsed as a program
        prog = load(file, entry=entry, max_unroll=max_unroll)
    else:
        prog = Program(_read_source(file), entry=entry, max_unroll=max_unroll)
    params = driver.load_params(params_file)
    n = 0 if no_sampling else samples
    r = prog.query(params, threshold=threshold, samples=n, seed=seed, confidence=confidence,
                   params_name=params_file, progress=sys.stderr.isatty(), budget=budget, tolerance=tolerance,
                   stop=stop)
    if fmt == "json":
        _write_output(_json_text(r.to_json(), indent=2, sort_keys=True), output)
    else:
        out = [f"{prog.name}: Pr(safe) in {r.interval_text()}  ({r.method})",
               f"verdict: {r.verdict} at threshold {threshold:g}"]
        if r.sampling:
            s = r.sampling
            out.append(f"sampling: {s.estimate:.6g} ({s.successes:,}/{s.samples:,}), "
                       f"{100 * s.confidence:g}% CI [{s.ci_low:.6g}, {s.ci_high:.6g}]")
        if explain:
            out.extend("  " + str(k) for k in r.risks[:5])
            out.extend("  part " + str(c) for c in r.components[:5])
        out.extend("note: " + n for n in r.notes)
        _write_output("\n".join(out) + "\n", output)
    if r.disagreement:
        sys.stderr.write(D.sampling_disagreement_bug())
    if fail_unsafe and r.verdict != "safe":
        sys.exit(EXIT_CHANGED)


@main.command("batch", epilog=D.exit_status_help())
@click.argument("file", type=click.Path(dir_okay=False))
@click.argument("input_file", metavar="INPUT", type=click.Path(dir_okay=False))
@click.option("-o", "--output", metavar="FILE", required=True,
              help="The results: Parquet, or JSON Lines when FILE ends in .jsonl.")
@click.option("--entry", metavar="NAME", help="The entry function (default: the last one in the file).")
@click.option("--threshold", type=_FiniteRange(0, 1), default=0.95, show_default=True,
              help="Deemed safe when the certified lower bound reaches this.")
@click.option("--samples", type=click.IntRange(0, MAX_SAMPLES), default=0, show_default=True,
              help="Monte Carlo samples per row for the sampling check (0 skips it).")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="Seed of the sampling check (row k uses seed + k).")
@_refine_options(DEFAULT_BUDGET, D.option_batch_budget_text())
@click.option("--chunk", type=click.IntRange(min=1), default=10_000, show_default=True, metavar="N",
              help=D.option_chunk_text())
@click.option("--engine", type=click.Choice(["local", "dask"]), default="local", show_default=True,
              help=D.option_engine_text())
@click.option("--scheduler", metavar="ADDRESS", help=D.option_scheduler_text())
@click.option("--workers", type=click.IntRange(min=1), default=2, show_default=True, help=D.option_workers_text())
@click.option("--resume", is_flag=True, help=D.option_resume_text())
@click.option("--max-unroll", type=click.IntRange(min=1, max=MAX_UNROLL_CEILING), default=DEFAULT_MAX_UNROLL,
              show_default=True, help="Stop with an error when unrolling exceeds this many operations.")
@_guard
def batch_cmd(file: str, input_file: str, output: str, entry: str | None, threshold: float, samples: int,
              seed: int, budget: float, tolerance: float, stop: str, chunk: int, engine: str,
              scheduler: str | None, workers: int, resume: bool, max_unroll: int) -> None:
    """Bound Pr(FILE returns True) for every row of INPUT (JSON Lines or Parquet), one result row each."""
    _check_output(output, [file, input_file])
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        raise D.CompileError([D.input_error("pspc batch", D.batch_no_pyarrow())], None) from None
    from .api import Program
    from .batch import batch

    raise_if_interrupted()

    prog = Program(driver.read_source(file), entry=entry, max_unroll=max_unroll)
    summary = batch(prog, input_file, output, threshold=threshold, samples=samples,
                    seed=seed, budget=budget, tolerance=tolerance, stop=stop, chunk=chunk, engine=engine,
                    scheduler=scheduler, workers=workers, resume=resume, entry=entry, max_unroll=max_unroll,
                    progress=sys.stderr.isatty())
    sys.stderr.write(f"{prog.name}: {summary}\n")


@main.command("fmt", epilog=D.exit_status_help(fmt=True))
@click.argument("files", nargs=-1, required=True, type=click.Path(allow_dash=True))
@click.option("--check", is_flag=True, help="Change nothing; exit 1 if a file would be reformatted.")
@click.option("--diff", "show_diff", is_flag=True, help=D.option_diff_text())
@click.option("--line-length", type=click.IntRange(40, 1000), default=LINE_LENGTH, show_default=True,
              metavar="N", help=D.option_line_length_text())
@_guard
def fmt_cmd(files: tuple[str, ...], check: bool, show_diff: bool, line_length: int) -> None:
    """Rewrite FILES in the canonical layout (comments and meaning preserved).

    A directory stands for the .psp files under it; `-` formats standard input to standard output."""
    import difflib

    from .editor.format import format_text

    changed = []
    failed = False
    for file in _expand(files):
        try:
            if file != STDIN:
                _check_regular(file)
            source = _read_source(file)
            text = format_text(source, line_length)
            if show_diff and text != source.text:
                _emit("".join(difflib.unified_diff(source.text.splitlines(True), text.splitlines(True),
                                                   source.name, source.name)))
            if file == STDIN and not check and not show_diff:
                _emit(text)
            elif text != source.text:
                if not check and not show_diff:
                    _write_output(text, file)
                changed.append(source.name)
        except D.CompileError as e:  # report it, and go on with the other files
            _report(e)
            failed = True
    for file in changed:
        sys.stderr.write(f"{'would reformat' if check or show_diff else 'reformatted'} {file}\n")
    if failed:
        sys.exit(EXIT_USER)
    if check and changed:
        sys.exit(EXIT_CHANGED)


def _check_regular(file: str) -> None:
    """fmt rewrites files in place: a FIFO or a device (/dev/zero) is an error, not read or written."""
    try:
        st = os.stat(file)
    except OSError:
        return  # read_source reports it
    if stat.S_ISDIR(st.st_mode):
        raise D.CompileError([D.input_error(file, D.no_psp_files())], None)
    if not stat.S_ISREG(st.st_mode):
        raise D.CompileError([D.fmt_not_regular(file)], None)


@main.command("lsp", epilog=D.lsp_exit_status_help())
@click.option("--stdio", is_flag=True, help="Talk over stdin/stdout (the default; editors' clients pass it).")
@click.option("--clientProcessId", "client_process_id", type=int, default=None, metavar="PID",
              help="The editor's process id (accepted and ignored).")
@click.option("--node-ipc", "node_ipc", is_flag=True, hidden=True)
@click.option("--socket", "socket_port", default=None, hidden=True)
@click.option("--pipe", "pipe_name", default=None, hidden=True)
def lsp_cmd(stdio: bool, client_process_id: int | None, node_ipc: bool, socket_port: str | None,
            pipe_name: str | None) -> None:
    """Run the language server over stdio (for editors). Exits 0 after shutdown+exit, else 1."""
    for flag, given in (("--node-ipc", node_ipc), ("--socket", socket_port), ("--pipe", pipe_name)):
        if given:
            raise click.UsageError(D.lsp_transport_unsupported(flag))
    from .editor.lsp import serve

    raise_if_interrupted()

    sys.exit(serve())


if __name__ == "__main__":  # pragma: no cover
    main()
