"""The ROS 2 bag each command writes beside its transcript or picture (viz.bag); without the `ros`
extra installed a command says so once and writes none."""
from __future__ import annotations

from pathlib import Path

import typer


def recorder(scene, world, sample: bool = True, stream=None):
    """A recorder on `world` from now (with `sample`, the robot's pose now is its first /odom), or
    None without mcap; with a `stream` (viz.live.LiveStream, or None) it streams as it records."""
    from llmnav_local.viz.bag import INSTALL_HINT, bag_support
    from llmnav_local.viz.recorder import RunRecorder

    if not bag_support():
        typer.secho(f"  (no ROS 2 bag: {INSTALL_HINT} adds it)", dim=True, err=True)
        return None
    rec = RunRecorder(scene, world)
    if stream is not None:
        rec.stream_to(stream)
    if sample:
        rec.sample_pose()
    return rec


def bag_folder(beside: Path) -> Path:
    """The bag folder named after a transcript or picture (`x.jsonl` -> `x/`), never an existing one."""
    folder, n = beside.with_suffix(""), 1
    while folder.exists() or folder.is_symlink():
        n += 1
        folder = beside.with_name(f"{beside.stem}_{n}")
    return folder


def save(rec, beside: Path) -> Path | None:
    """Write the bag next to `beside`; returns its folder. A disk error is a warning (the run is kept)."""
    if rec is None:
        return None
    from llmnav_local.viz.bag import write_bag

    rec.detach()
    try:
        folder = write_bag(rec, bag_folder(beside))
    except OSError as exc:
        typer.secho(f"  warning: the ROS 2 bag was not written: {exc.strerror or exc}", fg=typer.colors.YELLOW,
                    err=True)
        return None
    return folder
