"""Vectorised bivariate normal probabilities (Genz's BVNU, after Drezner and Wesolowsky, for |r| < 0.925;
Owen's T function above, where BVNU's series costs most).

``bvn_lower(h, k, r)`` = Pr(X < h, Y < k) for standard normals with correlation r,
elementwise over arrays; absolute error about 1e-15. r = +-1 are handled exactly.
"""

from __future__ import annotations

import numpy as np
from scipy.special import ndtr, owens_t

_W6 = np.array([0.1713244923791705, 0.3607615730481384, 0.4679139345726904])
_X6 = np.array([0.9324695142031522, 0.6612093864662647, 0.2386191860831970])
_W12 = np.array([0.04717533638651177, 0.1069393259953183, 0.1600783285433464,
                 0.2031674267230659, 0.2334925365383547, 0.2491470458134029])
_X12 = np.array([0.9815606342467191, 0.9041172563704750, 0.7699026741943050,
                 0.5873179542866171, 0.3678314989981802, 0.1252334085114692])
_W20 = np.array([0.01761400713915212, 0.04060142980038694, 0.06267204833410906,
                 0.08327674157670475, 0.1019301198172404, 0.1181945319615184,
                 0.1316886384491766, 0.1420961093183821, 0.1491729864726037, 0.1527533871307259])
_X20 = np.array([0.9931285991850949, 0.9639719272779138, 0.9122344282513259,
                 0.8391169718222188, 0.7463319064601508, 0.6360536807265150,
                 0.5108670019508271, 0.3737060887154196, 0.2277858511416451, 0.07652652113349733])


# Limits beyond +-H_MAX are clipped to it: that moves the probability by at most Phi(-40) < 1e-340,
# far below the bounds' SLACK, and keeps h*k and h*h finite for limits up to the largest double.
H_MAX = 40.0


def _rule(w: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return np.concatenate([w, w]), np.concatenate([1 - x, 1 + x])


_RULES = [_rule(_W6, _X6), _rule(_W12, _X12), _rule(_W20, _X20)]


def _upper_mid(h: np.ndarray, k: np.ndarray, r: np.ndarray, w: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Pr(X > h, Y > k) for |r| < 0.925."""
    hk = h * k
    hs = (h * h + k * k) / 2
    asr = np.arcsin(r) / 2
    sn = np.sin(asr[:, None] * x[None, :])
    with np.errstate(over="ignore", invalid="ignore"):
        # clamped: exp of very negative arguments yields subnormals, which are slow and below 1e-300
        terms = np.exp(np.maximum((sn * hk[:, None] - hs[:, None]) / (1 - sn * sn), -700.0))
    bvn = np.sum(terms * w, axis=1)  # not a matrix product: its summation order depends on the row count
    return bvn * asr / (2 * np.pi) + ndtr(-h) * ndtr(-k)


def _upper_high(h: np.ndarray, k: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Pr(X > h, Y > k) for |r| >= 0.925 (including |r| = 1): Owen's T for |r| < 1, exact at |r| = 1."""
    out = np.empty_like(h)
    inner = np.abs(r) < 1
    if inner.all():
        return owen_lower(-h, -k, r)
    out[inner] = owen_lower(-h[inner], -k[inner], r[inner])
    one = r >= 1  # X = Y
    out[one] = ndtr(-np.maximum(h[one], k[one]))
    neg = r <= -1  # Y = -X: h < X < -k
    out[neg] = np.maximum(ndtr(-k[neg]) - ndtr(h[neg]), 0.0)
    return out


def owen_lower(h: np.ndarray, k: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Pr(X < h, Y < k) for |r| < 1 and finite h, k (Owen 1956):
    Phi(h)/2 + Phi(k)/2 - T(h, a_h) - T(k, a_k) - beta, a_h = (k - r h) / (h sqrt(1 - r^2)) and a_k alike,
    beta = 1/2 when h k < 0 or (h k = 0 and h + k < 0), else 0. At h = 0 (k != 0), a_h = sign(k) inf and
    T(0, +-inf) = +-1/4; at h = k = 0 the limit along h = k is taken (a = (1 - r) / sqrt(1 - r^2)).
    scipy's owens_t is accurate to about 1e-16 absolute, so the result is too (a few terms of size <= 1)."""
    h = h + 0.0  # -0.0 -> 0.0: the sign of a zero decides the sign of an infinite a
    k = k + 0.0
    pos = r >= 0
    m = np.where(pos, 1.0 - r, 1.0 + r)  # exact (Sterbenz) for |r| >= 1/2, where the cancellation is
    s = np.sqrt(m * (2.0 - m))
    both = (h == 0) & (k == 0)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        # a_h = (k - r h) / (h s) = ((k - h) / h + (1 - r)) / s, or ((k + h) / h - (1 + r)) / s for r < 0:
        # no product r h whose rounding would swamp k - r h when r is near +-1
        ah = np.where(pos, (k - h) / h + m, (k + h) / h - m) / s
        ak = np.where(pos, (h - k) / k + m, (h + k) / k - m) / s
        diag = (1.0 - r) / s  # h = k = 0: the limit along h = k
        ah, ak = np.where(both, diag, ah), np.where(both, diag, ak)
    opposite = ((h < 0) & (k > 0)) | ((h > 0) & (k < 0))
    beta = np.where(opposite | (((h == 0) | (k == 0)) & (h + k < 0)), 0.5, 0.0)
    return 0.5 * ndtr(h) + 0.5 * ndtr(k) - owens_t(h, ah) - owens_t(k, ak) - beta  # type: ignore[no-any-return]


def bvn_upper(h: np.ndarray, k: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Pr(X > h, Y > k), elementwise."""
    h, k, r = np.broadcast_arrays(np.asarray(h, float), np.asarray(k, float), np.asarray(r, float))
    shape = h.shape
    h, k, r = h.ravel().copy(), k.ravel().copy(), np.clip(r.ravel(), -1.0, 1.0)
    out = np.zeros_like(h)
    # infinite limits
    pinf = (h == np.inf) | (k == np.inf)
    hninf = h == -np.inf
    kninf = k == -np.inf
    out[hninf & kninf] = 1.0
    m = hninf & ~kninf & ~pinf
    out[m] = ndtr(-k[m])
    m = kninf & ~hninf & ~pinf
    out[m] = ndtr(-h[m])
    fin = ~(pinf | hninf | kninf)
    # NaN limits stay NaN (the callers widen them); huge finite ones are clipped (see H_MAX)
    h, k = np.clip(h, -H_MAX, H_MAX), np.clip(k, -H_MAX, H_MAX)
    ar = np.abs(r)
    for lo, hi, rule in ((0.0, 0.3, 0), (0.3, 0.75, 1), (0.75, 0.925, 2)):
        m = fin & (ar >= lo) & (ar < hi)
        if np.any(m):
            w, x = _RULES[rule]
            out[m] = _upper_mid(h[m], k[m], r[m], w, x)
    m = fin & (ar >= 0.925)
    if np.any(m):
        out[m] = _upper_high(h[m], k[m], r[m])
    return np.clip(out, 0.0, 1.0).reshape(shape)


def bvn_lower(h: np.ndarray, k: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Pr(X < h, Y < k) = Pr(-X > -h, -Y > -k), elementwise."""
    h = np.asarray(h, float)
    k = np.asarray(k, float)
    r = np.asarray(r, float)
    if h.ndim == 1 and h.shape == k.shape == r.shape and np.isfinite(h).all() and np.isfinite(k).all():
        return _upper_finite(-h, -k, np.clip(r, -1.0, 1.0))
    return bvn_upper(-h, -k, r)


def _upper_finite(h: np.ndarray, k: np.ndarray, r: np.ndarray) -> np.ndarray:
    """bvn_upper for finite 1-d inputs: the query path's common case, with less bookkeeping."""
    h, k = np.clip(h, -H_MAX, H_MAX), np.clip(k, -H_MAX, H_MAX)
    ar = np.abs(r)
    high = ar >= 0.925
    if high.all():
        out = _upper_high(h, k, r)
    elif not high.any() and (ar < 0.3).all():
        out = _upper_mid(h, k, r, *_RULES[0])
    else:
        out = np.empty_like(h)
        for lo, hi, rule in ((0.0, 0.3, 0), (0.3, 0.75, 1), (0.75, 0.925, 2)):
            m = (ar >= lo) & (ar < hi)
            if m.any():
                out[m] = _upper_mid(h[m], k[m], r[m], *_RULES[rule])
        if high.any():
            out[high] = _upper_high(h[high], k[high], r[high])
    return np.clip(out, 0.0, 1.0)


NEAR_ONE = 1e-9
#: the absolute error assumed of a computed correlation by default: cov / (sd1 sd2) of unit-normalised forms
#: of a few terms (each rounding at most eps relative, the terms' magnitudes summing to at most 1); a caller
#: whose correlation comes from n terms passes r_err = (n + 4) eps
R_ERR = 8 * float(np.finfo(float).eps)


def bvn_bracket(h: np.ndarray, k: np.ndarray, r: np.ndarray,
                r_err: float = R_ERR) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds on Pr(X < h, Y < k) for a correlation known only to within r_err of r, that
    stay sound as |r| -> 1.

    Pr is increasing in r (Slepian), and r = +-1 are exact: near r = 1 the bounds are the values at
    1 - NEAR_ONE - r_err and at 1; near r = -1, at -1 and at -1 + NEAR_ONE + r_err. Elsewhere the value at
    r, moved by r_err times a bound on dPr/dr = phi_2(h, k; rho) over rho in [r - r_err, r + r_err]:
    phi_2 = exp(-Q / 2) / (2 pi sqrt(1 - rho^2)), Q = (h^2 - 2 rho h k + k^2) / (1 - rho^2), where the
    numerator is >= (1 - |rho|)(h^2 + k^2) >= 0 and linear in rho (least at an end of the interval) and the
    denominator at most 1 - min rho^2; so the bound takes the largest 1 / sqrt(1 - rho^2) and the smallest Q.
    At |r| near 1 a rounding error of r moves Pr by up to r_err / sqrt(1 - r^2): 1e-8 at 1 - |r| = 1e-10.
    """
    r = np.clip(np.asarray(r, float), -1.0, 1.0)
    near_pos = r > 1 - NEAR_ONE
    near_neg = r < -1 + NEAR_ONE
    lo_r = np.where(near_pos, 1 - NEAR_ONE - r_err, np.where(near_neg, -1.0, r))
    hi_r = np.where(near_pos, 1.0, np.where(near_neg, -1 + NEAR_ONE + r_err, r))
    lo = bvn_lower(h, k, lo_r)
    h, k, hi_r, r = np.broadcast_arrays(np.asarray(h, float), np.asarray(k, float), hi_r, r)
    hi = lo.copy()
    near = near_pos | near_neg
    if np.any(near):
        nb = np.broadcast_to(near_pos, hi.shape)
        # at r = 1 the probability is Phi(min(h, k)) exactly: no quadrature for the (common) near-parallel case
        hi[nb] = np.maximum(lo[nb], ndtr(np.minimum(h[nb], k[nb])))
        if np.any(near_neg):  # rare: nearly opposite directions
            nn = np.broadcast_to(near_neg, hi.shape)
            hi[nn] = np.maximum(lo[nn], bvn_lower(h[nn], k[nn], hi_r[nn]))
    if r_err > 0:
        with np.errstate(all="ignore"):
            ar = np.abs(r)
            top = np.minimum(ar + r_err, 1.0 - NEAR_ONE)  # (the near region is bracketed above)
            bot = np.maximum(ar - r_err, 0.0)
            hk = h * k
            hs = np.minimum(h * h + k * k, 1e300)  # (h, k finite or clipped at +-inf: the exponent stays a number)
            num = np.maximum(hs - 2.0 * np.maximum((r + r_err) * hk, (r - r_err) * hk), 0.0)
            q_min = np.where(np.isfinite(num), num / np.maximum(1.0 - bot * bot, 1e-300), 0.0)
            dens = np.exp(-0.5 * q_min) / (2.0 * np.pi * np.sqrt((1.0 - top) * (1.0 + top)))
            err = np.where(near, 0.0, r_err * np.where(np.isfinite(dens), dens, np.inf) * (1 + 1e-6))
        lo = np.clip(lo - err, 0.0, 1.0)
        hi = np.clip(hi + err, 0.0, 1.0)
    return lo, hi
