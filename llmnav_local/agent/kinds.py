"""Grounding by kind: the thing an instruction refers to, read in a word list (the lexicon), is a
kind of exactly one object of the room ("Go to the tallboy." -> the dresser: WordNet says a
tallboy is a chest of drawers, one of the dresser's words).

What the instruction refers to: the words just after a determiner of the language file ("the",
"a", "my": `[cues] determiners`), as the longest phrase the lexicon has as a noun ("the Welsh
dresser" -> "dresser" when "Welsh dresser" is not in it). A sentence's verbs ("Head for...",
"Can you...") are not read, because no determiner comes before them.

Which sense: the phrase's most common one that is a kind of thing (the lexicon's first sense
that is not a named thing). A rare sense ("box", the shrub) does not count.

Which objects: those with a word (name or alias) of which some sense is that sense, or which
that sense is a kind of within `KIND_DEPTH` steps (a fig tree, a tree, a woody plant, a vascular
plant, a plant: 4). The nearest wins; a tie between objects is not decided here.

It names no object, phrase or model: the scene's words, the language file's determiners and the
lexicon's senses decide, and the depth was chosen on the dev set (docs/results.md, "tried and dropped")."""
from __future__ import annotations

import re
from dataclasses import dataclass

from llmnav_local.agent.language import Language
from llmnav_local.agent.lexicon import Lexicon

KIND_DEPTH = 4  # the most "is a kind of" steps from the phrase's sense to an object's word
WINDOW = 3  # the words after a determiner that may belong to what it introduces
MAX_WORDS = 4  # the longest phrase looked up
_WORD = re.compile(r"[^\W\d_]+(?:[-'][^\W\d_]+)*")


@dataclass(frozen=True)
class Kind:
    phrase: str  # what the instruction said ("tallboy")
    word: str  # the object's sense it is, in the object's word where the sense has it ("dresser")
    steps: int  # 0: the same sense (a synonym); n: n steps of "is a kind of"


def referring_phrases(text: str, lang: Language, lexicon: Lexicon) -> list[str]:
    """The phrases the instruction introduces with a determiner that the lexicon has as nouns,
    longest first, none inside another ("Take me to the Welsh dresser." -> ["dresser"])."""
    words = _WORD.findall(text.lower())
    dets = {d.lower() for d in lang.determiners}
    allowed = {j for i, w in enumerate(words) if w in dets
               for j in range(i + 1, min(len(words), i + 1 + WINDOW)) if words[j] not in dets}
    found, covered = [], set()
    for n in range(MAX_WORDS, 0, -1):
        for i in range(len(words) - n + 1):
            span = set(range(i, i + n))
            if span & covered or not span <= allowed:
                continue
            phrase = " ".join(words[i:i + n])
            if lexicon.senses(phrase):
                found.append(phrase)
                covered |= span
    return found


def object_senses(scene, lexicon: Lexicon) -> dict[str, dict[int, str]]:
    """Each object's senses, from all its words: object name -> {synset: the word}."""
    table: dict[str, dict[int, str]] = {}
    for obj in scene.objects:
        senses = table.setdefault(obj.name, {})
        for word in obj.words:
            for s in lexicon.senses(word):
                senses.setdefault(s, word)
    return table


def phrase_kinds(phrase: str, senses: dict, lexicon: Lexicon, depth: int = KIND_DEPTH) -> dict[str, Kind]:
    """The objects one phrase is, or is a kind of, in its common sense: object -> its `Kind`
    ({} when the phrase has no such sense or reaches no object). `senses`: `object_senses`."""
    sense = lexicon.common_sense(phrase)
    if sense is None:
        return {}
    up = lexicon.up(sense, depth)
    found: dict[str, Kind] = {}
    for name, mine in senses.items():
        hits = [(up[s], s, word) for s, word in mine.items() if s in up]
        if hits:
            steps, synset, word = min(hits)
            found[name] = Kind(phrase, _said_as(lexicon, synset, word), steps)
    return found


def objects_by_kind(text: str, scene, lexicon: Lexicon, lang: Language, senses=None,
                    depth: int = KIND_DEPTH) -> dict[str, Kind]:
    """The objects a phrase the instruction refers to is, or is a kind of: object -> the nearest
    `Kind` ({} when none). `senses`: `object_senses(scene, lexicon)`, when the caller keeps it."""
    senses = object_senses(scene, lexicon) if senses is None else senses
    found: dict[str, Kind] = {}
    for phrase in referring_phrases(text, lang, lexicon):
        for name, kind in phrase_kinds(phrase, senses, lexicon, depth).items():
            if name not in found or kind.steps < found[name].steps:
                found[name] = kind
    return found


class KindGrounder:
    """Grounding by kind for one scene: the lexicon opened when first needed ("auto": the
    installed one, if any; None: off), and the scene objects' senses read once."""

    def __init__(self, scene, lang: Language, lexicon="auto"):
        self.scene, self.lang, self._lexicon, self._senses = scene, lang, lexicon, None

    @property
    def lexicon(self) -> Lexicon | None:
        if self._lexicon == "auto":
            from llmnav_local.agent.lexicon import load_lexicon

            self._lexicon = load_lexicon()
        return self._lexicon

    def usable(self) -> bool:
        """The language file has determiners and a `kind` lead, and a lexicon is installed."""
        return bool(self.lang.determiners) and "kind" in self.lang.leads and self.lexicon is not None

    def found(self, text: str) -> dict[str, Kind]:
        """Every object `text` refers to by kind (see `objects_by_kind`); the senses read once."""
        if self._senses is None:
            self._senses = object_senses(self.scene, self.lexicon)
        return objects_by_kind(text, self.scene, self.lexicon, self.lang, self._senses)

    def nearest(self, text: str) -> tuple[str, Kind] | None:
        """The one object nearest in kind to what `text` refers to (see `nearest_kind`)."""
        return nearest_kind(self.found(text))


def _said_as(lexicon: Lexicon, synset: int, word: str) -> str:
    """The sense in the object's word when the sense has that word, else in the lexicon's first
    word for it ("books" is not a word of the sense "book": "book")."""
    words = lexicon.words(synset)
    return word if word.lower() in {w.lower() for w in words} else words[0]


def nearest_kind(found: dict[str, Kind]) -> tuple[str, Kind] | None:
    """The one object nearest in kind, or None when there is none or several are as near."""
    if not found:
        return None
    best = min(k.steps for k in found.values())
    top = [(name, k) for name, k in found.items() if k.steps == best]
    return top[0] if len(top) == 1 else None
