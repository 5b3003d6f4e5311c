"""Goals decided without the model, from the words of the instruction and of the room, as a name
decides one: by use (the scene's own words for a need) and by kind (the lexicon); and the
`Decision` every goal decision returns. The goal chooser (`agent.goals`) tries these before it
asks the model for a meaning."""
from __future__ import annotations

import time
from dataclasses import dataclass

from llmnav_local.agent.goal_text import echo, objects_by_use
from llmnav_local.agent.grammar import GOAL_PREFIX
from llmnav_local.agent.kinds import KindGrounder
from llmnav_local.agent.language import Language
from llmnav_local.llm.base import Completion


@dataclass
class Decision:
    stated: str | None  # "fridge", "point 1.2, -0.5", "point left of the bed"; None: all goals reached
    completion: Completion
    prefix: str = GOAL_PREFIX  # the thinking text before the stated goal, in this turn
    later: str | None = None  # ... in the later turns toward the same goal (None: `prefix` again)
    absent: bool = False  # the instruction's object is not in the room: nothing to drive to
    candidates: list | None = None  # [(candidate, score), ...] best first, when the model ranked a meaning
    unsure: tuple[str, str] | None = None  # the two best were close: (first, second)
    interpretation: str | None = None  # the model's own words for the need, when the rule generates them
    use: str | None = None  # the scene's use of the goal that the instruction says in full (no model)
    kind_of: dict | None = None  # grounded by kind (no model): {"phrase", "word", "steps"} (agent.kinds)


def by_use(instruction: str, scene, lang: Language, names: dict[str, str], t0: float) -> Decision | None:
    """Grounding by use, as by name: an instruction that says in full, as whole words, one of
    the needs the scene lists for one object (its `uses`) and for no other, with no negation
    ("Take me where I can relax." -> the sofa, whose uses hold "relax"), goes to that object
    without the model. The scene's author said what the object is for; the model is not asked
    to overrule it. Needs said in other words, or uses of several objects ("sit": the sofa and
    the armchair), go to the meaning step. `names`: the candidates' objects -> the word to state.
    None: not decided here."""
    if lang.has_negation(instruction):
        return None
    used = objects_by_use(instruction, scene)
    if len(used) != 1 or next(iter(used)) not in names:
        return None
    (name, use), = used.items()
    lead = lang.lead("need", instruction=echo(instruction)) + use + "." + lang.lead("need_goal")
    return _grounded(names[name], lead, t0, use=use)


def by_kind(instruction: str, kinds: KindGrounder, lang: Language, names: dict[str, str], t0: float) -> Decision | None:
    """Grounding by kind, as by name: the thing the instruction refers to is, in the lexicon's
    most common sense, one object's word or a kind of it, and of no other object as near ("Go to
    the tallboy." -> the dresser: a tallboy is a chest of drawers). No model; off without a
    lexicon, the language file's determiners or its `kind` lead, and for a negation. None: not
    decided here (agent.kinds)."""
    if lang.has_negation(instruction) or not kinds.usable():
        return None
    found = kinds.nearest(instruction)
    if found is None or found[0] not in names:
        return None
    name, kind = found
    lead = lang.lead("kind", instruction=echo(instruction), phrase=kind.phrase, word=kind.word)
    return _grounded(names[name], lead + lang.lead("need_goal"), t0,
                     kind_of={"phrase": kind.phrase, "word": kind.word, "steps": kind.steps})


def _grounded(stated: str, lead: str, t0: float, **why) -> Decision:
    """A goal decided without the model: its lead, then the goal words in later turns."""
    return Decision(stated, Completion(text=stated, seconds=time.perf_counter() - t0), lead, later=GOAL_PREFIX, **why)
