"""`llmnav-local run` (one instruction, then exit) and `demo` (the embedded model to the fridge)."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Optional

import typer

from llmnav_local.cli import bags
from llmnav_local.cli.agents import (GuiOpt, ModelOpt, OutOpt, add_agent_run, agent_setup, check_instruction,
                                     choose_model, events, save_bag, slug)
from llmnav_local.cli.asking import EXIT_UNSURE, report
from llmnav_local.cli.cache import CacheDirOpt, NoCacheOpt, ThreadsOpt
from llmnav_local.cli.errors import friendly
from llmnav_local.cli.live import LiveHostOpt, LiveOpt, LivePortOpt, LiveWaitOpt, RealTimeOpt, check_live, live_stream
from llmnav_local.cli.options import CoverageOpt, SceneOpt, apply_coverage
from llmnav_local.cli.outputs import check_new_file, unique_path
from llmnav_local.fileio import disk_error, write_atomic
from llmnav_local.llm.config import EMBEDDED_MODEL

ProfileOpt = Annotated[bool, typer.Option(
    "--profile", help="After the run, print per turn the tokens evaluated, reused, generated and forced, model "
                      "and tool seconds, and the model's raw rates (also written as profile_*.json).")]
BestGuessOpt = Annotated[bool, typer.Option(
    "--best-guess", help="When the calibrated set holds several goals, drive the likeliest and say it was "
                         "unsure (default: drive nowhere, print what it was unsure between, exit 3).")]


@friendly
def run(
    instruction: Annotated[str, typer.Argument(help="What the robot should do, e.g. \"take me to the sofa\".")],
    scene: SceneOpt = "living_room",
    model: ModelOpt = None,
    gui: GuiOpt = False,
    out: OutOpt = Path("runs"),
    reasoning: Annotated[Optional[str], typer.Option(help="off | free | goal (default: the model's entry).")] = None,
    temperature: Annotated[Optional[float], typer.Option(help="Sampling temperature (default: the model's entry).")] = None,
    max_steps: Annotated[Optional[int], typer.Option(help="Step limit.")] = None,
    transcript: Annotated[Optional[Path], typer.Option(help="Write the run as JSONL here (default: OUT/transcript_*.jsonl).")] = None,
    verbose: Annotated[bool, typer.Option(help="Show llama.cpp's log and the KV cache's notes.")] = False,
    cache_dir: CacheDirOpt = None,
    no_cache: NoCacheOpt = False,
    threads: ThreadsOpt = None,
    profile: ProfileOpt = False,
    live: LiveOpt = False,
    live_port: LivePortOpt = None,
    live_host: LiveHostOpt = None,
    real_time: RealTimeOpt = False,
    live_wait: LiveWaitOpt = False,
    best_guess: BestGuessOpt = False,
    coverage: CoverageOpt = None,
) -> None:
    """Carry out one instruction with the LLM agent and exit: 0 arrived, 2 not arrived (or nothing
    here matches), 3 unsure between several goals (nothing driven; `chat` asks, --best-guess drives)."""
    check_instruction(instruction)
    if transcript is not None:
        check_new_file(transcript, "--transcript")  # before the run, so a bad path loses no run
    check_live(live, live_host, live_port, real_time, live_wait)
    model = choose_model(model, "run")
    with live_stream(live, live_host, live_port, real_time, live_wait) as stream:  # a taken port: before the model
        agent, spec, world = agent_setup(model, scene, gui, out, reasoning, temperature, max_steps, verbose,
                                         cache_dir, no_cache, threads)
        if not best_guess:
            agent.config.unsure = "stop"
        apply_coverage(agent, coverage)
        rec = bags.recorder(agent.session.scene, world, stream=stream)
        res, rates = run_once(agent, world, rec, instruction, spec.name, out, profile)
    report(res)
    if profile:
        _write_profile(res, rates, agent, out)
    path = _save_transcript(res, agent, spec.name, instruction, transcript, out)
    add_agent_run(rec, res, agent, spec.name)
    save_bag(rec, path)
    if res.stop == "unsure":
        raise typer.Exit(EXIT_UNSURE)
    if not res.arrived:  # every goal of the instruction reached, or exit 2
        raise typer.Exit(2)


def _write_profile(res, rates, agent, out: Path) -> None:
    from llmnav_local.cli.cache import print_profile, profile_dict

    print_profile(res, rates)
    prof = unique_path(out, f"profile_{agent.session.scene.name}", ".json")
    write_atomic(prof, json.dumps(profile_dict(res, rates), indent=1))
    typer.secho(f"  profile: {prof}", dim=True)


def _save_transcript(res, agent, model_name: str, instruction: str, transcript: Optional[Path], out: Path) -> Path:
    from llmnav_local.agent.transcript import save_transcript

    if transcript is None:  # a new name every run: a previous run's transcript is never overwritten
        transcript = unique_path(out, f"transcript_{agent.session.scene.name}_{slug(instruction)[:40]}", ".jsonl")
    try:
        path = save_transcript(transcript, res, scene=agent.session.scene.name, model=model_name, config=agent.config)
    except OSError as exc:
        transcript.unlink(missing_ok=True)  # never half a transcript
        raise disk_error(exc, transcript, kept=f"the run itself ended ({res.stop}, arrived: {res.arrived}); "
                                               "its transcript was not kept") or exc
    typer.secho(f"  transcript: {path}", dim=True)
    return path


def run_once(agent, world, rec, instruction: str, model_name: str, out: Path, profile: bool):
    """`run`'s one instruction in its world (closed after): (result, the model's raw rates or None)."""
    try:
        # measured first: it empties the context, which the run then fills (from the cache if warm)
        rates = agent.model.measure_rates() if profile and hasattr(agent.model, "measure_rates") else None
        shown = instruction if len(instruction) <= 300 else f"{instruction[:300]} ... ({len(instruction):,} characters)"
        typer.secho(f"[{agent.session.scene.title}] {shown}", bold=True)
        try:
            res = agent.run(instruction, on_event=events(rec, agent, instruction, model_name))
        except OSError as exc:  # a map or a picture the disk would not take
            raise disk_error(exc, exc.filename or out, kept="the run stopped there; no transcript was written") or exc
    finally:
        world.close()
    return res, rates


@friendly
def demo(
    gui: GuiOpt = False,
    out: OutOpt = Path("runs/demo"),
    profile: Annotated[bool, typer.Option("--profile", help="Print the per-turn profile (see `run --help`).")] = False,
    live: LiveOpt = False,
    live_port: LivePortOpt = None,
    live_host: LiveHostOpt = None,
    real_time: RealTimeOpt = False,
    live_wait: LiveWaitOpt = False,
) -> None:
    """One-command demo: the embedded SmolLM2-135M agent takes you to the fridge, fully offline.

    The first run evaluates the system prompt and saves its KV state (`llmnav-local cache`);
    later runs load it and start warm."""
    typer.secho("llmnav-local demo: SmolLM2-135M (embedded) drives the Husky in the kitchen.", bold=True)
    run.__wrapped__("I'm thirsty, take me to the fridge", scene="kitchen", model=EMBEDDED_MODEL, gui=gui, out=out,
                    reasoning=None, temperature=None, max_steps=None, transcript=None, verbose=False,
                    cache_dir=None, no_cache=False, profile=profile, threads=None, live=live, live_port=live_port,
                    live_host=live_host, real_time=real_time, live_wait=live_wait, best_guess=False, coverage=None)
