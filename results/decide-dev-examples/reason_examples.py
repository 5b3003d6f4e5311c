"""Prototype as run (dev only; run from the repository root: python results/decide-dev-examples/THIS.py OUT.jsonl [N]): worked examples with a one-sentence reason in the aside question; the model
writes its own reason, then the meaning options are scored after "The person means"."""
import json, sys, time
sys.path.insert(0, str(__import__('pathlib').Path(__file__).parent))
from common import dev_setup, meaning_cases
from llmnav_local.agent.goal_text import echo
from llmnav_local.agent.language import load_language

lang = load_language("en")
G = ["workbench", "bicycle", "lawnmower", "tool chest", "garden hose", "recycling crate"]
H = ["coat stand", "shoe rack", "umbrella stand", "mirror", "radiator"]
SHOTS = [(G, "I want to fill my watering can.", "Filling a can needs running water, and the water here comes from the garden hose.", "garden hose"),
         (H, "Where's the looking glass?", "A looking glass is another name for a mirror.", "mirror"),
         (G, "Take me to the sewing machine.", "There is no sewing machine here, and none of these objects is one.", None),
         (H, "My gloves are soaking, I want them dry by tonight.", "Wet gloves dry fastest on something warm, like the radiator.", "radiator"),
         (G, "The grass out front is getting long.", "Long grass needs cutting, which is what the lawnmower does.", "lawnmower"),
         (H, "Somewhere to put my brolly, not the coat stand.", "A brolly is an umbrella, and it should not go on the coat stand, so the umbrella stand.", "umbrella stand")]
GRAMMAR = 'root ::= [A-Z] [A-Za-z ,\'-]{2,160} "."'
THEN = " " + lang.lead("aside_answer")
def q(objs, said): return lang.lead("aside_question", objects=", ".join(objs), instruction=said)
shown = []
for objs, said, reason, means in SHOTS:
    ans = lang.lead("meaning_option", object=means) if means else lang.lead("meaning_none")
    shown += [{"role": "user", "content": q(objs, said)}, {"role": "assistant", "content": reason + THEN + ans}]
out, cases, dec, side, done = dev_setup()
null_memo = {}
for n, c, agent, ch, names, opts, f in meaning_cases(out, cases, dec, done):
    t0 = time.perf_counter()
    def run(said):
        head = side.format_chat(shown + [{"role": "user", "content": q(names, said)}])
        reason = side.complete(head, GRAMMAR, max_tokens=40, temperature=0.0).text.strip()
        return reason, side.score_options(head + reason + THEN, opts)
    reason, raw = run(echo(c.text))
    nk = tuple(names)
    if nk not in null_memo: null_memo[nk] = run(lang.lead("null_instruction"))
    nreason, null = null_memo[nk]
    f.write(json.dumps({"key": c.key, "meaning": True, "rules": {"cot": raw, "cot_null": null}, "cot_reason": reason}) + "\n"); f.flush()
    best = max(range(len(raw)), key=raw.__getitem__)
    print(f"[{n+1}/{len(cases)}] {c.kind} {c.text[:50]!r} -> {(names+['none'])[best]} (truth {c.target}) | {reason} | {time.perf_counter()-t0:.1f}s", file=sys.stderr, flush=True)
