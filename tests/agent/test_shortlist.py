"""The shortlist of the meaning step in rooms of many objects (queued fake models: this is about
which objects are scored, not about a model), and the compact listing of a large room."""
import pytest
from conftest import fake_session
from test_goal_pipeline import NONE, Scorer, agent, meaning

from llmnav_local.agent.goal.grounders import Context, propose
from llmnav_local.agent.goal.reading import read
from llmnav_local.agent.goal.shortlist import SHORTLIST_ABOVE, SHORTLIST_SIZE, shortlist
from llmnav_local.agent.kinds import KindGrounder
from llmnav_local.agent.language import load_language
from llmnav_local.agent.prompt import fold_copies, object_listing
from llmnav_local.bench.synthetic import many_objects
from llmnav_local.robotics.scene import load_scene

LANG = load_language("en")


def listed(scene, text: str):
    """The shortlist of `text` in `scene`, with what each step picked (no lexicon: by use only)."""
    ctx = Context(scene, LANG, KindGrounder(scene, LANG, None))
    reading = read(text, scene, LANG)
    return shortlist(reading, ctx, [o.name for o in scene.objects], propose(reading, ctx))


def test_a_room_of_twelve_objects_or_fewer_is_not_shortlisted():
    for name in ("office", "home_gym", "kitchen"):  # 12, 12 and 10 objects
        scene = load_scene(name)
        assert len(scene.objects) <= SHORTLIST_ABOVE
        kept, by = listed(scene, "Take me somewhere I can relax.")
        assert kept == [o.name for o in scene.objects] and by == {}


def test_a_small_rooms_decision_scores_every_object_and_says_no_shortlist():
    model = Scorer({meaning("fridge"): -1.0})
    a = agent(model, "kitchen")
    d, _ = a.decide_goal("I'm thirsty.")
    objects = [o.name for o in a.session.scene.objects]
    assert d.stated == "fridge" and "shortlist" not in d.trace
    assert d.trace["candidates"] == objects + ["none"]
    assert [o for _, o in model.calls if len(o) == len(objects) + 1][0] == [meaning(n) for n in objects] + [NONE]


def test_every_object_a_grounder_proposes_is_kept_past_the_shortlists_size():
    scene = many_objects(250)  # sofa x3, armchair x3, ...: "sit" is a use of many of them
    ctx = Context(scene, LANG, KindGrounder(scene, LANG, None))
    reading = read("I want to sit.", scene, LANG)
    proposed = set(propose(reading, ctx)["use"])
    kept, by = shortlist(reading, ctx, [o.name for o in scene.objects], propose(reading, ctx))
    assert len(proposed) > SHORTLIST_SIZE and {"sofa", "sofa 2", "sofa 3"} <= proposed
    assert set(kept) == proposed == set(by["proposed"]) and by["lexical"] == [] and by["kinds"] == []
    assert kept == [o.name for o in scene.objects if o.name in proposed]  # in the room's order


def test_words_the_instruction_shares_with_an_object_bring_it_onto_the_list():
    scene = many_objects(120)
    kept, by = listed(scene, "Somewhere with lots of plants.")  # names nothing: "plants" is no name
    assert by["proposed"] == [] and by["lexical"][:2] == ["plant", "plant 2"]
    assert "plant" in kept and len(kept) == SHORTLIST_SIZE
    assert len({name.rsplit(" ", 1)[0] if name[-1].isdigit() else name for name in by["kinds"]}) == len(by["kinds"])


def test_in_a_large_room_the_decision_scores_the_shortlist_and_finds_the_right_object():
    scene = many_objects(120)
    model = Scorer({meaning("piano"): -1.0, meaning("sofa"): -3.0})
    a = agent(model, scene)
    d, _ = a.decide_goal("I'd like to play some music on the keys.")
    cands = d.trace["candidates"]
    assert d.stated == "piano" and d.trace["shortlist"]["of"] == 120
    assert len(cands) == SHORTLIST_SIZE + 1 and cands[-1] == "none" and "piano" in cands
    assert max(len(options) for _, options in model.calls) == SHORTLIST_SIZE + 1  # never one option per object


def test_a_large_rooms_decision_with_nothing_in_common_refuses_among_one_of_each_kind():
    scene = many_objects(250)
    model = Scorer({NONE: -0.5})
    d, _ = agent(model, scene).decide_goal("Take me to the spaceship.")
    assert d.absent and d.trace["shortlist"]["by"]["kinds"] == [o.name for o in scene.objects[:SHORTLIST_SIZE]]


def test_a_large_rooms_prompt_lists_names_only_and_folds_numbered_copies():
    assert fold_copies(["lamp", "sofa", "lamp 2", "lamp 3", "desk 4"]) == ["lamp x3", "sofa", "desk 4"]
    assert fold_copies(["lamp", "lamp 3"]) == ["lamp", "lamp 3"]  # not 2..n: as they are
    small = object_listing(load_scene("living_room"))
    assert small.startswith("sofa (sit, relax, watch tv); tv stand (")  # the text the calibration was fitted on
    big = object_listing(many_objects(250))
    assert "sofa x3, tv stand x3" in big and "relax" not in big and "get_scene_info" in big
    assert len(big) < 3 * len(object_listing(many_objects(88)))  # 88 kinds: copies add a few characters each


@pytest.mark.parametrize("n", [13, 60, 250])
def test_a_synthetic_room_names_each_object_once_and_keeps_them_apart(n):
    scene = many_objects(n)
    words = [w for o in scene.objects for w in o.words]
    assert len(scene.objects) == n and len(words) == len(set(words))
    assert all(scene.find(o.name) is o for o in scene.objects)
    half = scene.width / 2
    assert all(abs(o.centre[0]) + o.size[0] / 2 <= half and abs(o.centre[1]) + o.size[1] / 2 <= half
               for o in scene.objects)
    assert fake_session(scene).scene is scene
