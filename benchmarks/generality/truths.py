"""Ground truths of the generality suite, computed without pspc.

Run by hand: python benchmarks/generality/truths.py [--filter NAME]
Writes truths.json next to this file: for every program NAME.psp and every parameter file
NAME.params.json / NAME.TAG.params.json, the probability that the program returns True, with
its kind (closed form, exact enumeration, quadrature, Monte Carlo) and standard error (0 for
closed forms and enumerations, the integrator's error estimate for quadrature, sqrt(p(1-p)/n)
for Monte Carlo). Each model below is re-derived by hand from the .psp text; nothing here
imports psp_lang. Total run time: a few seconds of enumeration and quadrature plus Monte Carlo
runs of 4e6 to 2.4e7 samples (about a minute on one core).
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import re
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from scipy import integrate, special, stats

HERE = Path(__file__).resolve().parent
MC_SAMPLES = 4_000_000
MC_CHUNK = 500_000

Params = dict[str, Any]
Truth = tuple[float, str, float]  # value, kind, standard error


def phi_cdf(z: float | np.ndarray) -> Any:
    """Standard normal CDF (accurate in both tails)."""
    return special.ndtr(z)


def quad(f: Callable[[float], float], a: float, b: float, **kw: Any) -> tuple[float, float]:
    """Adaptive quadrature with tight tolerances; returns (value, error estimate)."""
    v, e = integrate.quad(f, a, b, epsabs=1e-13, epsrel=1e-11, limit=400, **kw)
    return float(v), float(e)


# ----------------------------------------------------------------------------- discrete, exact
def token_ring6(p: Params) -> Truth:
    """64-state Markov chain; each round's transition enumerates all 2^6 coin outcomes."""
    n = 6
    pc = np.asarray(p["pCopy"], float)
    M = np.zeros((2**n, 2**n))
    for st in range(2**n):
        s = [(st >> i) & 1 == 1 for i in range(n)]
        for coins in itertools.product([False, True], repeat=n):
            w = float(np.prod([pc[i] if c else 1 - pc[i] for i, c in enumerate(coins)]))
            ns = []
            for i in range(n):
                left = s[(i + 5) % 6]
                move = (s[i] != left) and coins[i]
                ns.append(left if move else s[i])
            M[st, sum(1 << i for i, b in enumerate(ns) if b)] += w
    d = np.zeros(2**n)
    d[sum(1 << i for i, b in enumerate(p["init"]) if b)] = 1.0
    for _ in range(int(p["rounds"])):
        d = d @ M
    return float(d[0] + d[2**n - 1]), "exact-enumeration", 0.0


def herman3(p: Params) -> Truth:
    """8-state chain (Herman's protocol), 5 rounds, all 2^3 coin outcomes per round."""
    ph = float(p["pHeads"])
    M = np.zeros((8, 8))
    for st in range(8):
        x = [(st >> i) & 1 == 1 for i in range(3)]
        for coins in itertools.product([False, True], repeat=3):
            w = float(np.prod([ph if c else 1 - ph for c in coins]))
            nx = []
            for i in range(3):
                left = x[(i + 2) % 3]
                nx.append(coins[i] if x[i] == left else left)
            M[st, sum(1 << i for i, b in enumerate(nx) if b)] += w
    d = np.zeros(8)
    d[sum(1 << i for i, b in enumerate(p["init"]) if b)] = 1.0
    for _ in range(5):
        d = d @ M
    tot = 0.0
    for st in range(8):
        x = [(st >> i) & 1 == 1 for i in range(3)]
        tokens = (x[0] == x[2]) + (x[1] == x[0]) + (x[2] == x[1])
        tot += d[st] if tokens == 1 else 0.0
    return tot, "exact-enumeration", 0.0


def absorbing4(p: Params) -> Truth:
    """States nominal, degraded, stopped, crashed; one 4x4 transition matrix per period."""
    r, s, c = float(p["pRecover"]), float(p["pStop"]), float(p["pCrash"])
    d = np.array([1.0, 0.0, 0.0, 0.0])
    for f in p["pFault"]:
        M = np.array([[1 - f, f, 0, 0],
                      [r, (1 - r) * (1 - s) * (1 - c), (1 - r) * s, (1 - r) * (1 - s) * c],
                      [0, 0, 1, 0], [0, 0, 0, 1]])
        d = d @ M
    return float(1.0 - d[3]), "exact-enumeration", 0.0


def markov_twice(p: Params) -> Truth:
    """Forward pass over (slipping) carrying the mass of runs still ok."""
    stay, catch = float(p["pStay"]), float(p["pCatch"])
    m = np.array([1.0, 0.0])  # mass of ok runs with slipping = False / True
    for e in p["pEnter"]:
        new1 = m[0] * e + m[1] * stay
        new0 = m[0] * (1 - e) + m[1] * (1 - stay)
        m = np.array([new0, new1 * catch])
    return float(m.sum()), "exact-enumeration", 0.0


def poisson_binomial_atleast(q: np.ndarray, k: int) -> float:
    """Pr(at least k successes) for independent successes with probabilities q (exact DP)."""
    dist = np.zeros(len(q) + 1)
    dist[0] = 1.0
    for qi in q:
        dist[1:] = dist[1:] * (1 - qi) + dist[:-1] * qi
        dist[0] *= 1 - qi
    return float(dist[k:].sum())


def kofn_bern(p: Params) -> Truth:
    """Poisson-binomial count of working beams."""
    return poisson_binomial_atleast(1 - np.asarray(p["pDrop"], float), int(p["k"])), "exact-enumeration", 0.0


def kofn_gauss(p: Params) -> Truth:
    """Beam i hits with probability (1 - drop_i) * Phi((thr - mu_i) / sd_i); Poisson-binomial count."""
    mu, var = np.asarray(p["muRange"], float), np.asarray(p["varRange"], float)
    q = (1 - np.asarray(p["pDrop"], float)) * phi_cdf((p["thr"] - mu) / np.sqrt(var))
    return poisson_binomial_atleast(q, int(p["k"])), "closed-form", 0.0


def poisson_sum(p: Params) -> Truth:
    """The sum of independent Poissons is Poisson(rateA + rateB)."""
    return float(stats.poisson.cdf(p["capacity"], p["rateA"] + p["rateB"])), "closed-form", 0.0


def poisson_mode(p: Params) -> Truth:
    """Independent periods: product of the two-branch mixtures."""
    fc = stats.poisson.cdf(p["capacity"], p["calmRate"])
    fr = stats.poisson.cdf(p["capacity"], p["rushRate"])
    return float(np.prod([(1 - r) * fc + r * fr for r in p["pRush"]])), "closed-form", 0.0


def poisson_window(p: Params) -> Truth:
    """Pr(lo <= n <= hi) - Pr(n = forbidden) when the forbidden count lies in the window."""
    r, lo, hi, fb = float(p["rate"]), int(p["lo"]), int(p["hi"]), int(p["forbidden"])
    v = float(stats.poisson.cdf(hi, r) - stats.poisson.cdf(lo - 1, r))
    if lo <= fb <= hi:
        v -= float(stats.poisson.pmf(fb, r))
    return v, "closed-form", 0.0


# ----------------------------------------------------------------------------- mixtures
def dropout_two_gauss(p: Params) -> Truth:
    """Pr = pOk Phi((a - muL)/sdL) + (1 - pOk) Phi((b - muC)/sdC)."""
    lo = phi_cdf((p["a"] - p["muLidar"]) / math.sqrt(p["varLidar"]))
    ca = phi_cdf((p["b"] - p["muCam"]) / math.sqrt(p["varCam"]))
    return float(p["pOk"] * lo + (1 - p["pOk"]) * ca), "closed-form", 0.0


def mode_shared_gauss(p: Params) -> Truth:
    """Given x the steps are independent and each factor is piecewise constant in x: sum over the
    intervals between the edges of Pr(x in interval) * product of the factors there."""
    L, R, pl = (np.asarray(p[k], float) for k in ("leftEdge", "rightEdge", "pLeft"))
    cuts = np.unique(np.concatenate([L, R]))
    sd = math.sqrt(p["var"])
    edges = np.concatenate([[-np.inf], cuts, [np.inf]])
    tot = 0.0
    for a, b in itertools.pairwise(edges):
        mid = (a + b) / 2 if np.isfinite(a) and np.isfinite(b) else (b - 1.0 if np.isfinite(b) else a + 1.0)
        fac = float(np.prod(pl * (mid < L) + (1 - pl) * (mid > R)))
        tot += fac * float(phi_cdf((b - p["mu"]) / sd) - phi_cdf((a - p["mu"]) / sd))
    return tot, "closed-form", 0.0


# ----------------------------------------------------------------------------- hierarchical
def gamma_var_gauss(p: Params) -> Truth:
    """E over v ~ Gamma of Phi((thr - mu)/sqrt(v)); Laplace closed form when shape = 1."""
    k, r, z = float(p["shape"]), float(p["rate"]), float(p["thr"] - p["mu"])
    if k == 1.0:  # variance ~ Exponential(r): the error is Laplace with scale 1/sqrt(2r)
        b = 1 / math.sqrt(2 * r)
        return (1 - 0.5 * math.exp(-z / b) if z >= 0 else 0.5 * math.exp(z / b)), "closed-form", 0.0
    v, e = quad(lambda v: stats.gamma.pdf(v, k, scale=1 / r) * phi_cdf(z / math.sqrt(v)) if v > 0 else
                (stats.gamma.pdf(0.0, k, scale=1 / r) * (z > 0)), 0.0, np.inf)
    return v, "quadrature", e


def beta_rate_gauss(p: Params) -> Truth:
    """E over r ~ Beta of Phi((gap - m0 - m1 r) / sqrt(v0 + v1 r))."""
    def f(r: float) -> float:
        return float(stats.beta.pdf(r, p["a"], p["b"]) *
                     phi_cdf((p["gap"] - p["m0"] - p["m1"] * r) / math.sqrt(p["v0"] + p["v1"] * r)))
    v, e = quad(f, 0.0, 1.0)
    return v, "quadrature", e


def beta_detect(p: Params) -> Truth:
    """1 - E[(1 - p)^n] = 1 - B(a, b + n) / B(a, b)."""
    a, b, n = float(p["a"]), float(p["b"]), int(p["n"])
    return float(-math.expm1(special.betaln(a, b + n) - special.betaln(a, b))), "closed-form", 0.0


def poisson_gamma(p: Params) -> Truth:
    """A Gamma(k, rate r) mixture of Poissons is negative binomial(k, r / (r + 1))."""
    k, r = float(p["shape"]), float(p["rate"])
    return float(stats.nbinom.cdf(p["capacity"], k, r / (r + 1))), "closed-form", 0.0


def shared_gamma_exp(p: Params) -> Truth:
    """E[exp(-lambda * sum(mission))] for lambda ~ Gamma(k, r) = (r / (r + sum))^k."""
    k, r, s = float(p["shape"]), float(p["rate"]), float(np.sum(p["mission"]))
    return float((r / (r + s)) ** k), "closed-form", 0.0


def shared_gamma_scale(p: Params) -> Truth:
    """E over s ~ Gamma of prod_i Phi((limit_i - mu_i) / s)."""
    k, r = float(p["shape"]), float(p["rate"])
    gap = np.asarray(p["limit"], float) - np.asarray(p["mu"], float)

    def f(s: float) -> float:
        return float(stats.gamma.pdf(s, k, scale=1 / r) * np.prod(phi_cdf(gap / s))) if s > 0 else 0.0
    v, e = quad(f, 0.0, np.inf)
    return v, "quadrature", e


# ----------------------------------------------------------------------------- sums
def erlang3(p: Params) -> Truth:
    """Sum of 3 iid Exponential(rate) is Erlang(3, rate)."""
    return float(special.gammainc(3.0, p["rate"] * p["deadline"])), "closed-form", 0.0  # no cancellation


def hypoexp(p: Params) -> Truth:
    """Hypoexponential CDF: 1 - (l2 e^{-l1 d} - l1 e^{-l2 d}) / (l2 - l1)."""
    l1, l2, d = float(p["rateDetect"]), float(p["rateAct"]), float(p["deadline"])
    return float(1 - (l2 * math.exp(-l1 * d) - l1 * math.exp(-l2 * d)) / (l2 - l1)), "closed-form", 0.0


def beta_plus_exp(p: Params) -> Truth:
    """Integral over u ~ Beta of Pr(Exponential < budget - u)."""
    B, lam = float(p["budget"]), float(p["rate"])
    v, e = quad(lambda u: float(stats.beta.pdf(u, p["a"], p["b"]) * -math.expm1(-lam * (B - u))), 0.0,
                max(0.0, min(1.0, B)))
    return v, "quadrature", e


def gauss_plus_gamma(p: Params) -> Truth:
    """Integral over o ~ Gamma of Phi((line - mu - o) / sd)."""
    sd = math.sqrt(p["var"])
    v, e = quad(lambda o: float(stats.gamma.pdf(o, p["shape"], scale=1 / p["rate"]) *
                                phi_cdf((p["line"] - p["mu"] - o) / sd)), 0.0, np.inf)
    return v, "quadrature", e


def geofence_box(p: Params) -> Truth:
    """Integral over x of phi_x(x) * Pr(|y| < halfY | x), the conditional of y given x in closed form."""
    mu, S = np.asarray(p["Mu"], float), np.asarray(p["Sigma"], float)
    sx = math.sqrt(S[0, 0])
    beta = S[0, 1] / S[0, 0]
    sc = math.sqrt(S[1, 1] - S[0, 1] ** 2 / S[0, 0])
    hx, hy = float(p["halfX"]), float(p["halfY"])

    def f(x: float) -> float:
        m = mu[1] + beta * (x - mu[0])
        return float(stats.norm.pdf(x, mu[0], sx) * (phi_cdf((hy - m) / sc) - phi_cdf((-hy - m) / sc)))
    v, e = quad(f, -hx, hx)
    return v, "quadrature", e


def first_failure(p: Params) -> Truth:
    """min of independent Exponentials is Exponential(sum of rates)."""
    return float(math.exp(-float(np.sum(p["rate"])) * p["mission"])), "closed-form", 0.0


def parallel_redundancy(p: Params) -> Truth:
    """Pr(max(ta, tb) > m) = 1 - (1 - e^{-a m})(1 - e^{-b m})."""
    m = p["mission"]
    return float(1 - (-math.expm1(-p["rateA"] * m)) * (-math.expm1(-p["rateB"] * m))), "closed-form", 0.0


def brake_gamma(p: Params) -> Truth:
    """v^2 / (2 decel) < gap  <=>  decel > v^2 / (2 gap)."""
    return (float(stats.gamma.sf(p["v"] ** 2 / (2 * p["gap"]), p["shape"], scale=1 / p["rate"])),
            "closed-form", 0.0)


# ----------------------------------------------------------------------------- Monte Carlo
def mc(seed: int, draw: Callable[[np.random.Generator, int], np.ndarray], n: int = MC_SAMPLES,
       chunk: int = MC_CHUNK) -> Truth:
    """Monte Carlo over n runs in chunks; draw(rng, m) returns m booleans. The standard error uses
    p(1-p) floored at 1/n, so an estimate of exactly 0 or 1 still carries an honest error."""
    rng = np.random.default_rng(seed)
    hits = 0
    for start in range(0, n, chunk):
        hits += int(draw(rng, min(chunk, n - start)).sum())
    est = hits / n
    return est, "monte-carlo", math.sqrt(max(est * (1 - est), 1.0 / n) / n)


def drift_corridor(p: Params) -> Truth:
    """Gaussian random walk kept inside (-w, w) at every step, by Monte Carlo."""
    sd = np.sqrt(np.asarray(p["stepVar"], float))
    w = p["halfWidth"]

    def draw(rng: np.random.Generator, n: int) -> np.ndarray:
        y = p["y0"] + np.cumsum(rng.standard_normal((n, len(sd))) * sd, axis=1)
        return np.all(np.abs(y) < w, axis=1)
    return mc(11, draw, 4 * MC_SAMPLES)


def paper_avoid_obstacle(p: Params) -> Truth:
    """w ~ N(Mu, Sigma) in the cone {w : w . x_i > 0 for all i}: exact wedge integral in the whitened
    plane (the radial integral in closed form, the angular one by quadrature); checked by Monte Carlo."""
    x, mu, S = (np.asarray(p[k], float) for k in ("x", "Mu", "Sigma"))
    alpha = np.arctan2(x[:, 1], x[:, 0])
    assert np.all(np.abs(alpha) < math.pi / 2)  # no angle wrapping to handle
    lo, hi = float(np.max(alpha - math.pi / 2)), float(np.min(alpha + math.pi / 2))
    if lo >= hi:
        return 0.0, "closed-form", 0.0
    return wedge_prob(mu, S, lo, hi)


def paper_avoid_obstacle_mc(p: Params) -> Truth:
    """The same model by plain Monte Carlo (a check of the wedge integral)."""
    x, mu, S = (np.asarray(p[k], float) for k in ("x", "Mu", "Sigma"))
    Lc = np.linalg.cholesky(S)

    def draw(rng: np.random.Generator, n: int) -> np.ndarray:
        w = mu + rng.standard_normal((n, 2)) @ Lc.T
        return np.all(w @ x.T > 0, axis=1)
    return mc(12, draw)


def paper_battery_aware_flight(p: Params) -> Truth:
    """Independent batteries: product over the steps with high flight ahead of Pr(battery good);
    step 0 has variance 0, a point mass."""
    h, L = np.asarray(p["height"], float), np.asarray(p["logbatteryLevel"], float)
    tot = 1.0
    for i in range(len(h) - 3):
        if np.any(h[i:i + 3] > p["heightThresh"]):
            var = i * p["variance"]
            tot *= float(L[i] > p["batteryThresh"]) if var == 0 else \
                float(phi_cdf((L[i] - p["batteryThresh"]) / math.sqrt(var)))
    return tot, "closed-form", 0.0


def paper_battery_aware_flight_mc(p: Params) -> Truth:
    """The same model by plain Monte Carlo."""
    h, L = np.asarray(p["height"], float), np.asarray(p["logbatteryLevel"], float)
    T = len(h) - 3
    sd = np.sqrt(np.arange(T) * p["variance"])
    high = np.array([np.any(h[i:i + 3] > p["heightThresh"]) for i in range(T)])

    def draw(rng: np.random.Generator, n: int) -> np.ndarray:
        b = L[:T][high] + rng.standard_normal((n, int(high.sum()))) * sd[high]
        return np.all(b > p["batteryThresh"], axis=1)
    # a check only: long trajectories get fewer samples (the truth itself is the closed form)
    return mc(13, draw, MC_SAMPLES if T <= 20 else 400_000, max(1000, 5_000_000 // max(1, T)))


def paper_avoid_car_crash(p: Params) -> Truth:
    """Four independent Gaussians (position, speed of the other car), by Monte Carlo."""
    x, y, t = (np.asarray(p[k], float) for k in ("x", "y", "t"))
    sd = math.sqrt(p["sigma_sq"])
    th = p["Thresh"]

    def draw(rng: np.random.Generator, n: int) -> np.ndarray:
        z = rng.standard_normal((n, 4)) * sd
        xo, yo = p["mu_x"] + z[:, :1], p["mu_y"] + z[:, 1:2]
        sx, sy = p["mu_sx"] + z[:, 2:3], p["mu_sy"] + z[:, 3:4]
        dx = x - (xo + t * sx)
        dy = y - (yo + t * sy)
        return np.all((np.abs(dx) > th) | (np.abs(dy) > th), axis=1)
    return mc(14, draw, 6 * MC_SAMPLES)


# ----------------------------------------------------------------------------- probes: magnitudes, point masses, rounding
def poisson_support(lam: float) -> np.ndarray:
    """Counts 0..N with N far enough that the Poisson tail beyond it is below 1e-30."""
    return np.arange(int(lam + 40 * math.sqrt(lam) + 60))


def probe_lognormal(p: Params) -> Truth:
    """exp(g) < vmax  <=>  g < log(vmax)."""
    return float(phi_cdf((math.log(p["vmax"]) - p["m"]) / math.sqrt(p["s2"]))), "closed-form", 0.0


def probe_poisson_float(p: Params) -> Truth:
    """Enumerate the counts, comparing n * scale <= limit in IEEE doubles as the program does."""
    ns = poisson_support(p["lambda"])
    ok = np.array([float(n) * float(p["scale"]) <= float(p["limit"]) for n in ns])
    return float(np.sum(stats.poisson.pmf(ns, p["lambda"]) * ok)), "exact-enumeration", 0.0


def probe_int_ops(p: Params) -> Truth:
    """Enumerate the counts: n / 2 truncates (n >= 0), n % 2, floor(n / 2.0)."""
    ns = poisson_support(p["lambda"])
    ok = np.array([(n // 2 >= p["minPairs"]) and (n % 2 == 1) and (math.floor(n / 2.0) <= p["maxHalf"])
                   for n in ns])
    return float(np.sum(stats.poisson.pmf(ns, p["lambda"]) * ok)), "exact-enumeration", 0.0


def probe_gamma_sqrt(p: Params) -> Truth:
    """sqrt(2 e) < vmax  <=>  e < vmax^2 / 2: the regularised lower incomplete gamma."""
    return float(special.gammainc(p["shape"], p["rate"] * p["vmax"] ** 2 / 2)), "closed-form", 0.0


def probe_beta_small(p: Params) -> Truth:
    """The regularised incomplete beta."""
    return float(special.betainc(p["a"], p["b"], p["thr"])), "closed-form", 0.0


def probe_point_mass(p: Params) -> Truth:
    """The flags and the point mass always pass; only the ordinary Gaussian check is random."""
    return float(phi_cdf((p["thr"] - p["mu"]) / math.sqrt(p["var"]))), "closed-form", 0.0


def probe_abs_square(p: Params) -> Truth:
    """|e| < half and e^2 < cost  <=>  |e| < min(half, sqrt(cost))."""
    c, sd = min(p["half"], math.sqrt(p["cost"])), math.sqrt(p["var"])
    return float(phi_cdf((c - p["mu"]) / sd) - phi_cdf((-c - p["mu"]) / sd)), "closed-form", 0.0


def probe_max_gauss(p: Params) -> Truth:
    """max < limit  <=>  all below: product of Phi."""
    mu, var = np.asarray(p["mu"], float), np.asarray(p["var"], float)
    return float(np.prod(phi_cdf((p["limit"] - mu) / np.sqrt(var)))), "closed-form", 0.0


def probe_skellam(p: Params) -> Truth:
    """Sum over departures d of Pr(d) * Pr(arrivals <= d + room)."""
    ds = poisson_support(p["outRate"])
    return (float(np.sum(stats.poisson.pmf(ds, p["outRate"]) * stats.poisson.cdf(ds + p["room"], p["inRate"]))),
            "exact-enumeration", 0.0)


def probe_count_plus_gauss(p: Params) -> Truth:
    """Sum over counts n of Pr(n) * Phi((limit - n w - mu) / sd)."""
    ns = poisson_support(p["lambda"])
    z = (p["limit"] - ns * p["w"] - p["mu"]) / math.sqrt(p["var"])
    return float(np.sum(stats.poisson.pmf(ns, p["lambda"]) * phi_cdf(z))), "exact-enumeration", 0.0


def probe_parity(p: Params) -> Truth:
    """Pr(even number of flips) = (1 + prod(1 - 2 p_i)) / 2."""
    return float((1 + np.prod(1 - 2 * np.asarray(p["pFlip"], float))) / 2), "closed-form", 0.0


def probe_exp_extreme(p: Params) -> Truth:
    """(1 - exp(-fast tFast)) * exp(-slow tSlow), the products formed in doubles as the program's inputs."""
    return float(-math.expm1(-p["fast"] * p["tFast"]) * math.exp(-p["slow"] * p["tSlow"])), "closed-form", 0.0


def probe_singular_cov(p: Params) -> Truth:
    """Rank-1 covariance [[v, v], [v, v]] with equal means: w0 = w1 a.s., the difference is exactly 0,
    so the first check always holds and the second is Pr(2 w0 < thr)."""
    mu, S = np.asarray(p["Mu"], float), np.asarray(p["Sigma"], float)
    assert mu[0] == mu[1] and S[0, 0] == S[0, 1] == S[1, 0] == S[1, 1]
    return float(phi_cdf((p["thr"] / 2 - mu[0]) / math.sqrt(S[0, 0]))), "closed-form", 0.0


def probe_nan(p: Params) -> Truth:
    """sqrt(c < 0) is NaN; x < NaN is false (IEEE), so only y < thr is random."""
    assert p["c"] < 0
    return float(phi_cdf((p["thr"] - p["mu"]) / math.sqrt(p["var"]))), "closed-form", 0.0


def probe_log_gauss(p: Params) -> Truth:
    """log(x) < 0 iff 0 < x < 1 (NaN below 0 compares false; x = 0 has probability 0)."""
    sd = math.sqrt(p["var"])
    return float(phi_cdf((1 - p["mu"]) / sd) - phi_cdf(-p["mu"] / sd)), "closed-form", 0.0


def probe_reciprocal(p: Params) -> Truth:
    """1 / x < c (c > 0) iff x < 0 or x > 1 / c."""
    sd, c = math.sqrt(p["var"]), float(p["c"])
    assert c > 0
    return float(phi_cdf(-p["mu"] / sd) + 1 - phi_cdf((1 / c - p["mu"]) / sd)), "closed-form", 0.0


def probe_poisson_edge(p: Params) -> Truth:
    """Pr(lo <= n <= hi); rate 0 is a point mass at 0."""
    r, lo, hi = float(p["rate"]), int(p["lo"]), int(p["hi"])
    if r == 0.0:
        return float(lo <= 0 <= hi), "closed-form", 0.0
    if hi < 50:  # small counts: sum the pmf (no cancellation in cdf differences at tiny rates)
        return float(sum(stats.poisson.pmf(k, r) for k in range(max(lo, 0), hi + 1))), "closed-form", 0.0
    return float(stats.poisson.cdf(hi, r) - stats.poisson.cdf(lo - 1, r)), "closed-form", 0.0


def probe_product_sign(p: Params) -> Truth:
    """x y > 0 iff both positive or both negative."""
    a = float(phi_cdf(p["mx"] / math.sqrt(p["vx"])))
    b = float(phi_cdf(p["my"] / math.sqrt(p["vy"])))
    return a * b + (1 - a) * (1 - b), "closed-form", 0.0


def probe_heading(p: Params) -> Truth:
    """cos(theta) > c iff theta is within arccos(c) of a multiple of 2 pi: sum over the windows."""
    a, sd = math.acos(p["c"]), math.sqrt(p["var"])
    ks = np.arange(-200, 201) * 2 * math.pi
    return float(np.sum(phi_cdf((ks + a - p["mu"]) / sd) - phi_cdf((ks - a - p["mu"]) / sd))), "closed-form", 0.0


def probe_tan(p: Params) -> Truth:
    """tan(x) < c iff x lies in (k pi - pi/2, k pi + atan(c)) for some integer k."""
    sd, a = math.sqrt(p["var"]), math.atan(p["c"])
    ks = np.arange(-400, 401) * math.pi
    return float(np.sum(phi_cdf((ks + a - p["mu"]) / sd) - phi_cdf((ks - math.pi / 2 - p["mu"]) / sd))), \
        "closed-form", 0.0


def probe_floor_ceil(p: Params) -> Truth:
    """floor(x) == lane iff lane <= x < lane + 1; ceil(y) <= limit iff y <= limit."""
    sx, sy = math.sqrt(p["vx"]), math.sqrt(p["vy"])
    a = float(phi_cdf((p["lane"] + 1 - p["mx"]) / sx) - phi_cdf((p["lane"] - p["mx"]) / sx))
    return a * float(phi_cdf((p["limit"] - p["my"]) / sy)), "closed-form", 0.0


def wedge_prob(mu: np.ndarray, S: np.ndarray, lo: float, hi: float) -> Truth:
    """Pr(w in the wedge {r (cos t, sin t): r > 0, lo < t < hi}) for w ~ N(mu, S), hi - lo < pi: in whitened
    coordinates the radial integral is closed form, the angular one by quadrature."""
    Linv = np.linalg.inv(np.linalg.cholesky(S))
    c = -Linv @ mu  # the wedge's apex in whitened coordinates z = Linv (w - mu)
    d1, d2 = (Linv @ np.array([math.cos(t), math.sin(t)]) for t in (lo, hi))
    psi1 = math.atan2(d1[1], d1[0])
    psi2 = math.atan2(d2[1], d2[0])
    while psi2 <= psi1:
        psi2 += 2 * math.pi
    cc = float(c @ c)

    def f(psi: float) -> float:
        b = c[0] * math.cos(psi) + c[1] * math.sin(psi)
        bp = -c[0] * math.sin(psi) + c[1] * math.cos(psi)
        return (math.exp(-cc / 2) - b * math.sqrt(2 * math.pi) * math.exp(-bp * bp / 2) * float(phi_cdf(-b))) / (
            2 * math.pi)
    peak = math.atan2(-c[1], -c[0])
    while peak < psi1:
        peak += 2 * math.pi
    v, e = quad(f, psi1, psi2, points=[peak] if psi1 < peak < psi2 else None)
    return v, "quadrature", e


def probe_atan2(p: Params) -> Truth:
    """atan2(py, px) in (lo, hi) within (-pi, pi]: the wedge probability of the 2-D Gaussian."""
    assert -math.pi < p["lo"] < p["hi"] <= math.pi and p["hi"] - p["lo"] < math.pi
    return wedge_prob(np.array([p["mx"], p["my"]]), np.diag([p["vx"], p["vy"]]), p["lo"], p["hi"])


def probe_pow_half(p: Params) -> Truth:
    """pow(x, 0.5) < c (c > 0) iff 0 <= x < c^2 (NaN for x < 0 compares false)."""
    sd = math.sqrt(p["var"])
    return float(phi_cdf((p["c"] ** 2 - p["mu"]) / sd) - phi_cdf(-p["mu"] / sd)), "closed-form", 0.0


def probe_measure_zero(p: Params) -> Truth:
    """Each excluded value has probability 0."""
    return 1.0, "closed-form", 0.0


def probe_beta_pair(p: Params) -> Truth:
    """E[p^2 + (1-p)^2] for p ~ Beta(a, b)."""
    a, b = float(p["a"]), float(p["b"])
    return (a * (a + 1) + b * (b + 1)) / ((a + b) * (a + b + 1)), "closed-form", 0.0


def probe_gauss_scale_gauss(p: Params) -> Truth:
    """E over s of Phi(thr / |s|) (x = |s| z)."""
    ms, ss, thr = float(p["ms"]), math.sqrt(p["vs"]), float(p["thr"])

    def f(s: float) -> float:
        g = float(stats.norm.pdf(s, ms, ss))
        return g * (float(phi_cdf(thr / abs(s))) if s != 0 else float(thr > 0))
    v1, e1 = quad(f, -np.inf, 0.0)
    v2, e2 = quad(f, 0.0, np.inf)
    return v1 + v2, "quadrature", e1 + e2


def probe_absorption(p: Params) -> Truth:
    """In IEEE doubles (x + 1e16) - 1e16 = 2 round(x / 2) (the spacing of doubles at 1e16 is 2, the
    subtraction is exact), so y < thr (0 < thr <= 2) iff round(x / 2) <= 0 iff x < 1 (ties have
    probability 0). Checked against the literal double computation on a grid of x."""
    assert p["big"] == 1e16 and 0 < p["thr"] <= 2
    xs = np.linspace(-7.3, 7.3, 100_001)
    assert np.array_equal(((xs + 1e16) - 1e16) < p["thr"], xs < 1.0)
    return float(phi_cdf((1.0 - p["mu"]) / math.sqrt(p["var"]))), "closed-form", 0.0


def probe_overflow(p: Params) -> Truth:
    """x * big * big is +-inf with x's sign (|x| > 1e-240 a.s. in effect), y * tiny * tiny is 0 (|y| < 1e92)."""
    assert p["big"] == 1e200 and p["tiny"] == 1e-200
    return float(1 - phi_cdf(-p["mu"] / math.sqrt(p["var"]))), "closed-form", 0.0


# name -> (truth function, speed category, optional independent check)
PROGRAMS: dict[str, tuple[Callable[[Params], Truth], str, Callable[[Params], Truth] | None]] = {
    "token_ring6": (token_ring6, "discrete", None),
    "herman3": (herman3, "discrete", None),
    "absorbing4": (absorbing4, "discrete", None),
    "markov_twice": (markov_twice, "discrete", None),
    "kofn_bern": (kofn_bern, "discrete", None),
    "kofn_gauss": (kofn_gauss, "discrete", None),
    "poisson_sum": (poisson_sum, "discrete", None),
    "poisson_mode": (poisson_mode, "discrete", None),
    "poisson_window": (poisson_window, "discrete", None),
    "dropout_two_gauss": (dropout_two_gauss, "other", None),
    "mode_shared_gauss": (mode_shared_gauss, "other", None),
    "gamma_var_gauss": (gamma_var_gauss, "hier1d", None),
    "beta_rate_gauss": (beta_rate_gauss, "hier1d", None),
    "beta_detect": (beta_detect, "hier1d", None),
    "poisson_gamma": (poisson_gamma, "hier1d", None),
    "shared_gamma_exp": (shared_gamma_exp, "other", None),
    "shared_gamma_scale": (shared_gamma_scale, "other", None),
    "erlang3": (erlang3, "other", None),
    "hypoexp": (hypoexp, "other", None),
    "beta_plus_exp": (beta_plus_exp, "other", None),
    "gauss_plus_gamma": (gauss_plus_gamma, "other", None),
    "geofence_box": (geofence_box, "other", None),
    "first_failure": (first_failure, "other", None),
    "parallel_redundancy": (parallel_redundancy, "other", None),
    "brake_gamma": (brake_gamma, "other", None),
    "drift_corridor": (drift_corridor, "other", None),
    "paper_avoid_obstacle": (paper_avoid_obstacle, "other", paper_avoid_obstacle_mc),
    "paper_battery_aware_flight": (paper_battery_aware_flight, "other", paper_battery_aware_flight_mc),
    "paper_avoid_car_crash": (paper_avoid_car_crash, "other", None),
    "probe_lognormal": (probe_lognormal, "other", None),
    "probe_poisson_float": (probe_poisson_float, "discrete", None),
    "probe_int_ops": (probe_int_ops, "discrete", None),
    "probe_gamma_sqrt": (probe_gamma_sqrt, "other", None),
    "probe_beta_small": (probe_beta_small, "other", None),
    "probe_point_mass": (probe_point_mass, "other", None),
    "probe_abs_square": (probe_abs_square, "other", None),
    "probe_max_gauss": (probe_max_gauss, "other", None),
    "probe_skellam": (probe_skellam, "discrete", None),
    "probe_count_plus_gauss": (probe_count_plus_gauss, "other", None),
    "probe_parity": (probe_parity, "discrete", None),
    "probe_exp_extreme": (probe_exp_extreme, "other", None),
    "probe_singular_cov": (probe_singular_cov, "other", None),
    "probe_nan": (probe_nan, "other", None),
    "probe_log_gauss": (probe_log_gauss, "other", None),
    "probe_reciprocal": (probe_reciprocal, "other", None),
    "probe_poisson_edge": (probe_poisson_edge, "discrete", None),
    "probe_product_sign": (probe_product_sign, "other", None),
    "probe_heading": (probe_heading, "other", None),
    "probe_tan": (probe_tan, "other", None),
    "probe_floor_ceil": (probe_floor_ceil, "other", None),
    "probe_atan2": (probe_atan2, "other", None),
    "probe_pow_half": (probe_pow_half, "other", None),
    "probe_measure_zero": (probe_measure_zero, "other", None),
    "probe_beta_pair": (probe_beta_pair, "hier1d", None),
    "drift_nested": (drift_corridor, "other", None),
    "probe_gauss_scale_gauss": (probe_gauss_scale_gauss, "hier1d", None),
    "probe_absorption": (probe_absorption, "other", None),
    "probe_overflow": (probe_overflow, "other", None),
}


def param_sets(name: str) -> list[tuple[str, Path]]:
    """The parameter files of a program: NAME.params.json (tag "default") and NAME.TAG.params.json."""
    out = []
    for f in sorted(HERE.glob(f"{name}.*params.json")):
        m = re.fullmatch(re.escape(name) + r"(?:\.([A-Za-z0-9_-]+))?\.params\.json", f.name)
        if m:
            out.append((m.group(1) or "default", f))
    return out


def main() -> None:
    """Recompute every truth (or those whose program name contains --filter) and write truths.json."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--filter", default="")
    args = ap.parse_args()
    out_path = HERE / "truths.json"
    old = json.loads(out_path.read_text()) if out_path.exists() else {}
    rows: dict[str, Any] = dict(old) if args.filter else {}
    for name, (fn, cat, check) in PROGRAMS.items():
        if args.filter not in name:
            continue
        for tag, f in param_sets(name):
            p = json.loads(f.read_text())
            t0 = time.perf_counter()
            v, kind, se = fn(p)
            row: dict[str, Any] = {"program": name, "params": tag, "file": f.name, "truth": v, "kind": kind,
                                   "se": se, "category": cat}
            if check is not None:
                cv, ck, cse = check(p)
                row["check"] = {"truth": cv, "kind": ck, "se": cse}
                assert abs(cv - v) <= 5 * cse + 5 * se + 1e-9, (name, tag, v, cv, cse)
            row["seconds"] = round(time.perf_counter() - t0, 3)
            rows[f"{name}/{tag}"] = row
            print(f"{name:28} {tag:8} {v:.12g} ({kind}, se {se:.2g}) {row['seconds']:.2f}s", flush=True)
    out_path.write_text(json.dumps(rows, indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":
    main()
