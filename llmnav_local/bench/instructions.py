"""Instruction families: natural-language instructions with their ground truth attached.

A family is one TOML file in `bench/instructions/` (shipped) or in a folder named by
$LLMNAV_FAMILIES (os.pathsep list; a later file with the same name wins)::

    name = "object"                  # how reports and --families call it, [a-z0-9_]
    kind = "object"                  # which ground-truth rule it uses (default: name), see KINDS
    description = "..."
    templates = ["Go to the {object}.", "Take me to the {object}."]

A user adds templates, or a whole new family of a known kind ("polite" with kind = "object"),
without code. Placeholders per kind (each template must use all of them, and no others):

    coordinates  {x} {y}            truth: the point (the random point trials)
    object       {object}           truth: the object (its approach point)
    alias        {alias}            truth: the object the alias names
    implicit     {use}              truth: the only object of the scene serving that use (a use
                                    two objects share, or naming an object, is never asked)
    spatial      {a} {b}            truth: the midpoint of the centres; success at the nearest
                                    reachable free point to it
    multi        {first} {second}   truth: both objects in order; success at the second's
                                    approach point (planned from the first's)

Kind-specific keys: implicit takes `noun_templates`, `verbs` and a `[phrases]` table (see its
file); spatial takes `max_pair_distance_m`.

Every task is drawn from (seed, scene, family, index) alone, so the first N tasks of a family
are the same whatever N is, and the same on every run.
"""
from __future__ import annotations

import math
import os
import string
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

import numpy as np

from llmnav_local.agent.rooms import agent_view
from llmnav_local.bench.reference import ReferencePlanner
from llmnav_local.bench.trialset import ApproachPoints, SceneTrials, scene_rng
from llmnav_local.errors import UserError
from llmnav_local.paths import data_path
from llmnav_local.robotics.grid import OccupancyGrid
from llmnav_local.robotics.scene import Scene, normalize_word

KINDS: dict[str, frozenset[str]] = {
    "coordinates": frozenset({"x", "y"}),
    "object": frozenset({"object"}),
    "alias": frozenset({"alias"}),
    "implicit": frozenset({"use"}),
    "spatial": frozenset({"a", "b"}),
    "multi": frozenset({"first", "second"}),
}
_KEYS = {"name", "kind", "description", "templates", "noun_templates", "verbs", "phrases", "max_pair_distance_m"}
DEFAULT_MAX_PAIR_M = 4.0


@dataclass(frozen=True)
class Family:
    name: str
    kind: str
    description: str
    templates: tuple[str, ...]
    noun_templates: tuple[str, ...] = ()
    verbs: frozenset[str] = frozenset()
    phrases: dict = field(default_factory=dict)  # use -> tuple of sentences
    max_pair_distance_m: float = DEFAULT_MAX_PAIR_M
    source: str = ""


@dataclass
class Task:
    """One instruction to carry out from one start, with its ground truth.

    `goals` are the expected goals in order, each {"object": name or None, "xy": [x, y]}: for an
    object the approach point, for a point the point itself (SU is checked against these);
    `goal_xy` is the point success is judged against [m].
    """

    id: str
    scene: str
    family: str
    kind: str
    instruction: str
    start_index: int
    start: tuple[float, float, float]
    goals: list[dict]
    goal_xy: tuple[float, float]
    reachable: bool
    shortest_m: float | None
    trial: str | None = None  # the underlying point/object trial, where there is one
    meta: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        return asdict(self)


# --- loading ----------------------------------------------------------------------------------

def family_dirs() -> list[Path]:
    dirs = [data_path("instructions")]
    dirs += [Path(p) for p in os.environ.get("LLMNAV_FAMILIES", "").split(os.pathsep) if p]
    return dirs


def _fields(template: str) -> set[str]:
    return {f.split(".")[0].split("[")[0] for _, f, _, _ in string.Formatter().parse(template) if f is not None}


def _strings(source: str, data: dict, key: str, required: bool = False) -> tuple[str, ...]:
    value = data.get(key, ...)
    if value is ...:
        if required:
            raise UserError(f"{source}: {key}: missing (required)")
        return ()
    if not isinstance(value, list) or not value or not all(isinstance(v, str) and v.strip() for v in value):
        raise UserError(f"{source}: {key}: expected a non-empty list of strings, got {value!r}")
    return tuple(v.strip() for v in value)


def parse_family(data: dict, source: str = "<family>") -> Family:
    """Validate one family table (parsed TOML); errors name the file and the field."""
    for key in data:
        if key not in _KEYS:
            raise UserError(f"{source}: {key}: unknown field (allowed: {', '.join(sorted(_KEYS))})")
    name = data.get("name")
    if not isinstance(name, str) or not name or not all(c.isalnum() or c == "_" for c in name) or name != name.lower():
        raise UserError(f"{source}: name: expected a lower-case identifier [a-z0-9_], got {name!r}")
    kind = data.get("kind", name)
    if kind not in KINDS:
        raise UserError(f"{source}: kind: must be one of {', '.join(KINDS)}, got {kind!r}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise UserError(f"{source}: description: expected a string")
    templates = _strings(source, data, "templates", required=True)
    nouns = _strings(source, data, "noun_templates")
    want = KINDS[kind]
    for key, group in (("templates", templates), ("noun_templates", nouns)):
        for t in group:
            try:
                got = _fields(t)
            except ValueError as exc:
                raise UserError(f"{source}: {key}: {t!r}: {exc}") from None
            if got != want:
                raise UserError(f"{source}: {key}: {t!r} must use exactly the placeholders "
                                f"{', '.join('{' + w + '}' for w in sorted(want))} (kind {kind})")
    verbs = frozenset(v.lower() for v in _strings(source, data, "verbs"))
    raw_phrases = data.get("phrases", {})
    if not isinstance(raw_phrases, dict):
        raise UserError(f"{source}: phrases: expected a table of use = [sentences]")
    phrases = {}
    for use, sentences in raw_phrases.items():
        if isinstance(sentences, str):
            sentences = [sentences]
        phrases[normalize_word(use)] = _strings(source, {use: sentences}, use, required=True)
    max_pair = data.get("max_pair_distance_m", DEFAULT_MAX_PAIR_M)
    if isinstance(max_pair, bool) or not isinstance(max_pair, (int, float)) or not max_pair > 0:
        raise UserError(f"{source}: max_pair_distance_m: expected a number > 0, got {max_pair!r}")
    return Family(name, kind, description.strip(), templates, nouns, verbs, phrases, float(max_pair), source)


def load_family_file(path: str | Path) -> Family:
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise UserError(f"{path}: cannot read family file ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{path}: not valid TOML: {exc}") from None
    return parse_family(data, str(path))


def load_families() -> dict[str, Family]:
    """Family name -> Family, in file-name order; later folders override earlier ones."""
    found: dict[str, Family] = {}
    for d in family_dirs():
        for f in sorted(Path(d).glob("*.toml")):
            fam = load_family_file(f)
            found[fam.name] = fam
    return found


# --- generation -------------------------------------------------------------------------------

class TaskBuilder:
    """Builds the tasks of any family for one scene, sharing the planners and trial sets."""

    def __init__(self, scene: Scene, trials: SceneTrials, grid: OccupancyGrid, ref: ReferencePlanner):
        # a home's tasks say each object by a name of its own ("the kitchen sink"), as the agent reads it
        self.scene, self.trials, self.grid, self.ref = agent_view(scene), trials, grid, ref
        self.approach = ApproachPoints(grid)

    def build(self, family: Family, n: int | None = None) -> list[Task]:
        """The first `n` tasks of `family` (all of them when n is None)."""
        if family.kind == "coordinates":
            base = self.trials.point
            return [self._point_task(family, k, t) for k, t in enumerate(base[:n] if n is not None else base)]
        if family.kind == "object":
            base = self.trials.object
            return [self._object_task(family, k, t) for k, t in enumerate(base[:n] if n is not None else base)]
        subjects = self.subjects(family)
        S = len(self.trials.starts)
        total = S * len(subjects)
        count = total if n is None else min(n, total)
        tasks = []
        for k in range(count):
            s = k % S
            subject = subjects[(s + k // S) % len(subjects)]  # Latin square over starts
            tasks.append(self._subject_task(family, k, s, subject))
        return tasks

    # -- subjects: what a family can ask about in this scene, shuffled by the seed --
    def subjects(self, family: Family) -> list[tuple]:
        sc = self.scene
        objs = sc.objects
        if family.kind == "alias":
            out = [(o.name, a) for o in objs for a in o.aliases]
        elif family.kind == "implicit":
            words = {normalize_word(w) for o in objs for w in o.words}
            owners: dict[str, list[str]] = {}
            for o in objs:
                for u in dict.fromkeys(normalize_word(u) for u in o.uses):
                    owners.setdefault(u, []).append(o.name)
            # a use naming another object ("watch tv" of the sofa, "tv" of the tv stand) has no
            # single right answer: leave it out, like a use two objects share
            def names_other(use: str, owner: str) -> bool:
                padded = f" {use} "
                return any(f" {w} " in padded for o in objs if o.name != owner for w in map(normalize_word, o.words))

            out = [(names[0], u) for u, names in owners.items()
                   if len(names) == 1 and u not in words and not names_other(u, names[0])]
        elif family.kind == "spatial":
            out = []
            for i, a in enumerate(objs):
                for b in objs[i + 1:]:
                    mid = ((a.centre[0] + b.centre[0]) / 2, (a.centre[1] + b.centre[1]) / 2)
                    if (math.dist(a.centre, b.centre) <= family.max_pair_distance_m
                            and all(o.distance_to(*mid) > 0 for o in objs)):
                        out.append((a.name, b.name))
        elif family.kind == "multi":
            out = [(a.name, b.name) for a in objs for b in objs if a.name != b.name]
        else:  # pragma: no cover - KINDS is closed
            raise AssertionError(family.kind)
        if not out:
            raise UserError(f"family '{family.name}' ({family.kind}) has nothing to ask in scene '{sc.name}'")
        order = scene_rng(self.trials.seed, sc.name, family.name, "subjects").permutation(len(out))
        return [out[i] for i in order]

    # -- one task --
    def _rng(self, family: Family, k: int) -> np.random.Generator:
        return scene_rng(self.trials.seed, self.scene.name, family.name, k)

    def _pick(self, family: Family, k: int, options) -> str:
        return options[int(self._rng(family, k).integers(len(options)))]

    def _length(self, *points) -> float | None:
        total = 0.0
        for a, b in zip(points, points[1:]):
            total += self.ref.shortest_length(a, b)
        return round(total, 4) if math.isfinite(total) else None

    def _task(self, family, k, s, instruction, goals, goal_xy, trial=None, meta=None, reachable=None,
              shortest=None):
        start = self.trials.starts[s]
        ok = goal_xy is not None
        if ok and shortest is None:
            via = [g["xy"] for g in goals[:-1]]  # multi: through the first goal's approach point
            shortest = self._length(start[:2], *via, goal_xy)
        return Task(f"{self.scene.name}-{family.name}-{k:03d}", self.scene.name, family.name, family.kind,
                    instruction, s, tuple(start), goals,
                    tuple(goal_xy) if ok else (math.nan, math.nan),
                    (ok and shortest is not None) if reachable is None else reachable,
                    shortest, trial, dict(meta or {}))

    def _point_task(self, family, k, t):
        template = self._pick(family, k, family.templates)
        text = template.format(x=t.goal_xy[0], y=t.goal_xy[1])
        return self._task(family, k, t.start_index, text, [{"object": None, "xy": list(t.goal_xy)}], t.goal_xy,
                          trial=t.id, meta={"template": template}, reachable=t.reachable, shortest=t.shortest_m)

    def _object_task(self, family, k, t):
        template = self._pick(family, k, family.templates)
        goal = None if math.isnan(t.goal_xy[0]) else t.goal_xy
        return self._task(family, k, t.start_index, template.format(object=t.object),
                          [{"object": t.object, "xy": list(t.goal_xy)}], goal, trial=t.id,
                          meta={"template": template}, reachable=t.reachable, shortest=t.shortest_m)

    def _subject_task(self, family, k, s, subject):
        start_xy = self.trials.starts[s][:2]
        kind = family.kind
        if kind in ("alias", "implicit"):
            name, word = subject
            obj = self.scene.object(name)
            goal = self.approach(obj, start_xy)
            if kind == "alias":
                template = self._pick(family, k, family.templates)
                text = template.format(alias=word)
                meta = {"alias": word, "template": template}
            else:
                text, template = self._implicit_text(family, k, word)
                meta = {"use": word, "template": template}
            return self._task(family, k, s, text, [{"object": name, "xy": _xy(goal)}], goal, meta=meta)
        if kind == "spatial":
            a, b = (self.scene.object(w) for w in subject)
            if self._rng(family, k).integers(2):
                a, b = b, a  # either order in the sentence
            mid = (round((a.centre[0] + b.centre[0]) / 2, 4), round((a.centre[1] + b.centre[1]) / 2, 4))
            goal = self.approach.to_point(mid, start_xy)
            template = self._pick(family, k, family.templates)
            return self._task(family, k, s, template.format(a=a.name, b=b.name), [{"object": None, "xy": list(mid)}],
                              goal, meta={"between": [a.name, b.name], "template": template})
        if kind == "multi":
            first, second = (self.scene.object(w) for w in subject)
            g1 = self.approach(first, start_xy)
            g2 = self.approach(second, g1) if g1 is not None else None
            template = self._pick(family, k, family.templates)
            return self._task(family, k, s, template.format(first=first.name, second=second.name),
                              [{"object": first.name, "xy": _xy(g1)}, {"object": second.name, "xy": _xy(g2)}],
                              g2, meta={"template": template})
        raise AssertionError(kind)  # pragma: no cover

    def _implicit_text(self, family: Family, k: int, use: str) -> tuple[str, str]:
        if use in family.phrases:
            text = self._pick(family, k, family.phrases[use])
            return text, text
        verb = use.split()[0] in family.verbs
        group = family.templates if verb or not family.noun_templates else family.noun_templates
        template = self._pick(family, k, group)
        return template.format(use=use), template


def _xy(p) -> list[float] | None:
    return [round(float(p[0]), 4), round(float(p[1]), 4)] if p is not None else None
