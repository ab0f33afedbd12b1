"""Diagnostics as data: every user-facing error message is worded here, and rendered here.

Stages build diagnostics with the named functions below and collect them; the
driver raises ``CompileError`` with the list; ``render`` turns one into the
terminal form ``file:line:col: error: message`` with the source line and a caret.
"""

from __future__ import annotations

import difflib
import math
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
    message = _clip(d.message, MAX_MESSAGE_CHARS)
    if d.file is not None or source is None:
        out = [f"{name}: {d.severity}: {message}\n"]
    else:
        out = [f"{name}:{d.span.line}:{d.span.col}: {d.severity}: {message}\n"]
        text = source.line_text(d.span.line)
        if text or d.span.line <= source.line_count:
            gutter = str(d.span.line)
            pad = " " * len(gutter)
            width = (d.span.end_col - d.span.col) if d.span.end_line == d.span.line else len(text) - d.span.col + 1
            width = max(1, width)
            start = d.span.col - 1
            expanded = text.replace("\t", " ")
            if len(expanded) > MAX_SOURCE_LINE_CHARS:  # a window around the caret, not megabytes of one line
                lo = max(0, start - MAX_SOURCE_LINE_CHARS // 2)
                hi = lo + MAX_SOURCE_LINE_CHARS
                shown = ("..." if lo else "") + expanded[lo:hi] + ("..." if hi < len(expanded) else "")
                start = start - lo + (3 if lo else 0)
                width = min(width, hi - (d.span.col - 1))
                expanded = shown
            caret = " " * start + "^" * max(1, width)
            out.append(f" {gutter} | {expanded}\n {pad} | {caret}\n")
    for note in d.notes:
        out.append(f"  note: {note}\n")
    if d.help:
        out.append(f"  help: {d.help}\n")
    return "".join(out)


MAX_MESSAGE_CHARS = 2000  # a message quoting a huge literal is cut (with "...") in the terminal form
MAX_SOURCE_LINE_CHARS = 160  # a longer source line is shown as a window around the caret


def _clip(text: str, limit: int) -> str:
    return text if len(text) <= limit else text[:limit - 3] + "..."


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


# --- input files -------------------------------------------------------------------------

def file_unreadable(file: str, reason: str) -> Diagnostic:
    """The error for an input file the operating system cannot read."""
    return input_error(file, f"cannot read the file: {reason}")


def file_not_utf8() -> str:
    """The reason given for an input file whose bytes are not valid UTF-8."""
    return "the file is not valid UTF-8"


def elaboration_empty() -> Diagnostic:
    """The internal error when elaboration returned no program and no diagnostic."""
    return internal("elaboration produced no program")


# --- shape options -----------------------------------------------------------------------

def shape_option_form(text: str) -> str:
    """The message for a --shape option that is not NAME=N[,M]."""
    return f"--shape expects NAME=N[,M], e.g. x=300,2; got {text!r}"


def shape_option_not_whole(text: str, number: str | None) -> str:
    """The message for a --shape size that is not whole digits (naming it when it looks like a number)."""
    hint = f" ({number!r} is not a whole number written in digits)" if number is not None else ""
    return f"--shape expects whole numbers after '=', e.g. x=300,2; got {text!r}{hint}"


def shape_option_range(digits: str) -> str:
    """The message for a --shape number outside the 64-bit int range."""
    return f"--shape value {digits[:30]}{'...' if len(digits) > 30 else ''} does not fit in a 64-bit int"


def shape_option_negative(text: str) -> str:
    """The message for a --shape option with a negative array size."""
    return f"--shape sizes cannot be negative; got {text!r}"


# --- parameter files ---------------------------------------------------------------------

def params_invalid_json(detail: str) -> str:
    """The message for a parameter file that is not valid JSON, with the parser's detail."""
    return f"invalid JSON: {detail}"


def params_empty() -> str:
    """The message for an empty parameter file."""
    return params_invalid_json("the file is empty; expected a JSON object mapping parameter names to values")


def params_not_object() -> str:
    """The message for a parameter file holding JSON other than an object."""
    return "expected a JSON object mapping parameter names to values"


def params_expect_key() -> str:
    """The message for a parameter object member that does not start with a quoted key."""
    return params_invalid_json("Expecting property name enclosed in double quotes")


def params_expect_colon() -> str:
    """The message for a parameter object key not followed by ':'."""
    return params_invalid_json("Expecting ':' delimiter")


def params_expect_comma() -> str:
    """The message for a parameter object member not followed by ',' or '}'."""
    return params_invalid_json("Expecting ',' delimiter")


def params_not_closed() -> str:
    """The message for a parameter object that ends before its '}'."""
    return params_invalid_json("the object is not closed; expected '}'")


def params_extra_data() -> str:
    """The message for text after the parameter object."""
    return params_invalid_json("Extra data after the object")


def params_value_of(key: str) -> str:
    """How a parameter file's value is named in a message about it."""
    return f"the value of '{key}'"


def params_constant(name: str) -> str:
    """The message for NaN or Infinity written in a parameter file."""
    return f"{name} is not a number a parameter can take (NaN and infinities are rejected)"


# --- parameter values --------------------------------------------------------------------

def param_missing() -> str:
    """The problem of a declared parameter the values do not give."""
    return "missing from the parameters"


def param_not_json_int(kind: str) -> str:
    """The problem of an int parameter given something other than an integer."""
    return f"expected a JSON integer, found {kind}"


def param_ragged_rows() -> str:
    """The problem of an array parameter given nested lists of different lengths (front end)."""
    return "the nested lists are ragged (rows of different lengths)"


def param_ragged() -> str:
    """The problem of an array parameter given nested lists of different lengths (binding)."""
    return "the nested lists are ragged"


def param_not_array(kind: str) -> str:
    """The problem of an array parameter given a scalar or another non-array."""
    return f"expected an array, found {kind}"


def param_rank(rank: int, found: int) -> str:
    """The problem of an array parameter given an array of another rank."""
    return f"expected an array of rank {rank}, found rank {found}"


def param_shape(shape: Sequence[int], found: Sequence[int], compiled: bool = False) -> str:
    """The problem of an array parameter given an array of another shape than compiled."""
    return f"expected shape {list(shape)}{' (the compiled shape)' if compiled else ''}, found {list(found)}"


def param_values_kind(base: str, kind: object) -> str:
    """The problem of a parameter whose elements are not of its declared type."""
    want = "true or false values" if base == "bool" else ("integers" if base == "int" else "numbers")
    return f"expected {want}, found {kind}"


def param_not_bools() -> str:
    """The problem of a bool parameter with an element that is not true or false."""
    return "expected true or false values"


def param_not_scalar(base: str) -> str:
    """The problem of a scalar parameter given an array."""
    return f"expected a single {base}, found an array"


def param_unreadable() -> str:
    """The problem of a parameter value numpy cannot turn into an array."""
    return "could not be read as an array"


def param_int_too_large(bits: int) -> str:
    """The problem of a parameter element too large for a 64-bit integer."""
    return f"integers must be below 2**63 in magnitude, found one of {bits} bits"


def param_not_finite(value: object) -> str:
    """The problem of a parameter element that is NaN or infinite."""
    return f"values must be finite, found {value}"


def param_compiled_value(name: str, value: int, found: int) -> str:
    """The problem of an int parameter whose value differs from the one the program was compiled for."""
    return f"the program was compiled for {name} = {value}, found {found}"


def batch_not_stackable() -> Diagnostic:
    """The error when a batch of candidates cannot be stacked yet no single candidate is wrong."""
    return input_error("<batch>", "the candidates could not be stacked into arrays")


# --- query arguments ---------------------------------------------------------------------

def expect_budget() -> str:
    """What a time budget must be."""
    return "a number of seconds greater than 0"


def expect_one_of(choices: tuple[str, ...]) -> str:
    """What a choice argument must be."""
    return "one of " + ", ".join(repr(c) for c in choices)


def expect_probability() -> str:
    """What a threshold must be."""
    return "a number between 0 and 1"


def expect_open_probability() -> str:
    """What a confidence level must be."""
    return "a number strictly between 0 and 1"


def expect_sample_count(limit: int) -> str:
    """What a sample count must be."""
    return f"a whole number from 0 to {limit:,}"


def expect_seed() -> str:
    """What a seed must be (its type)."""
    return "a whole number or None"


def expect_nonnegative_seed() -> str:
    """What a seed must be (its value)."""
    return "a non-negative whole number or None"


def expect_params_dict() -> str:
    """What a parameter object passed to the API must be."""
    return "a dict mapping parameter names to values"


def expect_param_names() -> str:
    """What the keys of a parameter object must be."""
    return "parameter names (strings)"


def keys_of(what: str) -> str:
    """How the keys of an API argument are named in a message about them."""
    return f"the keys of {what}"


def expect_params_list() -> str:
    """What a batch of candidates passed to the API must be."""
    return "a list of parameter dicts"


# --- sampling ----------------------------------------------------------------------------

def mvn_problem(slot: int) -> str:
    """What went wrong with a vector Gaussian's argument (0: the mean, 1: the covariance)."""
    return ("a mean that is NaN or infinite",
            "a covariance that is not finite, symmetric and positive semidefinite")[slot]


# --- command line ------------------------------------------------------------------------

def sampling_disagreement_bug() -> str:
    """The line printed to stderr when the certified bound and the sampling interval disagree."""
    return "pspc: BUG: the certified bound and the sampling interval disagree; please report it\n"


def output_dir_missing(file: str, parent: str) -> Diagnostic:
    """The error for an output file in a directory that does not exist."""
    return output_error(file, f"the directory '{parent}' does not exist", "create it first, or write somewhere else")


# --- language server ---------------------------------------------------------------------

def lsp_nests_too_deeply() -> Diagnostic:
    """The internal error when a document nests too deeply to process while editing."""
    return internal("the program nests too deeply to process")


def lsp_worker_stopped() -> str:
    """The lens text when the live query's worker stopped without answering."""
    return lsp_worker_failed("stopped (out of memory?)")


def lsp_header_too_long(limit: int) -> str:
    """The stream error for a header line over the limit."""
    return lsp_stream_error(f"a header line is longer than {limit} bytes")


def lsp_no_content_length() -> str:
    """The stream error for a message without a Content-Length header."""
    return lsp_stream_error("a message has no Content-Length header")


def lsp_too_many_headers(limit: int) -> str:
    """The stream error for a message with too many header lines."""
    return lsp_stream_error(f"a message has more than {limit} header lines")


def lsp_malformed_header(line: bytes) -> str:
    """The stream error for a header line without a ':'."""
    return lsp_stream_error(f"a malformed header line {line[:60]!r}")


def lsp_bad_content_length(value: bytes) -> str:
    """The stream error for a Content-Length that is not a whole number."""
    return lsp_stream_error(f"Content-Length is not a whole number: {value[:40]!r}")


def rpc_parse_error() -> str:
    """The JSON-RPC error text for a message body that is not JSON."""
    return "Parse error: the message body is not valid JSON"


def rpc_not_object() -> str:
    """The JSON-RPC error text for a message that is not a JSON object."""
    return "Invalid Request: a message must be a JSON object"


def rpc_bad_envelope() -> str:
    """The JSON-RPC error text for a message with a wrong jsonrpc, method or id."""
    return 'Invalid Request: expected "jsonrpc": "2.0", a string "method" and an integer or string "id"'


def rpc_no_method() -> str:
    """The JSON-RPC error text for a message with neither a method nor an id."""
    return 'Invalid Request: a message needs a "method" or an "id"'


def rpc_shutting_down() -> str:
    """The JSON-RPC error text for a request after shutdown."""
    return "Invalid Request: the server is shutting down"


def rpc_not_initialized() -> str:
    """The JSON-RPC error text for a request before initialize."""
    return "Server not initialized: send 'initialize' first"


def rpc_params_shape() -> str:
    """Why a request's params were refused, when the protocol library does not say."""
    return "the parameters do not have the shape the method expects"


def rpc_invalid_params(method: object, why: str) -> str:
    """The JSON-RPC error text for a request whose params do not fit the method (at most 1000 characters)."""
    return f"Invalid params for {method}: {why}"[:1000]


def rpc_internal_error(method: object) -> str:
    """The JSON-RPC error text for a request whose handler failed."""
    return f"Internal error while handling {method}"


def pygls_deserialize_log() -> str:
    """The start of pygls' log record for a message it cannot structure (filtered out, not shown)."""
    return "Unable to deserialize message"


# --- editor ------------------------------------------------------------------------------

def inferred_type() -> str:
    """The type shown for a local declared by its first assignment."""
    return "inferred from its first assignment"


def lens_query_failed(params_file: str, reason: str) -> str:
    """The lens text when the live query refused the program or its parameters."""
    return f"pspc: cannot query with {params_file}: {reason}"


def lens_internal_error(exc: BaseException) -> str:
    """The lens text when the live query hit a bug in the engine (first line only)."""
    return f"pspc: internal error in the query: {type(exc).__name__}: {exc}".splitlines()[0]


def len_doc() -> str:
    """The hover text of the builtin len."""
    return "len(a): the length of a's first dimension"


def hover_random(draws: Sequence[str]) -> str:
    """The hover line for a random variable, naming the draws it depends on."""
    return "random: depends on the draw" + ("s " if len(draws) > 1 else " ") + ", ".join(f"`{d}`" for d in draws)


# --- graph files -------------------------------------------------------------------------

def graph_unreadable(file: str, reason: str) -> Diagnostic:
    """The error for a graph file that cannot be read or decoded as JSON."""
    return input_error(file, f"cannot read the graph: {reason}")


def graph_duplicate_key() -> str:
    """Why a graph file's JSON is refused: an object repeats a key."""
    return "an object has a key twice"


def graph_too_deep() -> str:
    """Why a graph file's JSON is refused: it nests too deeply to parse."""
    return "it nests too deeply"


def graph_file_too_large(limit: int) -> str:
    """The problem of a graph file over its size limit (in bytes)."""
    return f"the file is larger than {limit // 2**20} MiB"


def graph_not_pspc(file: str, reason: str) -> Diagnostic:
    """The error for a JSON file that is not a pspc factor graph of a version this pspc reads."""
    return input_error(file, f"not a pspc factor graph: {reason}")


def graph_no_format() -> str:
    """Why a JSON file is not a pspc factor graph: no format marker."""
    return 'missing "format": "pspc-factor-graph"'


def graph_version(found: object, supported: int) -> str:
    """Why a JSON file is not a readable pspc factor graph: another version."""
    return f"version {found!r} is not supported (this pspc reads version {supported})"


def graph_missing_keys(keys: Iterable[str]) -> str:
    """The problem of a graph (or node) object without some required keys."""
    return f"missing {', '.join(repr(k) for k in keys)}"


def graph_unknown_key(key: str) -> str:
    """The problem of a graph (or node) object with a key the format does not have."""
    return f"unknown key {key!r}"


def graph_nodes_not_list() -> str:
    """The problem of a graph whose nodes are not a list."""
    return '"nodes" must be a list'


def graph_not_string(key: str) -> str:
    """The problem of a graph whose source or entry is not a string."""
    return f"{key!r} must be a string"


def graph_entry_empty() -> str:
    """The problem of a graph with an empty entry name."""
    return "'entry' is empty"


def graph_bad_edges() -> str:
    """The problem of a graph whose edges are not pairs of node ids."""
    return "'edges' must be a list of [from, to] pairs of node ids"


def graph_bad_output(output: object, count: int) -> str:
    """The problem of a graph whose output is not one of its nodes."""
    return f"the output {output!r} is not a node (there are {count})"


def graph_output_not_bool(type_: str) -> str:
    """The problem of a graph whose output node is not a bool."""
    return f"the output must be a bool, found {type_}"


def graph_params_not_list() -> str:
    """The problem of a graph whose parameters are not a list."""
    return "'params' must be a list"


def graph_param_where(index: int, name: str | None = None) -> str:
    """How a graph's parameter is named in a message about it."""
    return f"parameter {index}" + (f" ('{name}')" if name is not None else "")


def graph_param_keys(where: str) -> str:
    """The problem of a graph parameter without exactly its keys."""
    return f"{where} must have exactly the keys name, type, shape, value, span"


def graph_param_name(where: str, name: object) -> str:
    """The problem of a graph parameter with an empty or repeated name."""
    return f"{where}: the name must be a distinct non-empty string, found {name!r}"


def graph_param_type(where: str, base: object) -> str:
    """The problem of a graph parameter of an unknown type."""
    return f"{where}: the type must be bool, int or double, found {base!r}"


def graph_param_shape(where: str) -> str:
    """The problem of a graph parameter whose shape is not a list of sizes."""
    return f"{where}: the shape must be a list of non-negative integers"


def graph_param_shape_too_large(where: str, shape: object) -> str:
    """The problem of a graph parameter with more than 2**63 elements."""
    return f"{where}: the shape {shape} is too large"


def graph_param_value(where: str, value: object) -> str:
    """The problem of a graph parameter with a value it cannot have."""
    return f"{where}: only an int scalar has a value (a 64-bit integer), found {value!r}"


def graph_contexts_not_list() -> str:
    """The problem of a graph without a list of loop contexts."""
    return "'contexts' must be a non-empty list"


def graph_bad_context() -> str:
    """The problem of a graph loop context that is not a list of pairs."""
    return "each context must be a list of [loop variable, value] pairs"


def graph_bad_span(what: str) -> str:
    """The problem of a node's or parameter's span that is not four sizes."""
    return f"{what}: the span must be 4 non-negative integers [line, col, end_line, end_col]"


def graph_node_not_object() -> str:
    """The problem of a graph node that is not an object."""
    return "a node must be a JSON object"


def graph_node_id(found: object) -> str:
    """The problem of a graph node numbered out of order."""
    return f"the id is {found!r}; nodes must be numbered 0, 1, 2, ... in order"


def graph_unknown_op(op: object) -> str:
    """The problem of a graph node with an op pspc does not have."""
    return f"unknown op {op!r}"


def graph_inputs_not_list() -> str:
    """The problem of a graph node whose inputs are not node ids."""
    return "'inputs' must be a list of node ids"


def graph_input_not_earlier(a: int) -> str:
    """The problem of a graph node reading itself or a later node."""
    return f"input {a} is not an earlier node (a node may only read nodes before it)"


def graph_mvn_dim(found: object) -> str:
    """The problem of an mvn node without a valid dimension."""
    return f"an mvn draw needs a dimension 'dim' >= 1, found {found!r}"


def graph_arity(op: str, arity: int, found: int) -> str:
    """The problem of a graph node with the wrong number of inputs for its op."""
    return f"'{op}' takes {arity} input{'s' if arity != 1 else ''}, found {found}"


def graph_reads_mvn(a: int) -> str:
    """The problem of a node other than 'elem' reading an mvn draw."""
    return f"input {a} is an mvn draw, which only 'elem' nodes may read"


def graph_const_type(type_: object) -> str:
    """The problem of a constant node of an unknown type."""
    return f"a constant's type must be bool, int or double, found {type_!r}"


def graph_const_value(type_: str, value: object) -> str:
    """The problem of a constant node whose value does not fit its type (or is not finite)."""
    return f"the {type_} constant has the value {value!r}" + (
        " (constants must be finite)" if isinstance(value, float) and not math.isfinite(value) else "")


def graph_undeclared_param(name: object) -> str:
    """The problem of a node reading a parameter the graph does not declare."""
    return f"reads the parameter {name!r}, which the graph does not declare"


def graph_param_index(index: object, name: object, shape: Sequence[int]) -> str:
    """The problem of a node reading an element outside its parameter's shape."""
    return f"index {index!r} is not an element of the parameter '{name}' of shape {list(shape)}"


def graph_elem_needs_mvn() -> str:
    """The problem of an 'elem' node that does not read an mvn draw."""
    return "an 'elem' node must read an mvn draw"


def graph_bad_component(component: object, dim: object) -> str:
    """The problem of an 'elem' node reading a component the draw does not have."""
    return f"component {component!r} is not a component of the {dim}-dimensional draw"


def graph_folds_to_const(op: str) -> str:
    """The problem of a node that reads only constants (which pspc would have folded)."""
    return f"'{op}' reads only constants; pspc folds such a node into a const"


def graph_node_type(op: str, inputs: Sequence[str], expect: str, found: object) -> str:
    """The problem of a node whose stored type differs from its op's result type."""
    return f"'{op}' of {', '.join(inputs) or 'no inputs'} has type {expect}, but the node says {found!r}"


def graph_node_level(found: object, level: str) -> str:
    """The problem of a node whose stored level differs from the one its op and inputs give."""
    return f"the level is {found!r}, but its op and inputs make it {level!r}"


def graph_node_random(random: bool, level: str) -> str:
    """The problem of a node whose 'random' flag does not match its level."""
    return f"'random' must be {'true' if random else 'false'} for a {level} node"


def graph_bad_ctx(ctx: object, count: int) -> str:
    """The problem of a node whose loop context is not one of the graph's."""
    return f"ctx {ctx!r} is not a context (there are {count})"


def graph_label_not_string() -> str:
    """The problem of a node whose label is not a string."""
    return "the label must be a string"


def graph_cpt_not_object() -> str:
    """The problem of a node whose probability table is not an object."""
    return "'cpt' must be an object"


_INPUT_KINDS = {"bool": "bool inputs", "int": "int inputs", "numeric": "numeric (int or double) inputs"}


def graph_input_type(op: str, kind: str, found: str) -> str:
    """The problem of a node with an input of a type its op does not take (kind: bool, int or numeric)."""
    return f"'{op}' needs {_INPUT_KINDS[kind]}, found an input of type {found}"


def graph_eq_types(op: str, inputs: Sequence[str]) -> str:
    """The problem of a comparison node mixing bools and numbers."""
    return f"'{op}' needs two bools or two numbers, found {' and '.join(inputs)}"


# --- elaboration (moved from frontend/elaborate) ---


def elab_getlength_dimension() -> str:
    """What the argument of GetLength is, in a message about compile-time ints."""
    return "the dimension of GetLength"


def elab_len_argument() -> str:
    """What the argument of len is, in a message about a value that is not an array."""
    return "the argument of len"


def elab_help_compare_for_bool() -> str:
    """The help of a type mismatch where a bool is expected."""
    return "compare to get a bool, e.g. `x > 0`"


def elab_help_no_narrowing() -> str:
    """The help of a type mismatch storing a double where an int is expected."""
    return "PSP has no implicit narrowing; declare the variable as double"


def elab_mvn_mean_shape(found: str) -> str:
    """The problem of a vector Gaussian whose mean is not a double vector."""
    return f"the mean vector must be double[k], found {found}"


def elab_mvn_covariance_shape(k: int, found: str) -> str:
    """The problem of a vector Gaussian whose covariance is not a k x k double matrix."""
    return f"the covariance must be double[{k}, {k}] to match the mean, found {found}"


def elab_left_operand(op: str) -> str:
    """What the left operand of a binary operator is, in a message."""
    return f"the left operand of '{op}'"


def elab_right_operand(op: str) -> str:
    """What the right operand of a binary operator is, in a message."""
    return f"the right operand of '{op}'"


def elab_bools_or_numbers() -> str:
    """The operands `==` and `!=` take when one of them is a bool."""
    return "two bools or two numbers"


def elab_param_array_sizes(items: Sequence[object]) -> str:
    """The problem of an array parameter given sizes that are not whole numbers >= 0."""
    return "array sizes must be whole numbers >= 0, found " + ", ".join(
        "a huge number" if isinstance(g, int) and abs(g) >= 10**30 else repr(g) for g in items)


def elab_param_expected_int(given: object) -> str:
    """The problem of an int parameter given a value that is not an int."""
    return f"expected an int value, found {given!r}"


def elab_param_int_needs_value(name: str) -> str:
    """The problem of an int parameter given no value."""
    return f"int parameters are fixed at compile time; give its value with --params or --shape {name}=VALUE"


def elab_return_value(fn: str) -> str:
    """What a function's return value is, in a type mismatch."""
    return f"the return value of '{fn}'"


def elab_initial_value(name: str) -> str:
    """What a variable's initial value is, in a type mismatch."""
    return f"the initial value of '{name}'"


def elab_element_assignment(target: str) -> str:
    """What an assignment to an array element is, in a type mismatch."""
    return f"assignment to an element of '{target}'"


def elab_local_array_size() -> str:
    """What a local array declaration needs instead of open dimensions."""
    return "a size such as double[10]"


def elab_unroll_at_line(line: int, loop: str) -> str:
    """Where the unroll limit was reached: a line, and the loop variables if in a loop."""
    return f" at line {line}" + (f" ({loop})" if loop else "")


def elab_unroll_array(size: int) -> str:
    """Why the unroll limit was reached: a local array too large."""
    return f" (an array of {size:,} elements)"


def elab_unroll_loop_count(count: int) -> str:
    """Why the unroll limit was reached: one loop runs too many times."""
    return f" (this loop alone runs {count:,} times)"


def elab_unroll_iterations(count: int, per_iteration: int) -> str:
    """Why the unroll limit was reached: a loop's iterations times the work of one."""
    return f" ({count:,} iterations of about {per_iteration:,} operations)"


def elab_last_step(var: str, text: str) -> str:
    """The overflowing operation of a loop's final `var += step`, in an int overflow message."""
    return f"the last step of '{var}', {text},"


# --- bound engine (moved from inference) ---
# --- bound engine: plan notes (why a comparison or draw has no affine form; the plan's cuts) ---

def affine_variance_random() -> str:
    """Why a Gaussian draw has no affine form: its variance is random."""
    return "its variance is random"


def affine_mean_not_affine() -> str:
    """Why a Gaussian draw has no affine form: its mean is not affine in Gaussian draws."""
    return "its mean is not affine in Gaussian draws"


def affine_mvn_random() -> str:
    """Why an element of a multivariate normal has no affine form: its mean or covariance is random."""
    return "its mean or covariance is random"


def affine_params_random() -> str:
    """Why a draw has no affine form: its parameters are random."""
    return "its parameters are random"


def affine_product_of_random() -> str:
    """Why a product has no affine form: both factors are random."""
    return "it multiplies two random values"


def affine_divides_by_random() -> str:
    """Why a quotient has no affine form: its divisor is random."""
    return "it divides by a random value"


def affine_op_not_affine(op: str) -> str:
    """Why an operation has no affine form: the operator itself is not affine."""
    return f"'{op}' is not affine"


def affine_too_many_terms(limit: int) -> str:
    """Why a value has no affine form: the affine forms would exceed their total term limit."""
    return f"its affine form would take the forms past {limit:,} terms in all (the limit)"


def affine_input_not_affine() -> str:
    """Why an operation has no affine form when one of its inputs has none."""
    return "an input is not affine"


def affine_why(op: str, line: int, reason: str) -> str:
    """The located reason a value has no affine form (``reason`` empty: an input has none)."""
    return f"{op} at line {line}: {reason or affine_input_not_affine()}"


def atom_not_affine() -> str:
    """Why a comparison has no certified bound when no more precise reason is known."""
    return "not affine"


def atom_bernoulli_random() -> str:
    """Why a Bernoulli draw is opaque to the bound engine: its probability is random."""
    return "its probability is random"


def atom_mixed_draws() -> str:
    """Why a comparison is opaque to the bound engine: it mixes a non-Gaussian draw with other draws."""
    return "it mixes a non-Gaussian draw with other draws"


def plan_draw_trace_cut(limit: int) -> str:
    """The note when tracing the draws of non-affine comparisons hit its IR node limit."""
    return (f"tracing the draws of non-affine comparisons stopped at {limit:,} IR nodes "
            "(the limit): all comparisons were treated as dependent")


# --- bound engine: bound notes (a part of the interval widened, and why) ---

def graph_cpt_mismatch(op: str) -> str:
    """A graph node whose conditional probability table is not its op's (a tampered or hand-edited file)."""
    return f"its 'cpt' is not the table of a random '{op}' of its inputs (the file was edited?); remove it or recompile"


def load_argument_expected() -> str:
    """What psp_lang.load takes (for the error when it is given something else)."""
    return "a path to a .psp or graph .json file, or program text (a str or a pathlib.Path)"


def shape_repeated(name: str) -> str:
    """The --shape error when one parameter is given twice."""
    return f"'{name}' is given twice; give each parameter's shape once"


def bound_point_mass_inexact() -> str:
    """The widening note where a rounded comparison meets a point mass (its side is the program's rounding)."""
    return ("a comparison the program computes with rounding (e.g. x / 10.0 <= 0.3) meets a point mass (a "
            "discrete draw or a variance-0 Gaussian), which the rounding may put on either side")


def sampling_cut(requested: int, run: int, nodes: int, limit: int) -> str:
    """The note when the sampling check ran fewer samples than asked (its work would pass the limit)."""
    return (f"the sampling check ran {run:,} of the {requested:,} samples asked for: the program has {nodes:,} "
            f"random nodes, and a query evaluates at most {limit:,} of them in all")


def bound_program_rounding(magnitude: float) -> str:
    """The note for comparisons whose double arithmetic loses digits (an offset far larger than the spread)."""
    return (f"the program's double arithmetic passes through magnitudes up to {magnitude:.3g} before a comparison "
            "(as in x + 1e16 - 1e16, which loses x); the bound allows for that rounding, which widens it")


def bound_widened_at(line: int, what: str) -> str:
    """The note for a bound input that is out of range at some parameter values (``what`` says which)."""
    return f"line {line}: {what} at these parameter values; the bound there is widened to [0, 1]"


def bound_arith_nan() -> str:
    """The last-guard note when the bound arithmetic produced NaN."""
    return "the bound arithmetic produced NaN; the interval is widened (lower 0 / upper 1 there)"


def bound_formula_too_large(limit: int) -> str:
    """The note when a component's formula, expanded as a tree, is too large for the template evaluator."""
    return (f"a part of the condition expands to more than {limit:,} formula nodes (a value read several "
            "times per step, over many steps) and no method here evaluates it as a graph; it is bounded by "
            "[0, 1]")


def bound_budget_spent(budget: float, method: str, level: int, levels: int, width: float) -> str:
    """The note when refinement stopped because the time budget would be overrun."""
    return (f"refinement stopped at the {budget:g} s budget: the {method} bound is at level {level + 1} of "
            f"{levels} (width {width:.3g}); a larger --budget (budget= in the API) refines further")


def option_budget_text() -> str:
    """The --budget option's help."""
    return ("Seconds the certified bound may spend refining (methods with cells or tables refine the "
            "widest part first); the best interval so far is returned, with a note, when it is spent.")


def option_tolerance_text() -> str:
    """The --tolerance option's help."""
    return "Stop refining once upper - lower is below this width."


def option_stop_text() -> str:
    """The --stop option's help."""
    return ("'width': refine until the tolerance (or the budget); 'verdict': stop as soon as the verdict "
            "at --threshold is decided (a planner's use).")


def bound_eval_nan() -> str:
    """The note when a template's bound evaluated to NaN."""
    return "a bound evaluated to NaN; that part is widened to [0, 1]"


def bound_bernoulli_out_of_range() -> str:
    """What is wrong with a Bernoulli probability outside [0, 1] or NaN."""
    return "a Bernoulli probability is outside [0, 1] or NaN"


def bound_not_affine_in_draws() -> str:
    """Why a comparison has no certified bound when its atom gives no reason."""
    return "not affine in the draws"


def bound_uncertified(line: int, reason: str) -> str:
    """The note for a comparison with no certified bound (``reason`` empty: not affine in the draws)."""
    return (f"line {line}: no certified bound for this comparison "
            f"({reason or bound_not_affine_in_draws()}); it contributes [0, 1]")


def bound_frechet_directions() -> str:
    """The note when dependent sub-formulas over several directions were combined with Frechet bounds."""
    return "dependent sub-formulas over several directions were combined with Frechet bounds"


def bound_family_param_invalid(family: str) -> str:
    """What is wrong with a draw whose family parameter is out of range, NaN or infinite."""
    return f"a {family} parameter is out of range, NaN or infinite"


def bound_degenerate_pair() -> str:
    """The note when a degenerate pair of Gaussian directions was bounded by [0, 1]."""
    return "a degenerate (zero-variance or perfectly correlated) pair was bounded by [0, 1]"


def bound_gaussian_nonfinite() -> str:
    """What is wrong with a Gaussian whose mean or covariance is NaN or infinite."""
    return "a Gaussian mean or covariance is NaN or infinite"


def bound_variance_negative() -> str:
    """What is wrong with a Gaussian whose variance is negative."""
    return "a Gaussian variance is negative"


def bound_not_psd() -> str:
    """What is wrong with a covariance that is not positive semidefinite."""
    return "a covariance is not positive semidefinite"


def bound_comparison_nonfinite() -> str:
    """What is wrong with a comparison whose coefficient or threshold is NaN or infinite."""
    return "a comparison's coefficient or threshold is NaN or infinite"


def bound_mean_nonfinite() -> str:
    """What is wrong with a Gaussian direction whose mean is NaN or infinite."""
    return "a Gaussian mean is NaN or infinite"


def bound_variance_invalid() -> str:
    """What is wrong with a Gaussian direction whose variance is negative, NaN or infinite."""
    return "a Gaussian variance is negative, NaN or infinite"


def bound_coefficient_nonfinite() -> str:
    """What is wrong with a direction whose coefficient is NaN or infinite."""
    return "a coefficient is NaN or infinite"


def bound_variance_too_large(needed: int, limit: int) -> str:
    """What is wrong with a variance that needs more covariance entries than the limit."""
    return f"the variance needs {needed:,} covariance entries (limit {limit:,})"


def bound_correlation_invalid() -> str:
    """What is wrong with a correlation outside [-1, 1]."""
    return "a correlation is outside [-1, 1] (the covariance is not valid)"


def bound_correlation_too_large(limit: int) -> str:
    """The note when a correlation needed more covariance entries than the limit (Frechet bounds instead)."""
    return (f"a correlation needed more than {limit:,} covariance entries: "
            "those parts were combined with Frechet bounds")


# --- bound engine: folding problems (operators.FoldError codes of kind "domain", worded) ---

_FOLD_PROBLEMS = {
    "division_by_zero": "division by zero",
    "log_zero": "log of zero",
    "log_negative": "log of a negative number",
    "sqrt_negative": "sqrt of a negative number",
    "pow_negative_fractional": "pow of a negative number to a non-integer power",
    "pow_zero_negative": "pow of zero to a negative power",
}


def fold_problem(code: str) -> str:
    """The words for an operators.FoldError problem code (e.g. "log_zero" -> "log of zero")."""
    return _FOLD_PROBLEMS.get(code, code)


# --- inference/discrete.py: exact discrete propagation ---

def discrete_table_cut(needed: int, limit: int, lost: float) -> str:
    """The note when the discrete propagation's state table reached its limit and dropped its lightest states."""
    return (f"exact discrete propagation needed up to {needed:,} states (limit {limit:,}): the lightest states "
            f"were dropped, and their probability mass (at most {lost:.3g} in all) is left as width")


def discrete_invalid_draw(family: str) -> str:
    """The note when a draw's random parameter is invalid in some runs (the program has no result there)."""
    return (f"a {family} draw gets an invalid parameter in some runs (the program has no result there): "
            "those runs count neither as True nor as False")


def discrete_poisson_support(limit: int) -> str:
    """The note when a Poisson rate is too large to enumerate its counts."""
    return (f"a Poisson rate is so large that its likely counts span more than {limit:,} values: those runs "
            "were left out of the exact discrete propagation (the interval is widened)")
# --- inference/hierarchical.py: a draw whose argument is another draw, bounded over cells of that draw ---

def hier_cell_widened(line: int) -> str:
    """The note when, on part of the outer draw's range, a parameter computed from it is invalid or unbounded."""
    return (f"line {line}: on part of the hierarchical draw's range a distribution parameter computed from it "
            "is invalid, unbounded or not a number; that part contributes [0, 1]")


def hier_cells_capped(line: int, cells: int) -> str:
    """The note when the outer draw's cells were limited by the memory budget."""
    return f"line {line}: the hierarchical draw was split into only {cells} cells (memory limit)"


def hier_too_large(line: int, size: int) -> str:
    """The note when even the coarsest split of the outer draw exceeds the memory budget."""
    return (f"line {line}: bounding this hierarchical draw needs {size:,} interval values per candidate "
            "(over the limit); it contributes [0, 1]")
# --- inference/convolve.py: affine comparisons of several independent scalar draws ---

def convolve_too_many_vars(line: int, n: int, limit: int) -> str:
    """The note when a comparison mixes more independent draws than the cell method conditions on."""
    return (f"line {line}: a comparison mixes {n} independent draws at these parameter values (the cell "
            f"method takes at most {limit}); its component contributes [0, 1]")


def convolve_work_limit(line: int, work: int, limit: int) -> str:
    """The note when the cell method's arrays for one query would exceed the work limit."""
    return (f"line {line}: conditioning on cells would need {work:,} array elements per query (limit "
            f"{limit:,}); its component contributes [0, 1]")


def convolve_level_cut(line: int, asked: int, used: int) -> str:
    """The note when the cell method refines less than asked, to stay within its work limit."""
    return f"line {line}: cell refinement {asked} would exceed the work limit; refinement {used} was used"


def convolve_gauss_invalid() -> str:
    """What is wrong with a Gaussian part whose mean or variance is not finite or not valid."""
    return "the Gaussian part of a comparison has a non-finite or invalid mean, variance or correlation"


def convolve_cdf_nonfinite(family: str) -> str:
    """What is wrong when a family's cdf gives NaN at some parameter values."""
    return f"a {family} distribution function is not finite"
# --- newcomer: hover kinds, CLI texts (editor/hover.py, cli.py, api.py) ---

def hover_inferred_kind(kind: str) -> str:
    """The hover's kind line for a local whose type is inferred but not known (the program does not compile)."""
    return f"{kind}, its type inferred from its first assignment"


def hover_shape_from(shape: str, params_file: str) -> str:
    """The hover line giving a parameter's lengths from the parameter file beside the program."""
    return f"`{shape}` in {params_file}"


def candidate_error(k: int, message: str) -> str:
    """``str()`` of an error in one candidate of query_batch."""
    return f"candidate {k}: {message}"


def expect_candidate_index(n: int) -> str:
    """What BatchResult[k] expects."""
    return f"an integer index below {n}"


def candidate_out_of_range(k: int, n: int) -> str:
    """BatchResult[k] with k out of range."""
    return f"candidate {k} is out of range: the batch has {n} candidates"


def load_one_of_path_or_source() -> str:
    """What load() expects when given both a path and source=."""
    return "omitted when source= is given (pass a path or program text, not both)"


def load_source_expected() -> str:
    """What load(source=...) expects."""
    return "program text (a str)"


def exit_status_help(query: bool = False, fmt: bool = False) -> str:
    """The exit statuses, for the end of `pspc --help` and each command's help (click rewraps the text)."""
    one = ("1 with --fail-unsafe when the verdict is not safe (unsafe or undecided); " if query else
           "1 with --check when a file would be reformatted; " if fmt else
           "1 when `query --fail-unsafe` finds a verdict that is not safe, or `fmt --check` would change a file; ")
    return ("Exit status: 0 on success; " + one + "2 for an error in the program, its inputs or the "
            "command line (the message says where); 3 for an internal error in pspc (please report it); "
            "130 when interrupted.")


def lsp_exit_status_help() -> str:
    """The exit statuses of `pspc lsp`, for its help."""
    return "Exit status: 0 after the client's shutdown and exit; 1 when the client exits without shutdown."


def option_fail_unsafe_text() -> str:
    """The help of `pspc query --fail-unsafe`."""
    return "Exit 1 when the verdict is not safe (unsafe or undecided), so a spec can gate a CI job."


def option_diff_text() -> str:
    """The help of `pspc fmt --diff`."""
    return "Change nothing; print a unified diff of what would change."


def option_line_length_text() -> str:
    """The help of `pspc fmt --line-length`."""
    return "Wrap lines longer than this (after the commas of a signature or call, else before && and ||)."


def no_psp_files() -> str:
    """The error for a directory given to `pspc check` or `pspc fmt` that holds no .psp file."""
    return "a directory with no .psp file under it (hidden directories and node_modules are skipped)"
# --- batch (psp_lang/batch/: pspc batch, fleet-scale checking) ---

def expect_positive_count() -> str:
    """What a chunk size or worker count must be."""
    return "a whole number of at least 1"


def expect_rows() -> str:
    """What the rows passed to psp_lang.batch must be."""
    return "a JSON Lines or Parquet path, or an iterable of parameter dicts"


def batch_expect_output() -> str:
    """What is missing when the Dask engine is asked to yield results."""
    return "an output path (the Dask engine writes its results to a file)"


def batch_bad_parquet(detail: str) -> str:
    """What is wrong with an input that is not a readable Parquet file."""
    return f"not a readable Parquet file ({detail})"


def batch_row() -> str:
    """How a row of the input is named in a message about its value."""
    return "the row"


def batch_row_name(k: int) -> str:
    """The location of row k (numbered from 0) in a batch input."""
    return f"row {k}"


def batch_row_not_object() -> str:
    """What is wrong with a row that is not a JSON object."""
    return "the row must be a JSON object mapping parameter names to values"


def batch_needs_source() -> str:
    """Why a compiled graph cannot be checked in batch."""
    return "pspc batch needs the program's source (.psp), not a compiled graph"


def batch_no_dask() -> str:
    """The error when the Dask engine is asked for but dask is not installed."""
    return "the Dask engine needs dask and distributed: pip install 'psp-lang[dask]'"


def batch_no_pyarrow() -> str:
    """The error when pyarrow (for Parquet and the part files) is not installed."""
    return "pspc batch needs pyarrow: pip install 'psp-lang[batch]'"


def batch_parts_exist(parts: str) -> str:
    """What is wrong when an earlier run's partial results are in the way."""
    return f"an earlier run's partial results are in {parts}"


def batch_parts_exist_help() -> str:
    """How to go on from an earlier run's partial results."""
    return "pass --resume to continue that run, or remove the directory to start again"


def batch_resume_mismatch(fields: list[str]) -> str:
    """What is wrong when --resume is asked for with settings other than the first run's."""
    return "cannot resume: the earlier run had different " + ", ".join(fields)


def batch_progress(done: int, total: int | None, rate: float) -> str:
    """The progress line of pspc batch: rows done, rate and time left."""
    if total:
        left = max(total - done, 0) / rate if rate > 0 else float("inf")
        eta = f"{left:.0f} s left" if left != float("inf") else "time left unknown"
        return f"{done:,}/{total:,} rows ({100 * done / total:.0f}%), {rate:,.0f} rows/s, {eta}"
    return f"{done:,} rows, {rate:,.0f} rows/s"


def batch_summary(rows: int, unsafe: int, errors: int, rate: float, seconds: float) -> str:
    """The last line of pspc batch: rows, unsafe rows, error rows and the speed."""
    return f"{rows:,} rows: {unsafe:,} unsafe, {errors:,} errors; {rate:,.0f} rows per second ({seconds:.1f} s)"


def option_chunk_text() -> str:
    """Help for pspc batch --chunk."""
    return "Rows per chunk (one task; the unit of resuming)."


def option_engine_text() -> str:
    """Help for pspc batch --engine."""
    return "Score chunks in this process (local) or as Dask tasks (dask)."


def option_scheduler_text() -> str:
    """Help for pspc batch --scheduler."""
    return "The address of an existing Dask scheduler (with --engine dask)."


def option_workers_text() -> str:
    """Help for pspc batch --workers."""
    return "Worker processes of the local Dask cluster (with --engine dask and no --scheduler)."


def option_resume_text() -> str:
    """Help for pspc batch --resume."""
    return "Continue an interrupted run: skip the chunks already written."


def option_batch_budget_text() -> str:
    """Help for pspc batch --budget."""
    return "Seconds each vectorised group of rows (at most one chunk) may spend refining its bounds."


# --- sampling progress


def sampling_progress(done: int, total: int, rate: float, eta: float) -> str:
    """The progress line of a long sampling check (stderr, on a terminal only): count, rate, time left."""
    return f"sampling {done:,}/{total:,} ({100 * done / total:.0f}%), {rate:,.0f} samples/s, {eta:.0f} s left  "


def bound_other_rounding(mass: float) -> str:
    """The note when a non-Gaussian comparison's rounding (or underflow) band holds material mass."""
    return (f"a non-Gaussian draw is held as a double, and compared with rounding (or underflow to 0): "
            f"up to {mass:.3g} of its probability may be decided either way, and is left undecided")


def bound_count_too_large() -> str:
    """The widening note when a count is compared at 2**52 or beyond."""
    return "a count compared at 2**52 or beyond cannot be measured exactly in doubles"


def grid_undecided(line: int) -> str:
    """The note when the certified grid decided no cell of a part (its interval is [0, 1])."""
    return (f"line {line}: the certified grid could not decide this comparison on any cell (an operation "
            "without a usable interval meaning here, such as tan, atan2, pow or sin/cos over a wide range); "
            "it contributes [0, 1]")


# --- overflow (the program's arithmetic overflowing where an affine form was measured)
def bound_overflow(mass: float) -> str:
    """The note when the program's intermediates may overflow to infinity with material probability."""
    return (f"the program's arithmetic may overflow to infinity (a draw times a large coefficient) with "
            f"probability up to {mass:.3g}; the bounds are widened by that much")

# --- inference/markov.py


def markov_too_costly(level: int, work: float) -> str:
    """The note when a level of the Gauss-Markov recursion would cost too much to run."""
    return (f"the Gauss-Markov recursion's level {level} would evaluate {work:.3g} kernel entries; "
            "that level was skipped (the coarser level's bound stands)")


def markov_row_unbounded() -> str:
    """The note when some parameter values are outside what the Gauss-Markov recursion certifies."""
    return ("the Gauss-Markov recursion cannot certify these parameter values (a zero or non-finite noise "
            "variance, or magnitudes beyond 1e80 or below 1e-80): that part is bounded by [0, 1]")


def markov_panels_capped(panels: int) -> str:
    """The note when the Gauss-Markov recursion needed more panels than its cap (tiny noise, wide window)."""
    return (f"the per-step noise is very small against the region the state can reach: the Gauss-Markov "
            f"recursion used its cap of {panels} panels per interval, and its interval is wider for it")


def markov_rounding_band(mass: float) -> str:
    """The note when the rounding bands around the corridor edges hold material probability."""
    return (f"the state's values are large against its noise, so the program's rounding decides up to "
            f"{mass:.3g} of probability near the comparisons' edges either way; it is left undecided")

# --- inference/polytope.py


def polytope_high_dim(k: int) -> str:
    """The note when a conjunction of Gaussian half-spaces spans more dimensions than the polytope method takes."""
    return (f"the half-spaces of a Gaussian polytope span {k} dimensions (the certified face-lattice method "
            "takes 3 or 4): bounded by a third-order (t-cherry tree) bound instead, which is wider")


def polytope_degenerate() -> str:
    """The note when a Gaussian polytope is too degenerate for its certified face lattice on some query."""
    return ("a Gaussian polytope is degenerate here (a singular or ill-conditioned covariance, a vanishing "
            "direction, or faces meeting within rounding): bounded by Hunter's chain instead")

# --- inference/branch.py (branch and bound over cells of a few draws)


def branch_undecided(line: int, ops: list[str]) -> str:
    """The note when branch and bound decided no cell of a part: interval arithmetic was too wide."""
    what = ", ".join(ops) if ops else "its operations"
    return (f"line {line}: branch and bound could not decide this comparison on any cell (interval arithmetic "
            f"of {what} stays undecided on every cell at this refinement); it contributes [0, 1]")


def branch_undecided_nan(line: int, op: str) -> str:
    """The note when branch and bound decided no cell because a value may be NaN or unbounded."""
    return (f"line {line}: branch and bound could not decide this comparison on any cell: `{op}` may give NaN "
            "or an unbounded value there (e.g. sqrt or log of a possibly negative value, division by a value "
            "that may be 0); it contributes [0, 1]")


def branch_whitening_loose(line: int) -> str:
    """The note when a Gaussian vector's covariance is too close to singular for the cells to measure it."""
    return (f"line {line}: this Gaussian vector's covariance is too close to singular for branch and bound to "
            "whiten it accurately; the bound there is widened to [0, 1]")


# --- bounds (a part left [0, 1])
def part_unbounded(line: int, method: str) -> str:
    """The note when a part of the program got no bound at all and no other note names its line."""
    return (f"line {line}: the {method} method could not bound this part for these values (an outcome "
            f"decided by the program's rounding or underflow, or one no piece of the method could certify); "
            f"it contributes [0, 1]")

# --- inference/markov.py (speed and budget)


def markov_work_stopped(level: int) -> str:
    """The note when a level of the Gauss-Markov recursion made more kernel entries than its estimate allowed."""
    return (f"the Gauss-Markov recursion's level {level} needed far more kernel entries than estimated and "
            "stopped; that part is left at the coarser bound")
# --- inference/markov2.py (order-2 Gauss-Markov chains)


def markov2_not_a_chain() -> str:
    """The note when a component shaped like an order-2 chain is not one for some parameter values."""
    return ("for these values the steps' comparisons do not follow an order-2 Gauss-Markov chain (a state of two "
            "coupled values with fresh noise each step, read along one direction); the built-in bound is used")


def markov2_too_costly(level: int, work: float) -> str:
    """The note when a level of the order-2 Gauss-Markov recursion would cost too much to run."""
    return (f"the order-2 Gauss-Markov recursion's level {level} would evaluate {work:.3g} kernel values (the "
            "per-step noise is small against the corridor, so the grid must be fine); that level was skipped "
            "and the built-in bound stands")

# --- inference/affine.py (the rounding model of affine forms)
def affine_mag_after_seal() -> str:
    """Internal error: a form's rounding magnitude was first asked for after the plan's evaluator was built."""
    return "internal: the rounding magnitude of this affine form was not made before the plan was sealed"

# --- inference/hierarchical.py, grid.py, branch.py, hunter.py (draws that underflow, near-singular pairs)
def hier_student_overflow(line: int, mass: float) -> str:
    """The note when the Student-t closed form leaves the runs where c / U overflows undecided."""
    return (f"line {line}: the Gamma draw is so often tiny that the variance c / U it sets overflows (or is "
            f"0 / 0) in up to {mass:.3g} of the runs; such a run has no defined result, so that much is left "
            "undecided")


def branch_batch_shared() -> str:
    """The note when branch and bound bounds several rows of a batch at once and some stay wide."""
    return ("branch and bound refines the rows of a batch together: every row gets the same refinement level "
            "within the call's budget, and each round's split size is shared by the rows, so a row's interval "
            "may be wider than when it is queried alone (each row's interval is still certified)")
# --- inference/polytope.py (task E: many half-spaces in 3-D, step 3b)


def polytope_many_faces(k: int) -> str:
    """The note when a 3-D Gaussian polytope with many half-spaces has more active faces than step 3b takes."""
    return (f"a Gaussian polytope over three variables has more than {k} faces that matter here (as a corridor "
            "sampled finely along a curved path): bounded by Hunter's chain instead")


# --- discrete: time limit

def discrete_time_cut(seconds: float) -> str:
    """The note when the exact discrete propagation ran past its time limit."""
    return (f"exact discrete propagation stopped after {seconds:g} s (the state table grew step after step): "
            "that part is left [0, 1]; a smaller loop, or fewer values per draw, keeps it exact")


# --- the orchestrator's time budget -------------------------------------------------------------------------

def bound_pairs_cut(left: int, total: int) -> str:
    """The time budget ran out while Hunter's chain evaluated its pairs of conjuncts."""
    return (f"the time budget ran out while pairs of conjuncts were bounded: {left} of {total} groups of pairs were "
            "left out (sound, but looser); a larger --budget (budget= in the API) evaluates them all")
# --- inference/state2d.py (two coupled Gauss-Markov chains, bounded by Gaussian comparison)
def state2d_row_unbounded() -> str:
    """The note when the coupled-chain comparison cannot take some parameter values."""
    return ("the coupled two-chain comparison cannot certify these parameter values (checks of one chain "
            "oriented both ways, a transition factor that is not positive, a zero or degenerate noise "
            "covariance, or cross covariances of both signs): that part is bounded by [0, 1] or the built-in bound")


def state2d_no_comparison() -> str:
    """The note when only one side of the coupled-chain comparison is available."""
    return ("the coupled two-chain comparison has only its product side here (the two chains' transition "
            "factors differ, or their noise variances are not proportional enough for a one-chain "
            "comparison): the other side is the built-in bound")


def state2d_chain_failed() -> str:
    """The note when one of the coupled-chain comparison's 1-D recursions could not run."""
    return ("one of the coupled two-chain comparison's 1-D recursions could not run on these values (no step "
            "interval is left to integrate over): that side is bounded by [0, 1] or the built-in bound")
