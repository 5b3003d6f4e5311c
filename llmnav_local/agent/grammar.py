"""The GBNF grammar of one model turn, generated from the tool registry and the live session.

One turn = an optional bounded reasoning block + exactly one XML tool call, parameters as child
tags, one per line::

    <thinking>The user wants the sofa.</thinking>
    <plan_global_path>
    <map_id>map1</map_id>
    <goal>sofa</goal>
    </plan_global_path>

Enumerated kinds come from the live state: object names and aliases of the loaded scene, ids of
the maps and paths created so far. A tool whose required id does not exist yet is left out, so
the grammar carries the paper's feedforward rule: no `plan_global_path` before a map, no
`motion_control` before a path. With `guard` on (for small models) the grammar also leaves out
calls that cannot make progress (a second `get_scene_info` or one after planning, a map when
one exists, a pose query whose answer is already in the context, driving a path twice,
completing before anything was driven).

Hand-written fragments (numbers, free text) live in `grammars/common.gbnf`.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

from llmnav_local.agent.language import ENGLISH
from llmnav_local.llm.config import REASONING_MODES
from llmnav_local.llm.gbnf import GrammarBuilder, alternatives, literal, rule_name
from llmnav_local.paths import data_path
from llmnav_local.robotics.relations import ONE_OBJECT
from llmnav_local.agent.navtools import registry as default_registry
from llmnav_local.agent.registry import Offer, Registry, Tool
from llmnav_local.agent.session import Session

THINK_MAX_CHARS = 300
GUARD_TEXT_CHARS = 48


@dataclass
class TurnState:
    """What the grammar needs to know about the conversation besides the session's maps and paths."""

    called: list[str] = field(default_factory=list)  # tool names called so far, in order
    failed: list[bool] = field(default_factory=list)  # per call: did the tool fail
    goal_mark: int = 0  # index into `called` where the current goal (or instruction) began
    finished: bool = False  # the agent stated that every goal of the instruction is reached

    def record(self, tool: str, ok: bool = True) -> None:
        self.called.append(tool)
        self.failed.append(not ok)

    def new_goal(self, finished: bool = False) -> None:
        self.goal_mark, self.finished = len(self.called), finished

    def since_goal(self) -> tuple[tuple[str, bool], ...]:
        """(tool, succeeded) for every call since the current goal was set."""
        failed = self.failed + [False] * (len(self.called) - len(self.failed))
        return tuple((tool, not bad) for tool, bad in zip(self.called[self.goal_mark:], failed[self.goal_mark:]))


def common_rules() -> dict[str, str]:
    """Rules from grammars/common.gbnf (name -> body)."""
    rules = {}
    for line in data_path("grammars").joinpath("common.gbnf").read_text().splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        name, body = line.split("::=", 1)
        rules[name.strip()] = body.strip()
    return rules


def goal_words(session: Session) -> list[str]:
    return [w for o in session.scene.objects for w in o.words]


def offered_tools(reg: Registry, session: Session, state: TurnState, guard: bool,
                  stated_goal: str | None = None) -> list[Tool]:
    """Tools the model may call now: their ids exist, and with the guard, their own progress rule
    holds, the last call is not repeated (same call, same answer) and a finished goal list leaves
    only the tools that end the task."""
    ending = [tool for tool in reg if tool.ends_task]
    if guard and state.finished:
        return ending
    offer = Offer(session, tuple(state.called), stated_goal, state.since_goal(), state.finished)
    # the same call again gives the same answer: after a success, or after a failure whose
    # arguments the stated goal fixes; a failed call the model writes itself may be corrected
    last = state.called[-1] if guard and state.called else None
    if last is not None and state.since_goal() and state.since_goal()[-1][1] is False and stated_goal is None:
        last = None
    tools = [tool for tool in reg
             if not (tool.needs and not session.ids(tool.needs))
             and not (guard and not tool.makes_progress(offer))
             and tool.name != last]
    return tools or ending


def build_grammar(session: Session, state: TurnState | None = None, *, reasoning: str = "off",
                  guard: bool = False, reg: Registry | None = None, stated_goal: str | None = None) -> str:
    """GBNF text for the next turn (validated).

    `stated_goal`: the goal the model just wrote in its reasoning ("goal" mode's two-phase turn);
    a goal parameter may then only repeat it, so the call cannot contradict the reasoning.
    With `guard`, optional parameters are left out (their defaults apply): small models fill
    them with noise.
    """
    if reasoning not in REASONING_MODES:
        raise ValueError(f"reasoning must be one of {REASONING_MODES}, got {reasoning!r}")
    reg = reg or default_registry
    state = state or TurnState()
    builder = GrammarBuilder()
    tools = offered_tools(reg, session, state, guard, stated_goal)
    calls = []
    for tool in tools:
        parts = [literal(f"<{tool.name}>\n")]
        for p in tool.params:
            if guard and not p.required:
                continue
            if p.spec.kind == "goal" and stated_goal is not None:
                if "stated-goal" not in builder:
                    builder.add("stated-goal", literal(stated_goal))
                value_rule = "stated-goal"
            else:
                value_rule = _value_rule(builder, p, session, guard)
            tag = literal(f"<{p.name}>") + " " + value_rule + " " + literal(f"</{p.name}>\n")
            parts.append(tag if p.required else f"( {tag} )?")
        parts.append(literal(f"</{tool.name}>"))
        calls.append(builder.add("call-" + rule_name(tool.name), " ".join(parts)))
    builder.add("call", " | ".join(calls))
    if reasoning == "off":
        builder.add("root", "call")
    elif reasoning == "free":
        builder.add("root", f'( {literal("<thinking>")} think {literal("</thinking>")} "\\n" )? call')
        builder.add("think", f"[^<]{{1,{THINK_MAX_CHARS}}}")
    else:  # "goal": the model states its goal where plain language expects it (as goal_grammar), then calls
        _goal_body(builder, session)
        builder.add("stated", f"object-name | {literal(POINT_WORD)} ( coordinates | place )")
        builder.add("root", f"{literal(GOAL_PREFIX)} stated {literal(GOAL_SUFFIX)} call")
    _add_common(builder)
    return builder.text()


_LITERAL_RE = re.compile(r'"(?:\\.|[^"\\])*"')
_NAME_RE = re.compile(r"[a-zA-Z0-9-]+")


def _add_common(builder: GrammarBuilder) -> None:
    """Add the common.gbnf rules the grammar refers to, directly or through each other."""
    common = common_rules()
    todo = list(builder.rules.values())
    while todo:
        body = _LITERAL_RE.sub(" ", todo.pop())
        body = re.sub(r"\[[^\]]*\]", " ", body)  # character classes
        for name in _NAME_RE.findall(body):
            if name in common and name not in builder:
                builder.add(name, common[name])
                todo.append(common[name])


# The leads' words are the goal language's (instructions/language/en.toml, agent/language.py)
GOAL_PREFIX = ENGLISH.lead("goal")  # "<thinking>Goal: the "
GOAL_SUFFIX = ".</thinking>\n"
POINT_WORD = ENGLISH.lead("point")  # "Goal: the point 1.2, -0.5."
FINISHED = ENGLISH.lead("finished")  # "<thinking>All goals reached.</thinking>": nothing left but to complete


def stated_goal_value(stated: str) -> str:
    """The goal parameter that repeats a stated goal: "point 1.2, -0.5" -> "1.2, -0.5",
    "point left of the bed" -> "left of the bed"."""
    return stated[len(POINT_WORD):] if stated.startswith(POINT_WORD) else stated


def point_grammar() -> str:
    """The rest of a point goal after GOAL_PREFIX + POINT_WORD: "1.2, -0.5" then GOAL_SUFFIX."""
    builder = GrammarBuilder()
    builder.add("root", f"coordinates {literal(GOAL_SUFFIX)}")
    _add_common(builder)
    return builder.text()


def goal_grammar(session: Session) -> str:
    """Phase one of a "goal" turn: after GOAL_PREFIX, an object word or coordinates, then GOAL_SUFFIX."""
    builder = GrammarBuilder()
    builder.add("root", f"( object-name | {literal(POINT_WORD)} ( coordinates | place ) ) {literal(GOAL_SUFFIX)}")
    builder.add("object-name", alternatives(goal_words(session)))
    _add_place(builder)
    _add_common(builder)
    return builder.text()


def finish_grammar() -> str:
    """After "<thinking>": either every goal is reached, or another goal follows."""
    builder = GrammarBuilder()
    builder.add("root", alternatives([FINISHED, GOAL_PREFIX[len("<thinking>"):]]))
    return builder.text()


def _add_place(builder: GrammarBuilder) -> None:
    """place ::= "between the " object " and the " object | "left of the " object | ..."""
    if "place" in builder:
        return
    one = alternatives([f"{rel} the " for rel in ONE_OBJECT])
    builder.add("place", f'{literal("between the ")} object-name {literal(" and the ")} object-name | '
                         f"( {one} ) object-name")


def _goal_body(builder: GrammarBuilder, session: Session) -> str:
    if "object-name" not in builder:
        builder.add("object-name", alternatives(goal_words(session)))
    _add_place(builder)
    return "object-name | coordinates | place"


def _value_rule(builder: GrammarBuilder, p, session: Session, guard: bool) -> str:
    kind = p.spec.kind
    if kind == "number" and p.spec.minimum is not None and p.spec.maximum is not None:
        # every value with up to 2 decimals inside [min, max]: the model cannot write 999
        name = rule_name(f"number-{p.name}")
        if name not in builder:
            lo, hi = math.ceil(p.spec.minimum * 100 - 1e-9), math.floor(p.spec.maximum * 100 + 1e-9)
            builder.add(name, alternatives(f"{n / 100:.2f}".rstrip("0").rstrip(".") for n in range(lo, hi + 1)))
        return name
    if kind == "number":
        return "number"
    if kind == "integer":
        return "integer"
    if kind == "robot_id":
        return literal("1")
    if kind == "text":
        # small models ramble to the limit, a token a digit: the guard keeps their text short
        n = min(p.spec.max_len, GUARD_TEXT_CHARS) if guard else p.spec.max_len
        name = f"text-{n}"
        if name not in builder:
            # no markup characters, no control characters, not blank: it must parse as XML text
            builder.add(name, f"[^<>&\\x00-\\x20] [^<>&\\x00-\\x1F]{{0,{n - 1}}}")
        return name
    if kind == "object":
        if "object-name" not in builder:
            builder.add("object-name", alternatives(goal_words(session)))
        return "object-name"
    if kind == "goal":
        if "goal-value" not in builder:
            builder.add("goal-value", _goal_body(builder, session))
        return "goal-value"
    if kind == "map_id":
        if "map-id" not in builder:
            builder.add("map-id", alternatives(session.ids("map_id")))
        return "map-id"
    if kind == "path_id":
        if "path-id" not in builder:
            ids = session.ids("path_id", guard=guard) or session.ids("path_id")
            builder.add("path-id", alternatives(ids))
        return "path-id"
    raise ValueError(f"{p.name}: no grammar for kind {kind!r}")
