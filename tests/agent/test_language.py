"""The goal language file: cue phrases as data, checked when it loads (no model needed)."""
import pytest

from llmnav_local.agent.language import LEAD_KEYS, load_language, parse_language
from llmnav_local.errors import UserError


def test_a_relation_is_cued_only_by_its_full_phrase():
    en = load_language("en")
    assert en.cued_relations("Take me where I can watch the front door.") == []
    assert en.cued_relations("Stop in front of the bed.") == ["in front of"]
    assert en.cued_relations("I left my keys on the desk.") == []
    assert en.cued_relations("Go to the left of the sofa.") == ["left of"]
    assert en.cued_relations("Stop midway between the sink and the stove.") == ["between"]


def test_sequence_and_negation_cues():
    en = load_language("en")
    assert en.has_sequence("go to the fridge then the sink")
    assert not en.has_sequence("go to the fridge and wait there")
    assert en.has_negation("Somewhere to sit that isn\u2019t the sofa.")
    assert en.has_negation("anywhere except the bed")
    assert not en.has_negation("take me to the nightstand")  # "not" inside a word is no cue


def _minimal(**over):
    data = {"name": "xx", "cues": {"sequence": ["puis"], "negation": ["pas"], "relations": {"between": ["entre"]}},
            "leads": {k: "x" for k in LEAD_KEYS}}
    data["leads"].update(meaning="{instruction}", meaning_option="{object}", meaning_listed="{instruction} {objects}",
                         channel_option="{object}", absent="{instruction} {objects}",
                         unsure="{first} {second}", ask="{options}", unsure_stop="{options}")
    data.update(over)
    return data


def test_another_language_is_a_file_of_the_same_keys():
    lang = parse_language(_minimal())
    assert lang.cued_relations("entre le lit et la table") == ["between"]
    assert lang.has_sequence("le frigo puis l'evier")


@pytest.mark.parametrize("bad, message", [
    ({"name": "English!"}, "'name'"),
    ({"cues": {"relations": {"above": ["au-dessus"]}}}, "unknown relation above"),
    ({"cues": {"sequence": "puis"}}, "'sequence' must be a list"),
    ({"leads": {"goal": "x"}}, "[leads] needs text for"),
    ({"letters": "a-z]"}, "'letters' must be the body of a character class"),
    ({"letters": ""}, "'letters' must be the body of a character class"),
])
def test_a_bad_language_file_is_a_clear_error(bad, message):
    with pytest.raises(UserError, match=message.replace("[", r"\[")):
        parse_language(_minimal(**bad))


def test_the_interpretation_grammar_takes_the_languages_letters():
    from llmnav_local.agent.goal.terms import interpret_grammar
    from llmnav_local.llm.gbnf_syntax import parse_gbnf

    assert parse_language(_minimal()).letters == "a-z" and load_language("en").letters == "a-z"
    french = parse_language(_minimal(letters="a-zàâçéèêëîïôûùüÿœ"))
    grammar = interpret_grammar(french.letters)
    english = interpret_grammar(load_language("en").letters)
    assert "é" in grammar and grammar != english and parse_gbnf(grammar) and parse_gbnf(english)


def test_a_lead_with_an_unknown_field_is_refused():
    data = _minimal()
    data["leads"]["absent"] = "no {thing} here"
    with pytest.raises(UserError, match="lead 'absent' may use only"):
        parse_language(data)


def test_an_unknown_language_name_says_which_file_is_missing(tmp_path):
    with pytest.raises(UserError, match="no language file"):
        load_language("zz")
    with pytest.raises(UserError, match="a name like 'en'"):
        load_language("../etc/passwd")


def test_worked_examples_for_the_aside_question_are_checked_like_the_rest():
    lang = parse_language(_minimal(aside_examples=[
        {"objects": ["Workbench", "bicycle"], "said": "I fancy  a ride.", "means": "bicycle"},
        {"objects": ["mirror"], "said": "Go to the aquarium.", "means": ""}]))
    assert lang.aside_examples == ((("workbench", "bicycle"), "I fancy a ride.", "bicycle"),
                                   (("mirror",), "Go to the aquarium.", None))
    assert parse_language(_minimal()).aside_examples == ()


@pytest.mark.parametrize("examples, message", [
    ({"objects": ["mirror"], "said": "x"}, "must be a list"),
    ([{"objects": ["mirror"], "said": "Go there.", "means": "sofa"}], "'means' must be one of its objects"),
    ([{"objects": [], "said": "Go there."}], "names at least one object"),
    ([{"objects": ["mirror"], "said": ""}], "'said' must be a non-empty text"),
    ([{"objects": ["mirror"], "said": "x", "answer": "mirror"}], "objects, said and means only"),
    ([{"objects": ["mirror"], "said": "x"}] * 9, "at most 8"),
])
def test_a_bad_worked_example_is_a_clear_error(examples, message):
    with pytest.raises(UserError, match=message):
        parse_language(_minimal(aside_examples=examples))
