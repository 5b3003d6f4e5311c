"""The embedded model (the real thing) in a room of 250 objects: the system prompt and every
prompt and option set the goal decision scores fit its context, with its own calibration and with
the default one (which also asks the aside context, of ASIDE_CTX tokens), and the second context
shares the model's weights instead of loading them again."""
import pytest

from llmnav_local.agent.config import agent_config
from llmnav_local.agent.goal.calibrate import load_calibration
from llmnav_local.agent.goal.shortlist import SHORTLIST_SIZE
from llmnav_local.agent.goals import GoalChooser
from llmnav_local.agent.loop import Agent
from llmnav_local.agent.session import Session
from llmnav_local.bench.synthetic import many_objects
from llmnav_local.llm.config import EMBEDDED_MODEL, resolve_model
from llmnav_local.llm.llama import LlamaModel
from llmnav_local.llm.llama.aside import ASIDE_CTX


@pytest.fixture(scope="module")
def embedded():
    spec = resolve_model(EMBEDDED_MODEL)
    m = LlamaModel.load(spec.require_path(), n_ctx=spec.n_ctx, n_threads=1)  # the shipped entry's context
    yield m, agent_config(spec)
    m.close()


class Sizes:
    """Wraps score_options of a model to record each call's prompt + longest option, in tokens."""

    def __init__(self, model):
        self.model, self.needed = model, []
        self.real = model.score_options
        model.score_options = self

    def __call__(self, prompt, options):
        longest = max(len(self.model.vocab.tokenize(o)) for o in options)
        self.needed.append((self.model.count_tokens(prompt) + longest, self.model.n_ctx, len(options)))
        return self.real(prompt, options)


@pytest.mark.parametrize("calibration", ["own", "default"])
def test_a_250_object_room_is_decided_within_the_embedded_models_context(embedded, calibration):
    model, config = embedded
    scene = many_objects(250)
    agent = Agent(model, Session(scene, None), config)
    if calibration == "default":
        agent.chooser = GoalChooser(model, agent.session, config.guard, config.rank_goals,
                                    calibration=load_calibration("no-such-model"))
        assert "aside" in agent.chooser.calibration.weights
    assert model.count_tokens(agent.system) < model.n_ctx // 2  # room left for the turns
    main, side = Sizes(model), Sizes(model.aside())
    try:
        d, spent = agent.decide_goal("Take me to the spaceship.")  # names nothing of the room
    finally:
        del model.score_options, model.aside().score_options
    assert d.trace["shortlist"]["of"] == 250 and len(d.trace["candidates"]) == SHORTLIST_SIZE + 1
    assert spent["options"] > 0 and main.needed
    assert all(need <= ctx for need, ctx, _ in main.needed + side.needed)
    assert all(n <= 3 * (SHORTLIST_SIZE + 1) for _, _, n in main.needed)  # options of the shortlist's uses at most
    if calibration == "default":
        assert side.needed and all(ctx == ASIDE_CTX for _, ctx, _ in side.needed)


def test_the_aside_context_shares_the_models_weights(embedded):
    model, _ = embedded
    side = model.aside()
    assert side._llama._model is model._llama._model  # one llama_model: the weights are not loaded twice
    assert side._llama._ctx is not model._llama._ctx and side.n_ctx == ASIDE_CTX
    assert side.parallel == model.parallel


def test_the_resident_size_is_read_from_proc_status(tmp_path):
    from llmnav_local.llm import memory

    status = tmp_path / "status"
    status.write_text("Name:\tpython\nVmHWM:\t  204800 kB\nVmRSS:\t  102400 kB\n")
    assert memory.status_kb("VmRSS", status) == 102400 and memory.status_kb("VmHWM", status) == 204800
    assert memory.status_kb("VmSwap", status) is None and memory.status_kb("VmRSS", tmp_path / "none") is None
    notes = memory.MemoryNotes()
    notes.notes = [{"rss_mb": 100.0, "peak_mb": 100.0, "step": "before loading"},
                   {"rss_mb": 350.5, "peak_mb": 400.0, "step": "weights and first context"}]
    assert [n["added_mb"] for n in notes.table()] == [None, 250.5]
