"""Hover facts: a document's symbol index and IR in, the Markdown an editor shows at an offset out.

Distribution signatures and texts come from ``distributions`` (so a registered family has its hover);
whether a variable is random, and which draws it depends on, comes from the compiled IR.
"""

from __future__ import annotations

from .. import diagnostics as D
from .. import driver
from ..distributions import DRAW_OPS, FAMILIES
from ..ir.program import RANDOM, IRProgram, draw_dependencies
from ..source import SourceFile, Span
from .symbols import Index, build_index

KEYWORDS = ["bool", "int", "double", "for", "return", "True", "False"]
BUILTIN_DOCS = {
    "abs": "abs(x)", "sqrt": "sqrt(x)", "exp": "exp(x)", "log": "log(x)", "sin": "sin(x)", "cos": "cos(x)",
    "tan": "tan(x)", "atan2": "atan2(y, x)", "pow": "pow(x, y)", "min": "min(a, b)", "max": "max(a, b)",
    "floor": "floor(x)", "ceil": "ceil(x)", "len": D.len_doc(),
}

Randomness = dict[str, tuple[bool, list[str]]]  # variable name -> (random?, the draws it depends on)


def dist_docs() -> dict[str, tuple[str, str]]:
    """Each distribution family's call form and description, for hovers and completion."""
    return {name: (f"{name}({', '.join(f.params)})", f.doc) for name, f in FAMILIES.items()}


def randomness(ir: IRProgram) -> Randomness:
    """For each variable name: whether it is random and which draws it depends on."""
    masks = draw_dependencies(ir)
    names: dict[int, str] = {n.id: (n.label.split("[")[0] or n.op) for n in ir.nodes if n.op in DRAW_OPS}
    out: Randomness = {}
    for n in ir.nodes:
        if not n.label:
            continue
        base = n.label.split("[")[0]
        rnd, deps = out.get(base, (False, []))
        if n.level == RANDOM:
            m = masks[n.id]
            ds = sorted({names[i] for i in names if m >> i & 1})
            deps = sorted(set(deps) | set(ds))
            rnd = True
        out[base] = (rnd, deps)
    return out


def hover_at(index: Index, info: Randomness, offset: int) -> tuple[str, Span] | None:
    """The hover Markdown at a character offset, and the span it covers; None where there is nothing."""
    sym, ref = index.at(offset)
    if ref is not None and ref.is_call:
        docs = dist_docs()
        if ref.name in docs:
            sig, text = docs[ref.name]
            return f"```psp\n{sig}\n```\n{text}", ref.span
        if ref.name in BUILTIN_DOCS:
            return f"```psp\n{BUILTIN_DOCS[ref.name]}\n```\nbuilt-in", ref.span
    if sym is None:
        return None
    lines = [f"```psp\n{sym.type if sym.kind == 'function' else sym.type + ' ' + sym.name}\n```", f"*{sym.kind}*"]
    if sym.kind != "function":
        rnd, deps = info.get(sym.name, (False, []))
        if rnd:
            lines.append(D.hover_random(deps))
        elif sym.name in info or sym.kind == "parameter":
            lines.append("deterministic")
    return "\n\n".join(lines), (ref.span if ref else sym.span)


def hover_markdown(source: SourceFile, offset: int) -> str | None:
    """The hover Markdown at an offset of a source text (compiled here, unknown lengths assumed)."""
    comp = driver.compile(source, assume_unknown=True)
    if comp.ast is None:
        return None
    got = hover_at(build_index(comp.ast), randomness(comp.ir) if comp.ir is not None else {}, offset)
    return got[0] if got else None
