"""The shortlist: in a room of many objects, the few the meaning terms score, so that the
decision's cost grows with the shortlist, not the room (and its prompts and options fit every
model's context). A room of up to SHORTLIST_ABOVE objects is not shortlisted: every object is a
candidate, as the calibration was fitted.

Steps run in `STEPS` order over the objects not picked yet; each returns objects, best first:

    proposed  every object a grounder proposes (by use, by kind): always kept, past the size too
    lexical   objects sharing a content word with what is said (name or alias first, then a use or
              the category), by how many they share
    kinds     one object of each kind not yet on the list (numbered copies are one kind), in
              scene order, to fill it, so that "none of them" is weighed against the room's range

A step is `fn(reading, ctx, pool, proposals) -> [object name, ...]`; a room filter (the room the
instruction names or the robot is in) can be one more step ahead of `lexical`.
"""
from __future__ import annotations

import re
from typing import Callable

SHORTLIST_ABOVE = 12  # objects: a larger room is shortlisted
SHORTLIST_SIZE = 12  # candidates kept (more when the grounders propose more)
# words that say nothing of an object (English: the shipped language)
STOP_WORDS = frozenset(
    "the a an and or of to in on at for from with by me my i im i'm you your we our it its is are be "
    "can could would will want need like take bring go get find show put please some something somewhere "
    "where there here that this these those what which who one thing place spot want just over up down "
    "into out off near next let lets let's am was do does".split())
_WORD = re.compile(r"[a-z][a-z']+")
_COPY = re.compile(r" \d+$")


def stem(word: str) -> str:
    """A crude English stem, enough to match "plants" to "plant" and "cooking" to "cook"."""
    for suffix in ("ing", "es", "ed", "s"):
        if len(word) > len(suffix) + 3 and word.endswith(suffix):
            return word[: -len(suffix)]
    return word


def content_words(text: str) -> set[str]:
    return {stem(w) for w in _WORD.findall(text.lower()) if w not in STOP_WORDS and len(w) > 2}


def kind_of(name: str) -> str:
    """The kind a numbered copy shares with its first ("lamp 3" -> "lamp")."""
    return _COPY.sub("", name)


def proposed(reading, ctx, pool: list[str], proposals: dict) -> list[str]:
    found = set().union(*(set(p) for p in proposals.values())) if proposals else set()
    return [o for o in pool if o in found]


def lexical(reading, ctx, pool: list[str], proposals: dict) -> list[str]:
    said = content_words(reading.said)
    if not said:
        return []
    scored = []
    for k, name in enumerate(pool):
        obj = ctx.scene.find(name)
        named = set().union(*(content_words(w) for w in obj.words))
        other = set().union(content_words(obj.category), *(content_words(u) for u in obj.uses))
        score = 2 * len(said & named) + len(said & (other - named))
        if score:
            scored.append((-score, k, name))
    return [name for _, _, name in sorted(scored)]


def kinds(reading, ctx, pool: list[str], proposals: dict) -> list[str]:
    seen, out = set(), []
    for name in pool:
        if kind_of(name) not in seen:
            seen.add(kind_of(name))
            out.append(name)
    return out


STEPS: dict[str, Callable] = {"proposed": proposed, "lexical": lexical, "kinds": kinds}
UNBOUNDED = ("proposed",)  # steps whose every pick is kept, past the size


def shortlist(reading, ctx, objects: list[str], proposals: dict, size: int = SHORTLIST_SIZE,
              steps: tuple[str, ...] = tuple(STEPS)) -> tuple[list[str], dict[str, list[str]]]:
    """The objects to score, in the room's order, and what each step added; every object when the
    room has at most SHORTLIST_ABOVE (then no step runs)."""
    if len(objects) <= SHORTLIST_ABOVE:
        return list(objects), {}
    kept: list[str] = []
    by: dict[str, list[str]] = {}
    for name in steps:
        pool = [o for o in objects if o not in kept]
        room = len(pool) if name in UNBOUNDED else max(0, size - len(kept))
        picked = STEPS[name](reading, ctx, pool, proposals)[:room]
        by[name] = picked
        kept.extend(picked)
    order = {o: k for k, o in enumerate(objects)}
    return sorted(kept, key=order.__getitem__), by
