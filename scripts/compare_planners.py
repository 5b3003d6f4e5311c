"""Drive one trial with both planners and draw both trajectories in one picture.

    .venv/bin/python scripts/compare_planners.py living_room -4.225 -3.425 -0.4595 0.35 2.46 \
        --zoom -5 -1.5 -4 -0.5 --out results/planners/compare_living_room.png

START is x y yaw[rad] (a bench trial's `start`), then the goal x y.
"""
from __future__ import annotations

import argparse
import json

from llmnav_local.robotics.goals import Target
from llmnav_local.robotics.planners import cost_grid_of
from llmnav_local.robotics.scene import load_scene
from llmnav_local.sim.navigate import Navigator
from llmnav_local.viz.plot import plot_compare


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("scene")
    ap.add_argument("x", type=float)
    ap.add_argument("y", type=float)
    ap.add_argument("yaw", type=float)
    ap.add_argument("gx", type=float)
    ap.add_argument("gy", type=float)
    ap.add_argument("--zoom", type=float, nargs=4, default=None)
    ap.add_argument("--out", default="runs/compare_planners.png")
    a = ap.parse_args()
    scene = load_scene(a.scene)
    results = {}
    for planner in ("paper", "robust"):
        with Navigator(scene, planner=planner) as nav:
            res = nav.go(Target(xy=(a.gx, a.gy)), start=(a.x, a.y, a.yaw))
            results[planner] = res
            grid = nav.grid
            s = res.summary()
            print(planner, json.dumps({k: s[k] for k in ("success", "final_dist_m", "trajectory_m", "collisions",
                                                         "drive", "replans")}),
                  [e["kind"] for e in s["recoveries"]])
    title = (f"{scene.title}: start ({a.x:.2f}, {a.y:.2f}, {a.yaw:.2f} rad) to ({a.gx:.2f}, {a.gy:.2f}); "
             "orange: the robust planner's inflation cost")
    print(plot_compare(a.out, scene, grid, results, title, a.zoom, cost_grid_of(grid).cost))


if __name__ == "__main__":
    main()
