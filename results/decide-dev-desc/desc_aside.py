"""Prototype as run (dev only; from the repository root:
python results/decide-dev-desc/desc_aside.py OUT.jsonl [N]): the aside question with each object
described by the scene's own fields (its aliases and its uses), one line an object, in place of
the bare names. Terms chat_desc_pmi (aliases and uses) and chat_names_pmi (aliases only), PMI
against the same question about the content-free instruction, as GoalChooser._aside does."""
import json, sys, time
sys.path.insert(0, str(__import__('pathlib').Path(__import__('pathlib').Path(__file__).parent.parent / "decide-dev-examples")))
from common import dev_setup, meaning_cases
from llmnav_local.agent.goal_text import echo

Q = """The objects in a room:
{objects}
Someone in the room says: "{instruction}"
Which one of these objects does the person want to be taken to? If none of them fits, say none of them."""


def line(obj, uses=True):
    parts = []
    if obj.aliases:
        parts.append("also called " + ", ".join(obj.aliases))
    if uses and obj.uses:
        parts.append("for " + ", ".join(obj.uses))
    return f"- {obj.name}" + (": " + "; ".join(parts) if parts else "")


out, cases, dec, side, done = dev_setup()
memo = {}
for n, c, agent, ch, names, opts, f in meaning_cases(out, cases, dec, done):
    t0 = time.perf_counter()
    scene = agent.session.scene
    rules = {}
    for label, uses in (("desc", True), ("names", False)):
        listing = "\n".join(line(scene.find(x), uses) for x in names)
        asked = lambda said: side.format_chat([{"role": "user", "content": Q.format(objects=listing, instruction=said)}]) + ch.lang.lead("aside_answer")
        raw = side.score_options(asked(echo(c.text)), opts)
        key = (c.scene, label)
        if key not in memo:
            memo[key] = side.score_options(asked(ch.lang.lead("null_instruction")), opts)
        rules[f"chat_{label}_pmi"] = [r - v for r, v in zip(raw, memo[key])]
    f.write(json.dumps({"key": c.key, "meaning": True, "rules": rules}) + "\n"); f.flush()
    s = rules["chat_desc_pmi"]; best = max(range(len(s)), key=s.__getitem__)
    print(f"[{n+1}/{len(cases)}] {c.kind} {c.text[:50]!r} -> {(names+['none'])[best]} (truth {c.target}) | {time.perf_counter()-t0:.1f}s", file=sys.stderr, flush=True)
