"""Model speed, printed, not asserted (ratios within one run: a shared machine is noisy).

    warm(model, runs, instruction, scene)   cold process vs warm processes (`run --profile` each)
    new_room(model, instruction)            a room the KV cache has never seen
    grammar(model, repeats)                 constrained vs unconstrained generation

`warm` runs the same task (`llmnav-local run --profile`) in fresh processes over one new KV
cache folder: the first process evaluates the system prompt and saves its state, the later
ones load it. It prints each process's per-turn profile and the ratio of their first turns.

`new_room` writes a scene file of its own (a copy of the bedroom under another name and title,
one object renamed, so no cache entry can match it) and runs one instruction in fresh processes
over one KV folder: (1) the shipped bedroom into the empty folder (everything evaluated; the part
of the system prompt before the room is saved on its own), (2) the new room (only its room
section is evaluated), (3) the new room again (all loaded). It prints the first turn's model
seconds of each and their ratios.

`grammar` generates on one prompt with and without a grammar that constrains every token
(free text of letters), greedy and sampled, our decoder and llama.cpp's grammar sampler, each
from the same cache state (the prompt evaluated), and prints generated tokens/s and the ratio
to the unconstrained speed.
"""
from __future__ import annotations

import json
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable

from llmnav_local.errors import LlmnavError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib
from llmnav_local.robotics.scene import scene_files

Echo = Callable[[str], None]


def warm(model: str, runs: int, instruction: str, scene: str, work: Path, max_steps: int | None = None,
         echo: Echo = print) -> None:
    """The same task in fresh processes over one new KV folder: the first is cold, the later load its state."""
    kv = _folder(work / "kv")
    profiles = []
    for i in range(runs):
        out = _folder(work / f"run{i}")
        cmd = _run_command(model, instruction, scene, out, kv, max_steps)
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        found = sorted(out.glob("profile_*.json"))
        if not found:
            raise LlmnavError(f"run {i} wrote no profile (exit {proc.returncode}):\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
        prof = json.loads(found[0].read_text())
        prof["wall_s"] = wall
        profiles.append(prof)
        echo(f"--- process {i + 1} ({'cold: empty cache' if i == 0 else 'warm'}), exit {proc.returncode}, "
              f"{wall:.1f} s wall")
        echo(proc.stdout[proc.stdout.index("profile ("):].rstrip() if "profile (" in proc.stdout else proc.stdout)
    first = [p["steps"][0]["model_s"] for p in profiles]
    total = [sum(s["model_s"] for s in p["steps"]) for p in profiles]
    echo(f"\n{model}, '{instruction}' in the {scene}:")
    echo(f"  first turn in the model: cold {first[0]:.2f} s; warm {', '.join(f'{f:.2f}' for f in first[1:])} s; "
          f"ratio cold/warm {first[0] / statistics.median(first[1:]):.1f}x")
    echo(f"  whole task in the model: cold {total[0]:.2f} s; warm {', '.join(f'{t:.2f}' for t in total[1:])} s")
    rates = profiles[-1].get("rates") or {}
    if rates:
        echo(f"  raw rates (last process): prompt {rates['prompt_tok_s']:.0f} tok/s, "
              f"generation {rates['gen_tok_s']:.1f} tok/s")


def _run_command(model: str, instruction: str, scene: str, out: Path, kv: Path, max_steps: int | None) -> list[str]:
    """`llmnav-local run --profile` in a fresh process, its KV cache in `kv`."""
    return ([sys.executable, "-m", "llmnav_local.cli", "run", instruction, "--scene", scene, "--model", model,
             "--out", str(out), "--cache-dir", str(kv), "--profile"]
            + (["--max-steps", str(max_steps)] if max_steps is not None else []))


def _folder(path: Path) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    return path


def _run_once(model: str, instruction: str, scene: str, kv: Path, out: Path, label: str, echo: Echo) -> dict:
    cmd = _run_command(model, instruction, scene, out, kv, None)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    found = sorted(out.glob("profile_*.json"))
    if not found:
        raise LlmnavError(f"{label}: no profile (exit {proc.returncode}):\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
    prof = json.loads(found[0].read_text())
    prof["wall_s"] = wall
    prime = prof.get("prime") or {}
    echo(f"--- {label}: exit {proc.returncode}, {wall:.1f} s wall; prefix {prime.get('tokens')} tokens, "
          f"{prime.get('source')} (shared part: {prime.get('shared_tokens')} tokens, {prime.get('shared_source')}), "
          f"{prime.get('evaluated')} evaluated, {prime.get('seconds', 0):.2f} s; first turn {prof['steps'][0]['model_s']:.2f} s")
    return prof


def new_room(model: str, instruction: str, work: Path, echo: Echo = print) -> None:
    """A scene file never seen (the bedroom renamed, one object renamed) against the shipped bedroom."""
    src = scene_files()["bedroom"].read_text(encoding="utf-8")
    data = tomllib.loads(src)
    first = data["objects"][0]["name"]
    text = src.replace(f'name = "{data["name"]}"', 'name = "speed_test_room"', 1)
    text = text.replace(f'title = "{data["title"]}"', f'title = "Guest room {int(time.time())}"', 1)
    text = text.replace(f'name = "{first}"', f'name = "old {first}"', 1)
    room = _folder(work / "room") / "speed_test_room.toml"
    room.write_text(text, encoding="utf-8")
    kv = _folder(work / "kv")
    runs = [("bedroom", "1. the shipped bedroom, empty cache"), (str(room), f"2. a room never seen ({room.name})"),
            (str(room), "3. the same room again")]
    cold, new, again = (_run_once(model, instruction, scene, kv, _folder(work / f"run{i}"), label, echo)
                        for i, (scene, label) in enumerate(runs, 1))
    c, n, a = (p["steps"][0]["model_s"] for p in (cold, new, again))
    echo(f"\n{model}, '{instruction}': first turn in the model: empty cache {c:.2f} s, a new room {n:.2f} s, "
          f"that room again {a:.2f} s; new room / empty cache {n / c:.2f}x")
    rates = again.get("rates") or {}
    if rates:
        echo(f"  raw rates (last process): prompt {rates['prompt_tok_s']:.0f} tok/s, "
              f"generation {rates['gen_tok_s']:.1f} tok/s")


def grammar(model: str, repeats: int, tokens: int = 60, echo: Echo = print) -> None:
    """Tokens/s with and without a grammar on every token, our decoder and llama.cpp's sampler."""
    from llmnav_local.llm.config import resolve_model
    from llmnav_local.llm.load import load_model

    llm = load_model(resolve_model(model), cache=False)
    prompt = llm.format_chat([{"role": "user", "content": "Describe a kitchen in a few sentences."}])
    free = 'root ::= [a-zA-Z ,.]{250,300}'  # cannot end within the 60 tokens
    n = tokens
    cases = [("unconstrained greedy", None, 0.0, True), ("our decoder, greedy", free, 0.0, True),
             ("llama.cpp grammar sampler, greedy", free, 0.0, False),
             ("unconstrained sampled t=0.8", None, 0.8, True), ("our decoder, sampled t=0.8", free, 0.8, True),
             ("llama.cpp grammar sampler, sampled t=0.8", free, 0.8, False)]
    speed: dict[str, list[float]] = {name: [] for name, *_ in cases}
    for _ in range(repeats):
        for name, gram, temp, ours in cases:
            llm.skip_forced = ours
            llm.complete(prompt, max_tokens=1)  # same cache state for every case: the prompt evaluated
            t0 = time.perf_counter()
            out = llm.complete(prompt, gram, max_tokens=n, temperature=temp, seed=3)
            gen_s = time.perf_counter() - t0
            speed[name].append(out.completion_tokens / gen_s)
    llm.skip_forced = True
    best = {name: max(v) for name, v in speed.items()}
    echo(f"{model}: {n} tokens per case, best of {repeats}, the prompt already in the KV cache")
    for name, _, temp, _ in cases:
        ref = best["unconstrained greedy" if temp == 0 else "unconstrained sampled t=0.8"]
        echo(f"  {name:<42} {best[name]:6.1f} tok/s  {best[name] / ref:5.2f}x unconstrained")
