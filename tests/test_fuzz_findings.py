"""Regressions from the differential fuzzer's review: each program's interval must contain its truth
(closed forms; the program's IEEE semantics: NaN compares false, max(NaN, b) is NaN)."""

from __future__ import annotations

import numpy as np
import pytest

import psp_lang
from psp_lang.operators import interval

PHI_M10 = 7.61985302416047e-24  # Phi(-10)

CASES = [
    ("x = Gaussian(0.0, 1.0); return abs(log(x)) >= 0.0;", 0.5),  # log of a negative draw is NaN
    ("x = Gaussian(0.0, 1.0); return cos(pow(x, 0.5)) < 2.0;", 0.5),
    ("x = Gaussian(-1.0, 0.01); return exp(sqrt(x)) > -3.0;", PHI_M10),
    ("x = Gaussian(-1.0, 0.01); return max(sqrt(x), 0.0) >= 0.0;", PHI_M10),
    ("x = Gaussian(-1.0, 0.01); return min(sqrt(x), 5.0) <= 5.0;", PHI_M10),
    ("x = Gaussian(-1.0, 0.01); return sqrt(x) * sqrt(x) >= 0.0;", PHI_M10),
    ("x = Gaussian(-1.0, 0.01); return atan2(sqrt(x), 1.0) <= 5.0;", PHI_M10),
    ("x = Gaussian(1000.0, 1.0); return cos(exp(x)) <= 1.0;", 0.0),  # exp overflows: cos(inf) is NaN
    ("x = Gaussian(0.0, 0.0); return exp(x / x) >= 0.0;", 0.0),  # 0 / 0
    ("e = Exponential(1.0); g = Gaussian(0.0, 1.0); return abs(log(g)) >= 0.0 && e > 1.0;", 0.5 * np.exp(-1.0)),
    ("d3 = Gaussian(0.0, 1e-12); d1 = Gaussian(0.001, 1.0);"
     " return !(d3 < -0.2 || 0.5 * d1 - d3 <= -4.0 || cos(sqrt(d3)) < 3.0);", 0.5),
    ("x = Gaussian(0.0, 1.0); return x * 5e-324 > 0.0;", 0.3085375387259869),  # subnormal: rounds to 0 below 1/2
]


@pytest.mark.parametrize(("body", "truth"), CASES)
def test_interval_contains_truth(body: str, truth: float) -> None:
    r = psp_lang.load(source=f"bool F() {{ {body} }}").query({})
    assert r.lower_bound <= truth + 1e-9 and r.upper_bound >= truth - 1e-9, (r.lower_bound, r.upper_bound, r.method)


def test_max_of_affine_draws_still_splits() -> None:
    """The split of max/min into and/or stays where no operand may be NaN (exact, not a grid)."""
    r = psp_lang.load(source="bool F() { x = Gaussian(0.0, 1.0); y = Gaussian(0.0, 1.0); return max(x, y) > 0.0; }"
                      ).query({})
    assert abs(r.lower_bound - 0.75) < 1e-9 and abs(r.upper_bound - 0.75) < 1e-9


@pytest.mark.parametrize("op", ["abs", "exp", "sin", "cos", "sqrt", "floor", "neg"])
def test_maybe_nan_passes_through_every_operator(op: str) -> None:
    nan = np.full(3, np.nan)
    lo, hi = interval(op, [(nan, nan)], (1,), (3,))
    assert np.isnan(lo).all() and np.isnan(hi).all()
    lo, hi = interval("max", [(nan, nan), (np.zeros(3), np.zeros(3))], (1, 2), (3,))
    assert np.isnan(lo).all() and np.isnan(hi).all()


def test_query_batch_without_parameters() -> None:
    prog = psp_lang.load(source="bool F() { double x = Gaussian(0.0, 1.0); return x < 0.0; }")
    b = prog.query_batch([{}, {}, {}])
    assert len(b) == 3 and np.allclose(b.lower_bound, 0.5) and b[2].lower_bound == prog.query({}).lower_bound


def test_discrete_pass_stops_at_its_time_limit(monkeypatch: pytest.MonkeyPatch) -> None:
    """A sum of Poisson draws over a long loop grows the state table step after step (the fuzzer's T = 3000
    took 400 s): the pass stops at its limit, the part is [0, 1], and a note says why."""
    import time

    import psp_lang.inference.discrete as discrete
    monkeypatch.setattr(discrete, "PASS_SECONDS", (0.05, 0.1))
    src = "bool F(int T) { int c = 0; for (int i = 0; i < T; i++) { int k = Poisson(1.0); c = c + k; } return c < T; }"
    prog = psp_lang.load(source=src)
    t0 = time.perf_counter()
    r = prog.query({"T": 2000}, budget=0.5)
    assert time.perf_counter() - t0 < 30
    assert r.lower_bound == 0.0 and r.upper_bound == 1.0 and any("stopped after" in n for n in r.notes)
    small = prog.query({"T": 20})  # a short loop is still exact
    assert small.upper_bound - small.lower_bound < 1e-9


def test_sampler_keeps_variances_far_apart() -> None:
    """Sigma = diag(1e-200, 1e200): scaling by the largest entry made the small variance 0 in the sampler
    (its estimate read 0.159 for a true 0.2398); the bound was right all along."""
    src = "bool F(double[2] Mu, double[2,2] Sigma) { w = Gaussian(Mu, Sigma); return w[0] * 1e100 + w[1] * 1e-100 > 1.0; }"
    r = psp_lang.load(source=src).query({"Mu": [0.0, 0.0], "Sigma": [[1e-200, 0.0], [0.0, 1e200]]},
                                        samples=100_000, seed=3)
    truth = 0.23975006109347674  # Pr(N(0, 2) > 1)
    assert r.lower_bound <= truth <= r.upper_bound
    assert r.sampling is not None and abs(r.sampling.estimate - truth) < 0.01


@pytest.mark.parametrize("body", ["x > 1.0 && x < 1.0", "x > 1.0 && x < 0.5", "x > 1e17 - 0.5 && x < 1e17 + 0.5"])
def test_markov_chain_with_an_empty_corridor_at_every_step(body: str) -> None:
    """Fuzzer round 2: a random walk whose corridor is empty at every step crashed markov's work estimate
    (a max over zero intervals); the chain is never safe, so the bound is [0, ~0]."""
    src = (f"bool F() {{ double x = 0.0; bool ok = True; for (int i = 0; i < 5; i++) {{ "
           f"double n = Gaussian(0.0, 1.0); x = x + n; ok = ok && {body}; }} return ok; }}")
    r = psp_lang.load(source=src).query({})
    assert r.lower_bound == 0.0 and r.upper_bound < 1e-9
    prog = psp_lang.load(source=src.replace("bool F()", "bool F(double hi)").replace("x < 1.0;", "x < hi;")
                         .replace("x < 0.5;", "x < hi;").replace("x < 1e17 + 0.5;", "x < hi;"))
    b = prog.query_batch([{"hi": -2.0}, {"hi": -3.0}])
    assert np.all(b.lower_bound == 0.0) and np.all(b.upper_bound < 1e-9)


def test_a_small_batch_row_is_as_tight_as_the_row_alone() -> None:
    """Fuzzer round 2: a markov2 row queried in a batch of two was 1e-3 wide, alone 1.6e-12: the first level's
    work cap was for the whole batch. Up to 8 rows, each now gets a single query's allowance."""
    src = ("bool F(double p4, double p7) { double s3 = Gaussian(p4, 0.0); double x2 = s3; double v6 = (-0.5); "
           "bool ok9 = False; for (int i1 = 0; i1 < 3; i1++) { double n5 = Gaussian(0.0, 0.01); "
           "v6 = (v6 + (0.5 * n5)); x2 = (x2 + (0.5 * v6)); "
           "ok9 = (ok9 || ((x2 >= (-0.5804253241663315)) && (x2 < p7))); } return ok9; }")
    prog = psp_lang.load(source=src)
    a = {"p4": 0.0, "p7": -0.4312603093224965}
    alone = prog.query(a)
    b = prog.query_batch([a, {"p4": 0.3, "p7": -0.862520618644993}, a])
    assert abs(b.lower_bound[0] - alone.lower_bound) < 1e-12 and abs(b.upper_bound[2] - alone.upper_bound) < 1e-12


def test_hunter_pairs_stop_at_the_time_budget() -> None:
    """Fuzzer round 2: a 60-step reach-avoid walk bounded by Hunter's chain (markov left out here) spent tens
    of seconds on pairs whose formulas each hold the whole "reached yet" disjunction, past a 1 s budget. The
    pairs not yet evaluated at the deadline are left out (sound), with a note."""
    import time

    from psp_lang.inference import bounds, markov
    src = ("bool F(double p4, double[] a5) { double x2 = (-0.5); bool ok6 = True; bool g7 = False; "
           "for (int i1 = 0; i1 < 60; i1++) { double n3 = Gaussian(0.0, 0.01); x2 = ((x2 + n3) + p4); "
           "ok6 = (ok6 && (g7 || (x2 < (0.81 + (0.029 * i1))))); g7 = (g7 || (x2 > a5[i1])); } "
           "return (ok6 && g7); }")
    row = {"p4": 1.0, "a5": [0.57 + i for i in range(60)]}
    saved = list(bounds.BUILDERS)
    bounds.BUILDERS[:] = [b for b in saved if b is not markov.build]
    try:
        prog = psp_lang.load(source=src)
        prog.query(row, budget=0.05)  # compiles
        t0 = time.perf_counter()
        r = prog.query(row, budget=0.05)
        spent = time.perf_counter() - t0
    finally:
        bounds.BUILDERS[:] = saved
    assert r.lower_bound <= 0.24099 <= r.upper_bound  # truth 0.240997 (markov; 2e6 samples: 0.24085 +- 0.0008)
    assert any("time budget ran out while pairs" in n for n in r.notes) and spent < 10


def test_small_batch_rows_of_chains_equal_the_rows_alone() -> None:
    """Fuzzer round 2: a markov / markov2 row's grid was chosen for the whole batch (the widest row), so a row
    came out tighter or looser than alone. Up to 8 rows, each row is now bounded on its own grid."""
    walk = ("bool F(double p4, double lo) { double x = 0.0; bool ok = True; for (int i = 0; i < 20; i++) { "
            "double n = Gaussian(p4, 0.04); x = x + n; ok = ok && x > lo && x < 1.0 + 0.01 * i; } return ok; }")
    ar2 = ("bool F(double p4, double p7) { double x2 = 2.0; double xp5 = x2; double xn6 = 0.0; bool ok8 = True; "
           "for (int i1 = 0; i1 < 20; i1++) { double n3 = Gaussian(0.0, p4); "
           "xn6 = ((((-1.2) * x2) + (p7 * xp5)) + n3); xp5 = x2; x2 = xn6; "
           "ok8 = (ok8 && (abs(x2) <= 4.17512897101711)); } return ok8; }")
    for src, rows in ((walk, [{"p4": 0.01, "lo": -1.0}, {"p4": 0.0, "lo": -0.3}, {"p4": -0.02, "lo": -2.0}]),
                      (ar2, [{"p4": 0.25, "p7": -0.5}, {"p4": 0.25, "p7": -1.0}, {"p4": 0.25, "p7": -0.25}])):
        prog = psp_lang.load(source=src)
        alone = [prog.query(r, tolerance=1.0) for r in rows]
        b = prog.query_batch(rows, tolerance=1.0)
        for k, a in enumerate(alone):
            assert b.lower_bound[k] == a.lower_bound and b.upper_bound[k] == a.upper_bound, (src[:20], k)


def test_markov_window_outside_every_set_and_huge_scales() -> None:
    """Fuzzer round 2 (F1, F6): safe sets outside the recursion's window at every step (x > 15 after 3 unit
    steps), and a two-sided goal at 1e79 against noise of sd 1e79, crashed markov's work estimate too."""
    far = ("bool F() { double x = 0.0; bool ok = True; for (int i = 0; i < 3; i++) { "
           "double n = Gaussian(0.0, 1.0); x = x + n; ok = ok && x > 15.0; } return ok; }")
    r = psp_lang.load(source=far).query({})
    assert r.lower_bound == 0.0 and r.upper_bound < 1e-9
    huge = ("bool F() { double x = 0.0; bool ok = False; for (int i = 0; i < 3; i++) { "
            "double n = Gaussian(0.0, 1e158); x = x + n; ok = ok || (x >= -1e79 && x <= 1e79); } return ok; }")
    r = psp_lang.load(source=huge).query({})
    assert r.lower_bound <= 0.8231115290 and r.upper_bound >= 0.8231115186  # the same program at scale 1
