"""Goals in words or numbers: `the couch` or `1.2, -0.5` -> a scene object or a point in the room."""
from __future__ import annotations

import math
from dataclasses import dataclass

from llmnav_local.errors import UserError
from llmnav_local.robotics.scene import Scene, SceneObject, strip_article

SUCCESS_MARGIN_M = 0.5


@dataclass
class Target:
    """Where to go: an object of the scene or a point [m]."""

    obj: SceneObject | None = None
    xy: tuple[float, float] | None = None

    @property
    def label(self) -> str:
        return self.obj.name if self.obj else f"({self.xy[0]:.2f}, {self.xy[1]:.2f})"


def split_goal(text: str) -> tuple[str | None, tuple[float, float] | None]:
    """`the couch` -> ("couch", None); `1.2, -0.5` or `(1.2, -0.5)` -> (None, (1.2, -0.5))."""
    parts = text.replace("(", "").replace(")", "").replace(" ", "").split(",")
    if len(parts) == 2:
        try:
            return None, (float(parts[0]), float(parts[1]))
        except ValueError:
            pass
    return strip_article(text), None


def parse_target(scene: Scene, text: str) -> Target:
    """`fridge`, `the couch` or `1.2,-0.5` -> Target; unknown names and off-map points raise."""
    word, xy = split_goal(text)
    if xy is not None:
        check_in_room(scene, *xy)
        return Target(xy=xy)
    return Target(obj=scene.object(word))


def check_in_room(scene: Scene, x: float, y: float, what: str = "goal") -> None:
    xmin, ymin, xmax, ymax = scene.bounds
    if not (math.isfinite(x) and math.isfinite(y) and xmin <= x <= xmax and ymin <= y <= ymax):
        raise UserError(f"{what} ({x}, {y}) is off the map: the {scene.title.lower()} spans "
                        f"x in [{xmin}, {xmax}], y in [{ymin}, {ymax}] m")
