"""Prototype as run (dev only; from the repository root:
python results/lexicon-dev/gloss_aside.py OUT.jsonl [N]): the aside question with the lexicon's
definition of what the instruction refers to, one line a phrase, before the question. The phrase
after each determiner: the longest lexicon noun that starts at its first word, or at its second
when the first is an adjective in WordNet ("the Welsh dresser" -> dresser); none that is one of
the room's object words. Term chat_gloss_pmi: PMI against the same question about the
content-free instruction (no definition), as GoalChooser._aside does."""
import json, mmap, re, sys, time
from pathlib import Path
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "decide-dev-examples"))
from common import dev_setup, meaning_cases
from llmnav_local.agent import lexicon as lexicon_mod
from llmnav_local.agent.goal_text import echo
from llmnav_local.agent.lexicon import load_lexicon

Q = """The objects in a room: {objects}.
Someone in the room says: "{instruction}"
{glosses}Which one of these objects does the person want to be taken to? If none of them fits, say none of them."""
LX = load_lexicon()
with open(LX.folder / "index.adj", "rb") as fh:
    ADJ = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
WORD = re.compile(r"[^\W\d_]+(?:[-'][^\W\d_]+)*")


def heads(text, dets, window=3):
    words = WORD.findall(text.lower())
    out = []
    for i, w in enumerate(words):
        if w not in dets:
            continue
        win = [x for x in words[i + 1:i + 1 + window]]
        if w in dets and win and win[0] in dets:
            continue
        for start in (0, 1):
            if start == 1 and lexicon_mod._search(ADJ, win[0].encode()) is None:
                break
            found = None
            for n in range(len(win) - start, 0, -1):
                part = win[start:start + n]
                if any(x in dets for x in part):
                    continue
                if LX.senses(" ".join(part)):
                    found = " ".join(part)
                    break
            if found and (start == 0 and len(win) > 1 and found == win[0]
                          and lexicon_mod._search(ADJ, win[0].encode()) is not None and LX.senses(win[1])):
                continue  # an adjective-noun: the noun after it
            if found:
                out.append(found)
                break
    return list(dict.fromkeys(out))


ARTIFACT = LX.common_sense("artifact")


def sense_of(p, artifact):
    """The first sense that is no named thing; with `artifact`, the first that is a kind of
    artifact (made by people, as a room's objects are), else that first one."""
    if artifact:
        for s in LX.senses(p):
            if not LX.is_instance(s) and ARTIFACT in LX.up(s, 16):
                return s
    return LX.common_sense(p)


def glosses(text, dets, object_words, artifact=False):
    lines = []
    for p in heads(text, dets):
        if p in object_words:
            continue
        s = sense_of(p, artifact)
        if s is not None:
            lines.append(f"(A {p}: {LX.gloss(s).split(';')[0].strip()}.)\n")
    return "".join(lines)


if __name__ == "__main__":
    out, cases, dec, side, done = dev_setup()
    memo = {}
    for n, c, agent, ch, names, opts, f in meaning_cases(out, cases, dec, done):
        t0 = time.perf_counter()
        scene = agent.session.scene
        words = {w.lower() for o in scene.objects for w in o.words}
        asked = lambda said, gl: side.format_chat([{"role": "user", "content": Q.format(
            objects=", ".join(names), instruction=said, glosses=gl)}]) + ch.lang.lead("aside_answer")
        if c.scene not in memo:
            memo[c.scene] = side.score_options(asked(ch.lang.lead("null_instruction"), ""), opts)
        rules, shown = {}, {}
        for label, artifact in (("gloss", False), ("gloss_art", True)):
            g = glosses(c.text, set(ch.lang.determiners), words, artifact)
            shown[label] = g
            if label == "gloss_art" and g == shown["gloss"]:
                rules["chat_gloss_art_pmi"] = rules["chat_gloss_pmi"]
                continue
            raw = side.score_options(asked(echo(c.text), g), opts)
            rules[f"chat_{label}_pmi"] = [r - v for r, v in zip(raw, memo[c.scene])]
        f.write(json.dumps({"key": c.key, "meaning": True, "glosses": shown, "rules": rules}) + "\n")
        f.flush()
        pmi, g = rules["chat_gloss_art_pmi"], shown["gloss_art"]
        best = max(range(len(pmi)), key=pmi.__getitem__)
        print(f"[{n+1}/{len(cases)}] {c.kind} {c.text[:50]!r} -> {(names+['none'])[best]} (truth {c.target}) "
              f"{g.strip()[:80]!r} | {time.perf_counter()-t0:.1f}s", file=sys.stderr, flush=True)
