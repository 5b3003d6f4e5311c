"""`bench scaling` and `bench memory`: the goal decision's cost against the room's size, and a chat
session's resident memory (on the `bench` group, registered by cli.decide)."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from llmnav_local.cli.errors import INTERRUPTED, friendly
from llmnav_local.cli.outputs import check_out_dir
from llmnav_local.llm.config import EMBEDDED_MODEL

ModelOpt = Annotated[str, typer.Option("--model", "-m", help="A models.toml name or a .gguf path.")]
CacheOpt = Annotated[bool, typer.Option("--cache/--no-cache", help="Keep prefix states in a fresh temporary KV "
                                        "cache, as a warm install does: the part of the system prompt every room "
                                        "shares is evaluated once, each room's own part in its first turn.")]


def _load(model: str, cache: bool, cache_dir: str | None = None):
    from llmnav_local.agent.config import agent_config
    from llmnav_local.llm.config import resolve_model
    from llmnav_local.llm.load import load_model
    from llmnav_local.llm.memory import rss_mb

    spec = resolve_model(model)
    loaded = load_model(spec, cache=cache, cache_dir=cache_dir)
    return spec, loaded, agent_config(spec), rss_mb()


def scaling(
    model: ModelOpt = EMBEDDED_MODEL,
    objects: Annotated[str, typer.Option(help="Comma list of room sizes (objects), smallest first.")] = "10,30,60,120,250",
    out: Annotated[Path, typer.Option("--out", "-o", help="Folder for scaling_<model>.jsonl, .md and .png.")] = Path("runs/scaling"),
    cache: CacheOpt = True,
) -> None:
    """The first goal decision of three instructions (one naming an object, one in other words, one
    naming nothing of the room) in synthetic rooms of more and more objects (copies of the shipped
    scenes' objects): tokens and seconds, and their ratio to the smallest room, plotted."""
    from llmnav_local.bench.scaling import decide_rows, table, write
    from llmnav_local.errors import UserError

    try:
        counts = [int(v) for v in objects.split(",") if v.strip()]
    except ValueError:
        counts = []
    if not counts or min(counts) < 1 or max(counts) > 1000:
        raise UserError(f"--objects must be a comma list of numbers in [1, 1000], got {objects!r}")
    check_out_dir(out, "--out")
    import tempfile

    with tempfile.TemporaryDirectory(prefix="llmnav-scaling-kv-") as kv:  # every run starts from the same state
        spec, loaded, config, _ = _load(model, cache, kv)
        try:
            rows = decide_rows(loaded, config, counts)
        finally:
            loaded.close()
    png = write(rows, out, spec.name)
    typer.echo(table(rows, spec.name))
    typer.echo(f"plot: {png}")


def memory(
    model: ModelOpt = EMBEDDED_MODEL,
    instructions: Annotated[int, typer.Option(help="Instructions in the session.")] = 30,
    scene: Annotated[str, typer.Option("--scene", "-s", help="A shipped scene.")] = "living_room",
    drive: Annotated[bool, typer.Option(help="Run every instruction in the simulator as chat does (else the "
                                             "goal decision only).")] = True,
    out: Annotated[Path, typer.Option("--out", "-o", help="Folder for memory_<model>.json.")] = Path("runs/memory"),
    cache: CacheOpt = False,
) -> None:
    """A chat session's resident memory: one model, one world, instruction after instruction, the
    process's RSS and peak after each (/proc/self/status), against the model file's size."""
    from llmnav_local.bench.memory import session_memory, summary
    from llmnav_local.errors import UserError

    if not 1 <= instructions <= 1000:
        raise UserError(f"--instructions must be in [1, 1000], got {instructions}")
    check_out_dir(out, "--out")
    spec, loaded, config, after_load = _load(model, cache)
    try:
        samples = session_memory(loaded, config, scene, instructions, drive=drive)
        steps = list(loaded.memory.notes)
    finally:
        loaded.close()
    result = summary(spec.name, spec.require_path().stat().st_size / 2**20, after_load, samples)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"memory_{spec.name.replace('/', '_')}.json"
    path.write_text(json.dumps({**result, "loading": steps, "samples": samples}, indent=1), encoding="utf-8")
    for n in steps:
        typer.echo(f"  {n['step']:<28} RSS {n['rss_mb']:>8.0f} MB  peak {n['peak_mb']:>8.0f} MB")
    typer.echo(f"model file {result['file_mb']:.0f} MB; RSS after loading {result['loaded_rss_mb']:.0f} MB, after "
               f"instruction 1 {result['first_rss_mb']:.0f} MB, after {result['instructions']} "
               f"{result['last_rss_mb']:.0f} MB; peak {result['peak_mb']:.0f} MB (target <= file + 1536 = "
               f"{result['target_mb']:.0f}: {'met' if result['within_target'] else 'NOT met'}); growth first tenth "
               f"to last {100 * (result['growth'] or 0):+.1f} %")
    typer.echo(f"samples: {path}")


def register(group: typer.Typer) -> None:
    group.command("scaling")(friendly(interrupted=INTERRUPTED)(scaling))
    group.command("memory")(friendly(interrupted=INTERRUPTED)(memory))
