"""The meaning terms: each asks the model one question about an instruction that names nothing
of the room and scores the room's objects and "none of them" (one option each). Terms are
registered by name (`TERMS`); a goal rule weighs them, and a term at weight 0 is never asked.

Every term returns one log score per option (objects..., none); a term with nothing to say about
"none" (the need share) returns None in that place. Scores are calibrated against a content-free
instruction (PMI, Holtzman et al. 2021, "Surface Form Competition") where the term says so.
"""
from __future__ import annotations

import math
from typing import Callable

from llmnav_local.agent.goal_text import echo

INTERPRET_MAX_TOKENS = 16
NULL_CACHE_SIZE = 64
_NULL_CACHE: dict[tuple, list[float]] = {}  # (model, prompt, options) -> null scores


def interpret_grammar(letters: str) -> str:
    """The interpretation: a few words of the language's letters and a full stop, bounded (the
    model's own words, not the scene's)."""
    return f'root ::= [{letters} ] [{letters} \'-]{{1,47}} "."'


class Terms:
    """The terms of one goal decision: the model, the room's language, the agent's prompt.
    `prior`: the PMI weight (1: against the content-free instruction; 0: likelihood alone).
    `written`: the instruction as the prompt holds it, when only a part of it is decided (the
    content-free counterfactual replaces the whole instruction, not the part)."""

    def __init__(self, model, lang, prior: float = 1.0, written: str | None = None):
        self.model, self.lang, self.prior, self.written = model, lang, prior, written
        self.interpretation: str | None = None

    def options(self, objects: list[str]) -> list[str]:
        """One option per object, then "none of them" (the language's leads)."""
        return [self.lang.lead("meaning_option", object=n) for n in objects] + [self.lang.lead("meaning_none")]

    # --- the terms -------------------------------------------------------------------------------
    def means(self, prompt: str, instruction: str, objects: list[str], uses) -> list[float]:
        """The meaning lead itself: "The user said: ... Of the objects in this room, that means:"."""
        lead = self.lang.lead("meaning", instruction=echo(instruction))
        return self._pmi(prompt, lead, instruction, self.options(objects))

    def interpret(self, prompt: str, instruction: str, objects: list[str], uses) -> list[float]:
        """The meaning lead after the model's own few words for what is asked (generated first,
        greedy under a small grammar): a synonym or a need said plainly, which the ranking then sees."""
        self.interpretation = self.interpretation_of(prompt, instruction)
        lead = self.lang.lead("meaning_interpreted", instruction=echo(instruction), interpretation=self.interpretation)
        return self._pmi(prompt, lead, instruction, self.options(objects))

    def aside(self, prompt: str, instruction: str, objects: list[str], uses) -> list[float]:
        """The options after a plain question of their own (the room's objects, what was said,
        which one?), in the model's chat template with no agent prompt, in its second context
        (`aside()`) so the conversation's KV state stays; PMI against the same question about the
        content-free instruction. The language's worked examples come first, when it has any."""
        model = self.model.aside() if hasattr(self.model, "aside") else self.model
        lang, options = self.lang, self.options(objects)
        shown: list[dict] = []
        for names, said, meant in lang.aside_examples:
            shown.append({"role": "user", "content": lang.lead("aside_question", objects=", ".join(names),
                                                               instruction=said)})
            answer = lang.lead("meaning_option", object=meant) if meant else lang.lead("meaning_none")
            shown.append({"role": "assistant", "content": lang.lead("aside_answer") + answer})

        def asked(said: str) -> str:
            question = lang.lead("aside_question", objects=", ".join(objects), instruction=said)
            return model.format_chat(shown + [{"role": "user", "content": question}]) + lang.lead("aside_answer")

        raw = model.score_options(asked(echo(instruction)), options)
        if not self.prior:
            return list(raw)
        cached = getattr(model, "score_options_cached", model.score_options)
        null = cached(asked(lang.lead("null_instruction")), options)
        return [r - self.prior * n for r, n in zip(raw, null)]

    def need(self, prompt: str, instruction: str, objects: list[str], uses) -> list[float | None]:
        """Per object, the log of the share of the need lead's probability that its uses take
        ("The need: " + each use of the room); nothing to say about "none"."""
        pairs = [(i, u) for i, n in enumerate(objects) for u in uses(n)]
        if not pairs:
            return [0.0] * len(objects) + [None]
        lead = self.lang.lead("need", instruction=echo(instruction))
        got = self.model.score_options(prompt + lead, [u + "." for _, u in pairs])
        per: list[list[float]] = [[] for _ in objects]
        for (i, _), v in zip(pairs, got):
            per[i].append(v)
        total = logsumexp(got)
        return [(logsumexp(v) - total) if v else -30.0 for v in per] + [None]

    # --- shared ----------------------------------------------------------------------------------
    def interpretation_of(self, prompt: str, instruction: str) -> str:
        """What the instruction asks for in the model's own words (deterministic, temperature 0)."""
        head = prompt + self.lang.lead("interpret", instruction=echo(instruction))
        out = self.model.complete(head, interpret_grammar(self.lang.letters), max_tokens=INTERPRET_MAX_TOKENS,
                                  temperature=0.0)
        text = out.text.strip()
        return (text[:-1] if text.endswith(".") else text).strip() or "something"

    def _pmi(self, prompt: str, lead: str, instruction: str, options: list[str]) -> list[float]:
        """The options after `lead`, minus prior * their score after the plain meaning lead with
        the content-free instruction (likelihood alone when the prompt has no clean counterfactual)."""
        raw = self.model.score_options(prompt + lead, options)
        null = self._null_scores(prompt, instruction, options) if self.prior else None
        return [r - self.prior * n for r, n in zip(raw, null)] if null is not None else list(raw)

    def _null_scores(self, prompt: str, instruction: str, options: list[str]) -> list[float] | None:
        """The options after the meaning lead with the content-free instruction in the same place:
        what the model expects whatever was said. Cached: it depends on the scene and model only."""
        null_prompt = null_prompt_of(prompt, self.written or instruction, self.lang)
        if null_prompt is None:
            return None
        head = null_prompt + self.lang.lead("meaning", instruction=self.lang.lead("null_instruction"))
        return cached_scores(self.model, head, options)


def null_prompt_of(prompt: str, instruction: str, lang) -> str | None:
    """The same prompt with the content-free instruction in the instruction's place (None: the
    chat template rewrote the instruction, so there is no clean counterfactual prompt)."""
    at = prompt.rfind(instruction)
    if at < 0 or not instruction:
        return None
    return prompt[:at] + lang.lead("null_instruction") + prompt[at + len(instruction):]


def cached_scores(model, head: str, options: list[str]) -> list[float]:
    """score_options of a head that does not depend on the instruction: the model's own cache
    when it has one (llama.cpp: in the process and on disk), else kept in this process."""
    cached = getattr(model, "score_options_cached", None)
    if cached is not None:
        return cached(head, options)
    key = (getattr(model, "name", ""), id(model), head, tuple(options))
    if key not in _NULL_CACHE:
        if len(_NULL_CACHE) >= NULL_CACHE_SIZE:
            _NULL_CACHE.pop(next(iter(_NULL_CACHE)))
        _NULL_CACHE[key] = model.score_options(head, options)
    return _NULL_CACHE[key]


def logsumexp(xs) -> float:
    top = max(xs)
    return top + math.log(sum(math.exp(x - top) for x in xs))


# name -> the Terms method that asks it; a goal rule weighs them by these names
TERMS: dict[str, Callable] = {"means": Terms.means, "interpret": Terms.interpret, "aside": Terms.aside,
                              "need": Terms.need}
