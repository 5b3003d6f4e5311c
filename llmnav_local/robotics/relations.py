"""Places named by their relation to objects: "between the sofa and the tv", "left of the bed".

The language model chooses the relation and the objects; this module computes the point.
Sides are as seen from the robot (the viewer): "left of the bed" is on the bed's left when the
robot looks at the bed from where it stands.

    >>> from llmnav_local.robotics.scene import SceneObject, strip_article
    >>> bed = SceneObject("bed", (), "furniture", "box", (2.0, 0.0), (2.0, 1.0, 0.5))
    >>> relation_point("in front of", bed, viewer_xy=(0.0, 0.0))
    (0.6, 0.0)
"""
from __future__ import annotations

import math

from llmnav_local.robotics.scene import SceneObject, strip_article

CLEARANCE_M = 0.4  # a place beside an object stands this far off its footprint [m]
ONE_OBJECT = ("left of", "right of", "in front of", "behind", "next to")
TWO_OBJECTS = ("between",)
RELATIONS = TWO_OBJECTS + ONE_OBJECT


def half_extent(obj: SceneObject, ux: float, uy: float) -> float:
    """How far the footprint reaches from its centre along the unit direction (ux, uy) [m]."""
    if obj.shape == "cylinder":
        return obj.size[0] / 2
    c, s = math.cos(math.radians(obj.yaw_deg)), math.sin(math.radians(obj.yaw_deg))
    along_x, along_y = abs(c * ux + s * uy), abs(-s * ux + c * uy)
    return along_x * obj.size[0] / 2 + along_y * obj.size[1] / 2


def relation_point(relation: str, a: SceneObject, b: SceneObject | None = None, *,
                   viewer_xy: tuple[float, float]) -> tuple[float, float]:
    """The point a relation names; `b` only for "between" (the midpoint of the two centres)."""
    if relation == "between":
        if b is None:
            raise ValueError("'between' needs two objects")
        return ((a.centre[0] + b.centre[0]) / 2, (a.centre[1] + b.centre[1]) / 2)
    if relation not in ONE_OBJECT:
        raise ValueError(f"unknown relation {relation!r}; relations: {', '.join(RELATIONS)}")
    dx, dy = a.centre[0] - viewer_xy[0], a.centre[1] - viewer_xy[1]
    norm = math.hypot(dx, dy)
    ux, uy = (dx / norm, dy / norm) if norm > 1e-9 else (1.0, 0.0)  # viewer -> object
    direction = {"in front of": (-ux, -uy), "next to": (-ux, -uy), "behind": (ux, uy),
                 "left of": (-uy, ux), "right of": (uy, -ux)}[relation]
    reach = half_extent(a, *direction) + CLEARANCE_M
    return (round(a.centre[0] + direction[0] * reach, 3), round(a.centre[1] + direction[1] * reach, 3))


def _strip_article(words: str) -> str:
    return strip_article(words)


def split_relation(text: str) -> tuple[str, str, str | None] | None:
    """`between the sofa and the tv` -> ("between", "sofa", "tv"); `left of the bed` ->
    ("left of", "bed", None); anything else -> None."""
    words = " ".join(text.strip().lower().rstrip(".").split())
    for lead in ("the space ", "space ", "the place ", "place ", "the point "):
        if words.startswith(lead):
            words = words[len(lead):]
    if words.startswith("between ") and " and " in words:
        first, second = words[len("between "):].split(" and ", 1)
        return "between", _strip_article(first), _strip_article(second)
    for relation in ONE_OBJECT:
        if words.startswith(relation + " "):
            return relation, _strip_article(words[len(relation):]), None
    return None
