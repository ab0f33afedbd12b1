"""Interval meanings of sin and cos (used by the grid and by interval evaluation in cells): every value over
the argument interval lies inside; and an uncertain heading is bounded, not [0, 1]."""

from __future__ import annotations

import numpy as np
import pytest

import psp_lang.api as api
from psp_lang.operators import OPERATORS


@pytest.mark.parametrize("name,f", [("sin", np.sin), ("cos", np.cos)])
def test_values_inside_the_interval(name: str, f) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(1)
    a = np.concatenate([rng.uniform(-30, 30, 3000), [np.pi / 2, -np.pi, 0.0, 1e16, -np.inf]])
    w = np.concatenate([rng.exponential(1.0, 3000) * rng.choice([1e-9, 1e-3, 1.0, 4.0], 3000), [0.0, 0.0, 1e-12, 1.0, 1.0]])
    b = a + w
    lo, hi = OPERATORS[name].interval([(a, b)], (0,), a.shape)  # type: ignore[misc]
    for i in range(len(a)):
        if not np.isfinite(a[i]):  # sin and cos of an infinity are NaN: the interval says "may be NaN"
            assert np.isnan(lo[i]) and np.isnan(hi[i])
            continue
        v = f(np.linspace(a[i], b[i], 200))
        assert lo[i] <= v.min() and v.max() <= hi[i], (name, a[i], b[i], lo[i], hi[i])
    assert np.nanmean(hi - lo) < 1.0  # informative, not [-1, 1] everywhere


def test_an_uncertain_heading() -> None:
    src = """bool S(double v, double t, double lim) {
      double h ~ Gaussian(0.2, 0.04);
      return v * t * sin(h) < lim;
    }"""
    params = {"v": 10.0, "t": 1.0, "lim": 3.0}
    r = api.load(src).query(params)
    rng = np.random.default_rng(5)
    h = 0.2 + 0.2 * rng.standard_normal(2_000_000)
    est = float(np.mean(10.0 * np.sin(h) < 3.0))
    se = np.sqrt(est * (1 - est) / 2e6)
    assert r.lower_bound <= est + 5 * se and est - 5 * se <= r.upper_bound
    assert r.upper_bound - r.lower_bound < 1e-3, (r.lower_bound, r.upper_bound, r.method)


def test_tan_and_pow_intervals_contain_their_values() -> None:
    rng = np.random.default_rng(2)
    a = rng.uniform(-10, 10, 2000)
    b = a + rng.exponential(0.3, 2000)
    lo, hi = OPERATORS["tan"].interval([(a, b)], (0,), a.shape)  # type: ignore[misc]
    finite = np.isfinite(lo)
    assert finite.mean() > 0.5
    for i in np.flatnonzero(finite):
        v = np.tan(np.linspace(a[i], b[i], 200))
        assert lo[i] <= v.min() and v.max() <= hi[i], (a[i], b[i])
    x0 = rng.uniform(-1, 5, 2000)
    x1 = x0 + rng.exponential(0.5, 2000)
    for e in (0.5, -1.5, 3.0):
        c = np.full(2000, e)
        lo, hi = OPERATORS["pow"].interval([(x0, x1), (c, c)], (0, 1), x0.shape)  # type: ignore[misc]
        for i in np.flatnonzero(np.isfinite(lo)):
            v = np.power(np.linspace(x0[i], x1[i], 200), e)
            assert lo[i] <= v.min() and v.max() <= hi[i], (e, x0[i], x1[i])
        assert np.all(np.isfinite(lo) == (x0 > 0))


def test_atan2_interval_contains_its_values() -> None:
    rng = np.random.default_rng(3)
    y0, x0 = rng.uniform(-3, 3, 1500), rng.uniform(-3, 3, 1500)
    y1, x1 = y0 + rng.exponential(0.5, 1500), x0 + rng.exponential(0.5, 1500)
    lo, hi = OPERATORS["atan2"].interval([(y0, y1), (x0, x1)], (0, 1), y0.shape)  # type: ignore[misc]
    assert np.mean(hi - lo) < np.pi  # informative where the box is away from the cut
    for i in range(1500):
        Y, X = np.meshgrid(np.linspace(y0[i], y1[i], 25), np.linspace(x0[i], x1[i], 25))
        v = np.arctan2(Y, X)
        assert lo[i] <= v.min() and v.max() <= hi[i], (y0[i], y1[i], x0[i], x1[i], lo[i], hi[i])
