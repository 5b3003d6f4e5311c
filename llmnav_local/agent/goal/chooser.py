"""The calibrated meaning decision: an instruction (or one part of it) that names nothing of the
room goes through the grounders (evidence), the meaning terms (the model's scores), and the
calibration (probabilities and a conformal set), and every step is kept in the trace.

    set = [one object]        drive there
    set = [several, ...]      ask (chat), or stop as unsure (run); the likeliest is the best guess
    set = ["none"]            refuse: nothing here is what was asked for
"""
from __future__ import annotations

import time

from llmnav_local.agent.goal.calibrate import NONE, MAX_OFFERED, Calibration, logits, prediction_set, probabilities
from llmnav_local.agent.goal.grounders import Context, propose
from llmnav_local.agent.goal.reading import Reading
from llmnav_local.agent.goal.shortlist import shortlist
from llmnav_local.agent.goal.terms import TERMS, Terms
from llmnav_local.agent.goal_text import echo
from llmnav_local.agent.grounding import Decision
from llmnav_local.agent.grammar import GOAL_PREFIX
from llmnav_local.llm.base import Completion


class MeaningDecider:
    """One room's meaning decisions with one model and calibration. `all_terms`: ask every
    registered term, also those at weight 0 (their scores go in the trace, for fitting)."""

    def __init__(self, model, scene, lang, kinds, calibration: Calibration, all_terms: bool = False,
                 prior: float = 1.0):
        self.model, self.scene, self.lang, self.cal, self.all_terms = model, scene, lang, calibration, all_terms
        self.prior = prior  # the terms' PMI weight (0: likelihood alone)
        self.ctx = Context(scene, lang, kinds)

    def decide(self, prompt: str, reading: Reading, names: dict[str, str], t0: float,
               said: str | None = None) -> Decision | None:
        """The decision among `names` (object -> the word to state) and "none". `said`: the part
        of the instruction to decide (default: all that is said). None: no object to choose."""
        if not names:
            return None
        said = reading.said if said is None else said
        part = reading if said == reading.said else _part(reading, said)
        proposals = propose(part, self.ctx)
        room = len(names)
        objects, picked = shortlist(part, self.ctx, list(names), proposals)  # every object in a small room
        names = {o: names[o] for o in objects}
        evidence = {g: {objects.index(o) for o in found if o in names} for g, found in proposals.items()}
        asked = [t for t in TERMS if self.all_terms or self.cal.weights.get(t, 0.0)]
        if not asked:
            raise ValueError("the calibration weighs no meaning term")
        if "aside" in asked and hasattr(self.model, "aside_soon"):
            self.model.aside_soon()  # its context loads while the terms before it are scored
        terms = Terms(self.model, self.lang, self.prior, written=reading.text)
        find = self.scene.find
        scores, seconds = {}, {}
        for name in asked:
            t1 = time.perf_counter()
            scores[name] = TERMS[name](terms, prompt, said, objects, lambda n: find(n).uses)
            seconds[name] = round(time.perf_counter() - t1, 3)
        k = len(objects)
        values = logits(self.cal, scores, evidence, k)
        probs = probabilities(values, self.cal.temperature)
        cands = objects + [NONE]
        chosen = prediction_set(probs, cands, self.cal.qhat)
        best_obj = max(range(k), key=lambda i: probs[i])
        trace = {"said": said, "grounders": {g: p for g, p in proposals.items()},
                 "terms": {t: [None if v is None else round(float(v), 4) for v in s] for t, s in scores.items()},
                 "term_s": seconds, "candidates": cands,
                 "probs": [round(p, 4) for p in probs], "set": chosen,
                 **({"shortlist": {"of": room, "by": picked}} if picked else {}),
                 "calibration": {"model": self.cal.model, "coverage": self.cal.coverage, "qhat": round(self.cal.qhat, 4)}}
        if terms.interpretation is not None:
            trace["interpretation"] = terms.interpretation
        ranked = sorted(zip(cands, probs), key=lambda cp: -cp[1])
        candidates = [(c, round(p, 4)) for c, p in ranked]
        spent = Completion(text="", seconds=time.perf_counter() - t0)
        if chosen == [NONE]:
            return Decision(None, spent, self.lang.lead("meaning", instruction=echo(said)) + self.lang.lead("meaning_none"),
                            absent=True, candidates=candidates, interpretation=terms.interpretation, trace=trace)
        offered = _offered(chosen)
        stated = names[objects[best_obj]]
        lead = self.lang.lead("meaning", instruction=echo(said))
        return Decision(stated, Completion(text=stated, seconds=spent.seconds),
                        lead + self.lang.lead("meaning_option", object=objects[best_obj]) + self.lang.lead("need_goal"),
                        later=GOAL_PREFIX, candidates=candidates, interpretation=terms.interpretation,
                        offered=offered if len(offered) > 1 else None, trace=trace,
                        use=_why(proposals, "use", objects[best_obj]),
                        kind_of=_why(proposals, "kind", objects[best_obj]))


def _offered(chosen: list[str]) -> list[str]:
    """What a person is asked about: up to MAX_OFFERED objects of the set, likeliest first, and
    "none" last when it is in the set."""
    objs = [c for c in chosen if c != NONE][:MAX_OFFERED]
    return objs + ([NONE] if NONE in chosen else [])


def _why(proposals: dict, grounder: str, name: str) -> str | None:
    return proposals.get(grounder, {}).get(name)


def _part(reading: Reading, said: str) -> Reading:
    from dataclasses import replace

    return replace(reading, said=said, parts=(said,), pair=None)
