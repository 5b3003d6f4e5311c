"""`llmnav-local bench soak chat|bench`: does a long session hold its memory and its pace?"""
from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Annotated, Optional

import typer

from llmnav_local.cli.errors import friendly
from llmnav_local.errors import UserError
from llmnav_local.llm.config import EMBEDDED_MODEL

soak_app = typer.Typer(help="Soak: resident memory (RSS) at the start, middle and end of a long session, and "
                            "the time per item over its first and last tenth.", no_args_is_help=True,
                       add_completion=False)

NOpt = Annotated[int, typer.Option("--n", help="Instructions (chat) or trials (bench).")]


@soak_app.command("chat")
@friendly
def chat(
    n: NOpt = 200,
    scene: Annotated[str, typer.Option("--scene", "-s", help="Scene name.")] = "kitchen",
    model: Annotated[str, typer.Option("--model", "-m", help="A models.toml name or a .gguf path.")] = EMBEDDED_MODEL,
    threads: Annotated[Optional[int], typer.Option(help="llama.cpp threads (default: the model's entry).")] = None,
    progress: Annotated[bool, typer.Option(help="A line per instruction on stderr.")] = True,
) -> None:
    """One agent, as `chat` holds it, given N instructions "take me to the <object>" in a row
    (cycling over the scene's objects) after one warm-up instruction that is not counted."""
    from llmnav_local.bench.soak import soak_chat
    from llmnav_local.cli.agents import agent_setup

    if n < 1:
        raise UserError(f"--n must be a whole number >= 1, got {n}")
    with tempfile.TemporaryDirectory(prefix="soak-chat-") as tmp:
        out = Path(tmp)
        agent, spec, world = agent_setup(model, scene, False, out, None, None, None, cache_dir=out / "kv",
                                         threads=threads)
        soak_chat(agent, spec, world, n, echo=typer.echo,
                  progress=(lambda line: typer.echo(line, err=True)) if progress else None)


@soak_app.command("bench")
@friendly
def bench(
    n: NOpt = 10000,
    scene: Annotated[str, typer.Option("--scene", "-s", help="`all` or a comma list of scene names; the "
                                                             "trials are split evenly over them.")] = "all",
) -> None:
    """N conventional trials in one `bench --method conventional` process, its RSS sampled from /proc
    as the records come in; the seconds per trial over the first and last tenth of each scene."""
    from llmnav_local.bench.runner import resolve_scenes
    from llmnav_local.bench.soak import soak_bench

    if n < 1:
        raise UserError(f"--n must be a whole number >= 1, got {n}")
    names = resolve_scenes(scene)
    if scene.strip() == "all":
        names = sorted(names)  # the order the script measured in: bedroom, kitchen, living_room
    with tempfile.TemporaryDirectory(prefix="soak-bench-") as tmp:
        soak_bench(n, ",".join(names), Path(tmp), echo=typer.echo)
