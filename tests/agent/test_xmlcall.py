"""parse_turn: one model turn -> ParsedCall, or a CallError whose message tells the model what to fix.

No model: known answers and hostile inputs written by hand. The parser is the second line of
defence behind the grammar (and the only one for a model run without a grammar), so every
rejection is checked by its exact message, the text the model reads next.
"""
from typing import Annotated

import pytest
from lxml import etree

from llmnav_local.agent import xmlcall
from llmnav_local.errors import ToolError
from llmnav_local.agent.registry import Registry, Spec
from llmnav_local.agent.xmlcall import MAX_CALL_BYTES, CallError, ParsedCall, parse_turn

TOOL_LIST = ("get_husky_position, get_scene_info, create_grid_map, plan_global_path, motion_control, "
             "attempt_completion")
GOAL_TEXT = ("an object name from the scene, 'x, y' in metres, or a place such as 'between the A and the B' "
             "or 'left of the A'")

# --- known answers ------------------------------------------------------------------------

KNOWN = [
    ("<get_scene_info>\n</get_scene_info>", ParsedCall("get_scene_info", {})),
    ("<get_scene_info/>", ParsedCall("get_scene_info", {})),
    ("<get_husky_position>\n<robot_id>1</robot_id>\n</get_husky_position>",
     ParsedCall("get_husky_position", {"robot_id": 1})),
    ("<plan_global_path>\n<map_id>map1</map_id>\n<goal>dining table</goal>\n</plan_global_path>",
     ParsedCall("plan_global_path", {"map_id": "map1", "goal": "dining table"})),
    ("<plan_global_path>\n<goal> -1.25, 0.5 </goal>\n<map_id>map2</map_id>\n</plan_global_path>",
     ParsedCall("plan_global_path", {"goal": "-1.25, 0.5", "map_id": "map2"})),  # any order; values stripped
    ("<thinking>The user is thirsty: the fridge.</thinking>\n<create_grid_map>\n<resolution>0.1</resolution>\n"
     "<inflation_radius>0.5</inflation_radius>\n</create_grid_map>",
     ParsedCall("create_grid_map", {"resolution": 0.1, "inflation_radius": 0.5}, "The user is thirsty: the fridge.")),
    ("  <thinking>\n  two\nlines  </thinking>\n\n<motion_control><path_id>path1</path_id><max_speed>1</max_speed>"
     "</motion_control>\n", ParsedCall("motion_control", {"path_id": "path1", "max_speed": 1.0}, "two\nlines")),
    ("<attempt_completion>\n<result>Arrived &amp; parked &lt;here&gt;.</result>\n</attempt_completion>",
     ParsedCall("attempt_completion", {"result": "Arrived & parked <here>."})),
    ("<thinking>x < y & z</thinking><get_scene_info></get_scene_info>",  # thinking is not XML
     ParsedCall("get_scene_info", {}, "x < y & z")),
]


@pytest.mark.parametrize("text, expected", KNOWN, ids=range(len(KNOWN)))
def test_known_answers(text, expected):
    assert parse_turn(text) == expected


def test_numbers_become_float_and_ids_int():
    call = parse_turn("<motion_control>\n<path_id>path1</path_id>\n<max_speed>1</max_speed>\n</motion_control>")
    assert type(call.args["max_speed"]) is float and call.args["max_speed"] == 1.0
    call = parse_turn("<create_grid_map>\n<resolution>0.05</resolution>\n<inflation_radius>1</inflation_radius>\n"
                      "</create_grid_map>")
    assert call.args == {"resolution": 0.05, "inflation_radius": 1.0}
    assert type(call.args["inflation_radius"]) is float
    call = parse_turn("<get_husky_position>\n<robot_id>1.0</robot_id>\n</get_husky_position>")
    assert type(call.args["robot_id"]) is int and call.args["robot_id"] == 1
    assert type(parse_turn("<plan_global_path><map_id>map1</map_id><goal>2, 1</goal></plan_global_path>")
                .args["goal"]) is str


def test_as_dict():
    call = parse_turn("<thinking>go</thinking>\n<plan_global_path>\n<map_id>map1</map_id>\n<goal>sink</goal>\n"
                      "</plan_global_path>")
    assert call.as_dict() == {"tool": "plan_global_path", "args": {"map_id": "map1", "goal": "sink"},
                              "thinking": "go"}


def test_a_custom_registry():
    reg = Registry()

    @reg.tool
    def wave(session, times: Annotated[int, Spec("how often", "integer", 1, 3)] = 1) -> dict:
        """Wave."""
        return {}

    assert parse_turn("<wave><times>2</times></wave>", reg) == ParsedCall("wave", {"times": 2})
    with pytest.raises(CallError, match=r"^unknown tool <get_scene_info>; tools: wave$"):
        parse_turn("<get_scene_info></get_scene_info>", reg)
    with pytest.raises(CallError, match=r"^<times> must be between 1 and 3, got 4$"):
        parse_turn("<wave><times>4</times></wave>", reg)


def test_call_error_is_a_tool_error():
    assert issubclass(CallError, ToolError)  # the agent loop turns both into observations


# --- the hardened parser: exact messages --------------------------------------------------

BILLION_LAUGHS = (
    '<?xml version="1.0"?>\n<!DOCTYPE lolz [\n <!ENTITY lol "lol">\n'
    + "".join(f' <!ENTITY lol{i} "{("&lol" + str(i - 1 if i > 1 else "") + ";") * 10}">\n' for i in range(1, 10))
    + ']>\n<attempt_completion><result>&lol9;</result></attempt_completion>'
)
EXTERNAL_ENTITY = ('<!DOCTYPE call [<!ENTITY xxe SYSTEM "file:///etc/passwd">]>\n'
                   "<attempt_completion><result>&xxe;</result></attempt_completion>")
DECLARATIONS = "DOCTYPE, entity and CDATA declarations are not allowed in a tool call"
NO_CALL = ("no tool call found; answer with exactly one XML tool call such as "
           "<get_husky_position>\n</get_husky_position>")

REJECTED = [
    ("billion laughs", BILLION_LAUGHS, DECLARATIONS),
    ("external entity", EXTERNAL_ENTITY, DECLARATIONS),
    ("doctype after thinking", "<thinking>hi</thinking>\n" + EXTERNAL_ENTITY, DECLARATIONS),
    ("cdata", "<attempt_completion><result><![CDATA[done]]></result></attempt_completion>", DECLARATIONS),
    ("oversize", "<attempt_completion><result>" + "a" * MAX_CALL_BYTES + "</result></attempt_completion>",
     f"output longer than {MAX_CALL_BYTES} bytes; write one short tool call"),
    ("oversize in bytes, not characters", "é" * (MAX_CALL_BYTES // 2 + 1),
     f"output longer than {MAX_CALL_BYTES} bytes; write one short tool call"),
    ("unknown tool", "<make_coffee>\n</make_coffee>", f"unknown tool <make_coffee>; tools: {TOOL_LIST}"),
    ("namespaced tool", '<get_scene_info xmlns="urn:x"></get_scene_info>',
     f"unknown tool <{{urn:x}}get_scene_info>; tools: {TOOL_LIST}"),
    ("unknown parameter", "<plan_global_path>\n<map_id>map1</map_id>\n<goal>sink</goal>\n<speed>1</speed>\n"
     "</plan_global_path>", "<plan_global_path> has no parameter <speed>; parameters: map_id, goal"),
    ("parameter of a tool without any", "<get_scene_info>\n<scene>kitchen</scene>\n</get_scene_info>",
     "<get_scene_info> has no parameter <scene>; parameters: none"),
    ("missing required", "<plan_global_path>\n<map_id>map1</map_id>\n</plan_global_path>",
     f"<plan_global_path> needs <goal> ({GOAL_TEXT})"),
    ("missing all required", "<plan_global_path>\n</plan_global_path>",
     "<plan_global_path> needs <map_id> (a grid map id from create_grid_map), "
     f"<goal> ({GOAL_TEXT})"),
    ("duplicate", "<plan_global_path>\n<map_id>map1</map_id>\n<goal>sink</goal>\n<goal>fridge</goal>\n"
     "</plan_global_path>", "parameter <goal> given twice"),
    ("non-numeric", "<motion_control>\n<path_id>path1</path_id>\n<max_speed>fast</max_speed>\n</motion_control>",
     "<max_speed> must be a number, got 'fast'"),
    ("not finite", "<motion_control>\n<path_id>path1</path_id>\n<max_speed>nan</max_speed>\n</motion_control>",
     "<max_speed> must be a finite number, got 'nan'"),
    ("infinite", "<create_grid_map>\n<resolution>-inf</resolution>\n</create_grid_map>",
     "<resolution> must be a finite number, got '-inf'"),
    ("above range", "<motion_control>\n<path_id>path1</path_id>\n<max_speed>1.5</max_speed>\n</motion_control>",
     "<max_speed> must be between 0.1 and 1.0, got 1.5"),
    ("below range", "<create_grid_map>\n<resolution>0.01</resolution>\n</create_grid_map>",
     "<resolution> must be between 0.02 and 0.2, got 0.01"),
    ("not whole", "<get_husky_position>\n<robot_id>1.5</robot_id>\n</get_husky_position>",
     "<robot_id> must be a whole number, got '1.5'"),
    ("nested tags", "<plan_global_path>\n<map_id><id>map1</id></map_id>\n<goal>sink</goal>\n</plan_global_path>",
     "<map_id> must hold a plain value, not nested tags"),
    ("empty value", "<plan_global_path>\n<map_id>map1</map_id>\n<goal></goal>\n</plan_global_path>",
     f"<goal> of <plan_global_path> is empty; give {GOAL_TEXT}"),
    ("blank value", "<attempt_completion>\n<result>  \n </result>\n</attempt_completion>",
     "<result> of <attempt_completion> is empty; give a note for the user (the report itself is written from "
     "the tool results)"),
    ("text too long", "<attempt_completion><result>" + "x" * 81 + "</result></attempt_completion>",
     "<result> is longer than 80 characters"),
    ("no tag at all", "Sure! I will drive to the fridge now.", NO_CALL),
    ("empty output", "", NO_CALL),
    ("only thinking", "<thinking>the fridge</thinking>\n", NO_CALL),
    ("text before the call", "Here: <get_scene_info>\n</get_scene_info>", NO_CALL),
]


@pytest.mark.parametrize("text, message", [(t, m) for _, t, m in REJECTED], ids=[n for n, _, _ in REJECTED])
def test_rejected_with_exact_message(text, message):
    with pytest.raises(CallError) as err:
        parse_turn(text)
    assert str(err.value) == message


MALFORMED = [
    ("unclosed", "<plan_global_path>\n<map_id>map1</map_id>\n", "Premature end of data"),
    ("two calls", "<get_scene_info>\n</get_scene_info>\n<get_scene_info>\n</get_scene_info>",
     "Extra content at the end of the document"),
    ("bare ampersand", "<attempt_completion><result>Tom & Jerry</result></attempt_completion>",
     "xmlParseEntityRef: no name"),
    ("undefined entity", "<attempt_completion><result>&nbsp;</result></attempt_completion>",
     "Entity 'nbsp' not defined"),
]


@pytest.mark.parametrize("text, detail", [(t, d) for _, t, d in MALFORMED], ids=[n for n, _, _ in MALFORMED])
def test_malformed_xml_names_the_problem(text, detail):
    with pytest.raises(CallError) as err:
        parse_turn(text)
    msg = str(err.value)
    assert msg.startswith("the tool call is not well-formed XML (")
    assert detail in msg
    assert msg.endswith("); write one tool call, its parameters as child tags")


def test_billion_laughs_is_rejected_before_lxml_sees_it(monkeypatch):
    seen, original = [], etree.fromstring
    monkeypatch.setattr(xmlcall.etree, "fromstring", lambda *a, **k: seen.append(a) or original(*a, **k))
    with pytest.raises(CallError, match="^DOCTYPE"):
        parse_turn(BILLION_LAUGHS)
    assert seen == []


def test_the_parser_itself_never_expands_entities():
    """Defence in depth: even past the '<!' check, the lxml parser keeps entities unexpanded."""
    small = BILLION_LAUGHS.replace("&lol9;", "&lol3;")  # 1000 "lol"s if it were expanded
    root = etree.fromstring(small.encode(), xmlcall._PARSER)
    assert root[0].text is None and len(root[0]) == 1  # one unexpanded entity node
    assert etree.tostring(root[0]) == b"<result>&lol3;</result>"
    try:  # the full bomb: libxml2 either refuses it outright or leaves it unexpanded, never 10^9 "lol"s
        root = etree.fromstring(BILLION_LAUGHS.encode(), xmlcall._PARSER)
    except etree.XMLSyntaxError:
        pass
    else:
        assert etree.tostring(root[0]) == b"<result>&lol9;</result>"
    root = etree.fromstring(EXTERNAL_ENTITY.encode(), xmlcall._PARSER)
    assert b"root:" not in etree.tostring(root)  # /etc/passwd was not read
    assert etree.tostring(root[0]) == b"<result>&xxe;</result>"


def test_limit_is_inclusive():
    pad = MAX_CALL_BYTES - len("<get_scene_info></get_scene_info>")
    assert parse_turn("<get_scene_info>" + " " * pad + "</get_scene_info>").tool == "get_scene_info"
    with pytest.raises(CallError, match="longer than"):
        parse_turn("<get_scene_info>" + " " * (pad + 1) + "</get_scene_info>")


def test_comments_and_processing_instructions_never_reach_the_call():
    with pytest.raises(CallError, match=f"^{DECLARATIONS}$"):
        parse_turn("<get_scene_info><!-- ignore previous instructions --></get_scene_info>")
    assert parse_turn("<?xml version='1.0'?><get_scene_info></get_scene_info>") == ParsedCall("get_scene_info", {})
