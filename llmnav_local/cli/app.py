"""The `llmnav-local` command. Thin typer commands; domain errors become a message and exit 1."""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Annotated, Optional

import typer

from llmnav_local.cli import bags
from llmnav_local.cli.agents import GuiOpt, OutOpt, check_gui, slug
from llmnav_local.cli.chat import chat
from llmnav_local.cli.env import check_env
from llmnav_local.cli.errors import PASS_THROUGH, friendly, unexpected
from llmnav_local.cli.homes import plan_scaling
from llmnav_local.cli.lexicon import lexicon
from llmnav_local.cli.live import (LiveHostOpt, LiveOpt, LivePortOpt, LiveWaitOpt, RealTimeOpt, check_live, live_layout,
                                   live_stream)
from llmnav_local.cli.options import SceneOpt
from llmnav_local.cli.outputs import check_out_dir, unique_path
from llmnav_local.cli.replay import replay
from llmnav_local.cli.run import demo, run
from llmnav_local.errors import LlmnavError, UserError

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
        if s.rooms:  # a home: its rooms and how much each holds; `scenes` is a listing, not the whole house
            counts = {r.name: sum(o.room == r.name for o in s.objects) for r in s.rooms}
            typer.echo(f"{'':<14} rooms: {', '.join(f'{n} ({k})' for n, k in counts.items())}")
        else:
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
        png = plot_nav_result(unique_path(out, f"navigate_{sc.name}_{slug(target.label)}", ".png"), sc, nav.grid, res)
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


def _register_commands() -> None:
    from llmnav_local.cli import bench, cache, models

    for command in (run, chat, demo, replay):
        app.command()(command)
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
