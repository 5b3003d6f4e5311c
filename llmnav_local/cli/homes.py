"""`llmnav-local plan-scaling`: how loading, mapping and planning grow with a scene's grid.

For each scene: load time, grid and cost-grid build time, and the two searches from the scene's
robot_start to the reachable free cell farthest from it: the paper's A* on the inflated grid, and
the robust planner's cost-aware search (a shortest-path tree from the start, cold, as the first
plan from a start costs). Times are the best of `repeats` runs [ms]; a benchmark, not a test.
"""
from __future__ import annotations

import time
from typing import Annotated

import numpy as np
import typer

from llmnav_local.cli.errors import friendly

DEFAULT_SCENES = "bedroom,kitchen,living_room,flat,house"


def _best_ms(fn, repeats: int):
    best, out = float("inf"), None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        best = min(best, (time.perf_counter() - t) * 1000)
    return best, out


def _row(name: str, repeats: int) -> dict:
    from llmnav_local.robotics import costgrid
    from llmnav_local.robotics.astar import a_star, cell_centres, reachable_mask
    from llmnav_local.robotics.grid import build_occupancy
    from llmnav_local.robotics.scene import load_scene

    load_ms, scene = _best_ms(lambda: load_scene(name), repeats)
    grid_ms, grid = _best_ms(lambda: build_occupancy(scene), repeats)
    cost_ms, cg = _best_ms(lambda: costgrid.CostGrid.from_grid(grid), repeats)
    start = grid.to_cell(scene.robot_start[:2])
    reach = reachable_mask(grid.cells, start)
    X, Y = cell_centres(grid)
    far = np.where(reach, np.hypot(X - scene.robot_start[0], Y - scene.robot_start[1]), -1.0)
    goal = tuple(int(v) for v in np.unravel_index(int(np.argmax(far)), far.shape))
    astar_ms, path = _best_ms(lambda: a_star(grid.cells, start, goal), repeats)

    def cold_cost_search():
        costgrid._CACHE.trees.clear()  # the first plan from a start builds its tree
        return costgrid.cost_a_star(cg, start, goal)

    tree_ms, cpath = _best_ms(cold_cost_search, repeats)
    return {"scene": name, "rooms": len(scene.rooms) or 1, "objects": len(scene.objects),
            "cells": grid.shape[0] * grid.shape[1], "load": load_ms, "grid": grid_ms, "cost": cost_ms,
            "astar": astar_ms, "tree": tree_ms, "path_m": len(path) and _length(path) * grid.resolution}


def _length(path) -> float:
    return sum(float(np.hypot(a[0] - b[0], a[1] - b[1])) for a, b in zip(path, path[1:]))


@friendly
def plan_scaling(
    scenes: Annotated[str, typer.Option("--scene", "-s", help="Comma list of scene names.")] = DEFAULT_SCENES,
    repeats: Annotated[int, typer.Option(help="Runs of each step; the best is printed.")] = 3,
) -> None:
    """Print load, map and planning times [ms] against the grid's cell count, scene by scene."""
    typer.echo("| scene | rooms | objects | grid cells | load [ms] | grid [ms] | cost grid [ms] "
               "| A* [ms] | cost search, cold [ms] | path [m] |")
    typer.echo("|---|---|---|---|---|---|---|---|---|---|")
    for name in [s.strip() for s in scenes.split(",") if s.strip()]:
        r = _row(name, max(1, repeats))
        typer.echo(f"| {r['scene']} | {r['rooms']} | {r['objects']} | {r['cells']:,} | {r['load']:.0f} | "
                   f"{r['grid']:.0f} | {r['cost']:.0f} | {r['astar']:.0f} | {r['tree']:.0f} | {r['path_m']:.1f} |")
