"""Compare meaning-step rules offline on the scores `scripts/decide_eval.py` recorded (dev only).

    python scripts/decide_analyse.py runs/decide-eval/dev.jsonl

Per rule and kind: right goal (an absent object's right answer is a refusal), and the false
refusals among instructions whose object is present. A rule is (how "none" is decided, how the
objects are ranked); the scores are natural-log likelihoods from the eval rows.
"""
from __future__ import annotations

import json
import math
import sys
from collections import defaultdict

KINDS = ("implicit", "paraphrase", "synonym", "typo", "negation", "absent")


def lse(xs):
    top = max(xs)
    return top + math.log(sum(math.exp(x - top) for x in xs))


def norm(xs):
    """log-softmax: a rule's scores as a distribution over its options."""
    z = lse(xs)
    return [x - z for x in xs]


def pmi(r, name):
    if name + "_pmi" in r:  # rows of the current decide_eval.py: the agent's own PMI term
        return r[name + "_pmi"]
    return [a - b for a, b in zip(r[name], r[name + "_null"])]


def means_pmi(r):
    return pmi(r, "means")


def listed_pmi(r):
    return pmi(r, "listed")


def letters(r):
    return norm(r["letters"])


def letters_pmi(r):
    return [a - b for a, b in zip(norm(r["letters"]), norm(r["letters_null"]))]


def interp_pmi(r):
    return r["interp_pmi"]


def chat_pmi(r):
    return pmi(r, "chat")


def chat(r):
    return norm(r["chat"])


def channel(r):
    return r["channel"] + [r["channel_base"]]


def norm_of(f):
    """f's scores as shares of their own total (GoalChooser's _combine does this before adding)."""
    def g(r):
        return norm(f(r))
    g.__name__ = f.__name__
    return g


def plus(*fs, w=None):
    w = w or [1.0] * len(fs)

    def f(r):
        parts = [g(r) for g in fs]
        return [sum(wi * p[i] for wi, p in zip(w, parts)) for i in range(len(parts[0]))]
    f.__name__ = "+".join(g.__name__ for g in fs) + (f" w{w}" if any(x != 1.0 for x in w) else "")
    return f


def with_need(f, weight=1.0):
    """Objects ranked by f's object scores plus the need share; "none" as f decides it."""
    def g(r):
        s = f(r)
        return [v + weight * n for v, n in zip(s[:-1], r["need"])] + [s[-1]]
    g.__name__ = f"{f.__name__}+need" + (f"x{weight}" if weight != 1.0 else "")
    return g


_SCENES: dict = {}


def interp_names(r) -> set:
    """The scene objects the interpretation names by name or alias (the agent's own matching)."""
    from llmnav_local.agent.goal_text import objects_named_in
    from llmnav_local.robotics.scene import load_scene

    scene = _SCENES.setdefault(r["scene"], load_scene(r["scene"]))
    return objects_named_in(r.get("interp", ""), scene) & set(r["names"])


def named_first(f):
    """An interpretation that names exactly one of the candidates goes there; else f decides."""
    def g(r):
        s = f(r)
        named = interp_names(r) if "interp" in r else set()
        if len(named) == 1:
            return [0.0 if n in named else -1e9 for n in r["names"]] + [-1e9]
        return s
    g.__name__ = f"named>{f.__name__}"
    return g


def decide(rule, none_from, r, bias=0.0):
    """(absent, object): "none" by `none_from`'s scale (its last entry against its best object),
    the object by `rule`'s object scores."""
    nz = none_from(r)
    absent = nz[-1] + bias > max(nz[:-1])
    s = rule(r)[:-1]
    return absent, r["names"][max(range(len(s)), key=s.__getitem__)]


def evaluate(rows, rule, none_from, bias=0.0):
    got = defaultdict(lambda: [0, 0])
    fr = [0, 0]
    for r in rows:
        absent, obj = decide(rule, none_from, r, bias)
        right = absent if r["target"] == "none" else (not absent and obj == r["target"])
        k = r["kind"]
        got[k][0] += right
        got[k][1] += 1
        if r["target"] != "none":
            fr[0] += absent
            fr[1] += 1
    return got, fr


def main(*paths: str) -> int:
    """Rows of several eval files of the same cases (e.g. one with --terms chat) are merged by key."""
    merged: dict = {}
    for path in paths:
        for line in open(path):
            if line.strip():
                r = json.loads(line)
                old = merged.setdefault(r["key"], r)
                if old is not r:
                    old.setdefault("rules", {}).update({k: v for k, v in r.get("rules", {}).items() if k not in old["rules"]})
    rows = [{**r, **r["rules"]} for r in merged.values() if r.get("meaning")]
    today = defaultdict(lambda: [0, 0])
    for r in rows:
        today[r["kind"]][0] += r["right"]
        today[r["kind"]][1] += 1
    rules = [
        ("means PMI (today without need)", means_pmi, means_pmi),
        ("means PMI + need (today)", with_need(means_pmi), means_pmi),
        ("listed PMI", listed_pmi, listed_pmi),
        ("listed PMI + need", with_need(listed_pmi), listed_pmi),
        ("letters", letters, letters),
        ("letters PMI", letters_pmi, letters_pmi),
        ("letters + need", with_need(letters), letters),
        ("channel", channel, channel),
        ("channel + need", with_need(channel), means_pmi),
        ("channel, none by means PMI", channel, means_pmi),
        ("means PMI + channel", plus(means_pmi, channel), means_pmi),
        ("means PMI + channel + need", with_need(plus(means_pmi, channel)), means_pmi),
        ("listed PMI + channel + need", with_need(plus(listed_pmi, channel)), listed_pmi),
        ("means PMI + letters + need", with_need(plus(means_pmi, letters)), means_pmi),
        ("means PMI + listed PMI + need", with_need(plus(means_pmi, listed_pmi)), means_pmi),
        ("means+listed PMI + channel + need", with_need(plus(means_pmi, listed_pmi, channel)), means_pmi),
        ("all four + need", with_need(plus(means_pmi, listed_pmi, channel, letters)), means_pmi),
        ("means PMI + letters PMI + channel + need", with_need(plus(means_pmi, letters_pmi, channel)), means_pmi),
    ]
    # the model's own interpretation first (GoalChooser.interpret), then the meaning lead with it in view
    rules += [
        ("interp PMI", interp_pmi, interp_pmi),
        ("interp PMI + need", with_need(interp_pmi), interp_pmi),
        ("interp PMI + need, none by means PMI", with_need(interp_pmi), means_pmi),
    ]
    for w in (0.5, 1.0, 2.0):
        f = plus(norm_of(means_pmi), norm_of(interp_pmi), w=[1.0, w])
        rules += [(f"means PMI + interp PMI w{w}, none by the sum", f, f),
                  (f"means PMI + interp PMI w{w} + need, none by the sum", with_need(f), f),
                  (f"means PMI + interp PMI w{w} + need, none by means PMI", with_need(f), means_pmi)]
    # a plain chat turn apart from the agent's prompt (decide_eval.py --terms chat)
    rules += [("chat", chat, chat), ("chat PMI", chat_pmi, chat_pmi), ("chat PMI + need", with_need(chat_pmi), chat_pmi),
              ("chat + need, none by chat", with_need(chat), chat),
              ("chat PMI + need, none by interp PMI", with_need(chat_pmi), interp_pmi)]
    for w in (0.5, 1.0, 2.0):
        f = plus(norm_of(interp_pmi), norm_of(chat_pmi), w=[1.0, w])
        rules += [(f"interp PMI + chat PMI w{w} + need, none by the sum", with_need(f), f),
                  (f"interp PMI + chat PMI w{w} + need, none by interp PMI", with_need(f), interp_pmi)]
    # the aside question with other worked examples (decide_eval.py --aside-only --aside-examples LABEL=...)
    for key in sorted({k for r in rows for k in r if k.startswith("chat_") and k.endswith("_pmi")}):
        name = key[len("chat_"):-len("_pmi")]
        term = (lambda key: lambda r: r[key])(key)
        term.__name__ = f"chat_{name}"
        rules += [(f"chat[{name}] PMI", term, term), (f"chat[{name}] PMI + need", with_need(term), term)]
        for w in (1.0, 2.0, 3.0):
            f = plus(norm_of(interp_pmi), norm_of(term), w=[1.0, w])
            rules.append((f"interp PMI + chat[{name}] w{w} + need, none by the sum", with_need(f), f))
            f = plus(norm_of(interp_pmi), norm_of(chat_pmi), norm_of(term), w=[1.0, 2.0, w])
            rules.append((f"interp PMI + chat w2 + chat[{name}] w{w} + need, none by the sum", with_need(f), f))
    # another interpretation in the same lead (interp2_pmi: generated in the aside context with worked examples)
    if any("interp2_pmi" in r for r in rows):
        i2 = lambda r: r["interp2_pmi"]
        i2.__name__ = "interp2"
        rules += [("interp2 PMI", i2, i2), ("interp2 PMI + need", with_need(i2), i2)]
        for w in (1.0, 2.0, 3.0):
            f = plus(norm_of(i2), norm_of(chat_pmi), w=[1.0, w])
            rules.append((f"interp2 PMI + chat PMI w{w} + need, none by the sum", with_need(f), f))
            f = plus(norm_of(interp_pmi), norm_of(i2), norm_of(chat_pmi), w=[1.0, 1.0, w])
            rules.append((f"interp PMI + interp2 PMI + chat PMI w{w} + need, none by the sum", with_need(f), f))
    for label, f, nf in list(rules):
        if "interp" in label or label == "means PMI + need (today)":
            rules.append((f"interp names one object, else {label}", named_first(f), named_first(nf)))
    # the same sums deciding "none" too (as MeaningRule does: none's channel term is the room's)
    for w in (0.25, 0.5, 1.0):
        for label, f in (("means PMI + channel", plus(means_pmi, channel, w=[1.0, w])),
                         ("means PMI + listed PMI", plus(means_pmi, listed_pmi, w=[1.0, w])),
                         ("means+listed PMI + channel", plus(means_pmi, listed_pmi, channel, w=[1.0, 1.0, w]))):
            rules.append((f"{label} w{w} + need, none by the sum", with_need(f), f))
    head = "| rule (dev) | " + " | ".join(KINDS) + " | false refusals |"
    print(head)
    print("|---" * (len(KINDS) + 2) + "|")
    cell = lambda d, k: f"{d[k][0]}/{d[k][1]}" if d[k][1] else "-"
    fr_today = sum(r["absent"] for r in rows if r["target"] != "none")
    print("| today's rows (bench decide) | " + " | ".join(cell(today, k) for k in KINDS)
          + f" | {fr_today}/{sum(r['target'] != 'none' for r in rows)} |")
    for label, rule, none_from in rules:
        try:
            got, fr = evaluate(rows, rule, none_from)
        except KeyError:  # a rule of scores these rows lack (--letters)
            continue
        print(f"| {label} | " + " | ".join(cell(got, k) for k in KINDS) + f" | {fr[0]}/{fr[1]} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(*sys.argv[1:]))
