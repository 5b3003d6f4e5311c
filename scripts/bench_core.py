"""Core numbers: A* plan time on the living-room grid, waypoint reduction, navigate SR over objects.

    .venv/bin/python scripts/bench_core.py [--plans 200]
"""
from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from llmnav_local.robotics.astar import a_star, plan, reachable_mask
from llmnav_local.robotics.grid import build_occupancy
from llmnav_local.robotics.goals import Target
from llmnav_local.sim.navigate import Navigator
from llmnav_local.robotics.scene import load_scene
from llmnav_local.robotics.shortcut import reduction, shorten_path


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--plans", type=int, default=200)
    args = ap.parse_args()
    scene = load_scene("living_room")
    grid = build_occupancy(scene)
    reach = np.argwhere(reachable_mask(grid.cells, grid.to_cell(scene.robot_start[:2])))
    rng = np.random.default_rng(0)
    a_ms, plan_ms, red, lengths = [], [], [], []
    for _ in range(args.plans):
        s, g = (tuple(int(v) for v in reach[k]) for k in rng.choice(len(reach), 2, replace=False))
        t = time.perf_counter()
        path = a_star(grid.cells, s, g)
        a_ms.append(1000 * (time.perf_counter() - t))
        t = time.perf_counter()
        plan(grid, grid.to_world(s), grid.to_world(g))  # with reachability + snapping
        plan_ms.append(1000 * (time.perf_counter() - t))
        red.append(reduction(path, shorten_path(path, grid.cells)))
        lengths.append(len(path))
    print(f"living room grid {grid.shape[0]}x{grid.shape[1]} cells at {grid.resolution} m, "
          f"free {100 * grid.free_ratio:.1f} %")
    print(f"A* (a_star only)      median {statistics.median(a_ms):.1f} ms, p90 {np.percentile(a_ms, 90):.1f} ms "
          f"over {args.plans} random reachable pairs (median path {statistics.median(lengths):.0f} cells)")
    print(f"plan (+reach, snap)   median {statistics.median(plan_ms):.1f} ms")
    print(f"waypoint reduction    mean {100 * statistics.mean(red):.1f} % (paper ~45 %)")
    total = ok = 0
    for name in ("living_room", "kitchen", "bedroom"):
        sc = load_scene(name)
        with Navigator(sc) as nav:
            res = [nav.go(Target(obj=o), start=(*sc.robot_start[:2], 0.0)) for o in sc.objects]
        s = sum(r.success for r in res)
        total += len(res)
        ok += s
        fails = [r.target for r in res if not r.success]
        print(f"navigate {name:<12} SR {s}/{len(res)}  mean TL {statistics.mean(r.drive.distance_m for r in res if r.drive):.2f} m "
              f"collisions {sum(r.drive.collisions for r in res if r.drive)}" + (f"  failed: {fails}" if fails else ""))
    print(f"navigate all objects  SR {ok}/{total} = {100 * ok / total:.1f} %")


if __name__ == "__main__":
    main()
