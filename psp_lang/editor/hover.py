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


def local_types(ir: IRProgram) -> dict[str, str]:
    """For each variable the compiled IR assigns whole (not element by element): its type there, e.g.
    ``double[2]`` for a vector Gaussian draw. A name compiled to two different types (two functions with a
    local of the same name) is left out rather than guessed."""
    out: dict[str, str] = {}
    clash: set[str] = set()
    for n in ir.nodes:
        if not n.label or "[" in n.label or n.op == "param":
            continue
        if out.setdefault(n.label, n.type) != n.type:
            clash.add(n.label)
    return {k: v for k, v in out.items() if k not in clash}


def param_shapes(fn_params: list[tuple[str, str, int]], values: dict[str, object]) -> dict[str, str]:
    """Parameter types with the lengths of a parameter file filled in (``double[,] x`` -> ``double[300, 2]``).
    ``fn_params`` holds (name, base type, rank); a value whose nesting does not match the rank is skipped."""
    out: dict[str, str] = {}
    for name, base, rank in fn_params:
        v = values.get(name)
        if rank == 0 or v is None:
            continue
        dims: list[int] = []
        for _ in range(rank):
            if not isinstance(v, (list, tuple)):
                break
            dims.append(len(v))
            v = v[0] if v else None
        if len(dims) == rank:
            out[name] = f"{base}[{', '.join(map(str, dims))}]"
    return out


def hover_at(index: Index, info: Randomness, offset: int, types: dict[str, str] | None = None,
             shapes: dict[str, str] | None = None, shapes_from: str = "",
             shapes_function: str = "") -> tuple[str, Span] | None:
    """The hover Markdown at a character offset, and the span it covers; None where there is nothing.

    ``types`` (from ``local_types``) gives locals declared by their first assignment their compiled type;
    ``shapes`` (from ``param_shapes``) gives the parameters of the entry function ``shapes_function`` the
    lengths of the file ``shapes_from``."""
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
    kind = sym.kind
    ty = sym.type
    if sym.inferred:
        ty = (types or {}).get(sym.name, "")
        if not ty:
            kind = D.hover_inferred_kind(sym.kind)
    head = ty if sym.kind == "function" else (f"{ty} {sym.name}" if ty else sym.name)
    lines = [f"```psp\n{head}\n```", f"*{kind}*"]
    if sym.kind == "parameter" and shapes and sym.name in shapes and sym.function == shapes_function:
        lines.append(D.hover_shape_from(shapes[sym.name], shapes_from))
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
    ir = comp.ir
    got = hover_at(build_index(comp.ast), randomness(ir) if ir is not None else {}, offset,
                   local_types(ir) if ir is not None else {})
    return got[0] if got else None
