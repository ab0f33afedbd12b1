"""Formatting: .psp source in, the canonical layout out (`pspc fmt`, the editor's Format Document).

Works on the token stream, comments included, so nothing but whitespace ever
changes: four-space indentation, K&R braces, one statement per line, spaces
around binary operators and after commas, at most one blank line in a row.
The program must parse; the driver refuses to format a file with syntax errors.
"""

from __future__ import annotations

from lark import Token

from .. import driver
from ..frontend.parse import _lark
from ..source import SourceFile

INDENT = "    "
LINE_LENGTH = 100  # the default width `pspc fmt` keeps lines under (`--line-length`)
BINARY = {"ASSIGN_OP", "STEP_OP", "COMPOUND_OP", "EQ_OP", "REL_OP", "MUL_OP", "__ANON_0", "__ANON_1"}
OPENERS_BEFORE_UNARY = {"LPAR", "LSQB", "COMMA", "ASSIGN_OP", "STEP_OP", "COMPOUND_OP", "EQ_OP", "REL_OP",
                        "ADD_OP", "MUL_OP", "__ANON_0", "__ANON_1", "BANG", "RETURN", "SEMICOLON", "LBRACE"}


def format_text(source: SourceFile, line_length: int = LINE_LENGTH) -> str:
    """The canonical layout; a file with syntax errors is a CompileError (nothing is rewritten)."""
    driver.compile(source, stop_after="ast").raise_errors()
    return format_source(source, line_length)


def format_source(source: SourceFile, line_length: int = LINE_LENGTH) -> str:
    """The canonical text of a program that parses (comments and meaning preserved).

    A line longer than ``line_length`` is wrapped after the commas of its outermost brackets (a long
    signature or call), else before its top-level `&&` / `||` (and, if a piece is still too long, at any
    of those places); continuation lines are indented two levels deeper. A line with no such place to break (one long name) stays as it is."""
    tokens = list(_lark().lex(source.text, dont_ignore=True))
    out: list[str] = []
    line: list[str] = []
    depth = 0
    paren = 0
    pending_single: list[int] = []  # paren-less for bodies: the depth at which each one ends
    prev: Token | None = None
    newlines_before = 0
    for_header_paren: list[int] = []
    after_for_header = False

    def flush() -> None:
        nonlocal line
        text = "".join(line).rstrip()
        if text:
            indent = INDENT * (depth + len(pending_single))
            out.extend(_wrap(text, indent, line_length))
        line = []

    def blank() -> None:
        if out and out[-1] != "":
            out.append("")

    i = 0
    while i < len(tokens):
        tok = tokens[i]
        i += 1
        if tok.type == "WS":
            newlines_before = str(tok).count("\n")
            continue
        kind = tok.type
        text = str(tok)
        if kind in ("LINE_COMMENT", "BLOCK_COMMENT"):
            if not line and newlines_before == 0 and prev is not None and out and \
                    prev.type in ("SEMICOLON", "LBRACE", "RBRACE") and "\n" not in text:
                k = len(out) - 1
                while k > 0 and out[k] == "":
                    k -= 1
                out[k] += ("  " if kind == "LINE_COMMENT" else " ") + text  # a trailing comment stays put
                prev = tok
                continue
            if line and newlines_before == 0:
                line.append("  " + text if kind == "LINE_COMMENT" else " " + text)
                if kind == "LINE_COMMENT":
                    flush()
            else:
                flush()
                if newlines_before >= 2:
                    blank()
                if kind == "BLOCK_COMMENT" and "\n" in text:
                    out.append(INDENT * (depth + len(pending_single)) + text)
                else:
                    line.append(text)
                    if kind == "LINE_COMMENT":
                        flush()
            newlines_before = 0
            prev = tok
            continue
        if after_for_header:
            after_for_header = False
            if kind != "LBRACE":
                flush()
                pending_single.append(depth)
        if not line and newlines_before >= 2 and out and prev is not None and prev.type in ("SEMICOLON", "RBRACE",
                                                                                            "LINE_COMMENT",
                                                                                            "BLOCK_COMMENT"):
            blank()
        newlines_before = 0
        if kind == "LBRACE":
            line.append(" {" if line else "{")
            flush()
            depth += 1
        elif kind == "RBRACE":
            flush()
            depth = max(0, depth - 1)
            line.append("}")
            flush()
            _close_singles(pending_single, depth)
            if depth == 0:
                blank()
        elif kind == "SEMICOLON":
            line.append(";")
            if paren == 0:
                flush()
                _close_singles(pending_single, depth)
            else:
                line.append(" ")
        elif kind == "COMMA":
            line.append(", ")
        elif kind == "LPAR":
            if prev is not None and prev.type == "FOR":
                line.append(" (")
                for_header_paren.append(paren)
            elif prev is not None and prev.type == "NAME":
                line.append("(")  # a call
            else:
                if line and not line[-1].endswith((" ", "(", "[", "!")) and not _is_unary_tail(line):
                    line.append(" ")
                line.append("(")
            paren += 1
        elif kind == "RPAR":
            _strip(line)
            line.append(")")
            paren -= 1
            if for_header_paren and for_header_paren[-1] == paren:
                for_header_paren.pop()
                after_for_header = True
        elif kind in ("LSQB", "RSQB", "DOT"):
            _strip(line) if kind != "LSQB" or (prev is not None and prev.type != "BASETYPE") else None
            if kind == "LSQB" and prev is not None and prev.type == "BASETYPE":
                _strip(line)
            line.append(text)
        elif kind == "INCDEC":
            _strip(line)
            line.append(text)
        elif kind == "ADD_OP" and (prev is None or prev.type in OPENERS_BEFORE_UNARY):
            if line and not line[-1].endswith((" ", "(", "[", "!")):
                line.append(" ")
            line.append(text)  # unary: no space after
        elif kind == "BANG":
            if line and not line[-1].endswith((" ", "(", "[", "!")):
                line.append(" ")
            line.append("!")
        elif kind in BINARY or kind == "ADD_OP":
            _strip(line)
            line.append(f" {text} ")
        else:
            if line and not line[-1].endswith((" ", "(", "[", ".", "!")) and not _is_unary_tail(line):
                line.append(" ")
            line.append(text)
        prev = tok
    flush()
    while out and out[-1] == "":
        out.pop()
    return "\n".join(out) + "\n"


def _is_unary_tail(line: list[str]) -> bool:
    return bool(line) and line[-1] in ("-", "+") and (len(line) == 1 or line[-2].endswith((" ", "(", "[")))


def _strip(line: list[str]) -> None:
    if line:
        line[-1] = line[-1].rstrip(" ")


def _close_singles(pending: list[int], depth: int) -> None:
    while pending and pending[-1] == depth:
        pending.pop()


def _breaks(text: str) -> tuple[list[int], list[int], list[int]]:
    """Where a line may break: after the commas of its outermost brackets, and before its `&&` / `||` outside
    any bracket (offsets of the first character of the next piece). Nothing inside a comment."""
    commas: list[int] = []
    ops: list[int] = []
    level = 0
    outer = 1 << 30  # the shallowest bracket level that holds a comma
    found: list[tuple[int, int]] = []
    i = 0
    while i < len(text):
        c = text[i]
        if text.startswith("//", i):
            break
        if text.startswith("/*", i):
            j = text.find("*/", i + 2)
            i = len(text) if j < 0 else j + 2
            continue
        if c in "([":
            level += 1
        elif c in ")]":
            level -= 1
        elif c == "," and level >= 1 and text.startswith(", ", i):
            found.append((level, i + 2))
            outer = min(outer, level)
        elif level == 0 and text.startswith((" && ", " || "), i):
            ops.append(i + 1)
        i += 1
    commas = [pos for lv, pos in found if lv == outer]
    return commas, ops, sorted([pos for _, pos in found] + ops)


def _wrap(text: str, indent: str, width: int) -> list[str]:
    """One logical line as one or more physical lines under ``width`` where there are places to break."""
    if len(indent) + len(text) <= width:
        return [indent + text]
    commas, ops, every = _breaks(text)
    points = commas or ops
    if not points:
        return [indent + text]
    lines = _fill(text, indent, width, points)
    if any(len(ln) > width for ln in lines) and len(every) > len(points):
        lines = _fill(text, indent, width, every)  # a piece still too long: break inner lists too
    return lines


def _fill(text: str, indent: str, width: int, points: list[int]) -> list[str]:
    """Greedy filling: each physical line takes as many pieces (between break points) as fit."""
    cont = indent + 2 * INDENT
    lines: list[str] = []
    start = 0
    last = 0  # the last break point that still fits on the current line
    prefix = indent
    for p in points + [len(text)]:
        if len(prefix) + len(text[start:p].rstrip()) > width and last > start:
            lines.append(prefix + text[start:last].rstrip())
            start = last
            prefix = cont
        last = p
    lines.append(prefix + text[start:].rstrip())
    return lines
