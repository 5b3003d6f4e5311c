"""The goal-decision case sets (dev: instructions/oov/; calibration and the sealed test:
instructions/decide/, rules in its KINDS.md) keep their own rules.

Pure data checks, no model: a paraphrase or synonym shares no content word with its target's
name, aliases or uses; a synonym or an absent object names no object of the scene; a typo is 1 or
2 edits from a name or alias of its target; no two splits share a text; every split covers its
rooms and kinds. The words are compared lower-case, without punctuation, without stopwords and
through `stem`, the same on both sides. A failure on the sealed test split names the case by its
index, kind and room, never by its text (nobody tuning reads it).
"""
from __future__ import annotations

import re
from collections import Counter
from functools import lru_cache

import pytest

from llmnav_local.bench.oov import ABSENT_KINDS, DECIDE_KINDS, NONE, Case, load_cases, parse_cases, target_objects
from llmnav_local.errors import UserError
from llmnav_local.robotics.scene import Scene, load_scene

SPLITS = ("dev", "calibration", "test")
SCENES = ("kitchen", "living_room", "bedroom", "bathroom")  # the rooms of every split
MIN_PER_KIND = {"paraphrase": 14, "synonym": 8, "absent": 6, "negation": 4, "typo": 4}  # per scene, in dev
MIN_CASES = {"dev": 160, "calibration": 300, "test": 200}
MIN_ROOMS = {"dev": 4, "calibration": 7, "test": 7}
NEW_KINDS = ("absent_related", "two", "sequence", "between", "correction")  # in calibration and test

# function words and verbs too general to carry the meaning of a need ("I want to go and put ...")
STOPWORDS = frozenset("""
a an the this that these those there here it its it's i i'm i've i'd me my mine myself we we're us our you your
he she they them their his her is are was were be been being am do does did doing done have has had having
will would shall should can could may might must to of in on at by for with from into onto over under up down
off out about as and or but nor not no neither either so than then too very just only also some any all
every each one ones what where which who whom whose when why how please let get got go going take put make
want need like would some something somewhere anything thing things if while before after until lot
""".split())


def tokens(text: str) -> list[str]:
    """Lower-case words, apostrophes dropped ("doesn't" -> "doesnt"), any other non-letter a break."""
    return re.findall(r"[a-z0-9]+", text.lower().replace("'", "").replace("\u2019", ""))


def stem(word: str) -> str:
    """A deliberately simple stemmer: one of -ing, -ed, -es, -s off (a stem of 3 letters or more
    stays; "glass" keeps its s), then a final e (so "plate" and "plates" both give "plat")."""
    for suffix in ("ing", "ed", "es", "s"):
        if word.endswith(suffix) and len(word) - len(suffix) >= 3 and not (suffix == "s" and word.endswith("ss")):
            word = word[: -len(suffix)]
            break
    if len(word) >= 4 and word.endswith("e"):
        word = word[:-1]
    return word


def content(text: str) -> set[str]:
    return {stem(w) for w in tokens(text) if w not in STOPWORDS}


def target_words(scene: Scene, name: str) -> set[str]:
    obj = scene.object(name)
    out: set[str] = set()
    for phrase in (*obj.words, *obj.uses):
        out |= content(phrase)
    return out


def named_objects(scene: Scene, text: str) -> list[str]:
    """Names and aliases of the scene's objects that `text` contains: a one-word alias as a word,
    a longer one as the phrase (both stemmed)."""
    words = [stem(w) for w in tokens(text)]
    found = []
    for obj in scene.objects:
        for alias in obj.words:
            want = [stem(w) for w in tokens(alias)]
            if any(words[i:i + len(want)] == want for i in range(len(words) - len(want) + 1)):
                found.append(f"{alias!r} ({obj.name})")
    return found


def edit_distance(a: str, b: str) -> int:
    """Levenshtein distance with adjacent transpositions counted as one edit (OSA)."""
    d = [[max(i, j) if min(i, j) == 0 else 0 for j in range(len(b) + 1)] for i in range(len(a) + 1)]
    for i in range(1, len(a) + 1):
        for j in range(1, len(b) + 1):
            d[i][j] = min(d[i - 1][j] + 1, d[i][j - 1] + 1, d[i - 1][j - 1] + (a[i - 1] != b[j - 1]))
            if i > 1 and j > 1 and a[i - 1] == b[j - 2] and a[i - 2] == b[j - 1]:
                d[i][j] = min(d[i][j], d[i - 2][j - 2] + 1)
    return d[-1][-1]


def misspelt(scene: Scene, case: Case) -> list[str]:
    """The target's names and aliases that some run of the text's words spells with 1 or 2 edits."""
    words = tokens(case.text)
    hits = []
    for alias in scene.object(case.target).words:
        n = len(tokens(alias))
        spans = {" ".join(words[i:i + n]) for i in range(len(words) - n + 1)}
        if any(1 <= edit_distance(s, " ".join(tokens(alias))) <= 2 for s in spans):
            hits.append(alias)
    return hits


@lru_cache(maxsize=None)
def scene(name: str) -> Scene:
    return load_scene(name)


@pytest.fixture(scope="module")
def sets() -> dict[str, list[Case]]:
    return {split: load_cases(split) for split in SPLITS}


def _all(sets) -> list[tuple[str, int, Case]]:
    return [(split, k, c) for split in SPLITS for k, c in enumerate(sets[split])]


def where(split: str, k: int, c: Case) -> str:
    """A case as a failure names it: with its text, except in the sealed test split."""
    return f"{split}[{k}] ({c.kind}, {c.scene})" + ("" if split == "test" else f" {c.text!r}")


def test_every_case_is_well_formed(sets):
    for split, k, c in _all(sets):
        at = where(split, k, c)
        assert c.kind in DECIDE_KINDS, at
        names = {o.name for o in scene(c.scene).objects}
        if c.kind in ABSENT_KINDS:
            assert c.target == NONE, at
        else:
            assert set(target_objects(c.target)) <= names, f"{at}: {c.target!r} names no object of {c.scene}"
        assert (c.kind == "two") == bool(c.also), at
        assert c.text.strip() == c.text and c.text, at


def test_paraphrases_and_synonyms_share_no_word_with_their_target(sets):
    bad = []
    for split, k, c in _all(sets):
        # KINDS.md: a synonym of the later sets only avoids every object's names and aliases
        # ("the towel warmer" for the towel rail); the first set's synonyms avoided every word
        if c.kind == "paraphrase" or (c.kind == "synonym" and split == "dev"):
            shared = content(c.text) & target_words(scene(c.scene), c.target)
            if shared:
                bad.append(f"{where(split, k, c)}: shares {'a word' if split == 'test' else sorted(shared)}")
    assert not bad, "\n".join(bad)


def test_synonyms_and_absent_objects_name_no_object_of_the_scene(sets):
    bad = []
    for split, k, c in _all(sets):
        if c.kind in ("synonym",) + ABSENT_KINDS:
            found = named_objects(scene(c.scene), c.text)
            if found:
                bad.append(f"{where(split, k, c)}: names {'an object' if split == 'test' else ', '.join(found)}")
    assert not bad, "\n".join(bad)


def test_typos_misspell_a_name_of_their_target_by_one_or_two_edits(sets):
    bad = []
    for split, k, c in _all(sets):
        if c.kind == "typo":
            sc = scene(c.scene)
            exact = [a for a in named_objects(sc, c.text) if a.endswith(f"({c.target})")]
            if not misspelt(sc, c) or exact:
                bad.append(f"{where(split, k, c)}: misspells {len(misspelt(sc, c))} words, spells {len(exact)}")
    assert not bad, "\n".join(bad)


def test_no_text_twice(sets):
    def norm(t: str) -> str:
        return " ".join(tokens(t))

    texts = {s: {norm(c.text) for c in sets[s]} for s in SPLITS}
    for i, a in enumerate(SPLITS):
        for b in SPLITS[i + 1:]:
            both = len(texts[a] & texts[b])
            shown = "" if "test" in (a, b) else f": {sorted(texts[a] & texts[b])}"
            assert both == 0, f"{both} texts in both {a} and {b}{shown}"
    for split in SPLITS:
        counts = Counter(norm(c.text) for c in sets[split])
        assert not [t for t, n in counts.items() if n > 1], f"{split}: a text twice"


def test_enough_cases_per_split_room_and_kind(sets):
    for split in SPLITS:
        cases = sets[split]
        assert len(cases) >= MIN_CASES[split], split
        rooms = {c.scene for c in cases}
        assert len(rooms) >= MIN_ROOMS[split] and set(SCENES) <= rooms, split
        if split != "dev":
            assert len(rooms - set(SCENES)) >= 2, f"{split}: at least two rooms beyond the first four"
            assert {c.kind for c in cases} >= set(NEW_KINDS) | {"object", "alias", "use"}, split
    counts = Counter((c.scene, c.kind) for c in sets["dev"])
    short = [f"{sc} {kind}: {counts[sc, kind]} < {n}" for sc in SCENES for kind, n in MIN_PER_KIND.items()
             if counts[sc, kind] < n]
    assert not short, short
    for split in SPLITS:  # each room's present cases reach most of its objects (not all on one)
        for sc in {c.scene for c in sets[split]}:
            targets = {t for c in sets[split] if c.scene == sc for t in target_objects(c.target)}
            assert len(targets) >= 0.6 * len(scene(sc).objects), f"{split} {sc}: {len(targets)} targets"


# --- the checks themselves can fail -----------------------------------------------------------

def test_the_word_rules_catch_a_leak():
    kitchen = scene("kitchen")
    assert content("I'd like a cold drink.") & target_words(kitchen, "fridge") == {"cold", "drink"}
    assert content("Where are the drinks?") & target_words(kitchen, "fridge") == {"drink"}
    assert stem("dishes") == stem("dish") and stem("plates") == stem("plate") and stem("glasses") == stem("glass")
    assert named_objects(kitchen, "Go to the rubbish bins.") == ["'bin' (trash bin)", "'rubbish bin' (trash bin)"]
    assert named_objects(kitchen, "Go to the kitchen.") == []  # 'kitchen' alone names nothing
    assert named_objects(scene("bedroom"), "the chest of drawers") == ["'chest of drawers' (dresser)",
                                                                      "'drawers' (dresser)"]
    typo = Case("kitchen", "typo", "Go to the fridge.", "fridge")
    assert misspelt(kitchen, typo) == []
    assert misspelt(kitchen, Case("kitchen", "typo", "Go to the frdige.", "fridge")) == ["fridge"]
    assert edit_distance("refridgerator", "refrigerator") == 1


@pytest.mark.parametrize("data, message", [
    ({}, "need at least one"),
    ({"cases": [{"scene": "kitchen", "kind": "paraphrase", "text": "x"}]}, "target: missing"),
    ({"cases": [{"scene": "kitchen", "kind": "guess", "text": "x", "target": "sink"}]}, "kind: must be one of"),
    ({"cases": [{"scene": "attic", "kind": "typo", "text": "x", "target": "sink"}]}, "unknown scene 'attic'"),
    ({"cases": [{"scene": "kitchen", "kind": "typo", "text": "x", "target": "sofa"}]}, "'sofa' is no object"),
    ({"cases": [{"scene": "kitchen", "kind": "typo", "text": "x", "target": "none"}]}, "only for the absent kinds"),
    ({"cases": [{"scene": "kitchen", "kind": "sequence", "text": "x", "target": "seq: sink"}]}, "needs two objects"),
    ({"cases": [{"scene": "kitchen", "kind": "between", "text": "x", "target": "between: sink | sofa"}]},
     "'sofa' is no object"),
    ({"cases": [{"scene": "kitchen", "kind": "absent", "text": "x", "target": "sink"}]}, "target 'none'"),
    ({"cases": [{"scene": "kitchen", "kind": "absent", "text": "x", "target": "none", "why": "y"}]},
     "why: unknown field"),
    ({"cases": [{"scene": "kitchen", "kind": "absent", "text": "Go  to the pool", "target": "none"},
                {"scene": "kitchen", "kind": "absent", "text": "go to the pool", "target": "none"}]}, "the same as"),
    ({"cases": [{"scene": "kitchen", "kind": "typo", "text": 3, "target": "sink"}]}, "non-empty string"),
])
def test_bad_case_files_are_user_errors(data, message):
    with pytest.raises(UserError, match=message):
        parse_cases(data, "bad.toml")


def test_unknown_split_is_a_user_error():
    with pytest.raises(UserError, match="available: calibration, dev, homes, test"):
        load_cases("train")
    with pytest.raises(UserError, match="must be a name"):
        load_cases("../scenes/kitchen")
