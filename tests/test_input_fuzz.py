"""Property-based fuzz (hypothesis) of the four readers of outside input (issue 14): the scene loader,
the transcript loader, the benchmark's records reader and the XML tool-call parser, each on 1,000
generated inputs. The only allowed outcomes are a result or one of the project's own errors
(`llmnav_local.errors`); anything else (a KeyError, a TypeError, a RecursionError ...) fails.

Inputs are part random, part near-valid (a real scene, header or call with one field changed),
so the checks deep inside each reader are reached, not only the first one.
"""
import json
import sys
import tempfile
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from llmnav_local.agent.config import AgentConfig
from llmnav_local.agent.navtools import registry
from llmnav_local.agent.transcript import replay_model
from llmnav_local.agent.xmlcall import ParsedCall, parse_turn
from llmnav_local.bench.metrics import REQUIRED_KEYS
from llmnav_local.bench.records import read_records
from llmnav_local.errors import LlmnavError
from llmnav_local.paths import data_path
from llmnav_local.robotics.scene import (MAX_GRID_CELLS, MAX_OBJECTS, Scene, grid_cells, load_scene_file,
                                         load_scene_name, parse_scene)

FUZZ = settings(max_examples=1000, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much])
WORK = Path(tempfile.mkdtemp(prefix="llmnav-fuzz-"))

# any value TOML or JSON can hold, nested a little; numbers include the awkward ones
scalars = st.one_of(st.none(), st.booleans(), st.integers(), st.integers(-3, 3),
                    st.floats(allow_nan=True, allow_infinity=True), st.floats(-1e4, 1e4),
                    st.text(max_size=12), st.sampled_from(["", " ", "bedroom", "../../etc/passwd", "box", "off", "goal"]))
values = st.recursive(scalars, lambda inner: st.lists(inner, max_size=4)
                      | st.dictionaries(st.text(max_size=8), inner, max_size=4), max_leaves=10)
any_text = st.text(alphabet=st.characters(exclude_categories=()), max_size=200)  # surrogates too


# --- the scene loader ---------------------------------------------------------------------------------

BEDROOM = tomllib.loads(data_path("scenes").joinpath("bedroom.toml").read_text(encoding="utf-8"))
SCENE_KEYS = ["name", "title", "size_m", "wall_thickness_m", "wall_height_m", "robot_start", "objects", "junk"]
OBJECT_KEYS = ["name", "aliases", "category", "shape", "centre_m", "size_m", "yaw_deg", "colour", "uses", "junk"]
numbers = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-2000, 2000), st.integers(-5, 5),
                    st.sampled_from([0.0, 0.1, 1.49, 1.5, 49.0, 50.0, 1000.0, 1e300]))
number_lists = st.lists(numbers, min_size=0, max_size=4)


@st.composite
def scene_tables(draw):
    data = json.loads(json.dumps(BEDROOM))  # a deep copy
    for _ in range(draw(st.integers(1, 4))):
        where = draw(st.sampled_from(["scene", "object", "objects"]))
        if where == "scene":
            key = draw(st.sampled_from(SCENE_KEYS))
            if draw(st.booleans()):
                data.pop(key, None)
            else:
                data[key] = draw(st.one_of(values, number_lists, numbers))
        elif where == "object" and isinstance(data.get("objects"), list) and data["objects"]:
            objs = data["objects"]
            k = draw(st.integers(0, len(objs) - 1))
            if isinstance(objs[k], dict):
                key = draw(st.sampled_from(OBJECT_KEYS))
                objs[k][key] = draw(st.one_of(values, number_lists, numbers, st.lists(st.text(max_size=90), max_size=40)))
        else:
            n = draw(st.sampled_from([0, 1, 199, 200, 201, 10_000]))
            data["objects"] = [dict(BEDROOM["objects"][0], name=f"thing {chr(97 + i % 26)}{i}") for i in range(n)]
    return data


@FUZZ
@given(st.one_of(scene_tables(), st.tuples(st.just("text"), any_text)))
def test_scene_loader_answers_a_scene_or_a_scene_error(case):
    try:
        if isinstance(case, tuple):  # raw file text: TOML or not
            f = WORK / "scene.toml"
            f.write_bytes(case[1].encode("utf-8", "surrogatepass"))
            scene = load_scene_file(f)
        else:
            scene = parse_scene(case, source="<fuzz>")
    except LlmnavError:
        return
    assert isinstance(scene, Scene)
    assert grid_cells(scene.width, scene.depth) <= MAX_GRID_CELLS and len(scene.objects) <= MAX_OBJECTS


# --- the transcript loader ----------------------------------------------------------------------------

GOOD_HEADER = {"type": "header", "instruction": "go to the bed", "scene": "bedroom", "model": "m",
               "config": {"max_steps": 3, "temperature": 0.0}}
GOOD_STEP = {"type": "step", "raw": "<get_husky_position>\n</get_husky_position>"}


@st.composite
def transcript_lines(draw):
    lines = []
    for _ in range(draw(st.integers(0, 5))):
        kind = draw(st.sampled_from(["header", "step", "result", "json", "text"]))
        if kind == "header":
            rec = dict(GOOD_HEADER)
            for key in draw(st.lists(st.sampled_from(["instruction", "scene", "model", "config", "type", "extra"]), max_size=3)):
                if draw(st.booleans()):
                    rec.pop(key, None)
                else:
                    rec[key] = draw(values)
            if draw(st.booleans()):
                rec["config"] = {draw(st.sampled_from([*AgentConfig.__dataclass_fields__, "junk"])): draw(values)}
            lines.append(json.dumps(rec))
        elif kind == "step":
            lines.append(json.dumps({"type": "step", "raw": draw(st.one_of(st.text(max_size=40), values))}))
        elif kind == "result":
            lines.append(json.dumps({"type": "result", **draw(st.dictionaries(st.text(max_size=6), values, max_size=3))}))
        elif kind == "json":
            lines.append(json.dumps(draw(values)))
        else:
            lines.append(draw(st.one_of(any_text, st.just("[" * 5000))))
    return "\n".join(lines) + draw(st.sampled_from(["", "\n"]))


@FUZZ
@given(transcript_lines())
def test_transcript_loader_answers_a_transcript_or_a_user_error(text):
    f = WORK / "transcript.jsonl"
    f.write_bytes(text.encode("utf-8", "surrogatepass"))
    try:
        model, header = replay_model(f)
        # what `replay` does next with the header must hold too
        AgentConfig(**{**header.get("config", {}), "grammar": False, "reasoning": "off"})
        load_scene_name(header["scene"])
    except LlmnavError:
        return
    assert model.outputs and isinstance(header["instruction"], str)


# --- the records reader -------------------------------------------------------------------------------

@st.composite
def records_files(draw):
    lines = []
    for _ in range(draw(st.integers(0, 5))):
        kind = draw(st.sampled_from(["record", "near", "json", "bytes"]))
        if kind in ("record", "near"):
            rec = {"key": f"conventional/-/{draw(st.integers(0, 3))}", "scene": "bedroom", "method": "conventional",
                   **{k: 1.0 for k in REQUIRED_KEYS}}
            if kind == "near":
                key = draw(st.sampled_from(["key", "scene", "method", *REQUIRED_KEYS]))
                if draw(st.booleans()):
                    rec.pop(key)
                else:
                    rec[key] = draw(values)
            lines.append(json.dumps(rec).encode())
        elif kind == "json":
            lines.append(json.dumps(draw(values)).encode())
        else:
            lines.append(draw(st.binary(max_size=40)).replace(b"\n", b""))
    return b"\n".join(lines) + draw(st.sampled_from([b"", b"\n"]))


@FUZZ
@given(records_files())
def test_records_reader_answers_records_or_a_user_error(data):
    f = WORK / "records.jsonl"
    f.write_bytes(data)
    try:
        out = read_records(f)
    except LlmnavError:
        assert f.read_bytes() == data  # a refused file is left as it was
        return
    assert all(isinstance(k, str) and isinstance(r, dict) and r["key"] == k for k, r in out.items())
    assert data.startswith(f.read_bytes())  # at most a cut-off last line is removed


# --- the XML tool-call parser ------------------------------------------------------------------------

TOOLS = list(registry.tools)
PARAMS = sorted({p.name for t in registry for p in t.params})


@st.composite
def tool_calls(draw):
    tag = draw(st.one_of(st.sampled_from(TOOLS), st.text(max_size=8)))
    body = ""
    for _ in range(draw(st.integers(0, 4))):
        child = draw(st.one_of(st.sampled_from(PARAMS), st.text(max_size=6)))
        value = draw(st.one_of(st.text(max_size=20), any_text.map(lambda t: t[:20]),
                               st.floats(allow_nan=True, allow_infinity=True).map(str), st.integers().map(str),
                               st.sampled_from(["fridge", "bed", "map1", "path1", "1.2, -0.5", "<a>x</a>", "&amp;", "]]>"])))
        body += f"<{child}>{value}</{child}>"
    think = draw(st.sampled_from(["", "<thinking>Goal: the bed.</thinking>\n", "<thinking>", "<thinking>\ud800</thinking>"]))
    tail = draw(st.sampled_from(["", "<!DOCTYPE x>", "<?pi?>", "<!-- c -->", "</x>", "\x00"]))
    return f"{think}<{tag}>{body}</{tag}>{tail}"


@FUZZ
@given(st.one_of(tool_calls(), any_text, st.binary(max_size=40), st.none(), st.integers(), st.lists(st.text(max_size=3))))
def test_xml_parser_answers_a_call_or_a_call_error(text):
    try:
        call = parse_turn(text)
    except LlmnavError:
        return
    assert isinstance(call, ParsedCall) and call.tool in registry

