"""The `pspc` command: a thin click layer over driver.py. Exit codes live here.

0: success; 1: `fmt --check` would change a file, or a query's verdict is not
"safe" with --fail-unsafe; 2: an error in the program or its inputs; 3: an
internal error (a bug in pspc).
"""

from __future__ import annotations

import functools
import json
import os
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import click

from . import diagnostics as D
from . import driver
from .frontend.elaborate import DEFAULT_MAX_UNROLL
from .source import SourceFile

EXIT_OK, EXIT_CHANGED, EXIT_USER, EXIT_INTERNAL = 0, 1, 2, 3
F = TypeVar("F", bound=Callable[..., Any])


def _guard(f: F) -> F:
    """Run a command; user errors become diagnostics (exit 2), anything else an internal error (exit 3)."""
    @functools.wraps(f)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return f(*args, **kwargs)
        except D.CompileError as e:
            sys.stderr.write(e.render())
            n = len(e.diagnostics)
            if n > 1:
                sys.stderr.write(f"{n} errors\n")
            sys.exit(EXIT_USER)
        except click.exceptions.Exit:
            raise
        except click.ClickException:
            raise
        except KeyboardInterrupt:
            sys.stderr.write("interrupted\n")
            sys.exit(130)
        except RecursionError:
            sys.stderr.write(D.render(D.internal("the program nests too deeply to process"), None))
            sys.exit(EXIT_INTERNAL)
        except Exception as e:  # noqa: BLE001 - the one place internal errors are caught
            sys.stderr.write(D.render(D.internal(f"{type(e).__name__}: {e}"), None))
            if os.environ.get("PSPC_DEBUG"):
                raise
            sys.exit(EXIT_INTERNAL)
    return wrapper  # type: ignore[return-value]


def _shapes(values: tuple[str, ...]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for v in values:
        try:
            name, dims = driver.parse_shape_option(v)
        except ValueError as e:
            raise click.BadParameter(str(e), param_hint="--shape") from None
        out[name] = dims
    return out


def _write_output(text: str, output: str | None) -> None:
    """stdout, or the file written whole (via a temporary file), never half-written."""
    if output is None or output == "-":
        sys.stdout.write(text)
        return
    target = Path(output)
    fd, tmp = tempfile.mkstemp(dir=target.parent if str(target.parent) else ".", prefix=".pspc-", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


_common = [
    click.option("--entry", metavar="NAME", help="The entry function (default: the last one in the file)."),
    click.option("--params", "params_file", metavar="FILE", type=click.Path(dir_okay=False),
                 help="A JSON file of parameter values; the shapes are taken from it."),
    click.option("--shape", "shape", metavar="NAME=N[,M]", multiple=True,
                 help="The shape of an array parameter (x=300,2) or the value of an int parameter (N=5); repeatable."),
    click.option("--max-unroll", type=click.IntRange(min=1), default=DEFAULT_MAX_UNROLL, show_default=True,
                 help="Stop with an error when unrolling exceeds this many operations."),
]


def common(f: F) -> F:
    for opt in reversed(_common):
        f = opt(f)
    return f


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="psp-lang", prog_name="pspc")
def main() -> None:
    """pspc: compile Probabilistic Safety Programs and bound Pr(program returns True)."""


@main.command("compile")
@click.argument("file", type=click.Path(dir_okay=False))
@common
@click.option("--emit", type=click.Choice(["ast", "ir", "graph"]), default="graph", show_default=True,
              help="Which stage to print.")
@click.option("--format", "fmt", type=click.Choice(["json", "dot"]), default="json", show_default=True,
              help="The graph's format (with --emit graph).")
@click.option("-o", "--output", metavar="FILE", help="Write to FILE instead of stdout (only on success).")
@_guard
def compile_cmd(file: str, entry: str | None, params_file: str | None, shape: tuple[str, ...], max_unroll: int,
                emit: str, fmt: str, output: str | None) -> None:
    """Unroll FILE into its graphical model (JSON on stdout, or -o FILE)."""
    from .frontend import ast as astnodes
    from .ir import factor_graph
    from .ir.program import dump as dump_ir

    source = driver.read_source(file)
    params = driver.load_params(params_file) if params_file else None
    if emit == "ast":
        _write_output(astnodes.dump(driver.parse_source(source)), output)
        return
    compiled = driver.compile_source(source, entry=entry, shapes=_shapes(shape), params=params,
                                     params_name=params_file, max_unroll=max_unroll)
    if emit == "ir":
        text = dump_ir(compiled.ir)
    elif fmt == "dot":
        text = factor_graph.to_dot(compiled.ir)
    else:
        text = factor_graph.to_json(compiled.ir)
    _write_output(text, output)


@main.command("check")
@click.argument("files", nargs=-1, required=True, type=click.Path(dir_okay=False))
@common
@click.option("--format", "fmt", type=click.Choice(["text", "json"]), default="text", show_default=True)
@_guard
def check_cmd(files: tuple[str, ...], entry: str | None, params_file: str | None, shape: tuple[str, ...],
              max_unroll: int, fmt: str) -> None:
    """Report every error in FILES; print nothing else. Unknown array lengths are assumed."""
    params = driver.load_params(params_file) if params_file else None
    all_diags: list[tuple[D.Diagnostic, SourceFile | None, str]] = []
    failed = False
    for file in files:
        try:
            source = driver.read_source(file)
        except D.CompileError as e:
            failed = True
            all_diags.extend((d, e.source, file) for d in e.diagnostics)
            continue
        diags = driver.check_source(source, entry=entry, shapes=_shapes(shape), params=params,
                                    max_unroll=max_unroll)
        failed = failed or bool(diags)
        all_diags.extend((d, source, file) for d in diags)
    if fmt == "json":
        sys.stdout.write(json.dumps([d.to_json(name) for d, _, name in all_diags], indent=1) + "\n")
    else:
        for d, src, _ in all_diags:
            sys.stderr.write(D.render(d, src))
        if len(all_diags) > 1:
            sys.stderr.write(f"{len(all_diags)} errors\n")
    if failed:
        sys.exit(EXIT_USER)


@main.command("query")
@click.argument("file", type=click.Path(dir_okay=False))
@click.argument("params_file", metavar="PARAMS.json", type=click.Path(dir_okay=False))
@click.option("--entry", metavar="NAME", help="The entry function (default: the last one in the file).")
@click.option("--threshold", type=click.FloatRange(0, 1), default=0.95, show_default=True,
              help="Deemed safe when the certified lower bound reaches this.")
@click.option("--samples", type=click.IntRange(min=0), default=10_000, show_default=True,
              help="Monte Carlo samples for the sampling check (0 skips it).")
@click.option("--no-sampling", is_flag=True, help="Skip the sampling check (same as --samples 0).")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the sampling check.")
@click.option("--confidence", type=click.FloatRange(0.5, 0.999999), default=0.99, show_default=True,
              help="Confidence of the sampling interval (Clopper-Pearson).")
@click.option("--format", "fmt", type=click.Choice(["text", "json"]), default="text", show_default=True)
@click.option("--explain", is_flag=True, help="List the steps that carry most of the failure probability.")
@click.option("--max-unroll", type=click.IntRange(min=1), default=DEFAULT_MAX_UNROLL, show_default=True)
@_guard
def query_cmd(file: str, params_file: str, entry: str | None, threshold: float, samples: int, no_sampling: bool,
              seed: int, confidence: float, fmt: str, explain: bool, max_unroll: int) -> None:
    """Bound Pr(FILE returns True) for the parameters in PARAMS.json. FILE is a .psp or a compiled graph."""
    from .api import load

    prog = load(file, entry=entry, max_unroll=max_unroll)
    params = driver.load_params(params_file)
    n = 0 if no_sampling else samples
    r = prog.query(params, threshold=threshold, samples=n, seed=seed, confidence=confidence,
                   params_name=params_file, progress=sys.stderr.isatty())
    if fmt == "json":
        sys.stdout.write(json.dumps(r.to_json(), indent=2, sort_keys=True) + "\n")
    else:
        out = [f"{prog.name}: Pr(safe) in {r.interval_text()}  ({r.method})",
               f"verdict: {r.verdict} at threshold {threshold:g}"]
        if r.sampling:
            s = r.sampling
            out.append(f"sampling: {s.estimate:.6g} ({s.successes:,}/{s.samples:,}), "
                       f"{100 * s.confidence:g}% CI [{s.ci_low:.6g}, {s.ci_high:.6g}]")
        if explain:
            out.extend("  " + str(k) for k in r.risks[:5])
        out.extend("note: " + n for n in r.notes)
        sys.stdout.write("\n".join(out) + "\n")
    if r.disagreement:
        sys.stderr.write("pspc: BUG: the certified bound and the sampling interval disagree; please report it\n")


@main.command("fmt")
@click.argument("files", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("--check", is_flag=True, help="Change nothing; exit 1 if a file would be reformatted.")
@_guard
def fmt_cmd(files: tuple[str, ...], check: bool) -> None:
    """Rewrite FILES in the canonical layout (comments and meaning preserved)."""
    changed = []
    for file in files:
        source = driver.read_source(file)
        text = driver.format_text(source)
        if text != source.text:
            changed.append(file)
            if not check:
                _write_output(text, file)
    for file in changed:
        sys.stderr.write(f"{'would reformat' if check else 'reformatted'} {file}\n")
    if check and changed:
        sys.exit(EXIT_CHANGED)


@main.command("lsp")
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

    sys.exit(serve())


if __name__ == "__main__":  # pragma: no cover
    main()
