"""What the agent commands (`run`, `chat`, `replay`) share: their options, the checks of the
input, the model chosen by default, the model and world loaded, and the printing of events."""
from __future__ import annotations

import math
import os
import sys
from pathlib import Path
from typing import Annotated, Optional

import typer

from llmnav_local.cli import bags
from llmnav_local.cli.outputs import check_out_dir, unique_path
from llmnav_local.errors import UserError

GuiOpt = Annotated[bool, typer.Option("--gui", help="Open the PyBullet window (needs a display).")]
OutOpt = Annotated[Path, typer.Option("--out", "-o", help="Folder for pictures and transcripts.")]
ModelOpt = Annotated[Optional[str], typer.Option(
    "--model", "-m", help="A models.toml name (see `llmnav-local models`) or a path to any .gguf file "
                          "(default: the best model present, by the entries' default_rank, or $LLMNAV_MODEL).")]
EMBEDDED_HINT = ("hint: the embedded SmolLM2-135M understands little; for a better one: "
                 "llmnav-local models pull qwen2.5-coder-1.5b")


def choose_model(model: Optional[str], command: str) -> str:
    """--model as given; without it, the default model, named on the command's first line. `chat`
    on the embedded model adds a hint that a better one can be pulled."""
    from llmnav_local.llm.config import EMBEDDED_MODEL, default_model

    if model is None:
        model, why = default_model()
        typer.echo(f"model: {model} ({why}; --model to choose)")
    if command == "chat" and model == EMBEDDED_MODEL:
        typer.secho(EMBEDDED_HINT, dim=True)
    return model


def agent_setup(model: str, scene: str, gui: bool, out: Path, reasoning: Optional[str], temperature: Optional[float],
                max_steps: Optional[int], verbose: bool = False, cache_dir: Optional[Path] = None,
                no_cache: bool = False, threads: Optional[int] = None):
    """Check every option, the scene and the output folder, then load the model and the world;
    return (agent, spec, world). Nothing slow happens before all the input is known to be good."""
    from llmnav_local.agent.config import agent_config
    from llmnav_local.agent.loop import Agent
    from llmnav_local.agent.session import Session
    from llmnav_local.llm.config import resolve_model
    from llmnav_local.llm.load import load_model
    from llmnav_local.robotics.scene import load_scene
    from llmnav_local.sim.world import World

    check_agent_flags(reasoning, temperature, max_steps)
    check_gui(gui)
    if threads is not None and not 1 <= threads <= 1024:
        raise UserError(f"--threads must be a whole number in [1, 1024], got {threads}")
    spec = resolve_model(model)
    if threads is not None:
        from dataclasses import replace

        spec = replace(spec, n_threads=threads)
    cfg = agent_config(spec, reasoning=reasoning, max_steps=max_steps, temperature=temperature)
    sc = load_scene(scene)
    check_out_dir(out / "maps", "--out")
    spec.require_path()
    typer.secho(f"loading {spec.name} ...", dim=True, err=True)
    llm = load_model(spec, verbose=verbose, cache_dir=cache_dir, cache=not no_cache)
    world = World(sc, gui=gui)
    session = Session(sc, world, out_dir=unique_path(out / "maps", sc.name, ""))  # this run's own maps
    session.on_drive = drive_picture(out)
    return Agent(llm, session, cfg), spec, world


def check_gui(gui: bool) -> None:
    """--gui needs a display; without one PyBullet ends the process with no `error:` line (after the work)."""
    if gui and sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise UserError("--gui needs a display, and DISPLAY is not set (no X server); leave out --gui, "
                        "or run it where a desktop is")


def check_agent_flags(reasoning: Optional[str], temperature: Optional[float], max_steps: Optional[int]) -> None:
    """The agent's command-line flags, named as the user typed them (None: the model's entry)."""
    from llmnav_local.agent.config import INT_RANGES, MAX_TEMPERATURE
    from llmnav_local.llm.config import REASONING_MODES

    if reasoning is not None and reasoning not in REASONING_MODES:
        raise UserError(f"--reasoning must be one of {', '.join(REASONING_MODES)}, got {reasoning!r}")
    if temperature is not None and not (math.isfinite(temperature) and 0 <= temperature <= MAX_TEMPERATURE):
        raise UserError(f"--temperature must be a number in [0, {MAX_TEMPERATURE:g}], got {temperature:g}")
    lo, hi = INT_RANGES["max_steps"]
    if max_steps is not None and not lo <= max_steps <= hi:
        raise UserError(f"--max-steps must be a whole number in [{lo}, {hi}], got {max_steps}")


def check_instruction(text: str) -> None:
    """An instruction is some words of text: not empty, and no bytes that are not UTF-8."""
    if not text.strip():
        raise UserError("the instruction is empty; say what the robot should do, e.g. \"take me to the sofa\"")
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        raise UserError("the instruction holds bytes that are not UTF-8 text; type it again") from None


def slug(text: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in text).strip("_")


def drive_picture(out: Path):
    def on_drive(session, rec, drive):
        from llmnav_local.viz.plot import plot_run

        n = len(session.drives)
        png = plot_run(unique_path(out, f"{session.scene.name}_drive{n}", ".png"), session.scene, session.maps.get(rec.map_id),
                       astar=rec.plan.waypoints, shortened=rec.waypoints, trajectory=drive.trajectory,
                       start=rec.waypoints[0], goal=rec.plan.goal_used,
                       title=f"{session.scene.title}: drive {n} to {rec.goal_label} ({drive.reason})")
        session.drives[-1]["png"] = str(png)
        typer.secho(f"  picture: {png}", dim=True)

    return on_drive


def printer():
    def on_event(kind, data):
        if kind == "text":
            typer.secho(data, nl=False, fg=typer.colors.BRIGHT_BLACK)
        elif kind == "observation":
            typer.echo()
            typer.secho("  -> " + (data if len(data) < 300 else data[:300] + " ..."), fg=typer.colors.CYAN)
        elif kind == "error":
            typer.echo()
            typer.secho("  -> " + data, fg=typer.colors.RED)

    return on_event


def events(rec, agent, instruction: str, model_name: str):
    """The agent's events: printed, and (with a recorder) the session's maps, plans and step times
    recorded; streaming, the instruction's header goes out first."""
    from llmnav_local.agent.transcript import instruction_header

    if rec is None:
        return printer()
    header = instruction_header(instruction, scene=agent.session.scene.name, model=model_name, config=agent.config)
    return rec.events(agent.session, printer(), header if rec.sink is not None else None)


def add_agent_run(rec, res, agent, model_name: str, t_start: float = 0.0) -> None:
    """One instruction's header and steps into the recording (if there is one)."""
    from llmnav_local.agent.transcript import transcript_header

    if rec is not None:
        rec.add_agent_run(transcript_header(res, scene=agent.session.scene.name, model=model_name,
                                            config=agent.config), res.steps, t_start)


def save_bag(rec, beside: Path) -> None:
    bag = bags.save(rec, beside)
    if bag is not None:
        typer.secho(f"  ROS 2 bag: {bag}", dim=True)
