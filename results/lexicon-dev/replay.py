"""A lexical rule (WordNet "is a kind of") replayed on recorded first-goal decisions, without a
model (python results/lexicon-dev/replay.py ROWS.jsonl [--depth D]): where the rule does not fire,
the chooser runs as before, so a row's new decision is the rule's object where it fires and the
recorded one elsewhere. Prints, per depth, right before -> after per kind, and every firing."""
import json, re, sys
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tests"))
from conftest import fake_session
from llmnav_local.agent.goals import GoalChooser
from llmnav_local.agent.lexicon import load_lexicon

LX = load_lexicon()
WORD = re.compile(r"[a-z0-9]+(?:[-'][a-z0-9]+)*")


DETERMINERS = {"the", "a", "an", "my", "some", "your", "our", "this", "that"}
MODE = {"det": True, "senses": 99, "window": 3, "noinst": False}


def phrases(text, max_n=4):
    """The instruction's word n-grams that WordNet has as nouns, longest first, none inside a longer
    one; with MODE det, only n-grams inside the `window` words after a determiner."""
    words = WORD.findall(text.lower())
    allowed = set(range(len(words)))
    if MODE["det"]:
        allowed = {j for i, w in enumerate(words) if w in DETERMINERS
                   for j in range(i + 1, min(len(words), i + 1 + MODE["window"])) if words[j] not in DETERMINERS}
    found, covered = [], set()
    for n in range(max_n, 0, -1):
        for i in range(len(words) - n + 1):
            span = set(range(i, i + n))
            if span & covered or not span <= allowed:
                continue
            p = " ".join(words[i:i + n])
            if LX.senses(p):
                found.append(p)
                covered |= span
    return found


def kind_of(text, scene, depth, up=0):
    """object -> (steps, phrase) for the objects a phrase of the text is (a kind of), within depth."""
    senses = {o.name: {s for w in o.words for s in LX.senses(w)} for o in scene.objects}
    if up:  # the object is a kind of the phrase, within `up` steps
        obj_up = {o.name: {s: d for w in o.words for s, d in LX.ancestors(w, up).items()} for o in scene.objects}
    out = {}
    for p in phrases(text):
        anc = {}
        ss = LX.senses(p)
        if MODE["noinst"]:
            ss = [x for x in ss if not any(sym == "@i" for sym, _, _ in LX._pointers(x))]
        for s0 in ss[:MODE["senses"]]:
            seen = {s0: 0}; frontier = [s0]
            for step in range(1, depth + 1):
                frontier = [u for f in frontier for u in LX.kinds(f) if u not in seen]
                for u in frontier:
                    seen.setdefault(u, step)
            for k2, v in seen.items():
                anc[k2] = min(v, anc.get(k2, 99))
        for name, ss in senses.items():
            hit = [anc[s] for s in ss if s in anc]
            if up:
                hit += [0.5 + d for s, d in obj_up[name].items() if s in set(LX.senses(p)) and d > 0]
            if hit and (name not in out or min(hit) < out[name][0]):
                out[name] = (min(hit), p)
    return out


def main(path, depth=3, up=0, verbose=True):
    choosers = {}
    before, after, n = defaultdict(int), defaultdict(int), defaultdict(int)
    fired = []
    for line in open(path):
        r = json.loads(line)
        if "kind" not in r:
            continue
        k = (r.get("vocab"), r["kind"])
        ch = choosers.setdefault(r["scene"], GoalChooser(object(), fake_session(r["scene"]), guard=True))
        obj = None
        if ch._names_nothing(r["text"]) and not ch.lang.has_negation(r["text"]) and \
                ch._by_use(r["text"], ch._candidates([], r["text"]), 0.0) is None:
            hits = kind_of(r["text"], ch.session.scene, depth, up)
            if hits:
                best = min(v[0] for v in hits.values())
                top = [o for o, v in hits.items() if v[0] == best]
                if len(top) == 1:
                    obj = top[0]
                fired.append((k[1], r["text"], hits, obj, r["target"], r.get("object") or ("none" if r["absent"] else None)))
        right_after = r["right"] if obj is None else obj == r["target"]
        n[k] += 1; before[k] += r["right"]; after[k] += right_after
    print(f"{path} depth {depth} up {up}")
    for k in sorted(n):
        print(f"  {k[0]:3s} {k[1]:11s} {before[k]}/{n[k]} -> {after[k]}/{n[k]}")
    print(f"  total {sum(before.values())} -> {sum(after.values())} of {sum(n.values())}")
    if verbose:
        for kind, text, hits, obj, truth, rec in fired:
            print(f"    {kind:10s} {text[:55]!r:58s} -> {obj} {'OK' if obj == truth else ('--' if obj is None else 'WRONG')}"
                  f" truth {truth} rec {rec} hits {({o: v for o, v in hits.items()})}")


if __name__ == "__main__":
    args = sys.argv[1:]
    depth = int(args[args.index("--depth") + 1]) if "--depth" in args else 3
    MODE["det"] = "--anywhere" not in args
    MODE["noinst"] = "--noinst" in args
    MODE["senses"] = int(args[args.index("--senses") + 1]) if "--senses" in args else 99
    up = int(args[args.index("--up") + 1]) if "--up" in args else 0
    main(args[0], depth, up)
