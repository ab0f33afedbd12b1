"""A Bayesian occupancy classifier trained on lidar returns: w ~ N(Mu, Sigma), a location p is free when
w . phi(p) > 0.

Features: a bias and `n_centres` Gaussian radial basis functions centred on occupied training points
(chosen each cycle by farthest-point sampling among those near the drone; unused centres are parked
far away, where their feature is 0). Training points come from each sweep: along every ray, free
points up to a few metres before its return; at a return, occupied points from `inflate` metres in
front of it to `shadow` metres behind it (a return hides what lies behind it: the unseen part of an
obstacle is taken as occupied until seen). Returns that the known map explains (a known pylon) are
not learnt: the planner checks known obstacles exactly. The posterior over w is Bayesian linear
regression of the labels (+1 free, -1 occupied) on the features, with a prior that leans free
(prior mean 1 on the bias), recomputed every cycle from all points kept near the drone.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from world import Scan

FAR = 1e6  # where unused centres are parked


@dataclass
class Classifier:
    """Training points kept from every sweep, and the current features and posterior N(mu, sigma)."""

    n_centres: int = 16
    width: float = 6.0           # RBF length scale (m)
    inflate: float = 4.0         # occupied points start this far in front of a return (m)
    shadow: float = 16.0         # ... and end this far behind it (m)
    free_gap: float = 8.0        # free points stop this far before a return (m)
    free_step: float = 6.0       # spacing of free points along a ray (m)
    window: float = 110.0        # points farther than this from the drone are not used (m)
    noise_var: float = 0.5       # observation noise of the labels
    prior_var: float = 4.0       # prior variance of the RBF weights
    bias_prior: tuple[float, float] = (1.0, 1.0)  # prior mean and variance of the bias
    max_points: int = 2500
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    labels: np.ndarray = field(default_factory=lambda: np.zeros(0))
    centres: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    mu: np.ndarray = field(default_factory=lambda: np.zeros(0))
    sigma: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    @property
    def dim(self) -> int:
        """The length of w: the bias and one weight per centre."""
        return 1 + self.n_centres

    def add_scan(self, scan: Scan, known: np.ndarray) -> None:
        """Turn one sweep into labelled training points and keep them."""
        pts, lab = [], []
        for u, r, hit in zip(scan.directions, scan.ranges, scan.hit):
            end = r - self.free_gap if hit else r
            d = np.arange(self.free_step, max(end, 0.0), self.free_step)
            pts.append(scan.origin + d[:, None] * u)
            lab.append(np.ones(len(d)))
            if hit:
                ret = scan.origin + r * u
                if len(known) and np.any(np.hypot(*(known[:, :2] - ret).T) < known[:, 2] + 2.0):
                    continue
                d = r + np.arange(-self.inflate, self.shadow + 1e-9, 4.0)
                d = d[d > 0]
                pts.append(scan.origin + d[:, None] * u)
                lab.append(-np.ones(len(d)))
        self.points = np.concatenate([self.points, *pts], axis=0)
        self.labels = np.concatenate([self.labels, *lab])

    def fit(self, position: np.ndarray, rng: np.random.Generator) -> None:
        """Choose the centres near `position` and compute the posterior over w from the kept points."""
        near = np.hypot(*(self.points - position).T) < self.window
        pts, lab = self.points[near], self.labels[near]
        occ, free = pts[lab < 0], pts[lab > 0]
        half = self.max_points // 2
        if len(occ) > half:
            occ = occ[rng.choice(len(occ), half, replace=False)]
        if len(free) > self.max_points - len(occ):
            free = free[rng.choice(len(free), self.max_points - len(occ), replace=False)]
        self.centres = farthest_points(occ, self.n_centres)
        X = np.concatenate([occ, free], axis=0)
        y = np.concatenate([-np.ones(len(occ)), np.ones(len(free))])
        Phi = self.features(X)
        m0 = np.zeros(self.dim)
        m0[0] = self.bias_prior[0]
        prec0 = np.full(self.dim, 1.0 / self.prior_var)
        prec0[0] = 1.0 / self.bias_prior[1]
        prec = np.diag(prec0) + Phi.T @ Phi / self.noise_var
        sigma = np.linalg.inv(prec)
        self.sigma = 0.5 * (sigma + sigma.T)
        self.mu = self.sigma @ (prec0 * m0 + Phi.T @ y / self.noise_var)

    def features(self, p: np.ndarray) -> np.ndarray:
        """phi(p) for points p (..., 2): (..., dim), the bias first."""
        d2 = ((p[..., None, :] - self.centres) ** 2).sum(-1)
        rbf = np.exp(-d2 / (2.0 * self.width ** 2))
        return np.concatenate([np.ones(p.shape[:-1] + (1,)), rbf], axis=-1)

    def prob_free(self, p: np.ndarray) -> np.ndarray:
        """Pr(w . phi(p) > 0) per point (for drawing; the planner's check is the PSP)."""
        from math import erf, sqrt
        phi = self.features(p)
        m = phi @ self.mu
        s = np.sqrt(np.maximum(np.einsum("...i,ij,...j->...", phi, self.sigma, phi), 1e-300))
        z = (m / s).ravel()
        return np.array([0.5 * (1.0 + erf(v / sqrt(2.0))) for v in z]).reshape(m.shape)


def farthest_points(pts: np.ndarray, k: int) -> np.ndarray:
    """k well-spread points of pts (greedy farthest-point sampling from their centroid); parked far away
    when pts has fewer distinct points."""
    out = np.full((k, 2), FAR)
    if len(pts) == 0:
        return out
    first = int(np.argmin(((pts - pts.mean(0)) ** 2).sum(-1)))
    chosen = [first]
    d = ((pts - pts[first]) ** 2).sum(-1)
    while len(chosen) < k:
        j = int(np.argmax(d))
        if d[j] <= 1e-6:
            break
        chosen.append(j)
        d = np.minimum(d, ((pts - pts[j]) ** 2).sum(-1))
    out[: len(chosen)] = pts[chosen]
    for i in range(len(chosen), k):  # parked centres, far apart so their features stay 0 everywhere near
        out[i] = (FAR * (i + 1), FAR)
    return out
