"""One piece of furniture of a scene: its words, its footprint on the floor and distances to it."""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class SceneObject:
    name: str
    aliases: tuple[str, ...]
    category: str
    shape: str
    centre: tuple[float, float]  # [m]
    size: tuple[float, float, float]  # [m] x, y, height (cylinder: diameter, diameter, height)
    yaw_deg: float = 0.0
    colour: tuple[float, float, float] = (0.6, 0.6, 0.6)
    uses: tuple[str, ...] = ()
    room: str | None = None  # the room it stands in (a home's scenes); None in a single-room scene

    @property
    def words(self) -> tuple[str, ...]:
        """Every word a person may use for this object: its name first, then its aliases."""
        return (self.name, *self.aliases)

    def footprint(self) -> list[tuple[float, float]]:
        """Footprint polygon, counter-clockwise (a cylinder as a 24-gon)."""
        cx, cy = self.centre
        if self.shape == "cylinder":
            r = self.size[0] / 2
            return [(cx + r * math.cos(2 * math.pi * k / 24), cy + r * math.sin(2 * math.pi * k / 24))
                    for k in range(24)]
        hx, hy = self.size[0] / 2, self.size[1] / 2
        c, s = math.cos(math.radians(self.yaw_deg)), math.sin(math.radians(self.yaw_deg))
        return [(cx + c * px - s * py, cy + s * px + c * py)
                for px, py in ((-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy))]

    def distance_array(self, X, Y):
        """Vectorised `distance_to` over numpy arrays of x and y [m]."""
        import numpy as np

        cx, cy = self.centre
        if self.shape == "cylinder":
            return np.maximum(0.0, np.hypot(X - cx, Y - cy) - self.size[0] / 2)
        c, s = math.cos(math.radians(self.yaw_deg)), math.sin(math.radians(self.yaw_deg))
        lx, ly = c * (X - cx) + s * (Y - cy), -s * (X - cx) + c * (Y - cy)
        return np.hypot(np.maximum(np.abs(lx) - self.size[0] / 2, 0.0),
                        np.maximum(np.abs(ly) - self.size[1] / 2, 0.0))

    def contains(self, x: float, y: float, margin: float = 0.0) -> bool:
        """True when (x, y) lies inside the footprint grown by `margin` [m]."""
        return self.distance_to(x, y) <= margin

    def distance_to(self, x: float, y: float) -> float:
        """Distance [m] from (x, y) to the footprint (0 inside)."""
        cx, cy = self.centre
        if self.shape == "cylinder":
            return max(0.0, math.hypot(x - cx, y - cy) - self.size[0] / 2)
        c, s = math.cos(math.radians(self.yaw_deg)), math.sin(math.radians(self.yaw_deg))
        lx, ly = c * (x - cx) + s * (y - cy), -s * (x - cx) + c * (y - cy)
        dx, dy = max(abs(lx) - self.size[0] / 2, 0.0), max(abs(ly) - self.size[1] / 2, 0.0)
        return math.hypot(dx, dy)


ARTICLES = ("the ", "a ", "an ")


def strip_article(words: str) -> str:
    """`The couch ` -> "couch": lower case, one leading article dropped (goal texts, relations)."""
    words = words.strip().lower()
    for article in ARTICLES:
        if words.startswith(article):
            return words[len(article):].strip()
    return words


def normalize_word(word: str) -> str:
    return " ".join(word.replace("_", " ").replace("-", " ").lower().split())
