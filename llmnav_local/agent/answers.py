"""A person's answer to "The sofa or the armchair?": a number, a name, "neither", or other words.

Other words are decided by the same calibrated decision as an instruction, among the offered
objects and "none" ("the comfy one" -> the armchair), so an answer never needs the scene's words.
"""
from __future__ import annotations

import re

from llmnav_local.agent.goal.reading import read
from llmnav_local.agent.goal_text import objects_named_in
from llmnav_local.agent.rooms import rooms_said

NEITHER = re.compile(r"^\s*(neither|none|nope|no|nothing|not here|none of (them|those|these)|neither of (them|those|these)"
                     r"|it'?s not here|it is not here|not there)\b", re.IGNORECASE)
MAX_ANSWER_CHARS = 300
STOP_WORDS = frozenset({"quit", "exit", "bye", "stop", "cancel", "never mind", "nevermind", "forget it"})


def read_answer(said: str, offered: list[str], scene, chooser, prompt: str = "", home=None) -> str | None:
    """The object meant (maybe one not offered, when the answer names it), "none" (neither, stop,
    or an answer that leaves it as unsure as before: nothing is driven), or None (no answer).
    In a home (`home`, the scene as loaded), a room said picks the offered object in it ("the
    one in the small bedroom")."""
    text = " ".join((said or "").split())[:MAX_ANSWER_CHARS]
    if not text:
        return None
    if text.rstrip(".!)").isdigit():
        i = int(text.rstrip(".!)"))
        return offered[i - 1] if 1 <= i <= len(offered) else None
    if NEITHER.match(text) or text.lower().strip("/!. ") in STOP_WORDS:
        return "none"
    named = objects_named_in(text, scene)
    if len(named) == 1 and not chooser.lang.has_negation(text):
        return next(iter(named))
    by_room = _by_room(text, offered, scene, home)
    if by_room is not None:
        return by_room
    objs = [o for o in offered if o != "none"]
    if not objs or not chooser.rank:
        return None
    reading = read(text, scene, chooser.lang)
    d = chooser.meaning.decide(prompt or text, reading, {o: o for o in objs}, 0.0)
    if d is None or d.absent or d.offered or not d.stated:  # still unsure: better not to drive
        return "none"
    return scene.find(d.stated).name


def _by_room(text: str, offered: list[str], scene, home) -> str | None:
    """The one offered object in the one room the answer names, in a home; None otherwise."""
    if home is None or not getattr(home, "rooms", ()):
        return None
    rooms = rooms_said(text, home)
    found = [o for o in offered if o != "none" and getattr(scene.find(o), "room", None) in rooms]
    return found[0] if len(found) == 1 else None
