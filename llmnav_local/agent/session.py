"""The live state the tools act on: one scene, one world (the simulator or a fake), the maps and
paths created so far, and every drive and goal (for the benchmark's SU)."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from llmnav_local.errors import ToolError
from llmnav_local.robotics.astar import Plan
from llmnav_local.robotics.control import ControllerParams
from llmnav_local.robotics.grid import OccupancyGrid
from llmnav_local.robotics.scene import Scene, SceneObject


@dataclass
class PathRecord:
    plan: Plan
    waypoints: list[tuple[float, float]]  # shortened, world [m]
    map_id: str
    goal_label: str
    goal_object: str | None
    driven: bool = False


@dataclass
class Session:
    scene: Scene
    world: Any  # anything with get_husky_position() and drive(): sim.World, or a test's fake
    out_dir: Path | None = None
    maps: dict[str, OccupancyGrid] = field(default_factory=dict)
    paths: dict[str, PathRecord] = field(default_factory=dict)
    drives: list[dict] = field(default_factory=list)  # every motion_control result
    goals: list[dict] = field(default_factory=list)  # every goal the agent planned to (for SU)
    done: bool = False
    result: str = ""
    params: ControllerParams = field(default_factory=ControllerParams)
    on_drive: Callable[["Session", PathRecord, Any], None] | None = None  # e.g. write a PNG

    def resolve_object(self, word: str) -> SceneObject:
        obj = self.scene.find(word)
        if obj is None:
            raise ToolError(f"'{word}' is not an object of this scene. Objects: "
                            + ", ".join(o.name for o in self.scene.objects))
        return obj

    def ids(self, kind: str, *, guard: bool = False) -> list[str]:
        """Ids of a kind that a call may name now; with the guard, a driven path is not offered again."""
        if kind == "map_id":
            return list(self.maps)
        if kind == "path_id":
            return [k for k, r in self.paths.items() if not r.driven] if guard else list(self.paths)
        raise ValueError(f"no ids of kind {kind!r}")
