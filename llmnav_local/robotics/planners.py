"""Two planners, one interface: `paper` (the paper's pipeline) and `robust` (cost-aware).

* `paper`: the binary inflated grid, 8-direction A* (`astar.plan`), the 5-step look-ahead
  shortening (`shortcut.shorten_path`) and the paper's PID. Kept unchanged, to reproduce Table 1.
* `robust`: Nav2's inflation cost on the same grid (`costgrid`), A* on cost, an any-angle
  shortening that keeps only shortcuts staying out of high-cost cells and no worse on the
  search's objective; its drive (sim.robust) checks progress, replans and runs bounded recoveries.

`plan_and_shorten(grid, start, goal..., planner=...)` -> (Plan, shortened cells) is what
`navigate`, the bench and the agent's plan_global_path call.
"""
from __future__ import annotations

from llmnav_local.errors import UserError
from llmnav_local.robotics.astar import Plan, plan
from llmnav_local.robotics.costgrid import CostGrid, plan_on_cost, shorten_on_cost
from llmnav_local.robotics.grid import OccupancyGrid
from llmnav_local.robotics.shortcut import shorten_path

PLANNERS = ("paper", "robust")
DEFAULT_PLANNER = "robust"


def check_planner(name: str | None) -> str:
    name = (name or DEFAULT_PLANNER).strip().lower()
    if name not in PLANNERS:
        raise UserError(f"unknown planner '{name}'; available: {', '.join(PLANNERS)}")
    return name


def cost_grid_of(grid: OccupancyGrid) -> CostGrid:
    """The cost grid over `grid`'s lethal cells, built once per grid object."""
    cg = grid.__dict__.get("_cost_grid")
    if cg is None:
        cg = CostGrid.from_grid(grid)
        grid.__dict__["_cost_grid"] = cg
    return cg


def plan_and_shorten(grid: OccupancyGrid, start_xy, goal_xy=None, goal_distance=None,
                     planner: str = DEFAULT_PLANNER) -> tuple[Plan, list[tuple[int, int]]]:
    if check_planner(planner) == "paper":
        p = plan(grid, start_xy, goal_xy, goal_distance)
        return p, (shorten_path(p.cells, grid.cells) if p.ok else [])
    cg = cost_grid_of(grid)
    p = plan_on_cost(cg, start_xy, goal_xy, goal_distance)
    return p, (shorten_on_cost(p.cells, cg) if p.ok else [])
