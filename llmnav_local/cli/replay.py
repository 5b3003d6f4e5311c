"""`llmnav-local replay`: a saved transcript or bag again in the simulator, without any model."""
from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from llmnav_local.cli import bags
from llmnav_local.cli.agents import GuiOpt, OutOpt, add_agent_run, check_gui, drive_picture, events, save_bag
from llmnav_local.cli.asking import report
from llmnav_local.cli.errors import friendly
from llmnav_local.cli.live import LiveHostOpt, LivePortOpt, LiveWaitOpt, RealTimeOpt, check_live, live_stream
from llmnav_local.cli.outputs import check_out_dir, unique_path
from llmnav_local.errors import UserError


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
        rec = _replay_runs(runs, sc, world, out, stream)
    save_bag(rec, unique_path(out, f"replay_{sc.name}", ""))


def _replay_runs(runs, sc, world, out: Path, stream):
    """Each recorded instruction again, one after the other in one world; return the recorder."""
    from llmnav_local.agent.config import AgentConfig
    from llmnav_local.agent.loop import Agent
    from llmnav_local.agent.session import Session

    session = Session(sc, world, out_dir=unique_path(out / "maps", f"replay_{sc.name}", ""))
    session.on_drive = drive_picture(out)
    rec = bags.recorder(sc, world, stream=stream)
    for model, h in runs:  # a chat's instructions one after the other, in one world
        cfg = AgentConfig(**{**h.get("config", {}), "grammar": False, "reasoning": "off"})
        cfg.max_steps = len(model.outputs)
        typer.secho(f"[replay {h.get('model')}] {h['instruction']}", bold=True)
        t_start = rec.now() if rec is not None else 0.0
        agent = Agent(model, session, cfg)
        res = agent.run(h["instruction"], on_event=events(rec, agent, h["instruction"], h.get("model", "?")))
        report(res)
        add_agent_run(rec, res, agent, h.get("model", "?"), t_start)
    return rec
