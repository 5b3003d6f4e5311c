"""`llmnav-local chat`: type instructions to one agent in one world, watch it reason and drive."""
from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated, Optional

import typer

from llmnav_local.cli import bags
from llmnav_local.cli.agents import (GuiOpt, ModelOpt, OutOpt, add_agent_run, agent_setup, check_instruction,
                                     choose_model, events, save_bag)
from llmnav_local.cli.asking import ask_person, report
from llmnav_local.cli.cache import CacheDirOpt, NoCacheOpt, ThreadsOpt
from llmnav_local.cli.errors import friendly
from llmnav_local.cli.live import LiveHostOpt, LiveOpt, LivePortOpt, LiveWaitOpt, RealTimeOpt, check_live, live_stream
from llmnav_local.cli.options import CoverageOpt, SceneOpt, apply_coverage
from llmnav_local.cli.outputs import unique_path
from llmnav_local.errors import UserError

QUIT_WORDS = {"quit", "exit", "bye", "q", "goodbye", "stop chat"}  # end `chat`; never taken as an instruction


@friendly
def chat(
    model: ModelOpt = None,
    scene: SceneOpt = "living_room",
    gui: GuiOpt = False,
    out: OutOpt = Path("runs"),
    reasoning: Annotated[Optional[str], typer.Option(help="off | free | goal (default: the model's entry).")] = None,
    temperature: Annotated[Optional[float], typer.Option(help="Sampling temperature.")] = None,
    verbose: Annotated[bool, typer.Option(help="Show llama.cpp's log and the KV cache's notes.")] = False,
    cache_dir: CacheDirOpt = None,
    no_cache: NoCacheOpt = False,
    threads: ThreadsOpt = None,
    ask: Annotated[Optional[bool], typer.Option(
        "--ask/--no-ask", help="When the goal decision's calibrated set holds several goals (or \"not here\"), "
                               "ask which one was meant (default: when the input is a terminal).")] = None,
    coverage: CoverageOpt = None,
    live: LiveOpt = False,
    live_port: LivePortOpt = None,
    live_host: LiveHostOpt = None,
    real_time: RealTimeOpt = False,
    live_wait: LiveWaitOpt = False,
) -> None:
    """Talk to the robot: type instructions, watch the reasoning and tool calls stream. /quit to leave.

    When it is unsure it asks "The sofa or the armchair?": answer with a number, a name, other
    words ("the comfy one"), "neither", or a new instruction. With --no-ask (or input that is not
    a terminal) it drives nowhere and says what it was unsure between."""
    check_live(live, live_host, live_port, real_time, live_wait)
    model = choose_model(model, "chat")
    with live_stream(live, live_host, live_port, real_time, live_wait) as stream:  # one server for the session
        agent, spec, world = agent_setup(model, scene, gui, out, reasoning, temperature, None, verbose,
                                         cache_dir, no_cache, threads)
        apply_coverage(agent, coverage)
        if ask if ask is not None else sys.stdin.isatty():
            agent.ask = ask_person
        else:  # nobody to ask this turn: drive nowhere and say which, as `run` does; the next line can name it
            agent.config.unsure = "stop"
        rec = bags.recorder(agent.session.scene, world, stream=stream)
        try:
            instructions = _converse(agent, spec.name, world, rec)
        finally:
            world.close()
    if instructions:  # the whole conversation, one bag
        save_bag(rec, unique_path(out, f"chat_{agent.session.scene.name}", ""))


def _converse(agent, model_name: str, world, rec) -> int:
    """Read instructions until the end of the input or a quit word; return how many were run."""
    sc = agent.session.scene
    typer.secho(f"{model_name} in the {sc.title.lower()}. Objects: {', '.join(o.name for o in sc.objects)}", bold=True)
    typer.secho("Type an instruction (\"take me to the sofa\"), /pose, or quit (also exit, bye).", dim=True)
    instructions = 0
    while True:
        try:
            line = input("you> ").strip()
        except EOFError:
            break
        if not line:
            continue
        if line.lower().strip("/!. ") in QUIT_WORDS:
            break
        try:
            check_instruction(line)
        except UserError as exc:
            typer.secho(f"error: {exc}", fg=typer.colors.RED, err=True)
            continue
        if line == "/pose":
            typer.echo(json.dumps(world.get_husky_position().as_dict()))
            continue
        t_start = rec.now() if rec is not None else 0.0
        try:
            res = agent.run(line, on_event=events(rec, agent, line, model_name))
        except UserError as exc:  # e.g. a line too long for the context: say so, take the next one
            typer.secho(f"error: {exc}", fg=typer.colors.RED, err=True)
            continue
        report(res, "asked" if agent.ask is not None else "chat")
        add_agent_run(rec, res, agent, model_name, t_start)
        instructions += 1
    return instructions
