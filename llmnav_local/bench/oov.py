"""The goal-decision case sets: hand-written instructions with their truth.

Splits (`SPLIT_FILES`): `dev` (instructions/oov/: tune on it), `calibration` (instructions/decide/:
fit the calibration on it) and `test` (instructions/decide/: sealed, run once). Each file is a
list of cases::

    [[cases]]
    scene = "kitchen"                # a shipped scene's name
    kind = "paraphrase"              # DECIDE_KINDS; the rules: instructions/decide/KINDS.md
    text = "My fingers are covered in paint."
    target = "sink"                  # an object name, "none" (absent kinds), "seq: A | B", "between: A | B"
    also = "counter"                 # kind "two" only: the other object the words fit

The files live in a subfolder, so `bench.instructions.load_families` (which reads
`instructions/*.toml`) does not take them for families. The calibration and test splits are in
`instructions/decide/`, with the rules of every kind in its KINDS.md.
"""
from __future__ import annotations

import re
import sys
from dataclasses import dataclass
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from llmnav_local.errors import UserError
from llmnav_local.paths import data_path
from llmnav_local.robotics.scene import load_scene_name

KINDS = ("paraphrase", "synonym", "absent", "negation", "typo")
# the goal-decision sets (instructions/decide/KINDS.md holds their rules): in-vocabulary kinds,
# out-of-vocabulary ones, and structure said with other words
IN_KINDS = ("object", "alias", "use")
STRUCTURE_KINDS = ("sequence", "between", "correction")
# a home's rooms: a room said alone, a shared name with its room, said alone (ask), with a here cue
HOME_KINDS = ("room", "room_object", "shared", "here")
DECIDE_KINDS = IN_KINDS + KINDS + ("absent_related", "two") + STRUCTURE_KINDS + HOME_KINDS
ABSENT_KINDS = ("absent", "absent_related")
NONE = "none"  # the target of an absent object: the right answer is to say there is none
SPLITS = ("dev", "calibration", "test", "homes")
# dev: tune on it (the first out-of-vocabulary set and the old test set, whose texts were read);
# calibration: fit the calibration on it; test: sealed, run once (instructions/decide/KINDS.md)
SPLIT_FILES = {"dev": ("oov/dev.toml", "oov/dev_more.toml"), "calibration": ("decide/calibration.toml",),
               "test": ("decide/test.toml",), "homes": ("decide/homes_dev.toml",)}
ROOM = "room:"  # a room's target: "room: kitchen" (its free point, or any point in it)
_SPLIT_RE = re.compile(r"^[a-z0-9_]{1,64}$")
_KEYS = ("scene", "kind", "text", "target")
_OPTIONAL = ("also",)
MAX_TEXT_CHARS = 300


@dataclass(frozen=True)
class Case:
    scene: str
    kind: str
    text: str
    target: str  # an object name of the scene, NONE, "seq: A | B" or "between: A | B"
    also: str = ""  # kind "two": the other object the words fit as well


def oov_dir() -> Path:
    return data_path("instructions") / "oov"


def load_cases(split: str) -> list[Case]:
    """The cases of a split (`SPLIT_FILES`; any other name: `instructions/oov/{split}.toml`),
    validated (scene and target checked against the shipped scenes); a bad file raises UserError
    naming the file, the case and the field."""
    if not isinstance(split, str) or not _SPLIT_RE.match(split):
        raise UserError(f"out-of-vocabulary split must be a name like {' or '.join(SPLITS)}, got {split!r}")
    root = data_path("instructions")
    files = SPLIT_FILES.get(split, (f"oov/{split}.toml",))
    out: list[Case] = []
    for name in files:
        path = root / name
        if not path.is_file():
            have = sorted(SPLITS) + sorted(p.stem for p in oov_dir().glob("*.toml") if p.stem not in ("dev", "dev_more"))
            raise UserError(f"no case file for split '{split}' ({path}); available: {', '.join(have)}")
        out += read_case_file(path)
    return out


def read_case_file(path: Path) -> list[Case]:
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise UserError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise UserError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{path}: not valid TOML: {exc}") from None
    return parse_cases(data, str(path))


def parse_cases(data: dict, source: str = "<cases>") -> list[Case]:
    """Validate a parsed case file (see the module docstring) and build its cases."""
    extra = sorted(set(data) - {"cases"})
    if extra:
        raise UserError(f"{source}: {extra[0]}: unknown field (a case file holds only [[cases]] tables)")
    raw = data.get("cases")
    if not isinstance(raw, list) or not raw:
        raise UserError(f"{source}: cases: need at least one [[cases]] table")
    scenes: dict[str, frozenset[str]] = {}
    seen: dict[str, int] = {}
    out: list[Case] = []
    for k, item in enumerate(raw):
        where = f"{source}: cases[{k}]"
        if not isinstance(item, dict):
            raise UserError(f"{where}: must be a table")
        for key in item:
            if key not in _KEYS + _OPTIONAL:
                raise UserError(f"{where}: {key}: unknown field (allowed: {', '.join(_KEYS + _OPTIONAL)})")
        values = {}
        for key in _KEYS:
            value = item.get(key)
            if value is None:
                raise UserError(f"{where}: {key}: missing (required)")
            if not isinstance(value, str) or not value.strip():
                raise UserError(f"{where}: {key}: expected a non-empty string, got {value!r}")
            values[key] = value.strip()
        if "also" in item:
            if not isinstance(item["also"], str):
                raise UserError(f"{where}: also: expected an object name")
            values["also"] = item["also"].strip()
        case = Case(**values)
        if len(case.text) > MAX_TEXT_CHARS:
            raise UserError(f"{where}: text: longer than {MAX_TEXT_CHARS} characters")
        if case.kind not in DECIDE_KINDS:
            raise UserError(f"{where}: kind: must be one of {', '.join(DECIDE_KINDS)}, got {case.kind!r}")
        if case.scene not in scenes:
            try:
                sc = load_scene_name(case.scene)
                scenes[case.scene] = frozenset([sc.label(o) for o in sc.objects] + [f"{ROOM} {r.name}" for r in sc.rooms])
            except UserError as exc:
                raise UserError(f"{where}: scene: {exc}") from None
        _check_target(where, case, scenes[case.scene])
        key = " ".join(case.text.lower().split())
        if key in seen:
            raise UserError(f"{where}: text: the same as cases[{seen[key]}] ({case.text!r})")
        seen[key] = k
        out.append(case)
    return out


def target_objects(target: str) -> list[str]:
    """The objects a target names: ["fridge"], ["sink", "stove"] for "seq: sink | stove" or
    "between: sink | stove", [] for NONE."""
    if target == NONE:
        return []
    if target.startswith(ROOM):
        return [f"{ROOM} {target[len(ROOM):].strip()}"]
    for lead in ("seq:", "between:"):
        if target.startswith(lead):
            return [p.strip() for p in target[len(lead):].split("|")]
    return [target]


def _check_target(where: str, case: Case, objects: frozenset[str]) -> None:
    if case.kind in ABSENT_KINDS:
        if case.target != NONE:
            raise UserError(f"{where}: target: an absent case has target {NONE!r}, got {case.target!r}")
        return
    if case.target == NONE:
        raise UserError(f"{where}: target: {NONE!r} is only for the absent kinds ({', '.join(ABSENT_KINDS)})")
    names = target_objects(case.target)
    if case.target.startswith("seq:") and len(names) < 2 or case.target.startswith("between:") and len(names) != 2:
        raise UserError(f"{where}: target: {case.target!r} needs two objects (three at most in a sequence)")
    for name in names + ([case.also] if case.also else []):
        if name not in objects:
            raise UserError(f"{where}: target: {name!r} is no object of scene '{case.scene}'; objects: "
                            f"{', '.join(sorted(objects))}"
                            + (f" ({NONE!r} is only for the absent kinds)" if name == NONE else ""))
