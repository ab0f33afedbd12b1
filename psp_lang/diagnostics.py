"""Diagnostics as data: every user-facing error message is worded here, and rendered here.

Stages build diagnostics with the named functions below and collect them; the
driver raises ``CompileError`` with the list; ``render`` turns one into the
terminal form ``file:line:col: error: message`` with the source line and a caret.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from .distributions import FAMILIES, NOT_SUPPORTED
from .source import SourceFile, Span


@dataclass(frozen=True)
class Diagnostic:
    """One error or warning: code, severity, span, message, notes and help."""

    code: str
    severity: str  # "error" | "warning"
    span: Span
    message: str
    notes: tuple[str, ...] = ()
    help: str | None = None
    file: str | None = None  # set when it points at a file other than the program

    def to_json(self, source_name: str) -> dict[str, object]:
        """The diagnostic as a JSON-ready dict, naming its file."""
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
        """Every diagnostic in terminal form, concatenated."""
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
    """A 'did you mean' hint naming the candidate closest to a misspelled name, or None."""
    matches = difflib.get_close_matches(name, sorted(set(candidates)), n=1, cutoff=0.5)
    if not matches:
        # one-letter names: suggest a candidate sharing the first letter
        short = [c for c in candidates if len(c) <= 2 and c[:1].lower() == name[:1].lower()]
        matches = sorted(short)[:1]
    return f"did you mean '{matches[0]}'?" if matches else None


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
    """The error for a file whose bytes are not valid UTF-8."""
    return _err("P001", span, f"the file is not valid UTF-8 (byte {offset})",
                help="save the file as UTF-8")


def empty_file(span: Span) -> Diagnostic:
    """The error for a file with no function definition."""
    return _err("P002", span, "the file holds no function definition",
                help="a PSP needs at least one function, e.g. `bool Safe(double x) { return x > 0; }`")


def unterminated_comment(span: Span) -> Diagnostic:
    """The error for a block comment that is never closed."""
    return _err("P003", span, "unterminated block comment", help="close the comment with `*/`")


# --- hardening: parse ---

def source_too_large(file: str, limit: int) -> Diagnostic:
    """The error for a program file over the byte limit."""
    return Diagnostic("P004", "error", Span(1, 1, 1, 1, 0, 0, True),
                      f"the file is larger than the limit of {limit:,} bytes for a program", (),
                      "a PSP is a short program: keep data in a parameter file (--params) instead", file)


def source_too_long(span: Span, limit: int) -> Diagnostic:
    """The error for a program text over the character limit."""
    return _err("P004", span, f"the program text is longer than the limit of {limit:,} characters",
                help="a PSP is a short program: keep data in a parameter file (--params) instead")


def too_many_tokens(span: Span, limit: int) -> Diagnostic:
    """The error for a program with more tokens than the limit."""
    return _err("P005", span, f"the program has more than {limit:,} tokens (the limit); this is the first one over it",
                help="split the computation into functions, or use loops instead of repeated statements")


def nesting_too_deep(span: Span, limit: int) -> Diagnostic:
    """The parser's error for brackets, braces and prefix operators nested past the limit."""
    return _err("P006", span, f"nesting is deeper than the limit of {limit} levels "
                "(parentheses, brackets, braces and prefix operators count)",
                help="give inner parts names: compute them in separate statements or functions")


def expression_too_deep(span: Span, limit: int) -> Diagnostic:
    """The parser's error for a construct nested past the limit."""
    return _err("P007", span, f"this construct is nested more than {limit} levels deep (the limit)",
                help="split the expression into several statements with intermediate variables, "
                "and use braces and functions to keep loops shallow")


def int_literal_too_large(span: Span, text: str, limit: int) -> Diagnostic:
    """The error for an integer literal that does not fit in 64 bits."""
    return _err("P008", span, f"the integer {text} does not fit in a 64-bit int (largest is {limit})",
                help="use a smaller value, or write it as a double, e.g. `1e20`")


def float_literal_overflow(span: Span, text: str) -> Diagnostic:
    """The error for a number literal too large for a double."""
    return _err("P009", span, f"the number {text} is too large for a double (it would be infinite)",
                help="doubles reach about 1.8e308; use a smaller value")


# --- syntax ------------------------------------------------------------------------------

def reserved_keyword(span: Span, word: str) -> Diagnostic:
    """The error for a C keyword PSPs leave out (if, while, ...), with what to write instead."""
    return _err("P101", span, f"'{word}' is not allowed in a PSP", help=RESERVED_ADVICE.get(word))


def missing_semicolon(span: Span, after: str) -> Diagnostic:
    """The error for a statement not ended by ';'."""
    return _err("P102", span, f"expected ';' after '{after}'", help="end the statement with ';'")


def unexpected_character(span: Span, ch: str) -> Diagnostic:
    """The error for a character that starts no token."""
    return _err("P103", span, f"unexpected character {ch!r}")


def unexpected_token(span: Span, found: str, expected: Sequence[str]) -> Diagnostic:
    """The error for a token the grammar does not allow here, with what it expected."""
    if expected:
        exp = ", ".join(expected[:-1]) + (" or " if len(expected) > 1 else "") + expected[-1]
        return _err("P104", span, f"unexpected {found}; expected {exp}")
    return _err("P104", span, f"unexpected {found}")


def unclosed_brace(span: Span) -> Diagnostic:
    """The error for a '{' that is never closed."""
    return _err("P105", span, "this '{' is never closed", help="add the matching '}'")


def unmatched_close(span: Span) -> Diagnostic:
    """The error for a '}' with no '{' to close."""
    return _err("P106", span, "unmatched '}'", help="remove it, or add the '{' it closes")


def unexpected_eof(span: Span, expected: Sequence[str]) -> Diagnostic:
    """The error for a file that ends in the middle of a construct."""
    exp = ", ".join(expected) if expected else "more input"
    return _err("P107", span, f"unexpected end of file; expected {exp}")


def bad_assign_op(span: Span, op: str) -> Diagnostic:
    """The error for an assignment operator that cannot be used here."""
    return _err("P108", span, f"'{op}' cannot be used here", help="write `=` (or `~` for a draw)")


def conditional_operator(span: Span) -> Diagnostic:
    """The error for the '?:' operator, which PSPs leave out."""
    return _err("P109", span, "the conditional operator '?:' is not part of PSP",
                help="combine the cases with logic, e.g. `(c && a) || (!c && b)`")


# --- names and functions -----------------------------------------------------------------

def undefined_name(span: Span, name: str, candidates: Iterable[str]) -> Diagnostic:
    """The error for a name that is used but never declared."""
    return _err("S201", span, f"undefined name '{name}'", help=did_you_mean(name, candidates))


def undefined_function(span: Span, name: str, candidates: Iterable[str]) -> Diagnostic:
    """The error for a call of an unknown function or of a non-exponential-family distribution."""
    if name in NOT_SUPPORTED:
        return _err("S202", span, f"'{name}' is not an exponential-family distribution",
                    notes=[NOT_SUPPORTED[name]],
                    help="PSPs allow only exponential families: " + ", ".join(FAMILIES))
    return _err("S203", span, f"undefined function '{name}'", help=did_you_mean(name, candidates))


def redeclared(span: Span, name: str, first: Span) -> Diagnostic:
    """The error for a name declared twice in one scope."""
    return _err("S204", span, f"'{name}' is already declared in this scope",
                notes=[f"first declared at line {first.line}"], help="assign with `name = ...;` or pick another name")


def duplicate_function(span: Span, name: str, first: Span) -> Diagnostic:
    """The error for two functions with the same name."""
    return _err("S205", span, f"function '{name}' is defined twice", notes=[f"first defined at line {first.line}"])


def recursion(span: Span, cycle: Sequence[str]) -> Diagnostic:
    """The error for a cycle of calls, which could never be inlined."""
    return _err("S206", span, "recursive call: " + " -> ".join(cycle),
                notes=["calls are inlined when the program is unrolled, so recursion never ends"],
                help="rewrite the recursion as a bounded for loop")


def entry_not_found(span: Span, name: str, candidates: Iterable[str]) -> Diagnostic:
    """The error for an entry-point name that names no function."""
    return _err("S207", span, f"no function named '{name}' to use as the entry point", help=did_you_mean(name, candidates))


def entry_not_bool(span: Span, name: str, ty: str) -> Diagnostic:
    """The error for an entry function that does not return bool."""
    return _err("S208", span, f"the entry function '{name}' returns {ty}, not bool",
                help="a PSP answers Pr(program returns True): return a bool, e.g. `return dist > 0.5;`")


def missing_return(span: Span, name: str) -> Diagnostic:
    """The error for a function without a return statement."""
    return _err("S209", span, f"function '{name}' has no return statement",
                help="end the function with `return expr;`")


def return_not_last(span: Span) -> Diagnostic:
    """The error for a return that is not the last statement of its function."""
    return _err("S210", span, "a return must be the last statement of its function",
                notes=["PSPs have exactly one return per function, at the end"])


def wrong_arg_count(span: Span, name: str, expected: str, got: int) -> Diagnostic:
    """The error for a call with the wrong number of arguments."""
    return _err("S211", span, f"'{name}' takes {expected}, but {got} {'was' if got == 1 else 'were'} given")


def not_callable(span: Span, name: str) -> Diagnostic:
    """The error for calling a variable as if it were a function."""
    return _err("S212", span, f"'{name}' is a variable, not a function")


def function_as_value(span: Span, name: str) -> Diagnostic:
    """The error for using a function's name as a value."""
    return _err("S213", span, f"'{name}' is a function; call it with arguments")


def duplicate_param(span: Span, name: str) -> Diagnostic:
    """The error for two parameters of one function with the same name."""
    return _err("S214", span, f"parameter '{name}' is declared twice")


# --- types -------------------------------------------------------------------------------

def type_mismatch(span: Span, what: str, expected: str, got: str, help: str | None = None) -> Diagnostic:
    """The error for a value of the wrong type."""
    return _err("T301", span, f"{what}: expected {expected}, found {got}", help=help)


def operand_type(span: Span, op: str, got: str, expected: str) -> Diagnostic:
    """The error for an operator applied to an operand of the wrong type."""
    return _err("T302", span, f"operator '{op}' needs {expected}, found {got}")


def not_an_array(span: Span, name: str, ty: str) -> Diagnostic:
    """The error for indexing a value that is not an array."""
    return _err("T303", span, f"'{name}' is {ty}, not an array, so it cannot be indexed")


def index_count(span: Span, rank: int, got: int) -> Diagnostic:
    """The error for indexing an array with the wrong number of indices."""
    return _err("T304", span, f"this array has rank {rank} but {got} {'index was' if got == 1 else 'indices were'} given")


def array_as_scalar(span: Span, what: str, ty: str) -> Diagnostic:
    """The error for using a whole array where a scalar is needed."""
    return _err("T305", span, f"{what} is the array {ty}; index it to get an element")


def bad_dimension(span: Span, d: int, rank: int) -> Diagnostic:
    """The error for `GetLength(d)` with a dimension the array does not have."""
    return _err("T306", span, f"dimension {d} does not exist: the array has rank {rank}",
                help=f"use a dimension from 0 to {rank - 1}")


# --- determinism, loops and indices ------------------------------------------------------

def random_compile_time(span: Span, what: str, draw: str, draw_span: Span) -> Diagnostic:
    """The error for a loop bound, index or size that depends on a random draw."""
    return _err("D401", span, f"{what} depends on the draw '{draw}' (line {draw_span.line})",
                notes=["loop bounds, array indices and sizes are fixed when the program is unrolled, "
                       "so they cannot depend on random values"],
                help="compute the bound from constants, int parameters or array lengths; "
                     "to test a random value, compare it instead, e.g. `ok = ok && (v < limit);`")


def runtime_compile_time(span: Span, what: str, param: str) -> Diagnostic:
    """The error for a loop bound, index or size that depends on a non-int parameter."""
    return _err("D402", span, f"{what} must be known at compile time, but it depends on the parameter '{param}'",
                notes=["only int parameters, constants and array lengths are fixed when the program is unrolled"],
                help="declare the parameter as int, or use `len(x)` / `x.GetLength(d)`")


def not_integer(span: Span, what: str, ty: str) -> Diagnostic:
    """The error for a loop bound, index or size that is not an int."""
    return _err("D403", span, f"{what} must be an int, found {ty}")


def index_out_of_bounds(span: Span, index: int, length: int, dim: int, loop: str) -> Diagnostic:
    """The error for a constant index outside its array dimension."""
    where = f" ({loop})" if loop else ""
    return _err("D404", span, f"index {index} is out of bounds for dimension {dim} of length {length}{where}",
                help=f"valid indices are 0 to {length - 1}" if length > 0 else "the array is empty")


def assign_loop_var(span: Span, name: str) -> Diagnostic:
    """The error for assigning to a loop variable inside its loop."""
    return _err("D405", span, f"cannot assign to the loop variable '{name}' inside its loop",
                notes=["the loop is unrolled with a fixed number of iterations"],
                help="use another variable")


def unroll_limit(span: Span, limit: int, where: str) -> Diagnostic:
    """The error for a program that unrolls to more operations than --max-unroll."""
    return _err("D406", span, f"unrolling exceeds the limit of {limit:,} operations{where}",
                help="shorten the loop or the inputs, or raise the limit with --max-unroll")


def loop_condition(span: Span, var: str) -> Diagnostic:
    """The error for a loop condition that does not compare the loop variable with a bound."""
    return _err("D407", span, f"the loop condition must compare the loop variable '{var}' with a bound",
                help=f"write `{var} < N`, `{var} <= N`, `{var} > N` or `{var} >= N`")


def zero_step(span: Span) -> Diagnostic:
    """The error for a loop whose step is 0."""
    return _err("D408", span, "the loop step is 0, so the loop never ends", help="step by a non-zero amount")


def step_direction(span: Span, var: str) -> Diagnostic:
    """The error for a loop whose step moves away from its bound."""
    return _err("D409", span, f"the loop step moves '{var}' away from its bound, so the loop never ends",
                help="use `++` / `+=` with `<` or `<=`, and `--` / `-=` with `>` or `>=`")


def division_by_zero(span: Span) -> Diagnostic:
    """The error for a constant integer division by zero."""
    return _err("D410", span, "integer division by zero")


# --- hardening: elab ---

INT64_TEXT = "-9223372036854775808 to 9223372036854775807"


def _int_text(n: int, comma: bool = False) -> str:
    """An int for a message; a huge one (from --shape or a parameter file) is summarised."""
    if abs(n) >= 10**30:
        return f"{'-' if n < 0 else ''}more than 10^30"
    return f"{n:,}" if comma else str(n)


def int_overflow(span: Span, text: str, loop: str) -> Diagnostic:
    """The error for constant int arithmetic that overflows 64 bits."""
    where = f" ({loop})" if loop else ""
    return _err("D431", span, f"integer overflow: {text} does not fit in a 64-bit int{where}",
                notes=[f"ints are 64-bit, from {INT64_TEXT}; as in C, overflowing one is an error"],
                help="use double for values this large")


def int_constant_too_large(span: Span) -> Diagnostic:
    """The elaborator's error for an integer constant that does not fit in 64 bits."""
    return _err("D432", span, "this integer does not fit in a 64-bit int",
                notes=[f"ints are 64-bit, from {INT64_TEXT}"],
                help="write it as a double, e.g. `1e19`, if a real number is meant")


def double_literal_too_large(span: Span) -> Diagnostic:
    """The elaborator's error for a number constant that overflows a double."""
    return _err("D433", span, "this number overflows a double (the largest is about 1.8e308)")


def double_overflow(span: Span, text: str, loop: str) -> Diagnostic:
    """The error for constant double arithmetic whose result is infinite."""
    where = f" ({loop})" if loop else ""
    return _err("D434", span, f"{text} overflows a double (the largest is about 1.8e308){where}",
                notes=["constant arithmetic is done at compile time, and an infinite value is never silently used"])


def double_domain(span: Span, problem: str, text: str, loop: str) -> Diagnostic:
    """The error for constant double arithmetic whose result is infinite or NaN (e.g. log(0))."""
    where = f" ({loop})" if loop else ""
    return _err("D435", span, f"{problem}: {text}{where}",
                notes=["constant arithmetic is done at compile time; its result would be "
                       "infinite or not a number (NaN)"])


def statement_too_deep(span: Span) -> Diagnostic:
    """The error for a statement nested too deeply to elaborate."""
    return _err("D436", span, "this statement nests too deeply to elaborate",
                help="split it into several statements with intermediate variables, "
                     "or flatten the nested calls")


def builtin_redefined(span: Span, name: str, kind: str) -> Diagnostic:
    """The error for a function named like a built-in function or distribution."""
    return _err("S231", span, f"'{name}' is a built-in {kind}; a function cannot be named '{name}'",
                help=f"rename the function, e.g. `my_{name}`")


def param_too_large(span: Span, name: str, size: int, total: int, limit: int) -> Diagnostic:
    """The error for parameters with more elements than the unroll limit."""
    together = "" if total == size else f", which brings the parameters to {_int_text(total, True)} elements"
    return _err("I631", span, f"parameter '{name}' has {_int_text(size, True)} elements{together}, more than "
                f"the limit of {limit:,}",
                notes=["the limit on unrolled operations also bounds the elements of the parameters"],
                help="use smaller inputs, or raise the limit with --max-unroll")


def int_param_range(span: Span, name: str, value: int, file: str | None = None) -> Diagnostic:
    """The error for an int parameter value that does not fit in 64 bits."""
    loc = f" (in {file})" if file else ""
    return _err("I632", span, f"parameter '{name}'{loc}: the value {_int_text(value)} does not fit in a 64-bit int",
                notes=[f"ints are 64-bit, from {INT64_TEXT}"])


def dist_arg_too_large(span: Span, name: str, what: str, value: object, limit: str, why: str) -> Diagnostic:
    """The error for a constant distribution argument above what the sampler handles (e.g. a huge Poisson rate)."""
    return _err("R531", span, f"{name}: {what} {value} is too large (at most {limit}: {why})")


def bad_array_size(span: Span, n: int) -> Diagnostic:
    """The error for an array declared with a size that is not positive."""
    return _err("D411", span, f"array size must be positive, found {n}")


# --- distributions -----------------------------------------------------------------------

def dist_not_here(span: Span, name: str) -> Diagnostic:
    """The error for a distribution call that is not the right-hand side of an assignment."""
    return _err("R501", span, f"the distribution call '{name}(...)' can only be the right-hand side of an assignment",
                notes=["each draw must be named so that it is one node of the graphical model"],
                help=f"assign it first: `v = {name}(...);` then use `v`")


def tilde_needs_dist(span: Span) -> Diagnostic:
    """The error for '~' with something other than a distribution call on its right."""
    return _err("R502", span, "'~' needs a distribution call on its right", help="use '=' for a plain assignment")


def dist_arg(span: Span, name: str, message: str) -> Diagnostic:
    """The error for a constant distribution argument that breaks its rule (e.g. a negative variance)."""
    return _err("R503", span, f"{name}: {message}")


def dist_signature(span: Span, name: str, message: str) -> Diagnostic:
    """The error for distribution arguments of the wrong shape or type (e.g. a vector Gaussian's covariance)."""
    return _err("R504", span, f"{name}: {message}")


# --- shapes and parameters ---------------------------------------------------------------

def unknown_shape(span: Span, name: str) -> Diagnostic:
    """The error for an array parameter whose size was given neither by --params nor --shape."""
    return _err("I601", span, f"the size of parameter '{name}' is not known",
                help=f"pass --params FILE, or --shape {name}=N (e.g. --shape {name}=300,2 for a rank-2 array)")


# --- hardening: sampler ---

def sampling_argument(name: str, value: object, expected: str) -> Diagnostic:
    """The error for a sample count or confidence of the wrong kind or range."""
    return Diagnostic("I650", "error", Span(1, 1, 1, 1, 0, 0, True),
                      f"the sampling check's {name} must be {expected}, found {value!r}", (), None, "pspc")


def too_many_samples(samples: int, limit: int) -> Diagnostic:
    """The error for a sample count above the sampler's limit."""
    return Diagnostic("I651", "error", Span(1, 1, 1, 1, 0, 0, True),
                      f"{samples:,} samples is above the sampler's limit of {limit:,}", (),
                      f"use --samples {limit} or fewer (the sampling interval narrows only as 1/sqrt(samples))", "pspc")


def invalid_draws_note(count: int, samples: int, dist: str, what: str, line: int, context: str) -> str:
    """A sampling note: some runs drew from a distribution with invalid parameters (their result is undefined)."""
    where = f"line {line}" + (f" ({context})" if context else "")
    return (f"{count:,} of {samples:,} samples drew from {dist} with {what} at {where}; such a run has no "
            f"defined result, so the sampling interval counts it as either outcome")


def shape_mismatch(span: Span, name: str, declared: Sequence[int | None], given: Sequence[int]) -> Diagnostic:
    """The error for a parameter value whose shape differs from the declared one."""
    dec = "[" + ", ".join("?" if d is None else str(d) for d in declared) + "]"
    giv = "[" + ", ".join(str(d) for d in given) + "]"
    return _err("I602", span, f"parameter '{name}' is declared with shape {dec} but the input has shape {giv}")


def param_error(span: Span, name: str, message: str, file: str | None = None) -> Diagnostic:
    """The error for a bad parameter value, naming the parameter (and its file)."""
    loc = f" (in {file})" if file else ""
    return _err("I603", span, f"parameter '{name}'{loc}: {message}")


def input_error(file: str, message: str) -> Diagnostic:
    """The error for an unusable input file, with a given message."""
    return Diagnostic("I604", "error", Span(1, 1, 1, 1, 0, 0, True), message, (), None, file)


# --- hardening: cli ---

def output_error(file: str, reason: str, help: str | None = None) -> Diagnostic:
    """The error for an output file that cannot be written."""
    return Diagnostic("C701", "error", Span(1, 1, 1, 1, 0, 0, True), f"cannot write the output: {reason}", (),
                      help, file)


def output_is_input(file: str, input_file: str) -> Diagnostic:
    """The error for an output path that would overwrite the input."""
    return Diagnostic("C702", "error", Span(1, 1, 1, 1, 0, 0, True),
                      f"the output would overwrite the input '{input_file}'", (),
                      "write the output to another file with -o", file)


def graph_not_finite(span: Span, value: float) -> Diagnostic:
    """The error for a constant a JSON factor graph cannot hold (infinite or NaN)."""
    return _err("C703", span, f"this constant is {value!r}, which a compiled graph (JSON) cannot hold",
                notes=["JSON has no infinities or NaN"],
                help="use a finite number, e.g. 1e300 instead of a literal that overflows a double")


def out_of_memory(file: str) -> Diagnostic:
    """The error for running out of memory on an input."""
    return Diagnostic("C704", "error", Span(1, 1, 1, 1, 0, 0, True), "ran out of memory", (),
                      "the input is too large for this machine; shorten it, or lower --max-unroll or --samples", file)


def nests_too_deeply(file: str) -> Diagnostic:
    """The error for a program that nests too deeply to process at all."""
    return Diagnostic("C705", "error", Span(1, 1, 1, 1, 0, 0, True), "the program nests too deeply to process", (),
                      "split deeply nested expressions into several statements", file)


def fmt_not_regular(file: str) -> Diagnostic:
    """The error for `pspc fmt` in place on something that is not a regular file."""
    return Diagnostic("C706", "error", Span(1, 1, 1, 1, 0, 0, True),
                      "not a regular file, so it cannot be reformatted in place", (),
                      "run `pspc fmt` on the .psp file itself", file)


def option_not_finite(value: float) -> str:
    """The message for a command-line number that is NaN or infinite."""
    return f"{value!r} is not a number; give a finite value"


def json_not_finite(fields: Sequence[str]) -> str:
    """The note listing result fields that are not finite and are shown as null."""
    shown = ", ".join(fields[:5]) + (f" and {len(fields) - 5} more" if len(fields) > 5 else "")
    return f"not a finite number, shown as null (JSON has no NaN or infinity): {shown}"


def interrupted() -> str:
    """The message printed when pspc is interrupted (Ctrl-C)."""
    return "pspc: interrupted"


def unknown_param(span: Span, name: str, file: str | None, candidates: Iterable[str]) -> Diagnostic:
    """The error for a given parameter the entry function does not have."""
    loc = f" in {file}" if file else ""
    return Diagnostic("I605", "error", span, f"unknown parameter '{name}'{loc}: the entry function has no such parameter",
                      (), did_you_mean(name, candidates))


def invalid_dist_value(span: Span, message: str, where: str) -> Diagnostic:
    """The error for parameter values that make a draw's argument invalid, saying where it came from."""
    return _err("I606", span, f"{message}{where}")


def shape_of_scalar(span: Span, name: str, base: str) -> Diagnostic:
    """The error for --shape given for a bool or double scalar parameter."""
    return param_error(span, name, f"it is a {base}, so --shape cannot set it: --shape gives array sizes "
                       "and int values")


def draw_origin(param: str | None, context: str) -> str:
    """Where an invalid draw argument came from: ` (from parameter 'm', i = 3)`, or nothing."""
    parts = ([f"from parameter '{param}'"] if param else []) + ([context] if context else [])
    return f" ({', '.join(parts)})" if parts else ""


def in_candidate(k: int) -> str:
    """The note that names a batch candidate (query_batch)."""
    return f"in candidate {k} of the batch"


# --- hardening: api ---

def params_too_large(file: str, limit: int) -> Diagnostic:
    """The error for a parameter file over the size limit."""
    return input_error(file, f"the parameter file is larger than the limit of {limit // 2**20} MiB; "
                             "a parameter file holds one JSON object of numbers and arrays")


def params_duplicate_key(key: str) -> str:
    """The message for a key given twice in a parameter file."""
    return f"the key '{key}' appears twice; each parameter must be given once"


def params_too_deep(what: str, limit: int) -> str:
    """The message for a parameter value nested deeper than the largest array rank."""
    return f"{what} nests more than {limit} levels deep; parameters are scalars or arrays of rank at most {limit}"


def params_number_range(literal: str) -> str:
    """The message for a number in a parameter file that is out of range."""
    return (f"the number {literal} is out of range (integers must be below 2**63 in magnitude and "
            "numbers finite doubles)")


def param_value_at(file: str, line: int, col: int) -> str:
    """Where a parameter value is in its file, as `(value at file:line:col)`."""
    return f"(value at {file}:{line}:{col})"


def bad_query_argument(name: str, expected: str, got: object) -> str:
    """The message for an API argument of the wrong type or value, showing it shortened."""
    text = repr(got)
    if len(text) > 60:
        text = text[:40] + " ... " + text[-10:]
    return f"{name} must be {expected}, got {text} ({type(got).__name__})"


def nonfinite_dist_arg(what: str, value: float) -> str:
    """The message for a distribution argument computed as NaN or infinite from the parameters."""
    why = "e.g. log or sqrt of a negative number, or 0/0" if value != value else "an overflow or a division by zero"
    return f"{what} is {value:g}, computed from the parameter values ({why})"


def sampling_disagreement(confidence: float) -> str:
    """The note that the certified interval and the sampling interval disagree: a bug in pspc."""
    return (f"BUG: the certified interval lies outside the sampling interval at confidence 1 - {1 - confidence:.0e}; "
            "a correct bound is outside it with probability at most that, so this is almost certainly a bug "
            "in pspc's bounds: please report this program and its parameters")


def graph_error(file: str, node: int | None, message: str) -> Diagnostic:
    """The error for a factor graph file that is not valid, naming the node when known."""
    where = f"node {node}: " if node is not None else ""
    return input_error(file, f"not a valid pspc factor graph: {where}{message}")


def graph_entry_mismatch(file: str, entry: str, asked: str) -> Diagnostic:
    """The error for a factor graph compiled for a different entry than --entry asks for."""
    return input_error(file, f"the graph was compiled for the entry '{entry}', not '{asked}'; "
                             f"drop --entry, or recompile with --entry {asked}")


def graph_too_large(file: str, count: int, limit: int) -> Diagnostic:
    """The error for a factor graph file with more nodes than the limit."""
    return Diagnostic("I604", "error", Span(1, 1, 1, 1, 0, 0, True),
                      f"the graph has {count:,} nodes, more than the limit of {limit:,}", (),
                      "recompile the program with smaller inputs, or raise the limit with --max-unroll", file)


# --- internal ----------------------------------------------------------------------------

def internal(message: str) -> Diagnostic:
    """The error for a bug in pspc (exit status 3)."""
    return Diagnostic("X900", "error", Span(1, 1, 1, 1, 0, 0, True), f"internal compiler error: {message}",
                      ("this is a bug in pspc, not in your program; please report it with the input",), None, "pspc")


# --- hardening: lsp ---

def lsp_transport_unsupported(flag: str) -> str:
    """The message for a language server transport other than stdio."""
    return (f"pspc lsp speaks the language server protocol over stdio only; {flag} is not supported. "
            "Configure the editor's client with the stdio transport (the default; --stdio is accepted)")


def lsp_stream_error(what: str) -> str:
    """The message for a broken protocol stream, after which the server closes the connection."""
    return (f"pspc lsp: {what}; the message stream cannot be resynchronised, so the server is closing the "
            "connection (the editor can restart it)")


def lsp_message_too_large(length: str, limit: int) -> str:
    """The message for a protocol message whose Content-Length is over the limit."""
    return lsp_stream_error(f"a message declares Content-Length {length[:24]} bytes, over the limit of "
                            f"{limit // 2**20} MiB")


def lsp_document_too_large(n: int, limit: int) -> Diagnostic:
    """The warning for a document too large to check while editing."""
    return Diagnostic("L701", "warning", Span(1, 1, 1, 1, 0, 0, True),
                      f"this document is too large to check while editing ({n} characters, over {limit})",
                      (), "run `pspc check` on the file from a terminal")


def lsp_lens_skipped(nodes: int, limit: int) -> str:
    """The lens text when the program unrolls to too many nodes for a live query."""
    return (f"pspc: Pr(safe) not computed live: the program unrolls to {nodes} nodes (over {limit}); "
            "run `pspc query` on it")


def lsp_worker_failed(what: str) -> str:
    """The lens text when the live query's worker failed."""
    return f"pspc: Pr(safe) not computed live: the query worker {what}; run `pspc query` on it"


def lsp_lens_timeout(budget: float) -> str:
    """The lens text when the live query ran over its time budget."""
    return (f"pspc: Pr(safe) not computed live: over the {budget:g} s budget; run `pspc query` on it "
            "(saving the file retries)")
