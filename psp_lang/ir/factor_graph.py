"""The backend: an IR in, the paper's factor graph out (JSON or Graphviz DOT), and back.

A graph node stands for each IR operation; those that touch a random value are
the graphical model's nodes (``"random": true``), with edges from the nodes they
read. A boolean node whose inputs are all boolean carries its conditional
probability table; continuous nodes keep their inputs for the inference phase.
Deterministic nodes are kept too (marked ``"random": false``) so that the
runtime can evaluate a compiled graph without the compiler.
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Callable
from importlib import resources
from typing import Any

from .. import diagnostics as D
from .._gc import paused
from ..source import Span
from .program import CONST, DRAWS, LEVEL_NAMES, RANDOM, IRProgram, Node, ParamInfo

FORMAT = "pspc-factor-graph"
VERSION = 1
_LOGIC: dict[str, Callable[..., bool]] = {"and": lambda a, b: a and b, "or": lambda a, b: a or b, "not": lambda a: not a,
          "eq": lambda a, b: a == b, "ne": lambda a, b: a != b}
_LEVELS = {v: k for k, v in LEVEL_NAMES.items()}


def schema() -> dict[str, Any]:
    text = resources.files("psp_lang.ir").joinpath("factor_graph.schema.json").read_text(encoding="utf-8")
    return json.loads(text)  # type: ignore[no-any-return]


def _span_json(s: Span) -> list[int]:
    return [s.line, s.col, s.end_line, s.end_col]


def to_json_obj(ir: IRProgram) -> dict[str, Any]:
    nodes = ir.nodes
    out_nodes = []
    edges = []
    spans: dict[Span, list[int]] = {}  # unrolled nodes share their statement's span
    for n in nodes:
        sp = spans.get(n.span)
        if sp is None:
            sp = spans[n.span] = _span_json(n.span)
        d: dict[str, Any] = {"id": n.id, "op": n.op, "type": n.type, "level": LEVEL_NAMES[n.level],
                             "random": n.level == RANDOM, "inputs": list(n.args), "span": sp, "ctx": n.ctx}
        if n.label:
            d["label"] = n.label
        if n.op == "const":
            d["value"] = n.attr
        elif n.op == "param":
            assert isinstance(n.attr, tuple)
            d["param"] = n.attr[0]
            d["index"] = n.attr[1]
        elif n.op == "elem":
            d["component"] = n.attr
        elif n.op == "mvn":
            d["dim"] = n.attr
        if n.level == RANDOM:
            for a in n.args:
                if nodes[a].level == RANDOM:
                    edges.append([a, n.id])
            if n.op in _LOGIC and all(nodes[a].type == "bool" for a in n.args):
                d["cpt"] = _cpt(n)
        out_nodes.append(d)
    return {
        "format": FORMAT,
        "version": VERSION,
        "source": ir.source_name,
        "entry": ir.entry,
        "params": [{"name": p.name, "type": p.base, "shape": list(p.shape), "value": p.value,
                    "span": _span_json(p.span)} for p in ir.params],
        "contexts": [[[k, v] for k, v in c] for c in ir.contexts],
        "nodes": out_nodes,
        "edges": edges,
        "output": ir.output,
    }


def _cpt(n: Node) -> dict[str, Any]:
    """Pr(node = True | inputs): one row per assignment of the (boolean) inputs."""
    f = _LOGIC[n.op]
    rows = []
    for combo in itertools.product([False, True], repeat=len(n.args)):
        rows.append([*combo, 1.0 if f(*combo) else 0.0])
    return {"parents": list(n.args), "rows": rows}


def to_json(ir: IRProgram) -> str:
    """Deterministic JSON: sorted keys, one node per line; identical bytes for the same source."""
    with paused():
        obj = to_json_obj(ir)
    head = {k: v for k, v in obj.items() if k not in ("nodes", "edges", "contexts")}
    parts = ["{"]
    for k in sorted(obj):
        if k == "nodes":
            # one encoder call for all nodes; a node object never contains '},{"', so the
            # split between nodes is exact
            body = json.dumps(obj["nodes"], sort_keys=True, separators=(",", ":"))[1:-1].replace('},{"', '},\n{"')
            parts.append(f'"nodes": [\n{body}\n],')
        elif k in ("edges", "contexts"):
            parts.append(f'"{k}": {json.dumps(obj[k], separators=(",", ":"))},')
        else:
            parts.append(f'"{k}": {json.dumps(head[k], sort_keys=True)},')
    parts[-1] = parts[-1].rstrip(",")
    parts.append("}")
    return "\n".join(parts) + "\n"


def from_json_obj(obj: dict[str, Any], name: str = "<graph>") -> IRProgram:
    """Rebuild the IR from a graph produced by to_json (a robot can carry it without the compiler)."""
    def bad(msg: str) -> D.CompileError:
        return D.CompileError([D.input_error(name, f"not a pspc factor graph: {msg}")], None)

    if not isinstance(obj, dict) or obj.get("format") != FORMAT:
        raise bad("missing \"format\": \"pspc-factor-graph\"")
    if obj.get("version") != VERSION:
        raise bad(f"version {obj.get('version')!r} is not supported (this pspc reads version {VERSION})")
    try:
        params = [ParamInfo(p["name"], p["type"], tuple(p["shape"]), _span(p["span"]), p.get("value"))
                  for p in obj["params"]]
        contexts = [tuple((str(k), int(v)) for k, v in c) for c in obj["contexts"]]
        nodes: list[Node] = []
        for i, d in enumerate(obj["nodes"]):
            if d["id"] != i:
                raise bad(f"node {i} has id {d['id']}")
            op = d["op"]
            args = tuple(int(a) for a in d["inputs"])
            if any(a >= i or a < 0 for a in args):
                raise bad(f"node {i} reads a node that does not come before it")
            if op == "const":
                attr: object = d["value"]
                if d["type"] == "double":
                    attr = float(attr)  # type: ignore[arg-type]
            elif op == "param":
                attr = (d["param"], d["index"])
            elif op == "elem":
                attr = int(d["component"])
            elif op == "mvn":
                attr = int(d["dim"])
            else:
                attr = None
            level = _LEVELS[d["level"]]
            witness = -1 if level == CONST else (i if op in DRAWS or op == "param" else
                                                 next((nodes[a].witness for a in args if nodes[a].level == level), i))
            nodes.append(Node(i, op, d["type"], args, level, attr, _span(d["span"]), int(d["ctx"]), witness,
                              d.get("label", "")))
        out = int(obj["output"])
        if not 0 <= out < len(nodes):
            raise bad("the output is not a node")
    except (KeyError, TypeError, ValueError) as e:
        raise bad(f"{type(e).__name__}: {e}") from None
    return IRProgram(str(obj.get("source", name)), str(obj["entry"]), params, nodes, out, contexts)


def _span(v: list[int]) -> Span:
    return Span(int(v[0]), int(v[1]), int(v[2]), int(v[3]), 0, 0)


def to_dot(ir: IRProgram) -> str:
    """Graphviz DOT of the graphical model: the random nodes and the edges between them."""
    lines = [f'digraph "{ir.entry}" {{', "  rankdir=LR;", '  node [fontname="Helvetica", fontsize=10];']
    for n in ir.nodes:
        if n.level != RANDOM:
            continue
        ctx = ir.context_text(n.ctx)
        label = f"{n.op}" + (f" {n.label}" if n.label else "") + f"\\nline {n.span.line}" + (f", {ctx}" if ctx else "")
        shape = "ellipse" if n.op in DRAWS else ("box" if n.type == "bool" else "oval")
        style = ', style=filled, fillcolor="#ffe6cc"' if n.op in DRAWS else ""
        if n.id == ir.output:
            style = ', style=filled, fillcolor="#cce5ff", peripheries=2'
        lines.append(f'  n{n.id} [label="{label}", shape={shape}{style}];')
    for n in ir.nodes:
        if n.level == RANDOM:
            for a in n.args:
                if ir.nodes[a].level == RANDOM:
                    lines.append(f"  n{a} -> n{n.id};")
    lines.append("}")
    return "\n".join(lines) + "\n"

