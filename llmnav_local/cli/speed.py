"""`llmnav-local bench speed ...`: speed measurements that print numbers (never asserted; ratios
within one run, as a shared machine is noisy)."""
from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Annotated, Optional

import typer

from llmnav_local.cli.errors import friendly
from llmnav_local.cli.outputs import check_out_dir
from llmnav_local.errors import UserError
from llmnav_local.llm.config import EMBEDDED_MODEL

speed_app = typer.Typer(help="Speed measurements: the model (warm, room, grammar, latency, decoder), the "
                             "simulator (sim) and planning (core). Numbers printed, never asserted.",
                        no_args_is_help=True, add_completion=False)

ModelOpt = Annotated[str, typer.Option("--model", "-m", help="A models.toml name or a .gguf path.")]


def _at_least(value: int, low: int, name: str) -> None:
    if value < low:
        raise UserError(f"{name} must be a whole number >= {low}, got {value}")


@speed_app.command("warm")
@friendly
def warm(
    model: ModelOpt = EMBEDDED_MODEL,
    runs: Annotated[int, typer.Option(help="Processes; the first is cold (an empty KV cache folder).")] = 2,
    instruction: Annotated[str, typer.Option(help="The task of every process.")] = "I'm thirsty, take me to the fridge",
    scene: Annotated[str, typer.Option("--scene", "-s", help="Scene name.")] = "kitchen",
    max_steps: Annotated[Optional[int], typer.Option(help="Step limit of each run (default: the model's).")] = None,
) -> None:
    """The same task (`run --profile`) in fresh processes over one new KV cache folder: each
    process's per-turn profile, then the first turn's model seconds cold vs warm and their ratio."""
    from llmnav_local.bench.speed import warm as measure

    _at_least(runs, 2, "--runs")
    with tempfile.TemporaryDirectory(prefix="llmnav-speed-") as work:  # the runs' KV cache, maps, pictures
        measure(model, runs, instruction, scene, Path(work), max_steps, echo=typer.echo)


@speed_app.command("room")
@friendly
def room(
    model: ModelOpt = EMBEDDED_MODEL,
    instruction: Annotated[str, typer.Option(help="The task of every process.")] = "Take me to the desk",
) -> None:
    """A room the KV cache has never seen: the first turn's model seconds in the shipped bedroom
    (empty cache), in a new room (only its room section evaluated), in that room again."""
    from llmnav_local.bench.speed import new_room

    with tempfile.TemporaryDirectory(prefix="llmnav-speed-") as work:  # the room file, the KV cache, the runs
        new_room(model, instruction, Path(work), echo=typer.echo)


@speed_app.command("grammar")
@friendly
def grammar(
    model: ModelOpt = EMBEDDED_MODEL,
    repeats: Annotated[int, typer.Option(help="Rounds over the cases; the best of them is printed.")] = 3,
    tokens: Annotated[int, typer.Option(help="Tokens generated per case.")] = 60,
) -> None:
    """Generated tokens/s with and without a grammar on every token, greedy and sampled, our
    decoder and llama.cpp's grammar sampler, from the same evaluated prompt; ratio to unconstrained."""
    from llmnav_local.bench.speed import grammar as measure

    _at_least(repeats, 1, "--repeats")
    _at_least(tokens, 1, "--tokens")
    measure(model, repeats, tokens, echo=typer.echo)


@speed_app.command("latency")
@friendly
def latency(model: ModelOpt = EMBEDDED_MODEL) -> None:
    """One instruction run twice in the kitchen, turn by turn (tokens evaluated, reused, out, seconds):
    cold first turn vs warm turns; then the system prompt evaluated vs reused from the KV cache."""
    from llmnav_local.bench.speed_agent import latency as measure

    measure(*_loaded(model), echo=typer.echo)


@speed_app.command("decoder")
@friendly
def decoder(model: ModelOpt = EMBEDDED_MODEL) -> None:
    """Three kitchen tasks with our decoder (forced text skipped) and with llama.cpp's grammar
    sampler on every token, alternating, warm cache: seconds of each and the decoder's gain."""
    from llmnav_local.bench.speed_agent import decoder as measure

    measure(*_loaded(model), echo=typer.echo)


def _loaded(model: str):
    from llmnav_local.llm.config import resolve_model
    from llmnav_local.llm.load import load_model

    spec = resolve_model(model)
    spec.require_path()
    return spec, load_model(spec)


@speed_app.command("sim")
@friendly
def sim(
    modes: Annotated[str, typer.Option(help="';'-separated LLMNAV_SIM values; the first is the baseline.")] = "faithful;fast",
    scenes: Annotated[str, typer.Option(help="`all` or a comma list of scene names.")] = "kitchen",
    trials: Annotated[int, typer.Option(help="The bench's first N conventional trials per scene.")] = 60,
    planners: Annotated[str, typer.Option(help="Comma list: paper, robust.")] = "paper",
    repeats: Annotated[int, typer.Option(help="Speed repeats (behaviour is compared on the first).")] = 1,
    out: Annotated[Optional[Path], typer.Option("--out", "-o", help="Keep the records here (default: a "
                                                "temporary folder, removed after).")] = None,
) -> None:
    """Simulator speed and behaviour, faithful vs fast: every LLMNAV_SIM mode runs the same seeded
    conventional trials in its own process; physics steps, CPU us per step, simulated seconds per
    CPU second and the ratio to the first mode; then SR, TL, collisions, flipped outcomes and the
    distance between trajectories against the first mode."""
    from llmnav_local.bench.runner import resolve_scenes
    from llmnav_local.bench.speed_sim import sim_speed
    from llmnav_local.robotics.planners import check_planner
    from llmnav_local.sim.settings import parse_sim

    mode_list = [m.strip() for m in modes.split(";") if m.strip()]
    if not mode_list:
        raise UserError("--modes must name at least one LLMNAV_SIM value, e.g. faithful;fast")
    for m in mode_list:
        parse_sim(m)  # a bad mode fails now, not in a child process
    scenes = ",".join(resolve_scenes(scenes))
    planner_list = [p.strip() for p in planners.split(",") if p.strip()]
    for p in planner_list:
        check_planner(p)
    _at_least(trials, 1, "--trials")
    _at_least(repeats, 1, "--repeats")
    if out is not None:
        check_out_dir(out, "--out")
        sim_speed(mode_list, scenes, trials, planner_list, repeats, out, echo=typer.echo)
        return
    with tempfile.TemporaryDirectory(prefix="bench-sim-") as tmp:
        sim_speed(mode_list, scenes, trials, planner_list, repeats, Path(tmp), echo=typer.echo)


@speed_app.command("core")
@friendly
def core(
    plans: Annotated[int, typer.Option(help="Random reachable start/goal pairs on the living-room grid.")] = 200,
    scenes: Annotated[str, typer.Option(help="Comma list of scenes to navigate to every object of; "
                                             "`none`: the planning numbers only.")] = "living_room,kitchen,bedroom",
) -> None:
    """Planning without a model: A* and plan times, waypoint reduction on the living-room grid;
    then the conventional navigate's SR, TL and collisions to every object of each scene."""
    from llmnav_local.bench.runner import resolve_scenes
    from llmnav_local.bench.speed_core import core as measure

    _at_least(plans, 1, "--plans")
    names = () if scenes.strip() == "none" else tuple(resolve_scenes(scenes))
    measure(plans, names, echo=typer.echo)
