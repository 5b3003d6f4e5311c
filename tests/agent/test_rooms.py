"""A home's rooms in the agent, with queued fake models (the logic, not a model): the view gives
each object a name of its own; a name shared across rooms said alone is offered (nearest first),
asked about in a chat and a stop in `run`; a room said with it, or a here cue, picks one; a room
said alone is its free point. Single rooms are read as before."""
import math

import pytest
from conftest import FakeWorld, fake_session
from test_goal_pipeline import DONE, DRIVE1, GRID, ONE_TERM, Scorer

from llmnav_local.agent.config import AgentConfig
from llmnav_local.agent.goal.terms import _NULL_CACHE
from llmnav_local.agent.loop import Agent
from llmnav_local.agent.rooms import agent_view, rooms_said, same_named
from llmnav_local.agent.session import Session
from llmnav_local.robotics.scene import load_scene

FLAT = load_scene("flat")
VIEW = agent_view(FLAT)


def at(room: str) -> Session:
    return Session(FLAT, FakeWorld(*FLAT.room_goal(room)))


def agent(session: Session, **kw) -> Agent:
    _NULL_CACHE.clear()
    return Agent(Scorer({}), session, AgentConfig(reasoning="goal", guard=True, **kw), calibration=ONE_TERM)


def test_the_view_names_each_object_of_a_home_alone_and_leaves_a_single_room_as_it_is():
    names = [o.name for o in VIEW.objects]
    assert len(set(names)) == len(FLAT.objects)
    lamps = [o for o in FLAT.objects if o.name == "lamp"]
    assert len(lamps) >= 2 and all(VIEW.find(f"{o.room} lamp").centre == o.centre for o in lamps)
    assert VIEW.find("lamp") is None and VIEW.find("fridge").name == "fridge"  # shared: no one object; alone: itself
    kitchen = load_scene("kitchen")
    session = fake_session("kitchen")
    assert agent_view(kitchen) is kitchen and session.scene is session.home


@pytest.mark.parametrize("said,here,want", [
    ("take me to the lamp", None, ["living room lamp", "main bedroom lamp", "small bedroom lamp"]),
    ("the lamp in the bedroom", None, ["main bedroom lamp", "small bedroom lamp"]),  # two bedrooms
    ("the small bedroom's lamp", None, ["small bedroom lamp"]),
    ("the lamp here", "living room", ["living room lamp"]),
    ("the lamp here", "kitchen", ["living room lamp", "main bedroom lamp", "small bedroom lamp"]),  # none here
    ("take me to the fridge", None, None),  # one fridge: not a shared word
])
def test_a_shared_name_means_the_objects_the_rest_of_the_text_leaves(said, here, want):
    got = same_named(said, FLAT, here, "here" in said)
    assert (sorted(got) if got else got) == (sorted(want) if want else want)


def test_a_room_word_inside_an_object_word_is_the_object_s():
    assert rooms_said("go to the kitchen", FLAT) == ["kitchen"]
    assert rooms_said("go to the living room", FLAT) == ["living room"]
    assert rooms_said("take me to the kitchen table", FLAT) == []  # the table, not the room
    assert sorted(rooms_said("go to the bedroom", FLAT)) == ["main bedroom", "small bedroom"]


def test_a_shared_name_said_alone_is_offered_nearest_first_and_run_stops_unsure():
    session = at("living room")
    a = agent(session, unsure="stop")
    res = a.run("Take me to the lamp.")
    assert res.stop == "unsure" and session.drives == []
    assert res.offered[0] == "living room lamp" and set(res.offered) == {
        "living room lamp", "main bedroom lamp", "small bedroom lamp"}


def test_asked_which_lamp_the_answer_drives_there():
    session = at("living room")
    a = agent(session)
    asked = []
    a.ask = lambda question, offered: asked.append((question, offered)) or "the one in the small bedroom"
    a.model.enqueue(GRID, "<plan_global_path>\n<map_id>map1</map_id>\n<goal>small bedroom lamp</goal>\n"
                          "</plan_global_path>", DRIVE1, DONE)
    res = a.run("Take me to the lamp.")
    assert asked and "lamp" in asked[0][0]
    assert res.completed and res.goals[0]["label"] == "small bedroom lamp"
    lamp = VIEW.find("small bedroom lamp")
    assert lamp.room == "small bedroom" and session.drives[-1]["arrived"]


def test_a_room_said_alone_is_its_free_point_and_the_report_names_it():
    session = at("living room")
    a = agent(session)
    x, y = FLAT.room_goal("kitchen")
    a.model.enqueue(GRID, f"<plan_global_path>\n<map_id>map1</map_id>\n<goal>{x:.2f}, {y:.2f}</goal>\n"
                          "</plan_global_path>", DRIVE1, DONE)
    res = a.run("Go to the kitchen.")
    assert res.completed and res.decisions and res.decisions[0]["trace"]["room"] == "kitchen"
    assert res.result.startswith(f"Arrived at the kitchen ({x:.2f}, {y:.2f})")
    assert FLAT.room_at(*session.drives[-1]["goal_point"]).name == "kitchen"
    assert math.dist(session.drives[-1]["goal_point"], (x, y)) < 0.05


def test_a_here_cue_that_says_room_names_no_room():
    session = at("living room")
    d, _ = agent(session).decide_goal("Go to the lamp in this room.")
    assert d.stated == "living room lamp" and not d.offered


def test_a_shared_word_inside_a_longer_object_word_is_that_object_s():
    assert same_named("Take me to the desk lamp in the small bedroom.", FLAT, None, False) is None
    assert same_named("Take me to the lamp by the desk.", FLAT, None, False) is not None  # "lamp" said alone


def test_a_sequence_in_a_home_keeps_its_order():
    session = at("living room")
    d, _ = agent(session).decide_goal("First visit the main bedroom mirror and then go to the small bedroom lamp.")
    assert d.stated == "main bedroom mirror"  # the first goal as said; the next follows after the arrival
