"""A continuous draw read directly by a non-affine comparison (not through another draw's argument) is
conditioned on with cells too: a shared random scale (s * z), a nonlinear function of one Gamma draw."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import integrate, special, stats

import psp_lang.api as api

SCALE = """bool S(double shape, double rate, double[] mu, double[] limit) {
  double s ~ Gamma(shape, rate);
  bool ok = True;
  for (int i = 0; i < len(mu); i++) { double z ~ Gaussian(0.0, 1.0); ok = ok && (mu[i] + s * z < limit[i]); }
  return ok;
}"""

BRAKE = """bool S(double v, double shape, double rate, double gap) {
  double decel ~ Gamma(shape, rate);
  return v * v / (2.0 * decel) < gap;
}"""


def _inside(r, truth: float, width: float) -> None:  # type: ignore[no-untyped-def]
    assert r.lower_bound <= truth + 1e-12 and truth - 1e-12 <= r.upper_bound, (r.lower_bound, truth, r.upper_bound)
    assert r.upper_bound - r.lower_bound <= width, (r.lower_bound, r.upper_bound, r.method, r.notes)


@pytest.mark.parametrize("shape,rate,mu,limit", [(4.0, 8.0, [0.0, 0.5, 1.0], [1.5, 2.0, 2.2]),
                                                 (0.5, 0.1, [0.0], [3.0]), (50.0, 5.0, [1.0, -1.0], [4.0, 2.0])])
def test_a_shared_random_scale(shape: float, rate: float, mu: list[float], limit: list[float]) -> None:
    d = np.array(limit) - np.array(mu)

    def given(s: float) -> float:
        return float(np.prod(special.ndtr(d / s))) * stats.gamma.pdf(s, shape, scale=1 / rate)

    truth = integrate.quad(given, 0, np.inf, epsabs=1e-13, limit=400)[0]
    r = api.load(SCALE).query({"shape": shape, "rate": rate, "mu": mu, "limit": limit})
    _inside(r, truth, 2e-3)
    assert "hierarchical" in r.method


@pytest.mark.parametrize("v,shape,rate,gap,width", [(20.0, 6.0, 1.0, 50.0, 2e-3), (10.0, 0.05, 0.05, 1.0, 2e-3),
                                                   (30.0, 1e3, 1e2, 45.0, 2e-3), (10.0, 1e-3, 1e-3, 1.0, 1.0)])
def test_a_nonlinear_function_of_one_gamma_draw(v: float, shape: float, rate: float, gap: float, width: float) -> None:
    # v^2 / (2 d) < gap  <=>  d > v^2 / (2 gap); shape 1e-3 puts almost all mass below 1e-300: sound, not tight
    truth = float(stats.gamma.sf(v * v / (2 * gap), shape, scale=1 / rate))
    r = api.load(BRAKE).query({"v": v, "shape": shape, "rate": rate, "gap": gap})
    _inside(r, truth, width)
