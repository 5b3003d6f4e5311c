"""How the goal decision's cost grows with the room: the first goal decision of a few
instructions (one naming an object, one in other words, one naming nothing of the room) in
synthetic rooms of more and more objects (bench.synthetic), with one warm model. Every number is
measured in the same process, and each room is also given as a ratio to the smallest room of the
run, so that a busy machine moves the seconds but less the ratios.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from llmnav_local.bench.synthetic import many_objects

# (kind, instruction): the kinds a decision takes different routes for
INSTRUCTIONS = (
    ("named", "Take me to the sofa."),
    ("other_words", "I want to put my feet up somewhere soft and read."),
    ("nothing", "Take me to the spaceship."),
)
# decided first in a shipped room that is not measured: the aside context made, the part of the
# system prompt every room shares cached, and no room measured has anything cached of its own
WARM_UP = ("kitchen", "Take me somewhere to rest.")


def decide_rows(model, config, counts: list[int], instructions=INSTRUCTIONS, progress: bool = True) -> list[dict]:
    """One row per (room size, instruction): tokens and seconds of the first goal decision, the
    system prompt's tokens, its warm-up (prime) seconds, the candidates scored and what was decided."""
    from llmnav_local.agent.loop import Agent
    from llmnav_local.agent.session import Session

    rows = []
    from llmnav_local.robotics.scene import load_scene

    warm = Agent(model, Session(load_scene(WARM_UP[0]), None), config)
    warm.decide_goal(WARM_UP[1])
    for n in counts:
        scene = many_objects(n)
        agent = Agent(model, Session(scene, None), config)
        system_tokens = model.count_tokens(agent.system) if hasattr(model, "count_tokens") else None
        for kind, text in instructions:
            t0 = time.perf_counter()
            d, spent = agent.decide_goal(text)
            wall = time.perf_counter() - t0
            trace = d.trace or {}
            row = {"objects": n, "kind": kind, "instruction": text, "stated": d.stated, "absent": d.absent,
                   "offered": d.offered, "system_tokens": system_tokens,
                   "candidates": len(trace.get("candidates", [])) or None,
                   "shortlist": trace.get("shortlist"), "wall_s": round(wall, 3), **spent}
            rows.append(row)
            if progress:
                print(f"[{n} objects] {kind}: {text!r} -> {'(none)' if d.absent else d.stated}"
                      f" {row['tokens']} tokens, {row['seconds']:.2f} s (prime {row['prime_s']:.2f} s)",
                      file=sys.stderr, flush=True)
    primes = {}
    for r in rows:  # the room's first decision warmed its prompt up: any instruction's first turn pays that
        primes.setdefault(r["objects"], r["prime_s"])
        r["first_turn_s"] = round(primes[r["objects"]] + r["seconds"], 3)
    base = {r["kind"]: r for r in rows if r["objects"] == min(counts)}
    for r in rows:
        b = base[r["kind"]]
        r["tokens_ratio"] = round(r["tokens"] / b["tokens"], 3) if b.get("tokens") else None
        r["seconds_ratio"] = round(r["seconds"] / b["seconds"], 3) if b.get("seconds") else None
    return rows


def table(rows: list[dict], model_name: str) -> str:
    """A markdown table: per room size and kind, tokens, seconds and their ratio to the smallest room."""
    lines = [f"model {model_name}; × = ratio to the smallest room of this run; first turn = the room's "
             "prompt warm-up (its own part: the shared part is cached) + this decision",
             "", "| objects | kind | system prompt tokens | candidates scored | tokens | × | seconds | × | first turn s |",
             "|---:|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['objects']} | {r['kind']} | {r['system_tokens']} | {r['candidates'] or '-'} | {r['tokens']} "
                     f"| {r['tokens_ratio']} | {r['seconds']:.2f} | {r['seconds_ratio']} "
                     f"| {r['first_turn_s']:.2f} |")
    return "\n".join(lines)


def plot(rows: list[dict], path: Path, model_name: str) -> None:
    """Tokens and seconds of the decision against the room's objects, one line per kind (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_t, ax_s, ax_f) = plt.subplots(1, 3, figsize=(14, 4))
    for kind in dict.fromkeys(r["kind"] for r in rows):
        mine = [r for r in rows if r["kind"] == kind]
        xs = [r["objects"] for r in mine]
        ax_t.plot(xs, [r["tokens"] for r in mine], marker="o", label=kind)
        ax_s.plot(xs, [r["seconds"] for r in mine], marker="o", label=kind)
        ax_f.plot(xs, [r["first_turn_s"] for r in mine], marker="o", label=kind)
    ax_t.set(xlabel="objects in the room", ylabel="tokens evaluated by the decision", title="tokens")
    ax_s.set(xlabel="objects in the room", ylabel="seconds (warm model)", title="seconds")
    ax_f.set(xlabel="objects in the room", ylabel="seconds", title="first turn: room prompt warm-up + decision")
    for ax in (ax_t, ax_s, ax_f):
        ax.grid(alpha=0.3)
        ax.legend()
    fig.suptitle(f"goal decision cost against room size: {model_name}")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def write(rows: list[dict], out: Path, model_name: str) -> Path:
    """rows.jsonl, summary.md and scaling.png under `out`; returns the PNG's path."""
    out.mkdir(parents=True, exist_ok=True)
    stem = model_name.replace("/", "_")
    (out / f"scaling_{stem}.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows), encoding="utf-8")
    (out / f"scaling_{stem}.md").write_text(table(rows, model_name) + "\n", encoding="utf-8")
    png = out / f"scaling_{stem}.png"
    plot(rows, png, model_name)
    return png
