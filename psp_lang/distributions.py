"""The distribution families, one entry each: what every stage needs to know about a family.

A ``Family`` holds its source name and IR op, its result type, its parameters and their validity rules,
the signature and hover text the editor shows, a vectorised sampler, and what the bound engine needs: the
four one-sided probabilities Pr(U < x), Pr(U <= x), Pr(U > x), Pr(U >= x) of a scalar draw (exact, point
masses included) and its support. The elaborator, the parameter checks, the sampler, the bound engine and
the editor all read ``FAMILIES``; a new family is one ``register(Family(...))`` call.

The cdfs are of the real-valued draw U, accurate at its extremes: where scipy's argument would underflow (x
* rate, or a subnormal x) they take the first term of the series from log x (exact to ~1e-280 relative);
``rounded_end_masses`` gives the probabilities that the program's double of a draw is 0.0 (or 1.0 for Beta).

Gaussian is special in one way only: the bound engine treats Gaussian draws (and the vector form
``Gaussian(Mu, Sigma)``, IR op ``mvn``) as the affine-stable family it reasons about jointly; every other
family is measured on its own through ``cdfs``.

Part of the core layer: imports nothing of the package.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import special

Arrays = Sequence[np.ndarray]
CdfQuad = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]

#: the largest Poisson rate numpy's sampler accepts (it raises ValueError above ~1.8e19)
POISSON_MAX_RATE = 1e18


@dataclass(frozen=True)
class Rule:
    """A validity rule on one parameter: ``ok`` is vectorised (arrays in, bool array out)."""

    index: int
    ok: Callable[[np.ndarray], np.ndarray]
    message: str  # what must hold, e.g. "the variance must be >= 0"
    limit: float | None = None  # for an upper limit only: the limit, and why it exists (the elaborator reports
    why: str = ""  # a constant above it as "too large")


@dataclass(frozen=True)
class Family:
    """One distribution family (see the module docstring)."""

    name: str  # as written in programs: "Gaussian"
    result: str  # "double" | "bool" | "int"
    params: tuple[str, ...]  # parameter names, in order: ("mean", "variance")
    doc: str  # hover text
    rules: tuple[Rule, ...]
    sample: Callable[[np.random.Generator, Arrays, tuple[int, ...]], np.ndarray]
    cdfs: Callable[[Arrays, np.ndarray], CdfQuad] | None = None  # None: not measurable on its own
    support: tuple[float, float] = (-np.inf, np.inf)
    discrete: bool = False
    alt_signature: str | None = None  # another accepted form, shown in messages and hovers
    #: per parameter, how the sampler's notes name an invalid value ("a variance that is negative, ...")
    invalid_text: tuple[str, ...] = ()
    #: where valid parameters are beyond what ``sample`` draws correctly (besides a NaN draw, always caught)
    undrawable: Callable[[Arrays], np.ndarray] | None = None
    #: how the sampler's notes name such parameters
    undrawable_text: str = "parameters so extreme that the sampler cannot draw from it"

    @property
    def op(self) -> str:
        """The IR op that draws from this family."""
        return self.name.lower()

    @property
    def arity(self) -> int:
        """The number of parameters the family takes."""
        return len(self.params)

    @property
    def signature(self) -> str:
        """The call form for messages and hovers, e.g. `Gaussian(mean, variance)`."""
        s = f"{self.name}({', '.join(self.params)})"
        return f"{s} or {self.alt_signature}" if self.alt_signature else s

    def invalid_arg_text(self, j: int) -> str:
        """How the sampler's notes name an invalid value of parameter j."""
        if j < len(self.invalid_text):
            return self.invalid_text[j]
        return f"a {self.params[j]} that breaks its rules or is not finite"

    def invalid_args(self, args: Arrays) -> list[np.ndarray]:
        """Per parameter, where its value is not finite or breaks one of the family's rules."""
        out = []
        with np.errstate(invalid="ignore"):
            for j, a in enumerate(args):
                bad = ~np.isfinite(a)
                for r in self.rules:
                    if r.index == j:
                        bad = bad | ~r.ok(a)
                out.append(bad)
        return out

    def invalid(self, args: Arrays) -> tuple[np.ndarray, str | None]:
        """A bool mask of the entries whose parameters break a rule (NaN included), and the first rule broken."""
        bad = np.zeros(np.broadcast(*args).shape if args else (), dtype=bool)
        first: str | None = None
        with np.errstate(invalid="ignore"):
            for r in self.rules:
                v = np.asarray(args[r.index], dtype=np.float64)
                b = ~(np.isfinite(v) & r.ok(v))
                if first is None and np.any(b):
                    first = r.message
                bad = bad | b
        return bad, first


FAMILIES: dict[str, Family] = {}  # by source name
BY_OP: dict[str, Family] = {}  # by IR op
#: every IR op that draws (one per family, and ``mvn`` for the vector Gaussian); updated by register()
DRAW_OPS: set[str] = {"mvn"}


def register(family: Family) -> Family:
    """Make a family known to every stage."""
    FAMILIES[family.name] = family
    BY_OP[family.op] = family
    DRAW_OPS.add(family.op)
    return family


def unregister(name: str) -> None:
    """Forget a family (for tests that register one of their own)."""
    fam = FAMILIES.pop(name)
    BY_OP.pop(fam.op, None)
    DRAW_OPS.discard(fam.op)


def family_of_op(op: str) -> Family | None:
    """The family an IR draw op samples from (``mvn`` is Gaussian's vector form)."""
    return BY_OP["gaussian"] if op == "mvn" else BY_OP.get(op)


def covariance_problem(m: np.ndarray) -> str | None:
    """Why a matrix is not a valid covariance (symmetric positive semidefinite), or None."""
    if not np.all(np.isfinite(m)):
        return "the covariance has a non-finite entry"
    if np.array_equal(m, m.T):
        try:
            np.linalg.cholesky(m)
            return None  # positive definite: the common case, checked cheaply
        except np.linalg.LinAlgError:
            pass
    scale = max(1.0, float(np.max(np.abs(m)))) if m.size else 1.0
    if not np.allclose(m, m.T, rtol=0, atol=1e-9 * scale):
        i, j = np.unravel_index(int(np.argmax(np.abs(m - m.T))), m.shape)
        return f"the covariance is not symmetric: entry [{i}, {j}] is {m[i, j]} but [{j}, {i}] is {m[j, i]}"
    w = np.linalg.eigvalsh((m + m.T) / 2)
    if w[0] < -1e-9 * scale:
        return f"the covariance is not positive semidefinite (smallest eigenvalue {w[0]:.3g})"
    return None


# --- the families --------------------------------------------------------------------------

def _positive(x: np.ndarray) -> np.ndarray:
    return x > 0


def _finite_inverse(x: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", over="ignore"):
        return np.isfinite(1.0 / x)


_TINY_RATE = "the rate is so small that 1/rate overflows a double"


def _continuous(cdf: np.ndarray, sf: np.ndarray) -> CdfQuad:
    return cdf, cdf, sf, sf


def _gaussian_cdfs(args: Arrays, x: np.ndarray) -> CdfQuad:
    m, var = args
    with np.errstate(all="ignore"):
        return normal_cdfs(m, np.sqrt(var), x)


def normal_cdfs(m: np.ndarray, s: np.ndarray, x: np.ndarray) -> CdfQuad:
    """Pr(U < x), Pr(U <= x), Pr(U > x), Pr(U >= x) for U ~ N(m, s^2) given its standard deviation s
    (s = 0: a point mass at m)."""
    with np.errstate(all="ignore"):
        h = (x - m) / s
    point = ~(s > 0)
    cdf = np.where(point, (m <= x).astype(float), special.ndtr(h))
    sf = np.where(point, (m > x).astype(float), special.ndtr(-h))
    lt = np.where(point, (m < x).astype(float), cdf)
    ge = np.where(point, (m >= x).astype(float), sf)
    return lt, cdf, sf, ge


#: below this, a cdf's argument is so small that the first term of its series is exact to ~1e-280 relative,
#: and scipy's own evaluation (of x * rate, or of a subnormal x) may have lost all of its digits
TINY_ARG = 1e-280
#: the largest real that rounds to 0.0 (ties to even): a draw below it is held as 0.0 by the program
UNDERFLOW_EDGE = 2.0**-1075
_LOG_UNDERFLOW_EDGE = -1075 * float(np.log(2.0))


def _tiny_power_cdf(log_x: np.ndarray, a: np.ndarray, log_c: np.ndarray) -> np.ndarray:
    """exp(a log x - log c): the leading term c^-1 x^a of a cdf near 0 (Gamma: P(k, z) = z^k / Gamma(k + 1)
    (1 + O(z)); Beta: I_x(a, b) = x^a / (a B(a, b)) (1 + O((a + b + 1) x))), computed from log x so that a
    subnormal or underflowing x keeps its digits."""
    with np.errstate(all="ignore"):
        return np.minimum(np.exp(a * log_x - log_c), 1.0)  # type: ignore[no-any-return]


def _patch(cdf: np.ndarray, sf: np.ndarray, where: np.ndarray, lead: Callable[..., np.ndarray],
           *arrays: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """cdf and sf with ``lead(*arrays)`` and its complement at the entries ``where`` (computed there only)."""
    shape = np.broadcast_shapes(cdf.shape, where.shape, *(np.shape(a) for a in arrays))
    cdf, sf = np.array(np.broadcast_to(cdf, shape)), np.array(np.broadcast_to(sf, shape))
    w = np.broadcast_to(where, shape)
    v = lead(*(np.broadcast_to(a, shape)[w] for a in arrays))
    cdf[w], sf[w] = v, 1.0 - v
    return cdf, sf


def _beta_cdfs(args: Arrays, x: np.ndarray) -> CdfQuad:
    a, b = args
    xc = np.clip(x, 0.0, 1.0)
    cdf, sf = special.betainc(a, b, xc), special.betaincc(a, b, xc)  # not betainc(b, a, 1 - x): 1 - x rounds
    with np.errstate(all="ignore"):
        tiny = (xc > 0) & (xc * (a + b + 1.0) < TINY_ARG)  # near 0: the series' first term, from log x
        if np.any(tiny):
            cdf, sf = _patch(cdf, sf, tiny, lambda x_, a_, b_: _tiny_power_cdf(
                np.log(x_), a_, np.log(a_) + special.betaln(a_, b_)), xc, a, b)
        # a subnormal x with a + b so large that the first term is not enough: scipy loses digits there
        lost = (xc > 0) & (xc < 2.0**-1022) & ~tiny
        if np.any(lost):
            cdf, sf = np.where(lost, np.nan, cdf), np.where(lost, np.nan, sf)
    return _continuous(cdf, sf)


def _gamma_cdfs(args: Arrays, x: np.ndarray) -> CdfQuad:
    k, rate = args
    xp = np.maximum(x, 0.0)
    xc = xp * rate
    cdf, sf = special.gammainc(k, xc), special.gammaincc(k, xc)
    with np.errstate(all="ignore"):
        tiny = (xp > 0) & (xc < TINY_ARG)  # x * rate may underflow: the series' first term, from log x + log rate
        if np.any(tiny):
            cdf, sf = _patch(cdf, sf, tiny, lambda x_, k_, r_: _tiny_power_cdf(
                np.log(x_) + np.log(r_), k_, special.gammaln(k_ + 1.0)), xp, k, rate)
    return _continuous(cdf, sf)


def _exponential_cdfs(args: Arrays, x: np.ndarray) -> CdfQuad:
    (rate,) = args
    xp = np.maximum(x, 0.0)
    xc = xp * rate
    cdf, sf = -np.expm1(-xc), np.exp(-xc)
    with np.errstate(all="ignore"):
        tiny = (xp > 0) & (xc < TINY_ARG)
        if np.any(tiny):
            cdf, sf = _patch(cdf, sf, tiny, lambda x_, r_: np.exp(np.log(x_) + np.log(r_)), xp, rate)
    return _continuous(cdf, sf)


def rounded_end_masses(op: str, args: Arrays) -> tuple[np.ndarray, np.ndarray] | None:
    """For a continuous family with a finite support end, the probabilities that the program's double of a
    draw IS that end: Pr(fl(U) = 0) = Pr(U < 2^-1075) (round to nearest, a tie at 2^-1075 going to the even
    0.0 has probability 0) and, for Beta, Pr(fl(U) = 1) = Pr(U > 1 - 2^-54) = I_{2^-54}(b, a) (the doubles
    below 1 are 2^-53 apart); None for families without such ends. Computed from the leading series term
    (see ``_tiny_power_cdf``; exact to ~1e-280 relative) where the family allows it, else by scipy at the
    edge scaled exactly by a power of two; NaN where neither is exact (Beta with a + b > 1e43) or the
    parameters are invalid."""
    with np.errstate(all="ignore"):
        if op == "gamma":
            k, rate = (np.asarray(v, dtype=float) for v in args)
            lead = _tiny_power_cdf(_LOG_UNDERFLOW_EDGE + np.log(rate), k, special.gammaln(k + 1.0))
            # else rate 2^-1075 >= 1e-280 / 2 is a normal double, computed exactly by ldexp
            lo = np.where(rate * 2.0**-1074 < TINY_ARG, lead, special.gammainc(k, np.ldexp(rate, -1075)))
            return lo, np.zeros_like(lo)
        if op == "exponential":
            (rate,) = (np.asarray(v, dtype=float) for v in args)
            lo = np.where(rate * 2.0**-1074 < TINY_ARG, np.exp(_LOG_UNDERFLOW_EDGE + np.log(rate)),
                          -np.expm1(-np.ldexp(rate, -1075)))
            return lo, np.zeros_like(lo)
        if op == "beta":
            a, b = (np.asarray(v, dtype=float) for v in args)
            lo = np.where((a + b + 1.0) * 2.0**-1074 < TINY_ARG,
                          _tiny_power_cdf(np.full_like(a, _LOG_UNDERFLOW_EDGE), a, np.log(a) + special.betaln(a, b)),
                          np.nan)  # a + b > 1e43: not computed (the caller declines)
            hi = special.betainc(b, a, 2.0**-54)  # Pr(1 - U < 2^-54), an exact double argument
            return lo, hi
    return None


def _poisson_cdfs(args: Arrays, x: np.ndarray) -> CdfQuad:
    (lam,) = args
    fl = np.floor(x)
    le = np.where(x >= 0, special.pdtr(np.maximum(fl, 0), lam), 0.0)
    gt = np.where(x >= 0, special.pdtrc(np.maximum(fl, 0), lam), 1.0)
    cm1 = np.ceil(x) - 1
    lt = np.where(cm1 >= 0, special.pdtr(np.maximum(cm1, 0), lam), 0.0)
    ge = np.where(cm1 >= 0, special.pdtrc(np.maximum(cm1, 0), lam), 1.0)
    return lt, le, gt, ge


register(Family(
    "Gaussian", "double", ("mean", "variance"),
    "A normal draw. The second argument is the VARIANCE (not the standard deviation); variance 0 is a point "
    "mass. With a vector mean Mu (double[k]) and a covariance Sigma (double[k, k], symmetric positive "
    "semidefinite) it draws a double[k].",
    (Rule(1, lambda v: v >= 0, "the variance must be >= 0"),),
    lambda rng, a, shape: a[0] + np.sqrt(a[1]) * rng.standard_normal(shape),
    _gaussian_cdfs, alt_signature="Gaussian(Mu, Sigma)",
    invalid_text=("a mean that is NaN or infinite", "a variance that is negative, NaN or infinite")))
register(Family(
    "Bernoulli", "bool", ("p",), "A bool that is True with probability p, 0 <= p <= 1.",
    (Rule(0, lambda v: (v >= 0) & (v <= 1), "p must be between 0 and 1"),),
    lambda rng, a, shape: (rng.random(shape) < a[0]).astype(float),
    None, (0.0, 1.0), discrete=True, invalid_text=("a p outside [0, 1] (or NaN)",)))
register(Family(
    "Beta", "double", ("a", "b"), "A double in [0, 1] with shape parameters a, b > 0.",
    (Rule(0, _positive, "a must be > 0"), Rule(1, _positive, "b must be > 0")),
    lambda rng, a, shape: rng.beta(a[0], a[1], shape),
    _beta_cdfs, (0.0, 1.0),
    invalid_text=("a first parameter (a) that is <= 0, NaN or infinite",
                  "a second parameter (b) that is <= 0, NaN or infinite"),
    # numpy draws X / (X + Y) from two Gammas: for a + b > 1e300, X + Y overflows and the draw is 0
    undrawable=lambda a: np.isfinite(a[0]) & np.isfinite(a[1]) & (a[0] + a[1] > 1e300),
    undrawable_text="parameters so large (a + b > 1e300) or extreme that numpy cannot draw it"))
register(Family(
    "Gamma", "double", ("shape", "rate"), "A positive double with shape > 0 and rate > 0 (mean shape / rate).",
    (Rule(0, _positive, "the shape must be > 0"), Rule(1, _positive, "the rate must be > 0"),
     Rule(1, _finite_inverse, _TINY_RATE)),
    lambda rng, a, shape: rng.standard_gamma(a[0], shape) / a[1],  # by the rate: no 0 * inf for a tiny rate
    _gamma_cdfs, (0.0, np.inf),
    invalid_text=("a shape that is <= 0, NaN or infinite", "a rate that is <= 0, NaN or infinite")))
register(Family(
    "Exponential", "double", ("rate",), "A positive double with rate > 0 (mean 1 / rate).",
    (Rule(0, _positive, "the rate must be > 0"), Rule(0, _finite_inverse, _TINY_RATE)),
    lambda rng, a, shape: rng.standard_exponential(shape) / a[0],
    _exponential_cdfs, (0.0, np.inf), invalid_text=("a rate that is <= 0, NaN or infinite",)))
register(Family(
    "Poisson", "int", ("rate",), "A count (int) with rate >= 0.",
    (Rule(0, lambda v: v >= 0, "the rate must be >= 0"),
     Rule(0, lambda v: v <= POISSON_MAX_RATE, f"the rate must be at most {POISSON_MAX_RATE:g}",
          POISSON_MAX_RATE, "a count must fit in a 64-bit int")),
    lambda rng, a, shape: rng.poisson(a[0], shape).astype(float),
    _poisson_cdfs, (0.0, np.inf), discrete=True,
    invalid_text=(f"a rate that is negative, above {POISSON_MAX_RATE:g}, NaN or infinite",)))

#: families a user may reach for that PSPs do not have, with the reason (for "unknown function" errors)
NOT_SUPPORTED = {
    "Uniform": "Uniform has a support that depends on its parameters",
    "StudentT": "StudentT is a scale mixture, not an exponential family",
    "Cauchy": "Cauchy has no exponential-family form (and no mean)",
    "Laplace": "Laplace with an unknown location is not an exponential family",
    "Logistic": "Logistic is not an exponential family",
    "Weibull": "Weibull with unknown shape is not an exponential family",
    "Pareto": "Pareto has a support that depends on its parameters",
    "Triangular": "Triangular has a support that depends on its parameters",
    "Categorical": "Categorical is not supported yet",
    "Discrete": "Discrete is not supported yet",
    "Mixture": "a mixture is not an exponential family",
}
