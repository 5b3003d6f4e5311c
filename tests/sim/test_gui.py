"""The --gui window's additions (sim.gui), on a DIRECT client: the same calls a GUI world makes
(they draw nothing there, and must not fail), and the trail's spacing."""
import pybullet as pb

from llmnav_local.robotics.scene import load_scene
from llmnav_local.sim.gui import TRAIL_MIN_M, Trail, decorate


def test_the_window_calls_run_and_the_trail_skips_tiny_moves():
    c = pb.connect(pb.DIRECT)
    try:
        decorate(c, load_scene("kitchen"))
        t = Trail(c)
        t.add(0.0, 0.0)
        t.add(TRAIL_MIN_M / 2, 0.0)  # too short for a segment: the trail stays where it was
        assert t.last == (0.0, 0.0)
        t.add(2 * TRAIL_MIN_M, 0.0)
        assert t.last == (2 * TRAIL_MIN_M, 0.0)
    finally:
        pb.disconnect(c)
