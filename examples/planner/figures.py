"""The paper's Figure 5 panels for one run of air_race.py (matplotlib, the optional `plots` extra)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

PANELS = ("fig5a_course.png", "fig5b_tree_without_psp.png", "fig5c_tree_with_psp.png",
          "fig5d_shortest_path.png", "fig5e_flown_path.png")


def pyplot() -> Any:
    """matplotlib.pyplot with a headless backend, or SystemExit saying how to install it."""
    try:
        import matplotlib
    except ImportError:
        raise SystemExit("matplotlib is needed for the figures: pip install -e '.[plots]' "
                         "(or pip install 'matplotlib>=3.8'); --no-plots writes metrics.json only") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _course(ax: Any, course: Any, labels: bool = True) -> None:
    t = np.linspace(0, 2 * np.pi, 400)
    for (a, b), style in ((course.inner, "-"), (course.outer, "-")):
        ax.plot(a * np.cos(t), b * np.sin(t), style, color="0.35", lw=1.2)
    ax.fill(course.outer[0] * np.cos(t), course.outer[1] * np.sin(t), color="#eef3e8", zorder=0)
    ax.fill(course.inner[0] * np.cos(t), course.inner[1] * np.sin(t), color="white", zorder=0)
    for x, y, r in course.known:
        ax.add_patch(_circle(x, y, r, fc="0.3", ec="0.1"))
    for x, y, r in course.unknown:
        ax.add_patch(_circle(x, y, r, fc="#d62728", ec="#7f0000", alpha=0.55))
    for k, (g, name) in enumerate(zip(course.gates, course.names)):
        ax.plot(*g, marker="s", ms=7, color="#ff7f0e" if k else "#2ca02c", mec="k", zorder=5)
        if labels:
            ax.annotate(name, g, xytext=(6, 6), textcoords="offset points", fontsize=8, weight="bold")
    ax.set_aspect("equal")


def _circle(x: float, y: float, r: float, **kw: Any) -> Any:
    from matplotlib.patches import Circle
    return Circle((x, y), r, **kw)


def _tree(ax: Any, nodes: np.ndarray, parent: np.ndarray, **kw: Any) -> None:
    from matplotlib.collections import LineCollection
    child = np.flatnonzero(parent >= 0)
    segs = np.stack([nodes[parent[child]], nodes[child]], axis=1)
    ax.add_collection(LineCollection(list(segs), **kw))
    ax.plot(*nodes[child].T, ".", ms=2, color=kw.get("color", "r"))


def _zoom(ax: Any, sn: Any, horizon: float) -> None:
    c = sn.position
    ax.set_xlim(c[0] - horizon - 10, c[0] + horizon + 10)
    ax.set_ylim(c[1] - horizon - 10, c[1] + horizon + 10)
    ax.plot(*c, marker="o", ms=8, color="#1f77b4", mec="k", zorder=6)


def _lidar(ax: Any, sn: Any, r: float) -> None:
    ax.add_patch(_circle(sn.position[0], sn.position[1], r, fill=False, ec="#1f77b4", lw=1.5, ls="--"))


def draw_all(course: Any, with_psp: Any, without: Any, sn: Any, opt: Any, out: Path) -> list[Path]:
    """Write the five panels into `out`; returns their paths."""
    plt = pyplot()
    h = opt.planner.horizon
    paths = []

    fig, ax = plt.subplots(figsize=(9, 6))
    _course(ax, course)
    _lidar(ax, sn, opt.lidar_range)
    ax.plot(*sn.position, marker="o", ms=8, color="#1f77b4", mec="k", zorder=6)
    ax.set_title("Air-race course: gates in order, crowd lines, known pylons (grey),\n"
                 "unknown obstacles (red), lidar range 90 m (blue) at the drawn cycle")
    paths.append(_save(fig, out / PANELS[0]))

    fig, ax = plt.subplots(figsize=(7, 7))
    _course(ax, course)
    _lidar(ax, sn, opt.lidar_range)
    _tree(ax, sn.nodes, sn.parent_all, color="#d62728", lw=0.8)
    _zoom(ax, sn, h)
    ax.set_title(f"(a) RRT* tree without the PSP (cycle {sn.cycle}):\nit passes through the unknown obstacle")
    paths.append(_save(fig, out / PANELS[1]))

    fig, ax = plt.subplots(figsize=(7, 7))
    _course(ax, course)
    if sn.classifier is not None:
        g = np.linspace(-h - 10, h + 10, 120)
        X, Y = np.meshgrid(sn.position[0] + g, sn.position[1] + g)
        P = sn.classifier.prob_free(np.stack([X, Y], axis=-1))
        cs = ax.contourf(X, Y, P, levels=np.linspace(0, 1, 11), cmap="RdYlGn", alpha=0.35, zorder=1)
        fig.colorbar(cs, ax=ax, fraction=0.046, pad=0.04, label="classifier Pr(free) per point")
    if len(sn.scan_points):
        ax.plot(*sn.scan_points.T, ".", ms=2, color="k", zorder=4)
    _lidar(ax, sn, opt.lidar_range)
    _tree(ax, sn.nodes, sn.parent_kept, color="#d62728", lw=0.8)
    _zoom(ax, sn, h)
    n_cut = int((~sn.kept).sum())
    ax.set_title(f"(b) RRT* tree pruned by the PSP ({n_cut} of {len(sn.kept)} edges\n"
                 f"have certified Pr(clear) <= {opt.threshold}); black: lidar returns")
    paths.append(_save(fig, out / PANELS[2]))

    fig, ax = plt.subplots(figsize=(7, 7))
    _course(ax, course)
    _lidar(ax, sn, opt.lidar_range)
    _tree(ax, sn.nodes, sn.parent_kept, color="#d62728", lw=0.5, alpha=0.5)
    ax.plot(*sn.nodes[sn.path].T, "-", color="#1f77b4", lw=3, zorder=7)
    _zoom(ax, sn, h)
    ax.set_title("(c) Shortest path (blue) in the pruned tree towards the next gate")
    paths.append(_save(fig, out / PANELS[3]))

    fig, ax = plt.subplots(figsize=(9, 6))
    _course(ax, course)
    ax.plot(*without.flown.T, "--", color="#ff7f0e", lw=1.6, label=f"without PSP: {len(without.collisions)} collision(s)")
    ax.plot(*with_psp.flown.T, "-", color="#1f77b4", lw=2, label=f"with PSP: {len(with_psp.collisions)} collision(s)")
    obs = course.obstacles
    for i in without.collisions:
        ax.plot(*obs[i, :2], marker="x", ms=14, mew=3, color="k", zorder=8)
    ax.legend(loc="center", fontsize=9)
    ax.set_title(f"(d) Flown paths, {course.names[0]} to {course.names[with_psp.gates_passed]} "
                 f"({with_psp.cycles} cycles, {with_psp.length:.0f} m); x: obstacle hit without the PSP")
    paths.append(_save(fig, out / PANELS[4]))
    plt.close("all")
    return paths


def _save(fig: Any, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path
