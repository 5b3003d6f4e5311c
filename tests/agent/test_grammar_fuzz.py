"""Grammar fuzz with the REAL embedded SmolLM2-135M: whatever the grammar lets it write must be a valid call.

The real model is the point here: at temperature >= 1.2 it wanders into every corner the
grammar leaves open (optional parameters, numbers, free text, long reasoning), which a hand-written
list would miss. Each generation must parse with `xmlcall.parse_turn` into a tool the grammar
offered, with typed parameters inside their limits and ids/objects that exist; goal_grammar output
must be "<object word>", "point x, y" or "point <place>" followed by GOAL_SUFFIX. A generation cut by max_tokens
counts as a failure (max_tokens is sized above the longest output the grammar allows).

Cost: grammar-constrained sampling runs at ~15-28 tokens/s on one core of this machine (about
40 ms a token: 2/3 decode, 1/3 grammar sampling), and a call is 20-45 tokens, so the 508
generations take 11-15 minutes; STATES is the knob (the goal-phase rows are the cheap ones). The
prompt is a few lines (not the 1.3k-token system prompt), the model is loaded once, and every
state reuses one prompt per instruction so llama.cpp's KV cache skips it.
"""
import re
from collections import Counter

import pytest
from conftest import fake_session

from llmnav_local.agent.grammar import (GOAL_PREFIX, GOAL_SUFFIX, THINK_MAX_CHARS, TurnState, build_grammar,
                                  goal_grammar, goal_words, offered_tools)
from llmnav_local.llm.gguf import find_embedded_model
from llmnav_local.llm.llama import LlamaModel
from llmnav_local.agent.navtools import registry
from llmnav_local.agent.session import Session
from llmnav_local.agent.xmlcall import CallError, parse_turn
from llmnav_local.robotics.relations import split_relation

pytestmark = pytest.mark.slow

SYSTEM = ("You drive a Husky robot in a {room}. Reply with one XML tool call, parameters as child tags:\n"
          "<tool_name>\n<parameter>value</parameter>\n</tool_name>")
INSTRUCTIONS = ["I'm thirsty, take me to the fridge", "go to x = 1.0, y = -0.5", "where are you?",
                "finish the task"]
NUMBER = r"-?[0-9]{1,3}(\.[0-9]{1,3})?"
COORDINATES = re.compile(rf"^{NUMBER}, {NUMBER}$")
# max_tokens: every token is at least one character, so an output's length in characters bounds
# its tokens. The longest call is attempt_completion with 80 characters of text (140 characters).
LONGEST_CALL = 160
LONGEST_POINT = len("point -999.999, -999.999")


def session(stage: str, scene: str = "kitchen") -> Session:
    """"none": nothing yet; "map": map1; "path": map1 + path1 (undriven); "driven": path1 driven."""
    s = fake_session(scene)
    if stage != "none":
        registry.call(s, "create_grid_map", {})
    if stage in ("path", "driven"):
        registry.call(s, "plan_global_path", {"map_id": "map1", "goal": "fridge"})
    if stage == "driven":
        registry.call(s, "motion_control", {"path_id": "path1"})
    return s


CALLED = {"none": [], "map": ["get_scene_info", "create_grid_map"],
          "path": ["get_scene_info", "create_grid_map", "plan_global_path"],
          "driven": ["get_scene_info", "create_grid_map", "plan_global_path", "motion_control"]}
STATE_NOTE = {"none": "", "map": "\nmap1 exists.", "path": "\nmap1 exists. path1 is planned.",
              "driven": "\nmap1 exists. path1 was driven: arrived."}

# (id, stage, kind, reasoning, guard, stated goal, generations per instruction); kitchen unless named
#   kind "call": build_grammar; "goal": goal_grammar (goal mode's first phase);
#   "stated": goal mode's second phase (the call after "<thinking>Goal: the X.</thinking>\n")
STATES = [
    ("none-off", "none", "call", "off", False, None, 7),
    ("none-off-guard", "none", "call", "off", True, None, 5),
    ("map-off", "map", "call", "off", False, None, 7),
    ("map-off-guard", "map", "call", "off", True, None, 5),
    ("path-off", "path", "call", "off", False, None, 7),
    ("path-off-guard", "path", "call", "off", True, None, 5),
    ("driven-off-guard", "driven", "call", "off", True, None, 5),
    ("none-free", "none", "call", "free", False, None, 2),
    ("map-free-guard", "map", "call", "free", True, None, 2),
    ("path-free", "path", "call", "free", False, None, 2),
    ("map-goalroot-guard", "map", "call", "goal", True, None, 3),
    ("map-stated-object", "map", "stated", "off", True, "fridge", 4),
    ("map-stated-point", "map", "stated", "off", True, "point 1.2, -0.5", 3),
    ("goal-phase-one", "none", "goal", "off", True, None, 35),  # cheap: a few tokens each
    ("goal-phase-one-living-room", "none@living_room", "goal", "off", True, None, 35),
]


@pytest.fixture(scope="module")
def model():
    # one thread: llama.cpp's spinning worker threads stall badly when other processes share
    # the two cores, and a 135M model gains little from a second one
    m = LlamaModel.load(find_embedded_model(), n_ctx=1024, n_threads=1)
    yield m
    m.close()


def is_place(text: str, s: Session) -> bool:
    """'between the sink and the stove' / 'left of the fridge', with objects of the scene."""
    parsed = split_relation(text)
    if parsed is None or not text.startswith(parsed[0] + " the "):
        return False
    rel, a, b = parsed
    return a in goal_words(s) and (b in goal_words(s) if rel == "between" else b is None)


def is_goal(text: str, s: Session, *, point_word: bool) -> bool:
    """An object word, coordinates, or a place ("point " before the last two when `point_word`)."""
    if text in goal_words(s):
        return True
    if point_word:
        return text.startswith("point ") and (bool(COORDINATES.match(text[6:])) or is_place(text[6:], s))
    return bool(COORDINATES.match(text)) or is_place(text, s)


def check_call(text: str, s: Session, state: TurnState, reasoning: str, guard: bool, stated: str | None) -> str | None:
    """Why `text` is not a valid call for this state, or None."""
    try:
        call = parse_turn(text)
    except CallError as exc:
        return f"parse: {exc}"
    offered = {t.name: t for t in offered_tools(registry, s, state, guard, stated and stated.removeprefix("point "))}
    if call.tool not in offered:
        return f"tool {call.tool} not offered"
    if reasoning == "free" and len(call.thinking) > THINK_MAX_CHARS:
        return "thinking too long"
    if reasoning == "goal":
        m = re.fullmatch(r"Goal: the (.+)\.", call.thinking)
        if not m or not is_goal(m.group(1), s, point_word=True):
            return f"goal thinking {call.thinking!r}"
    if reasoning == "off" and call.thinking:
        return "thinking without reasoning"
    for p in offered[call.tool].params:
        if p.name not in call.args:
            if p.required:
                return f"missing {p.name}"
            continue
        if guard and not p.required:
            return f"optional {p.name} under guard"
        v, kind = call.args[p.name], p.spec.kind
        if kind == "number" and not (type(v) is float and p.spec.minimum <= v <= p.spec.maximum):
            return f"{p.name}={v!r}"
        if kind == "robot_id" and v != 1:
            return f"robot_id={v!r}"
        if kind == "map_id" and v not in s.maps:
            return f"map_id={v!r}"
        if kind == "path_id" and (v not in s.paths or (guard and s.paths[v].driven)):
            return f"path_id={v!r}"
        if kind == "goal":
            want = stated.removeprefix("point ") if stated else None
            if (want is not None and v != want) or not is_goal(v, s, point_word=False):
                return f"goal={v!r}"
        if kind == "text" and not (isinstance(v, str) and 0 < len(v) <= p.spec.max_len and "<" not in v):
            return f"{p.name}={v!r}"
    return None


def check_goal(text: str, s: Session) -> str | None:
    if not text.endswith(GOAL_SUFFIX):
        return "no goal suffix"
    body = text[: -len(GOAL_SUFFIX)]
    return None if is_goal(body, s, point_word=True) else f"goal {body!r}"


def test_the_fuzz_covers_enough():
    total = sum(n for *_, n in STATES) * len(INSTRUCTIONS)
    assert total >= 500, total
    kinds = {(stage.split("@")[0], kind, reasoning, guard) for _, stage, kind, reasoning, guard, _, _ in STATES}
    assert {k[0] for k in kinds} == {"none", "map", "path", "driven"}
    assert {k[2] for k in kinds} == {"off", "free", "goal"} and {k[3] for k in kinds} == {False, True}
    assert any(k[1] == "goal" for k in kinds) and any(k[1] == "stated" for k in kinds)


@pytest.mark.parametrize("sid, stage, kind, reasoning, guard, stated, n", STATES, ids=[s[0] for s in STATES])
def test_every_generation_is_a_valid_call(model, sid, stage, kind, reasoning, guard, stated, n):
    stage, _, scene = stage.partition("@")
    s = session(stage, scene or "kitchen")
    state = TurnState(list(CALLED[stage]))
    if kind == "goal":
        word = max(len(w) for w in goal_words(s))
        longest = max(LONGEST_POINT, word, len("point between the  and the ") + 2 * word)
        grammar, max_tokens = goal_grammar(s), longest + len(GOAL_SUFFIX) + 5
    else:
        goal_value = stated and stated.removeprefix("point ")
        grammar = build_grammar(s, state, reasoning=reasoning, guard=guard, stated_goal=goal_value)
        max_tokens = LONGEST_CALL + (THINK_MAX_CHARS + 30 if reasoning == "free" else 40)
    failures, cut, count = Counter(), 0, 0
    examples = []
    for k, instruction in enumerate(INSTRUCTIONS):
        prompt = model.format_chat([{"role": "system", "content": SYSTEM.format(room=s.scene.title.lower())},
                                    {"role": "user", "content": instruction + STATE_NOTE[stage]}])
        if kind in ("goal", "stated"):
            prompt += GOAL_PREFIX + (stated + GOAL_SUFFIX if kind == "stated" else "")
        for i in range(n):
            out = model.complete(prompt, grammar, max_tokens=max_tokens, temperature=1.2 + 0.1 * (i % 4),
                                 seed=1000 * k + i)
            count += 1
            if out.stop_reason != "stop":
                cut += 1
                examples.append(("cut", out.text))
                continue
            why = check_goal(out.text, s) if kind == "goal" else check_call(out.text, s, state, reasoning, guard, stated)
            if why:
                failures[why] += 1
                examples.append((why, out.text))
    print(f"\n{sid}: {count} generations, {sum(failures.values())} invalid, {cut} cut by max_tokens")
    assert count == n * len(INSTRUCTIONS)
    assert (cut, dict(failures)) == (0, {}), examples[:5]
