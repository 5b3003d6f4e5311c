"""How precise is what decides without the model? Every case of a split goes through the real
chooser with a model that refuses to be asked: the cases it decides anyway, and how many are
right. Run from the repository root: python results/decide-calibration/rules_precision.py"""
import sys

sys.path.insert(0, "tests")
from conftest import fake_session  # noqa: E402 (a session on a scene with a world that needs no simulator)
from llmnav_local.agent.config import AgentConfig
from llmnav_local.agent.loop import Agent
from llmnav_local.bench.decide import oov_cases, judge, in_vocab_cases
from llmnav_local.llm.fakes import QueuedModel

class Refuses(QueuedModel):
    supports_scoring = True
    def score_options(self, p, o): raise LookupError
    def best_option(self, p, o): raise LookupError
    def complete(self, *a, **k): raise LookupError

for split in ("dev", "calibration"):
    cases = oov_cases(split)
    if split == "dev":
        import tempfile, pathlib
        cases += in_vocab_cases("dev", ["kitchen", "living_room", "bedroom"], trials_dir=pathlib.Path(tempfile.mkdtemp()))
    fired = right = 0
    wrong = {}
    agents = {}
    for c in cases:
        a = agents.get(c.scene) or Agent(Refuses(), fake_session(c.scene), AgentConfig(reasoning="goal", guard=True))
        agents[c.scene] = a
        try:
            d = a.chooser.first("P " + c.text, c.text, [], {"on_text": lambda t: None})
        except LookupError:
            continue
        fired += 1
        ok = judge(c, d.stated, d.absent, a.session.scene, d.plan)
        right += ok
        if not ok:
            wrong[c.kind] = wrong.get(c.kind, 0) + 1
    print(f"{split}: decided without the model {fired}, right {right} = {right / max(fired, 1):.3f}; wrong by kind {wrong}")

# the wrong ones
for split in ("dev", "calibration"):
    for c in oov_cases(split):
        a = Agent(Refuses(), fake_session(c.scene), AgentConfig(reasoning="goal", guard=True))
        try:
            d = a.chooser.first("P " + c.text, c.text, [], {"on_text": lambda t: None})
        except LookupError:
            continue
        if not judge(c, d.stated, d.absent, a.session.scene, d.plan):
            print(split, c.kind, repr(c.text), c.target, "->", d.stated)
