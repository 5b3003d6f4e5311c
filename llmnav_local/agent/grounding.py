"""The `Decision` every goal decision returns: what is stated, what it cost, and why."""
from __future__ import annotations

from dataclasses import dataclass

from llmnav_local.agent.grammar import GOAL_PREFIX
from llmnav_local.llm.base import Completion


@dataclass
class Decision:
    stated: str | None  # "fridge", "point 1.2, -0.5", "point left of the bed"; None: all goals reached
    completion: Completion
    prefix: str = GOAL_PREFIX  # the thinking text before the stated goal, in this turn
    later: str | None = None  # ... in the later turns toward the same goal (None: `prefix` again)
    absent: bool = False  # the instruction's object is not in the room: nothing to drive to
    candidates: list | None = None  # [(candidate, probability), ...] best first, when the model ranked a meaning
    unsure: tuple[str, str] | None = None  # the two likeliest of the set, when it holds several objects
    interpretation: str | None = None  # the model's own words for the need, when the rule generates them
    use: str | None = None  # the scene's use of the goal that the instruction says in full (evidence)
    kind_of: str | None = None  # the lexicon's kind that points at the goal (evidence)
    # the conformal set when it holds more than one candidate: objects likeliest first, "none" last
    offered: list[str] | None = None
    trace: dict | None = None  # each grounder's proposals, each term's scores, probabilities, the set
    plan: list[str] | None = None  # the later goals, in order, when the instruction's parts said them
    part: int = 0  # which goal `offered` is about: 0 the stated one, k the plan's k-th

    def __post_init__(self):
        if self.offered and self.unsure is None:
            objs = [o for o in self.offered if o != "none"]
            if len(objs) >= 2:
                self.unsure = (objs[0], objs[1])
            elif len(objs) == 1:
                self.unsure = (objs[0], "none")
