"""Receding-horizon RRT* around the drone, with every candidate edge of a cycle checked at once.

One planning cycle:
1. grow: an RRT from the drone's position inside a disc of radius `horizon` (random samples, 10% of
   them the goal, steered `step` metres from the nearest node), keeping nodes and edges that respect
   the known map (inside the track, clear of known pylons), until `n_nodes` valid nodes;
2. candidate edges: each node with its `k` nearest nodes within `radius` (RRT*'s near set), kept when
   the known map allows them;
3. one check of all candidate edges (the PSP, by the caller, in one `query_batch` call);
4. the tree: RRT*'s choose-parent and rewire steps, run to convergence on these nodes and the edges
   that passed, give the shortest-path tree from the drone, computed here by Dijkstra.
The goal node is the gate when the tree reaches it, else the node with the least cost-to-come plus
twice its straight-line distance to the gate.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np
from world import Course


@dataclass
class Settings:
    """The planner's parameters."""

    n_nodes: int = 300
    horizon: float = 120.0     # nodes are sampled within this distance of the drone (m)
    step: float = 20.0         # RRT steering distance (m)
    radius: float = 30.0       # near-set radius: longest candidate edge (m)
    k: int = 10                # near-set size
    track_margin: float = 3.0  # distance kept from the crowd lines (m)
    known_margin: float = 3.0  # distance kept from known obstacles (m)
    goal_bias: float = 0.1


def map_ok(course: Course, p: np.ndarray, s: Settings) -> np.ndarray:
    """Per point (..., 2): allowed by the known map."""
    return course.in_track(p, s.track_margin) & course.clear_of(p, course.known, s.known_margin)


def segment_points(a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    """n points at the centres of n equal pieces of each segment a -> b: (E, n, 2)."""
    t = (np.arange(n) + 0.5) / n
    return a[:, None, :] + t[None, :, None] * (b - a)[:, None, :]


def edges_ok(course: Course, a: np.ndarray, b: np.ndarray, s: Settings, spacing: float = 1.5) -> np.ndarray:
    """Per segment a[e] -> b[e]: allowed by the known map at points every `spacing` metres or closer."""
    n = max(2, int(np.ceil(s.radius / spacing)) + 1)
    t = np.linspace(0.0, 1.0, n)
    pts = a[:, None, :] + t[None, :, None] * (b - a)[:, None, :]
    return np.all(map_ok(course, pts, s), axis=1)


def grow(course: Course, root: np.ndarray, goal: np.ndarray, rng: np.random.Generator, s: Settings) -> np.ndarray:
    """RRT nodes from root (row 0) within the horizon disc; the goal is added when an edge reaches it."""
    nodes = [root.copy()]
    have_goal = False
    to_goal = goal - root
    dist_goal = float(np.hypot(*to_goal))
    aim = goal if dist_goal <= s.horizon else root + to_goal * (s.horizon / dist_goal)
    for _ in range(40 * s.n_nodes):
        if len(nodes) > s.n_nodes:
            break
        if rng.random() < s.goal_bias:
            target = aim
        else:
            r = s.horizon * np.sqrt(rng.random())
            th = rng.uniform(0, 2 * np.pi)
            target = root + r * np.array([np.cos(th), np.sin(th)])
        arr = np.asarray(nodes)
        d = np.hypot(*(arr - target).T)
        j = int(np.argmin(d))
        if d[j] < 2.0:
            continue
        new = arr[j] + (target - arr[j]) * min(1.0, s.step / d[j])
        if not map_ok(course, new, s) or not edges_ok(course, arr[j][None], new[None], s)[0]:
            continue
        nodes.append(new)
        if not have_goal and dist_goal <= s.horizon and np.hypot(*(goal - new)) <= s.step:
            if edges_ok(course, new[None], goal[None], s)[0]:
                nodes.append(goal.copy())
                have_goal = True
    return np.asarray(nodes)


def candidate_edges(course: Course, nodes: np.ndarray, s: Settings) -> np.ndarray:
    """Undirected edges (E, 2), i < j: each node with its k nearest within the radius, map-checked."""
    d = np.hypot(*(nodes[:, None, :] - nodes[None, :, :]).transpose(2, 0, 1))
    np.fill_diagonal(d, np.inf)
    order = np.argsort(d, axis=1)[:, : s.k]
    i = np.repeat(np.arange(len(nodes)), order.shape[1])
    j = order.ravel()
    keep = d[i, j] <= s.radius
    e = np.unique(np.sort(np.stack([i[keep], j[keep]], axis=1), axis=1), axis=0)
    if len(e) == 0:
        return e.reshape(0, 2)
    return e[edges_ok(course, nodes[e[:, 0]], nodes[e[:, 1]], s)]


def shortest_tree(nodes: np.ndarray, edges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Dijkstra from node 0 over the edges: (cost, parent) per node; unreachable: inf, -1."""
    n = len(nodes)
    adj: list[list[tuple[int, float]]] = [[] for _ in range(n)]
    length = np.hypot(*(nodes[edges[:, 0]] - nodes[edges[:, 1]]).T) if len(edges) else np.zeros(0)
    for (a, b), w in zip(edges, length):
        adj[a].append((b, w))
        adj[b].append((a, w))
    cost = np.full(n, np.inf)
    parent = np.full(n, -1)
    cost[0] = 0.0
    heap = [(0.0, 0)]
    while heap:
        c, u = heapq.heappop(heap)
        if c > cost[u]:
            continue
        for v, w in adj[u]:
            if c + w < cost[v]:
                cost[v] = c + w
                parent[v] = u
                heapq.heappush(heap, (c + w, v))
    return cost, parent


def best_path(nodes: np.ndarray, cost: np.ndarray, parent: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Node indices from the root to the gate if reached, else to the node of least cost + distance to go."""
    to_go = np.hypot(*(nodes - goal).T)
    at_goal = np.isfinite(cost) & (to_go < 1e-6)
    if np.any(at_goal):
        k = int(np.flatnonzero(at_goal)[0])
    else:
        score = np.where(np.isfinite(cost), cost + 2.0 * to_go, np.inf)
        k = int(np.argmin(score))
    path = [k]
    while parent[path[-1]] >= 0:
        path.append(int(parent[path[-1]]))
    return np.asarray(path[::-1])


def walk(points: np.ndarray, distance: float) -> tuple[np.ndarray, bool]:
    """The first `distance` metres of the polyline `points`; whether it got to the end."""
    out = [points[0]]
    left = distance
    for a, b in zip(points[:-1], points[1:]):
        seg = float(np.hypot(*(b - a)))
        if seg <= left:
            out.append(b)
            left -= seg
            continue
        out.append(a + (b - a) * (left / seg))
        return np.asarray(out), False
    return np.asarray(out), True
