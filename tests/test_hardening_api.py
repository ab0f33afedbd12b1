"""Hardening of the API surface: parameter files, numpy values, query arguments, the sampling alarm,
compiled graph files and batch scoring. Every bad input is a located CompileError (exit 2)."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from psp_lang import api, driver
from psp_lang import diagnostics as D
from psp_lang.cli import main
from psp_lang.frontend.elaborate import DEFAULT_MAX_UNROLL
from psp_lang.inference.bounds import BoundResult
from psp_lang.inference.query import BATCH_BYTES, QueryPlan
from psp_lang.inference.sampling import ALARM_CONFIDENCE, SamplingResult, clopper_pearson
from psp_lang.ir import factor_graph as fg
from psp_lang.ir.program import MAX_GRAPH_NODES, OPS
from psp_lang.values import kind

from .conftest import EXAMPLES

NAN_PSP = """bool Safe(double m, double s) {
  double x = Gaussian(log(m - 1.0), 1.0);
  double y = Gaussian(0.0, s * s);
  return x < 3.0 && y < 1.0;
}
"""
ARRAY_PSP = "bool F(double[] x) {\n  double w = Gaussian(0.0, 1.0);\n  return w < x[0];\n}\n"


def _write(tmp_path: Path, name: str, text: str) -> str:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return str(p)


def _query(*args: str) -> Any:
    return CliRunner().invoke(main, ["query", *args, "--samples", "200"], catch_exceptions=False)


def _load_error(path: str) -> str:
    with pytest.raises(D.CompileError) as e:
        driver.load_params(path)
    return e.value.render()


# --- 1. parameter files ------------------------------------------------------------------

@pytest.mark.parametrize("literal", ["9223372036854775808", "-9223372036854775809", "1" * 5000, "1e400", "-1e400"])
def test_params_out_of_range_numbers_are_located(tmp_path: Path, literal: str) -> None:
    p = _write(tmp_path, "p.json", '{\n  "m": ' + literal + "\n}")
    msg = _load_error(p)
    assert msg.startswith(f"{p}:2:8: error: the value of 'm': the number ") and "out of range" in msg
    ok = driver.load_params(_write(tmp_path, "q.json", '{"m": 9223372036854775807, "s": 1e300}'))
    assert ok == {"m": 2**63 - 1, "s": 1e300}


def test_params_deep_nesting_is_a_clear_error(tmp_path: Path) -> None:
    for depth in (100_000, 40):
        p = _write(tmp_path, "p.json", '{"x": ' + "[" * depth + "]" * depth + "}")
        msg = _load_error(p)
        assert msg.startswith(f"{p}:1:7: error: the value of 'x' nests more than {driver.MAX_PARAMS_DEPTH} levels")
    assert driver.load_params(_write(tmp_path, "ok.json", '{"x": [[[1]]]}')) == {"x": [[[1]]]}


def test_params_duplicate_keys(tmp_path: Path) -> None:
    assert _load_error(_write(tmp_path, "p.json", '{"m": 1,\n "m": 2}')).startswith(
        f"{tmp_path}/p.json:2:2: error: the key 'm' appears twice")
    assert "the key 'a' appears twice" in _load_error(_write(tmp_path, "q.json", '{"m": {"a": 1, "a": 2}}'))


def test_params_size_limit(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    assert "larger than the limit of 64 MiB" in _load_error("/dev/zero")
    monkeypatch.setattr(driver, "MAX_PARAMS_BYTES", 10)
    assert "larger than the limit" in _load_error(_write(tmp_path, "p.json", '{"m": 1.0, "s": 2.0}'))
    assert driver.load_params(_write(tmp_path, "q.json", '{"m": 1}')) == {"m": 1}


@pytest.mark.parametrize(("text", "where", "what"), [
    ("", "1:1", "the file is empty"), ('{"a": 1,}', "1:9", "Expecting property name"),
    ('{"a": 1', "1:8", "not closed"), ('{"a": 1} x', "1:10", "Extra data"), ('{"a" 1}', "1:6", "':'"),
    ('{"a": [1, NaN]}', "1:7", "NaN is not a number"), ('{"a": Infinity}', "1:7", "Infinity"),
])
def test_params_bad_json_is_located(tmp_path: Path, text: str, where: str, what: str) -> None:
    p = _write(tmp_path, "p.json", text)
    msg = _load_error(p)
    assert msg.startswith(f"{p}:{where}: error:") and what in msg, msg


def test_params_value_errors_point_into_the_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    _write(tmp_path, "nan.psp", NAN_PSP)
    cases = {'{\n  "m": "a",\n  "s": 1.0\n}': "parameter 'm' (value at p.json:2:8): expected numbers, found a string",
             '{"m": 2.0, "s": [1.0]}': "parameter 's' (value at p.json:1:17): expected a single double",
             '{"m": 2.0, "s": 1.0, "zz": 3}': "unknown parameter 'zz' (value at p.json:1:28)",
             '{"m": 2.0,\n"s": true}': "parameter 's' (value at p.json:2:6): expected numbers, found a bool"}
    for text, msg in cases.items():
        _write(tmp_path, "p.json", text)
        r = _query("nan.psp", "p.json")
        assert r.exit_code == 2 and msg in r.stderr, r.stderr
        assert r.stderr.startswith("nan.psp:1:")  # and the declaration in the program
    _write(tmp_path, "a.psp", "bool F(double[2] x) { return x[0] < x[1]; }\n")
    _write(tmp_path, "p.json", '{\n "x": [[1.0], [2.0, 3.0]]\n}')
    r = _query("a.psp", "p.json")
    assert r.exit_code == 2 and "parameter 'x' (value at p.json:2:7): the nested lists are ragged" in r.stderr


# --- 2. numpy values ----------------------------------------------------------------------

def test_kind_describes_numpy_values() -> None:
    assert kind(np.bool_(True)) == "a bool"
    assert kind(np.int32(3)) == "an integer" and kind(np.float32(1)) == "a number"
    assert kind(np.array([True])) == "an array of bools (bool)"
    assert kind(np.array(["a"])) == "an array of strings (<U1)"
    assert kind(np.array([1], dtype=np.uint8)) == "an array of integers (uint8)"
    assert kind(np.array(2.5)) == "a number" and kind(None) == "null" and kind(1 + 2j) == "a complex"


@pytest.mark.parametrize(("value", "message"), [
    (np.array([True, False]), "expected numbers, found an array of bools (bool)"),
    (np.array(["a", "b"]), "expected numbers, found an array of strings (<U1)"),
    (np.array([1 + 1j, 2]), "expected numbers, found an array of complex numbers (complex128)"),
    (np.array([None, 1.0], dtype=object), "expected numbers, found null"),
    (np.array([np.nan, 1.0]), "values must be finite, found nan"),
    ([np.bool_(True), 1.0], "expected numbers, found a bool"),
])
def test_numpy_parameter_messages(value: Any, message: str) -> None:
    prog = api.load(ARRAY_PSP)
    with pytest.raises(D.CompileError) as e:
        prog.query({"x": value})
    assert e.value.diagnostics[0].message == f"parameter 'x': {message}"
    for good in (np.array([1, 2], dtype=np.int8), np.array([1.5], dtype=np.float32), np.array([2.0], dtype=object)):
        assert prog.query({"x": good}).lower_bound > 0.8


# --- 3. query arguments -------------------------------------------------------------------

@pytest.mark.parametrize(("kwargs", "exc", "text"), [
    ({"threshold": 2}, ValueError, "threshold must be a number between 0 and 1, got 2"),
    ({"threshold": math.nan}, ValueError, "threshold must be a number between 0 and 1, got nan"),
    ({"threshold": "0.9"}, TypeError, "threshold must be a number"),
    ({"samples": -5}, ValueError, "samples must be a whole number from 0 to 100,000,000, got -5"),
    ({"samples": 10**9}, ValueError, "samples must be a whole number from 0 to 100,000,000"),
    ({"samples": 2.5}, TypeError, "samples must be a whole number"),
    ({"confidence": 1.0}, ValueError, "confidence must be a number strictly between 0 and 1"),
    ({"confidence": 0}, ValueError, "confidence must be a number strictly between 0 and 1"),
    ({"seed": 1.5}, TypeError, "seed must be a whole number or None"),
    ({"seed": -1}, ValueError, "seed must be a non-negative whole number or None"),
])
def test_query_arguments_are_checked(kwargs: dict[str, Any], exc: type, text: str) -> None:
    prog = api.load(ARRAY_PSP)
    with pytest.raises(exc) as e:
        prog.query({"x": [1.0]}, **kwargs)
    assert text in str(e.value)
    assert isinstance(e.value, D.CompileError)  # so the CLI exits 2


@pytest.mark.parametrize("params", [None, 3, [1.0], {1: 2}])
def test_query_params_must_be_a_dict(params: Any) -> None:
    prog = api.load(ARRAY_PSP)
    with pytest.raises(TypeError) as e:
        prog.query(params)
    assert "must be" in str(e.value)
    with pytest.raises(TypeError):
        prog.query_batch([{"x": [1.0]}, params])


def test_entry_not_found_is_located(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    _write(tmp_path, "nan.psp", NAN_PSP)
    _write(tmp_path, "p.json", '{"m": 2.0, "s": 1.0}')
    r = _query("nan.psp", "p.json", "--entry", "Nope")
    assert r.exit_code == 2
    assert r.stderr.startswith("nan.psp:1:6: error: no function named 'Nope' to use as the entry point")
    with pytest.raises(D.CompileError, match="no function named 'Nope'"):
        api.load(NAN_PSP, entry="Nope")
    assert CliRunner().invoke(main, ["compile", "nan.psp", "-o", "g.json"]).exit_code == 0
    r = _query("g.json", "p.json", "--entry", "Nope")
    assert r.exit_code == 2 and "the graph was compiled for the entry 'Safe', not 'Nope'" in r.stderr


def test_nonfinite_draw_arguments_are_located(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    _write(tmp_path, "nan.psp", NAN_PSP)
    _write(tmp_path, "p.json", '{"m": 0.5, "s": 1e200}')
    r = _query("nan.psp", "p.json")
    assert r.exit_code == 2, r.output
    assert ("nan.psp:2:14: error: Gaussian: the mean is nan, computed from the parameter values "
            "(e.g. log or sqrt of a negative number, or 0/0) (from parameter 'm')") in r.stderr
    assert "nan.psp:3:14: error: Gaussian: the variance is inf" in r.stderr
    prog = api.load(NAN_PSP)
    with pytest.raises(D.CompileError) as e:
        prog.query_batch([{"m": 2.0, "s": 1.0}, {"m": 0.5, "s": 1.0}])
    assert "the mean is nan" in e.value.diagnostics[0].message
    assert e.value.diagnostics[0].notes == ("in candidate 1 of the batch",)
    # from a compiled graph (no source text): the message names the program's file and line
    assert CliRunner().invoke(main, ["compile", "nan.psp", "-o", "g.json"]).exit_code == 0
    r = _query("g.json", "p.json")
    assert r.exit_code == 2 and r.stderr.startswith("nan.psp:2:14: error: Gaussian: the mean is nan")


# --- 4. the sampling cross-check ------------------------------------------------------------

def _check(lower: float, upper: float, k: int, n: int) -> api.QueryResult:
    b = BoundResult(lower, upper, 1 - lower, "exact", [], np.zeros(0))
    lo, hi = clopper_pearson(k, n, ALARM_CONFIDENCE)
    s = SamplingResult(k / n, 0.0, 1.0, n, k, 0.99, 0, 0.0, alarm_low=lo, alarm_high=hi)
    return api._result(None, b, 0.5, s, {}, False)  # type: ignore[arg-type]


def test_sampling_alarm_uses_a_one_in_a_billion_interval() -> None:
    lo, hi = clopper_pearson(4870, 10_000, ALARM_CONFIDENCE)
    assert lo < 0.47 and 0.5 < hi  # the 99% interval [0.4741, 0.4999] excludes 0.5
    r = _check(0.5, 0.5, 4870, 10_000)  # a correct exact bound, sampled 3 sd low: no alarm
    assert not r.disagreement and not any("BUG" in n for n in r.notes)
    r = _check(0.5, 0.5, 4000, 10_000)  # 20 sd away: a real disagreement
    assert r.disagreement
    assert any("confidence 1 - 1e-09" in n and "almost certainly a bug" in n for n in r.notes)


# --- 5. graph files -----------------------------------------------------------------------

@pytest.fixture(scope="module")
def graph() -> dict[str, Any]:
    source = driver.read_source(EXAMPLES / "reach_goal.psp")
    ir = driver.compile_source(source, params=driver.load_params(EXAMPLES / "reach_goal.params.json")).ir
    return fg.to_json_obj(ir)


def _first(g: dict[str, Any], pred: Any) -> int:
    return next(n["id"] for n in g["nodes"] if pred(n))


def _reject(g: dict[str, Any], change: Any) -> str:
    h = copy.deepcopy(g)
    change(h)
    with pytest.raises(D.CompileError) as e:
        fg.from_json_obj(h, "g.json")
    msg = e.value.diagnostics[0].message
    assert msg.startswith("not a valid pspc factor graph: ") or msg.startswith("the graph has"), msg
    return msg


def test_graph_mutations_are_rejected_naming_the_node(graph: dict[str, Any]) -> None:
    rnd = _first(graph, lambda n: n["op"] == "add" and n["level"] == "random")
    cmp_ = _first(graph, lambda n: n["op"] == "lt" and n["level"] == "random")
    const = _first(graph, lambda n: n["op"] == "const" and n["type"] == "double")
    draw = _first(graph, lambda n: n["op"] == "gaussian")
    cases = [
        (lambda h: h.pop("entry"), "missing 'entry'"),
        (lambda h: h["nodes"][rnd].update(level="det", random=False), f"node {rnd}: the level is 'det'"),
        (lambda h: h["nodes"][rnd].update(op="frob"), f"node {rnd}: unknown op 'frob'"),
        (lambda h: h["nodes"][rnd].update(inputs=h["nodes"][rnd]["inputs"][:1]), f"node {rnd}: 'add' takes 2"),
        (lambda h: h["nodes"][rnd].update(inputs=[rnd, 0]), f"node {rnd}: input {rnd} is not an earlier node"),
        (lambda h: h["nodes"][rnd].update(inputs=[-1, 0]), f"node {rnd}: input -1 is not an earlier node"),
        (lambda h: h["nodes"][const].update(value=math.nan), f"node {const}: the double constant has the value nan"),
        (lambda h: h["nodes"][const].update(value=math.inf), f"node {const}: the double constant"),
        (lambda h: h["nodes"][const].update(value=True), f"node {const}: the double constant has the value True"),
        (lambda h: h.update(output=rnd), f"node {rnd}: the output must be a bool"),
        (lambda h: h["nodes"][rnd].update(type="bool"), f"node {rnd}: 'add' of"),
        (lambda h: h["nodes"][cmp_].update(op="and"), f"node {cmp_}: 'and' needs bool inputs"),
        (lambda h: h["nodes"][draw].update(type="int"), f"node {draw}: 'gaussian' of"),
        (lambda h: h["nodes"][rnd].update(ctx=10**6), f"node {rnd}: ctx 1000000 is not a context"),
        (lambda h: h["nodes"][0].update(param="nope"), "node 0: reads the parameter 'nope'"),
        (lambda h: h["nodes"][0].update(id=5), "node 0: the id is 5"),
        (lambda h: h["nodes"][0].update(extra=1), "node 0: unknown key 'extra'"),
        (lambda h: h["nodes"][0].pop("level"), "node 0: missing 'level'"),
        (lambda h: h.update(output=len(h["nodes"])), "is not a node"),
        (lambda h: h["params"][0].update(value=1.5), "only an int scalar has a value"),
        (lambda h: h.update(nodes={}), "\"nodes\" must be a list"),
    ]
    for change, text in cases:
        assert text in _reject(graph, change)


def test_graph_round_trip_and_schema(graph: dict[str, Any]) -> None:
    import jsonschema

    jsonschema.Draft7Validator(fg.schema()).validate(graph)
    back = fg.from_json_obj(copy.deepcopy(graph))
    assert fg.to_json_obj(back) == graph


def test_graph_node_limit(graph: dict[str, Any], tmp_path: Path) -> None:
    assert MAX_GRAPH_NODES == DEFAULT_MAX_UNROLL
    n = len(graph["nodes"])
    with pytest.raises(D.CompileError, match=f"the graph has {n:,} nodes, more than the limit of 10"):
        fg.from_json_obj(copy.deepcopy(graph), "g.json", max_nodes=10)
    path = _write(tmp_path, "g.json", json.dumps(graph))
    with pytest.raises(D.CompileError, match="more than the limit of 10"):
        fg.read_graph(path, max_nodes=10)  # counted before parsing
    params = str(EXAMPLES / "reach_goal.params.json")
    r = CliRunner().invoke(main, ["query", path, params, "--max-unroll", "10"])
    assert r.exit_code == 2 and "raise the limit with --max-unroll" in r.stderr
    assert CliRunner().invoke(main, ["query", path, params, "--samples", "100"]).exit_code == 0


# --- 6. batches and the plan cache -----------------------------------------------------------

def test_query_batch_in_chunks(monkeypatch: pytest.MonkeyPatch) -> None:
    prog = api.load(NAN_PSP)
    cands = [{"m": 2.0 + 0.1 * k, "s": 0.5 + 0.05 * k} for k in range(10)]
    whole = prog.query_batch(cands)
    monkeypatch.setattr(QueryPlan, "batch_chunk", property(lambda self: 3))
    chunked = prog.query_batch(cands)
    assert np.array_equal(whole.lower_bound, chunked.lower_bound)
    assert np.array_equal(whole.upper_bound, chunked.upper_bound)
    one = prog.query(cands[7])
    assert chunked.lower_bound[7] == pytest.approx(one.lower_bound)
    bad = cands[:7] + [{"m": 2.0, "s": "x"}] + cands[8:]
    with pytest.raises(D.CompileError) as e:
        prog.query_batch(bad)
    assert e.value.diagnostics[0].notes[-1] == "in candidate 7 of the batch"


def test_batch_chunk_bounds_memory() -> None:
    prog = api.load(EXAMPLES / "lane_keeping.psp")
    comp = prog.compiled(driver.load_params(EXAMPLES / "lane_keeping.params.json"))
    step = comp.batch_chunk
    assert 100 <= step <= 10_000
    assert step * 8 * comp.plan.det.size * 4 <= BATCH_BYTES


def test_plan_cache_is_bounded() -> None:
    prog = api.load(ARRAY_PSP)
    for n in range(1, api.MAX_CACHED_SHAPES + 6):
        prog.query({"x": [1.0] * n})
    assert len(prog._cache) == api.MAX_CACHED_SHAPES
    first = next(iter(prog._cache))
    assert first[0][1] == (6,)  # the least recently used shapes were dropped


# --- 7. fuzzing ---------------------------------------------------------------------------

_NUMBERS = st.one_of(st.integers(min_value=-(2**70), max_value=2**70), st.floats(allow_nan=False),
                     st.sampled_from(["1e400", "-1e999", "NaN", "Infinity", "1" * 30, "-0", "1.5e-400"]))
_JSON = st.recursive(st.one_of(_NUMBERS, st.booleans(), st.none(), st.text(max_size=3)),
                     lambda inner: st.one_of(st.lists(inner, max_size=4),
                                             st.lists(st.tuples(st.sampled_from("abm"), inner), max_size=3)),
                     max_leaves=12)


def _dump(v: Any) -> str:
    if isinstance(v, str) and (v[:1].isdigit() or v in ("NaN", "Infinity", "-1e999", "-0")):
        return v  # a raw number literal
    if isinstance(v, list) and v and all(isinstance(x, tuple) for x in v):
        return "{" + ", ".join(f"{json.dumps(k)}: {_dump(x)}" for k, x in v) + "}"  # may repeat keys
    if isinstance(v, list):
        return "[" + ", ".join(_dump(x) for x in v) + "]"
    if isinstance(v, tuple):
        return _dump(list(v))
    return json.dumps(v)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
          derandomize=True)
@given(st.lists(st.tuples(st.sampled_from(["m", "s", "x", "m"]), _JSON), max_size=4), st.integers(0, 3))
def test_fuzz_params_files(tmp_path: Path, members: list[tuple[str, Any]], nest: int) -> None:
    text = "{" + ", ".join(f'"{k}": ' + "[" * nest + _dump(v) + "]" * nest for k, v in members) + "}"
    path = _write(tmp_path, "p.json", text)
    prog = api.load(NAN_PSP)
    try:
        params = driver.load_params(path)
        r = prog.query(params, samples=50, params_name=path)
    except D.CompileError as e:
        assert e.diagnostics and all(d.code != "X900" for d in e.diagnostics)
        e.render()
        return
    assert 0.0 <= r.lower_bound <= r.upper_bound <= 1.0


_FIELDS = ["op", "type", "level", "random", "inputs", "value", "ctx", "dim", "component", "index", "param", "id"]
_VALUES = [0, 1, -1, 2, 0.5, -3.5, True, False, None, "det", "random", "const", "double", "int", "bool", 1e300, [],
           [0], [0, 1], 10**20, math.nan, math.inf]


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.function_scoped_fixture],
          derandomize=True)
@given(st.lists(st.tuples(st.integers(0, 10**6), st.sampled_from(_FIELDS), st.integers(0, 10**6),
                          st.sampled_from(_VALUES)), min_size=1, max_size=3))
def test_fuzz_graph_files(graph: dict[str, Any], edits: list[tuple[int, str, int, Any]]) -> None:
    h = copy.deepcopy(graph)
    nodes = h["nodes"]
    for where, field, pick, value in edits:
        n = nodes[where % len(nodes)]
        if field == "op" and pick % 3:
            n["op"] = OPS[pick % len(OPS)]
        elif field == "inputs" and pick % 3 and isinstance(n["inputs"], list) and n["inputs"]:
            n["inputs"][pick % len(n["inputs"])] = pick % len(nodes)
        elif field == "value" and pick % 2 and n["op"] == "const":
            n["value"] = (pick % 1000) / 100 - 5
        else:
            n[field] = value
    params = driver.load_params(EXAMPLES / "reach_goal.params.json")
    try:
        prog = api.Program(None, fg.from_json_obj(h, "g.json"))
        r = prog.query(params, samples=50, seed=1)
    except D.CompileError as e:
        assert e.diagnostics and all(d.code != "X900" for d in e.diagnostics)
        return
    assert 0.0 <= r.lower_bound <= r.upper_bound <= 1.0


def test_deterministic_arguments_of_partly_random_draws_are_checked() -> None:
    prog = api.load("bool F(double s) {\n  double x = Gaussian(0.0, 1.0);\n  double y = Gaussian(x, log(s));\n"
                    "  double z = Gamma(s, x * x + 1.0);\n  return y < 3.0 && z < 2.0;\n}\n")
    r = prog.query({"s": 2.0})
    assert 0.0 <= r.lower_bound <= r.upper_bound <= 1.0
    with pytest.raises(D.CompileError) as e:
        prog.query({"s": -1.0})
    msgs = [d.message for d in e.value.diagnostics]
    assert msgs == ["Gaussian: the variance is nan, computed from the parameter values (e.g. log or sqrt of a "
                    "negative number, or 0/0) (from parameter 's')",
                    "Gamma: the shape must be > 0, found -1 (from parameter 's')"]
    assert [d.span.line for d in e.value.diagnostics] == [3, 4]
    with pytest.raises(D.CompileError, match="the variance must be >= 0, found -0.693147"):
        prog.query_batch([{"s": 2.0}, {"s": 0.5}])


def test_graph_errors_exit_2_from_the_cli(graph: dict[str, Any], tmp_path: Path) -> None:
    params = str(EXAMPLES / "reach_goal.params.json")
    rnd = _first(graph, lambda n: n["op"] == "add" and n["level"] == "random")
    h = copy.deepcopy(graph)
    h["nodes"][rnd].update(level="det", random=False)
    path = _write(tmp_path, "g.json", json.dumps(h))
    r = CliRunner().invoke(main, ["query", path, params])
    assert r.exit_code == 2
    assert r.stderr == (f"{path}: error: not a valid pspc factor graph: node {rnd}: the level is 'det', "
                        "but its op and inputs make it 'random'\n")
    dup = _write(tmp_path, "d.json", '{"format": "pspc-factor-graph", "format": "x"}')
    r = CliRunner().invoke(main, ["query", dup, params])
    assert r.exit_code == 2 and "an object has a key twice" in r.stderr
    for missing in ("nothere.json", "nothere.psp"):
        r = CliRunner().invoke(main, ["query", str(tmp_path / missing), params])
        assert r.exit_code == 2 and "No such file or directory" in r.stderr


def test_python_values_from_the_api() -> None:
    prog = api.load("bool F(int n, double[] x, double s) {\n  double w = Gaussian(0.0, 1.0);\n"
                    "  return w < x[0] + s + n;\n}\n")
    cases = [({"n": 2**63}, "parameter 'n': the number 9223372036854775808 is out of range"),
             ({"n": 10**400}, "parameter 'n': the number with 1329 bits is out of range"),
             ({"s": 10**400}, "parameter 's': integers must be below 2**63 in magnitude, found one of 1329 bits"),
             ({"x": [10**5000]}, "parameter 'x': integers must be below 2**63 in magnitude"),
             ({"x": "abc"}, "parameter 'x': expected an array, found a string"),
             ({"x": {"a": 1}}, "parameter 'x': expected an array, found an object"),
             ({"x": None}, "parameter 'x': expected an array, found null"),
             ({"s": {1}}, "parameter 's': expected numbers, found a set")]
    base = {"n": 1, "x": [1.0], "s": 0.0}
    for change, msg in cases:
        for run in (lambda c: prog.query(c), lambda c: prog.query_batch([c, c])):
            with pytest.raises(D.CompileError) as e:
                run({**base, **change})
            assert e.value.diagnostics[0].message.startswith(msg), e.value.diagnostics[0].message
    assert prog.query({**base, "x": (1.0,)}).lower_bound == pytest.approx(prog.query(base).lower_bound)
    assert prog.query_batch([{**base, "x": (1.0,)}]).lower_bound[0] == pytest.approx(prog.query(base).lower_bound)


def test_graph_with_a_tampered_probability_table_is_rejected(graph: dict[str, Any]) -> None:
    node = next(n for n in graph["nodes"] if "cpt" in n)
    for tamper in (lambda c: c["rows"][0].__setitem__(-1, 2.0), lambda c: c["parents"].reverse(),
                   lambda c: c["rows"].pop()):
        h = copy.deepcopy(graph)
        tampered = next(n for n in h["nodes"] if n["id"] == node["id"]) if "id" in node else h["nodes"][graph["nodes"].index(node)]
        tamper(tampered["cpt"])
        if tampered["cpt"] == node["cpt"]:
            continue  # reversing a symmetric parent list changes nothing
        with pytest.raises(D.CompileError, match="'cpt' is not the table"):
            fg.from_json_obj(h, "g.json")


@pytest.mark.parametrize("arg", [None, b"bool F() { return True; }", 3])
def test_load_takes_a_path_or_text(arg: object) -> None:
    with pytest.raises(TypeError, match="a path to a .psp or graph .json file, or program text"):
        api.load(arg)  # type: ignore[arg-type]


def test_load_of_empty_text_is_an_empty_program_not_a_directory() -> None:
    with pytest.raises(D.CompileError, match="no function definition"):
        api.load("")


def test_a_repeated_shape_is_an_error() -> None:
    r = CliRunner().invoke(main, ["check", str(EXAMPLES / "avoid_obstacle.psp"), "--shape", "x=3,2",
                                  "--shape", "x=4,2"])
    assert r.exit_code == 2 and "'x' is given twice" in r.output
