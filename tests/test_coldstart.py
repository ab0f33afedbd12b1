"""Cold start (issue 11 item 7): the plan-time shortcuts give the answers of the long way."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import psp_lang.api as api
from psp_lang import driver
from psp_lang.inference import bounds as B
from psp_lang.inference.affine import SymDet
from psp_lang.inference.formula import And, AtomRef, DetRef, Not, Or, atom_set, det_set, memo_scope, tree_size
from psp_lang.inference.methods import Component, Context
from psp_lang.inference.plan import build_plan
from psp_lang.source import SourceFile

FIG2 = """
bool F(double[] height, double[] level, double variance, double thresh) {
  bool ok = True;
  for (int i = 0; i < height.GetLength(0) - 3; i++) {
    bool high = False;
    for (int j = i; j < i + 3; j++) high = high || (height[j] > 10.0);
    double b = Gaussian(level[i], i * variance + 0.001);
    ok = ok && (!high || b > thresh);
  }
  return ok;
}
"""


def _shared(depth: int):  # a DAG whose tree doubles per level: x = (x && a_k) || (x && !a_k)
    f = AtomRef(0)
    for k in range(1, depth + 1):
        f = Or((And((f, AtomRef(k))), And((f, Not(AtomRef(k))))))
    return And((f, DetRef(7)))


def test_memo_answers_as_the_walk() -> None:
    f = _shared(12)
    plain = (atom_set(f), det_set(f), [tree_size(f, lim) for lim in (5, 100, 10**6, 10**9)])
    with memo_scope():
        for order in ((10**6, 5, 10**9, 100), (5, 100, 10**6, 10**9)):
            got = (atom_set(f), det_set(f), [tree_size(f, lim) for lim in sorted(order)])
            assert got == plain
        s = atom_set(f)
        s.add(999)  # a caller's change to its set does not reach the memo
        assert 999 not in atom_set(f)
        with memo_scope():  # nested: shares the outer memo
            assert tree_size(f, 100) == plain[2][1]
    assert tree_size(f, 100) == plain[2][1]  # outside any scope: walked again, same answer


def test_symdet_folds() -> None:
    src = SourceFile("t.psp", "bool F(double a) { z = Gaussian(a, 1.0); bool t = True; return z > 0.0 && t; }")
    ir = driver.compile(src, shapes={}).ir
    assert ir is not None
    sym = SymDet(ir)
    one, zero, two = sym.const(1.0), sym.const(0.0), sym.const(2.0)
    a = next(n.id for n in ir.nodes if n.op == "param")
    assert sym.op("mul", a, one) == a and sym.op("mul", one, a) == a
    assert sym.op("mul", zero, a) == zero and sym.op("add", zero, a) == a and sym.op("sub", a, zero) == a
    assert sym.attrs[sym.op("add", two, two)] == 4.0
    assert sym.attrs[sym.op("div", one, two)] == 0.5
    assert sym.attrs[sym.op("neg", two)] == -2.0
    assert sym.levels[sym.op("abs", a)] == sym.levels[a]
    assert sym.is_const(sym.const(-0.0), 0.0)
    assert sym.cval == [float(x) if op == "const" else None for op, x in zip(sym.ops, sym.attrs)]


def test_one_direction_components_are_no_builders() -> None:
    """The components the bound plan keeps from the builders (one Gaussian direction, exact) are ones every
    builder declines."""
    src = SourceFile("fig2.psp", FIG2)
    T = 12
    params = {"height": np.where(np.arange(T) % 3 == 1, 12.0, 6.0), "level": np.linspace(4, 2, T),
              "variance": 0.01, "thresh": 2.0}
    plan = build_plan(driver.compile(src, params=params).ir)
    bp = B.build_bound_plan(plan)
    ctx = Context(plan, lambda fs: B.TemplateSet.of(plan, B.CovTables.of(plan), fs), B._plan_bounds)
    skipped = 0
    for ci, mem in enumerate(bp.comp_members):
        f = bp.comp_formulas[ci]
        if not B._gauss_one_dim(plan, f):
            continue
        skipped += 1
        comp = Component(ci, tuple(mem), f, tuple(plan.conjuncts[i][1] for i in mem), plan.negated)
        assert all(b(ctx, comp) is None for b in B.BUILDERS)
        assert ci not in bp.methods
    assert skipped >= T - 4


@pytest.mark.parametrize("name", ["avoid_obstacle_any.psp", "battery_aware_flight.psp", "avoid_car_crash.psp"])
def test_examples_answer_as_before(name: str) -> None:
    """The paper's examples at T = 300: the bounds the engine gave before the cold-start work (at level 0:
    tolerance 1.0; blocks' conditioning level refines the car's further)."""
    expected = {"avoid_obstacle_any.psp": (0.9999950855175491, 0.9999950855179284),
                "battery_aware_flight.psp": (0.20579329749809278, 0.2057932975027158),
                "avoid_car_crash.psp": (0.7252741862863198, 0.8095772187603729)}[name]
    ex = Path(__file__).resolve().parent.parent / "examples"
    p = json.loads((ex / name.replace(".psp", ".T300.json")).read_text())
    r = api.load(ex / name).query(p, tolerance=1.0)  # level 0: the conditioning level refines further
    if name == "avoid_car_crash.psp":  # blocks' cheap corners (Phi(min) to 1e-19) round differently: same or tighter
        assert r.lower_bound >= expected[0] - 1e-12 and r.upper_bound <= expected[1] + 1e-12
    elif name == "avoid_obstacle_any.psp":  # the cone's lean path (lean_cone): inside the earlier interval
        assert expected[0] <= r.lower_bound <= r.upper_bound <= expected[1]
    else:
        assert (r.lower_bound, r.upper_bound) == expected
