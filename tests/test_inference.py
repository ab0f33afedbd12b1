"""Inference: closed-form answers, the paper's examples against Monte Carlo, and the query contract."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from scipy import stats

import psp_lang.api as api
from psp_lang.diagnostics import CompileError

from .conftest import EXAMPLES

PHI = stats.norm.cdf


def q(src: str, params: dict, **kw):  # type: ignore[no-untyped-def]
    return api.load(src).query(params, **kw)


def assert_exact(r, truth: float, tol: float = 1e-6) -> None:  # type: ignore[no-untyped-def]
    assert r.lower_bound <= truth + 1e-9 and r.upper_bound >= truth - 1e-9, (r.lower_bound, truth, r.upper_bound)
    assert r.upper_bound - r.lower_bound < tol, (r.lower_bound, r.upper_bound, r.method)


def test_single_gaussian_atom() -> None:
    r = q("bool S(double m, double v, double t) { g = Gaussian(m, v); return g > t; }", {"m": 1.0, "v": 4.0, "t": 0.5})
    assert_exact(r, 1 - PHI(0.5, 1.0, 2.0))


def test_tail_probability_keeps_its_digits() -> None:
    r = q("bool S(double t) { g = Gaussian(0.0, 1.0); return g < t; }", {"t": 7.5})
    assert r.fail_upper == pytest.approx(stats.norm.sf(7.5), rel=1e-6)
    assert 0 < 1 - r.lower_bound < 1e-12


def test_multivariate_half_plane() -> None:
    mu, S, x = np.array([0.4, -0.2]), np.array([[1.0, 0.3], [0.3, 0.5]]), np.array([1.0, 2.0])
    r = q("bool S(double[2] x, double[2] Mu, double[2,2] Sigma) { w = Gaussian(Mu, Sigma); "
          "return w[0]*x[0] + w[1]*x[1] > 0; }", {"x": x.tolist(), "Mu": mu.tolist(), "Sigma": S.tolist()})
    assert_exact(r, PHI(mu @ x / math.sqrt(x @ S @ x)))


def test_independent_atoms_factorise() -> None:
    src = """bool S(double[] m) { bool ok = True;
      for (int i = 0; i < len(m); i++) { g = Gaussian(m[i], 1.0); ok = ok && g > 0; } return ok; }"""
    m = [0.5, 1.0, 2.0, 3.0]
    r = q(src, {"m": m})
    assert r.method == "exact"
    assert_exact(r, float(np.prod(PHI(m))))


def test_interval_on_one_draw_and_abs() -> None:
    r = q("bool S(double c) { g = Gaussian(0.0, 1.0); return abs(g) < c && !(g > 0.5 && g < 0.7); }", {"c": 1.0})
    assert_exact(r, PHI(1) - PHI(-1) - (PHI(0.7) - PHI(0.5)))


def test_two_correlated_directions_rectangle() -> None:
    src = """bool S(double a) { x = Gaussian(0.0, 1.0); y = Gaussian(0.0, 1.0);
      double u = x + y; double v = x - 0.5 * y; return (u < a) && (v > -a); }"""
    r = q(src, {"a": 1.0})
    truth = stats.multivariate_normal([0, 0], [[2.0, -0.5], [-0.5, 1.25]]).cdf([1.0, 1.0])
    assert_exact(r, truth, 1e-6)


def test_point_mass_variance_zero() -> None:
    r = q("bool S(double v) { g = Gaussian(2.0, v); return g >= 2.0; }", {"v": 0.0})
    assert r.lower_bound == pytest.approx(1.0) and r.upper_bound == pytest.approx(1.0)


@pytest.mark.parametrize("dist,params,cdf", [
    ("Beta(2.0, 5.0)", 0.3, stats.beta(2, 5).cdf(0.3)),
    ("Gamma(3.0, 2.0)", 1.2, stats.gamma(3, scale=0.5).cdf(1.2)),
    ("Exponential(0.5)", 2.0, stats.expon(scale=2).cdf(2.0)),
])
def test_other_families_by_cdf(dist: str, params: float, cdf: float) -> None:
    r = q(f"bool S(double t) {{ d = {dist}; return d < t; }}", {"t": params})
    assert_exact(r, cdf)


def test_poisson_point_masses() -> None:
    r = q("bool S(double t) { k = Poisson(3.0); return k <= t && k != 2; }", {"t": 4.0})
    assert_exact(r, stats.poisson(3).cdf(4) - stats.poisson(3).pmf(2))


def test_bernoulli_sensor_example_closed_form() -> None:
    p = json.loads((EXAMPLES / "sensor_failure.params.json").read_text())
    r = api.load(EXAMPLES / "sensor_failure.psp").query(p)
    seen = [1 - f for b, f in zip(p["beamRange"], p["failureProb"]) if b > p["obstacleRange"]]
    detect = 1 - np.prod([1 - s for s in seen])
    brake = stats.gamma(p["brake_shape"], scale=1 / p["brake_rate"]).cdf(p["obstacleRange"])
    assert_exact(r, detect * brake)


def test_disjunction_eventually() -> None:
    src = """bool S(double[] t) { g = Gaussian(0.0, 1.0); bool any = False;
      for (int i = 0; i < len(t); i++) any = any || (g > t[i]); return any; }"""
    r = q(src, {"t": [2.0, 1.0, 3.0]})
    assert_exact(r, 1 - PHI(1.0))


@pytest.mark.parametrize("name,params", [
    ("avoid_obstacle", "avoid_obstacle.params.json"),
    ("avoid_obstacle_any", "avoid_obstacle_any.T300.json"),
    ("battery_aware_flight", "battery_aware_flight.T300.json"),
    ("avoid_car_crash", "avoid_car_crash.T300.json"),
    ("reach_goal", "reach_goal.params.json"),
    ("braking_dynamics", "braking_dynamics.params.json"),
    ("lane_keeping", "lane_keeping.params.json"),
    ("sensor_failure", "sensor_failure.params.json"),
])
def test_examples_against_monte_carlo(name: str, params: str) -> None:
    prog = api.load(EXAMPLES / f"{name}.psp")
    r = prog.query(json.loads((EXAMPLES / params).read_text()), samples=100_000, seed=7)
    s = r.sampling
    se = math.sqrt(max(s.estimate * (1 - s.estimate), 1e-6) / s.samples)
    assert r.lower_bound <= s.estimate + 4 * se
    assert r.upper_bound >= s.estimate - 4 * se
    assert not r.disagreement


def test_figure2_is_exact_and_figure1_tighter_than_union_bound() -> None:
    p2 = json.loads((EXAMPLES / "battery_aware_flight.T300.json").read_text())
    r2 = api.load(EXAMPLES / "battery_aware_flight.psp").query(p2)
    assert r2.method == "exact" and r2.upper_bound - r2.lower_bound < 1e-9
    p1 = json.loads((EXAMPLES / "avoid_obstacle_any.T300.json").read_text())
    prog = api.load(EXAMPLES / "avoid_obstacle_any.psp")
    r1 = prog.query(p1)
    x, mu, S = np.array(p1["x"]), np.array(p1["Mu"]), np.array(p1["Sigma"])
    fails = PHI(-(x @ mu) / np.sqrt(np.einsum("ij,jk,ik->i", x, S, x)))
    boole = 1 - fails.sum()
    assert r1.lower_bound > boole and 1 - r1.lower_bound < (1 - boole) / 10


def test_graph_gives_same_answer_as_source(tmp_path) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "g.json"
    subprocess.run([sys.executable, "-m", "psp_lang", "compile", str(EXAMPLES / "avoid_car_crash.psp"), "--params",
                    str(EXAMPLES / "avoid_car_crash.params.json"), "-o", str(out)], check=True)
    p = json.loads((EXAMPLES / "avoid_car_crash.params.json").read_text())
    a = api.load(EXAMPLES / "avoid_car_crash.psp").query(p)
    b = api.load(out).query(p)
    assert (a.lower_bound, a.upper_bound) == (b.lower_bound, b.upper_bound)


def test_plan_is_reused_per_shape() -> None:
    prog = api.load(EXAMPLES / "avoid_car_crash.psp")
    p = json.loads((EXAMPLES / "avoid_car_crash.params.json").read_text())
    prog.query(p)
    r = prog.query(dict(p, mu_x=4.0))
    assert len(prog._cache) == 1 and r.timings["compile"] < 1e-3
    prog.query(json.loads((EXAMPLES / "avoid_car_crash.T300.json").read_text()))
    assert len(prog._cache) == 2


@pytest.mark.parametrize("change,message", [
    ({"variance": -1.0}, "the variance must be >= 0"),
    ({"variance": float("nan")}, "finite"),
    ({"height": [[1.0, 2.0]]}, "expected an array of rank 1"),
    ({"heightThresh": "high"}, "expected numbers"),
    ({"extra": 1}, "unknown parameter 'extra'"),
])
def test_parameter_errors_name_the_parameter(change: dict, message: str) -> None:
    p = json.loads((EXAMPLES / "battery_aware_flight.params.json").read_text())
    prog = api.load(EXAMPLES / "battery_aware_flight.psp")
    prog.query(p)
    with pytest.raises(CompileError) as e:
        prog.query(dict(p, **change))
    assert message in e.value.render()


def test_missing_parameter() -> None:
    p = json.loads((EXAMPLES / "battery_aware_flight.params.json").read_text())
    del p["variance"]
    with pytest.raises(CompileError) as e:
        api.load(EXAMPLES / "battery_aware_flight.psp").query(p)
    assert "parameter 'variance'" in e.value.render() and "missing" in e.value.render()


def test_cli_query_json_contract() -> None:
    r = subprocess.run([sys.executable, "-m", "psp_lang", "query", str(EXAMPLES / "avoid_obstacle.psp"),
                        str(EXAMPLES / "avoid_obstacle.params.json"), "--format", "json", "--samples", "2000",
                        "--seed", "3", "--threshold", "0.99"], capture_output=True, text=True, check=True)
    out = json.loads(r.stdout)
    for k in ("lower_bound", "upper_bound", "threshold", "verdict", "method", "timings"):
        assert k in out
    assert set(out["sampling"]) >= {"estimate", "ci_low", "ci_high", "samples", "confidence"}
    assert out["verdict"] == "safe" and out["threshold"] == 0.99
    r2 = subprocess.run([sys.executable, "-m", "psp_lang", "query", str(EXAMPLES / "avoid_obstacle.psp"),
                         str(EXAMPLES / "avoid_obstacle.params.json"), "--no-sampling", "--format", "json"],
                        capture_output=True, text=True, check=True)
    skipped = json.loads(r2.stdout)["sampling"]
    assert skipped["samples"] == 0 and skipped["estimate"] is None


def test_query_batch_scores_candidates() -> None:
    prog = api.load(EXAMPLES / "avoid_obstacle_any.psp")
    base = json.loads((EXAMPLES / "avoid_obstacle_any.params.json").read_text())
    cands = [dict(base, x=(np.array(base["x"]) + [0.0, dy]).tolist()) for dy in (-1.0, 0.0, 1.0)]
    rs = prog.query_batch(cands)
    singles = [api.load(EXAMPLES / "avoid_obstacle_any.psp").query(c) for c in cands]
    np.testing.assert_allclose(rs.lower_bound, [r.lower_bound for r in singles], rtol=0, atol=1e-12)
    np.testing.assert_allclose(rs.upper_bound, [r.upper_bound for r in singles], rtol=0, atol=1e-12)
    assert list(rs.verdict) == [r.verdict for r in singles] and rs[0].verdict == "unsafe"
    assert len({r.lower_bound for r in rs}) == 3


def test_query_batch_mixed_shapes_and_bad_candidate() -> None:
    prog = api.load(EXAMPLES / "avoid_car_crash.psp")
    a = json.loads((EXAMPLES / "avoid_car_crash.params.json").read_text())
    b = json.loads((EXAMPLES / "avoid_car_crash.T300.json").read_text())
    rs = prog.query_batch([a, b, dict(a, mu_x=3.0)])
    assert rs.lower_bound[0] == pytest.approx(prog.query(a).lower_bound, abs=1e-12)
    assert rs.lower_bound[1] == pytest.approx(prog.query(b).lower_bound, abs=1e-12)
    with pytest.raises(CompileError) as e:
        prog.query_batch([a, dict(a, sigma_sq=-1.0)])
    assert "candidate 1" in e.value.render() and "variance" in e.value.render()


def test_repeated_threshold_on_a_discrete_draw_counts_once() -> None:
    """Found by the property test: the same Poisson atom twice must not double its point mass."""
    src = """bool S(double[] c) { k ~ Poisson(2.0); bool r = True;
      for (int j = 0; j < 2; j++) r = r && (!(k > 0.0) || c[0] > 1.5 + j); return r; }"""
    assert_exact(q(src, {"c": [-1.0]}), math.exp(-2.0))


def test_noisy_trajectories_are_tight_in_the_plane() -> None:
    """Conjuncts in a 2-D Gaussian space: the angular chain keeps Hunter's bound tight when the
    trajectory order is not the angular order (the chain in source order alone is near Boole here)."""
    prog = api.load(EXAMPLES / "avoid_obstacle_any.psp")
    rng = np.random.default_rng(4)
    T = 50
    base = np.stack([1.0 + 0.05 * np.arange(T), 0.8 * np.sin(np.arange(T) / 10 * 3) - 0.2], axis=1)
    cands = [{"x": base + rng.normal(0, 0.3, size=(T, 2)), "Mu": np.array([1.0, 0.6]),
              "Sigma": np.array([[0.04, 0.01], [0.01, 0.09]])} for _ in range(40)]
    r = prog.query_batch(cands)
    assert np.max(r.upper_bound - r.lower_bound) < 2e-3
    s = prog.query(cands[0], samples=200_000, seed=9).sampling
    se = math.sqrt(s.estimate * (1 - s.estimate) / s.samples)
    assert r.lower_bound[0] <= s.estimate + 4 * se and r.upper_bound[0] >= s.estimate - 4 * se


def test_singular_covariance_still_gets_a_useful_bound() -> None:
    """A valid but singular Sigma (perfectly correlated weights): the plane is degenerate, so the
    source-order chain serves instead of the angular one; the answer must stay sound and useful."""
    x = np.stack([np.linspace(1, 2, 20), np.linspace(-0.2, 0.3, 20)], axis=1)
    p = {"x": x, "Mu": np.array([1.0, 0.5]), "Sigma": np.array([[0.25, 0.25], [0.25, 0.25]])}
    r = api.load(EXAMPLES / "avoid_obstacle_any.psp").query(p, samples=100_000, seed=2)
    s = r.sampling
    se = math.sqrt(max(s.estimate * (1 - s.estimate), 1e-6) / s.samples)
    assert r.lower_bound <= s.estimate + 4 * se and r.upper_bound >= s.estimate - 4 * se
    assert r.lower_bound > 0.5


DISTANCE = """bool Clear(double[] ox, double[] oy, double r, double sx, double sy) {
  dx = Gaussian(0.0, sx);
  dy = Gaussian(0.0, sy);
  bool ok = True;
  for (int i = 0; i < len(ox); i++) {
    double d = sqrt((ox[i] - dx) * (ox[i] - dx) + (oy[i] - dy) * (oy[i] - dy));
    ok = ok && d > r;
  }
  return ok;
}"""


def test_nonlinear_distance_gets_a_tight_certified_bound() -> None:
    """A Euclidean distance is not affine in the draws: certified grid integration, not [0, 1]."""
    p = {"ox": [1.0, 1.2, 1.5, 2.0], "oy": [0.5, 0.3, 0.0, -0.2], "r": 0.6, "sx": 0.2, "sy": 0.1}
    r = api.load(DISTANCE).query(p, samples=400_000, seed=3)
    s = r.sampling
    se = math.sqrt(s.estimate * (1 - s.estimate) / s.samples)
    assert r.method.startswith("grid") and r.upper_bound - r.lower_bound < 5e-3
    assert r.lower_bound <= s.estimate + 4 * se and r.upper_bound >= s.estimate - 4 * se


def test_square_on_one_draw_closed_form() -> None:
    r = q("bool S(double c) { g = Gaussian(0.0, 1.0); return g * g < c; }", {"c": 1.0})
    assert r.lower_bound <= PHI(1) - PHI(-1) + 1e-9 <= r.upper_bound + 2e-9
    assert r.upper_bound - r.lower_bound < 1e-3


def test_package_level_api() -> None:
    import psp_lang

    prog = psp_lang.load("bool S(double t) { g = Gaussian(0.0, 1.0); return g < t; }")
    assert isinstance(prog, psp_lang.Program)
    r = prog.query({"t": 0.0}, threshold=0.4)
    assert isinstance(r, psp_lang.QueryResult) and r.verdict == "safe"
    with pytest.raises(psp_lang.CompileError):
        psp_lang.load("bool S( { }")
