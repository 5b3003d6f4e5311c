"""A tool added on a custom registry, touching no other module: it appears in the prompt and the
grammar, obeys its own offering rule, the model (a queued fake: this is about the loop) calls it,
and it runs on the session. Also the bug this fixed: Agent(reg=...) used to run the global registry."""
from typing import Annotated

from conftest import fake_session

from llmnav_local.agent.config import AgentConfig
from llmnav_local.agent.grammar import TurnState, build_grammar, offered_tools
from llmnav_local.agent.loop import Agent
from llmnav_local.agent.registry import Registry, Spec
from llmnav_local.llm.fakes import QueuedModel


def battery_registry(log: list) -> Registry:
    reg = Registry()

    @reg.tool(progress=lambda offer: "get_battery" not in offer.called)
    def get_battery(session, unit: Annotated[str, Spec("percent or volts", "text", max_len=8)] = "percent") -> dict:
        """Charge left in the robot's battery."""
        log.append(unit)
        return {"battery": 87 if unit == "percent" else 24.1, "unit": unit}

    @reg.tool(ends_task=True)
    def report(session, result: Annotated[str, Spec("what to tell the user", "text", max_len=60)]) -> dict:
        """Tell the user the answer and end."""
        session.result = result
        return {"done": True}

    return reg


def test_a_new_tool_is_prompted_offered_called_and_run():
    log = []
    reg = battery_registry(log)
    model = QueuedModel().enqueue("<get_battery>\n<unit>volts</unit>\n</get_battery>",
                                  "<report>\n<result>24.1 V left</result>\n</report>")
    agent = Agent(model, fake_session("kitchen"), AgentConfig(reasoning="off", guard=True), reg=reg)
    assert "## get_battery\nCharge left in the robot's battery." in agent.system
    assert "- unit (text, default percent): percent or volts" in agent.system
    res = agent.run("how much battery is left?")
    assert log == ["volts"]  # it ran, on this registry (not the global one)
    assert res.stop == "completed" and res.result == "24.1 V left"
    assert res.steps[0].observation == 'Result of get_battery: {"battery": 24.1, "unit": "volts"}'
    first, second = model.grammars
    assert "<get_battery>" in first and "<report>" in first
    assert "<get_battery>" not in second  # its own progress rule: called once already
    assert "<plan_global_path>" not in first  # the navigation tools are not on this registry


def test_the_progress_rule_applies_only_with_the_guard():
    reg = battery_registry([])
    session = fake_session("kitchen")
    state = TurnState(called=["get_battery"])
    assert [t.name for t in offered_tools(reg, session, state, guard=True)] == ["report"]
    assert [t.name for t in offered_tools(reg, session, state, guard=False)] == ["get_battery", "report"]
    assert "<get_battery>" in build_grammar(session, state, guard=False, reg=reg)
