"""The meaning step's rule: how its terms are weighed, and the margins it decides by (chosen on
the out-of-vocabulary dev set). The goal chooser (`agent.goals`) applies it."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class MeaningRule:
    """How the meaning step scores an instruction that names nothing of the room (chosen on the
    out-of-vocabulary dev set; see docs/results.md, "Understanding what people say").

    score = means_weight * (log P(option | instruction) - prior * log P(option | content-free instruction))
            + listed_weight * the same with the room's objects listed in the lead
            + channel_weight * (log P(instruction | by the object) - log P(instruction | in the room))
            + interpret_weight * the meaning lead with the model's own words for the need (generated
              first, greedy, a few words) in view, PMI against the same content-free instruction
            + aside_weight * the same options after a plain question outside the agent's prompt
              (the room's objects, what was said, "which one?"), PMI likewise
            (+ need_weight * the object's best use, as a share of every use's probability)
    "none of them" wins when its score + none_bias beats every object's (its channel term is 0:
    the room itself); two objects closer than unsure_margin are said to be close (chat asks)."""

    prior: float = 1.0  # 1: PMI against the content-free instruction; 0: likelihood alone
    means_weight: float = 0.0  # the meaning lead itself, without the interpretation (1 before 0.5)
    need_weight: float = 1.0  # the need lead's share of the object's uses, added (0: the meaning alone)
    none_bias: float = 0.0  # "none of them" competes as one more candidate
    # two objects closer than this on the summed scale are said to be close (chat asks, run says so);
    # chosen on dev: 2.0 flags 13 of the 20 wrong decisions (1.0: 9), asking on 7 of 81 right ones (1.0: 6)
    unsure_margin: float = 2.0
    listed_weight: float = 0.0  # the meaning lead that lists the room's objects (PMI like the first)
    channel_weight: float = 0.0  # the instruction's likelihood said by each object (noisy channel)
    interpret_weight: float = 1.0  # the meaning lead after the model's own short interpretation (PMI)
    # a plain question apart from the agent's conversation (the objects, what was said, which one?),
    # scored in a second context of the same model, PMI (`_aside`); chosen on dev (docs/results.md)
    aside_weight: float = 2.0
