"""Two planners, one interface: `paper` (the paper's pipeline) and `robust` (cost-aware).

* `paper`: the binary inflated grid, 8-direction A* (`astar.plan`), the 5-step look-ahead
  shortening (`shortcut.shorten_path`) and the paper's PID. Kept unchanged, to reproduce Table 1.
* `robust`: Nav2's inflation cost on the same grid (`costgrid`), A* on cost, an any-angle
  shortening that keeps only shortcuts staying out of high-cost cells and no worse on the
  search's objective; its drive (sim.drives.robust) checks progress, replans and runs bounded recoveries.

`plan_and_shorten(grid, start, goal..., planner=...)` -> (Plan, shortened cells) is what
`navigate`, the bench and the agent's plan_global_path call.
"""
from __future__ import annotations

from llmnav_local.errors import UserError
from llmnav_local.robotics.astar import Plan, plan
from llmnav_local.robotics.costgrid import DEFAULT_SETTINGS, CostGrid, PlannerSettings, plan_on_cost, shorten_on_cost
from llmnav_local.robotics.grid import OccupancyGrid
from llmnav_local.robotics.shortcut import shorten_path

DEFAULT_PLANNER = "robust"


def cost_grid_of(grid: OccupancyGrid, settings: PlannerSettings | None = None) -> CostGrid:
    """The cost grid over `grid`'s lethal cells with `settings`, built once per grid object and settings."""
    settings = settings or DEFAULT_SETTINGS
    cache = grid.__dict__.setdefault("_cost_grids", {})
    cg = cache.get(settings)
    if cg is None:
        cg = cache[settings] = CostGrid.from_grid(grid, settings=settings)
    return cg


class PaperPlanner:
    """The paper's: binary inflated grid, 8-direction A*, 5-step look-ahead shortening."""

    name = "paper"

    def __init__(self, settings: PlannerSettings | None = None):
        pass  # nothing to set

    def plan(self, grid: OccupancyGrid, start_xy, goal_xy=None, goal_distance=None) -> Plan:
        return plan(grid, start_xy, goal_xy, goal_distance)

    def shorten(self, cells, grid: OccupancyGrid) -> list[tuple[int, int]]:
        return shorten_path(cells, grid.cells)


class CostPlanner:
    """The robust planner's: A* on Nav2's inflation cost, any-angle shortening (its settings)."""

    name = "robust"

    def __init__(self, settings: PlannerSettings | None = None):
        self.settings = settings or DEFAULT_SETTINGS

    def plan(self, grid: OccupancyGrid, start_xy, goal_xy=None, goal_distance=None) -> Plan:
        return plan_on_cost(cost_grid_of(grid, self.settings), start_xy, goal_xy, goal_distance)

    def shorten(self, cells, grid: OccupancyGrid) -> list[tuple[int, int]]:
        return shorten_on_cost(cells, cost_grid_of(grid, self.settings))


PLANNERS: dict[str, type] = {"paper": PaperPlanner, "robust": CostPlanner}


def check_planner(name: str | None) -> str:
    name = (name or DEFAULT_PLANNER).strip().lower()
    if name not in PLANNERS:
        raise UserError(f"unknown planner '{name}'; available: {', '.join(PLANNERS)}")
    return name


def planner_named(name: str | None, settings: PlannerSettings | None = None):
    """The planner called `name` (PaperPlanner, CostPlanner) with `settings`."""
    return PLANNERS[check_planner(name)](settings)


def plan_and_shorten(grid: OccupancyGrid, start_xy, goal_xy=None, goal_distance=None,
                     planner: str = DEFAULT_PLANNER, settings: PlannerSettings | None = None
                     ) -> tuple[Plan, list[tuple[int, int]]]:
    pl = planner_named(planner, settings)
    p = pl.plan(grid, start_xy, goal_xy, goal_distance)
    return p, (pl.shorten(p.cells, grid) if p.ok else [])
