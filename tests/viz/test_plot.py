"""The drive pictures: a PNG is written, and its figure is freed when the picture is done (a
matplotlib figure is a web of reference cycles, so without an explicit collection every picture of
a long `chat` stayed in memory until Python's cyclic collector next ran a full pass)."""
import gc

import pytest
from matplotlib.figure import Figure

from llmnav_local.robotics.grid import build_occupancy
from llmnav_local.robotics.scene import load_scene
from llmnav_local.viz.plot import plot_run


def live_figures() -> int:
    # gc.get_objects() lists garbage that no collection has freed yet, so a closed figure still
    # waiting for the collector counts
    return sum(isinstance(o, Figure) for o in gc.get_objects())


@pytest.fixture
def no_automatic_collection():
    gc.collect()
    gc.disable()
    try:
        yield
    finally:
        gc.enable()


def test_a_drive_picture_is_written_and_its_figure_freed(tmp_path, no_automatic_collection):
    scene = load_scene("kitchen")
    grid = build_occupancy(scene)
    before = live_figures()
    paths = []
    for i in range(3):
        trajectory = [(-1.0 + 0.1 * k, -1.0 + 0.05 * k * i) for k in range(20)]
        paths.append(plot_run(tmp_path / f"run{i}.png", scene, grid, astar=trajectory, shortened=trajectory[::5],
                              trajectory=trajectory, start=(-1.0, -1.0, 0.0), goal=trajectory[-1],
                              title=f"picture {i}"))
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert live_figures() == before
