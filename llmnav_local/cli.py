"""The `llmnav-local` command. Thin typer commands; domain errors become a message and exit 1."""
from __future__ import annotations

import functools
import json
import math
import sys
from pathlib import Path
from typing import Annotated, Optional

import typer

from .errors import LlmnavError

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="Offline LLM navigation agent for a simulated Husky robot (PyBullet, llama.cpp, CPU only).",
)

SceneOpt = Annotated[str, typer.Option("--scene", "-s", help="Scene name (see `llmnav-local scenes`) or a .toml path.")]
GuiOpt = Annotated[bool, typer.Option("--gui", help="Open the PyBullet window (needs a display).")]
OutOpt = Annotated[Path, typer.Option("--out", "-o", help="Folder for pictures and transcripts.")]


def friendly(fn):
    """Turn our own errors into `error: message` and exit code 1, never a traceback."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except LlmnavError as exc:
            typer.secho(f"error: {exc}", fg=typer.colors.RED, err=True)
            raise typer.Exit(1) from None
        except KeyboardInterrupt:
            typer.secho("interrupted", err=True)
            raise typer.Exit(130) from None

    return wrapper


@app.command()
@friendly
def scenes() -> None:
    """List the scenes: name, interior size, object count, and where the file is."""
    from .scene import load_scene_file, scene_files

    typer.echo(f"{'scene':<14} {'size [m]':<11} {'objects':>7}  file")
    for name, path in scene_files().items():
        try:
            s = load_scene_file(path)
        except LlmnavError as exc:
            typer.secho(f"{name:<14} invalid: {exc}", fg=typer.colors.RED)
            continue
        typer.echo(f"{s.name:<14} {s.width:g} x {s.depth:g}{'':<3} {len(s.objects):>7}  {path}")
        typer.echo(f"{'':<14} objects: {', '.join(o.name for o in s.objects)}")


@app.command()
@friendly
def navigate(
    to: Annotated[str, typer.Option("--to", help="An object name or alias (`fridge`, `couch`) or a point `X,Y` in metres.")],
    scene: SceneOpt = "living_room",
    start: Annotated[Optional[str], typer.Option(help="Start pose `X,Y[,YAW_DEG]`; default: the scene's robot_start.")] = None,
    gui: GuiOpt = False,
    out: OutOpt = Path("runs"),
    as_json: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
) -> None:
    """Conventional navigation, no model: grid map -> A* -> shorten -> PID drive. Writes a PNG."""
    from .errors import UserError
    from .navigate import Navigator, check_in_room, parse_target
    from .plot import plot_nav_result
    from .scene import load_scene

    sc = load_scene(scene)
    target = parse_target(sc, to)
    start_pose = None
    if start:
        try:
            vals = [float(v) for v in start.split(",")]
        except ValueError:
            raise UserError(f"--start must be X,Y or X,Y,YAW_DEG, got {start!r}") from None
        if len(vals) not in (2, 3):
            raise UserError(f"--start must be X,Y or X,Y,YAW_DEG, got {start!r}")
        check_in_room(sc, vals[0], vals[1])
        start_pose = (vals[0], vals[1], math.radians(vals[2]) if len(vals) == 3 else 0.0)
    with Navigator(sc, gui=gui) as nav:
        res = nav.go(target, start=start_pose)
        png = plot_nav_result(out / f"navigate_{sc.name}_{_slug(target.label)}.png", sc, nav.grid, res)
    summary = res.summary() | {"png": str(png)}
    if as_json:
        typer.echo(json.dumps(summary, indent=2))
    else:
        ok = typer.style("SUCCESS" if res.success else "FAILED", fg=typer.colors.GREEN if res.success else typer.colors.RED)
        typer.echo(f"{sc.title}: to {res.target}  {ok}")
        typer.echo(f"  trajectory length   {summary['trajectory_m']:.2f} m (planned {summary['planned_m']:.2f} m)")
        typer.echo(f"  final distance      {summary['final_dist_m']:.2f} m (success within 0.5 m)")
        typer.echo(f"  waypoints           {summary['waypoints']} -> {summary['waypoints_shortened']} "
                   f"({100 * summary['waypoint_reduction']:.0f}% fewer)")
        typer.echo(f"  time                {summary['sim_time_s']:.1f} s simulated, {summary['wall_s']:.2f} s wall")
        typer.echo(f"  collisions          {summary['collisions']}")
        for note in res.notes:
            typer.echo(f"  note: {note}")
        typer.echo(f"  picture             {png}")
    if not res.success:
        raise typer.Exit(2)


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in text).strip("_")


def main() -> None:
    try:
        app()
    except BrokenPipeError:  # `llmnav-local scenes | head`
        sys.exit(0)


if __name__ == "__main__":
    main()
