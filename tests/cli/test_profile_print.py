"""The --profile table (no model: a RunResult built here, this is about the printing): the two
cache levels of the system prompt and what each goal decision cost."""
from llmnav_local.agent.loop import RunResult, Step
from llmnav_local.cli.cache import print_profile, profile_dict


def result(**kw) -> RunResult:
    step = Step(0, "<create_grid_map>\n</create_grid_map>", {"tool": "create_grid_map"}, "Result", None,
                1500, 1465, 1465, 0.8, 0.02, 15)
    return RunResult("take me to the sofa", [step], "completed", "Arrived.", **kw)


def test_the_profile_says_where_the_prefix_came_from_and_what_each_decision_cost(capsys):
    prime = {"tokens": 1465, "source": "computed", "seconds": 2.5, "saved": True, "shared_tokens": 1315,
             "shared_source": "disk", "evaluated": 150}
    costs = [{"turn": 0, "stated": "sofa", "calls": 2, "options": 17, "scored": 9, "tokens": 64, "decodes": 4,
              "scoring_s": 0.6, "seconds": 0.61},
             {"turn": 3, "stated": None, "seconds": 0.0}]
    res = result(prime=prime, decision_costs=costs)
    print_profile(res, None)
    out = capsys.readouterr().out
    assert "1465 tokens (the first 1315, before the room, shared by every room: disk), computed and saved" in out
    assert "150 evaluated here" in out
    assert "goal decision (turn 0, the sofa): 17 options in 2 scorings (9 scored to the end), 64 tokens " \
           "evaluated in 4 decodes, 0.61 s" in out
    assert "goal decision (turn 3, all goals reached): nothing to rank" in out
    assert profile_dict(res, None)["decisions"] == costs


def test_the_unsure_line_suggests_asking_only_where_nobody_was_asked(capsys):
    from llmnav_local.cli.asking import report

    close = [{"stated": "stove", "absent": False, "unsure": ["stove", "sink"], "offered": ["stove", "sink"],
              "candidates": [["stove", 0.5]]}]
    for asking, hint in (("run", "(`chat` asks which one was meant)"), ("chat", "(`chat --ask` asks"), ("asked", None)):
        report(result(decisions=close, arrived=True), asking)
        out = capsys.readouterr().out
        assert ("unsure: the stove or the sink; it went with the goal above" in out) == (hint is not None)
        assert (hint in out) if hint else "asks which one" not in out
    report(result(decisions=[dict(close[0], unsure=None, offered=None)], arrived=True))
    assert "unsure" not in capsys.readouterr().out
