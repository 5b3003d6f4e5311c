"""Grounders: steps that read an instruction against the room without a model and propose the
objects it may mean, with their evidence. They run in the order `ORDER` states; none decides
alone: a proposal adds the calibration's bonus for that grounder to the objects' scores, which
the model's terms can overrule (their measured precision on dev is below the 0.99 that deciding
alone needs; docs/results.md). Grounding by name, which does decide alone, is the goal chooser's
candidate filter (agent.goals).

A grounder is `fn(reading, ctx) -> {object name: why}`; register one in `GROUNDERS` and name it
in `ORDER` (and give it a bonus in the calibration's `evidence`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from llmnav_local.agent.goal.reading import Reading
from llmnav_local.agent.goal_text import objects_by_use
from llmnav_local.agent.kinds import KindGrounder


@dataclass
class Context:
    scene: object
    lang: object
    kinds: KindGrounder


def by_use(reading: Reading, ctx: Context) -> dict[str, str]:
    """The objects one of whose `uses` the instruction says in full, as whole words, and no
    negation ("Take me where I can relax." -> {sofa: "relax"}); several when a use is shared."""
    if reading.negation:
        return {}
    return objects_by_use(reading.said, ctx.scene)


def by_kind(reading: Reading, ctx: Context) -> dict[str, str]:
    """The objects nearest in kind to a phrase after a determiner, in the lexicon's most common
    sense ("the tallboy" -> {dresser: "tallboy is a dresser"}); off without a lexicon."""
    if reading.negation or not ctx.kinds.usable():
        return {}
    found = ctx.kinds.found(reading.said)
    if not found:
        return {}
    best = min(k.steps for k in found.values())
    return {n: f"{k.phrase} is a {k.word}" for n, k in found.items() if k.steps == best}


GROUNDERS: dict[str, Callable[[Reading, Context], dict[str, str]]] = {"use": by_use, "kind": by_kind}
ORDER = ("use", "kind")


def propose(reading: Reading, ctx: Context, order: tuple[str, ...] = ORDER) -> dict[str, dict[str, str]]:
    """Each grounder's proposals, in order: grounder -> {object: why} (empty: it found nothing)."""
    return {name: GROUNDERS[name](reading, ctx) for name in order}
