"""Hardening of the bound engine: soundness at every magnitude, no NaN, bounded work.

Scale-invariant programs are queried with coefficients, thresholds and covariances scaled from
1e-300 to 1e300: the interval must be the unscaled one (and contain the closed form). Untrusted
inputs (NaN means or thresholds) widen to [0, 1] with a located note. Long sums of draws are
bounded in time and memory (subprocess under an address-space limit) and the work limits cut
soundly, with a note.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.stats import norm

import psp_lang.api as api
import psp_lang.inference.affine as AF
import psp_lang.inference.bounds as B
import psp_lang.inference.covariance as CV
import psp_lang.inference.plan as PL
from psp_lang import diagnostics as D

from .conftest import EXAMPLES

ROOT = Path(__file__).resolve().parent.parent
EX = ROOT / "examples"

SUM2 = """bool f(double a, double t, double v)
{
  x = Gaussian(0.3, v);
  y = Gaussian(0.2, v);
  return x*a + y*a > t;
}
"""

CHAIN = """bool f(double v, double t, double a)
{
  x = Gaussian(0.0, v);
  y = Gaussian(0.0, v);
  z = Gaussian(0.0, v);
  return (x*a + y*a > t) && (y*a + z*a > t) && (x*a - z*a < t);
}
"""

DISK = """bool f(double v, double r)
{
  x = Gaussian(0.0, v);
  y = Gaussian(0.0, v);
  return sqrt(x*x + y*y) < r;
}
"""

WALK = """bool f(int T, double q, double c)
{
  double pos = 0.0;
  bool ok = True;
  for (int i = 0; i < T; i++)
  {
    z = Gaussian(0.0, q);
    pos = pos + z;
    ok = ok && (pos < c);
  }
  return ok;
}
"""

MAG = [1e-300, 1e-200, 1e-100, 1e-10, 1e10, 1e100, 1e155, 1e200, 1e300]


def _q(prog: api.Program, params: dict[str, object]) -> tuple[float, float, list[str]]:
    r = prog.query(params, samples=0)
    assert not (math.isnan(r.lower_bound) or math.isnan(r.upper_bound))
    assert 0.0 <= r.lower_bound <= r.upper_bound <= 1.0
    return r.lower_bound, r.upper_bound, r.notes


def _same(a: tuple[float, float, list[str]], b: tuple[float, float, list[str]]) -> None:
    assert abs(a[0] - b[0]) <= 1e-9 and abs(a[1] - b[1]) <= 1e-9, (a, b)


# --- underflow / overflow of variances: exact (one direction) ------------------------------

def test_scaled_sum_underflow_and_overflow_exact() -> None:
    prog = api.load(SUM2)
    truth = norm.cdf(0.5 / math.sqrt(2.0))  # x + y ~ N(0.5, 2): Pr(x + y > 0)
    base = _q(prog, {"a": 1.0, "t": 0.0, "v": 1.0})
    assert base[0] <= truth <= base[1] and base[1] - base[0] < 1e-9
    for a in MAG:  # coefficients scaled (threshold 0): the variance a^2 * 2 under/overflows naively
        _same(_q(prog, {"a": a, "t": 0.0, "v": 1.0}), base)
    for a in MAG:  # coefficients and threshold scaled together
        _same(_q(prog, {"a": a, "t": 0.1 * a, "v": 1.0}), _q(prog, {"a": 1.0, "t": 0.1, "v": 1.0}))


def test_sum_of_huge_variances() -> None:
    """x + y > 1e154 with variances 1e308: the sum's variance 2e308 overflows a double."""
    src = "bool f(double v, double t)\n{\n  x = Gaussian(0.0, v);\n  y = Gaussian(0.0, v);\n  return x + y > t;\n}\n"
    lo, hi, _ = _q(api.load(src), {"v": 1e308, "t": 1e154})
    truth = norm.sf(1.0 / math.sqrt(2.0))
    assert lo <= truth <= hi and hi - lo < 1e-9


# --- the planar (angular Hunter) bound: Figure 1 --------------------------------------------

def _fig1() -> tuple[api.Program, dict[str, np.ndarray]]:
    P = json.loads((EX / "avoid_obstacle_any.params.json").read_text())
    return api.load(EX / "avoid_obstacle_any.psp"), {k: np.array(v, dtype=float) for k, v in P.items()}


def test_figure1_is_scale_invariant() -> None:
    prog, P = _fig1()
    base = _q(prog, P)
    assert base[0] > 0.99999 and base[1] - base[0] < 1e-8
    for k in MAG:  # every x scaled
        _same(_q(prog, {**P, "x": P["x"] * k}), base)
    for k in (1e-300, 1e-150, 1e150, 1e300):  # covariance scaled by k, mean by sqrt(k)
        _same(_q(prog, {**P, "Mu": P["Mu"] * math.sqrt(k), "Sigma": P["Sigma"] * k}), base)


def test_figure1_huge_isotropic_covariance() -> None:
    """Sigma = diag(1e308): the mean is negligible, so the answer is that of Sigma = I and Mu = 0."""
    prog, P = _fig1()
    big = _q(prog, {**P, "Sigma": np.eye(2) * 1e308})
    ref = _q(prog, {**P, "Sigma": np.eye(2), "Mu": np.zeros(2)})
    _same(big, ref)


# --- Hunter's chain (pairs by BVN) and the grid ----------------------------------------------

def test_chain_is_scale_invariant() -> None:
    prog = api.load(CHAIN)
    base = _q(prog, {"v": 1.0, "t": 0.1, "a": 1.0})
    for a in MAG:
        _same(_q(prog, {"v": 1.0, "t": 0.1 * a, "a": a}), base)
    for v in (1e-300, 1e-100, 1e100, 1e300):  # variances scaled, thresholds by their sd
        _same(_q(prog, {"v": v, "t": 0.1 * math.sqrt(v), "a": 1.0}), base)


def test_grid_is_scale_invariant() -> None:
    prog = api.load(DISK)
    truth = 1.0 - math.exp(-0.5)  # Pr(|N(0, I)| < 1)
    base = _q(prog, {"v": 1.0, "r": 1.0})
    assert base[0] <= truth <= base[1]
    for v in (1e-300, 1e-100, 1e100, 1e300):
        _same(_q(prog, {"v": v, "r": math.sqrt(v)}), base)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(ea=st.integers(-300, 300), ev=st.integers(-300, 300), t=st.floats(-6.0, 6.0))
def test_property_magnitudes(ea: int, ev: int, t: float) -> None:
    """x*a + y*a > a*X with x ~ N(0.3, v), y ~ N(0.2, v): x + y ~ N(0.5, 2v), Pr = sf((X - 0.5) / sqrt(2v))."""
    a, v = 10.0 ** ea, 10.0 ** ev
    X = 0.5 + t * math.sqrt(2 * v)
    assume(math.isfinite(a * X) and (X == 0 or a * X != 0))
    lo, hi, _ = _q(_PROG_SUM2, {"a": a, "t": a * X, "v": v})
    truth = norm.sf((a * X / a - 0.5) / math.sqrt(2 * v))
    cond = (0.5 + abs(X)) / math.sqrt(2 * v)  # threshold and mean far from the sd: h is ill-conditioned
    # x * a (or y * a) may overflow to +-inf where |x| >= max double / a: there the program may differ from the
    # formula above, and the bounds are widened by (about) that probability
    lim, sd = 1.7976931348623157e308 / a, math.sqrt(v)
    ovf = sum(norm.sf((lim - m) / sd) + norm.cdf((-lim - m) / sd) for m in (0.3, 0.2))
    tol = 1e-9 + 1e-15 * cond + ovf
    assert lo - tol <= truth <= hi + tol
    assert hi - lo < 1e-9 + 1e-13 * cond + 2.5 * ovf  # tight, up to the (certified) rounding and overflow allowances


_PROG_SUM2 = api.load(SUM2)


# --- NaN inputs widen, with a located note --------------------------------------------------

@pytest.mark.parametrize("body", ["x = Gaussian(log(m - 1.0), 1.0);\n  return x > 0;",
                                  "x = Gaussian(0.0, 1.0);\n  return x < log(m - 1.0);",
                                  "x = Gaussian(0.0, 1.0);\n  y = Gaussian(log(m - 1.0), 1.0);\n"
                                  "  return x + y < 0.5 && x - y < 1.0;"])
def test_nan_inputs_widen_with_note(body: str) -> None:
    # the API rejects a NaN draw argument with a located error; the bound engine itself, given one, widens
    src = f"bool f(double m)\n{{\n  {body}\n}}\n"
    prog = api.load(src)
    if "Gaussian(log" in body:
        with pytest.raises(D.CompileError, match="the mean is nan"):
            prog.query({"m": 0.5})
    qp = prog.compiled({"m": 0.5})
    b = qp.bound(qp.plan.det.run({"m": np.array(0.5)}))
    assert (b.lower, b.upper) == (0.0, 1.0)
    assert any(n.startswith("line ") and "NaN" in n for n in b.notes), b.notes


def test_final_guard_never_nan() -> None:
    """Even if a template returned NaN, the result is widened, not NaN."""
    prog = api.load(SUM2)
    comp = prog.compiled({"a": 1.0, "t": 0.0, "v": 1.0})
    vals = comp.plan.det.run({"a": np.array(1.0), "t": np.array(0.0), "v": np.array(1.0)})
    vals = vals.copy()
    vals[vals == 0.3] = np.nan  # a mean
    r = B.compute_bounds(comp.bounds, vals)
    assert not math.isnan(r.lower) and not math.isnan(r.upper)
    assert r.lower == 0.0 and r.upper == 1.0 and r.notes


# --- bounded work ---------------------------------------------------------------------------

def _run_limited(code: str, timeout: float = 90.0, gib: float = 2.0) -> str:
    pre = textwrap.dedent(f"""
        import resource
        resource.setrlimit(resource.RLIMIT_AS, ({int(gib * 2**30)}, {int(gib * 2**30)}))
    """)
    out = subprocess.run([sys.executable, "-c", pre + textwrap.dedent(code)], capture_output=True, text=True,
                         timeout=timeout, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout


def test_random_walk_bounded_and_tight() -> None:
    """A 600-step Gaussian random walk: a few seconds, under 2 GiB, and the exact marginals' Hunter bound."""
    out = _run_limited(f"""
        import time, psp_lang.api as api
        t0 = time.perf_counter()
        r = api.load({WALK!r}).query({{"T": 600, "q": 1.0, "c": 120.0}}, samples=0)
        print(r.lower_bound, r.upper_bound, time.perf_counter() - t0)
    """)
    lo, hi, secs = map(float, out.split())
    # Pr(S_T >= c) <= Pr(max partial sum >= c) <= 2 Pr(S_T >= c) (reflection principle)
    tail = norm.sf(120.0 / math.sqrt(600))
    assert lo <= 1.0 - tail and hi >= 1.0 - 2 * tail  # sound
    assert lo > 0.99999  # and not widened: the exact marginals and pairs were used
    assert secs < 60


def test_affine_term_limit_cuts_soundly(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(AF, "MAX_AFFINE_TERMS", 200)
    lo, hi, notes = _q(api.load(WALK), {"T": 40, "q": 1.0, "c": 3.0})
    ref = api.load(WALK).query({"T": 40, "q": 1.0, "c": 3.0}, samples=200_000, seed=3).sampling
    assert lo <= ref.ci_high and hi >= ref.ci_low
    assert any("200 terms" in n and "limit" in n for n in notes), notes


def test_cov_entry_limit_cuts_soundly(monkeypatch: pytest.MonkeyPatch) -> None:
    # the walk would go to the Gauss-Markov recursion, which reads no covariance table: test Hunter's path
    monkeypatch.setattr(B, "BUILDERS", [b for b in B.BUILDERS if getattr(b, "__module__", "") != "psp_lang.inference.markov"])
    monkeypatch.setattr(CV, "MAX_COV_ENTRIES", 5)
    lo, hi, notes = _q(api.load(WALK), {"T": 10, "q": 1.0, "c": 2.0})
    assert lo <= hi and any("covariance entries" in n for n in notes), notes
    monkeypatch.setattr(CV, "MAX_COV_ENTRIES", 4_000_000)
    lo2, hi2, _ = _q(api.load(WALK), {"T": 10, "q": 1.0, "c": 2.0})
    assert lo <= lo2 + 1e-12 and hi >= hi2 - 1e-12


def test_draw_trace_limit_merges_soundly(monkeypatch: pytest.MonkeyPatch) -> None:
    src = WALK.replace("(pos < c)", "(pos * pos < c)")
    monkeypatch.setattr(PL, "MAX_DRAW_VISITS", 50)
    lo, hi, notes = _q(api.load(src), {"T": 20, "q": 1.0, "c": 400.0})
    assert lo <= hi and any("treated as dependent" in n for n in notes), notes


def test_block_pairs_are_sparse() -> None:
    """A sum of T independent draws needs T covariance entries per direction, not T^2."""
    prog = api.load(WALK)
    comp = prog.compiled({"T": 50, "q": 1.0, "c": 2.0})
    plan = comp.plan
    v = np.array([[b.id for b in plan.bases]], dtype=np.int64)
    ii, jj, cc = CV.block_pairs(CV.CovTables.of(plan), v, v)
    assert ii.shape == (1, len(plan.bases)) and np.all(ii == jj)


# --- the program's own double arithmetic -------------------------------------------------------

ABSORB = "bool F(double big) { double x = Gaussian(3.0, 1.0); double y = x + big; return y - big > 0; }"
ABSORB_LOOP = """bool F(double p0) {
  double p = p0;
  for (int i = 0; i < 10; i++) { double d = Gaussian(0.5, 0.01); p = p + d; }
  return p - p0 > 4.0;
}"""


@pytest.mark.parametrize("src,params", [(ABSORB, {"big": 1e16}), (ABSORB, {"big": 1e15}), (ABSORB, {"big": 1e300}),
                                        (ABSORB_LOOP, {"p0": 1e16})])
def test_absorbed_random_part_is_not_certified(src: str, params: dict[str, float]) -> None:
    """x + 1e16 - 1e16 is not x in doubles: the certified lower bound stays below what the program computes
    (its own Monte Carlo estimate), and a note says why the interval is wide."""
    r = api.load(src).query(params, samples=20_000, seed=3)
    assert r.sampling is not None and not r.disagreement
    assert r.lower_bound <= r.sampling.ci_high and r.upper_bound >= r.sampling.ci_low
    assert any("double arithmetic" in n for n in r.notes)


def test_moderate_offsets_keep_the_bound_tight() -> None:
    r = api.load(ABSORB).query({"big": 1e6})
    assert r.upper_bound - r.lower_bound < 1e-8 and r.lower_bound <= norm.cdf(3.0) <= r.upper_bound


# --- point masses at a comparison the program rounds --------------------------------------------------

TIES = [  # (program, params, the probability the program computes in doubles)
    ("bool F(){ int x = Poisson(3.0); return x/10.0 <= 0.3; }", {}, 0.6472318887822313),  # 3/10.0 == 0.3
    ("bool F(){ int x = Poisson(3.0); return x/10.0 != 0.3; }", {}, 0.7759581923446123),  # 1 - pmf(3)
    ("bool F(){ int x = Poisson(3.0); return x + 0.1 + 0.2 <= 3.3; }", {}, 0.42319008112684353),
    ("bool F(double mu){ double x = Gaussian(mu, 0.0); return x/10.0 > 0.3; }", {"mu": 3.0}, 0.0),
    ("bool F(){ double x = Gaussian(3.0, 0.0); return x/10.0 <= 0.3; }", {}, 1.0),
    ("bool F(){ int x0 = Poisson(3.0); return 1e-05 + 0.5*x0 > 0.50001; }", {}, 0.8008517265285442),
]


@pytest.mark.parametrize("src,params,truth", TIES)
def test_point_mass_at_a_rounded_comparison_is_not_decided_by_the_engine(src: str, params: dict[str, float],
                                                                         truth: float) -> None:
    r = api.load(src).query(params, samples=0)
    assert r.lower_bound <= truth + 1e-12 and truth - 1e-12 <= r.upper_bound, (r.lower_bound, r.upper_bound)


@pytest.mark.parametrize("src", ["bool F(){ int x = Poisson(3.0); return x <= 3; }",
                                 "bool F(){ int x = Poisson(3.0); return x + 1 <= 4; }",
                                 "bool F(){ int x = Poisson(3.0); return 2 * x < 7; }"])
def test_exact_comparisons_of_counts_stay_exact(src: str) -> None:
    from scipy.stats import poisson
    r = api.load(src).query({}, samples=0)
    assert abs(r.lower_bound - poisson(3.0).cdf(3)) < 1e-12 and r.upper_bound - r.lower_bound < 1e-12


def test_a_zero_coefficient_needs_no_rounding_allowance() -> None:
    """braking_dynamics: a brake command of 0 gives a comparison whose coefficient is 0 (no widening)."""
    r = api.load(EXAMPLES / "braking_dynamics.psp").query(
        json.loads((EXAMPLES / "braking_dynamics.params.json").read_text()), samples=0)
    assert r.upper_bound - r.lower_bound < 1e-9 and r.method == "exact"


@pytest.mark.parametrize("src,truth", [
    ("bool F(){ double x = Gaussian(0.0, 1.0); return min(x, 5.0) >= 3.0; }", norm.sf(3.0)),
    ("bool F(){ double x = Gaussian(0.0, 1.0); return max(x, 5.0) >= 3.0 && abs(x) < 1.0; }",
     norm.cdf(1.0) - norm.cdf(-1.0)),
    ("bool F(){ double x = Gaussian(0.0, 1.0); return max(x, 1.0) < 3.0; }", norm.cdf(3.0)),
])
def test_min_max_against_a_constant_split_into_a_known_part(src: str, truth: float) -> None:
    """min(x, 5.0) >= 3.0 is x >= 3.0 and 5.0 >= 3.0: the known part is a deterministic value, not an atom."""
    r = api.load(src).query({}, samples=0)
    assert r.lower_bound <= truth <= r.upper_bound and r.upper_bound - r.lower_bound < 1e-9
