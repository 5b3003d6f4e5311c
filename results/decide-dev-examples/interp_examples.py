"""Prototype as run (dev only; run from the repository root: python results/decide-dev-examples/THIS.py OUT.jsonl [N]): the interpretation generated in the aside context with worked examples,
then the agent's interpreted-meaning term with it (interp2_pmi)."""
import json, sys, time
sys.path.insert(0, str(__import__('pathlib').Path(__file__).parent))
from common import dev_setup
from llmnav_local.agent.goal_text import echo
from llmnav_local.agent.goals import interpret_grammar, INTERPRET_MAX_TOKENS

Q = 'Someone at home says: "{instruction}"\nWhat should they be taken to? Name that piece of furniture or equipment in a few plain words.'
SHOTS = [("Take me to the looking glass.", "a mirror."),
         ("My hands are freezing, I want to warm them up.", "a radiator."),
         ("I fancy a ride round the park.", "a bicycle."),
         ("Where do my muddy boots go?", "a shoe rack."),
         ("I need to hang my coat up.", "a coat hook."),
         ("Go to the grass cutter.", "a lawnmower.")]
out, cases, dec, side, done = dev_setup()
shown = []
for said, ans in SHOTS:
    shown += [{"role": "user", "content": Q.format(instruction=said)}, {"role": "assistant", "content": ans}]
with out.open("a") as f:
    for n, c in enumerate(cases):
        if c.key in done: continue
        t0 = time.perf_counter()
        agent = dec._agent(c.scene); ch = agent.chooser
        agent.messages = agent.messages[:1] + [{"role": "user", "content": c.text}]
        agent.instruction = c.text; agent.session.begin_instruction(); prompt = agent._prompt(); agent._prime()
        if not ch._names_nothing(c.text):
            f.write(json.dumps({"key": c.key, "meaning": False}) + "\n"); continue
        names = list(dict.fromkeys(agent.session.scene.find(w).name for w in ch._candidates([], c.text)))
        opts = [ch.lang.lead("meaning_option", object=x) for x in names] + [ch.lang.lead("meaning_none")]
        head = side.format_chat(shown + [{"role": "user", "content": Q.format(instruction=echo(c.text))}])
        text = side.complete(head, interpret_grammar("a-z"), max_tokens=INTERPRET_MAX_TOKENS, temperature=0.0).text.strip()
        interp = (text[:-1] if text.endswith(".") else text).strip() or "something"
        s = ch._interpreted(prompt, c.text, interp, opts)
        f.write(json.dumps({"key": c.key, "meaning": True, "rules": {"interp2_pmi": s}, "interp2": interp}) + "\n"); f.flush()
        best = max(range(len(s)), key=s.__getitem__)
        print(f"[{n+1}/{len(cases)}] {c.kind} {c.text[:50]!r} -> {(names+['none'])[best]} (truth {c.target}) | {interp} | {time.perf_counter()-t0:.1f}s", file=sys.stderr, flush=True)
