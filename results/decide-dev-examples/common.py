"""What the two prototypes here share: the dev cases (as scripts/decide_eval.py takes them), the
1.5B model with its aside context, and the rows already written (rerunning resumes)."""
import json
import sys
from pathlib import Path

from llmnav_local.agent.config import agent_config
from llmnav_local.bench.decide import Decider, in_vocab_cases, oov_cases
from llmnav_local.llm.config import resolve_model
from llmnav_local.llm.load import load_model


def dev_setup():
    out = Path(sys.argv[1])
    limit = int(sys.argv[2]) if len(sys.argv) > 2 else 0
    cases = oov_cases("dev") + in_vocab_cases("dev", ["kitchen", "living_room", "bedroom"], families=("implicit",),
                                              trials_dir=Path("runs/trials"))
    cases.sort(key=lambda c: c.scene)
    cases = cases[:limit] if limit else cases
    spec = resolve_model("qwen2.5-coder-1.5b")
    model = load_model(spec)
    done = {json.loads(line)["key"] for line in out.read_text().splitlines()} if out.exists() else set()
    return out, cases, Decider(model, agent_config(spec)), model.aside(), done


def meaning_cases(out, cases, dec, done):
    """The dev cases not yet written, each as the agent meets it: (n, case, agent, chooser, names,
    options, file). A case that names something of the room is written as no meaning case and
    skipped; the caller writes each meaning case's row to `file`."""
    with out.open("a") as f:
        for n, c in enumerate(cases):
            if c.key in done:
                continue
            agent = dec._agent(c.scene)
            agent.session.begin_instruction()
            ch = agent.chooser
            if not ch._names_nothing(c.text):
                f.write(json.dumps({"key": c.key, "meaning": False}) + "\n")
                continue
            names = list(dict.fromkeys(agent.session.scene.find(w).name for w in ch._candidates([], c.text)))
            yield n, c, agent, ch, names, ch.meaning_options(names), f
