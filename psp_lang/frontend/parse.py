"""Parsing: .psp source text in, an AST (astnodes.Program) and syntax diagnostics out.

Lark's LALR parser is driven token by token so that several syntax errors in one
file can be reported: on an error the parser either inserts a missing ';' or
skips to the end of the statement and resumes from the last checkpoint.
"""

from __future__ import annotations

import functools
from importlib import resources
from pathlib import Path
from typing import Any

from lark import Lark, Token, Transformer, Tree, v_args
from lark.exceptions import UnexpectedCharacters, UnexpectedInput, UnexpectedToken

from .. import diagnostics as D
from ..source import SourceFile, Span
from . import ast as A

MAX_SYNTAX_ERRORS = 25

TOKEN_WORDS = {
    "NAME": "a name", "INT": "an integer", "FLOAT": "a number", "BASETYPE": "a type",
    "TRUE": "'True'", "FALSE": "'False'", "SEMICOLON": "';'", "COMMA": "','", "LPAR": "'('",
    "RPAR": "')'", "LSQB": "'['", "RSQB": "']'", "LBRACE": "'{'", "RBRACE": "'}'", "DOT": "'.'",
    "ASSIGN_OP": "'='", "EQ_OP": "'=='", "REL_OP": "a comparison", "ADD_OP": "'-'",
    "MUL_OP": "'*', '/' or '%'", "INCDEC": "'++' or '--'", "STEP_OP": "'+=' or '-='",
    "COMPOUND_OP": "'*=' or '/='", "BANG": "'!'", "FOR": "'for'", "RETURN": "'return'",
    "__ANON_0": "'||'", "__ANON_1": "'&&'", "$END": "end of file",
}
# The order in which expected tokens are listed: the most helpful first.
_EXPECT_ORDER = ["SEMICOLON", "RPAR", "RSQB", "RBRACE", "LBRACE", "LPAR", "COMMA", "ASSIGN_OP", "NAME",
                 "BASETYPE", "INT", "FLOAT", "RETURN", "FOR"]


class _KeepTerminals:
    """A no-op post-lexer whose only job is to keep terminals the grammar never uses."""

    always_accept = ("RESERVED", "BAD_CHAR")

    def process(self, stream: Any) -> Any:
        return stream


def grammar_text() -> str:
    """The grammar shipped in the wheel, or the repository's grammar/ in a source checkout."""
    shipped = resources.files("psp_lang.frontend").joinpath("psp.lark")
    if shipped.is_file():
        return shipped.read_text(encoding="utf-8")
    return (Path(__file__).resolve().parents[2] / "grammar" / "psp.lark").read_text(encoding="utf-8")


@functools.cache
def _lark() -> Lark:
    return Lark(grammar_text(), parser="lalr", lexer="basic", propagate_positions=True,
                maybe_placeholders=True, postlex=_KeepTerminals(), cache=False)


def _tok_span(tok: Token) -> Span:
    return Span(tok.line or 1, tok.column or 1, tok.end_line or 1, tok.end_column or 1,
                tok.start_pos or 0, tok.end_pos or 0)


def parse(source: SourceFile) -> tuple[A.Program | None, list[D.Diagnostic]]:
    """Parse a whole file. Returns the AST (None when there were syntax errors) and the errors."""
    text = source.text
    pre = _prescan(source)
    if pre:
        return None, pre
    try:
        tokens = list(_lark().lex(text))
    except UnexpectedCharacters as e:  # not expected: BAD_CHAR catches stray characters
        pos = e.pos_in_stream or 0
        return None, [D.unexpected_character(source.span(pos, pos + 1), text[pos:pos + 1])]
    if not tokens:
        return None, [D.empty_file(source.span(0, 0))]
    tree, errors = _drive(source, tokens)
    if tree is None:
        return None, errors
    builder = _AstBuilder()
    program = builder.transform(tree)
    if builder.errors:
        return None, errors + builder.errors
    return program, errors  # errors here were all repaired (a ';' inserted): the tree is whole


def _prescan(source: SourceFile) -> list[D.Diagnostic]:
    """Comments are checked by hand: an unterminated '/*' is an error at its start."""
    text = source.text
    i, n = 0, len(text)
    while i < n:
        j = text.find("/", i)
        if j < 0 or j + 1 >= n:
            break
        nxt = text[j + 1]
        if nxt == "/":
            k = text.find("\n", j)
            i = n if k < 0 else k + 1
        elif nxt == "*":
            k = text.find("*/", j + 2)
            if k < 0:
                return [D.unterminated_comment(source.span(j, j + 2))]
            i = k + 2
        else:
            i = j + 1
    return []


def _describe(tok: Token) -> str:
    if tok.type == "$END":
        return "end of file"
    if tok.type in ("NAME",):
        return f"name '{tok}'"
    if tok.type in ("INT", "FLOAT"):
        return f"number '{tok}'"
    return f"'{tok}'"


def _expected_words(accepts: set[str]) -> list[str]:
    names = sorted(accepts, key=lambda t: (_EXPECT_ORDER.index(t) if t in _EXPECT_ORDER else 99, t))
    words: list[str] = []
    for t in names:
        w = TOKEN_WORDS.get(t)
        if w and w not in words:
            words.append(w)
    return words[:6]


def _drive(source: SourceFile, tokens: list[Token]) -> tuple[Tree | None, list[D.Diagnostic]]:
    parser = _lark()
    ip = parser.parse_interactive("")
    errors: list[D.Diagnostic] = []
    repaired_only = True
    checkpoint = ip.copy()
    i = 0
    prev: Token | None = None
    last_error = -1
    while i < len(tokens):
        tok = tokens[i]
        try:
            ip.feed_token(tok)
        except UnexpectedToken:
            if len(errors) >= MAX_SYNTAX_ERRORS:
                break
            diag, ip_fixed = _diagnose(source, ip, tok, prev, tokens, i)
            if i != last_error:
                errors.append(diag)
            if ip_fixed is not None:  # a ';' was inserted and the token accepted
                ip = ip_fixed
                prev = tok
                i += 1
                continue
            repaired_only = False
            ip = checkpoint.copy()
            resume = _skip_statement(tokens, i)
            if resume == i and i == last_error:
                resume = i + 1  # the checkpoint rejects this token too: drop it
            last_error = i
            i = resume
            prev = tokens[i - 1] if i > 0 else None
            continue
        if tok.type in ("SEMICOLON", "LBRACE", "RBRACE"):
            checkpoint = ip.copy()
        prev = tok
        i += 1
    if len(errors) >= MAX_SYNTAX_ERRORS or i < len(tokens):
        return None, errors
    try:
        end = Token("$END", "", len(source.text), source.line_count, len(source.line_text(source.line_count)) + 1)
        tree = ip.feed_eof(end)
    except UnexpectedInput:
        if not errors:
            errors.append(_eof_error(source, tokens, ip))
        return None, errors
    return (tree if repaired_only else None), errors


def _eof_error(source: SourceFile, tokens: list[Token], ip: Any) -> D.Diagnostic:
    stack: list[Token] = []
    for t in tokens:
        if t.type == "LBRACE":
            stack.append(t)
        elif t.type == "RBRACE" and stack:
            stack.pop()
    if stack:
        return D.unclosed_brace(_tok_span(stack[-1]))
    last = tokens[-1]
    sp = _tok_span(last)
    after = Span(sp.end_line, sp.end_col, sp.end_line, sp.end_col + 1, sp.end, sp.end + 1)
    return D.unexpected_eof(after, _expected_words(set(ip.accepts())))


def _diagnose(source: SourceFile, ip: Any, tok: Token, prev: Token | None,
              tokens: list[Token], i: int) -> tuple[D.Diagnostic, Any]:
    """The diagnostic for an unexpected token, and a repaired parser if inserting ';' fixes it."""
    span = _tok_span(tok)
    if tok.type == "RESERVED":
        return D.reserved_keyword(span, str(tok)), None
    if tok.type == "BAD_CHAR":
        if str(tok) == "?":
            return D.conditional_operator(span), None
        return D.unexpected_character(span, str(tok)), None
    accepts = set(ip.accepts())
    if "SEMICOLON" in accepts and prev is not None:
        trial = ip.copy()
        semi = Token("SEMICOLON", ";", prev.end_pos, prev.end_line, prev.end_column)
        try:
            trial.feed_token(semi)
            trial.feed_token(tok)
        except UnexpectedToken:
            trial = None
        ps = _tok_span(prev)
        at = Span(ps.end_line, ps.end_col, ps.end_line, ps.end_col + 1, ps.end, ps.end + 1)
        if trial is not None or tok.line != prev.line:
            return D.missing_semicolon(at, str(prev)), trial
    if tok.type == "RBRACE" and not _brace_open_before(tokens, i):
        return D.unmatched_close(span), None
    if tok.type in ("STEP_OP", "COMPOUND_OP", "INCDEC") and "ASSIGN_OP" in accepts:
        return D.bad_assign_op(span, str(tok)), None
    return D.unexpected_token(span, _describe(tok), _expected_words(accepts)), None


def _brace_open_before(tokens: list[Token], i: int) -> bool:
    depth = 0
    for t in tokens[:i]:
        if t.type == "LBRACE":
            depth += 1
        elif t.type == "RBRACE":
            depth -= 1
    return depth > 0


def _skip_statement(tokens: list[Token], i: int) -> int:
    """Index of the token after the end of the broken statement (a ';' or a balanced '{...}')."""
    depth = 0
    n = len(tokens)
    while i < n:
        t = tokens[i].type
        if t == "LBRACE":
            depth += 1
        elif t == "RBRACE":
            if depth == 0:
                return i  # resume at the enclosing block's '}'
            depth -= 1
            if depth == 0:
                return i + 1
        elif t == "SEMICOLON" and depth == 0:
            return i + 1
        i += 1
    return n


def _span(meta: Any) -> Span:
    if getattr(meta, "empty", True):
        return Span(1, 1, 1, 1, 0, 0, True)
    return Span(meta.line, meta.column, meta.end_line, meta.end_column, meta.start_pos, meta.end_pos)


def _present(items: Any) -> tuple[Any, ...]:
    return tuple(x for x in items if x is not None)


@v_args(meta=True)
class _AstBuilder(Transformer):  # type: ignore[type-arg]
    """Lark tree -> AST. Records (never raises) the few errors only visible here."""

    def __init__(self) -> None:
        super().__init__()
        self.errors: list[D.Diagnostic] = []

    def start(self, meta: Any, items: list[Any]) -> A.Program:
        return A.Program(tuple(items), _span(meta))

    def function(self, meta: Any, items: list[Any]) -> A.Function:
        ret, name, *rest = items
        body = rest[-1]
        return A.Function(ret, str(name), _present(rest[:-1]), body, _span(meta), _tok_span(name))

    def param(self, meta: Any, items: list[Any]) -> A.Param:
        ty, name = items
        return A.Param(ty, str(name), _span(meta), _tok_span(name))

    def type(self, meta: Any, items: list[Any]) -> A.TypeRef:
        base, dims = items
        return A.TypeRef(str(base), dims, _span(meta))

    def dims(self, meta: Any, items: list[Any]) -> tuple[int | None, ...]:
        return tuple(items)

    def dim(self, meta: Any, items: list[Any]) -> A.Expr:
        return items[0]  # type: ignore[no-any-return]

    def dim_open(self, meta: Any, items: list[Any]) -> None:
        return None

    def block(self, meta: Any, items: list[Any]) -> A.Block:
        return A.Block(tuple(items), _span(meta))

    def decl(self, meta: Any, items: list[Any]) -> A.VarDecl:
        ty, name, op, value = items
        return A.VarDecl(ty, str(name), value, op is not None and str(op) == "~", _span(meta), _tok_span(name))

    def assign(self, meta: Any, items: list[Any]) -> A.Assign:
        (name, indices, name_span), op, value = items
        return A.Assign(name, indices, str(op), value, _span(meta), name_span)

    def lvalue(self, meta: Any, items: list[Any]) -> tuple[str, tuple[A.Expr, ...], Span]:
        name, *indices = items
        return str(name), tuple(indices), _tok_span(name)

    def for_loop(self, meta: Any, items: list[Any]) -> A.For:
        (declared, var, var_span, start), cond, (step_var, step_var_span, op, step), body = items
        if step_var != var:
            self.errors.append(D.loop_condition(step_var_span, var))
        head_span = _span(meta)
        if getattr(body, "span", None) is not None:
            head_span = Span(head_span.line, head_span.col, cond.span.end_line, cond.span.end_col,
                             head_span.start, cond.span.end)
        return A.For(var, declared, var_span, start, cond, op, step, body, _span(meta), head_span)

    def for_init(self, meta: Any, items: list[Any]) -> tuple[bool, str, Span, A.Expr]:
        ty, name, op, value = items
        if str(op) != "=":
            self.errors.append(D.bad_assign_op(_tok_span(op), str(op)))
        if ty is not None and str(ty) != "int":
            self.errors.append(D.type_mismatch(_tok_span(ty), "loop variable", "int", str(ty)))
        return ty is not None, str(name), _tok_span(name), value

    def step_post(self, meta: Any, items: list[Any]) -> tuple[str, Span, str, A.Expr]:
        name, op = items
        return self._unit_step(meta, name, op)

    def step_pre(self, meta: Any, items: list[Any]) -> tuple[str, Span, str, A.Expr]:
        op, name = items
        return self._unit_step(meta, name, op)

    def _unit_step(self, meta: Any, name: Token, op: Token) -> tuple[str, Span, str, A.Expr]:
        one = A.Num(1, True, _tok_span(op).as_synthetic())
        return str(name), _tok_span(name), "+=" if str(op) == "++" else "-=", one

    def step_by(self, meta: Any, items: list[Any]) -> tuple[str, Span, str, A.Expr]:
        name, op, value = items
        return str(name), _tok_span(name), str(op), value

    def return_stmt(self, meta: Any, items: list[Any]) -> A.Return:
        return A.Return(items[0], _span(meta))

    # expressions
    def or_(self, meta: Any, items: list[Any]) -> A.Binary:
        sp = _span(meta)
        return A.Binary("||", items[0], items[1], sp, sp)

    def and_(self, meta: Any, items: list[Any]) -> A.Binary:
        sp = _span(meta)
        return A.Binary("&&", items[0], items[1], sp, sp)

    def compare(self, meta: Any, items: list[Any]) -> A.Binary:
        left, op, right = items
        return A.Binary(str(op), left, right, _span(meta), _tok_span(op))

    arith = compare

    def unary_op(self, meta: Any, items: list[Any]) -> A.Unary:
        op, operand = items
        return A.Unary(str(op), operand, _span(meta))

    def not_(self, meta: Any, items: list[Any]) -> A.Unary:
        return A.Unary("!", items[0], _span(meta))

    def index(self, meta: Any, items: list[Any]) -> A.Index:
        base, *indices = items
        return A.Index(base, tuple(indices), _span(meta))

    def member(self, meta: Any, items: list[Any]) -> A.Member:
        base, name = items
        return A.Member(base, str(name), None, _span(meta), _tok_span(name))

    def method(self, meta: Any, items: list[Any]) -> A.Member:
        base, name, *args = items
        return A.Member(base, str(name), _present(args), _span(meta), _tok_span(name))

    def float_lit(self, meta: Any, items: list[Any]) -> A.Num:
        return A.Num(float(items[0]), False, _span(meta))

    def int_lit(self, meta: Any, items: list[Any]) -> A.Num:
        text = str(items[0])  # a huge literal stands for 10**100 (Python refuses int() on > 4300 digits);
        return A.Num(int(text) if len(text) <= 100 else 10**100, True, _span(meta))  # elaborate rejects both

    def true_lit(self, meta: Any, items: list[Any]) -> A.BoolLit:
        return A.BoolLit(True, _span(meta))

    def false_lit(self, meta: Any, items: list[Any]) -> A.BoolLit:
        return A.BoolLit(False, _span(meta))

    def name(self, meta: Any, items: list[Any]) -> A.Name:
        return A.Name(str(items[0]), _span(meta))

    def call(self, meta: Any, items: list[Any]) -> A.Call:
        name, *args = items
        return A.Call(str(name), _present(args), _span(meta), _tok_span(name))
