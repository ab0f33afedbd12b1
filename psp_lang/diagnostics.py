"""Diagnostics as data: every user-facing error message is worded here, and rendered here.

Stages build diagnostics with the named functions below and collect them; the
driver raises ``CompileError`` with the list; ``render`` turns one into the
terminal form ``file:line:col: error: message`` with the source line and a caret.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from .source import SourceFile, Span


@dataclass(frozen=True)
class Diagnostic:
    code: str
    severity: str  # "error" | "warning"
    span: Span
    message: str
    notes: tuple[str, ...] = ()
    help: str | None = None
    file: str | None = None  # set when it points at a file other than the program

    def to_json(self, source_name: str) -> dict[str, object]:
        return {
            "code": self.code,
            "severity": self.severity,
            "file": self.file or source_name,
            "span": self.span.to_json(),
            "message": self.message,
            "notes": list(self.notes),
            "help": self.help,
        }


class CompileError(Exception):
    """Raised by the driver when a stage found errors in the program or its inputs."""

    def __init__(self, diagnostics: Sequence[Diagnostic], source: SourceFile | None) -> None:
        super().__init__(diagnostics[0].message if diagnostics else "error")
        self.diagnostics = list(diagnostics)
        self.source = source

    def render(self) -> str:
        return "".join(render(d, self.source) for d in self.diagnostics)


def render(d: Diagnostic, source: SourceFile | None) -> str:
    """Terminal form: location, message, source line with a caret, notes, help."""
    name = d.file or (source.name if source else "<input>")
    if d.file is not None or source is None:
        out = [f"{name}: {d.severity}: {d.message}\n"]
    else:
        out = [f"{name}:{d.span.line}:{d.span.col}: {d.severity}: {d.message}\n"]
        text = source.line_text(d.span.line)
        if text or d.span.line <= source.line_count:
            gutter = str(d.span.line)
            pad = " " * len(gutter)
            width = (d.span.end_col - d.span.col) if d.span.end_line == d.span.line else len(text) - d.span.col + 1
            width = max(1, width)
            caret = " " * (d.span.col - 1) + "^" * width
            expanded = text.replace("\t", " ")
            out.append(f" {gutter} | {expanded}\n {pad} | {caret}\n")
    for note in d.notes:
        out.append(f"  note: {note}\n")
    if d.help:
        out.append(f"  help: {d.help}\n")
    return "".join(out)


def _err(code: str, span: Span, message: str, *, notes: Iterable[str] = (), help: str | None = None) -> Diagnostic:
    return Diagnostic(code, "error", span, message, tuple(notes), help)


def did_you_mean(name: str, candidates: Iterable[str]) -> str | None:
    matches = difflib.get_close_matches(name, sorted(set(candidates)), n=1, cutoff=0.5)
    if not matches:
        # one-letter names: suggest a candidate sharing the first letter
        short = [c for c in candidates if len(c) <= 2 and c[:1].lower() == name[:1].lower()]
        matches = sorted(short)[:1]
    return f"did you mean '{matches[0]}'?" if matches else None


DISTRIBUTIONS = ("Gaussian", "Bernoulli", "Beta", "Gamma", "Exponential", "Poisson")
NON_EXPONENTIAL = {
    "Uniform": "Uniform has a support that depends on its parameters",
    "StudentT": "StudentT is a scale mixture, not an exponential family",
    "Cauchy": "Cauchy has no exponential-family form (and no mean)",
    "Laplace": "Laplace with an unknown location is not an exponential family",
    "Logistic": "Logistic is not an exponential family",
    "Weibull": "Weibull with unknown shape is not an exponential family",
    "Pareto": "Pareto has a support that depends on its parameters",
    "Triangular": "Triangular has a support that depends on its parameters",
    "Categorical": "Categorical is not supported yet",
    "Discrete": "Discrete is not supported yet",
    "Mixture": "a mixture is not an exponential family",
}
RESERVED_ADVICE = {
    "if": "PSPs have no branches, so every run is the same straight line and unrolls into a graphical model; "
    "compute both cases and combine them with logic, e.g. `ok = (c && a) || (!c && b);`",
    "else": "PSPs have no branches; combine both cases with logic, e.g. `ok = (c && a) || (!c && b);`",
    "while": "loops need bounds known at compile time so they can be unrolled; "
    "write `for (int i = 0; i < N; i++)` with N a constant, an int parameter or `len(x)`",
    "do": "loops need bounds known at compile time; write `for (int i = 0; i < N; i++)`",
    "switch": "PSPs have no branches; combine the cases with logic (`&&`, `||`, `!`)",
    "goto": "PSPs are straight-line programs with bounded loops only",
    "break": "every loop runs to its bound so it can be unrolled; keep a flag instead, e.g. `done = done || cond;`",
    "continue": "every loop runs to its bound; guard the rest of the body with a flag instead, "
    "e.g. `ok = ok && (skip || check);`",
}


# --- input text --------------------------------------------------------------------------

def not_utf8(span: Span, offset: int) -> Diagnostic:
    return _err("P001", span, f"the file is not valid UTF-8 (byte {offset})",
                help="save the file as UTF-8")


def empty_file(span: Span) -> Diagnostic:
    return _err("P002", span, "the file holds no function definition",
                help="a PSP needs at least one function, e.g. `bool Safe(double x) { return x > 0; }`")


def unterminated_comment(span: Span) -> Diagnostic:
    return _err("P003", span, "unterminated block comment", help="close the comment with `*/`")


# --- syntax ------------------------------------------------------------------------------

def reserved_keyword(span: Span, word: str) -> Diagnostic:
    return _err("P101", span, f"'{word}' is not allowed in a PSP", help=RESERVED_ADVICE.get(word))


def missing_semicolon(span: Span, after: str) -> Diagnostic:
    return _err("P102", span, f"expected ';' after '{after}'", help="end the statement with ';'")


def unexpected_character(span: Span, ch: str) -> Diagnostic:
    return _err("P103", span, f"unexpected character {ch!r}")


def unexpected_token(span: Span, found: str, expected: Sequence[str]) -> Diagnostic:
    if expected:
        exp = ", ".join(expected[:-1]) + (" or " if len(expected) > 1 else "") + expected[-1]
        return _err("P104", span, f"unexpected {found}; expected {exp}")
    return _err("P104", span, f"unexpected {found}")


def unclosed_brace(span: Span) -> Diagnostic:
    return _err("P105", span, "this '{' is never closed", help="add the matching '}'")


def unmatched_close(span: Span) -> Diagnostic:
    return _err("P106", span, "unmatched '}'", help="remove it, or add the '{' it closes")


def unexpected_eof(span: Span, expected: Sequence[str]) -> Diagnostic:
    exp = ", ".join(expected) if expected else "more input"
    return _err("P107", span, f"unexpected end of file; expected {exp}")


def bad_assign_op(span: Span, op: str) -> Diagnostic:
    return _err("P108", span, f"'{op}' cannot be used here", help="write `=` (or `~` for a draw)")


def conditional_operator(span: Span) -> Diagnostic:
    return _err("P109", span, "the conditional operator '?:' is not part of PSP",
                help="combine the cases with logic, e.g. `(c && a) || (!c && b)`")


# --- names and functions -----------------------------------------------------------------

def undefined_name(span: Span, name: str, candidates: Iterable[str]) -> Diagnostic:
    return _err("S201", span, f"undefined name '{name}'", help=did_you_mean(name, candidates))


def undefined_function(span: Span, name: str, candidates: Iterable[str]) -> Diagnostic:
    if name in NON_EXPONENTIAL:
        return _err("S202", span, f"'{name}' is not an exponential-family distribution",
                    notes=[NON_EXPONENTIAL[name]],
                    help="PSPs allow only exponential families: " + ", ".join(DISTRIBUTIONS))
    return _err("S203", span, f"undefined function '{name}'", help=did_you_mean(name, candidates))


def redeclared(span: Span, name: str, first: Span) -> Diagnostic:
    return _err("S204", span, f"'{name}' is already declared in this scope",
                notes=[f"first declared at line {first.line}"], help="assign with `name = ...;` or pick another name")


def duplicate_function(span: Span, name: str, first: Span) -> Diagnostic:
    return _err("S205", span, f"function '{name}' is defined twice", notes=[f"first defined at line {first.line}"])


def recursion(span: Span, cycle: Sequence[str]) -> Diagnostic:
    return _err("S206", span, "recursive call: " + " -> ".join(cycle),
                notes=["calls are inlined when the program is unrolled, so recursion never ends"],
                help="rewrite the recursion as a bounded for loop")


def entry_not_found(span: Span, name: str, candidates: Iterable[str]) -> Diagnostic:
    return _err("S207", span, f"no function named '{name}' to use as the entry point", help=did_you_mean(name, candidates))


def entry_not_bool(span: Span, name: str, ty: str) -> Diagnostic:
    return _err("S208", span, f"the entry function '{name}' returns {ty}, not bool",
                help="a PSP answers Pr(program returns True): return a bool, e.g. `return dist > 0.5;`")


def missing_return(span: Span, name: str) -> Diagnostic:
    return _err("S209", span, f"function '{name}' has no return statement",
                help="end the function with `return expr;`")


def return_not_last(span: Span) -> Diagnostic:
    return _err("S210", span, "a return must be the last statement of its function",
                notes=["PSPs have exactly one return per function, at the end"])


def wrong_arg_count(span: Span, name: str, expected: str, got: int) -> Diagnostic:
    return _err("S211", span, f"'{name}' takes {expected}, but {got} {'was' if got == 1 else 'were'} given")


def not_callable(span: Span, name: str) -> Diagnostic:
    return _err("S212", span, f"'{name}' is a variable, not a function")


def function_as_value(span: Span, name: str) -> Diagnostic:
    return _err("S213", span, f"'{name}' is a function; call it with arguments")


def duplicate_param(span: Span, name: str) -> Diagnostic:
    return _err("S214", span, f"parameter '{name}' is declared twice")


# --- types -------------------------------------------------------------------------------

def type_mismatch(span: Span, what: str, expected: str, got: str, help: str | None = None) -> Diagnostic:
    return _err("T301", span, f"{what}: expected {expected}, found {got}", help=help)


def operand_type(span: Span, op: str, got: str, expected: str) -> Diagnostic:
    return _err("T302", span, f"operator '{op}' needs {expected}, found {got}")


def not_an_array(span: Span, name: str, ty: str) -> Diagnostic:
    return _err("T303", span, f"'{name}' is {ty}, not an array, so it cannot be indexed")


def index_count(span: Span, rank: int, got: int) -> Diagnostic:
    return _err("T304", span, f"this array has rank {rank} but {got} {'index was' if got == 1 else 'indices were'} given")


def array_as_scalar(span: Span, what: str, ty: str) -> Diagnostic:
    return _err("T305", span, f"{what} is the array {ty}; index it to get an element")


def bad_dimension(span: Span, d: int, rank: int) -> Diagnostic:
    return _err("T306", span, f"dimension {d} does not exist: the array has rank {rank}",
                help=f"use a dimension from 0 to {rank - 1}")


# --- determinism, loops and indices ------------------------------------------------------

def random_compile_time(span: Span, what: str, draw: str, draw_span: Span) -> Diagnostic:
    return _err("D401", span, f"{what} depends on the draw '{draw}' (line {draw_span.line})",
                notes=["loop bounds, array indices and sizes are fixed when the program is unrolled, "
                       "so they cannot depend on random values"],
                help="compute the bound from constants, int parameters or array lengths; "
                     "to test a random value, compare it instead, e.g. `ok = ok && (v < limit);`")


def runtime_compile_time(span: Span, what: str, param: str) -> Diagnostic:
    return _err("D402", span, f"{what} must be known at compile time, but it depends on the parameter '{param}'",
                notes=["only int parameters, constants and array lengths are fixed when the program is unrolled"],
                help="declare the parameter as int, or use `len(x)` / `x.GetLength(d)`")


def not_integer(span: Span, what: str, ty: str) -> Diagnostic:
    return _err("D403", span, f"{what} must be an int, found {ty}")


def index_out_of_bounds(span: Span, index: int, length: int, dim: int, loop: str) -> Diagnostic:
    where = f" ({loop})" if loop else ""
    return _err("D404", span, f"index {index} is out of bounds for dimension {dim} of length {length}{where}",
                help=f"valid indices are 0 to {length - 1}" if length > 0 else "the array is empty")


def assign_loop_var(span: Span, name: str) -> Diagnostic:
    return _err("D405", span, f"cannot assign to the loop variable '{name}' inside its loop",
                notes=["the loop is unrolled with a fixed number of iterations"],
                help="use another variable")


def unroll_limit(span: Span, limit: int, where: str) -> Diagnostic:
    return _err("D406", span, f"unrolling exceeds the limit of {limit:,} operations{where}",
                help="shorten the loop or the inputs, or raise the limit with --max-unroll")


def loop_condition(span: Span, var: str) -> Diagnostic:
    return _err("D407", span, f"the loop condition must compare the loop variable '{var}' with a bound",
                help=f"write `{var} < N`, `{var} <= N`, `{var} > N` or `{var} >= N`")


def zero_step(span: Span) -> Diagnostic:
    return _err("D408", span, "the loop step is 0, so the loop never ends", help="step by a non-zero amount")


def step_direction(span: Span, var: str) -> Diagnostic:
    return _err("D409", span, f"the loop step moves '{var}' away from its bound, so the loop never ends",
                help="use `++` / `+=` with `<` or `<=`, and `--` / `-=` with `>` or `>=`")


def division_by_zero(span: Span) -> Diagnostic:
    return _err("D410", span, "integer division by zero")


def bad_array_size(span: Span, n: int) -> Diagnostic:
    return _err("D411", span, f"array size must be positive, found {n}")


# --- distributions -----------------------------------------------------------------------

def dist_not_here(span: Span, name: str) -> Diagnostic:
    return _err("R501", span, f"the distribution call '{name}(...)' can only be the right-hand side of an assignment",
                notes=["each draw must be named so that it is one node of the graphical model"],
                help=f"assign it first: `v = {name}(...);` then use `v`")


def tilde_needs_dist(span: Span) -> Diagnostic:
    return _err("R502", span, "'~' needs a distribution call on its right", help="use '=' for a plain assignment")


def dist_arg(span: Span, name: str, message: str) -> Diagnostic:
    return _err("R503", span, f"{name}: {message}")


def dist_signature(span: Span, name: str, message: str) -> Diagnostic:
    return _err("R504", span, f"{name}: {message}")


# --- shapes and parameters ---------------------------------------------------------------

def unknown_shape(span: Span, name: str) -> Diagnostic:
    return _err("I601", span, f"the size of parameter '{name}' is not known",
                help=f"pass --params FILE, or --shape {name}=N (e.g. --shape {name}=300,2 for a rank-2 array)")


def shape_mismatch(span: Span, name: str, declared: Sequence[int | None], given: Sequence[int]) -> Diagnostic:
    dec = "[" + ", ".join("?" if d is None else str(d) for d in declared) + "]"
    giv = "[" + ", ".join(str(d) for d in given) + "]"
    return _err("I602", span, f"parameter '{name}' is declared with shape {dec} but the input has shape {giv}")


def param_error(span: Span, name: str, message: str, file: str | None = None) -> Diagnostic:
    loc = f" (in {file})" if file else ""
    return _err("I603", span, f"parameter '{name}'{loc}: {message}")


def input_error(file: str, message: str) -> Diagnostic:
    return Diagnostic("I604", "error", Span(1, 1, 1, 1, 0, 0, True), message, (), None, file)


def unknown_param(span: Span, name: str, file: str | None, candidates: Iterable[str]) -> Diagnostic:
    loc = f" in {file}" if file else ""
    return Diagnostic("I605", "error", span, f"unknown parameter '{name}'{loc}: the entry function has no such parameter",
                      (), did_you_mean(name, candidates))


def invalid_dist_value(span: Span, message: str, where: str) -> Diagnostic:
    return _err("I606", span, f"{message}{where}")


# --- internal ----------------------------------------------------------------------------

def internal(message: str) -> Diagnostic:
    return Diagnostic("X900", "error", Span(1, 1, 1, 1, 0, 0, True), f"internal compiler error: {message}",
                      ("this is a bug in pspc, not in your program; please report it with the input",), None, "pspc")


# --- hardening: lsp ---

def lsp_transport_unsupported(flag: str) -> str:
    return (f"pspc lsp speaks the language server protocol over stdio only; {flag} is not supported. "
            "Configure the editor's client with the stdio transport (the default; --stdio is accepted)")


def lsp_stream_error(what: str) -> str:
    return (f"pspc lsp: {what}; the message stream cannot be resynchronised, so the server is closing the "
            "connection (the editor can restart it)")


def lsp_message_too_large(length: str, limit: int) -> str:
    return lsp_stream_error(f"a message declares Content-Length {length[:24]} bytes, over the limit of "
                            f"{limit // 2**20} MiB")


def lsp_document_too_large(n: int, limit: int) -> Diagnostic:
    return Diagnostic("L701", "warning", Span(1, 1, 1, 1, 0, 0, True),
                      f"this document is too large to check while editing ({n} characters, over {limit})",
                      (), "run `pspc check` on the file from a terminal")


def lsp_lens_skipped(nodes: int, limit: int) -> str:
    return (f"pspc: Pr(safe) not computed live: the program unrolls to {nodes} nodes (over {limit}); "
            "run `pspc query` on it")


def lsp_worker_failed(what: str) -> str:
    return f"pspc: Pr(safe) not computed live: the query worker {what}; run `pspc query` on it"


def lsp_lens_timeout(budget: float) -> str:
    return (f"pspc: Pr(safe) not computed live: over the {budget:g} s budget; run `pspc query` on it "
            "(saving the file retries)")
