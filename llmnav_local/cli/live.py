"""`--live` on the commands that drive: a Foxglove WebSocket server for the run (viz.live), its
options, and the `live-layout` command that writes the Foxglove layout shipped for it."""
from __future__ import annotations

import math
from contextlib import contextmanager
from importlib import resources
from pathlib import Path
from typing import Annotated, Optional

import typer

from llmnav_local.errors import UserError

LiveOpt = Annotated[bool, typer.Option(
    "--live", help="Stream the run to Foxglove as it drives (a WebSocket server on 127.0.0.1:8765; "
                   "`llmnav-local live-layout` writes a layout for it).")]
LivePortOpt = Annotated[Optional[int], typer.Option(
    "--live-port", help="With --live: the port to listen on (default 8765; 0: any free one).")]
LiveHostOpt = Annotated[Optional[str], typer.Option(
    "--live-host", help="With --live: the address to listen on instead of 127.0.0.1 (0.0.0.0: every "
                        "interface, so other machines can watch).")]
RealTimeOpt = Annotated[bool, typer.Option(
    "--real-time", help="With --live: stream no faster than simulation time runs (default: as fast as "
                        "the simulator goes).")]
LiveWaitOpt = Annotated[bool, typer.Option(
    "--live-wait", help="With --live: start the run only once a viewer has subscribed (Ctrl-C to give up).")]
LAYOUT = "foxglove_layout.json"


def check_live(live: bool, host: Optional[str], port: Optional[int], real_time: bool = False,
               wait: bool = False, rate: Optional[float] = None) -> None:
    """The live options, before anything slow: each needs --live, a port is 0..65535, a rate > 0."""
    for given, name in ((host is not None, "--live-host"), (port is not None, "--live-port"),
                        (real_time, "--real-time"), (wait, "--live-wait"), (rate is not None, "--rate")):
        if given and not live:
            raise UserError(f"{name} needs --live (it sets how the run is streamed)")
    if port is not None and not 0 <= port <= 65535:
        raise UserError(f"--live-port must be a port number in [0, 65535], got {port}")
    if host is not None and not host.strip():
        raise UserError("--live-host is empty; give an address such as 127.0.0.1 or 0.0.0.0")
    if rate is not None and not (math.isfinite(rate) and 0 < rate <= 1000):
        raise UserError(f"--rate must be a number in (0, 1000], got {rate:g}")


@contextmanager
def live_stream(live: bool, host: Optional[str], port: Optional[int], real_time: bool = False,
                wait: bool = False, rate: float = 1.0, topics=None):
    """The run's stream (None without --live), started now and stopped however the run ends;
    `topics` (viz.live.LiveStream.advertise): what it offers (None: the run's topics)."""
    check_live(live, host, port, real_time, wait)
    if not live:
        yield None
        return
    from llmnav_local.viz.live import DEFAULT_HOST, DEFAULT_PORT, LiveStream

    stream = LiveStream(host or DEFAULT_HOST, DEFAULT_PORT if port is None else port, paced=real_time, rate=rate)
    try:
        stream.advertise(topics)
        typer.secho(f"live: connect Foxglove to {stream.url} (Open connection > Foxglove WebSocket; "
                    f"layout: llmnav-local live-layout)", fg=typer.colors.CYAN, err=True)
        if wait:
            typer.secho("  waiting for a viewer ...", dim=True, err=True)
            stream.wait_for_viewer()
        yield stream
    finally:
        stream.close()


def play(bag: Path, host: Optional[str], port: Optional[int], wait: bool, rate: Optional[float]) -> None:
    """`replay --live BAG`: the bag's own messages, at their own pace (times `rate`), to the viewers."""
    from llmnav_local.viz.bag import read_topics
    from llmnav_local.viz.live import live_support, play_bag

    check_live(True, host, port, wait=wait, rate=rate)
    topics = read_topics(bag) if live_support() else None  # without the SDK, the stream says what is missing
    with live_stream(True, host, port, real_time=True, wait=wait, rate=rate or 1.0, topics=topics) as stream:
        n = play_bag(stream, bag)
    typer.secho(f"  played {n} messages from {bag}", dim=True)


def layout_text() -> str:
    return resources.files("llmnav_local.viz").joinpath(LAYOUT).read_text(encoding="utf-8")


def live_layout(
    out: Annotated[Path, typer.Argument(help="Where to write the layout JSON.")] = Path("llmnav-local.layout.json"),
) -> None:
    """Write the Foxglove layout for `--live` and bags: the 3D view (map, costmap, plan, robot, labels),
    the agent's steps as a log, speed and distance-to-goal plots. Foxglove: Layouts > Import from file."""
    from llmnav_local.cli.outputs import check_new_file
    from llmnav_local.fileio import write_atomic

    check_new_file(out, "the layout file")
    write_atomic(out, layout_text())
    typer.echo(f"layout: {out}")
