"""The orchestrator: methods behind one interface, refinement within a budget and a tolerance, stop rules,
and formulas too large to expand as trees.

A stand-in method (registered for the duration of a test) bounds a one-atom component by its exact
probability widened by 4^-level, so each assertion is about what the orchestrator does with levels.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from scipy import stats

import psp_lang.api as api
from psp_lang.diagnostics import CompileError
from psp_lang.inference import bounds
from psp_lang.inference.methods import Component, Context

SRC = "bool S(double t) { g = Gaussian(0.0, 1.0); return g < t; }"


class Widening:
    """Pr(g < t) within [p - 4^-level / 2, p + 4^-level / 2] (clipped); each level sleeps `cost` x 4^level."""

    name = "stand-in"

    def __init__(self, levels: int, cost: float, calls: list[int], t_node: int) -> None:
        self.levels, self.cost, self.calls, self.t_node = levels, cost, calls, t_node

    def bounds(self, vals: np.ndarray, notes: set[str], level: int) -> tuple[np.ndarray, np.ndarray]:
        self.calls.append(level)
        time.sleep(self.cost * 4.0**level)
        t = vals[:, self.t_node]
        p = stats.norm.cdf(t)
        h = 0.5 * 4.0 ** -level
        return np.maximum(p - h, 0.0), np.maximum(1.0 - p - h, 0.0)


@pytest.fixture
def stand_in(monkeypatch: pytest.MonkeyPatch):  # type: ignore[no-untyped-def]
    made: dict[str, object] = {"levels": 8, "cost": 0.0, "calls": []}

    def build(ctx: Context, comp: Component) -> Widening:
        t_node = next(n.id for n in ctx.plan.ir.nodes if n.op == "param")
        return Widening(int(made["levels"]), float(made["cost"]), made["calls"], t_node)  # type: ignore[arg-type]

    monkeypatch.setattr(bounds, "BUILDERS", [build])
    return made


def test_refines_to_the_tolerance(stand_in) -> None:  # type: ignore[no-untyped-def]
    r = api.load(SRC).query({"t": 0.3}, tolerance=1e-3)
    p = stats.norm.cdf(0.3)
    assert r.lower_bound <= p <= r.upper_bound
    assert r.upper_bound - r.lower_bound <= 1e-3
    assert stand_in["calls"] == [0, 1, 2, 3, 4, 5]  # 4^-5 = 9.8e-4: the first level under the tolerance
    assert "stand-in" in r.method


def test_stops_at_the_verdict(stand_in) -> None:  # type: ignore[no-untyped-def]
    r = api.load(SRC).query({"t": 3.0}, threshold=0.5, stop="verdict", tolerance=0.0)
    assert r.verdict == "safe"
    assert stand_in["calls"] == [0, 1]  # level 1: [0.874, 1] already decides 0.5


def test_no_refinement_past_the_last_level(stand_in) -> None:  # type: ignore[no-untyped-def]
    stand_in["levels"] = 3
    r = api.load(SRC).query({"t": 0.3}, tolerance=0.0)
    assert stand_in["calls"] == [0, 1, 2]
    assert r.upper_bound - r.lower_bound == pytest.approx(4.0**-2, rel=1e-9)


def test_the_budget_is_honoured_and_said(stand_in) -> None:  # type: ignore[no-untyped-def]
    stand_in["cost"] = 0.01  # level k sleeps 0.01 x 4^k s: level 3 alone would take 0.64 s
    t0 = time.perf_counter()
    r = api.load(SRC).query({"t": 0.3}, tolerance=0.0, budget=0.3)
    took = time.perf_counter() - t0
    assert took < 0.3 + 0.25, took  # compile + the levels that fit; never a level predicted to overrun
    assert max(stand_in["calls"]) < 3
    assert any("budget" in n for n in r.notes), r.notes


def test_batch_refines_only_the_open_rows(stand_in) -> None:  # type: ignore[no-untyped-def]
    prog = api.load(SRC)
    res = prog.query_batch([{"t": 0.3}, {"t": 9.0}], tolerance=1e-3, threshold=0.5)
    p = stats.norm.cdf([0.3, 9.0])
    assert np.all(res.lower_bound <= p) and np.all(res.upper_bound >= p)
    assert np.all(res.upper_bound - res.lower_bound <= 1e-3)


@pytest.mark.parametrize("kw", [{"budget": 0}, {"budget": float("nan")}, {"tolerance": -1e-3},
                                {"tolerance": 2.0}, {"stop": "never"}, {"budget": "1"}])
def test_refinement_arguments_are_checked(kw) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(CompileError) as e:
        api.load(SRC).query({"t": 0.3}, **kw)
    assert next(iter(kw)) in str(e.value)


def test_cli_takes_budget_tolerance_and_stop(tmp_path) -> None:  # type: ignore[no-untyped-def]
    import json
    import subprocess
    import sys

    (tmp_path / "p.psp").write_text(SRC)
    (tmp_path / "p.json").write_text('{"t": 0.3}')
    out = subprocess.run([sys.executable, "-m", "psp_lang.cli", "query", str(tmp_path / "p.psp"),
                          str(tmp_path / "p.json"), "--no-sampling", "--format", "json", "--budget", "0.5",
                          "--tolerance", "1e-6", "--stop", "verdict"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout)
    assert r["lower_bound"] <= stats.norm.cdf(0.3) <= r["upper_bound"]
    bad = subprocess.run([sys.executable, "-m", "psp_lang.cli", "query", str(tmp_path / "p.psp"),
                          str(tmp_path / "p.json"), "--stop", "soon"], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr


def test_a_value_read_twice_per_step_does_not_expand_as_a_tree() -> None:
    # s is read twice per step with a shared Gaussian: the formula is a DAG of 2 x 60 nodes whose tree has
    # ~2^60; the answer must come back at once, sound, saying what it could not evaluate
    src = """bool S(double[] a) {
        bool s = True;
        for (int i = 0; i < a.Length; i++) {
            x = Gaussian(0.0, 1.0);
            s = (s && x < a[i]) || (!s && x > a[i]);
        }
        return s;
    }"""
    t0 = time.perf_counter()
    r = api.load(src).query({"a": [1.0] * 60})
    assert time.perf_counter() - t0 < 30
    assert 0.0 <= r.lower_bound <= r.upper_bound <= 1.0
    if r.upper_bound - r.lower_bound > 0.5:
        assert r.notes


def test_each_independent_part_is_reported_with_its_method_and_interval() -> None:
    src = """bool S(double a, double b) {
        g = Gaussian(0.0, 1.0);
        h = Gaussian(0.0, 4.0);
        return g < a && h < b;
    }"""
    r = api.load(src).query({"a": 1.0, "b": 1.0})
    parts = r.to_json()["components"]
    assert [c["line"] for c in parts] == [4, 4] and [c["col"] for c in parts] == [25, 16]  # h < b is riskier
    want = [stats.norm.cdf(0.5), stats.norm.cdf(1.0)]
    for c, p in zip(parts, want):
        assert c["method"] == "exact" and c["lower_bound"] <= p <= c["upper_bound"]
        assert c["upper_bound"] - c["lower_bound"] < 1e-9
    assert "part line 4" in r.explain()
