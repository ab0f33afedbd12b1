"""The air-race world: a course modelled on the Las Vegas Motor Speedway scene, and a spinning lidar.

The course is an oval track between two crowd lines (ellipses: the drone must stay inside the outer
one and outside the inner one), gates to pass in order along the track's middle line, known
obstacles (pylons, on the planner's map) and unknown obstacles (discs the planner learns of only
through its lidar). Unknown obstacles are put across the straight line between two consecutive
gates, where a planner that does not know of them flies.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Course:
    """The track (two crowd-line ellipses centred at the origin), gates in order, and obstacles as discs."""

    inner: tuple[float, float]          # semi-axes of the inner crowd line (stay outside)
    outer: tuple[float, float]          # semi-axes of the outer crowd line (stay inside)
    gates: np.ndarray                   # (G, 2) gate centres, to be passed in order; gates[0] is the start
    known: np.ndarray                   # (N, 3) known obstacles: x, y, radius
    unknown: np.ndarray                 # (M, 3) unknown obstacles: x, y, radius
    names: list[str] = field(default_factory=list)

    @property
    def obstacles(self) -> np.ndarray:
        """All obstacles (known first), (N + M, 3)."""
        return np.concatenate([self.known, self.unknown], axis=0)

    def in_track(self, p: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Per point of p (..., 2): inside the outer crowd line and outside the inner one (with a margin)."""
        (ai, bi), (ao, bo) = self.inner, self.outer
        x, y = p[..., 0], p[..., 1]
        inside_outer = (x / (ao - margin)) ** 2 + (y / (bo - margin)) ** 2 < 1.0
        outside_inner = (x / (ai + margin)) ** 2 + (y / (bi + margin)) ** 2 > 1.0
        return inside_outer & outside_inner

    def clear_of(self, p: np.ndarray, discs: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Per point of p (..., 2): outside every disc of `discs` grown by `margin`."""
        if len(discs) == 0:
            return np.ones(p.shape[:-1], bool)
        d2 = ((p[..., None, :] - discs[:, :2]) ** 2).sum(-1)
        return np.all(d2 > (discs[:, 2] + margin) ** 2, axis=-1)


def middle_point(course: Course, theta: np.ndarray) -> np.ndarray:
    """Points on the track's middle ellipse at angles theta (radians)."""
    a = 0.5 * (course.inner[0] + course.outer[0])
    b = 0.5 * (course.inner[1] + course.outer[1])
    return np.stack([a * np.cos(theta), b * np.sin(theta)], axis=-1)


def make_course(seed: int, n_gates: int = 6, n_unknown: int = 2, n_known: int = 4,
                leg_degrees: float = 50.0) -> Course:
    """A seeded course: gates `leg_degrees` apart along the oval, pylons off the racing line, unknown
    obstacles across the straight line between consecutive gates (each on a different leg)."""
    rng = np.random.default_rng(seed)
    arc_degrees = leg_degrees * (n_gates - 1)
    c = Course(inner=(270.0, 120.0), outer=(430.0, 280.0), gates=np.zeros((0, 2)), known=np.zeros((0, 3)),
               unknown=np.zeros((0, 3)))
    start = np.deg2rad(200.0 + rng.uniform(-10, 10))
    theta = start + np.deg2rad(np.linspace(0.0, arc_degrees, n_gates))
    c.gates = middle_point(c, theta)
    c.names = [f"LAS#{i + 1}" for i in range(n_gates)]
    legs = rng.permutation(n_gates - 1)[:n_unknown]
    unknown = []
    for leg in sorted(legs):
        g0, g1 = c.gates[leg], c.gates[leg + 1]
        u = g1 - g0
        n = np.array([-u[1], u[0]]) / np.linalg.norm(u)
        centre = g0 + rng.uniform(0.4, 0.6) * u + rng.uniform(-4.0, 4.0) * n
        unknown.append([centre[0], centre[1], rng.uniform(13.0, 19.0)])
    c.unknown = np.array(unknown).reshape(-1, 3)
    known: list[list[float]] = []
    tries = 0
    while len(known) < n_known and tries < 1000:
        tries += 1
        th = start + np.deg2rad(rng.uniform(0.0, arc_degrees))
        p = middle_point(c, np.array(th)) * rng.uniform(0.85, 1.15)
        cand = np.array([p[0], p[1], 6.0])
        far_gates = np.min(np.linalg.norm(c.gates - p, axis=1)) > 40.0
        far_obs = all(np.hypot(*(p - np.array(o[:2]))) > o[2] + 40.0 for o in list(c.unknown) + known)
        if far_gates and far_obs and c.in_track(p, margin=15.0):
            known.append(list(cand))
    c.known = np.array(known).reshape(-1, 3)
    return c


def segment_hits(a: np.ndarray, b: np.ndarray, discs: np.ndarray) -> np.ndarray:
    """Per segment a[k] -> b[k] (K, 2): which discs (K, M) it passes through (exact segment-disc distance)."""
    if len(discs) == 0:
        return np.zeros((len(a), 0), bool)
    d = b - a
    dd = np.maximum((d * d).sum(-1), 1e-12)
    rel = discs[None, :, :2] - a[:, None, :]
    t = np.clip((rel * d[:, None, :]).sum(-1) / dd[:, None], 0.0, 1.0)
    closest = a[:, None, :] + t[..., None] * d[:, None, :]
    dist2 = ((closest - discs[None, :, :2]) ** 2).sum(-1)
    return dist2 < discs[None, :, 2] ** 2


@dataclass
class Scan:
    """One lidar sweep from `origin`: per ray its direction, measured range and whether it hit something."""

    origin: np.ndarray
    directions: np.ndarray   # (R, 2) unit vectors
    ranges: np.ndarray       # (R,) measured range (max_range when nothing was hit)
    hit: np.ndarray          # (R,) bool

    def points(self) -> np.ndarray:
        """The returns (R_hit, 2): where the rays that hit something ended."""
        return self.origin + self.directions[self.hit] * self.ranges[self.hit, None]


def lidar_scan(origin: np.ndarray, discs: np.ndarray, rng: np.random.Generator, n_rays: int = 180,
               max_range: float = 90.0, noise: float = 0.3) -> Scan:
    """A spinning 2-D lidar: ray casting against the discs, range noise N(0, noise^2) on the returns."""
    ang = np.linspace(0.0, 2 * np.pi, n_rays, endpoint=False) + rng.uniform(0, 2 * np.pi / n_rays)
    u = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    true = np.full(n_rays, np.inf)
    if len(discs):
        rel = discs[:, :2] - origin                      # (M, 2)
        proj = u @ rel.T                                 # (R, M) distance along the ray to the closest approach
        perp2 = (rel ** 2).sum(-1)[None, :] - proj ** 2
        half = np.sqrt(np.maximum(discs[None, :, 2] ** 2 - perp2, 0.0))
        entry = proj - half
        ok = (perp2 < discs[None, :, 2] ** 2) & (proj + half > 0)
        entry = np.where(ok, np.maximum(entry, 0.0), np.inf)
        true = entry.min(axis=1)
    hit = true <= max_range
    ranges = np.where(hit, np.clip(true + rng.normal(0.0, noise, n_rays), 0.0, max_range), max_range)
    return Scan(origin.copy(), u, ranges, hit)
