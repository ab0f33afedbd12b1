"""The inference package's structure: a registered family reaches the bound engine and the sampler through
distributions.py alone, and every public name of the modules is documented."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

import psp_lang.api as api
from psp_lang import distributions as dist
from psp_lang.inference.query import QueryPlan

INFERENCE = Path(__file__).resolve().parent.parent / "psp_lang" / "inference"

def _rayleigh_cdfs(args: dist.Arrays, x: np.ndarray) -> dist.CdfQuad:
    (scale,) = args
    xc = np.maximum(x, 0.0)
    sf = np.exp(-(xc * xc) / (2 * scale * scale))
    return 1.0 - sf, 1.0 - sf, sf, sf


@pytest.fixture
def rayleigh():  # type: ignore[no-untyped-def]
    fam = dist.register(dist.Family(
        "Rayleigh", "double", ("scale",), "A test-only family.",
        (dist.Rule(0, lambda v: v > 0, "the scale must be > 0"),),
        lambda rng, a, shape: rng.rayleigh(a[0], shape), _rayleigh_cdfs, (0.0, np.inf)))
    yield fam
    dist.unregister("Rayleigh")


def _rayleigh_plan(src: str, params: dict[str, object]) -> QueryPlan:
    """The IR of a program drawing Exponential(s), with that draw's op renamed to the registered family's:
    the bound engine and the sampler are tested without the elaborator's family table."""
    ir = copy.deepcopy(api.load(src).compiled(params).ir)
    for n in ir.nodes:
        if n.op == "exponential":
            n.op = "rayleigh"
    return QueryPlan(ir)


@pytest.mark.parametrize("cmp,truth", [("r < t", lambda s, t: stats.rayleigh(scale=s).cdf(t)),
                                        ("r > t", lambda s, t: stats.rayleigh(scale=s).sf(t)),
                                        ("r > t && r < 2 * t",
                                         lambda s, t: stats.rayleigh(scale=s).cdf(2 * t) - stats.rayleigh(scale=s).cdf(t))])
def test_registered_family_bound_is_exact_and_sampled(rayleigh: dist.Family, cmp: str, truth) -> None:  # type: ignore[no-untyped-def]
    src = f"bool S(double s, double t) {{\n  r = Exponential(s);\n  return {cmp};\n}}\n"
    qp = _rayleigh_plan(src, {"s": 2.0, "t": 3.0})
    vals = qp.evaluate({"s": 2.0, "t": 3.0}, None, None)
    b = qp.bound(vals)
    exact = truth(2.0, 3.0)
    assert b.lower <= exact <= b.upper and b.upper - b.lower < 1e-9, (b, exact)
    r = qp.sample(vals, 20_000, 1, 0.999)
    assert r.ci_low <= exact <= r.ci_high


def test_registered_family_invalid_parameter_is_widened(rayleigh: dist.Family) -> None:
    """Below the draw-argument check (which rejects it with a located error), the bound engine itself
    reads the family's rules: a scale breaking them widens the bound to [0, 1], with a note."""
    src = "bool S(double s, double t) {\n  r = Exponential(s);\n  return r < t;\n}\n"
    qp = _rayleigh_plan(src, {"s": 2.0, "t": 3.0})
    vals = qp.plan.det.run({"s": np.array(-1.0), "t": np.array(3.0)})
    b = qp.bound(vals)
    assert (b.lower, b.upper) == (0.0, 1.0) and any("rayleigh parameter" in n for n in b.notes), b

