"""Top-down pictures of a scene and a run: furniture, inflated grid, paths, trajectory."""
from __future__ import annotations

import gc
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Polygon  # noqa: E402

from llmnav_local.fileio import writing  # noqa: E402
from llmnav_local.robotics.grid import OccupancyGrid  # noqa: E402
from llmnav_local.robotics.scene import Scene  # noqa: E402


def free_closed_figures() -> None:
    """Free the figures closed so far, now. A matplotlib figure is a web of reference cycles (the
    figure, its axes, artists, callbacks, canvas and its Agg buffer), so a closed one is freed only
    when Python's cyclic collector next runs a full pass; in a long `chat` the drive pictures piled
    up until then (80 -> 164 MB over 40 pictures in a bare process; 80 -> 89 MB with this, called
    once the caller has closed its figure and dropped its own references)."""
    gc.collect()


def draw_scene(ax, scene: Scene, grid: OccupancyGrid | None = None, labels: bool = True) -> None:
    xmin, ymin, xmax, ymax = scene.bounds
    if grid is not None:
        rows, cols = grid.shape
        extent = [grid.origin[0], grid.origin[0] + cols * grid.resolution,
                  grid.origin[1], grid.origin[1] + rows * grid.resolution]
        img = np.where(grid.lethal == 1, 0.55, np.where(grid.cells == 1, 0.86, 1.0))
        ax.imshow(img, origin="lower", extent=extent, cmap="gray", vmin=0, vmax=1, interpolation="nearest")
    t = scene.wall_thickness
    ax.add_patch(Polygon([(xmin - t, ymin - t), (xmax + t, ymin - t), (xmax + t, ymax + t), (xmin - t, ymax + t)],
                         closed=True, fill=False, lw=3, ec="#555"))
    _draw_rooms(ax, scene)
    small = 7 if len(scene.objects) <= 40 else 5  # a home's hundred labels must not cover each other
    for o in scene.objects:
        ax.add_patch(Polygon(o.footprint(), closed=True, fc=o.colour, ec="k", lw=0.8, alpha=0.9))
        if labels:
            ax.text(o.centre[0], o.centre[1], o.name, ha="center", va="center", fontsize=small,
                    bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.7))
    ax.set_xlim(xmin - 0.3, xmax + 0.3)
    ax.set_ylim(ymin - 0.3, ymax + 0.3)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def _draw_rooms(ax, scene: Scene) -> None:
    """A home's interior walls (dark), its doorways (a green bar across each opening) and room names."""
    for w in scene.walls:
        ax.add_patch(Polygon(w.footprint(), closed=True, fc="#555", ec="#555", lw=0.5))
    for d in scene.doorways:
        x0, y0, x1, y1 = d.opening
        ax.add_patch(Polygon([(x0, y0), (x1, y0), (x1, y1), (x0, y1)], closed=True, fc="#2ca02c", ec="none",
                             alpha=0.6))
    for room in scene.rooms:
        x0, y0, x1, y1 = room.bounds
        ax.text(x0 + 0.1, y1 - 0.1, room.name, ha="left", va="top", fontsize=9, style="italic", color="#333")


def plot_run(path: str | Path, scene: Scene, grid: OccupancyGrid | None, *, astar=None, shortened=None,
             trajectory=None, start=None, goal=None, requested_goal=None, title: str = "") -> Path:
    """Write a PNG of one navigation: A* path, shortened path, driven trajectory, start and goal."""
    fig, ax = plt.subplots(figsize=(10, 7.2 * scene.depth / scene.width + 0.8), dpi=110)
    draw_scene(ax, scene, grid)
    if astar:
        xs, ys = zip(*astar)
        ax.plot(xs, ys, "-", color="#1f77b4", lw=1, alpha=0.7, label="A* path")
    if shortened:
        xs, ys = zip(*shortened)
        ax.plot(xs, ys, "o--", color="#ff7f0e", lw=1.2, ms=3, label=f"shortened ({len(shortened)} waypoints)")
    if trajectory:
        xs, ys = zip(*trajectory)
        ax.plot(xs, ys, "-", color="#2ca02c", lw=2, label="driven")
    if start is not None:
        ax.plot(*start[:2], "o", ms=10, mfc="#2ca02c", mec="k", label="start")
    if requested_goal is not None and goal is not None and tuple(requested_goal) != tuple(goal):
        ax.plot(*requested_goal, "x", ms=10, color="#d62728", mew=2, label="requested goal")
    if goal is not None:
        ax.plot(*goal, "*", ms=16, mfc="#d62728", mec="k", label="goal")
        ax.add_patch(plt.Circle(goal, 0.5, fill=False, ls=":", ec="#d62728", label="0.5 m success"))
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, framealpha=0.9)
    ax.set_title(title or scene.title, fontsize=10)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with writing(path):
        fig.savefig(path)
    plt.close(fig)
    del fig, ax
    free_closed_figures()
    return path


def plot_nav_result(path, scene: Scene, grid: OccupancyGrid, result) -> Path:
    """PNG of a `navigate.NavResult`."""
    d = result.drive
    status = "success" if result.success else "failure"
    title = (f"{scene.title}: to {result.target} - {status}, final distance {result.final_dist_m:.2f} m"
             + (f", driven {d.distance_m:.2f} m, {d.collisions} collisions" if d else ""))
    req = result.plan.goal_requested
    return plot_run(path, scene, grid, astar=result.plan.waypoints, shortened=result.shortened,
                    trajectory=d.trajectory if d else None, start=result.start, goal=result.goal_xy,
                    requested_goal=None if np.isnan(req[0]) else req, title=title)


def plot_compare(path, scene: Scene, grid: OccupancyGrid, results: dict, title: str = "",
                 zoom: tuple[float, float, float, float] | None = None, cost=None) -> Path:
    """One picture, several drives of the same trial (label -> NavResult), e.g. `paper` and `robust`.

    `cost` (a uint8 cost array over `grid`, e.g. the robust planner's) is shaded under the map;
    `zoom` (xmin, ymin, xmax, ymax) [m] crops to a tight spot.
    """
    fig, ax = plt.subplots(figsize=(10, 7.2 * scene.depth / scene.width + 0.8), dpi=110)
    draw_scene(ax, scene, grid)
    if cost is not None:
        rows, cols = grid.shape
        extent = [grid.origin[0], grid.origin[0] + cols * grid.resolution,
                  grid.origin[1], grid.origin[1] + rows * grid.resolution]
        shade = np.ma.masked_where((cost == 0) | (cost >= 253), cost.astype(float))
        ax.imshow(shade, origin="lower", extent=extent, cmap="Oranges", vmin=0, vmax=300, alpha=0.45,
                  interpolation="nearest")
    colours = ["#d62728", "#2ca02c", "#1f77b4", "#9467bd"]
    first = next(iter(results.values()))
    for (label, res), c in zip(results.items(), colours):
        d = res.drive
        if d and d.trajectory:
            xs, ys = zip(*d.trajectory)
            ax.plot(xs, ys, "-", color=c, lw=2.2,
                    label=f"{label}: {'success' if res.success else 'failure'}, {d.collisions} collisions, "
                          f"{d.distance_m:.2f} m driven")
        if res.shortened:
            xs, ys = zip(*res.shortened)
            ax.plot(xs, ys, "o:", color=c, lw=0.9, ms=2.5, alpha=0.8, label=f"{label}: first plan's waypoints")
        for e in (d.recoveries if d else []):
            ax.plot(*e["at"], "s", ms=6, mfc="none", mec=c, mew=1.5)
            ax.annotate(e["kind"], e["at"], fontsize=7, color=c, xytext=(4, 4), textcoords="offset points")
    ax.plot(*first.start[:2], "o", ms=10, mfc="#2ca02c", mec="k", label="start")
    ax.plot(*first.goal_xy, "*", ms=16, mfc="#d62728", mec="k", label="goal")
    ax.add_patch(plt.Circle(first.goal_xy, 0.5, fill=False, ls=":", ec="#d62728"))
    if zoom is not None:
        ax.set_xlim(zoom[0], zoom[2])
        ax.set_ylim(zoom[1], zoom[3])
        for t in ax.texts:  # labels of furniture outside the crop
            t.set_clip_on(True)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, framealpha=0.9)
    ax.set_title(title or scene.title, fontsize=10)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with writing(path):
        fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
    del fig, ax
    free_closed_figures()
    return path
