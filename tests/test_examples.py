"""Every shipped example compiles; its IR matches the golden file; its graph is valid, stable and round-trips."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import pytest

from psp_lang import driver
from psp_lang.ir import factor_graph
from psp_lang.ir.program import RANDOM, dump

from .conftest import EXAMPLES, GOLDEN, check_golden

PROGRAMS = sorted(p.stem for p in EXAMPLES.glob("*.psp"))


def _compile(name: str) -> driver.Compilation:
    # named by file name alone, so golden output does not depend on where the checkout lives
    source = driver.source_from_bytes(f"{name}.psp", (EXAMPLES / f"{name}.psp").read_bytes())
    params = driver.load_params(EXAMPLES / f"{name}.params.json")
    return driver.compile_source(source, params=params)


def test_every_example_has_params() -> None:
    assert len(PROGRAMS) >= 7
    for name in PROGRAMS:
        assert (EXAMPLES / f"{name}.params.json").exists(), name


@pytest.mark.parametrize("name", PROGRAMS)
def test_ir_golden(name: str, update_golden: bool) -> None:
    check_golden(GOLDEN / "ir" / f"{name}.ir", dump(_compile(name).ir), update_golden)


@pytest.mark.parametrize("name", PROGRAMS)
def test_graph_valid_stable_and_round_trips(name: str) -> None:
    ir = _compile(name).ir
    text = factor_graph.to_json(ir)
    obj = json.loads(text)
    jsonschema.Draft7Validator(factor_graph.schema()).validate(obj)
    assert factor_graph.to_json(_compile(name).ir) == text, "same source must give identical bytes"
    back = factor_graph.from_json_obj(obj)
    assert factor_graph.to_json(back) == text
    assert obj["nodes"][obj["output"]]["type"] == "bool"
    # every edge joins two random nodes, in topological order
    for a, b in obj["edges"]:
        assert a < b and obj["nodes"][a]["random"] and obj["nodes"][b]["random"]


def test_figure1_graph_structure() -> None:
    """Figure 1 at T = 10: one 2-d Gaussian draw, ten comparisons, a chain of nine ands."""
    ir = _compile("avoid_obstacle").ir
    ops = [n.op for n in ir.nodes if n.level == RANDOM]
    assert ops.count("mvn") == 1 and ops.count("gt") == 10 and ops.count("and") == 9
    out = ir.nodes[ir.output]
    assert out.op == "and" and out.label == "isSafe"
    gts = [n for n in ir.nodes if n.op == "gt"]
    assert [ir.context_text(n.ctx) for n in gts] == [f"i = {i}" for i in range(10)]
    assert all(n.span.line == 15 for n in gts)


def test_figure2_deterministic_parts_stay_deterministic() -> None:
    ir = _compile("battery_aware_flight").ir
    fly = [n for n in ir.nodes if n.label == "flyHigh"]
    assert fly and all(n.level != RANDOM for n in fly)
    draws = [n for n in ir.nodes if n.op == "gaussian"]
    assert len(draws) == 7  # height has 10 entries, the loop runs to len - 3


def test_cpt_on_boolean_nodes() -> None:
    obj = factor_graph.to_json_obj(_compile("avoid_car_crash").ir)
    ors = [n for n in obj["nodes"] if n["op"] == "or" and n["random"]]
    assert ors and all(n["cpt"]["rows"] == [[False, False, 0.0], [False, True, 1.0], [True, False, 1.0],
                                            [True, True, 1.0]] for n in ors)
    gts = [n for n in obj["nodes"] if n["op"] == "gt"]
    assert all("cpt" not in n for n in gts), "continuous parents: no table, dependencies kept"


def test_dot_output() -> None:
    dot = factor_graph.to_dot(_compile("avoid_obstacle").ir)
    assert dot.startswith('digraph "AvoidObstacle"') and "->" in dot and ":" not in dot.split("\n", 1)[1].split("label")[0]


def test_one_compile_serves_every_parameter_value(tmp_path: Path) -> None:
    """Parameter values stay symbolic: two parameter files of the same shape give the same graph."""
    source = driver.read_source(EXAMPLES / "avoid_car_crash.psp")
    p1 = driver.load_params(EXAMPLES / "avoid_car_crash.params.json")
    p2 = dict(p1, mu_x=-3.0, Thresh=0.1, x=[v + 1 for v in p1["x"]])
    g1 = factor_graph.to_json(driver.compile_source(source, params=p1).ir)
    g2 = factor_graph.to_json(driver.compile_source(source, params=p2).ir)
    assert g1 == g2
