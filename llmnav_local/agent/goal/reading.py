"""The instruction read once: the spans every later step of the goal decision uses, so no step
re-reads the raw text. Reading needs no model: the language file's cues and the scene's words.

    "Take me to the bed, no wait, I meant the thing for my coats."
      said      = "the thing for my coats."     (after the last correction cue)
      corrected = True, named = {} (in what is said), parts = ("the thing for my coats.",)

    "Get me something cold, then take me to the comfy seat."
      sequence = True, in_order = True, parts = ("Get me something cold,", "take me to the comfy seat.")

    "Stop halfway between the telly and the couch."
      relations = ("between",), pair = ("the telly", "the couch"), named = {sofa}
"""
from __future__ import annotations

import re
from dataclasses import dataclass

from llmnav_local.agent.goal_text import instruction_point, objects_in_said_order, objects_named_in
from llmnav_local.agent.language import Language
from llmnav_local.robotics.relations import TWO_OBJECTS

_AND = re.compile(r"\s+and\s+", re.IGNORECASE)
_END = re.compile(r"[.,;!?]")


@dataclass(frozen=True)
class Reading:
    text: str  # as the person wrote it
    said: str  # what the decision reads: after the last correction cue, else the text
    corrected: bool  # the person changed their mind within the instruction
    point: str | None  # two numbers, as written ("1.5, -0.5")
    relations: tuple[str, ...]  # relation cues said ("between", "left of")
    sequence: bool  # a sequence cue ("then", "after")
    in_order: bool  # the goals follow in the order said (and nothing may turn it round)
    negation: bool
    named: frozenset[str]  # the objects `said` names by name or alias
    order: tuple[str, ...] | None  # the named objects in the order said (None: overlapping words)
    parts: tuple[str, ...]  # `said` cut at its in-order cues: one part per goal, in order
    pair: tuple[str, str] | None  # the two phrases of "between A and B"

    def as_dict(self) -> dict:
        """For a trace: what was read (the objects sorted, empty fields left out)."""
        out = {"said": self.said} if self.corrected else {}
        for key in ("point", "relations", "sequence", "in_order", "negation", "pair"):
            value = getattr(self, key)
            if value:
                out[key] = list(value) if isinstance(value, tuple) else value
        out["named"] = sorted(self.named)
        if len(self.parts) > 1:
            out["parts"] = list(self.parts)
        return out


def read(text: str, scene, lang: Language) -> Reading:
    """Read an instruction once against a scene and a language."""
    said = _after_correction(text, lang)
    seq = lang.has_sequence(said)
    in_order = seq and not lang.has_negation(said) and lang.keeps_order(said)
    relations = tuple(lang.cued_relations(said))
    return Reading(text=text, said=said, corrected=said != text, point=instruction_point(said),
                   relations=relations, sequence=seq, in_order=in_order, negation=lang.has_negation(said),
                   named=frozenset(objects_named_in(said, scene)),
                   order=tuple(o) if (o := objects_in_said_order(said, scene)) is not None else None,
                   parts=_parts(said, lang) if in_order else (said,),
                   pair=_pair(said, lang) if any(r in TWO_OBJECTS for r in relations) else None)


def _after_correction(text: str, lang: Language) -> str:
    """The text after the last correction cue, when something is said after it."""
    spans = lang.cue_spans("correction", text)
    if not spans:
        return text
    rest = text[spans[-1][1]:].lstrip(" ,;:-!.")
    return rest if len(rest.split()) >= 1 and re.search(r"\w", rest) else text


def _parts(said: str, lang: Language) -> tuple[str, ...]:
    """`said` cut at its in-order cues ("A, then B, and finally C" -> A, B, C)."""
    cuts = lang.cue_spans("in_order", said)
    pieces, start = [], 0
    for a, b in cuts:
        pieces.append(said[start:a])
        start = b
    pieces.append(said[start:])
    parts = tuple(p.strip(" ,;:-") for p in pieces)
    parts = tuple(re.sub(r"(?i)^(and|first|first of all|firstly)\s+", "", p) for p in parts)
    parts = tuple(re.sub(r"(?i)[\s,]+(and|first)$", "", p).strip(" ,;:-") for p in parts)
    return tuple(p for p in parts if re.search(r"\w", p)) or (said,)


def _pair(said: str, lang: Language) -> tuple[str, str] | None:
    """The two phrases of a two-object relation ("between the telly and the couch")."""
    for rel in TWO_OBJECTS:
        for cue in sorted(lang.relations.get(rel, ()), key=len, reverse=True):
            m = re.search(rf"(?<![\w']){re.escape(cue)}(?![\w'])", said, re.IGNORECASE)
            if m is None:
                continue
            rest = said[m.end():]
            end = _END.search(rest)
            rest = rest[: end.start()] if end else rest
            halves = _AND.split(rest.strip(), maxsplit=1)
            if len(halves) == 2 and all(h.strip() for h in halves):
                return halves[0].strip(), halves[1].strip()
    return None
