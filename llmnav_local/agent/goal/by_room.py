"""The first goal of an instruction in a home, decided by its rooms (`agent.rooms` reads them)."""
from __future__ import annotations

import time

from llmnav_local.agent.grammar import POINT_WORD
from llmnav_local.agent.grounding import Decision
from llmnav_local.agent.rooms import nearest_first, room_said, same_named, shared_words_said
from llmnav_local.llm.base import Completion


def room_decision(session, lang, reading, t0: float):
    """The first goal of an instruction in a home, by its rooms: the object a shared word means
    with a here cue, every object it may mean (offered, nearest first) when nothing picks one, or
    a room said with no object (its free point). None: not a home, or nothing of this is said."""
    home, view = session.home, session.scene
    if not getattr(home, "rooms", ()) or reading.point is not None or reading.relations or len(reading.parts) > 1:
        return None  # a point, a relation or a sequence: its parts are grounded by the view's words
    # a decision made without a simulator (`bench decide`) stands where the scene starts the robot
    x0, y0 = ((p := session.world.get_husky_position()).x, p.y) if session.world is not None else home.robot_start[:2]
    here = home.room_at(x0, y0)
    spans = lang.cue_spans("here", reading.said)
    said = reading.said  # without its here cues: "in this room" names no room
    for a, b in spans:
        said = said[:a] + " " * (b - a) + said[b:]
    names = same_named(said, home, here.name if here else None, bool(spans))

    def done(stated: str, **kw) -> Decision:
        return Decision(stated, Completion(text=stated, seconds=time.perf_counter() - t0), **kw)

    if names is not None:
        names = nearest_first(names, view, (x0, y0))
        trace = {"same_name": shared_words_said(said, home)[0], "nearest_first": names}
        return done(names[0], offered=names if len(names) > 1 else None, trace=trace)
    room = room_said(said, home) if not reading.named else None
    if room is None:
        return None
    x, y = home.room_goal(room)
    session.room_goals[f"{x:.2f}, {y:.2f}"] = room
    return done(f"{POINT_WORD}{x:.2f}, {y:.2f}", trace={"room": room, "point": [round(x, 2), round(y, 2)]})
