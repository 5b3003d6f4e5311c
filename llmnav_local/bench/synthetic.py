"""Synthetic rooms of many objects, for measuring how the goal decision scales: the shipped
scenes' objects copied and spread over a grid, the copies named "lamp 2", "lamp 3", ... (their
aliases numbered the same way, their uses kept), so every word still names one object.

    many_objects(30).objects[:3] -> sofa, tv stand, coffee table (the living room's own)
"""
from __future__ import annotations

import math
from dataclasses import replace

from llmnav_local.robotics.scene import Scene, SceneObject, load_scene, normalize_word, scene_files

CELL_M = 2.0  # [m] one object per cell of this side: furniture up to ~1.9 m long fits
SOURCE_SCENES = ("living_room", "kitchen", "bedroom", "bathroom", "office", "dining_room", "garage",
                 "hallway", "home_gym", "kids_room")


def source_objects() -> list[SceneObject]:
    """Every object of the shipped scenes, the first of each name (scene order, then file order)."""
    names = [s for s in SOURCE_SCENES if s in scene_files()]
    seen, out = set(), []
    for name in names:
        for obj in load_scene(name).objects:
            if obj.name not in seen and not set(map(normalize_word, obj.words)) & seen:
                seen.update(map(normalize_word, obj.words))
                out.append(obj)
    return out


def many_objects(n: int, first: str = "living_room") -> Scene:
    """A square room of `n` objects: the scene `first`'s objects, then the other scenes' in turn,
    then numbered copies of all of them, each centred in its own CELL_M cell."""
    if n < 1:
        raise ValueError(f"a room needs at least one object, got {n}")
    pool = source_objects()
    head = [o for o in pool if o.name in {p.name for p in load_scene(first).objects}]
    pool = head + [o for o in pool if o not in head]
    side = math.ceil(math.sqrt(n + 1))  # one free cell more, for the robot's start
    width = side * CELL_M
    objects, lookup = [], {}
    for k in range(n):
        base, copy = pool[k % len(pool)], k // len(pool) + 1
        cell = k + 1  # cell 0 is the robot's
        cx, cy = (cell % side + 0.5) * CELL_M - width / 2, (cell // side + 0.5) * CELL_M - width / 2
        tag = "" if copy == 1 else f" {copy}"
        size = (min(base.size[0], CELL_M - 0.6), min(base.size[1], CELL_M - 0.6), base.size[2])
        if base.shape == "cylinder":
            size = (min(size[:2]), min(size[:2]), size[2])
        obj = replace(base, name=base.name + tag, aliases=tuple(a + tag for a in base.aliases), centre=(cx, cy),
                      size=size, yaw_deg=0.0)
        objects.append(obj)
        for word in obj.words:
            lookup[normalize_word(word)] = (obj,)
    start = (0.5 * CELL_M - width / 2, 0.5 * CELL_M - width / 2, 0.0)
    return Scene(name=f"many_{n}", title=f"Room of {n} objects", width=width, depth=width, objects=tuple(objects),
                 robot_start=start, source=f"<synthetic: {n} objects>", _lookup=lookup)
