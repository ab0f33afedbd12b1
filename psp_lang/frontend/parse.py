"""Parsing: .psp source text in, an AST (astnodes.Program) and syntax diagnostics out.

Lark's LALR parser is driven token by token so that several syntax errors in one
file can be reported: on an error the parser either inserts a missing ';' or
skips to the end of the statement and resumes from the last checkpoint.

Parsing is linear in the input: a checkpoint is a copy of the parser's state stack only
(its depth is the nesting depth, not the length of the file), and once a statement has
been skipped no tree is built any more, since the file has errors anyway. The tree is
turned into the AST without recursion, and long chains of an associative operator
(``x + x + ... + x``) are built as balanced trees so later stages never recurse deeply.
Inputs over the limits below are refused with a located error before the work is done.
"""

from __future__ import annotations

import functools
import math
import sys
from copy import copy
from importlib import resources
from pathlib import Path
from typing import Any

from lark import Lark, Token, Tree
from lark.exceptions import UnexpectedCharacters, UnexpectedInput, UnexpectedToken
from lark.parsers.lalr_interactive_parser import InteractiveParser
from lark.parsers.lalr_parser_state import ParserState
from lark.tree import Meta
from lark.visitors import Transformer_NonRecursive

from .. import diagnostics as D
from ..limits import INT64_MAX
from ..source import MAX_SOURCE_BYTES, SourceFile, Span
from . import ast as A

MAX_SYNTAX_ERRORS = 25
MAX_TOKENS = 500_000  # tokens in one file (about 60,000 statements)
MAX_NESTING = 200  # open parentheses, brackets and braces plus prefix operators ('-', '!') at one point
MAX_TREE_DEPTH = 250  # depth of the syntax tree (nested loops without braces, long non-associative chains)
BALANCE_MIN_TERMS = 64  # chains of + - * && || with at least this many terms are built as balanced trees
INT_MAX = INT64_MAX  # ints are 64-bit machine integers, as in C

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
    text = grammar_text()
    if sys.version_info < (3, 11):  # no possessive quantifier (the comment terminal's '*+') in re before 3.11
        text = text.replace(")*+\\/", ")*\\/")
    return Lark(text, parser="lalr", lexer="basic", propagate_positions=True,
                maybe_placeholders=True, postlex=_KeepTerminals(), cache=False)


def _tok_span(tok: Token) -> Span:
    return Span(tok.line or 1, tok.column or 1, tok.end_line or 1, tok.end_column or 1,
                tok.start_pos or 0, tok.end_pos or 0)


def parse(source: SourceFile) -> tuple[A.Program | None, list[D.Diagnostic]]:
    """Parse a whole file. Returns the AST (None when there were syntax errors) and the errors."""
    text = source.text
    if len(text) > MAX_SOURCE_BYTES:
        return None, [D.source_too_long(source.span(MAX_SOURCE_BYTES, MAX_SOURCE_BYTES + 1), MAX_SOURCE_BYTES)]
    lex_text = source.lexer_text()  # a lone '\r' ends a line here too
    pre = _prescan(source, lex_text)
    if pre:
        return None, pre
    tokens: list[Token] = []
    try:
        for tok in _lark().lex(lex_text):
            tokens.append(tok)
            if len(tokens) > MAX_TOKENS:
                return None, [D.too_many_tokens(_tok_span(tok), MAX_TOKENS)]
    except UnexpectedCharacters as e:  # not expected: BAD_CHAR catches stray characters
        pos = e.pos_in_stream or 0
        return None, [D.unexpected_character(source.span(pos, pos + 1), text[pos:pos + 1])]
    if not tokens:
        return None, [D.empty_file(source.span(0, 0))]
    deep = _check_nesting(tokens)
    if deep:
        return None, deep
    tree, errors = _drive(source, tokens)
    if tree is None:
        return None, errors
    _balance_chains(tree)
    deep = _check_depth(tree)
    if deep:
        return None, errors + deep
    builder = _AstBuilder()
    program = builder.transform(tree)
    if builder.errors:
        return None, errors + builder.errors
    return program, errors  # errors here were all repaired (a ';' inserted): the tree is whole


def _prescan(source: SourceFile, text: str) -> list[D.Diagnostic]:
    """Comments are checked by hand: an unterminated '/*' is an error at its start."""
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
    quiet = copy(ip.parser_state.parse_conf)
    quiet.callbacks = {}

    def light(p: Any) -> Any:
        """A copy that builds no tree: it costs the depth of the stack, not the size of the tree."""
        st = p.parser_state
        state = ParserState(quiet, st.lexer, list(st.state_stack), [None] * len(st.value_stack))
        return InteractiveParser(p.parser, state, p.lexer_thread)

    errors: list[D.Diagnostic] = []
    repaired_only = True
    checkpoint = light(ip)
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
            diag, ip_fixed = _diagnose(source, ip, tok, prev, tokens, i, light)
            if i != last_error:
                errors.append(diag)
            if ip_fixed is not None:  # a ';' was inserted and the token accepted
                ip = ip_fixed
                prev = tok
                i += 1
                continue
            repaired_only = False  # from here on no tree is built: the file has errors
            ip = light(checkpoint)
            resume = _skip_statement(tokens, i)
            if resume == i and i == last_error:
                resume = i + 1  # the checkpoint rejects this token too: drop it
            last_error = i
            i = resume
            prev = tokens[i - 1] if i > 0 else None
            continue
        if tok.type in ("SEMICOLON", "LBRACE", "RBRACE"):
            checkpoint = light(ip)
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
              tokens: list[Token], i: int, light: Any) -> tuple[D.Diagnostic, Any]:
    """The diagnostic for an unexpected token, and the parser repaired (';' inserted, the token
    fed) if inserting ';' fixes it; the insertion is tried on a light copy first."""
    span = _tok_span(tok)
    if tok.type == "RESERVED":
        return D.reserved_keyword(span, str(tok)), None
    if tok.type == "BAD_CHAR":
        if str(tok) == "?":
            return D.conditional_operator(span), None
        return D.unexpected_character(span, str(tok)), None
    accepts = set(ip.accepts())
    if "SEMICOLON" in accepts and prev is not None:
        trial = light(ip)
        semi = Token("SEMICOLON", ";", prev.end_pos, prev.end_line, prev.end_column)
        try:
            trial.feed_token(semi)
            trial.feed_token(tok)
            fixed = True
        except UnexpectedToken:
            fixed = False
        ps = _tok_span(prev)
        at = Span(ps.end_line, ps.end_col, ps.end_line, ps.end_col + 1, ps.end, ps.end + 1)
        if fixed or tok.line != prev.line:
            diag = D.missing_semicolon(at, str(prev))
            if not fixed:
                return diag, None
            ip.feed_token(semi)  # the same steps as on the trial copy, so they succeed
            ip.feed_token(tok)
            return diag, ip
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


_OPENERS = frozenset(("LPAR", "LSQB", "LBRACE"))
_CLOSERS = frozenset(("RPAR", "RSQB", "RBRACE"))
_OPERAND_END = frozenset(("NAME", "INT", "FLOAT", "TRUE", "FALSE", "RPAR", "RSQB"))
_POSTFIX_GOES_ON = frozenset(("NAME", "INT", "FLOAT", "TRUE", "FALSE", "DOT"))


def _check_nesting(tokens: list[Token]) -> list[D.Diagnostic]:
    """Nesting deeper than MAX_NESTING, found on the tokens before any parsing: each open
    bracket is a level until it closes, each prefix '-', '+' or '!' until its operand ends."""
    stack: list[bool] = []  # True: a prefix operator; False: a bracket
    prev = ""
    for tok in tokens:
        t = tok.type
        if t in ("ADD_OP", "BANG") and prev not in _OPERAND_END:
            stack.append(True)
        elif t in _OPENERS:
            stack.append(False)
        elif t not in _POSTFIX_GOES_ON:
            while stack and stack[-1]:
                stack.pop()
            if t in _CLOSERS and stack:
                stack.pop()
        if len(stack) > MAX_NESTING:
            return [D.nesting_too_deep(_tok_span(tok), MAX_NESTING)]
        prev = t
    return []


def _chain_kind(t: Any) -> str | None:
    """The associative operator class of a binary node of the Lark tree, if it has one."""
    if not isinstance(t, Tree):
        return None
    if t.data in ("or_", "and_"):
        return str(t.data)
    if t.data == "arith":
        op = str(t.children[1])
        return "add" if op in ("+", "-") else "mul" if op == "*" else None
    return None


def _balance_chains(tree: Tree) -> None:
    """Rebuild, in place, each left-deep chain of one associative operator class with at least
    BALANCE_MIN_TERMS terms as a balanced tree: ``a - b + c - d`` becomes ``(a - b) + (c - d)``.
    The value is the same (for doubles up to rounding order); the depth is log2 of the length.
    Shorter chains, the usual case, are left exactly as written."""
    stack: list[Any] = [tree]
    while stack:
        node = stack.pop()
        if not isinstance(node, Tree):
            continue
        kind = _chain_kind(node)
        if kind is None:
            stack.extend(node.children)
            continue
        spine = [node]
        while _chain_kind(spine[-1].children[0]) == kind:
            spine.append(spine[-1].children[0])
        # terms[i] = (operator token before term i, or None for the first; operand)
        terms: list[tuple[Any, Any]] = [(None, spine[-1].children[0])]
        for n in reversed(spine):
            terms.append((n.children[1], n.children[2]) if kind in ("add", "mul") else (None, n.children[1]))
        stack.extend(operand for _, operand in terms)
        if len(terms) >= BALANCE_MIN_TERMS:
            top = _balanced(kind, terms, 0, len(terms))
            node.data, node.children, node._meta = top.data, top.children, top.meta


def _balanced(kind: str, terms: list[tuple[Token | None, Any]], lo: int, hi: int) -> Any:
    """terms[lo:hi] as a balanced tree; for '+'/'-' the signs are taken relative to terms[lo]
    (depth log2(hi - lo), so the recursion is shallow)."""
    if hi - lo == 1:
        return terms[lo][1]
    mid = (lo + hi) // 2
    left, right = _balanced(kind, terms, lo, mid), _balanced(kind, terms, mid, hi)
    first_meta, last_meta = _container(terms[lo][1]), _container(terms[hi - 1][1])
    meta = Meta()
    meta.empty = False
    meta.line, meta.column, meta.start_pos = first_meta[:3]
    meta.end_line, meta.end_column, meta.end_pos = last_meta[3:]
    if kind in ("or_", "and_"):
        return Tree(kind, [left, right], meta)
    op = terms[mid][0]
    assert op is not None
    if kind == "add":
        negative = (str(op) == "-") != (str(terms[lo][0] or "+") == "-")
        op = Token.new_borrow_pos("ADD_OP", "-" if negative else "+", op)
    return Tree("arith", [left, op, right], meta)


def _container(t: Any) -> tuple[int, int, int, int, int, int]:
    """Where an operand starts and ends, its parentheses included."""
    if isinstance(t, Token):
        return (t.line, t.column, t.start_pos, t.end_line, t.end_column, t.end_pos)  # type: ignore[return-value]
    m = t.meta
    return (getattr(m, "container_line", m.line), getattr(m, "container_column", m.column),
            getattr(m, "container_start_pos", m.start_pos), getattr(m, "container_end_line", m.end_line),
            getattr(m, "container_end_column", m.end_column), getattr(m, "container_end_pos", m.end_pos))


def _check_depth(tree: Tree) -> list[D.Diagnostic]:
    """A syntax tree deeper than MAX_TREE_DEPTH (after balancing) is refused at its deepest
    construct over the limit, so later stages, which recurse on the tree, stay far from
    Python's recursion limit."""
    stack: list[tuple[Tree, int]] = [(tree, 1)]
    pop, push = stack.pop, stack.append
    while stack:
        node, depth = pop()
        if depth > MAX_TREE_DEPTH:
            return [D.expression_too_deep(_span(node.meta), MAX_TREE_DEPTH)]
        depth += 1
        for c in node.children:
            if type(c) is Tree:
                push((c, depth))
    return []


def _span(meta: Any) -> Span:
    if getattr(meta, "empty", True):
        return Span(1, 1, 1, 1, 0, 0, True)
    return Span(meta.line, meta.column, meta.end_line, meta.end_column, meta.start_pos, meta.end_pos)


def _present(items: Any) -> tuple[Any, ...]:
    return tuple(x for x in items if x is not None)


class _AstBuilder(Transformer_NonRecursive):  # type: ignore[type-arg]
    """Lark tree -> AST, without recursion. Records (never raises) the few errors only visible here.
    Each rule's method takes the node's meta and its children, already turned into AST."""

    __visit_tokens__ = False  # tokens stay tokens

    def __init__(self) -> None:
        super().__init__()
        self.errors: list[D.Diagnostic] = []

    def _call_userfunc(self, tree: Any, new_children: Any = None) -> Any:
        # called directly (not through lark's v_args wrappers, which are rebuilt on every call)
        return getattr(self, tree.data)(tree.meta, tree.children if new_children is None else new_children)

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
        value = float(items[0])
        if math.isinf(value):
            self.errors.append(D.float_literal_overflow(_span(meta), str(items[0])))
            value = 0.0
        return A.Num(value, False, _span(meta))

    def int_lit(self, meta: Any, items: list[Any]) -> A.Num:
        text = str(items[0])
        digits = text.lstrip("0")
        # the length test first: int() refuses strings of thousands of digits
        if len(digits) > len(str(INT_MAX)) or int(text) > INT_MAX:
            self.errors.append(D.int_literal_too_large(_span(meta), text if len(text) <= 40 else text[:20] + "...",
                                                       INT_MAX))
            return A.Num(0, True, _span(meta))
        return A.Num(int(text), True, _span(meta))

    def true_lit(self, meta: Any, items: list[Any]) -> A.BoolLit:
        return A.BoolLit(True, _span(meta))

    def false_lit(self, meta: Any, items: list[Any]) -> A.BoolLit:
        return A.BoolLit(False, _span(meta))

    def name(self, meta: Any, items: list[Any]) -> A.Name:
        return A.Name(str(items[0]), _span(meta))

    def call(self, meta: Any, items: list[Any]) -> A.Call:
        name, *args = items
        return A.Call(str(name), _present(args), _span(meta), _tok_span(name))
