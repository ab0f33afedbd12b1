"""Ground truths of the generality suite, computed without pspc.

Run by hand: python benchmarks/generality/truths.py [--filter NAME]
Writes truths.json next to this file: for every program NAME.psp and every parameter file
NAME.params.json / NAME.TAG.params.json, the probability that the program returns True, with
its kind (closed form, exact enumeration, quadrature, Monte Carlo) and standard error (0 for
closed forms and enumerations, the integrator's error estimate for quadrature, sqrt(p(1-p)/n)
for Monte Carlo). Each model below is re-derived by hand from the .psp text; nothing here
imports psp_lang. Total run time: a few seconds of enumeration and quadrature plus Monte Carlo
runs of 4e6 to 2.5e7 samples (about a minute on one core for the original suite; the issue-10 programs
add about 10 minutes on an idle core, most of it the 2-D-state and 300-step Monte Carlo runs and checks).
Where a truth is a quadrature or a recursion, an independent Monte Carlo check (registered with the
program) must agree within 5 standard errors, else truths.py stops.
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
from scipy import integrate, optimize, special, stats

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
    """Four independent Gaussians (position, speed of the other car), by Monte Carlo (2.4e7 samples up to 20
    steps; beyond, sized for se <= 2e-4)."""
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
    if len(t) <= 20:
        return mc(14, draw, 6 * MC_SAMPLES)
    return mc_se(14, draw, len(t))  # long windows: se <= 2e-4, chunks sized by the length


def fig3_long(p: Params) -> Truth:
    """Figure 3 on long interaction windows (h/fig3long): plain Monte Carlo of the four Gaussians (other car's
    position and speed per axis), in doubles as the program computes them: 1.5e6 runs (se <= 4.1e-4),
    independent of pspc and of paper_avoid_car_crash's own sampler."""
    x, y, t = (np.asarray(p[k], float) for k in ("x", "y", "t"))
    sd = math.sqrt(p["sigma_sq"])
    th = p["Thresh"]

    def draw(rng: np.random.Generator, n: int) -> np.ndarray:
        xo, yo, sx, sy = (p[k] + sd * rng.standard_normal((n, 1)) for k in ("mu_x", "mu_y", "mu_sx", "mu_sy"))
        dx = x[None, :] - (xo + t[None, :] * sx)
        dy = y[None, :] - (yo + t[None, :] * sy)
        safe_x = (dx > th) | (dx < -th)
        safe_y = (dy > th) | (dy < -th)
        return np.all(safe_x | safe_y, axis=1)
    return mc(31, draw, 1_500_000, max(2000, 5_000_000 // len(t)))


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


# ----------------------------------------------------------------------------- issue 10: Gauss-Markov chains
def gl_panels(edges: list[float], width: float, order: int) -> tuple[np.ndarray, np.ndarray]:
    """Composite Gauss-Legendre nodes and weights on [edges[0], edges[-1]]: every gap between consecutive
    edges is cut into panels of length <= width, each with `order` nodes (integrands smooth on each gap)."""
    x0, w0 = np.polynomial.legendre.leggauss(order)
    xs, ws = [], []
    for a, b in itertools.pairwise(sorted(edges)):
        if b <= a:
            continue
        m = max(1, math.ceil((b - a) / width))
        cuts = np.linspace(a, b, m + 1)
        for c, d in itertools.pairwise(cuts):
            xs.append((c + d) / 2 + (d - c) / 2 * x0)
            ws.append((d - c) / 2 * w0)
    return np.concatenate(xs), np.concatenate(ws)


def gauss_pdf(x: np.ndarray, m: Any, var: float) -> np.ndarray:
    """Normal density with mean m (broadcasts) and variance var."""
    return np.exp(-0.5 * (x - m) ** 2 / var) / math.sqrt(2 * math.pi * var)


def scalar_chain(m1: float, v1: float, a: float, b: np.ndarray, q: np.ndarray, pieces: list[list[float]],
                 dock: list[tuple[float, float]] | None, fine: int) -> float:
    """Nystrom recursion of x_t = a x_{t-1} + b[t] + N(0, q[t]) (x_0 ~ N(m1, v1) after the first step),
    killed outside the pieces' hull at each step: pieces[t] are the cut points of step t's alive interval
    [lo_t, hi_t] (the density is analytic on each gap, so composite Gauss-Legendre panels no longer than a
    fraction of the kernel's sd converge exponentially). With dock = [(lo, hi)] per step, two densities
    are carried (not yet docked / docked) and the mass that has docked is returned."""
    order = 6 + 2 * fine
    nodes = []
    for t, e in enumerate(pieces):
        sd = math.sqrt(q[t + 1] if t + 1 < len(q) else q[t])
        nodes.append(gl_panels(e, 2 * sd / fine, order))
    x, w = nodes[0]
    f0 = gauss_pdf(x, m1, v1)
    f1 = np.zeros_like(f0)
    if dock is not None:
        ind = (x > dock[0][0]) & (x < dock[0][1])
        f1, f0 = f0 * ind, f0 * ~ind
    for t in range(1, len(pieces)):
        y, wy = nodes[t]
        K = gauss_pdf(y[:, None], a * x[None, :] + b[t], q[t])
        g0, g1 = K @ (w * f0), K @ (w * f1)
        if dock is not None:
            ind = (y > dock[t][0]) & (y < dock[t][1])
            f1, f0 = g1 + g0 * ind, g0 * ~ind
        else:
            f0, f1 = g0, g1
        x, w = y, wy
    return float(np.sum(w * (f1 if dock is not None else f0)))


def chain_truth(run: Callable[[int], float]) -> Truth:
    """A chain recursion at two resolutions; the error estimate is their difference (floored at 1e-12)."""
    v1, v2 = run(2), run(3)
    return v2, "quadrature", max(abs(v2 - v1), 1e-12)


def mc_se(seed: int, draw: Callable[[np.random.Generator, int], np.ndarray], T: int, se_target: float = 2e-4,
          n_min: int = MC_SAMPLES, n_max: int = 25_000_000) -> Truth:
    """Monte Carlo with a pilot run of 2e5 sizing n so that sqrt(p(1-p)/n) <= se_target (within
    [n_min, n_max]); chunks sized by the trajectory length T so a chunk stays near 5e6 numbers."""
    chunk = max(2000, 5_000_000 // max(1, T))
    pilot = mc(seed + 1000, draw, 200_000, chunk)[0]
    n = int(min(n_max, max(n_min, pilot * (1 - pilot) / se_target**2)))
    return mc(seed, draw, n, chunk)


def walk_corridor(p: Params) -> Truth:
    """pos_t = pos_{t-1} + N(0, q), pos_{-1} = x0, kept in (lo[t], hi[t]) for t = 0..T-1: the density of the
    surviving mass on composite Gauss-Legendre panels of each step's interval, propagated by the
    Gaussian kernel (Nystrom), at two resolutions."""
    lo, hi = np.asarray(p["lo"], float), np.asarray(p["hi"], float)
    T, q = len(lo), float(p["q"])
    pieces = [[lo[t], hi[t]] for t in range(T)]
    return chain_truth(lambda f: scalar_chain(p["x0"], q, 1.0, np.zeros(T), np.full(T, q), pieces, None, f))


def walk_corridor_mc(p: Params) -> Truth:
    """The same random walk by plain Monte Carlo."""
    lo, hi = np.asarray(p["lo"], float), np.asarray(p["hi"], float)
    sd = math.sqrt(p["q"])

    def draw(rng: np.random.Generator, n: int) -> np.ndarray:
        x = p["x0"] + np.cumsum(rng.standard_normal((n, len(lo))) * sd, axis=1)
        return np.all((x > lo) & (x < hi), axis=1)
    return mc(21, draw, 1_000_000, max(2000, 4_000_000 // len(lo)))


def walk_ar1(p: Params) -> Truth:
    """x_k ~ N(a x_{k-1} + b, q), x_{-1} = x0, kept in (xmin, xmax[k]): Nystrom recursion as walk_corridor
    with the kernel's mean a x + b."""
    xmax = np.asarray(p["xmax"], float)
    T, q, a, b = len(xmax), float(p["q"]), float(p["a"]), float(p["b"])
    pieces = [[p["xmin"], xmax[t]] for t in range(T)]
    return chain_truth(lambda f: scalar_chain(a * p["x0"] + b, q, a, np.full(T, b), np.full(T, q), pieces, None, f))


def walk_ar1_mc(p: Params) -> Truth:
    """The same AR(1) chain by plain Monte Carlo."""
    xmax = np.asarray(p["xmax"], float)
    sd = math.sqrt(p["q"])

    def draw(rng: np.random.Generator, n: int) -> np.ndarray:
        x = np.full(n, float(p["x0"]))
        ok = np.ones(n, bool)
        for k in range(len(xmax)):
            x = p["a"] * x + p["b"] + sd * rng.standard_normal(n)
            ok &= (x > p["xmin"]) & (x < xmax[k])
        return ok
    return mc(22, draw, 1_000_000)


def walk_start(p: Params) -> Truth:
    """p_{-1} ~ N(m0, v0); p_t = p_{t-1} + u[t] + N(0, q); |p_t - ref_t| < hw with ref_t = u[0] + ... + u[t].
    After the first step p_0 ~ N(m0 + u[0], v0 + q); then the Nystrom recursion on (ref_t - hw, ref_t + hw)."""
    u = np.asarray(p["u"], float)
    T, q, hw = len(u), float(p["q"]), float(p["halfWidth"])
    ref = np.cumsum(u)
    pieces = [[ref[t] - hw, ref[t] + hw] for t in range(T)]
    return chain_truth(lambda f: scalar_chain(p["m0"] + u[0], p["v0"] + q, 1.0, u, np.full(T, q), pieces, None, f))


def walk_start_mc(p: Params) -> Truth:
    """The same tracking chain by plain Monte Carlo."""
    u = np.asarray(p["u"], float)
    ref = np.cumsum(u)

    def draw(rng: np.random.Generator, n: int) -> np.ndarray:
        x0 = p["m0"] + math.sqrt(p["v0"]) * rng.standard_normal((n, 1))
        x = x0 + np.cumsum(u + math.sqrt(p["q"]) * rng.standard_normal((n, len(u))), axis=1)
        return np.all(np.abs(x - ref) < p["halfWidth"], axis=1)
    return mc(23, draw, 1_000_000, max(2000, 4_000_000 // len(u)))


def walk_reach_avoid(p: Params) -> Truth:
    """x_t = x_{t-1} + u[t] + N(0, q); True iff some x_t in (dock - r, dock + r) and every x_t in (lo, hi).
    Two densities on the channel (not yet docked, docked; the first vanishes in the dock), cut at the dock
    edges so each is analytic on its panels; Nystrom recursion, the docked mass at the end."""
    u = np.asarray(p["u"], float)
    T, q = len(u), float(p["q"])
    d0, d1 = p["dock"] - p["r"], p["dock"] + p["r"]
    assert p["lo"] < d0 < d1 < p["hi"]
    pieces = [[p["lo"], d0, d1, p["hi"]]] * T
    dock = [(d0, d1)] * T
    return chain_truth(lambda f: scalar_chain(p["x0"] + u[0], q, 1.0, u, np.full(T, q), pieces, dock, f))


def walk_reach_avoid_mc(p: Params) -> Truth:
    """The same reach-avoid chain by plain Monte Carlo."""
    u = np.asarray(p["u"], float)

    def draw(rng: np.random.Generator, n: int) -> np.ndarray:
        x = p["x0"] + np.cumsum(u + math.sqrt(p["q"]) * rng.standard_normal((n, len(u))), axis=1)
        docked = np.any((x > p["dock"] - p["r"]) & (x < p["dock"] + p["r"]), axis=1)
        return docked & np.all((x > p["lo"]) & (x < p["hi"]), axis=1)
    return mc(24, draw, 1_000_000, max(2000, 4_000_000 // len(u)))


# ----------------------------------------------------------------------------- issue 10: 2-D states (Monte Carlo)
def di_corridor(p: Params) -> Truth:
    """a_k ~ N(acc[k], q); v += a dt; p += v dt (the new v); pmin[k] < p < pmax[k] every step: Monte Carlo."""
    acc, lo, hi = (np.asarray(p[k], float) for k in ("acc", "pmin", "pmax"))
    dt, sd = float(p["dt"]), math.sqrt(p["q"])

    def draw(rng: np.random.Generator, n: int) -> np.ndarray:
        a = acc + sd * rng.standard_normal((n, len(acc)))
        v = p["v0"] + np.cumsum(a * dt, axis=1)
        x = p["p0"] + np.cumsum(v * dt, axis=1)
        return np.all((x > lo) & (x < hi), axis=1)
    return mc_se(31, draw, len(acc))


def di_pd(p: Params) -> Truth:
    """a = kp (ref[k] - p) - kd v + N(0, q); p += v dt + a dt^2 / 2 (the old v); v += a dt; |p - ref[k]| < tol
    every step: Monte Carlo, simulated step by step."""
    ref = np.asarray(p["ref"], float)
    kp, kd, dt, sd, tol = p["kp"], p["kd"], p["dt"], math.sqrt(p["q"]), p["tol"]

    def draw(rng: np.random.Generator, n: int) -> np.ndarray:
        x = np.zeros(n)
        v = np.zeros(n)
        ok = np.ones(n, bool)
        noise = rng.standard_normal((len(ref), n)) * sd
        for k in range(len(ref)):
            a = kp * (ref[k] - x) - kd * v + noise[k]
            x = x + v * dt + 0.5 * a * dt * dt
            v = v + a * dt
            ok &= np.abs(x - ref[k]) < tol
        return ok
    return mc_se(32, draw, len(ref))


def di_reach2d(p: Params) -> Truth:
    """Planar double integrator from (0.5, 0.5) at rest, n_k ~ N(NoiseMean, NoiseCov) added to (ax, ay)[k];
    v += (a + n) dt; p += v dt; True iff the dock box is entered at some step and the hall is never left:
    Monte Carlo."""
    ax, ay = np.asarray(p["ax"], float), np.asarray(p["ay"], float)
    mu, C = np.asarray(p["NoiseMean"], float), np.linalg.cholesky(np.asarray(p["NoiseCov"], float))
    dt = float(p["dt"])

    def draw(rng: np.random.Generator, n: int) -> np.ndarray:
        z = rng.standard_normal((n, len(ax), 2)) @ C.T + mu
        vx = np.cumsum((ax + z[..., 0]) * dt, axis=1)
        vy = np.cumsum((ay + z[..., 1]) * dt, axis=1)
        px, py = 0.5 + np.cumsum(vx * dt, axis=1), 0.5 + np.cumsum(vy * dt, axis=1)
        docked = np.any((np.abs(px - p["dockX"]) < p["dockHalf"]) & (np.abs(py - p["dockY"]) < p["dockHalf"]), axis=1)
        inside = np.all((px > 0) & (px < p["width"]) & (py > 0) & (py < p["height"]), axis=1)
        return docked & inside
    return mc_se(33, draw, 2 * len(ax))


_CLIMB_CACHE: dict[str, Truth] = {}


def climb(p: Params) -> Truth:
    """(d_alt, d_batt) ~ N(StepMean, StepCov) per step, summed from (alt0, batt0); alt_i > terrain[i] and
    batt_i > reserve at every step (climb_interleaved and climb_grouped are the same model: one Monte
    Carlo run per parameter set, cached): Monte Carlo."""
    key = json.dumps(p, sort_keys=True)
    if key in _CLIMB_CACHE:
        return _CLIMB_CACHE[key]
    ter = np.asarray(p["terrain"], float)
    mu, C = np.asarray(p["StepMean"], float), np.linalg.cholesky(np.asarray(p["StepCov"], float))

    def draw(rng: np.random.Generator, n: int) -> np.ndarray:
        z = np.cumsum(rng.standard_normal((n, len(ter), 2)) @ C.T + mu, axis=1)
        return np.all((p["alt0"] + z[..., 0] > ter) & (p["batt0"] + z[..., 1] > p["reserve"]), axis=1)
    _CLIMB_CACHE[key] = mc_se(34, draw, 2 * len(ter))
    return _CLIMB_CACHE[key]


def ar1_pair(p: Params) -> Truth:
    """(a, b) = k (a, b) + d_i, d_i ~ N(M, C) per step from (a0, b0); a > floorA[i] and b > floorB[i] at every
    step: Monte Carlo."""
    fa, fb = np.asarray(p["floorA"], float), np.asarray(p["floorB"], float)
    mu, C = np.asarray(p["M"], float), np.linalg.cholesky(np.asarray(p["C"], float))
    k = float(p["k"])

    def draw(rng: np.random.Generator, n: int) -> np.ndarray:
        z = rng.standard_normal((n, len(fa), 2)) @ C.T + mu
        a, b = np.full(n, float(p["a0"])), np.full(n, float(p["b0"]))
        ok = np.ones(n, dtype=bool)
        for i in range(len(fa)):
            a, b = k * a + z[:, i, 0], k * b + z[:, i, 1]
            ok &= (a > fa[i]) & (b > fb[i])
        return ok
    return mc_se(35, draw, 2 * len(fa))


def dive(p: Params) -> Truth:
    """(depth, air) += s_i, s_i ~ N(StepMean, StepCov), from (0, air0); depth < maxDepth[i] and air > reserve at
    every step: Monte Carlo."""
    md = np.asarray(p["maxDepth"], float)
    mu, C = np.asarray(p["StepMean"], float), np.linalg.cholesky(np.asarray(p["StepCov"], float))

    def draw(rng: np.random.Generator, n: int) -> np.ndarray:
        z = np.cumsum(rng.standard_normal((n, len(md), 2)) @ C.T + mu, axis=1)
        return np.all((z[..., 0] < md) & (p["air0"] + z[..., 1] > p["reserve"]), axis=1)
    return mc_se(36, draw, 2 * len(md))


# ----------------------------------------------------------------------------- issue 10: Gaussian polytopes
R_CUT = 9.0  # whitened coordinates beyond +-9 carry mass below 3e-19 per coordinate


def _whiten(mu: np.ndarray, S: np.ndarray, A: np.ndarray, b: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A w < b with w ~ N(mu, S) as G u < c with u ~ N(0, I): w = mu + L Q u, L the Cholesky factor, Q a
    fixed random rotation (so no face is parallel to the last axis)."""
    Q, _ = np.linalg.qr(np.random.default_rng(seed).standard_normal((len(mu), len(mu))))
    return A @ np.linalg.cholesky(S) @ Q, b - A @ mu


def _last_axis_mass(G: np.ndarray, c: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Pr over the last (standard normal) coordinate of G u < c given the others (rows of u): the
    constraints cut an interval; its mass as a difference of normal CDFs (tails by the smaller side)."""
    g = G[:, -1]
    assert np.all(np.abs(g) > 1e-9)
    r = (c[None, :] - u @ G[:, :-1].T) / g[None, :]
    hi = np.min(np.where(g > 0, r, np.inf), axis=1)
    lo = np.max(np.where(g < 0, r, -np.inf), axis=1)
    m = np.where(lo > 0, phi_cdf(-lo) - phi_cdf(-hi), phi_cdf(hi) - phi_cdf(lo))
    return np.maximum(m, 0.0)


def _crossings(G2: np.ndarray, c: np.ndarray) -> list[float]:
    """Kinks of the inner integrand along u2: where two of the lines g_j0 u2 + g_j1 u3 = c_j (u1 fixed and
    folded into c) meet, in the u2 coordinate."""
    out = []
    for i, j in itertools.combinations(range(len(c)), 2):
        M = np.array([G2[i], G2[j]])
        if abs(np.linalg.det(M)) > 1e-12:
            out.append(float(np.linalg.solve(M, [c[i], c[j]])[0]))
    return out


def polygon2(G: np.ndarray, c: np.ndarray, order: int) -> float:
    """Pr(G u < c), u ~ N(0, I_2): u1 by composite Gauss-Legendre between the kinks (the u1 of every pair of
    lines' crossing, plus unit panels on [-9, 9]), u2 exactly by normal CDFs."""
    kinks = [k for k in _crossings(G, c) if -R_CUT < k < R_CUT]
    x, w = gl_panels([-R_CUT, R_CUT, *kinks], 0.5, order)
    return float(np.sum(w * gauss_pdf(x, 0.0, 1.0) * _last_axis_mass(G, c, x[:, None])))


def polytope3(G: np.ndarray, c: np.ndarray, order: int) -> float:
    """Pr(G u < c), u ~ N(0, I_3): the outer u1 by composite Gauss-Legendre between the u1 of every triple of
    planes' meeting point (where the slice polygon changes shape), for each node the slice by polygon2 (its
    own kinks at the pairwise crossings): piecewise analytic integrands, so the rules converge fast."""
    kinks = []
    for tri in itertools.combinations(range(len(c)), 3):
        M = G[list(tri)]
        if abs(np.linalg.det(M)) > 1e-12:
            kinks.append(float(np.linalg.solve(M, c[list(tri)])[0]))
    x, w = gl_panels([-R_CUT, R_CUT, *[k for k in kinks if -R_CUT < k < R_CUT]], 0.5, order)
    return float(sum(wi * gauss_pdf(xi, 0.0, 1.0) * polygon2(G[:, 1:], c - G[:, 0] * xi, order)
                     for xi, wi in zip(x, w)))


def polytope_quad(mu: np.ndarray, S: np.ndarray, A: np.ndarray, b: np.ndarray) -> Truth:
    """polytope3 / polygon2 at Gauss-Legendre orders 10 and 16; the error estimate is their difference."""
    G, c = _whiten(mu, S, A, b, 5)
    f = polytope3 if len(mu) == 3 else polygon2
    v1, v2 = f(G, c, 10), f(G, c, 16)
    return v2, "quadrature", max(abs(v2 - v1), 1e-12)


def polytope_mc(seed: int, mu: np.ndarray, S: np.ndarray, A: np.ndarray, b: np.ndarray, n: int) -> Truth:
    """Conditional Monte Carlo: sample all whitened coordinates but the last, integrate the last exactly."""
    G, c = _whiten(mu, S, A, b, seed)
    rng = np.random.default_rng(seed)
    tot = tot2 = 0.0
    for start in range(0, n, 250_000):
        m = _last_axis_mass(G, c, rng.standard_normal((min(250_000, n - start), len(mu) - 1)))
        tot += float(m.sum())
        tot2 += float((m * m).sum())
    est = tot / n
    return est, "monte-carlo", math.sqrt(max(tot2 / n - est * est, 1.0 / n) / n)


def polytope_plain_mc(seed: int, mu: np.ndarray, S: np.ndarray, A: np.ndarray, b: np.ndarray) -> Truth:
    """Plain Monte Carlo of A w < b (a check)."""
    Lc = np.linalg.cholesky(S)

    def draw(rng: np.random.Generator, n: int) -> np.ndarray:
        return np.all((mu + rng.standard_normal((n, len(mu))) @ Lc.T) @ A.T < b, axis=1)
    return mc(seed, draw)


def _poly3_five(p: Params) -> tuple[np.ndarray, ...]:
    """poly3_five.psp: w ~ N(Mu, Sigma), A[i] . w < b[i] for the five faces."""
    return tuple(np.asarray(p[k], float) for k in ("Mu", "Sigma", "A", "b"))


def poly3_five(p: Params) -> Truth:
    """Five half-spaces of a 3-D Gaussian: nested Gauss-Legendre quadrature (polytope3)."""
    return polytope_quad(*_poly3_five(p))


def poly3_five_mc(p: Params) -> Truth:
    """The same polytope by plain Monte Carlo."""
    return polytope_plain_mc(41, *_poly3_five(p))


def _poly3_ten(p: Params) -> tuple[np.ndarray, ...]:
    """poly3_ten.psp: e = m + L z with z three independent standard normals (gust, bias, hold) and L lower
    triangular as written, so e ~ N(m, L L^T); N[j] . e <= d[j] (<= and < differ on a null set)."""
    L = np.tril(np.asarray(p["L"], float))
    return (np.array([p["mx"], p["my"], p["mz"]], float), L @ L.T, np.asarray(p["N"], float),
            np.asarray(p["d"], float))


def poly3_ten(p: Params) -> Truth:
    """Ten half-spaces of a 3-D Gaussian built from scalar draws: nested Gauss-Legendre quadrature."""
    return polytope_quad(*_poly3_ten(p))


def poly3_ten_mc(p: Params) -> Truth:
    """The same polytope by plain Monte Carlo."""
    return polytope_plain_mc(42, *_poly3_ten(p))


def poly4(p: Params) -> Truth:
    """s ~ N(Mu, Sigma) in 4-D; s0 + tau s2 < wallX and s1 + tau s3 > wallY for tau in {0, tau1, tau2},
    |s2| < vmax: eight half-spaces, by conditional Monte Carlo (the last whitened axis exact), 1e7 samples."""
    t1, t2 = float(p["tau1"]), float(p["tau2"])
    A = np.array([[1, 0, 0, 0], [1, 0, t1, 0], [1, 0, t2, 0], [0, -1, 0, 0], [0, -1, 0, -t1], [0, -1, 0, -t2],
                  [0, 0, 1, 0], [0, 0, -1, 0]], float)
    b = np.array([p["wallX"]] * 3 + [-p["wallY"]] * 3 + [p["vmax"]] * 2, float)
    return polytope_mc(43, np.asarray(p["Mu"], float), np.asarray(p["Sigma"], float), A, b, 10_000_000)


def poly6(p: Params) -> Truth:
    """e ~ N(Mu, Sigma) in 6-D; |J[k] . e| < tol[k] for k = 0..2 and |e5| < yawMax: eight half-spaces, by
    conditional Monte Carlo (the last whitened axis exact), 1e7 samples."""
    J, tol = np.asarray(p["J"], float), np.asarray(p["tol"], float)
    y = np.eye(6)[5]
    A = np.vstack([J, -J, y, -y])
    b = np.concatenate([tol, tol, [p["yawMax"], p["yawMax"]]])
    return polytope_mc(44, np.asarray(p["Mu"], float), np.asarray(p["Sigma"], float), A, b, 10_000_000)


# ----------------------------------------------------------------------------- issue 10: nonlinear atoms
def _interval_mass(m: np.ndarray, s: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Pr(lo < X < hi) for X ~ N(m, s^2), elementwise, 0 for empty intervals."""
    a, b = (lo - m) / s, (hi - m) / s
    return np.maximum(np.where(a > 0, phi_cdf(-a) - phi_cdf(-b), phi_cdf(b) - phi_cdf(a)), 0.0)


def unicycle_lane(p: Params) -> Truth:
    """th_i = th + c_i (c_i = dt (omega_0 + ... + omega_{i-1})), y_i = v dt S_i(th), S_i = sum_{s<=i} sin(th + c_s):
    for a fixed th every lane check |v dt S_i - lane_i| < hw is an interval of v, so Pr(ok | th) is a normal-CDF
    difference; th is integrated by Gauss-Legendre panels between the kinks (where the binding check changes
    or the interval empties, located on a grid and refined by bisection), at two orders."""
    om, lane = np.asarray(p["omega"], float), np.asarray(p["laneCentre"], float)
    dt, hw = float(p["dt"]), float(p["halfWidth"])
    c = np.concatenate([[0.0], np.cumsum(om * dt)[:-1]])
    sth, sv = math.sqrt(p["thVar"]), math.sqrt(p["vVar"])

    def bounds(th: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        S = np.cumsum(np.sin(th[:, None] + c[None, :]), axis=1) * dt
        with np.errstate(divide="ignore"):
            r1, r2 = (lane - hw) / S, (lane + hw) / S
        ok0 = np.abs(lane) < hw  # S_i = 0: the check does not depend on v
        lo = np.where(S > 0, r1, np.where(S < 0, r2, np.where(ok0, -np.inf, np.inf)))
        hi = np.where(S > 0, r2, np.where(S < 0, r1, np.where(ok0, np.inf, -np.inf)))
        return np.max(lo, axis=1), np.min(hi, axis=1), np.argmax(lo, axis=1), np.argmin(hi, axis=1)

    def key(th: np.ndarray) -> np.ndarray:
        lo, hi, i, j = bounds(th)
        return (i * 10_000 + j) * 2 + (lo < hi)

    a, b = p["th0"] - 10 * sth, p["th0"] + 10 * sth
    grid = np.linspace(a, b, 20_001)
    kg = key(grid)
    kinks = []
    for k in np.nonzero(kg[1:] != kg[:-1])[0]:
        x0, x1 = grid[k], grid[k + 1]
        k0 = kg[k]
        for _ in range(50):
            xm = (x0 + x1) / 2
            if key(np.array([xm]))[0] == k0:
                x0 = xm
            else:
                x1 = xm
        kinks.append((x0 + x1) / 2)

    def run(order: int) -> float:
        x, w = gl_panels([a, b, *kinks], 0.1 * sth, order)
        lo, hi, _, _ = bounds(x)
        return float(np.sum(w * gauss_pdf(x, p["th0"], p["thVar"]) * _interval_mass(p["v0"], sv, lo, hi)))
    v1, v2 = run(8), run(14)
    return v2, "quadrature", max(abs(v2 - v1), 1e-12)


def unicycle_lane_mc(p: Params) -> Truth:
    """The same unicycle by plain Monte Carlo, simulated as the program does."""
    om, lane = np.asarray(p["omega"], float), np.asarray(p["laneCentre"], float)
    dt = float(p["dt"])

    def draw(rng: np.random.Generator, n: int) -> np.ndarray:
        th = p["th0"] + math.sqrt(p["thVar"]) * rng.standard_normal(n)
        v = p["v0"] + math.sqrt(p["vVar"]) * rng.standard_normal(n)
        y = np.zeros(n)
        ok = np.ones(n, bool)
        for i in range(len(om)):
            y = y + v * np.sin(th) * dt
            th = th + om[i] * dt
            ok &= np.abs(y - lane[i]) < p["halfWidth"]
        return ok
    return mc(51, draw, 2_000_000)


def fov_atan2(p: Params) -> Truth:
    """|atan2(ty - ry_i, tx - rx_i) - h_i| < f with h_i +- f inside (-pi, pi) and 2 f < pi: the bearing lies in
    (h_i - f, h_i + f), i.e. the target is in the wedge cut by the half-planes cross(u(h_i - f), t - r_i) > 0
    and cross(t - r_i, u(h_i + f)) > 0. All steps: a polygon of a 2-D Gaussian, by polygon2 at two orders."""
    rx, ry, h = (np.asarray(p[k], float) for k in ("rx", "ry", "heading"))
    f = float(p["halfFov"])
    assert np.all(h - f > -math.pi) and np.all(h + f < math.pi) and 2 * f < math.pi
    rows, rhs = [], []
    for x, y, hh in zip(rx, ry, h):
        for ang, sgn in ((hh - f, 1.0), (hh + f, -1.0)):
            n = sgn * np.array([-math.sin(ang), math.cos(ang)])  # sgn * cross(u, t - r) > 0  <=>  -n.t < -n.r
            rows.append(-n)
            rhs.append(-float(n @ np.array([x, y])))
    return polytope_quad(np.asarray(p["Mu"], float), np.asarray(p["Sigma"], float), np.array(rows), np.array(rhs))


def fov_atan2_mc(p: Params) -> Truth:
    """The same field-of-view check by plain Monte Carlo with numpy's atan2."""
    rx, ry, h = (np.asarray(p[k], float) for k in ("rx", "ry", "heading"))
    Lc = np.linalg.cholesky(np.asarray(p["Sigma"], float))

    def draw(rng: np.random.Generator, n: int) -> np.ndarray:
        t = np.asarray(p["Mu"], float) + rng.standard_normal((n, 2)) @ Lc.T
        b = np.arctan2(t[:, 1:2] - ry, t[:, 0:1] - rx) - h
        return np.all(np.abs(b) < p["halfFov"], axis=1)
    return mc(52, draw)


def obstacle_centre(p: Params) -> Truth:
    """c ~ N(Centre, Cov); unsafe iff c lies in some disc of radius r around (px_i, py_i). Given c_x the discs cut
    intervals of c_y (half-length sqrt(r^2 - (c_x - px_i)^2)), whose union's conditional normal mass is
    computed exactly (sorted, merged); c_x by adaptive quadrature between the breakpoints (the discs' x-ends,
    the x of every pair of circles' crossing)."""
    px, py = np.asarray(p["px"], float), np.asarray(p["py"], float)
    mu, S, r = np.asarray(p["Centre"], float), np.asarray(p["Cov"], float), float(p["r"])
    sx = math.sqrt(S[0, 0])
    beta, sc = S[0, 1] / S[0, 0], math.sqrt(S[1, 1] - S[0, 1] ** 2 / S[0, 0])
    order = np.argsort(py)
    px, py = px[order], py[order]

    def safe_given(x: float) -> float:
        d2 = r * r - (x - px) ** 2
        act = d2 > 0
        if not act.any():
            return 1.0
        hl = np.sqrt(d2[act])
        lo, hi = py[act] - hl, py[act] + hl
        o = np.argsort(lo)
        lo, hi = lo[o], hi[o]
        prev = np.concatenate([[-np.inf], np.maximum.accumulate(hi)[:-1]])
        m = mu[1] + beta * (x - mu[0])
        return 1.0 - float(np.sum(_interval_mass(m, sc, np.maximum(lo, prev), hi)))

    pts = list(px - r) + list(px + r)
    for i, j in itertools.combinations(range(len(px)), 2):
        d = math.hypot(px[j] - px[i], py[j] - py[i])
        if 0 < d < 2 * r:
            a = d / 2
            hh = math.sqrt(r * r - a * a)
            mx = (px[i] + px[j]) / 2
            pts += [mx + hh * (py[j] - py[i]) / d, mx - hh * (py[j] - py[i]) / d]
    a, b = mu[0] - 10 * sx, mu[0] + 10 * sx
    edges = sorted({a, b, *[t for t in pts if a < t < b]})
    tot = err = 0.0
    for lo_, hi_ in itertools.pairwise(edges):
        v, e = quad(lambda x: float(stats.norm.pdf(x, mu[0], sx)) * safe_given(x), lo_, hi_)
        tot, err = tot + v, err + e
    return tot, "quadrature", max(err, 1e-12)


def obstacle_centre_mc(p: Params) -> Truth:
    """The same obstacle check by plain Monte Carlo."""
    px, py = np.asarray(p["px"], float), np.asarray(p["py"], float)
    Lc = np.linalg.cholesky(np.asarray(p["Cov"], float))

    def draw(rng: np.random.Generator, n: int) -> np.ndarray:
        c = np.asarray(p["Centre"], float) + rng.standard_normal((n, 2)) @ Lc.T
        dx, dy = px - c[:, 0:1], py - c[:, 1:2]
        return np.all(dx * dx + dy * dy > p["r"] ** 2, axis=1)
    return mc(53, draw)


def gain_product(p: Params) -> Truth:
    """g = ks ka in (gmin, G) with G = min(gmax, ymax / u) (u > 0): given ks != 0 an interval of ka
    (reversed for ks < 0), a normal-CDF difference; ks integrated on each side of 0."""
    assert p["u"] > 0
    G, gmin = min(p["gmax"], p["ymax"] / p["u"]), float(p["gmin"])
    ss, sa = math.sqrt(p["vs"]), math.sqrt(p["va"])

    def f(k: float) -> float:
        lo, hi = (gmin / k, G / k) if k > 0 else (G / k, gmin / k)
        return float(stats.norm.pdf(k, p["ms"], ss)) * float(_interval_mass(np.array(p["ma"]), sa, np.array(lo),
                                                                            np.array(hi)))
    v1, e1 = quad(f, -np.inf, 0.0)
    v2, e2 = quad(f, 0.0, np.inf)
    return v1 + v2, "quadrature", max(e1 + e2, 1e-12)


def gain_product_mc(p: Params) -> Truth:
    """The same product of gains by plain Monte Carlo."""
    def draw(rng: np.random.Generator, n: int) -> np.ndarray:
        g = (p["ms"] + math.sqrt(p["vs"]) * rng.standard_normal(n)) * (p["ma"] + math.sqrt(p["va"]) * rng.standard_normal(n))
        return (g > p["gmin"]) & (g < p["gmax"]) & (g * p["u"] < p["ymax"])
    return mc(54, draw)


def corridor_sampled(p: Params) -> Truth:
    """pos_i = p0 + v t_i in (lo + cl t_i, hi + ch t_i) for all i: given v, p0 lies in
    (max_i lo + (cl - v) t_i, min_i hi + (ch - v) t_i), a normal-CDF difference; v integrated by adaptive
    quadrature with breakpoints at v = cl, v = ch and where the interval empties."""
    t = np.asarray(p["t"], float)
    sp, sv = math.sqrt(p["vp"]), math.sqrt(p["vv"])

    def iv(v: float) -> tuple[float, float]:
        return float(np.max(p["lo"] + (p["cl"] - v) * t)), float(np.min(p["hi"] + (p["ch"] - v) * t))

    def f(v: float) -> float:
        lo, hi = iv(v)
        return float(stats.norm.pdf(v, p["mv"], sv)) * float(_interval_mass(np.array(p["mp"]), sp, np.array(lo),
                                                                            np.array(hi)))
    a, b = p["mv"] - 10 * sv, p["mv"] + 10 * sv
    grid = np.linspace(a, b, 4001)
    gap = np.array([np.subtract(*iv(v)[::-1]) for v in grid])
    pts = [float(v) for v in (p["cl"], p["ch"]) if a < v < b]
    for k in np.nonzero(np.sign(gap[1:]) != np.sign(gap[:-1]))[0]:
        pts.append(float(optimize.brentq(lambda v: np.subtract(*iv(v)[::-1]), grid[k], grid[k + 1], xtol=1e-14)))
    edges = sorted({a, b, *pts})
    tot = err = 0.0
    for lo_, hi_ in itertools.pairwise(edges):
        v_, e_ = quad(f, lo_, hi_)
        tot, err = tot + v_, err + e_
    return tot, "quadrature", max(err, 1e-12)


def corridor_sampled_mc(p: Params) -> Truth:
    """The same corridor by plain Monte Carlo, with the program's comparisons at every sample time."""
    t = np.asarray(p["t"], float)

    def draw(rng: np.random.Generator, n: int) -> np.ndarray:
        p0 = p["mp"] + math.sqrt(p["vp"]) * rng.standard_normal((n, 1))
        v = p["mv"] + math.sqrt(p["vv"]) * rng.standard_normal((n, 1))
        pos = p0 + v * t
        return np.all((pos > p["lo"] + p["cl"] * t) & (pos < p["hi"] + p["ch"] * t), axis=1)
    return mc(55, draw, 1_000_000, max(2000, 4_000_000 // len(t)))


def corridor_curved(p: Params) -> Truth:
    """pos_i = p0 + v t_i in (lo[i], hi[i]) for all i: given v, p0 lies in (max_i lo_i - v t_i, min_i hi_i - v t_i)
    (convex / concave piecewise-linear in v), a normal-CDF difference. v by composite Gauss-Legendre between
    the kinks (where the binding sample changes or the interval empties: located on a grid of 20001 speeds,
    refined by bisection), at two orders."""
    t, lo, hi = (np.asarray(p[k], float) for k in ("t", "lo", "hi"))
    sp, sv = math.sqrt(p["vp"]), math.sqrt(p["vv"])

    def bounds(v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        a = lo[None, :] - v[:, None] * t[None, :]
        b = hi[None, :] - v[:, None] * t[None, :]
        ia, ib = np.argmax(a, axis=1), np.argmin(b, axis=1)
        amax, bmin = a[np.arange(len(v)), ia], b[np.arange(len(v)), ib]
        return amax, bmin, (ia * (len(t) + 1) + ib) * 2 + (amax < bmin)

    a0, b0 = p["mv"] - 10 * sv, p["mv"] + 10 * sv
    grid = np.linspace(a0, b0, 20_001)
    kg = np.concatenate([bounds(g)[2] for g in np.array_split(grid, 20)])
    kinks = []
    for k in np.nonzero(kg[1:] != kg[:-1])[0]:
        x0, x1 = grid[k], grid[k + 1]
        for _ in range(50):
            xm = (x0 + x1) / 2
            if bounds(np.array([xm]))[2][0] == kg[k]:
                x0 = xm
            else:
                x1 = xm
        kinks.append((x0 + x1) / 2)

    def run(order: int) -> float:
        x, w = gl_panels([a0, b0, *kinks], 0.25 * sv, order)
        tot = 0.0
        for xs, ws in zip(np.array_split(x, 1 + len(x) // 2000), np.array_split(w, 1 + len(x) // 2000)):
            amax, bmin, _ = bounds(xs)
            tot += float(np.sum(ws * gauss_pdf(xs, p["mv"], p["vv"]) * _interval_mass(p["mp"], sp, amax, bmin)))
        return tot
    v1, v2 = run(8), run(14)
    return v2, "quadrature", max(abs(v2 - v1), 1e-12)


def corridor_curved_mc(p: Params) -> Truth:
    """The same bent corridor by plain Monte Carlo (a check: 1e6 samples)."""
    t, lo, hi = (np.asarray(p[k], float) for k in ("t", "lo", "hi"))

    def draw(rng: np.random.Generator, n: int) -> np.ndarray:
        p0 = p["mp"] + math.sqrt(p["vp"]) * rng.standard_normal((n, 1))
        v = p["mv"] + math.sqrt(p["vv"]) * rng.standard_normal((n, 1))
        pos = p0 + v * t
        return np.all((pos > lo) & (pos < hi), axis=1)
    return mc(56, draw, 1_000_000, max(2000, 4_000_000 // len(t)))


def car_crash_given_speeds(p: Params, sx: np.ndarray, sy: np.ndarray) -> np.ndarray:
    """Pr(safe | speeds) for Figure 3: with the speeds fixed, step i is a crash iff (x_other, y_other) lies in the
    square of half-side Thresh centred at (x_i - t_i sx, y_i - t_i sy) (closed or open: a null set). The two
    positions are independent normals; the union of the squares is measured exactly by sweeping strips between
    the sorted x-edges and merging the active y-intervals (sorted by start, running maximum of the ends).
    Squares beyond 10 sd of the position's mean in x or y (mass below 1e-23 each) are dropped."""
    x, y, t = (np.asarray(p[k], float) for k in ("x", "y", "t"))
    s, th = math.sqrt(p["sigma_sq"]), float(p["Thresh"])
    out = np.empty(len(sx))
    for k, (a, b) in enumerate(zip(sx, sy)):
        cx, cy = x - t * a, y - t * b
        keep = (np.abs(cx - p["mu_x"]) < th + 10 * s) & (np.abs(cy - p["mu_y"]) < th + 10 * s)
        if not keep.any():
            out[k] = 1.0
            continue
        cx, cy = cx[keep], cy[keep]
        o = np.argsort(cy)
        cx, cy = cx[o], cy[o]
        ex = np.unique(np.concatenate([cx - th, cx + th]))
        mid = (ex[1:] + ex[:-1]) / 2
        act = np.abs(mid[:, None] - cx[None, :]) < th  # strips x squares
        lo = np.where(act, cy - th, np.inf)
        hi = np.where(act, cy + th, -np.inf)
        prev = np.concatenate([np.full((len(mid), 1), -np.inf), np.maximum.accumulate(hi, axis=1)[:, :-1]], axis=1)
        ylo = np.maximum(lo, prev)
        ymass = np.sum(_interval_mass(np.array(p["mu_y"]), s, np.where(act, ylo, 0.0), np.where(act, hi, 0.0)) * act,
                       axis=1)
        xmass = _interval_mass(np.array(p["mu_x"]), s, ex[:-1], ex[1:])
        out[k] = 1.0 - float(np.sum(xmass * ymass))
    return out


def _car_speed_kinks(pos: np.ndarray, t: np.ndarray, th: float, lo: float, hi: float) -> list[float]:
    """Speeds (one axis) where two squares' edges on that axis coincide: (pos_i - t_i s +- th) = (pos_j - t_j s +- th).
    The union's combinatorics along an axis depend only on that axis' speed, so Pr(safe | speeds) is analytic
    between these values on each axis."""
    i, j = np.triu_indices(len(t), 1)
    dt = t[i] - t[j]
    ok = dt != 0
    out = np.concatenate([(pos[i][ok] - pos[j][ok] + d) / dt[ok] for d in (-2 * th, 0.0, 2 * th)])
    return [float(k) for k in out if lo < k < hi]


def paper_avoid_car_crash_quad(p: Params) -> Truth:
    """Figure 3 conditioned on the two speeds: Pr(safe | sx, sy) exactly (car_crash_given_speeds). Its kinks lie
    on lines sx = const and sy = const (_car_speed_kinks), so a tensor composite Gauss-Legendre rule on the
    panels between them (width <= sd / 2, speeds within 8 sd of their means) converges fast; orders 4 and 6,
    the error estimate their difference. Only for up to 20 steps (the kinks grow as T^2); longer windows get
    conditional Monte Carlo instead (2e4 speed pairs, each Pr(safe | speeds) exact), a check of the plain one."""
    x, y, t = (np.asarray(p[k], float) for k in ("x", "y", "t"))
    if len(t) > 20:
        rng = np.random.default_rng(15)
        z = rng.standard_normal((20_000, 2)) * math.sqrt(p["sigma_sq"])
        vals = car_crash_given_speeds(p, p["mu_sx"] + z[:, 0], p["mu_sy"] + z[:, 1])
        return float(vals.mean()), "monte-carlo", float(max(vals.std(), 1e-3) / math.sqrt(len(vals)))
    s, th = math.sqrt(p["sigma_sq"]), float(p["Thresh"])
    axes = []
    for pos, m in ((x, p["mu_sx"]), (y, p["mu_sy"])):
        lo, hi = m - 8 * s, m + 8 * s
        axes.append((m, [lo, hi, *_car_speed_kinks(pos, t, th, lo, hi)]))

    def run(order: int) -> float:
        (mx, ex), (my, ey) = axes
        gx, wx = gl_panels(ex, s / 2, order)
        gy, wy = gl_panels(ey, s / 2, order)
        wx, wy = wx * gauss_pdf(gx, mx, s * s), wy * gauss_pdf(gy, my, s * s)
        GX, GY = np.meshgrid(gx, gy, indexing="ij")
        W = np.outer(wx, wy).ravel()
        big = W > 1e-20
        vals = car_crash_given_speeds(p, GX.ravel()[big], GY.ravel()[big])
        return float(np.sum(W[big] * vals) + np.sum(W[~big]))  # the dropped weights (< 1e-20 each) as safe
    v1, v2 = run(4), run(6)
    return v2, "quadrature", max(abs(v2 - v1), 1e-12)


_CAR_CACHE: dict[str, dict[str, Truth]] = {}


def _car_both(p: Params) -> dict[str, Truth]:
    """The conditioned quadrature of Figure 3 and, when it has not converged to 1e-4 (long interaction
    windows make Pr(safe | speeds) vary on a scale of sd / t in the speeds, too sharp for a Gauss-Hermite
    rule), the Monte Carlo run; cached per parameter set."""
    key = json.dumps(p, sort_keys=True)
    if key not in _CAR_CACHE:
        q = paper_avoid_car_crash_quad(p)
        _CAR_CACHE[key] = {"quad": q}
        if q[2] > 1e-4:
            _CAR_CACHE[key]["mc"] = paper_avoid_car_crash(p)
    return _CAR_CACHE[key]


def paper_avoid_car_crash_best(p: Params) -> Truth:
    """Figure 3: the speed-conditioned quadrature (paper_avoid_car_crash_quad) where it converged (error
    estimate <= 1e-4), else the Monte Carlo estimate (paper_avoid_car_crash)."""
    r = _car_both(p)
    return r.get("mc", r["quad"])


def paper_avoid_car_crash_other(p: Params) -> Truth:
    """The check of paper_avoid_car_crash_best: Monte Carlo when the quadrature is the truth, the (not
    converged, wide error estimate) quadrature when Monte Carlo is."""
    r = _car_both(p)
    return r["quad"] if "mc" in r else paper_avoid_car_crash(p)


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
    "paper_avoid_car_crash": (paper_avoid_car_crash_best, "other", paper_avoid_car_crash_other),
    "fig3_long": (fig3_long, "other", None),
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
    "walk_corridor": (walk_corridor, "other", walk_corridor_mc),
    "walk_ar1": (walk_ar1, "other", walk_ar1_mc),
    "walk_start": (walk_start, "other", walk_start_mc),
    "walk_reach_avoid": (walk_reach_avoid, "other", walk_reach_avoid_mc),
    "di_corridor": (di_corridor, "other", None),
    "di_pd": (di_pd, "other", None),
    "di_reach2d": (di_reach2d, "other", None),
    "climb_interleaved": (climb, "other", None),
    "climb_grouped": (climb, "other", None),
    "ar1_pair": (ar1_pair, "other", None),
    "dive": (dive, "other", None),
    "poly3_five": (poly3_five, "other", poly3_five_mc),
    "poly3_ten": (poly3_ten, "other", poly3_ten_mc),
    "poly4": (poly4, "other", None),
    "poly6": (poly6, "other", None),
    "unicycle_lane": (unicycle_lane, "other", unicycle_lane_mc),
    "fov_atan2": (fov_atan2, "other", fov_atan2_mc),
    "obstacle_centre": (obstacle_centre, "other", obstacle_centre_mc),
    "gain_product": (gain_product, "other", gain_product_mc),
    "corridor_sampled": (corridor_sampled, "other", corridor_sampled_mc),
    "corridor_curved": (corridor_curved, "other", corridor_curved_mc),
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
