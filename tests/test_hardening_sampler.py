"""The Monte Carlo sampler: invalid draw parameters are counted (never clamped, never a crash), the intervals
cover every way of resolving them, memory and the sample count are bounded, and the alarm interval is wide."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy import stats

from psp_lang import api, driver
from psp_lang.diagnostics import CompileError
from psp_lang.distributions import POISSON_MAX_RATE
from psp_lang.inference import sampling
from psp_lang.inference.params import bind_values
from psp_lang.inference.plan import build_plan
from psp_lang.inference.sampling import (
    ALARM_CONFIDENCE,
    MAX_CHUNK_ELEMENTS,
    MAX_SAMPLES,
    Sampler,
    clopper_pearson,
)

ROOT = Path(__file__).resolve().parent.parent
PHI = stats.norm.cdf


def sample(src: str, params: dict[str, object], n: int = 20_000, seed: int = 1) -> tuple[sampling.SamplingResult,
                                                                                       Sampler]:
    """Compile and sample directly (no argument checks of the api in front: the sampler must stand alone)."""
    ir = driver.compile_source(driver.source_from_bytes("t.psp", src.encode()), params=params).ir
    vals = build_plan(ir).det.run(bind_values(ir, params))
    s = Sampler(ir)
    return s.run(vals, n, seed), s


def assert_consistent(r: sampling.SamplingResult) -> None:
    """The invariants a user relies on: numbers, ordered, the interval formula with invalid runs."""
    for x in (r.estimate, r.ci_low, r.ci_high, r.alarm_low, r.alarm_high):
        assert math.isfinite(x)
    assert 0 <= r.invalid <= r.samples and 0 <= r.successes <= r.samples - r.invalid
    assert 0 <= r.alarm_low <= r.ci_low <= r.estimate <= r.ci_high <= r.alarm_high <= 1
    assert r.estimate == r.successes / r.samples
    assert r.ci_low == clopper_pearson(r.successes, r.samples, r.confidence)[0]
    assert r.ci_high == clopper_pearson(r.successes + r.invalid, r.samples, r.confidence)[1]
    assert (r.invalid > 0) == bool(r.notes)


def near(count: int, n: int, p: float) -> bool:
    return abs(count / n - p) <= 5 * math.sqrt(max(p * (1 - p), 1e-4) / n)


# --- class 1: invalid random parameters are counted, not clamped ------------------------------------------

RANDOM_INVALID = [  # (program, fraction of runs with an invalid draw, words of the note)
    ("bool F(double s) {\n v = Gaussian(0.0, s);\n x = Gaussian(0.0, v);\n return x < 1.0; }",
     0.5, "a Gaussian with a variance that is negative"),
    ("bool F(double s) {\n p = Gaussian(0.5, s);\n b = Bernoulli(p);\n return b; }",
     2 * (1 - PHI(0.5 / 0.5)), "a Bernoulli with a p outside [0, 1]"),
    ("bool F(double s) {\n a = Gaussian(1.0, s);\n x = Beta(a, 2.0);\n return x < 0.5; }",
     PHI(-1.0 / 0.5), "a Beta with a first parameter (a) that is <= 0"),
    ("bool F(double s) {\n a = Gaussian(1.0, s);\n x = Beta(2.0, a);\n return x < 0.5; }",
     PHI(-1.0 / 0.5), "a Beta with a second parameter (b) that is <= 0"),
    ("bool F(double s) {\n a = Gaussian(1.0, s);\n x = Gamma(a, 1.0);\n return x < 0.5; }",
     PHI(-1.0 / 0.5), "a Gamma with a shape that is <= 0"),
    ("bool F(double s) {\n a = Gaussian(1.0, s);\n x = Gamma(2.0, a);\n return x < 0.5; }",
     PHI(-1.0 / 0.5), "a Gamma with a rate that is <= 0"),
    ("bool F(double s) {\n a = Gaussian(1.0, s);\n x = Exponential(a);\n return x < 0.5; }",
     PHI(-1.0 / 0.5), "an Exponential with a rate that is <= 0"),
    ("bool F(double s) {\n a = Gaussian(1.0, s);\n x = Poisson(a);\n return x > 0; }",
     PHI(-1.0 / 0.5), "a Poisson with a rate that is negative"),
    ("bool F(double s) {\n c = Gaussian(0.0, s); double[2] mu; double[2, 2] S;\n S[0, 0] = 1.0; S[1, 1] = 1.0;"
     " S[0, 1] = c; S[1, 0] = c; w = Gaussian(mu, S);\n return w[0] < 0.0; }",
     2 * (1 - PHI(1.0 / 0.5)), "a Gaussian with a covariance that is not finite, symmetric and positive"),
]


@pytest.mark.parametrize("src,fraction,words", RANDOM_INVALID)
def test_invalid_random_parameters_are_counted(src: str, fraction: float, words: str) -> None:
    r, _ = sample(src, {"s": 0.25})
    assert_consistent(r)
    assert near(r.invalid, r.samples, fraction)
    assert len(r.notes) == 1 and words in r.notes[0] and " at line 3" in r.notes[0]
    assert r.notes[0].startswith(f"{r.invalid:,} of 20,000 samples drew from ")


def test_bernoulli_closed_form_with_invalid_p() -> None:
    """p ~ N(0.5, 0.25): a valid run returns True with probability E[p; 0 <= p <= 1] = P(valid) / 2."""
    r, _ = sample(RANDOM_INVALID[1][0], {"s": 0.25}, n=40_000)
    valid = 1 - RANDOM_INVALID[1][1]
    assert near(r.successes, r.samples, valid / 2)
    assert r.ci_low < valid / 2 and r.ci_high > valid / 2 + (1 - valid)  # covers "every invalid run is True"


def test_invalid_runs_are_attributed_once_to_the_first_bad_draw() -> None:
    """A NaN from the first bad draw flows into the next: counted once, at the first line."""
    src = "bool F(double s) {\n v = Gaussian(0.0, s);\n x = Gaussian(0.0, v);\n y = Gaussian(x, v);\n return y < 1.0; }"
    r, _ = sample(src, {"s": 1.0})
    assert near(r.invalid, r.samples, 0.5)
    assert len(r.notes) == 1 and "at line 3" in r.notes[0]


def test_api_surfaces_the_note_and_the_interval_covers_the_bound() -> None:
    r = api.load(RANDOM_INVALID[0][0]).query({"s": 1.0}, samples=5000, seed=3)
    assert r.sampling is not None and r.sampling.invalid > 0
    assert any("samples drew from a Gaussian with a variance that is negative" in n for n in r.notes)
    assert not r.disagreement
    out = r.to_json()["sampling"]
    assert out["invalid"] == r.sampling.invalid and out["notes"] == r.sampling.notes


# --- class 2: numpy's own errors never escape ----------------------------------------------------------------

NUMPY_RAISES = [  # (program, params, all runs invalid?)
    ("bool F(double l) { x = Poisson(l); return x > 5; }", {"l": 1e20}, True),
    ("bool F(double l) { a = Gaussian(0.0, l); r = exp(a); x = Poisson(r); return x > 5; }", {"l": 2000.0}, False),
    ("bool F(double l) { a = Gaussian(0.0, l); x = Poisson(a); return x > 5; }", {"l": 1.0}, False),
    ("bool F(double l) { a = Gaussian(0.0, l); r = log(a); x = Poisson(r); return x > 0; }", {"l": 1.0}, False),
    ("bool F(double l) { a = Gaussian(0.0, l); x = Gamma(a, a); return x > 1.0; }", {"l": 1.0}, False),
    ("bool F(double l) { a = Gaussian(0.0, l); x = Beta(a, 1.0); return x > 0.5; }", {"l": 1.0}, False),
    ("bool F(double l) { x = Exponential(1.0 / l); return x < 1.0; }", {"l": 0.0}, True),
    ("bool F(double l) { a = Gaussian(1.0, 0.0); x = Exponential(a / l); return x < 1.0; }", {"l": 0.0}, True),
    ("bool F(double l) { x = Beta(l, l); return x < 0.5; }", {"l": 1e308}, True),
]


@pytest.mark.parametrize("src,params,all_invalid", NUMPY_RAISES)
def test_numpy_sampler_errors_are_invalid_draws(src: str, params: dict[str, object], all_invalid: bool) -> None:
    r, _ = sample(src, params, n=5000)
    assert_consistent(r)
    assert r.invalid > 0 and (r.invalid == r.samples) == all_invalid
    if all_invalid:
        assert (r.ci_low, r.ci_high) == (0.0, 1.0)


def test_poisson_limit_is_numpy_limit() -> None:
    # the language's limit (distributions.POISSON_MAX_RATE, below numpy's ~9.2e18): a larger rate is invalid
    r, _ = sample("bool F(double l) { x = Poisson(l); return x > 5; }", {"l": POISSON_MAX_RATE}, n=100)
    assert r.invalid == 0 and r.successes == 100
    r, _ = sample("bool F(double l) { x = Poisson(l); return x > 5; }",
                  {"l": float(np.nextafter(POISSON_MAX_RATE, math.inf))}, n=100)
    assert r.invalid == 100 and "a rate that is negative, above 1e+18, NaN or infinite" in r.notes[0]


def test_cli_poisson_1e20_is_not_an_internal_error(tmp_path: Path) -> None:
    (tmp_path / "p.psp").write_text("bool F(double l) {\n  x = Poisson(l);\n  return x > 5;\n}\n")
    (tmp_path / "p.json").write_text(json.dumps({"l": 1e20}))
    run = subprocess.run([sys.executable, "-m", "psp_lang", "query", str(tmp_path / "p.psp"), str(tmp_path / "p.json"),
                          "--samples", "1000"], capture_output=True, text=True, timeout=120)
    # a rate computed from the parameters is checked against the family's rules before any work
    assert run.returncode == 2, run.stderr
    assert ":2:7: error: Poisson: the rate must be at most 1e+18, found 1e+20 (from parameter 'l')" in run.stderr
    assert "Traceback" not in run.stderr


# --- class 3: bounded memory and sample count ----------------------------------------------------------------

def test_chunk_working_set_is_bounded() -> None:
    big = "bool F(double[] t) { bool ok = True;\n for (int i = 0; i < len(t); i++) { e = Gaussian(t[i], 1.0);" \
          " ok = ok && (e < 10.0); }\n return ok; }"
    ir = driver.compile_source(driver.source_from_bytes("t.psp", big.encode()), params={"t": [0.0] * 3000}).ir
    s = Sampler(ir)
    for n in (1, 10_000, MAX_SAMPLES):
        c = s.chunk_size(n)
        assert 1 <= c <= n and c * s.width <= MAX_CHUNK_ELEMENTS
    s.width = 10 * MAX_CHUNK_ELEMENTS  # a program far wider than the budget still gets one sample per chunk
    assert s.chunk_size(10_000) == 1


def test_5000_step_program_memory_peak() -> None:
    """A 5,000-step walk: the sampler's numpy peak stays under 300 MB at 10^4 samples (in a subprocess)."""
    code = textwrap.dedent("""
        import resource, tracemalloc
        resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30))
        from psp_lang import driver
        from psp_lang.inference.sampling import Sampler
        src = '''bool F() { double x = 0.0; bool ok = True;
          for (int i = 0; i < 5000; i++) { e = Gaussian(0.0, 0.01); x = x + e; ok = ok && (x < 3.0); } return ok; }'''
        ir = driver.compile_source(driver.source_from_bytes("w.psp", src.encode())).ir
        import numpy as np
        vals = np.zeros(len(ir.nodes) + 1)
        for n in ir.nodes:
            if n.op == "const":
                vals[n.id] = float(n.attr)
        s = Sampler(ir)
        tracemalloc.start()
        c = s.chunk_size(10_000)
        assert c == s.chunk_size(c) < 10_000  # 10^4 samples run in chunks of c: one chunk has the same peak
        r = s.run(vals, c, 0)
        print(tracemalloc.get_traced_memory()[1], r.samples, r.invalid)
    """)
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=180,
                         cwd=ROOT, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert run.returncode == 0, run.stderr
    peak, n, invalid = map(int, run.stdout.split())
    assert n > 100 and invalid == 0 and peak < 300e6


def test_samples_limit_checked_before_work() -> None:
    _, s = sample("bool F(double m) { x = Gaussian(m, 1.0); return x < 0.0; }", {"m": 0.0}, n=10)
    vals = np.zeros(len(s.ir.nodes) + 1)
    with pytest.raises(CompileError) as e:
        s.run(vals, MAX_SAMPLES + 1, 0)
    assert "100,000,001 samples is above the sampler's limit of 100,000,000" in e.value.render()
    assert "--samples 100000000" in e.value.render()
    for bad in (-1, 2.5, True, "10"):
        with pytest.raises(CompileError, match="number of samples"):
            s.run(vals, bad, 0)  # type: ignore[arg-type]
    for conf in (0.0, 1.0, 1.5, math.nan):
        with pytest.raises(CompileError, match="confidence"):
            s.run(vals, 10, 0, confidence=conf)


def test_cli_too_many_samples_is_exit_2(tmp_path: Path) -> None:
    (tmp_path / "p.psp").write_text("bool F(double m) { x = Gaussian(m, 1.0); return x < 0.0; }\n")
    (tmp_path / "p.json").write_text(json.dumps({"m": 0.0}))
    run = subprocess.run([sys.executable, "-m", "psp_lang", "query", str(tmp_path / "p.psp"), str(tmp_path / "p.json"),
                          "--samples", str(10 ** 9)], capture_output=True, text=True, timeout=60)
    assert run.returncode == 2 and "0<=x<=100000000" in run.stderr  # the CLI's range check comes first


# --- class 4: NaN / infinite deterministic values feeding draws ---------------------------------------------

@pytest.mark.parametrize("src", [
    "bool F(double m) { x = Gaussian(log(m - 1.0), 1.0); return x < 0.0; }",
    "bool F(double m) { x = Gaussian(0.0, sqrt(m - 1.0)); return x < 0.0; }",
    "bool F(double m) { x = Gaussian(1.0 / (m - 0.5), 1.0); return x < 0.0; }",
    "bool F(double m) { x = Bernoulli(log(m - 1.0)); return x; }",
    "bool F(double m) { double[2] mu; mu[0] = log(m - 1.0); double[2, 2] S; S[0, 0] = 1.0; S[1, 1] = 1.0;"
    " w = Gaussian(mu, S); return w[1] < 0.0; }",
])
def test_nan_deterministic_parameters_are_invalid_draws(src: str) -> None:
    r, _ = sample(src, {"m": 0.5}, n=1000)
    assert_consistent(r)
    assert r.invalid == 1000 and (r.ci_low, r.ci_high) == (0.0, 1.0) and r.successes == 0


def test_nan_from_a_random_value_feeding_a_mean() -> None:
    """u ~ N(0.5, 1); x ~ N(log u, 1): the runs with u <= 0 are invalid, the rest are exact."""
    r, _ = sample("bool F(double m) { u = Gaussian(m, 1.0); x = Gaussian(log(u), 1.0); return x < 0.0; }",
                  {"m": 0.5}, n=40_000)
    assert near(r.invalid, r.samples, PHI(-0.5))
    assert r.notes and "a mean that is NaN or infinite" in r.notes[0]


# --- class 5: the alarm interval -------------------------------------------------------------------------------

def test_alarm_interval_is_wide_and_covers_invalid_runs() -> None:
    r, _ = sample(RANDOM_INVALID[0][0], {"s": 1.0}, n=10_000)
    assert r.alarm_confidence == ALARM_CONFIDENCE == 1 - 1e-9
    assert r.alarm_low == clopper_pearson(r.successes, r.samples, ALARM_CONFIDENCE)[0]
    assert r.alarm_high == clopper_pearson(r.successes + r.invalid, r.samples, ALARM_CONFIDENCE)[1]
    assert r.alarm_low < r.ci_low and r.alarm_high > r.ci_high
    # without invalid runs: at 10^4 samples the alarm interval is about 6.1 / 2.6 times as wide as the 99% one
    r, _ = sample("bool F(double m) { x = Gaussian(m, 1.0); return x < 0.0; }", {"m": 0.0}, n=10_000)
    assert r.invalid == 0 and not r.notes
    assert 2.2 < (r.alarm_high - r.alarm_low) / (r.ci_high - r.ci_low) < 2.6
    assert r.alarm_low <= 0.5 <= r.alarm_high


def test_result_stays_backward_compatible() -> None:
    r = sampling.SamplingResult(0.5, 0.4, 0.6, 100, 50, 0.99, 0, 0.1)
    assert r.invalid == 0 and r.notes == [] and (r.alarm_low, r.alarm_high) == (0.0, 1.0)
    assert {"estimate", "ci_low", "ci_high", "samples", "confidence", "seed", "seconds"} <= set(r.to_json())


# --- class 6: fuzz -------------------------------------------------------------------------------------------

FAMILIES = {  # name -> (argument count, closed form of Pr(x < t) for valid deterministic arguments, or None)
    "Gaussian": (2, lambda a, b, t: PHI((t - a) / math.sqrt(b)) if b > 0 else float(a < t)),
    "Bernoulli": (1, None),
    "Beta": (2, lambda a, b, t: stats.beta.cdf(t, a, b)),
    "Gamma": (2, lambda a, b, t: stats.gamma.cdf(t, a, scale=1 / b)),
    "Exponential": (1, lambda a, _b, t: 1 - math.exp(-a * t) if t > 0 else 0.0),
    "Poisson": (1, lambda a, _b, t: stats.poisson.cdf(math.ceil(t) - 1, a) if t > 0 else 0.0),
}
VALUES = st.sampled_from([0.0, 0.3, 1.0, 2.5, -1.0, 1e-300, 1e300, 1e20])
# NaN and infinities cannot be parameters (rejected on input): they are computed from z = 0
SPECIAL = st.sampled_from(["{}", "{}", "{}", "log(z - 1.0)", "1.0 / z", "-1.0 / z", "{} * 1e300 * 1e300"])


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
@given(st.sampled_from(sorted(FAMILIES)), VALUES, VALUES, SPECIAL, SPECIAL, st.sampled_from([0.5, 1.0, 3.0]),
       st.sampled_from(["det", "random"]))
def test_fuzz_draw_parameters(family: str, a: float, b: float, ea: str, eb: str, t: float, how: str) -> None:
    """Generated draws with (possibly invalid, possibly random) parameters: the sampler never raises, its
    result is consistent, and where the parameters are valid and deterministic it matches the closed form."""
    arity, cdf = FAMILIES[family]
    args = "a, b" if arity == 2 else "a"
    cmp = "x" if family == "Bernoulli" else "x < t"
    ea, eb = ea.format("a0"), eb.format("b0")
    pre = (f" u = Gaussian(0.0, 1.0);\n a = {ea} + u * b0;\n b = {eb} + u;\n" if how == "random"
           else f" a = {ea};\n b = {eb};\n")
    src = f"bool F(double a0, double b0, double t, double z) {{\n{pre} x = {family}({args});\n return {cmp}; }}"
    r, _ = sample(src, {"a0": a, "b0": b, "t": t, "z": 0.0}, n=2000, seed=5)
    assert_consistent(r)
    plain = ea == "a0" and (eb == "b0" or arity == 1)
    moderate = all(v == 0 or 1e-10 < abs(v) < 1e10 for v in (a, b))  # else the draw rounds (Beta(0.3, 1e-300) -> 1.0)
    if how == "det" and plain and r.invalid == 0 and cdf is not None and moderate:
        assert near(r.successes, r.samples, float(cdf(a, b, t)))
    if how == "det" and plain and family == "Bernoulli" and r.invalid == 0:
        assert near(r.successes, r.samples, a)
    with np.errstate(all="ignore"):
        a_value = {"log(z - 1.0)": np.nan, "1.0 / z": np.inf, "-1.0 / z": -np.inf,
                   "a0 * 1e300 * 1e300": np.float64(a) * 1e300 * 1e300}.get(ea, a)
    if how == "det" and not plain and ea != "a0" and not np.isfinite(a_value):
        assert r.invalid == r.samples or family == "Bernoulli" and ea.startswith("-")  # NaN or +-inf: invalid


def test_sampling_work_is_bounded_and_the_cut_is_said(monkeypatch: pytest.MonkeyPatch) -> None:
    import psp_lang.inference.sampling as S

    monkeypatch.setattr(S, "MAX_SAMPLE_WORK", 50_000)
    src = ("bool F(double c) { double p = 0.0; for (int i = 0; i < 100; i++) { double d = Gaussian(0.0, 1.0); "
           "p = p + d; } return p < c; }")
    r, _ = sample(src, {"c": 10.0}, n=10_000)
    assert r.samples < 10_000 and r.samples * 100 <= 2 * 50_000
    assert "ran" in r.notes[0] and "of the 10,000 samples asked for" in r.notes[0]
