"""Online safe planning for a quadrotor with a PSP edge check (the paper's section IV, Figure 5).

    python examples/planner/air_race.py --seed 1 --out DIR [--threshold 0.5] [--nodes 300]

The drone starts at gate LAS#1 and must pass the gates in order. Every cycle it sweeps its lidar
(90 m), updates the Bayesian occupancy classifier, grows a receding-horizon RRT* (300 valid nodes),
scores every candidate edge in ONE `query_batch` call of `edge_clear.psp` (w ~ N(Mu, Sigma), all
points of the edge classified free), keeps an edge when the certified lower bound on Pr(clear)
exceeds the threshold, flies `--advance` metres along the shortest path to the next gate and
re-plans. When no kept edge leaves the drone (it stopped close to an obstacle it now knows better),
it backs off 10 m along the path it flew (collision-free: it was just flown) and re-plans. The same planner with the same seed is run again without the PSP check (the unknown
obstacles are then invisible to it). DIR receives the Figure-5 panels as PNG and metrics.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from belief import Classifier
from rrt_star import Settings, best_path, candidate_edges, grow, segment_points, shortest_tree, walk
from world import Course, lidar_scan, make_course, segment_hits

import psp_lang

HERE = Path(__file__).resolve().parent
PSP_FILE = HERE / "edge_clear.psp"


@dataclass
class Options:
    """One run's settings."""

    seed: int = 1
    use_psp: bool = True
    threshold: float = 0.5
    points_per_edge: int = 7
    advance: float = 40.0        # metres flown per cycle before re-planning
    gate_tolerance: float = 1.0  # the gate is passed when the drone is this close to its centre (m)
    max_cycles: int = 120
    retreat: float = 10.0        # metres backed off along the flown path when no kept edge leaves the drone
    max_retreats: int = 4        # in a row, before the run stops
    lidar_range: float = 90.0
    n_gates: int = 6
    n_unknown: int = 2
    planner: Settings = field(default_factory=Settings)


@dataclass
class Snapshot:
    """One cycle, kept for the figures: the tree with and without the PSP, the chosen path."""

    cycle: int
    position: np.ndarray
    goal: np.ndarray
    nodes: np.ndarray
    edges: np.ndarray            # map-valid candidate edges
    kept: np.ndarray             # bool per edge: passed the PSP check (all True without it)
    parent_all: np.ndarray       # shortest-path tree over all map-valid edges
    parent_kept: np.ndarray      # ... over the kept edges
    path: np.ndarray             # node indices of the chosen path (over the kept edges)
    scan_points: np.ndarray
    classifier: Classifier | None


@dataclass
class RunResult:
    """What one run did."""

    flown: np.ndarray                     # (P, 2) the flown polyline
    gates_passed: int
    cycles: int
    collisions: list[int]                 # indices (into course.obstacles) of obstacles flown through
    plan_seconds: list[float]
    query_seconds: list[float]
    edges_scored: list[int]
    snapshots: list[Snapshot]

    @property
    def length(self) -> float:
        """Length of the flown path (m)."""
        return float(np.sum(np.hypot(*np.diff(self.flown, axis=0).T)))


def edge_params(clf: Classifier, nodes: np.ndarray, edges: np.ndarray, k: int) -> list[dict[str, np.ndarray]]:
    """One parameter set of edge_clear.psp per edge: phi (k, dim), and the shared posterior."""
    pts = segment_points(nodes[edges[:, 0]], nodes[edges[:, 1]], k)
    phi = clf.features(pts)
    return [{"phi": p, "Mu": clf.mu, "Sigma": clf.sigma} for p in phi]


def run(course: Course, opt: Options, program: psp_lang.api.Program | None = None) -> RunResult:
    """Fly the course once; with opt.use_psp the edges are pruned by the PSP check."""
    rng = np.random.default_rng(opt.seed * 7919 + 1)
    s = opt.planner
    if opt.use_psp and program is None:
        program = psp_lang.load(PSP_FILE)
    clf = Classifier()
    pos = course.gates[0].copy()
    flown = [pos.copy()]
    trail = [pos.copy()]  # the forward path, without the back-offs: where a back-off goes
    gate = 1
    plan_t: list[float] = []
    query_t: list[float] = []
    scored: list[int] = []
    snaps: list[Snapshot] = []
    stalled = 0
    cycle = 0
    for cycle in range(1, opt.max_cycles + 1):  # noqa: B007
        if gate >= len(course.gates):
            cycle -= 1
            break
        goal = course.gates[gate]
        scan = lidar_scan(pos, course.obstacles, rng, max_range=opt.lidar_range)
        t0 = time.perf_counter()
        nodes = grow(course, pos, goal, rng, s)
        edges = candidate_edges(course, nodes, s)
        kept = np.ones(len(edges), bool)
        if opt.use_psp:
            clf.add_scan(scan, course.known)
            clf.fit(pos, rng)
            tq = time.perf_counter()
            if len(edges):
                assert program is not None
                res = program.query_batch(edge_params(clf, nodes, edges, opt.points_per_edge),
                                          threshold=opt.threshold, budget=60.0, tolerance=1e-2, stop="verdict")
                kept = res.lower_bound > opt.threshold
            query_t.append(time.perf_counter() - tq)
            scored.append(len(edges))
        cost_kept, parent_kept = shortest_tree(nodes, edges[kept])
        path = best_path(nodes, cost_kept, parent_kept, goal)
        plan_t.append(time.perf_counter() - t0)
        parent_all = shortest_tree(nodes, edges)[1] if opt.use_psp else parent_kept
        snaps.append(Snapshot(cycle, pos.copy(), goal.copy(), nodes, edges, kept, parent_all, parent_kept, path,
                              scan.points(), _copy_classifier(clf) if opt.use_psp else None))
        if len(path) < 2:  # no kept edge leaves the drone: back off along the flown path, re-sense
            stalled += 1
            if stalled > opt.max_retreats:
                break
            back, _ = walk(np.asarray(trail[::-1]), opt.retreat)
            flown.extend(back[1:])
            del trail[len(trail) - len(back) + 1:]  # the trail's points passed on the way back
            trail.append(back[-1].copy())
            pos = back[-1].copy()
            continue
        stalled = 0
        seg, _ = walk(nodes[path], opt.advance)
        flown.extend(seg[1:])
        trail.extend(seg[1:])
        pos = seg[-1].copy()
        if np.hypot(*(pos - goal)) <= opt.gate_tolerance:
            gate += 1
    path_arr = np.asarray(flown)
    hits = segment_hits(path_arr[:-1], path_arr[1:], course.obstacles) if len(path_arr) > 1 else np.zeros((0, 0))
    collided = sorted(int(i) for i in np.flatnonzero(hits.any(axis=0))) if hits.size else []
    return RunResult(path_arr, gate - 1, cycle, collided, plan_t, query_t, scored, snaps)


def _copy_classifier(clf: Classifier) -> Classifier:
    c = Classifier()
    c.centres, c.mu, c.sigma = clf.centres.copy(), clf.mu.copy(), clf.sigma.copy()
    return c


def showcase(result: RunResult, course: Course, lidar_range: float) -> Snapshot:
    """The cycle to draw: the first whose shortest path without the PSP crosses an unknown obstacle in
    lidar range (else the cycle with the most pruned edges)."""
    for sn in result.snapshots:
        if sn.kept.all():
            continue
        path = best_path(sn.nodes, *shortest_tree(sn.nodes, sn.edges), sn.goal)
        pts = sn.nodes[path]
        if len(pts) > 1 and segment_hits(pts[:-1], pts[1:], course.unknown).any():
            near = np.hypot(*(course.unknown[:, :2] - sn.position).T) < lidar_range + course.unknown[:, 2]
            if near.any():
                return sn
    return max(result.snapshots, key=lambda sn: int((~sn.kept).sum()))


def metrics(course: Course, with_psp: RunResult, without: RunResult, opt: Options) -> dict[str, object]:
    """The numbers of metrics.json."""
    q = float(np.sum(with_psp.query_seconds))
    n = int(np.sum(with_psp.edges_scored))
    n_known = len(course.known)
    return {
        "seed": opt.seed,
        "collisions_with_psp": len(with_psp.collisions),
        "collisions_without_psp": len(without.collisions),
        "unknown_obstacles_hit_with_psp": sum(i >= n_known for i in with_psp.collisions),
        "unknown_obstacles_hit_without_psp": sum(i >= n_known for i in without.collisions),
        "gates_passed_with_psp": with_psp.gates_passed,
        "gates_passed_without_psp": without.gates_passed,
        "gates_total": len(course.gates) - 1,
        "reached_last_gate_with_psp": with_psp.gates_passed == len(course.gates) - 1,
        "reached_last_gate_without_psp": without.gates_passed == len(course.gates) - 1,
        "path_length_with_psp_m": round(with_psp.length, 2),
        "path_length_without_psp_m": round(without.length, 2),
        "cycles_with_psp": with_psp.cycles,
        "cycles_without_psp": without.cycles,
        "planning_seconds_per_cycle_with_psp": round(float(np.mean(with_psp.plan_seconds)), 4),
        "planning_seconds_per_cycle_without_psp": round(float(np.mean(without.plan_seconds)), 4),
        "query_seconds_per_cycle": round(q / max(1, len(with_psp.query_seconds)), 4),
        "edges_scored_per_cycle": round(n / max(1, len(with_psp.edges_scored)), 1),
        "edges_scored_per_second": round(n / q, 1) if q > 0 else None,
        "edges_scored_total": n,
        "threshold": opt.threshold,
        "nodes_per_cycle": opt.planner.n_nodes,
        "points_per_edge": opt.points_per_edge,
        "classifier_dimension": Classifier().dim,
        "unknown_obstacles": course.unknown.round(2).tolist(),
        "settings": {k: v for k, v in asdict(opt).items() if k != "planner"} | {"planner": asdict(opt.planner)},
    }


def main(argv: list[str] | None = None) -> int:
    """The command line: fly one seed with and without the PSP check, write the panels and metrics.json."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--threshold", type=float, default=0.5, help="keep an edge when lower bound > this")
    ap.add_argument("--nodes", type=int, default=300, help="valid RRT* nodes per cycle")
    ap.add_argument("--gates", type=int, default=6)
    ap.add_argument("--unknown", type=int, default=2, help="unknown obstacles")
    ap.add_argument("--advance", type=float, default=40.0, help="metres flown per cycle")
    ap.add_argument("--no-plots", action="store_true", help="metrics.json only")
    a = ap.parse_args(argv)
    opt = Options(seed=a.seed, threshold=a.threshold, n_gates=a.gates, n_unknown=a.unknown, advance=a.advance,
                  planner=Settings(n_nodes=a.nodes))
    course = make_course(a.seed, n_gates=a.gates, n_unknown=a.unknown)
    with_psp = run(course, opt)
    without = run(course, Options(**{**asdict(opt), "use_psp": False, "planner": opt.planner}))
    m = metrics(course, with_psp, without, opt)
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "metrics.json").write_text(json.dumps(m, indent=2) + "\n")
    if not a.no_plots:
        import figures
        figures.draw_all(course, with_psp, without, showcase(with_psp, course, opt.lidar_range), opt, a.out)
    print(json.dumps({k: v for k, v in m.items() if k not in ("settings", "unknown_obstacles")}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
