"""Raw scores of the goal decision, no driving: for each instruction, the decision the agent makes
today and the log-likelihood of every candidate under several leads (to compare scoring rules
offline on the same numbers). Developer measurement for the out-of-vocabulary work.

    python scripts/decide_eval.py --model qwen2.5-coder-1.5b --split dev --out runs/decide/dev.jsonl
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from llmnav_local.agent.config import agent_config
from llmnav_local.agent.goals import GoalChooser, echo
from llmnav_local.agent.loop import Agent
from llmnav_local.agent.session import Session
from llmnav_local.llm.config import resolve_model
from llmnav_local.llm.load import load_model
from llmnav_local.robotics.scene import load_scene
from llmnav_local.agent import goals as goals_mod
from llmnav_local.agent.language import load_language

LANG = load_language("en")

NULL = "I need something."
FAMS = ("implicit",)  # named object/alias instructions keep their decision (grounding by name)
VARIANTS = {
    "means": ('<thinking>The user said: "{i}" Of the objects in this room, that means:', " the {w}.", " none of them."),
    "needs": ('<thinking>The user said: "{i}" In this room, the user needs the', " {w}.", " nothing: it is not in this room."),
}
LEADS = {
    # candidate text follows the lead; "{none}" is the no-such-object option
    "means": ('<thinking>The user said: "{i}" Of the objects in this room, that means: ', "the {w}.", "none of them."),
    "goes": ('<thinking>The user said: "{i}" The user wants to go to the ', "{w}.", None),
}


def in_vocab_cases(records: Path, per: int, offset: int = 0) -> list[dict]:
    out, seen = [], {}
    for line in records.read_text().splitlines():
        r = json.loads(line)
        if r["family"] not in FAMS:
            continue
        k = (r["scene"], r["family"])
        seen[k] = seen.get(k, 0) + 1
        if not offset < seen[k] <= offset + per:
            continue
        out.append({"scene": r["scene"], "kind": "iv-" + r["family"], "text": r["instruction"],
                    "target": r["truth"][0]["object"], "v8": (r.get("goals") or [{}])[0].get("object")})
    return out


def oov_cases(path: Path) -> list[dict]:
    import tomllib
    data = tomllib.loads(path.read_text())
    return [dict(c) for c in data["cases"]]


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", default="qwen2.5-coder-1.5b")
    ap.add_argument("--oov", type=Path, help="instructions/oov/<split>.toml")
    ap.add_argument("--in-vocab", type=Path, help="an agent records.jsonl (object/alias/implicit taken)")
    ap.add_argument("--per", type=int, default=4, help="in-vocabulary cases per scene and family")
    ap.add_argument("--offset", type=int, default=0, help="skip this many in-vocabulary cases per scene and family")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--limit", type=int, default=0)
    a = ap.parse_args()
    cases = []
    if a.oov:
        cases += oov_cases(a.oov)
    cases.sort(key=lambda c: c["scene"])  # one scene's prompt at a time
    if a.in_vocab:
        cases = in_vocab_cases(a.in_vocab, a.per, a.offset) + cases  # the false-refusal rows first
    if a.limit:
        cases = cases[: a.limit]
    spec = resolve_model(a.model)
    model = load_model(spec)
    cfg = agent_config(spec)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    done = set()
    if a.out.exists():
        done = {json.loads(l)["text"] + "|" + json.loads(l)["scene"] for l in a.out.read_text().splitlines() if l.strip()}
    null_cache: dict = {}
    agents: dict = {}
    with a.out.open("a") as f:
        for n, c in enumerate(cases):
            if c["text"] + "|" + c["scene"] in done:
                continue
            t0 = time.perf_counter()
            if c["scene"] not in agents:
                scene = load_scene(c["scene"])
                agents[c["scene"]] = Agent(model, Session(scene, None), cfg)
            agent = agents[c["scene"]]
            scene = agent.session.scene
            agent.messages = agent.messages[:1] + [{"role": "user", "content": c["text"]}]
            agent.instruction = c["text"]
            prompt = agent._prompt()
            agent._prime()
            chooser = GoalChooser(model, agent.session, True, True, False)
            kw = dict(max_tokens=cfg.max_tokens, temperature=0.0, seed=0, on_text=lambda t: None)
            named = sorted(goals_mod.named_objects(c["text"], agent.session))
            row = dict(c, named=named, negation=LANG.has_negation(c["text"]))
            if named and not row["negation"]:  # grounding by name: the decision does not change
                d = chooser.first(prompt, c["text"], [], kw)
                row.update(today=d.stated, today_prefix=d.prefix)
            else:
                names = [o.name for o in scene.objects]
                row["words"] = [(n_, n_) for n_ in names]
                row["scores"] = {}
                for lname, (lead, opt, none) in VARIANTS.items():
                    options = [opt.format(w=n_) for n_ in names] + [none]
                    head = prompt + lead.format(i=echo(c["text"]))
                    row["scores"][lname] = model.score_options(head, options)
                    key = (c["scene"], lname)
                    if key not in null_cache:
                        at = prompt.rfind(c["text"])
                        nprompt = prompt[:at] + NULL + prompt[at + len(c["text"]):]
                        null_cache[key] = model.score_options(nprompt + lead.format(i=NULL), options)
                    row["scores"][lname + "_null"] = null_cache[key]
                    row["ntok_" + lname] = [len(model.vocab.tokenize(o)) for o in options]
                row["uses"] = [(o.name, u) for o in scene.objects for u in o.uses]
                need_head = prompt + '<thinking>The user said: "{}" The need: '.format(echo(c["text"]))
                need = model.score_options(need_head, [u + "." for _, u in row["uses"]])
                row["scores"]["need"] = need
                # today's need step, exactly: the likeliest use, then the likeliest of its owners' words
                if goals_mod.GoalChooser._names_nothing(chooser, c["text"]):
                    use = row["uses"][max(range(len(need)), key=need.__getitem__)][1]
                    owners = [w for o in scene.objects if use in o.uses for w in o.words[:1]]
                    if len(owners) > 1:
                        lead = need_head + use + "." + goals_mod.NEED_GOAL
                        owners = [owners[model.best_option(lead, [w + "." for w in owners])[0]]]
                    row.update(today=owners[0], today_prefix="need")
                else:
                    d = chooser.first(prompt, c["text"], [], kw)
                    row.update(today=d.stated, today_prefix=d.prefix)
                row["words"] = [(n_, n_) for n_ in names]
            row["s"] = round(time.perf_counter() - t0, 2)
            f.write(json.dumps(row) + "\n")
            f.flush()
            print(f"[{n + 1}/{len(cases)}] {c['scene']} {c['kind']} {c['text'][:50]!r} -> today {row['today']} "
                  f"(truth {c['target']}) {row['s']} s", file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
