"""How an instruction's text is read for its goals, without a model: the numbers of a point, the
relation and sequence cues (the language file's), the scene objects it names and in what order,
and the instruction as a lead repeats it. The goal chooser (`agent.goals`) builds on these."""
from __future__ import annotations

import re

from llmnav_local.agent.language import Language, load_language
from llmnav_local.agent.session import Session
from llmnav_local.robotics.scene import normalize_word

NUMBER = re.compile(r"[-+−]?\d+(?:\.\d+)?")
GRAMMAR_NUMBER = re.compile(r"-?[0-9]{1,3}(?:\.[0-9]{1,3})?")  # grammars/common.gbnf: number
MAX_ECHO_CHARS = 300  # of the instruction repeated in the need lead


def instruction_point(instruction: str) -> str | None:
    """The first two numbers of an instruction, as written ("x=-0.4 y=2.73" -> "-0.4, 2.73");
    None when it has fewer than two, or one does not fit the grammar's number rule."""
    nums = [n.replace("\u2212", "-").lstrip("+") for n in NUMBER.findall(instruction)[:2]]
    if len(nums) < 2 or not all(GRAMMAR_NUMBER.fullmatch(n) for n in nums):
        return None
    return f"{nums[0]}, {nums[1]}"


def echo(instruction: str) -> str:
    """The instruction as the need lead repeats it: one line, no markup, no quotes, at most
    MAX_ECHO_CHARS (it sits inside <thinking>, so it must not open or close a tag)."""
    text = " ".join(re.sub(r'[<>"]', " ", instruction).split())
    return text if len(text) <= MAX_ECHO_CHARS else text[: MAX_ECHO_CHARS - 3].rstrip() + "..."


def cued_relations(instruction: str, lang: Language | None = None) -> list[str]:
    """Relations whose cue phrase (the language file's) the instruction holds: "stop between the
    bed and the desk" -> ["between"]; "watch the front door" -> [] ("in front of" is said in full)."""
    return (lang or load_language()).cued_relations(instruction)


def says_sequence(instruction: str, lang: Language | None = None) -> bool:
    """A sequence cue ("then", "after that"): another goal may follow."""
    return (lang or load_language()).has_sequence(_plain(instruction))


def _plain(text: str) -> str:
    return " " + normalize_word(re.sub(r"[^\w\s-]", " ", text)) + " "


def named_objects(instruction: str, session: Session) -> set[str]:
    """The scene's objects the instruction names, by name or alias ("the couch" -> sofa)."""
    return objects_named_in(instruction, session.scene)


def objects_named_in(text: str, scene) -> set[str]:
    """The objects of `scene` that `text` names, by name or alias, as whole words."""
    plain = _plain(text)
    return {o.name for o in scene.objects for w in o.words if f" {normalize_word(w)} " in plain}


def objects_in_said_order(text: str, scene) -> list[str] | None:
    """The objects `text` names, in the order it first names them ("the dresser, then the
    wardrobe" -> [dresser, wardrobe]). A word inside a longer object word ("tv" in "tv stand")
    is that longer word's; None when two objects' words still overlap, so no order is certain."""
    spans = [(a, b, name) for a, b, name, _ in _spans(text, ((o.name, o.words) for o in scene.objects))]
    for a in spans:
        if any(b[2] != a[2] and a[0] < b[1] and b[0] < a[1] for b in spans):
            return None
    first: dict[str, int] = {}
    for start, _, name in sorted(spans):
        first.setdefault(name, start)
    return sorted(first, key=first.get)


def _spans(text: str, phrases) -> list[tuple[int, int, str, str]]:
    """Where `text` says each phrase, as whole words: (start, end, owner, phrase) for
    `phrases` = [(owner, [phrase, ...]), ...]. A phrase inside a longer phrase of another owner
    ("tv" in "tv stand") is the longer one's, so it is left out."""
    plain = _plain(text)
    spans = []
    for owner, words in phrases:
        for w in words:
            needle = f" {normalize_word(w)} "
            at = plain.find(needle)
            while at >= 0:
                spans.append((at + 1, at + len(needle) - 1, owner, w))
                at = plain.find(needle, at + 1)
    return [a for a in spans if not any(b[2] != a[2] and b[0] <= a[0] and a[1] <= b[1] and b[1] - b[0] > a[1] - a[0]
                                        for b in spans)]


def objects_by_use(text: str, scene) -> dict[str, str]:
    """The objects whose `uses` (the scene's own words for the needs they serve) `text` says in
    full, as whole words: object -> the longest use said ("Take me where I can relax." -> {sofa:
    relax}). A use inside a longer use of another object is that object's."""
    found: dict[str, str] = {}
    for _, _, name, use in _spans(text, ((o.name, o.uses) for o in scene.objects)):
        if len(use) > len(found.get(name, "")):
            found[name] = use
    return found


def names_several_goals(instruction: str, session: Session, reached: list[str] = ()) -> bool:
    """True when the instruction may hold another goal: a sequence word ("then", "after"), or two
    objects named of which one is in no goal reached so far ("between the sink and the stove" is
    one goal). Never more goals than the instruction names objects, and at least two."""
    named = named_objects(instruction, session)
    if len(reached) >= max(2, len(named)):
        return False
    return says_sequence(instruction) or (len(named) >= 2 and bool(named - involved_objects(reached, session)))


def involved_objects(reached: list[str], session: Session) -> set[str]:
    """The objects the goals reached so far name ("point between the sink and the stove": both)."""
    return {o.name for goal in reached for o in session.scene.objects
            if any(f" {normalize_word(w)} " in f" {normalize_word(goal)} " for w in o.words)}
