"""Core numbers, no model: A* plan time on the living-room grid, waypoint reduction, and the
conventional navigate's SR over every object of the scenes. Printed, not asserted.

    core(plans=200)   the A* and plan times over random reachable pairs, then navigate to each object
"""
from __future__ import annotations

import statistics
import time
from typing import Callable

import numpy as np

from llmnav_local.robotics.astar import a_star, plan, reachable_mask
from llmnav_local.robotics.goals import Target
from llmnav_local.robotics.grid import build_occupancy
from llmnav_local.robotics.scene import load_scene
from llmnav_local.robotics.shortcut import reduction, shorten_path

Echo = Callable[[str], None]
SCENES = ("living_room", "kitchen", "bedroom")


def core(plans: int = 200, scenes: tuple[str, ...] = SCENES, echo: Echo = print) -> None:
    """The planning numbers on the living-room grid, then (scenes not empty) navigate to every object."""
    planning(plans, echo)
    if scenes:
        navigate_objects(scenes, echo)


def planning(plans: int, echo: Echo = print) -> None:
    """A* alone and `plan` (reachability, snapping) between random reachable cells, seed 0."""
    scene = load_scene("living_room")
    grid = build_occupancy(scene)
    reach = np.argwhere(reachable_mask(grid.cells, grid.to_cell(scene.robot_start[:2])))
    rng = np.random.default_rng(0)
    a_ms, plan_ms, red, lengths = [], [], [], []
    for _ in range(plans):
        s, g = (tuple(int(v) for v in reach[k]) for k in rng.choice(len(reach), 2, replace=False))
        t = time.perf_counter()
        path = a_star(grid.cells, s, g)
        a_ms.append(1000 * (time.perf_counter() - t))
        t = time.perf_counter()
        plan(grid, grid.to_world(s), grid.to_world(g))  # with reachability + snapping
        plan_ms.append(1000 * (time.perf_counter() - t))
        red.append(reduction(path, shorten_path(path, grid.cells)))
        lengths.append(len(path))
    echo(f"living room grid {grid.shape[0]}x{grid.shape[1]} cells at {grid.resolution} m, "
         f"free {100 * grid.free_ratio:.1f} %")
    echo(f"A* (a_star only)      median {statistics.median(a_ms):.1f} ms, p90 {np.percentile(a_ms, 90):.1f} ms "
         f"over {plans} random reachable pairs (median path {statistics.median(lengths):.0f} cells)")
    echo(f"plan (+reach, snap)   median {statistics.median(plan_ms):.1f} ms")
    echo(f"waypoint reduction    mean {100 * statistics.mean(red):.1f} % (paper ~45 %)")


def navigate_objects(scenes: tuple[str, ...], echo: Echo = print) -> None:
    """The conventional navigate from each scene's robot start to each of its objects."""
    from llmnav_local.sim.navigate import Navigator

    total = ok = 0
    for name in scenes:
        sc = load_scene(name)
        with Navigator(sc) as nav:
            res = [nav.go(Target(obj=o), start=(*sc.robot_start[:2], 0.0)) for o in sc.objects]
        s = sum(r.success for r in res)
        total += len(res)
        ok += s
        fails = [r.target for r in res if not r.success]
        drives = [r.drive for r in res if r.drive]
        tl = statistics.mean(d.distance_m for d in drives) if drives else float("nan")
        echo(f"navigate {name:<12} SR {s}/{len(res)}  mean TL {tl:.2f} m "
             f"collisions {sum(d.collisions for d in drives)}" + (f"  failed: {fails}" if fails else ""))
    echo(f"navigate all objects  SR {ok}/{total} = {100 * ok / total:.1f} %")
