"""The `llmnav-local` command. Thin typer commands; domain errors become a message and exit 1."""
from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path
from typing import Annotated, Optional

import typer

from llmnav_local.cli import bags
from llmnav_local.cli.cache import CacheDirOpt, NoCacheOpt, ThreadsOpt
from llmnav_local.cli.env import check_env
from llmnav_local.cli.asking import EXIT_UNSURE, ask_person, report
from llmnav_local.cli.errors import PASS_THROUGH, friendly, unexpected
from llmnav_local.cli.homes import plan_scaling
from llmnav_local.cli.lexicon import lexicon
from llmnav_local.cli.live import (LiveHostOpt, LiveOpt, LivePortOpt, LiveWaitOpt, RealTimeOpt, check_live, live_layout,
                                   live_stream)
from llmnav_local.cli.options import CoverageOpt, SceneOpt, apply_coverage
from llmnav_local.cli.outputs import check_new_file, check_out_dir, unique_path
from llmnav_local.errors import LlmnavError, UserError
from llmnav_local.fileio import disk_error, write_atomic
from llmnav_local.llm.config import EMBEDDED_MODEL

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="Offline LLM navigation agent for a simulated Husky robot (PyBullet, llama.cpp, CPU only).",
)

@app.callback()
@friendly
def _settings() -> None:
    """Every LLMNAV_* environment setting is checked before any command starts (cli.env)."""
    if "--help" not in sys.argv[1:]:
        check_env()


GuiOpt = Annotated[bool, typer.Option("--gui", help="Open the PyBullet window (needs a display).")]
OutOpt = Annotated[Path, typer.Option("--out", "-o", help="Folder for pictures and transcripts.")]


@app.command()
@friendly
def scenes() -> None:
    """List the scenes: name, interior size, object count, and where the file is."""
    from llmnav_local.robotics.scene import load_scene_file, scene_files

    typer.echo(f"{'scene':<14} {'size [m]':<11} {'objects':>7}  file")
    for name, path in scene_files().items():
        try:
            s = load_scene_file(path)
        except LlmnavError as exc:
            typer.secho(f"{name:<14} invalid: {exc}", fg=typer.colors.RED)
            continue
        typer.echo(f"{s.name:<14} {s.width:g} x {s.depth:g}{'':<3} {len(s.objects):>7}  {path}")
        typer.echo(f"{'':<14} objects: {', '.join(o.name for o in s.objects)}")


app.command()(lexicon)
app.command("live-layout")(friendly(live_layout))
app.command("plan-scaling")(plan_scaling)


@app.command()
@friendly
def navigate(
    to: Annotated[str, typer.Option("--to", help="An object name or alias (`fridge`, `couch`) or a point `X,Y` in metres.")],
    scene: SceneOpt = "living_room",
    start: Annotated[Optional[str], typer.Option(help="Start pose `X,Y[,YAW_DEG]`; default: the scene's robot_start.")] = None,
    gui: GuiOpt = False,
    out: OutOpt = Path("runs"),
    as_json: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
    planner: Annotated[str, typer.Option(help="robust: cost-aware A*, progress checks, replanning, recoveries; "
                                              "paper: the paper's pipeline unchanged.")] = "robust",
    live: LiveOpt = False,
    live_port: LivePortOpt = None,
    live_host: LiveHostOpt = None,
    real_time: RealTimeOpt = False,
    live_wait: LiveWaitOpt = False,
) -> None:
    """Conventional navigation, no model: grid map -> A* -> shorten -> PID drive. Writes a PNG."""
    from llmnav_local.robotics.goals import parse_target
    from llmnav_local.sim.navigate import Navigator
    from llmnav_local.viz.plot import plot_nav_result
    from llmnav_local.robotics.scene import load_scene

    check_live(live, live_host, live_port, real_time, live_wait)
    sc = load_scene(scene)
    target = parse_target(sc, to)
    start_pose = _start_pose(sc, start)
    check_out_dir(out)
    check_gui(gui)
    with live_stream(live, live_host, live_port, real_time, live_wait) as stream, \
            Navigator(sc, gui=gui, planner=planner) as nav:
        rec = bags.recorder(sc, nav.world, sample=False, stream=stream)  # the start pose comes with the plan
        if rec is not None:
            nav.on_plan = rec.nav_hook(nav.grid, target.label)
        res = nav.go(target, start=start_pose)
        png = plot_nav_result(unique_path(out, f"navigate_{sc.name}_{_slug(target.label)}", ".png"), sc, nav.grid, res)
    bag = bags.save(rec, png)
    summary = res.summary() | {"png": str(png)} | ({"bag": str(bag)} if bag else {})
    if as_json:
        typer.echo(json.dumps(summary, indent=2))
    else:
        ok = typer.style("SUCCESS" if res.success else "FAILED", fg=typer.colors.GREEN if res.success else typer.colors.RED)
        moved = f"  (goal moved {res.goal_moved['by_m']:.2f} m, see note)" if res.goal_moved else ""
        typer.echo(f"{sc.title}: to {res.target}  {ok}{moved}  [planner {res.planner}]")
        typer.echo(f"  trajectory length   {summary['trajectory_m']:.2f} m (planned {summary['planned_m']:.2f} m)")
        typer.echo(f"  final distance      {summary['final_dist_m']:.2f} m (success within 0.5 m)")
        typer.echo(f"  waypoints           {summary['waypoints']} -> {summary['waypoints_shortened']} "
                   f"({100 * summary['waypoint_reduction']:.0f}% fewer)")
        typer.echo(f"  time                {summary['sim_time_s']:.1f} s simulated, {summary['wall_s']:.2f} s wall")
        typer.echo(f"  collisions          {summary['collisions']}")
        for note in res.notes:
            typer.echo(f"  note: {note}")
        typer.echo(f"  picture             {png}")
        if bag:
            typer.echo(f"  ROS 2 bag           {bag}")
    if not res.success:
        raise typer.Exit(2)


def _start_pose(sc, start: Optional[str]):
    """`--start X,Y[,YAW_DEG]` as (x, y, yaw [rad]) in the room; None: the scene's own start."""
    from llmnav_local.robotics.goals import check_in_room

    if start is None:  # `--start ''` is an error, not the default
        return None
    try:
        vals = [float(v) for v in start.split(",")]
    except ValueError:
        raise UserError(f"--start must be X,Y or X,Y,YAW_DEG, got {start!r}") from None
    if len(vals) not in (2, 3):
        raise UserError(f"--start must be X,Y or X,Y,YAW_DEG, got {start!r}")
    if not all(math.isfinite(v) for v in vals):
        raise UserError(f"--start must be finite numbers (no nan or inf), got {start!r}")
    check_in_room(sc, vals[0], vals[1], what="start")
    return (vals[0], vals[1], math.radians(vals[2]) if len(vals) == 3 else 0.0)


QUIT_WORDS = {"quit", "exit", "bye", "q", "goodbye", "stop chat"}  # end `chat`; never taken as an instruction
ModelOpt = Annotated[str, typer.Option("--model", "-m", help="A models.toml name (see `llmnav-local models`) or a path to any .gguf file.")]


def _agent_setup(model: str, scene: str, gui: bool, out: Path, reasoning: Optional[str], temperature: Optional[float],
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
    session.on_drive = _drive_picture(out)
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


def _drive_picture(out: Path):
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


def _printer():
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


def _events(rec, agent, instruction: str, model_name: str):
    """The agent's events: printed, and (with a recorder) the session's maps, plans and step times
    recorded; streaming, the instruction's header goes out first."""
    from llmnav_local.agent.transcript import instruction_header

    if rec is None:
        return _printer()
    header = instruction_header(instruction, scene=agent.session.scene.name, model=model_name, config=agent.config)
    return rec.events(agent.session, _printer(), header if rec.sink is not None else None)


def _add_agent_run(rec, res, agent, model_name: str, t_start: float = 0.0) -> None:
    """One instruction's header and steps into the recording (if there is one)."""
    from llmnav_local.agent.transcript import transcript_header

    if rec is not None:
        rec.add_agent_run(transcript_header(res, scene=agent.session.scene.name, model=model_name,
                                            config=agent.config), res.steps, t_start)


def _save_bag(rec, beside: Path) -> None:
    bag = bags.save(rec, beside)
    if bag is not None:
        typer.secho(f"  ROS 2 bag: {bag}", dim=True)


@app.command()
@friendly
def run(
    instruction: Annotated[str, typer.Argument(help="What the robot should do, e.g. \"take me to the sofa\".")],
    scene: SceneOpt = "living_room",
    model: ModelOpt = EMBEDDED_MODEL,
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
    profile: Annotated[bool, typer.Option(
        "--profile", help="After the run, print per turn the tokens evaluated, reused, generated and forced, model "
                          "and tool seconds, and the model's raw rates (also written as profile_*.json).")] = False,
    live: LiveOpt = False,
    live_port: LivePortOpt = None,
    live_host: LiveHostOpt = None,
    real_time: RealTimeOpt = False,
    live_wait: LiveWaitOpt = False,
    best_guess: Annotated[bool, typer.Option(
        "--best-guess", help="When the calibrated set holds several goals, drive the likeliest and say it was "
                             "unsure (default: drive nowhere, print what it was unsure between, exit 3).")] = False,
    coverage: CoverageOpt = None,
) -> None:
    """Carry out one instruction with the LLM agent and exit: 0 arrived, 2 not arrived (or nothing
    here matches), 3 unsure between several goals (nothing driven; `chat` asks, --best-guess drives)."""
    from llmnav_local.agent.transcript import save_transcript
    from llmnav_local.cli.cache import print_profile, profile_dict

    _check_instruction(instruction)
    if transcript is not None:
        check_new_file(transcript, "--transcript")  # before the run, so a bad path loses no run
    check_live(live, live_host, live_port, real_time, live_wait)
    with live_stream(live, live_host, live_port, real_time, live_wait) as stream:  # a taken port: before the model
        agent, spec, world = _agent_setup(model, scene, gui, out, reasoning, temperature, max_steps, verbose,
                                          cache_dir, no_cache, threads)
        if not best_guess:
            agent.config.unsure = "stop"
        apply_coverage(agent, coverage)
        rec = bags.recorder(agent.session.scene, world, stream=stream)
        res, rates = _run_once(agent, world, rec, instruction, spec.name, out, profile)
    report(res)
    if profile:
        print_profile(res, rates)
        prof = unique_path(out, f"profile_{agent.session.scene.name}", ".json")
        write_atomic(prof, json.dumps(profile_dict(res, rates), indent=1))
        typer.secho(f"  profile: {prof}", dim=True)
    if transcript is None:  # a new name every run: a previous run's transcript is never overwritten
        transcript = unique_path(out, f"transcript_{agent.session.scene.name}_{_slug(instruction)[:40]}", ".jsonl")
    try:
        path = save_transcript(transcript, res, scene=agent.session.scene.name, model=spec.name, config=agent.config)
    except OSError as exc:
        transcript.unlink(missing_ok=True)  # never half a transcript
        raise disk_error(exc, transcript, kept=f"the run itself ended ({res.stop}, arrived: {res.arrived}); "
                                               "its transcript was not kept") or exc
    typer.secho(f"  transcript: {path}", dim=True)
    _add_agent_run(rec, res, agent, spec.name)
    _save_bag(rec, path)
    if res.stop == "unsure":
        raise typer.Exit(EXIT_UNSURE)
    if not res.arrived:  # every goal of the instruction reached, or exit 2
        raise typer.Exit(2)


@app.command()
@friendly
def chat(
    model: ModelOpt = EMBEDDED_MODEL,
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
    words ("the comfy one"), "neither", or a new instruction."""
    check_live(live, live_host, live_port, real_time, live_wait)
    with live_stream(live, live_host, live_port, real_time, live_wait) as stream:  # one server for the session
        _chat(model, scene, gui, out, reasoning, temperature, verbose, cache_dir, no_cache, threads, ask, stream,
              coverage)


def _chat(model, scene, gui, out, reasoning, temperature, verbose, cache_dir, no_cache, threads, ask, stream,
          coverage=None) -> None:
    agent, spec, world = _agent_setup(model, scene, gui, out, reasoning, temperature, None, verbose,
                                      cache_dir, no_cache, threads)
    apply_coverage(agent, coverage)
    sc = agent.session.scene
    if ask if ask is not None else sys.stdin.isatty():
        agent.ask = ask_person
    rec = bags.recorder(sc, world, stream=stream)
    instructions = 0
    typer.secho(f"{spec.name} in the {sc.title.lower()}. Objects: {', '.join(o.name for o in sc.objects)}", bold=True)
    typer.secho("Type an instruction (\"take me to the sofa\"), /pose, or quit (also exit, bye).", dim=True)
    try:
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
                _check_instruction(line)
            except UserError as exc:
                typer.secho(f"error: {exc}", fg=typer.colors.RED, err=True)
                continue
            if line == "/pose":
                typer.echo(json.dumps(world.get_husky_position().as_dict()))
                continue
            t_start = rec.now() if rec is not None else 0.0
            try:
                res = agent.run(line, on_event=_events(rec, agent, line, spec.name))
            except UserError as exc:  # e.g. a line too long for the context: say so, take the next one
                typer.secho(f"error: {exc}", fg=typer.colors.RED, err=True)
                continue
            report(res, "asked" if agent.ask is not None else "chat")
            _add_agent_run(rec, res, agent, spec.name, t_start)
            instructions += 1
    finally:
        world.close()
    if instructions:  # the whole conversation, one bag
        _save_bag(rec, unique_path(out, f"chat_{sc.name}", ""))


@app.command()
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
                    live_host=live_host, real_time=real_time, live_wait=live_wait)


@app.command()
@friendly
def replay(
    transcript: Annotated[Path, typer.Argument(help="A transcript JSONL written by `run`, or a ROS 2 bag (its "
                                                     "folder or .mcap) of `run`, `chat`, `demo` or `replay`.")],
    gui: GuiOpt = False,
    out: OutOpt = Path("runs/replay"),
    live: Annotated[bool, typer.Option("--live", help="Stream to Foxglove (see `run --help`); a bag is played back "
                                                      "as recorded, at its own pace, not run again.")] = False,
    live_port: LivePortOpt = None,
    live_host: LiveHostOpt = None,
    real_time: RealTimeOpt = False,
    live_wait: LiveWaitOpt = False,
    rate: Annotated[Optional[float], typer.Option(help="With --live and a bag: play it this many times faster "
                                                       "than recorded (default 1).")] = None,
) -> None:
    """Re-run a saved transcript or bag in the simulator without any model (offline reproduction); writes a bag too."""
    from llmnav_local.agent.config import AgentConfig
    from llmnav_local.agent.loop import Agent
    from llmnav_local.agent.session import Session
    from llmnav_local.agent.transcript import load_transcript, replay_models
    from llmnav_local.robotics.scene import load_scene_name
    from llmnav_local.sim.world import World
    from llmnav_local.viz.bag import bag_file

    check_gui(gui)
    check_live(live, live_host, live_port, real_time, live_wait, rate)
    if live and bag_file(transcript) is not None:  # a recorded run, played back through the live path
        from llmnav_local.cli.live import play

        if real_time or gui:
            raise UserError("replay --live of a bag plays it back at its own pace (--rate): "
                            "--real-time and --gui are for a run in the simulator")
        return play(bag_file(transcript), live_host, live_port, live_wait, rate)
    if rate is not None:
        raise UserError("--rate is for replay --live of a bag; a transcript is run again in the simulator")
    if bag_file(transcript) is None and transcript.is_file():  # a transcript (a bag holds no result line)
        _, _, result = load_transcript(transcript)
        if (result or {}).get("stop") == "absent":  # the run refused: nothing was driven, nothing to replay
            typer.secho(f"absent: {result.get('result', '')} (the original run drove nowhere)",
                        fg=typer.colors.YELLOW, bold=True)
            raise typer.Exit(2)
    runs = replay_models(transcript)  # every header is checked there
    scenes = {h["scene"] for _, h in runs}
    if len(scenes) > 1:
        raise UserError(f"{transcript}: its instructions are in several scenes ({', '.join(sorted(scenes))})")
    sc = load_scene_name(runs[0][1]["scene"])  # a name from a file: never read as a path
    check_out_dir(out / "maps", "--out")
    with live_stream(live, live_host, live_port, real_time, live_wait) as stream, World(sc, gui=gui) as world:
        session = Session(sc, world, out_dir=unique_path(out / "maps", f"replay_{sc.name}", ""))
        session.on_drive = _drive_picture(out)
        rec = bags.recorder(sc, world, stream=stream)
        for model, h in runs:  # a chat's instructions one after the other, in one world
            cfg = AgentConfig(**{**h.get("config", {}), "grammar": False, "reasoning": "off"})
            cfg.max_steps = len(model.outputs)
            typer.secho(f"[replay {h.get('model')}] {h['instruction']}", bold=True)
            t_start = rec.now() if rec is not None else 0.0
            agent = Agent(model, session, cfg)
            res = agent.run(h["instruction"], on_event=_events(rec, agent, h["instruction"], h.get("model", "?")))
            report(res)
            _add_agent_run(rec, res, agent, h.get("model", "?"), t_start)
    _save_bag(rec, unique_path(out, f"replay_{sc.name}", ""))


def _run_once(agent, world, rec, instruction: str, model_name: str, out: Path, profile: bool):
    """`run`'s one instruction in its world (closed after): (result, the model's raw rates or None)."""
    try:
        # measured first: it empties the context, which the run then fills (from the cache if warm)
        rates = agent.model.measure_rates() if profile and hasattr(agent.model, "measure_rates") else None
        shown = instruction if len(instruction) <= 300 else f"{instruction[:300]} ... ({len(instruction):,} characters)"
        typer.secho(f"[{agent.session.scene.title}] {shown}", bold=True)
        try:
            res = agent.run(instruction, on_event=_events(rec, agent, instruction, model_name))
        except OSError as exc:  # a map or a picture the disk would not take
            raise disk_error(exc, exc.filename or out, kept="the run stopped there; no transcript was written") or exc
    finally:
        world.close()
    return res, rates


def _check_instruction(text: str) -> None:
    """An instruction is some words of text: not empty, and no bytes that are not UTF-8."""
    if not text.strip():
        raise UserError("the instruction is empty; say what the robot should do, e.g. \"take me to the sofa\"")
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        raise UserError("the instruction holds bytes that are not UTF-8 text; type it again") from None


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in text).strip("_")


def _register_commands() -> None:
    from llmnav_local.cli import bench, cache, models

    models.register(app)
    bench.register(app)
    cache.register(app)


_register_commands()


def main() -> None:
    try:
        app()
    except BrokenPipeError:  # `llmnav-local scenes | head`
        sys.exit(0)
    except Exception as exc:  # noqa: BLE001 - the last resort outside a command: one line, exit 1
        try:
            unexpected(exc)
        except PASS_THROUGH as done:
            sys.exit(getattr(done, "exit_code", 1))


if __name__ == "__main__":
    main()
