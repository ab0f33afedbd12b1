"""The table of distribution families: a family registered here (test-only) flows through every stage."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

import psp_lang.api as api
from psp_lang import distributions as dist
from psp_lang.editor.hover import hover_markdown
from psp_lang.source import SourceFile


def _rayleigh_cdfs(args: dist.Arrays, x: np.ndarray) -> dist.CdfQuad:
    (scale,) = args
    xc = np.maximum(x, 0.0)
    sf = np.exp(-(xc * xc) / (2 * scale * scale))
    return 1.0 - sf, 1.0 - sf, sf, sf


@pytest.fixture
def rayleigh():  # type: ignore[no-untyped-def]
    fam = dist.register(dist.Family(
        "Rayleigh", "double", ("scale",), "A test-only family: the length of a 2-D Gaussian vector.",
        (dist.Rule(0, lambda v: v > 0, "the scale must be > 0"),),
        lambda rng, a, shape: rng.rayleigh(a[0], shape), _rayleigh_cdfs, (0.0, np.inf)))
    yield fam
    dist.unregister("Rayleigh")


SRC = "bool S(double s, double t) {\n  r = Rayleigh(s);\n  return r < t;\n}\n"


def test_registered_family_compiles_queries_and_samples(rayleigh: dist.Family) -> None:
    prog = api.load(SRC)
    r = prog.query({"s": 2.0, "t": 3.0}, samples=20_000, seed=1)
    truth = stats.rayleigh(scale=2.0).cdf(3.0)
    assert r.lower_bound <= truth <= r.upper_bound
    assert r.upper_bound - r.lower_bound < 1e-9
    assert r.sampling is not None and r.sampling.ci_low <= truth <= r.sampling.ci_high


@pytest.mark.parametrize("cmp,truth", [("r < t", lambda s, t: stats.rayleigh(scale=s).cdf(t)),
                                        ("r > t", lambda s, t: stats.rayleigh(scale=s).sf(t)),
                                        ("r > t && r < 2 * t",
                                         lambda s, t: stats.rayleigh(scale=s).cdf(2 * t) - stats.rayleigh(scale=s).cdf(t))])
def test_registered_family_bound_is_exact(rayleigh: dist.Family, cmp: str, truth) -> None:  # type: ignore[no-untyped-def]
    r = api.load(f"bool S(double s, double t) {{\n  r = Rayleigh(s);\n  return {cmp};\n}}\n").query(
        {"s": 2.0, "t": 3.0}, samples=20_000, seed=1, confidence=0.999)
    exact = truth(2.0, 3.0)
    assert r.lower_bound <= exact <= r.upper_bound and r.upper_bound - r.lower_bound < 1e-9, (r, exact)
    assert r.sampling is not None and r.sampling.ci_low <= exact <= r.sampling.ci_high


def test_registered_family_invalid_parameter_is_widened_by_the_bound_engine(rayleigh: dist.Family) -> None:
    """Below the draw-argument check (which rejects it with a located error), the bound engine itself
    reads the family's rules: a scale breaking them widens the bound to [0, 1], with a note."""
    qp = api.load(SRC).compiled({"s": 2.0, "t": 3.0})
    b = qp.bound(qp.plan.det.run({"s": np.array(-1.0), "t": np.array(3.0)}))
    assert (b.lower, b.upper) == (0.0, 1.0) and any("rayleigh parameter" in n for n in b.notes), b


def test_registered_family_argument_rules(rayleigh: dist.Family) -> None:
    with pytest.raises(api.D.CompileError) as e:
        api.load("bool S(double t) { r = Rayleigh(-1.0); return r < t; }").query({"t": 1.0})
    assert "the scale must be > 0" in e.value.diagnostics[0].message
    with pytest.raises(api.D.CompileError) as e:
        api.load(SRC).query({"s": -2.0, "t": 1.0})
    assert "the scale must be > 0" in e.value.diagnostics[0].message
    with pytest.raises(api.D.CompileError) as e:
        api.load("bool S(double t) { r = Rayleigh(1.0, 2.0); return r < t; }").query({"t": 1.0})
    assert "Rayleigh(scale)" in e.value.diagnostics[0].message


def test_registered_family_hover(rayleigh: dist.Family) -> None:
    src = SourceFile("<test>", SRC)
    text = hover_markdown(src, SRC.index("Rayleigh") + 2)
    assert text is not None and "Rayleigh(scale)" in text and "test-only family" in text


def test_unregistered_family_is_unknown() -> None:
    with pytest.raises(api.D.CompileError) as e:
        api.load(SRC).query({"s": 2.0, "t": 3.0})
    assert "Rayleigh" in e.value.diagnostics[0].message


def test_every_family_has_consistent_cdfs() -> None:
    x = np.linspace(-1.0, 5.0, 13)
    args = {"Gaussian": (np.array(1.0), np.array(2.0)), "Beta": (np.array(2.0), np.array(3.0)),
            "Gamma": (np.array(2.0), np.array(1.5)), "Exponential": (np.array(0.7),), "Poisson": (np.array(2.5),)}
    for name, a in args.items():
        lt, le, gt, ge = dist.FAMILIES[name].cdfs(a, x)  # type: ignore[misc]
        assert np.allclose(lt + ge, 1.0) and np.allclose(le + gt, 1.0)
        assert np.all(lt <= le + 1e-15) and np.all(np.diff(le) >= -1e-15)
