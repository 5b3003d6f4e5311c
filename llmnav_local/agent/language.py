"""The goal language: the cue phrases and the leads the model is given, from a data file
(`instructions/language/<name>.toml`), checked when it loads like a scene. English is `en`;
another language is another file of the same keys, named by $LLMNAV_LANGUAGE or a path.

Cues only make a kind of goal a candidate (a relation, a second goal) or lift grounding by name
(a negation: "somewhere to sit that isn't the sofa"); the model ranks every candidate by
likelihood. A cue is matched as a whole phrase, so "the front door" never cues "in front of".
"""
from __future__ import annotations

import os
import re
import sys
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from llmnav_local.errors import UserError
from llmnav_local.paths import data_path
from llmnav_local.robotics.relations import RELATIONS

LEAD_KEYS = ("goal", "first_goal", "next_goal", "finished", "point", "meaning", "meaning_option",
             "meaning_none", "meaning_listed", "channel_by", "channel_option", "channel_room", "null_instruction",
             "interpret", "meaning_interpreted", "aside_question", "aside_answer", "absent", "unsure", "ask",
             "unsure_stop", "need", "need_goal")
# leads a language file may leave out; without one, what it leads is off ("kind": grounding by kind)
OPTIONAL_LEAD_KEYS = ("kind",)
MAX_PHRASES = 64
MAX_CHARS = 200
MAX_EXAMPLES = 8


@dataclass(frozen=True)
class Language:
    name: str
    sequence: tuple[str, ...]
    negation: tuple[str, ...]
    relations: dict  # relation (robotics.relations.RELATIONS) -> tuple of cue phrases
    leads: dict  # LEAD_KEYS -> text
    letters: str = "a-z"  # the interpretation's letters: a GBNF character-class body ("a-zà-ÿ")
    in_order: tuple[str, ...] = ()  # cues that the goals follow in the order they are named ("then")
    turned_order: tuple[str, ...] = ()  # cues that may turn that order round ("before", "but first")
    # worked examples the aside question is shown first, each (objects, what was said, the object
    # meant or None for none of them): rooms of their own, written as the question and its answer
    aside_examples: tuple[tuple[tuple[str, ...], str, str | None], ...] = ()
    # the words that introduce what an instruction refers to ("the", "a", "my"): grounding by kind
    # reads the phrase after one (agent.kinds); none: it is off
    determiners: tuple[str, ...] = ()
    # cues that the person changes their mind ("no wait", "I meant"): what follows the last one is
    # what they want (agent.goal.reading); none: the whole instruction is read
    correction: tuple[str, ...] = ()
    # cues that a thing is meant in the robot's own room ("the lamp here"): a home's shared name
    # then means that room's (agent.rooms); none: a shared name is always asked about
    here: tuple[str, ...] = ()

    def _pattern(self, phrases) -> re.Pattern | None:
        if not phrases:
            return None
        alts = "|".join(re.escape(p).replace(r"\ ", r"\s+") for p in sorted(phrases, key=len, reverse=True))
        return re.compile(rf"(?<![\w'])(?:{alts})(?![\w'])", re.IGNORECASE)

    def has_sequence(self, text: str) -> bool:
        p = self._pattern(self.sequence)
        return bool(p and p.search(text))

    def keeps_order(self, text: str) -> bool:
        """The text says its goals in the order they are to be visited: it holds an in-order cue
        ("then", "after that") and, once those are taken out, no cue that may turn the order
        round ("after the sink", "before", "but first"). Without either list: never."""
        keep = self._pattern(self.in_order)
        if keep is None or not keep.search(text):
            return False
        turn = self._pattern(self.turned_order)
        return not (turn and turn.search(keep.sub(" ", text)))

    def cue_spans(self, key: str, text: str) -> list[tuple[int, int]]:
        """Where the text says the cues of `key` ("in_order", "correction", ...), as (start, end)."""
        p = self._pattern(getattr(self, key))
        return [m.span() for m in p.finditer(_apostrophes(text))] if p else []

    def has_negation(self, text: str) -> bool:
        p = self._pattern(self.negation)
        return bool(p and p.search(_apostrophes(text)))

    def cued_relations(self, text: str) -> list[str]:
        """Relations whose cue phrase the text holds, in RELATIONS order."""
        return [rel for rel in RELATIONS if (p := self._pattern(self.relations.get(rel, ()))) and p.search(text)]

    def lead(self, key: str, **fields) -> str:
        return self.leads[key].format(**fields) if fields else self.leads[key]


def _apostrophes(text: str) -> str:
    return text.replace("\u2019", "'")


def _phrases(source: str, data: dict, key: str) -> tuple[str, ...]:
    value = data.get(key, [])
    if not isinstance(value, list) or len(value) > MAX_PHRASES or not all(
            isinstance(v, str) and v.strip() and len(v) <= MAX_CHARS for v in value):
        raise UserError(f"{source}: '{key}' must be a list of at most {MAX_PHRASES} non-empty phrases "
                        f"of at most {MAX_CHARS} characters")
    return tuple(" ".join(v.lower().split()) for v in value)


def parse_language(data: dict, source: str = "<language>") -> Language:
    if not isinstance(data, dict):
        raise UserError(f"{source}: not a table")
    name = data.get("name")
    if not isinstance(name, str) or not re.fullmatch(r"[a-z][a-z0-9_-]{0,31}", name):
        raise UserError(f"{source}: 'name' must be a short lower-case name like \"en\"")
    cues = data.get("cues", {})
    if not isinstance(cues, dict):
        raise UserError(f"{source}: [cues] must be a table")
    rel_data = cues.get("relations", {})
    if not isinstance(rel_data, dict):
        raise UserError(f"{source}: [cues.relations] must be a table")
    unknown = sorted(set(rel_data) - set(RELATIONS))
    if unknown:
        raise UserError(f"{source}: unknown relation {', '.join(unknown)}; known: {', '.join(RELATIONS)}")
    relations = {rel: _phrases(source, rel_data, rel) for rel in RELATIONS}
    leads = data.get("leads", {})
    if not isinstance(leads, dict):
        raise UserError(f"{source}: [leads] must be a table")
    missing = [k for k in LEAD_KEYS if not isinstance(leads.get(k), str) or not leads[k]]
    if missing:
        raise UserError(f"{source}: [leads] needs text for {', '.join(missing)}")
    for key, fields in (("meaning", {"instruction": "x"}), ("meaning_option", {"object": "x"}),
                        ("meaning_listed", {"instruction": "x", "objects": "x"}), ("channel_option", {"object": "x"}),
                        ("interpret", {"instruction": "x"}), ("need", {"instruction": "x"}),
                        ("meaning_interpreted", {"instruction": "x", "interpretation": "x"}),
                        ("aside_question", {"objects": "x", "instruction": "x"}),
                        ("absent", {"instruction": "x", "objects": "x"}), ("unsure", {"first": "x", "second": "x"}),
                        ("ask", {"options": "x"}), ("unsure_stop", {"options": "x"}),
                        ("kind", {"instruction": "x", "phrase": "x", "word": "x"})):
        if key in OPTIONAL_LEAD_KEYS and key not in leads:
            continue
        if key in OPTIONAL_LEAD_KEYS and (not isinstance(leads[key], str) or not leads[key]):
            raise UserError(f"{source}: [leads] '{key}' must be text")
        try:
            leads[key].format(**fields)
        except (KeyError, IndexError, ValueError) as exc:
            raise UserError(f"{source}: lead '{key}' may use only the fields {', '.join(fields)} ({exc})") from None
    letters = data.get("letters", "a-z")
    if not isinstance(letters, str) or not re.fullmatch(r'[^\[\]\\"\n\r]{1,64}', letters):
        raise UserError(f"{source}: 'letters' must be the body of a character class like \"a-z\" "
                        "(no brackets, backslashes or quotes, at most 64 characters)")
    return Language(name, _phrases(source, cues, "sequence"), _phrases(source, cues, "negation"), relations,
                    {k: leads[k] for k in LEAD_KEYS + OPTIONAL_LEAD_KEYS if k in leads}, letters, _phrases(source, cues, "in_order"),
                    _phrases(source, cues, "turned_order"), _aside_examples(source, data.get("aside_examples", [])),
                    _phrases(source, cues, "determiners"), _phrases(source, cues, "correction"),
                    _phrases(source, cues, "here"))


def _aside_examples(source: str, value) -> tuple:
    """[[aside_examples]]: objects (names), said (an instruction), means (one of the objects, or ""
    for none of them)."""
    where = f"{source}: [[aside_examples]]"
    if not isinstance(value, list) or len(value) > MAX_EXAMPLES:
        raise UserError(f"{where} must be a list of at most {MAX_EXAMPLES} tables")
    out = []
    for n, ex in enumerate(value, 1):
        if not isinstance(ex, dict) or set(ex) - {"objects", "said", "means"}:
            raise UserError(f"{where} {n}: a table of objects, said and means only")
        objects = _phrases(f"{where} {n}", ex, "objects")
        said, means = ex.get("said"), ex.get("means", "")
        if not objects:
            raise UserError(f"{where} {n}: 'objects' names at least one object")
        if not isinstance(said, str) or not said.strip() or len(said) > MAX_CHARS:
            raise UserError(f"{where} {n}: 'said' must be a non-empty text of at most {MAX_CHARS} characters")
        if not isinstance(means, str) or (means and " ".join(means.lower().split()) not in objects):
            raise UserError(f"{where} {n}: 'means' must be one of its objects, or \"\" for none of them")
        out.append((objects, " ".join(said.split()), " ".join(means.lower().split()) or None))
    return tuple(out)


def language_file(name_or_path: str) -> Path:
    p = Path(name_or_path)
    if p.suffix == ".toml":
        return p
    if not re.fullmatch(r"[a-z][a-z0-9_-]{0,31}", name_or_path):
        raise UserError(f"language must be a name like 'en' or a path to a .toml file, got {name_or_path!r}")
    return data_path("instructions") / "language" / f"{name_or_path}.toml"


@lru_cache(maxsize=8)
def load_language(name_or_path: str | None = None) -> Language:
    """The language file by name (`en`) or path; default $LLMNAV_LANGUAGE, else `en`."""
    name_or_path = name_or_path or os.environ.get("LLMNAV_LANGUAGE") or "en"
    path = language_file(name_or_path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise UserError(f"no language file {path}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: cannot be read ({exc})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{path}: not valid TOML: {exc}") from None
    return parse_language(data, str(path))


ENGLISH = load_language("en")  # the shipped leads; the goal grammar's fixed words come from here
