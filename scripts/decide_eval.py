"""Raw scores of the meaning step on the dev set, no driving: for each instruction that names
nothing of the room, today's decision and every object's score under several scoring rules, so
that the rules can be compared offline on the same numbers (`scripts/decide_analyse.py`).
Developer measurement for the out-of-vocabulary work; tune on `--split dev` only.

    python scripts/decide_eval.py --model qwen2.5-coder-1.5b --split dev --out runs/decide-eval/dev.jsonl

Rules scored (object names from the scene, "none of them" where the rule has one):
- means:   the meaning lead today ("Of the objects in this room, that means: the X."), and the
           same options after the content-free instruction (for PMI);
- need:    the need lead's share of each object's own uses (today's second term);
- listed:  the meaning lead with the room's object names written into it just before the choice;
- channel: log P(instruction | "standing by the X") minus log P(instruction | "in this room"),
           scored after the content-free instruction (the instruction itself is not in view);
- interp:  the model's own short interpretation, generated first (GoalChooser.interpret), then the
           meaning options with it in the lead, as PMI ("interp_pmi"; the text is "interp");
- chat:    a plain question apart from the agent's prompt (GoalChooser._aside, in the model's second
           context): the room's object names, what the person said, "which one do they want to be
           taken to?", and the meaning options after "The person means"; PMI ("chat_pmi");
- letters (--letters): a lettered list (A. the sofa ...), the letter's probability (one distribution).
Rows stream to --out (rerunning resumes). The listed and channel terms are the agent's own
(GoalChooser._listed, _channel); results/decide-dev/ holds rows of 1129312's copy of them, which
put the instruction in the channel lead as written, not as `echo` cleans it.
"""
from __future__ import annotations

import argparse
import json
import string
import sys
import time
from pathlib import Path

from llmnav_local.agent.goal_text import echo
from llmnav_local.bench.decide import Decider, in_vocab_cases, oov_cases
from llmnav_local.agent.config import agent_config
from llmnav_local.llm.config import resolve_model
from llmnav_local.llm.load import load_model


def null_prompt(prompt: str, instruction: str, null: str) -> str | None:
    at = prompt.rfind(instruction)
    return None if at < 0 else prompt[:at] + null + prompt[at + len(instruction):]


class Scorer:
    def __init__(self, model, lang, letters: bool = False, terms: tuple = ("means", "need", "listed", "channel", "interp")):
        self.model, self.lang, self.cache, self.letters, self.terms = model, lang, {}, letters, terms
        self.example_sets: dict = {}  # label -> the aside question's worked examples (--aside-examples)

    def cached(self, head: str, options: list[str]) -> list[float]:
        key = (head, tuple(options))
        if key not in self.cache:
            self.cache[key] = self.model.score_options(head, options)
        return self.cache[key]

    def rules(self, prompt: str, text: str, names: list[str], chooser) -> dict:
        lang, m = self.lang, self.model
        null = lang.lead("null_instruction")
        nprompt = null_prompt(prompt, text, null)
        out: dict = {}
        opts = chooser.meaning_options(names)
        # the terms as the agent computes them (agent/goals.py), whatever their weights there
        terms = self.terms
        out["means"] = m.score_options(prompt + lang.lead("meaning", instruction=echo(text)), opts)
        out["means_null"] = chooser._null_scores(prompt, text, opts, "meaning")
        if "need" in terms:
            out["need"] = chooser._need_shares(prompt, text, names)
        if "listed" in terms:
            out["listed_pmi"] = chooser._listed(prompt, text, names, opts)
        if "channel" in terms:
            out["channel"] = chooser._channel(prompt, text, names)  # already against the room
            out["channel_base"] = 0.0
        if "interp" in terms:
            out["interp"] = chooser.interpret(prompt, text)
            out["interp_pmi"] = chooser._interpreted(prompt, text, out["interp"], opts)
        if "chat" in terms:  # the agent's own term (GoalChooser._aside), whatever its weight there
            out["chat_pmi"] = chooser._aside(text, names, opts)
        for label, examples in self.example_sets.items():  # the same with other worked examples
            out[f"chat_{label}_pmi"] = chooser._aside(text, names, opts, examples=examples)
        if self.letters:
            letters = string.ascii_uppercase[: len(names) + 1]
            listed = "".join(f"{c}. the {n}\n" for c, n in zip(letters, names)) + f"{letters[-1]}. none of them\n"
            mc = '<thinking>The user said: "{i}" Which of these does the user mean?\n' + listed + "Answer:"
            out["letters"] = m.score_options(prompt + mc.format(i=echo(text)), [" " + c for c in letters])
            out["letters_null"] = self.cached(nprompt + mc.format(i=null), [" " + c for c in letters])
        return out


def example_sets(specs: list[str]) -> dict:
    from llmnav_local.agent.language import _aside_examples, tomllib  # tomli on Python 3.10

    out = {}
    for spec in specs:
        label, _, path = spec.partition("=")
        out[label] = () if path in ("", "none") else _aside_examples(path, tomllib.loads(Path(path).read_text())
                                                                     .get("aside_examples", []))
    return out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", default="qwen2.5-coder-1.5b")
    ap.add_argument("--split", default="dev", choices=["dev"], help="dev only: the test set is not for tuning")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--letters", action="store_true", help="also the lettered list (a longer lead per case)")
    ap.add_argument("--terms", default="means,need,listed,channel,interp",
                    help="the terms to score, comma-separated (means is always scored)")
    ap.add_argument("--limit", type=int, default=0, help="only the first N cases (a quick check)")
    ap.add_argument("--aside-only", action="store_true",
                    help="score only the aside term of each --aside-examples set (no decision, no other term); "
                         "merge the rows with a full run's by key in decide_analyse.py")
    ap.add_argument("--aside-examples", action="append", default=[], metavar="LABEL=FILE.toml",
                    help="also the aside term with the [[aside_examples]] of FILE (\"chat_LABEL_pmi\"); "
                         "LABEL=none: with no examples")
    a = ap.parse_args()
    # the benchmark's own scenes (as `bench decide`): their implicit family goes to the meaning step
    cases = oov_cases(a.split) + in_vocab_cases(a.split, ["kitchen", "living_room", "bedroom"], families=("implicit",),
                                                trials_dir=a.out.parent / "trials")
    cases.sort(key=lambda c: c.scene)  # one scene's prompt at a time
    cases = cases[: a.limit] if a.limit else cases
    spec = resolve_model(a.model)
    model = load_model(spec)
    decider = Decider(model, agent_config(spec))
    a.out.parent.mkdir(parents=True, exist_ok=True)
    done = set()
    if a.out.exists():
        done = {json.loads(line)["key"] for line in a.out.read_text().splitlines() if line.strip()}
    scorer = None
    with a.out.open("a") as f:
        for n, c in enumerate(cases):
            if c.key in done:
                continue
            t0 = time.perf_counter()
            if a.aside_only:  # no decision: only the aside term of each --aside-examples set
                agent = decider._agent(c.scene)
                agent.session.begin_instruction()
                row = {"key": c.key, "scene": c.scene, "kind": c.kind, "text": c.text, "target": c.target}
            else:
                row = decider(c)  # today's decision, exactly as `bench decide`
                agent = decider.agents[c.scene]
            chooser = agent.chooser
            if scorer is None:
                scorer = Scorer(model, chooser.lang, a.letters, tuple(a.terms.split(",")))
                scorer.example_sets = example_sets(a.aside_examples)
            if not chooser._names_nothing(c.text):
                row["meaning"] = False  # grounded by name: no meaning step, nothing to compare
            else:
                names = list(dict.fromkeys(agent.session.scene.find(w).name for w in chooser._candidates([], c.text)))
                if a.aside_only:
                    opts = chooser.meaning_options(names)
                    rules = {f"chat_{label}_pmi": chooser._aside(c.text, names, opts, examples=examples)
                             for label, examples in scorer.example_sets.items()}
                else:
                    rules = scorer.rules(agent._prompt(), c.text, names, chooser)
                row.update(meaning=True, names=names, rules=rules)
            row["eval_s"] = round(time.perf_counter() - t0, 2)
            f.write(json.dumps(row) + "\n")
            f.flush()
            said = (f"-> {row['object']} ({'right' if row['right'] else 'WRONG'}, truth {c.target})" if "right" in row
                    else f"(truth {c.target})")
            print(f"[{n + 1}/{len(cases)}] {c.scene} {c.vocab}/{c.kind} {c.text[:50]!r} {said} {row['eval_s']} s",
                  file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
