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
import math
from collections.abc import Callable
from importlib import resources
from typing import Any

from .. import diagnostics as D
from .._gc import paused
from ..limits import INT_LIMIT as _INT_LIMIT
from ..source import Span
from .program import (
    ARITH,
    BUILTINS,
    COMPARE,
    CONST,
    DET,
    DRAWS,
    LEVEL_NAMES,
    LOGIC,
    MAX_GRAPH_NODES,
    OPS,
    RANDOM,
    Attr,
    IRProgram,
    Node,
    ParamInfo,
    ParamRef,
)

FORMAT = "pspc-factor-graph"
VERSION = 1
_LOGIC: dict[str, Callable[..., bool]] = {"and": lambda a, b: a and b, "or": lambda a, b: a or b, "not": lambda a: not a,
          "eq": lambda a, b: a == b, "ne": lambda a, b: a != b}
_LEVELS = {v: k for k, v in LEVEL_NAMES.items()}


def schema() -> dict[str, Any]:
    """The JSON schema of a factor graph file."""
    text = resources.files("psp_lang.ir").joinpath("factor_graph.schema.json").read_text(encoding="utf-8")
    return json.loads(text)  # type: ignore[no-any-return]


def _span_json(s: Span) -> list[int]:
    return [s.line, s.col, s.end_line, s.end_col]


def to_json_obj(ir: IRProgram) -> dict[str, Any]:
    """The factor graph of an IR as a JSON-ready dict (nodes, edges, params, contexts)."""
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
            d["param"], d["index"] = n.param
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


_BYTES_PER_NODE = 400  # a generous bound on one node's JSON (they take about 150 bytes)
_TOP_KEYS = {"format", "version", "source", "entry", "params", "contexts", "nodes", "edges", "output"}
_NODE_KEYS = {"id", "op", "type", "level", "random", "inputs", "span", "ctx"}
_NODE_OPTIONAL = {"label", "value", "param", "index", "component", "dim", "cpt"}
_NODE_ALL = _NODE_KEYS | _NODE_OPTIONAL
_NUMERIC = ("int", "double")
_ARITY = {**{op: 2 for op in ARITH + COMPARE + ("and", "or")}, "neg": 1, "not": 1, **BUILTINS,
          "gaussian": 2, "bernoulli": 1, "beta": 2, "gamma": 2, "exponential": 1, "poisson": 1,
          "const": 0, "param": 0, "elem": 1}
_DRAW_TYPE = {"gaussian": "double", "bernoulli": "bool", "beta": "double", "gamma": "double",
              "exponential": "double", "poisson": "int"}


def read_graph(path: str, max_nodes: int = MAX_GRAPH_NODES) -> IRProgram:
    """Read and fully check a compiled graph file (see from_json_obj); sizes are checked before parsing."""
    limit = max(1, max_nodes) * _BYTES_PER_NODE + 2**20
    try:
        with open(path, "rb") as f:
            data = f.read(limit + 1)
    except OSError as e:
        raise D.CompileError([D.graph_unreadable(path, str(e.strerror or e))], None) from None
    count = data.count(b'"op"')
    if count > max_nodes:
        raise D.CompileError([D.graph_too_large(path, count, max_nodes)], None)
    if len(data) > limit:
        raise D.CompileError([D.graph_error(path, None, D.graph_file_too_large(limit))], None)

    def hook(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
        out = dict(pairs)
        if len(out) != len(pairs):
            raise ValueError(D.graph_duplicate_key())
        return out

    try:
        obj = json.loads(data.decode("utf-8"), object_pairs_hook=hook)
    except UnicodeDecodeError:
        raise D.CompileError([D.graph_unreadable(path, D.file_not_utf8())], None) from None
    except json.JSONDecodeError as e:
        raise D.CompileError([D.graph_unreadable(f"{path}:{e.lineno}:{e.colno}", e.msg)], None) from None
    except (ValueError, RecursionError) as e:
        msg = D.graph_too_deep() if isinstance(e, RecursionError) else str(e)
        raise D.CompileError([D.graph_unreadable(path, msg)], None) from None
    return from_json_obj(obj, path, max_nodes, consume=True)


class _Bad(Exception):
    def __init__(self, node: int | None, message: str) -> None:
        super().__init__(message)
        self.node = node
        self.message = message


def _is_int(v: object) -> bool:
    return type(v) is int


def _int_in(v: object, lo: int, hi: int) -> bool:
    return _is_int(v) and lo <= v < hi  # type: ignore[operator]


_SPANS: dict[tuple[int, ...], Span] = {}  # spans repeat across unrolled nodes: build each once


def _span_of(v: object, node: int | None, what: str) -> Span:
    if not (type(v) is list and len(v) == 4 and type(v[0]) is int and type(v[1]) is int and type(v[2]) is int
            and type(v[3]) is int and 0 <= min(v) and max(v) < _INT_LIMIT):
        raise _Bad(node, D.graph_bad_span(what))
    key = (v[0], v[1], v[2], v[3])
    sp = _SPANS.get(key)
    if sp is None:
        if len(_SPANS) > 4096:
            _SPANS.clear()
        sp = _SPANS[key] = Span(v[0], v[1], v[2], v[3], 0, 0)
    return sp


def from_json_obj(obj: Any, name: str = "<graph>", max_nodes: int = MAX_GRAPH_NODES, *,
                  consume: bool = False) -> IRProgram:
    """Rebuild the IR from a graph produced by to_json (a robot can carry it without the compiler).

    Everything is checked before use, against the schema and the IR's typing rules: ops and their
    arities, inputs (earlier nodes only), types per op, finite constants, parameters, contexts and a
    bool output. Levels are recomputed from the ops and inputs; a node whose stored level disagrees
    is rejected. Any violation is a CompileError naming the node. With consume, each node's JSON is
    dropped from obj once read (halves the peak memory of a large graph).
    """
    def bad(msg: str) -> D.CompileError:
        return D.CompileError([D.graph_not_pspc(name, msg)], None)

    if not isinstance(obj, dict) or obj.get("format") != FORMAT:
        raise bad(D.graph_no_format())
    if obj.get("version") != VERSION:
        raise bad(D.graph_version(obj.get("version"), VERSION))
    try:
        ir = _check_graph(obj, max_nodes, consume)
    except _Bad as e:
        raise D.CompileError([D.graph_error(name, e.node, e.message)], None) from None
    if isinstance(ir, int):
        raise D.CompileError([D.graph_too_large(name, ir, max_nodes)], None)
    if not ir.source_name:
        ir.source_name = name
    return ir


def _check_graph(obj: dict[str, Any], max_nodes: int, consume: bool) -> IRProgram | int:
    missing = sorted(_TOP_KEYS - obj.keys())
    if missing:
        raise _Bad(None, D.graph_missing_keys(missing))
    extra = sorted(obj.keys() - _TOP_KEYS)
    if extra:
        raise _Bad(None, D.graph_unknown_key(extra[0]))
    raw_nodes = obj["nodes"]
    if not isinstance(raw_nodes, list):
        raise _Bad(None, D.graph_nodes_not_list())
    if len(raw_nodes) > max_nodes:
        return len(raw_nodes)
    for key in ("source", "entry"):
        if not isinstance(obj[key], str):
            raise _Bad(None, D.graph_not_string(key))
    if not obj["entry"]:
        raise _Bad(None, D.graph_entry_empty())
    params = _check_params(obj["params"])
    contexts = _check_contexts(obj["contexts"])
    edges = obj["edges"]
    if not isinstance(edges, list) or not all(isinstance(e, list) and len(e) == 2 and all(_is_int(x) for x in e)
                                              for e in edges):
        raise _Bad(None, D.graph_bad_edges())
    by_name = {p.name: p for p in params}
    nodes: list[Node] = []
    for i, d in enumerate(raw_nodes):
        nodes.append(_check_node(i, d, nodes, by_name, len(contexts)))
        if consume:
            raw_nodes[i] = None
    out = obj["output"]
    if not _int_in(out, 0, len(nodes)):
        raise _Bad(None, D.graph_bad_output(out, len(nodes)))
    if nodes[out].type != "bool":
        raise _Bad(out, D.graph_output_not_bool(nodes[out].type))
    return IRProgram(obj["source"], obj["entry"], params, nodes, out, contexts)


def _check_params(raw: object) -> list[ParamInfo]:
    if not isinstance(raw, list):
        raise _Bad(None, D.graph_params_not_list())
    params: list[ParamInfo] = []
    seen: set[str] = set()
    for j, p in enumerate(raw):
        where = D.graph_param_where(j)
        if not isinstance(p, dict) or set(p) != {"name", "type", "shape", "value", "span"}:
            raise _Bad(None, D.graph_param_keys(where))
        nm, base, shape, value = p["name"], p["type"], p["shape"], p["value"]
        if not isinstance(nm, str) or not nm or nm in seen:
            raise _Bad(None, D.graph_param_name(where, nm))
        seen.add(nm)
        if base not in ("bool", "int", "double"):
            raise _Bad(None, D.graph_param_type(D.graph_param_where(j, nm), base))
        if not isinstance(shape, list) or not all(_int_in(x, 0, _INT_LIMIT) for x in shape):
            raise _Bad(None, D.graph_param_shape(D.graph_param_where(j, nm)))
        size = 1
        for x in shape:
            size *= x
        if size > _INT_LIMIT:
            raise _Bad(None, D.graph_param_shape_too_large(D.graph_param_where(j, nm), shape))
        if value is not None and not (base == "int" and not shape and _int_in(value, -_INT_LIMIT, _INT_LIMIT)):
            raise _Bad(None, D.graph_param_value(D.graph_param_where(j, nm), value))
        params.append(ParamInfo(nm, base, tuple(shape), _span_of(p["span"], None, where), value))
    return params


def _check_contexts(raw: object) -> list[tuple[tuple[str, int], ...]]:
    if not isinstance(raw, list) or not raw:
        raise _Bad(None, D.graph_contexts_not_list())
    out = []
    for c in raw:
        if not isinstance(c, list) or not all(isinstance(kv, list) and len(kv) == 2 and isinstance(kv[0], str)
                                              and _int_in(kv[1], -_INT_LIMIT, _INT_LIMIT) for kv in c):
            raise _Bad(None, D.graph_bad_context())
        out.append(tuple((k, v) for k, v in c))
    return out


def _check_node(i: int, d: object, nodes: list[Node], params: dict[str, ParamInfo], n_ctx: int) -> Node:
    if type(d) is not dict:
        raise _Bad(i, D.graph_node_not_object())
    keys = d.keys()
    if not (_NODE_KEYS <= keys and keys <= _NODE_ALL):
        missing = sorted(_NODE_KEYS - keys)
        if missing:
            raise _Bad(i, D.graph_missing_keys(missing))
        raise _Bad(i, D.graph_unknown_key(sorted(keys - _NODE_ALL)[0]))
    if d["id"] != i or type(d["id"]) is not int:
        raise _Bad(i, D.graph_node_id(d["id"]))
    op, ty, args = d["op"], d["type"], d["inputs"]
    if op not in OPS:
        raise _Bad(i, D.graph_unknown_op(op))
    if type(args) is not list or not all(type(a) is int for a in args):
        raise _Bad(i, D.graph_inputs_not_list())
    if args and not (0 <= min(args) and max(args) < i):
        a = next(a for a in args if not 0 <= a < i)
        raise _Bad(i, D.graph_input_not_earlier(a))
    if op == "mvn":
        k = d.get("dim")
        if not _int_in(k, 1, 2**16):
            raise _Bad(i, D.graph_mvn_dim(k))
        arity = k + k * k  # type: ignore[operator]
    else:
        arity = _ARITY[op]
    if len(args) != arity:
        raise _Bad(i, D.graph_arity(op, arity, len(args)))
    ins = [nodes[a] for a in args]
    for a, n in zip(args, ins):
        if n.op == "mvn" and op != "elem":
            raise _Bad(i, D.graph_reads_mvn(a))
    in_types = [n.type for n in ins]
    attr: Attr = None
    if op == "const":
        value = d.get("value")
        if ty == "bool":
            ok = isinstance(value, bool)
        elif ty == "int":
            ok = _int_in(value, -_INT_LIMIT, _INT_LIMIT)
        elif ty == "double":
            ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
        else:
            raise _Bad(i, D.graph_const_type(ty))
        if not ok:
            raise _Bad(i, D.graph_const_value(ty, value))
        attr = float(value) if ty == "double" else value  # type: ignore[arg-type]  # checked above
        expect = ty
        level = CONST
    elif op == "param":
        pname, index = d.get("param"), d.get("index")
        p = params.get(pname) if isinstance(pname, str) else None
        if p is None:
            raise _Bad(i, D.graph_undeclared_param(pname))
        if not ((index is None and not p.shape) or (p.shape and _int_in(index, 0, p.size))):
            raise _Bad(i, D.graph_param_index(index, pname, p.shape))
        attr = ParamRef(str(pname), index)
        expect = p.base
        level = DET
    elif op == "elem":
        c = d.get("component")
        if ins[0].op != "mvn":
            raise _Bad(i, D.graph_elem_needs_mvn())
        if not _int_in(c, 0, ins[0].dim):
            raise _Bad(i, D.graph_bad_component(c, ins[0].attr))
        attr = c
        expect = "double"
        level = RANDOM
    else:
        expect = _result_type(i, op, in_types)
        if op == "mvn":
            attr = d["dim"]
        level = RANDOM if op in DRAWS else max((n.level for n in ins), default=CONST)
        if level == CONST:
            raise _Bad(i, D.graph_folds_to_const(op))
    if ty != expect:
        raise _Bad(i, D.graph_node_type(op, in_types, expect, ty))
    stored = _LEVELS.get(d["level"]) if isinstance(d["level"], str) else None
    if stored != level:
        raise _Bad(i, D.graph_node_level(d["level"], LEVEL_NAMES[level]))
    if d["random"] is not (level == RANDOM):
        raise _Bad(i, D.graph_node_random(level == RANDOM, LEVEL_NAMES[level]))
    if not _int_in(d["ctx"], 0, n_ctx):
        raise _Bad(i, D.graph_bad_ctx(d["ctx"], n_ctx))
    label = d.get("label", "")
    if not isinstance(label, str):
        raise _Bad(i, D.graph_label_not_string())
    if "cpt" in d and not isinstance(d["cpt"], dict):
        raise _Bad(i, D.graph_cpt_not_object())
    span = _span_of(d["span"], i, "the node")
    witness = -1 if level == CONST else (i if op in DRAWS or op == "param" else
                                         next(n.witness for n in ins if n.level == level))
    node = Node(i, op, ty, tuple(args), level, attr, span, d["ctx"], witness, label)
    if "cpt" in d:  # a table is documentation of the node's logic: it must be exactly that logic's table
        wants_cpt = level == RANDOM and op in _LOGIC and all(n.type == "bool" for n in ins)
        if not wants_cpt or d["cpt"] != _cpt(node):
            raise _Bad(i, D.graph_cpt_mismatch(op))
    return node


def _result_type(i: int, op: str, ins: list[str]) -> str:
    """The type of an op's result from its input types, as the elaborator types it."""
    def need(types: tuple[str, ...], kind: str) -> None:
        for t in ins:
            if t not in types:
                raise _Bad(i, D.graph_input_type(op, kind, t))

    if op in LOGIC:
        need(("bool",), "bool")
        return "bool"
    if op in ("eq", "ne"):
        if not (all(t == "bool" for t in ins) or all(t in _NUMERIC for t in ins)):
            raise _Bad(i, D.graph_eq_types(op, ins))
        return "bool"
    need(_NUMERIC, "numeric")
    if op in COMPARE:
        return "bool"
    if op in _DRAW_TYPE:
        return _DRAW_TYPE[op]
    if op == "mvn":
        return f"double[{_mvn_dim(len(ins))}]"
    all_int = all(t == "int" for t in ins)
    if op in ("idiv", "mod"):
        need(("int",), "int")
        return "int"
    if op in ("add", "sub", "mul", "neg", "abs", "min", "max"):
        return "int" if all_int else "double"
    return "double"


def _mvn_dim(n_args: int) -> int:
    k = 1
    while k + k * k < n_args:
        k += 1
    return k


def _dot_attrs(**attrs: object) -> str:
    """Graphviz attributes, ``k=v`` separated by commas."""
    return ", ".join(f"{k}={v}" for k, v in attrs.items())


_DOT_NODE = _dot_attrs(fontname='"Helvetica"', fontsize=10)
_DOT_DRAW = ", " + _dot_attrs(style="filled", fillcolor='"#ffe6cc"')
_DOT_OUTPUT = ", " + _dot_attrs(style="filled", fillcolor='"#cce5ff"', peripheries=2)


def to_dot(ir: IRProgram) -> str:
    """Graphviz DOT of the graphical model: the random nodes and the edges between them."""
    lines = [f'digraph "{ir.entry}" {{', "  rankdir=LR;", f"  node [{_DOT_NODE}];"]
    for n in ir.nodes:
        if n.level != RANDOM:
            continue
        ctx = ir.context_text(n.ctx)
        label = f"{n.op}" + (f" {n.label}" if n.label else "") + f"\\nline {n.span.line}" + (f", {ctx}" if ctx else "")
        shape = "ellipse" if n.op in DRAWS else ("box" if n.type == "bool" else "oval")
        style = _DOT_DRAW if n.op in DRAWS else ""
        if n.id == ir.output:
            style = _DOT_OUTPUT
        lines.append(f'  n{n.id} [label="{label}", shape={shape}{style}];')
    for n in ir.nodes:
        if n.level == RANDOM:
            for a in n.args:
                if ir.nodes[a].level == RANDOM:
                    lines.append(f"  n{a} -> n{n.id};")
    lines.append("}")
    return "\n".join(lines) + "\n"

