"""Prototype as run (dev only; from the repository root:
python results/decide-dev-desc/order_aside.py OUT.jsonl [N]): the aside question with the room's
objects listed in reverse order (chat_rev_pmi), to average out where an object stands in the
list (a model answering from a list favours some places in it). Otherwise as GoalChooser._aside."""
import json, sys, time
sys.path.insert(0, str(__import__('pathlib').Path(__import__('pathlib').Path(__file__).parent.parent / "decide-dev-examples")))
from common import dev_setup, meaning_cases
from llmnav_local.agent.goal_text import echo

out, cases, dec, side, done = dev_setup()
memo = {}
for n, c, agent, ch, names, opts, f in meaning_cases(out, cases, dec, done):
    t0 = time.perf_counter()
    lang = ch.lang
    listing = ", ".join(reversed(names))
    asked = lambda said: side.format_chat([{"role": "user", "content": lang.lead("aside_question", objects=listing, instruction=said)}]) + lang.lead("aside_answer")
    raw = side.score_options(asked(echo(c.text)), opts)
    if c.scene not in memo:
        memo[c.scene] = side.score_options(asked(lang.lead("null_instruction")), opts)
    s = [r - v for r, v in zip(raw, memo[c.scene])]
    f.write(json.dumps({"key": c.key, "meaning": True, "rules": {"chat_rev_pmi": s}}) + "\n"); f.flush()
    best = max(range(len(s)), key=s.__getitem__)
    print(f"[{n+1}/{len(cases)}] {c.kind} {c.text[:50]!r} -> {(names+['none'])[best]} (truth {c.target}) | {time.perf_counter()-t0:.1f}s", file=sys.stderr, flush=True)
