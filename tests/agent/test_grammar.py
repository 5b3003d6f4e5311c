"""The turn grammar, built from the tool registry and the live session.

No model weights: grammars are checked as text (rules, enumerations, `gbnf.validate_gbnf`) and
with llama.cpp's own grammar engine on the three vocab-only GGUFs in tests/data/vocab
(`model.grammar_allows`), which is what constrains a real model's sampling. Sessions use the
real tools on the kitchen scene with a tiny fake world (a fixed pose; `drive` arrives at the
goal), so a map, a path and a finished drive can exist without PyBullet.
"""
import re
from pathlib import Path
from typing import Annotated

import pytest
from conftest import FakeWorld, fake_session

from llmnav_local.llm.gbnf import parse_gbnf, rule_name, validate_gbnf
from llmnav_local.agent.grammar import (GOAL_PREFIX, GOAL_SUFFIX, TurnState, build_grammar, goal_grammar,
                                  offered_tools)
from llmnav_local.llm.llama import Vocab, grammar_allows
from llmnav_local.agent.prompt import system_prompt, tool_section
from llmnav_local.robotics.scene import load_scene
from llmnav_local.agent.navtools import registry
from llmnav_local.agent.registry import Registry, Spec
from llmnav_local.agent.session import Session
from llmnav_local.agent.xmlcall import CallError, parse_turn

VOCAB_DIR = Path(__file__).resolve().parents[1] / "data" / "vocab"
VOCABS = ["phi-3", "qwen2", "starcoder"]
TOOLS = ["get_husky_position", "get_scene_info", "create_grid_map", "plan_global_path", "motion_control",
         "attempt_completion"]
PARAMS = {"get_husky_position": ["robot_id"], "get_scene_info": [],
          "create_grid_map": ["resolution", "inflation_radius"], "plan_global_path": ["map_id", "goal"],
          "motion_control": ["path_id", "max_speed"], "attempt_completion": ["result"]}
KITCHEN_WORDS = [
    "fridge", "refrigerator", "freezer", "icebox", "counter", "countertop", "worktop", "kitchen counter",
    "sink", "kitchen sink", "tap", "faucet", "dishwasher", "dish washer", "stove", "cooker", "oven", "range",
    "hob", "pantry", "pantry cabinet", "larder", "cupboard", "kitchen island", "island", "breakfast bar",
    "dining table", "kitchen table", "table", "trash bin", "bin", "trash can", "garbage", "rubbish bin",
    "waste bin", "shelf", "kitchen shelf", "shelving", "open shelf",
]


def kitchen_session() -> Session:
    return fake_session("kitchen")


def with_map() -> Session:
    s = kitchen_session()
    assert registry.call(s, "create_grid_map", {})["map_id"] == "map1"
    return s


def with_path(goal: str = "fridge") -> Session:
    s = with_map()
    assert registry.call(s, "plan_global_path", {"map_id": "map1", "goal": goal})["path_id"] == "path1"
    return s


def driven(goal: str = "fridge") -> Session:
    s = with_path(goal)
    assert registry.call(s, "motion_control", {"path_id": "path1"})["arrived"] is True
    return s


def rules(grammar: str) -> dict[str, str]:
    """name -> body, one rule per line (how GrammarBuilder writes them)."""
    return dict(line.split(" ::= ", 1) for line in grammar.splitlines() if line)


def alternatives_of(body: str) -> list[str]:
    """The string literals of an alternatives() body: '"a" | "b c"' -> ['a', 'b c']."""
    return [m.encode().decode("unicode_escape") for m in re.findall(r'"((?:\\.|[^"\\])*)"', body)]


def offered(grammar: str) -> list[str]:
    """Tool names the `call` rule offers, in order."""
    names = {rule_name(t): t for t in TOOLS}
    return [names[ref[len("call-"):]] for ref in rules(grammar)["call"].split(" | ")]


def tags(text: str) -> set[str]:
    return set(re.findall(r"</?([a-z_]+)>", text))


# --- (a) the prompt's tool section and the grammar come from the same registry -------------

def test_tool_section_lists_exactly_the_registered_tools_and_parameters():
    section = tool_section()
    assert re.findall(r"^## (\S+)$", section, re.M) == TOOLS
    for block in section.split("\n\n"):
        name = block.splitlines()[0][3:]
        assert re.findall(r"^- (\w+) \(", block, re.M) == PARAMS[name]
    assert "<" not in section  # no XML in the tool section: nothing there looks like a call
    assert [t.name for t in registry] == TOOLS


def test_grammar_with_map_and_path_offers_every_tool_and_parameter():
    g = build_grammar(with_path(), guard=False)
    assert offered(g) == TOOLS
    r = rules(g)
    for tool, params in PARAMS.items():
        body = r["call-" + rule_name(tool)]
        assert body.startswith(f'"<{tool}>\\n"') and body.endswith(f'"</{tool}>"')
        assert re.findall(r'"<(\w+)>"', body) == params  # parameter tags, in registry order
    # nothing else in the grammar looks like a tag: only tools and their parameters
    assert tags(g.replace("\\n", "\n")) == set(TOOLS) | {p for ps in PARAMS.values() for p in ps}


def test_prompt_and_grammar_agree_on_tags():
    g = build_grammar(with_path(), guard=False)
    section = tool_section()
    grammar_tags = tags(g.replace("\\n", "\n"))
    section_names = set(re.findall(r"^## (\S+)$", section, re.M)) | set(re.findall(r"^- (\w+) \(", section, re.M))
    assert grammar_tags == section_names


def test_system_prompt_example_uses_only_registered_tags():
    """Every tag of the system prompt is a paper section, the syntax placeholder, or a real tool/parameter."""
    sections = {"tool_use", "syntax", "protocol", "tools", "task_execution", "physical_constraints", "tool_chain",
                "feedback_loop", "dynamic_adjustment", "example", "tool_name", "parameter_name", "thinking", "room"}
    text = system_prompt(load_scene("kitchen"), "goal")
    real = set(TOOLS) | {p for ps in PARAMS.values() for p in ps}
    assert tags(text) - sections <= real
    assert {"get_scene_info", "create_grid_map", "plan_global_path", "motion_control", "attempt_completion",
            "map_id", "goal", "path_id"} <= tags(text)  # the reference workflow is shown
    assert "1.0" not in text.split("<example>")[1] and "sofa" not in text  # no number or object to copy


def test_the_room_comes_last_and_everything_before_it_is_the_same_in_every_room(any_scene):
    """The shared part is cached once per model; a room of one's own evaluates only its room section."""
    from llmnav_local.agent.prompt import shared_part

    text = system_prompt(any_scene, "goal")
    shared = shared_part(text)
    assert shared and text.startswith(shared) and shared == shared_part(system_prompt(load_scene("kitchen"), "goal"))
    room = text[len(shared):]
    assert room.startswith("<room>") and room.rstrip().endswith("</room>")
    words = {w for o in any_scene.objects for w in [o.name, *o.words]}
    assert not {w for w in words if re.search(rf"\b{re.escape(w)}\b", shared)}, "the room's objects in the shared part"
    assert all(o.name in room for o in any_scene.objects) and any_scene.title.lower() in room


# --- (b) enumeration from the live state ---------------------------------------------------

def test_object_names_and_aliases_are_the_goal_alternatives():
    g = build_grammar(with_map(), guard=False)
    assert alternatives_of(rules(g)["object-name"]) == KITCHEN_WORDS
    assert rules(g)["goal-value"] == "object-name | coordinates | place"
    assert rules(g)["coordinates"] == 'number ", " number'


def test_each_scene_enumerates_its_own_words(any_scene):
    s = Session(any_scene, world=FakeWorld(0.0, 0.0))
    registry.call(s, "create_grid_map", {})
    words = alternatives_of(rules(build_grammar(s))["object-name"])
    assert words == [w for o in any_scene.objects for w in (o.name, *o.aliases)]


def test_no_map_means_no_plan_and_no_motion_control():
    g = build_grammar(kitchen_session(), guard=False)
    assert offered(g) == ["get_husky_position", "get_scene_info", "create_grid_map", "attempt_completion"]
    assert "<plan_global_path>" not in g and "<motion_control>" not in g
    assert "map-id" not in rules(g) and "path-id" not in rules(g) and "object-name" not in rules(g)


def test_map_ids_appear_once_created():
    s = with_map()
    g = build_grammar(s, guard=False)
    assert rules(g)["map-id"] == '"map1"'
    assert "<motion_control>" not in g and "path-id" not in rules(g)  # feedforward: no path yet
    registry.call(s, "create_grid_map", {"resolution": 0.1})
    assert rules(build_grammar(s, guard=False))["map-id"] == '"map1" | "map2"'


def test_path_ids_appear_once_planned():
    s = with_path()
    assert rules(build_grammar(s, guard=False))["path-id"] == '"path1"'
    registry.call(s, "plan_global_path", {"map_id": "map1", "goal": "sink"})
    assert rules(build_grammar(s, guard=False))["path-id"] == '"path1" | "path2"'
    registry.call(s, "motion_control", {"path_id": "path1"})
    # guard off: a driven path may be driven again; guard on: only the undriven one
    assert rules(build_grammar(s, guard=False))["path-id"] == '"path1" | "path2"'
    assert rules(build_grammar(s, guard=True))["path-id"] == '"path2"'


def test_guard_drops_optional_parameters():
    g = build_grammar(with_path(), guard=True)
    for optional in ("robot_id", "resolution", "inflation_radius", "max_speed"):
        assert f"<{optional}>" not in g
    assert rules(g)["call-motion-control"] == '"<motion_control>\\n" "<path_id>" path-id "</path_id>\\n" "</motion_control>"'
    assert rules(build_grammar(with_map(), guard=True))["call-get-husky-position"] == \
        '"<get_husky_position>\\n" "</get_husky_position>"'


def test_guard_drops_a_second_scene_info_and_a_second_map():
    s = with_map()
    state = TurnState(["get_scene_info", "create_grid_map"])
    assert offered(build_grammar(s, state, guard=True)) == ["get_husky_position", "plan_global_path"]
    assert offered(build_grammar(s, state, guard=False)) == [
        "get_husky_position", "get_scene_info", "create_grid_map", "plan_global_path", "attempt_completion"]


def test_guard_drops_replanning_while_a_path_is_undriven():
    s = with_path()
    state = TurnState(["create_grid_map", "plan_global_path"])
    # a path exists: scene facts no longer help, nor the pose (the planner started from the true pose)
    assert offered(build_grammar(s, state, guard=True)) == ["motion_control"]
    registry.call(s, "motion_control", {"path_id": "path1"})
    state.called.append("motion_control")
    # driven: planning is back (to somewhere else), driving is gone, completion is allowed,
    # and the pose is in the drive's result
    assert offered(build_grammar(s, state, guard=True)) == ["plan_global_path", "attempt_completion"]
    assert "get_husky_position" in offered(build_grammar(s, state, guard=False))


def test_guard_offers_the_pose_query_only_while_its_answer_is_unknown():
    s = kitchen_session()
    assert "get_husky_position" in offered(build_grammar(s, TurnState([]), guard=True))
    assert "get_husky_position" not in offered(build_grammar(s, TurnState(["get_husky_position"]), guard=True))
    assert "get_husky_position" not in offered(build_grammar(s, TurnState(["get_husky_position", "get_scene_info"]),
                                                             guard=True))
    assert "get_husky_position" in offered(build_grammar(s, TurnState(["get_husky_position"]), guard=False))


def test_guard_keeps_small_model_text_short():
    """Free text in a required parameter is cut to GUARD_TEXT_CHARS; an optional one is left out."""
    reg = Registry()

    @reg.tool
    def say(session, text: Annotated[str, Spec("what to say", "text", max_len=80)]) -> dict:
        """Say something."""
        return {}

    s = kitchen_session()
    assert "{0,47}" in build_grammar(s, guard=True, reg=reg) and "{0,79}" in build_grammar(s, guard=False, reg=reg)
    driven_state = TurnState(["create_grid_map", "plan_global_path", "motion_control"])
    assert "<result>" not in build_grammar(driven("fridge"), driven_state, guard=True)  # optional: left out
    assert "{0,79}" in build_grammar(driven("fridge"), driven_state, guard=False)


def test_guard_offers_completion_only_once_the_goal_is_settled():
    """No false success: completion needs a drive (or a failed plan) since the goal was set."""
    s = with_map()
    assert "attempt_completion" not in offered(build_grammar(s, TurnState(["get_scene_info"] * 6), guard=True))
    assert "attempt_completion" in offered(build_grammar(s, TurnState(["get_scene_info"]), guard=False))
    failed = TurnState(["create_grid_map", "plan_global_path"], [False, True])
    assert "attempt_completion" in offered(build_grammar(s, failed, guard=True))
    s = driven("fridge")
    state = TurnState(["create_grid_map", "plan_global_path", "motion_control"])
    assert "attempt_completion" in offered(build_grammar(s, state, guard=True))
    state.new_goal()  # a new instruction (chat) or the next goal: the old drive does not count
    assert "attempt_completion" not in offered(build_grammar(s, state, guard=True))
    state.new_goal(finished=True)
    assert offered(build_grammar(s, state, guard=True)) == ["attempt_completion"]


def test_guard_stops_replanning_after_two_drives_toward_one_goal():
    s = driven("fridge")
    s.drives[-1]["arrived"] = False  # the drive ended short (stuck)
    once = TurnState(["create_grid_map", "plan_global_path", "motion_control"])
    assert "plan_global_path" in offered(build_grammar(s, once, guard=True, stated_goal="fridge"))
    twice = TurnState(once.called + ["plan_global_path", "motion_control"])
    assert offered(build_grammar(s, twice, guard=True, stated_goal="fridge")) == ["attempt_completion"]


def test_guard_never_offers_the_same_call_twice_in_a_row():
    s = kitchen_session()
    assert "get_scene_info" in offered(build_grammar(s, TurnState(), guard=True))
    assert "get_husky_position" not in offered(build_grammar(s, TurnState(["get_husky_position"]), guard=True))
    assert "get_husky_position" in offered(build_grammar(s, TurnState(["get_husky_position"]), guard=False))


def test_guard_drops_planning_again_to_the_object_just_reached():
    s = driven("fridge")
    state = TurnState(["create_grid_map", "plan_global_path", "motion_control"])
    names = lambda goal: [t.name for t in offered_tools(registry, s, state, True, goal)]  # noqa: E731
    assert "plan_global_path" not in names("fridge")
    assert "plan_global_path" not in names("refrigerator")  # an alias of the same object
    assert "plan_global_path" in names("sink")


def test_guard_drops_planning_again_to_the_point_just_reached():
    # BUG (grammar._arrived_at): a point path is labelled "1.20, -0.50" (2 decimals) but the stated
    # goal is "1.2, -0.5" as the model wrote it; the string comparison fails, so the guard offers
    # plan_global_path to the point the robot already stands on.
    s = driven("1.2, -0.5")
    state = TurnState(["create_grid_map", "plan_global_path", "motion_control"])
    names = [t.name for t in offered_tools(registry, s, state, True, "1.2, -0.5")]
    assert "plan_global_path" not in names


def test_stated_goal_restricts_the_goal_slot_to_that_literal():
    s = with_map()
    g = build_grammar(s, guard=True, stated_goal="dining table")
    r = rules(g)
    assert r["stated-goal"] == '"dining table"'
    assert r["call-plan-global-path"] == ('"<plan_global_path>\\n" "<map_id>" map-id "</map_id>\\n" '
                                          '"<goal>" stated-goal "</goal>\\n" "</plan_global_path>"')
    assert "goal-value" not in r and "object-name" not in r
    assert rules(build_grammar(s, guard=True, stated_goal="1.2, -0.5"))["stated-goal"] == '"1.2, -0.5"'


def test_goal_mode_root_states_the_goal_then_calls():
    g = build_grammar(with_map(), reasoning="goal", guard=True)
    assert rules(g)["root"] == f'"{GOAL_PREFIX}" stated ".</thinking>\\n" call'
    assert rules(g)["stated"] == 'object-name | "point " ( coordinates | place )'  # as the two-phase turn says it
    assert GOAL_PREFIX == "<thinking>Goal: the "
    assert alternatives_of(rules(g)["object-name"]) == KITCHEN_WORDS


def test_goal_grammar_is_an_object_word_a_point_or_a_place_then_the_suffix():
    g = goal_grammar(kitchen_session())
    assert rules(g)["root"] == '( object-name | "point " ( coordinates | place ) ) ".</thinking>\\n"'
    assert GOAL_SUFFIX == ".</thinking>\n"
    assert alternatives_of(rules(g)["object-name"]) == KITCHEN_WORDS
    assert set(rules(g)) == {"root", "object-name", "coordinates", "number", "place"}
    assert rules(g)["place"].startswith("\"between the \" object-name \" and the \" object-name | ")


def test_reasoning_modes_change_only_the_root():
    s = with_path()
    off, free = rules(build_grammar(s, reasoning="off")), rules(build_grammar(s, reasoning="free"))
    assert off["root"] == "call"
    assert free["root"] == '( "<thinking>" think "</thinking>" "\\n" )? call'
    assert free["think"] == "[^<]{1,300}"
    assert {k: v for k, v in free.items() if k not in ("root", "think")} == {k: v for k, v in off.items() if k != "root"}
    with pytest.raises(ValueError, match=r"^reasoning must be one of \('off', 'free', 'goal'\), got 'loud'$"):
        build_grammar(s, reasoning="loud")


def _all_states():
    for make in (kitchen_session, with_map, with_path, driven):
        for reasoning in ("off", "free", "goal"):
            for guard in (False, True):
                for called in ([], ["get_scene_info", "create_grid_map", "plan_global_path", "motion_control"]):
                    for stated in (None, "fridge", "1.2, -0.5"):
                        yield make, reasoning, guard, called, stated


def test_every_generated_grammar_validates():
    sessions = {}
    n = 0
    for make, reasoning, guard, called, stated in _all_states():
        s = sessions.setdefault(make, make())
        g = build_grammar(s, TurnState(list(called)), reasoning=reasoning, guard=guard, stated_goal=stated)
        validate_gbnf(g)
        names = [r.name for r in parse_gbnf(g)]
        assert names[0] == "root" and len(names) == len(set(names))
        n += 1
    validate_gbnf(goal_grammar(kitchen_session()))
    assert n == 4 * 3 * 2 * 2 * 3


# --- (c) llama.cpp's grammar engine on real vocabularies ------------------------------------

@pytest.fixture(scope="module", params=VOCABS)
def vocab(request):
    v = Vocab.load(VOCAB_DIR / f"ggml-vocab-{request.param}.gguf")
    yield v
    v.close()


@pytest.fixture(scope="module")
def grammars():
    return {"none": build_grammar(kitchen_session()), "map": build_grammar(with_map()),
            "path": build_grammar(with_path()), "goal": goal_grammar(kitchen_session()),
            "stated": build_grammar(with_map(), guard=True, stated_goal="fridge")}


ALLOWED = [
    ("map", "<plan_global_path>\n<map_id>map1</map_id>\n<goal>dining table</goal>\n</plan_global_path>"),
    ("map", "<plan_global_path>\n<map_id>map1</map_id>\n<goal>-1.25, 0.5</goal>\n</plan_global_path>"),
    ("path", "<motion_control>\n<path_id>path1</path_id>\n<max_speed>0.8</max_speed>\n</motion_control>"),
    ("none", "<create_grid_map>\n<resolution>0.1</resolution>\n</create_grid_map>"),
    ("none", "<attempt_completion>\n<result>Arrived at the fridge.</result>\n</attempt_completion>"),
    ("goal", "kitchen island.</thinking>\n"),
    ("goal", "point 1.5, -2.0.</thinking>\n"),
    ("stated", "<plan_global_path>\n<map_id>map1</map_id>\n<goal>fridge</goal>\n</plan_global_path>"),
    ("goal", "point between the sink and the stove.</thinking>\n"),
    ("goal", "point left of the fridge.</thinking>\n"),
]
REJECTED = [
    ("map", "<plan_global_path>\n<map_id>map1</map_id>\n<goal>toaster</goal>\n</plan_global_path>"),  # no such object
    ("map", "<plan_global_path>\n<map_id>map2</map_id>\n<goal>fridge</goal>\n</plan_global_path>"),  # no such map
    ("path", "<motion_control>\n<path_id>path9</path_id>\n</motion_control>"),  # no such path
    ("path", "<make_coffee>\n</make_coffee>"),  # no such tool
    ("none", "<motion_control>\n<path_id>path1</path_id>\n</motion_control>"),  # no path yet
    ("none", "<plan_global_path>\n<map_id>map1</map_id>\n<goal>fridge</goal>\n</plan_global_path>"),  # no map yet
    ("path", "<plan_global_path>\n<goal>fridge</goal>\n<map_id>map1</map_id>\n</plan_global_path>"),  # order fixed
    ("path", "<get_scene_info>\n</get_scene_info>\n<get_scene_info>\n</get_scene_info>"),  # one call per turn
    ("goal", "toaster.</thinking>\n"),
    ("goal", "point between the sink.</thinking>\n"),  # "between" needs two objects
    ("goal", "point under the sink.</thinking>\n"),  # not a relation the geometry knows
    ("stated", "<plan_global_path>\n<map_id>map1</map_id>\n<goal>sink</goal>\n</plan_global_path>"),  # not the stated goal
]


@pytest.mark.parametrize("state, text", ALLOWED, ids=[f"{s}:{t[:28]}" for s, t in ALLOWED])
def test_valid_calls_are_allowed(vocab, grammars, state, text):
    assert grammar_allows(vocab, grammars[state], text)


@pytest.mark.parametrize("state, text", REJECTED, ids=[f"{s}:{t[:28]}" for s, t in REJECTED])
def test_invalid_calls_are_rejected(vocab, grammars, state, text):
    assert not grammar_allows(vocab, grammars[state], text)


def test_a_call_cut_short_is_not_complete(vocab, grammars):
    text = "<plan_global_path>\n<map_id>map1</map_id>\n<goal>fridge</goal>\n"
    assert grammar_allows(vocab, grammars["map"], text, complete=False)
    assert not grammar_allows(vocab, grammars["map"], text)


# What the grammar lets a model write must also parse (xmlcall.parse_turn). These fail today:
# BUG 1 (grammars/common.gbnf `number`, grammar._value_rule): numbers ignore the parameter's
#   minimum/maximum, so "<resolution>999</resolution>" is grammatical but parse_turn rejects it
#   ("<resolution> must be between 0.02 and 0.2, got 999"); SmolLM2 at temperature 1.2 writes
#   such values (see test_grammar_fuzz.py).
# BUG 2 (grammar._value_rule, kind "text": `[^<\n]{1,N}`): free text may contain '&', "]]>" or
#   control characters (not well-formed XML) or be only spaces (empty after strip).
GRAMMATICAL_BUT_INVALID = [
    ("none", "<create_grid_map>\n<resolution>999</resolution>\n</create_grid_map>"),
    ("path", "<motion_control>\n<path_id>path1</path_id>\n<max_speed>250</max_speed>\n</motion_control>"),
    ("none", "<attempt_completion>\n<result>Tom & Jerry</result>\n</attempt_completion>"),
    ("none", "<attempt_completion>\n<result>a ]]> b</result>\n</attempt_completion>"),
    ("none", "<attempt_completion>\n<result>\x0b</result>\n</attempt_completion>"),
    ("none", "<attempt_completion>\n<result>   </result>\n</attempt_completion>"),
]


@pytest.fixture(scope="module")
def phi3():
    with Vocab.load(VOCAB_DIR / "ggml-vocab-phi-3.gguf") as v:
        yield v


@pytest.mark.parametrize("state, text", GRAMMATICAL_BUT_INVALID,
                         ids=["resolution-999", "max_speed-250", "ampersand", "cdata-end", "control-char", "blank"])
def test_what_the_grammar_allows_parses(phi3, grammars, state, text):
    with pytest.raises(CallError):
        parse_turn(text)
    assert not grammar_allows(phi3, grammars[state], text)


def test_guard_drops_scene_facts_once_the_goal_is_stated():
    from conftest import fake_session

    s = fake_session("kitchen")
    assert "get_scene_info" in offered(build_grammar(s, TurnState(), guard=True))
    stated = offered(build_grammar(s, TurnState(), guard=True, stated_goal="fridge"))
    assert "get_scene_info" not in stated and "create_grid_map" in stated
    assert "get_scene_info" in offered(build_grammar(s, TurnState(), guard=False, stated_goal="fridge"))
