"""Wording fixes found while moving the messages into diagnostics.py."""

from __future__ import annotations

import copy
import json

import pytest

from psp_lang import api, driver
from psp_lang import diagnostics as D
from psp_lang.ir import factor_graph as FG
from psp_lang.source import SourceFile

SRC = SourceFile("a.psp", "bool Safe(double m) { double y ~ Gaussian(m, 1.0); return y > 0.5; }")


def _graph() -> dict:
    ir = driver.compile_source(SRC).ir
    assert ir is not None
    return json.loads(FG.to_json(ir))


def _const(g: dict) -> int:
    return next(i for i, n in enumerate(g["nodes"]) if n["op"] == "const" and n["type"] == "double")


def _message(g: dict) -> str:
    with pytest.raises(D.CompileError) as e:
        FG.from_json_obj(g, "g.json")
    return e.value.render()


def test_finite_constant_of_the_wrong_type_is_not_called_infinite() -> None:
    g = _graph()
    i = _const(g)
    h = copy.deepcopy(g)
    h["nodes"][i]["type"] = "int"  # 1.0 is finite: only the type is wrong
    assert "constants must be finite" not in _message(h)
    h = copy.deepcopy(g)
    h["nodes"][i]["value"] = float("inf")
    assert f"node {i}: the double constant has the value inf (constants must be finite)" in _message(h)


def test_batch_argument_error_shows_the_value_and_its_type() -> None:
    with pytest.raises(api.QueryTypeError) as e:
        api.Program(SRC).query_batch(5)  # type: ignore[arg-type]
    assert "params_list must be a list of parameter dicts, got 5 (int)" in str(e.value.render())
