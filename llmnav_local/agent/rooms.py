"""A home's rooms in what a person says: "go to the kitchen", "the lamp in the bedroom", "the
bedroom lamp", "the lamp here", and "the lamp" when two rooms have one.

The agent sees a home through `agent_view`: every object under a name that means it alone (the
scene's `label`: "bedroom lamp" where the living room has a lamp too, "fridge" where it is the
only one) and with words that name it alone ("lamp in the bedroom"). So the goal decision, the
grammar and the tools keep their one rule, one word for one object. The words a person uses that
several objects share ("the lamp") are read here, against the home itself:
- said with a room ("in the bedroom", "bedroom lamp"): the view's own words name that one;
- said with a here cue of the language file ("the lamp here"): the one in the robot's room;
- said alone: every object it may mean is offered, nearest first (the calibrated decision's
  set, so `chat` asks and `run` says it is unsure; a best guess takes the nearest).
A room said with no object ("go to the kitchen") is a point goal: the room's free point.
Single rooms are not touched: `agent_view` of a scene without rooms is the scene.
"""
from __future__ import annotations

import math
import re
from dataclasses import replace

from llmnav_local.robotics.scene import normalize_word


def agent_view(scene):
    """The scene as the agent reads it: in a home, each object named by its label, with every word
    room-qualified where another object shares it. A scene without rooms is returned as is."""
    if not getattr(scene, "rooms", ()):
        return scene
    renamed = []
    for obj in scene.objects:
        label = scene.label(obj)
        words = []
        for w in obj.words:
            own = len(scene.matches(w)) == 1
            words += [w] if own else []
            words += [f"{obj.room} {w}", f"{w} in the {obj.room}", f"{w} in {obj.room}"]
        aliases = tuple(dict.fromkeys(normalize_word(w) for w in words if normalize_word(w) != label))
        renamed.append(replace(obj, name=label, aliases=aliases))
    lookup = {}
    for r in renamed:
        for w in r.words:
            lookup.setdefault(normalize_word(w), (r,))
    return replace(scene, objects=tuple(renamed), _lookup=lookup)


def _plain(text: str) -> str:
    return " " + normalize_word(re.sub(r"[^\w\s-]", " ", text)) + " "


def rooms_said(text: str, home) -> list[str]:
    """The rooms a text names: those whose whole name it says where no object word says it
    ("kitchen island" names the island, not the kitchen), else those whose name holds a phrase it
    says ("the bedroom": the main and the small bedroom). Longest names first."""
    plain = _plain(text)
    words = {normalize_word(w) for o in home.objects for w in o.words}

    def said(phrase: str) -> bool:
        return any(not any(w != phrase and phrase in w and any(s <= start <= start + len(phrase) <= s + len(w)
                                                               for s in _starts(plain, w)) for w in words)
                   for start in _starts(plain, phrase))

    names = sorted((r.name for r in home.rooms), key=len, reverse=True)
    whole = [n for n in names if said(n)]
    if whole:
        return whole[:1]
    parts = {" ".join(n.split()[i:j]) for n in names for i in range(len(n.split())) for j in range(i + 1, len(n.split()) + 1)}
    heard = [p for p in sorted(parts, key=len, reverse=True) if len(p) > 2 and said(p)]
    return [n for n in names if heard and f" {heard[0]} " in f" {n} "]


def room_said(text: str, home) -> str | None:
    """The one room a text names in full, or the first of those its words point at."""
    rooms = rooms_said(text, home)
    return rooms[0] if rooms else None


def _starts(plain: str, phrase: str) -> list[int]:
    """Where `plain` (spaced, as `_plain` makes it) says `phrase` as whole words."""
    out, at = [], plain.find(f" {phrase} ")
    while at >= 0:
        out.append(at + 1)
        at = plain.find(f" {phrase} ", at + 1)
    return out


def shared_words_said(text: str, home) -> list[str]:
    """The words of the home's objects that the text says as whole words and that several
    objects share ("lamp" with a lamp in two rooms), longest first, none inside a longer one said."""
    plain = _plain(text)
    words = {normalize_word(w) for o in home.objects for w in o.words}
    said = sorted(w for w in words if len(home.matches(w)) > 1 and f" {w} " in plain)
    # a shared word said only inside a longer object word ("lamp" in "desk lamp") is that word's
    return sorted((w for w in said if any(not any(s <= at and at + len(w) <= s + len(longer)
                                                   for longer in words if longer != w and f" {w} " in f" {longer} "
                                                   for s in _starts(plain, longer))
                                          for at in _starts(plain, w))), key=len, reverse=True)


def same_named(text: str, home, here_room: str | None, says_here: bool) -> list[str] | None:
    """The view's names of the objects a shared word of `text` may mean, when nothing else in the
    text picks one: None when no shared word is said. A room said keeps that room's; a here cue,
    the robot's room's."""
    words = shared_words_said(text, home)
    if not words:
        return None
    objs = list(home.matches(words[0]))
    rooms = rooms_said(text, home)
    if rooms:  # "the lamp in the main bedroom", "the small bedroom's lamp"; with two bedrooms, theirs
        objs = [o for o in objs if o.room in rooms] or objs
    if says_here and here_room is not None:
        objs = [o for o in objs if o.room == here_room] or objs
    return [home.label(o) for o in objs]  # the view names each object by its label


def nearest_first(names: list[str], view, xy: tuple[float, float]) -> list[str]:
    """`names` (the view's) ordered by the distance from `xy` [m] to each object's footprint."""
    return sorted(names, key=lambda n: view.find(n).distance_to(*xy) if view.find(n) else math.inf)
