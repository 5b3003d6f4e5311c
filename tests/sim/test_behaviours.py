"""A new behaviour is one class registered by name (sim.drives.behaviours): the robust drive
builds it for every drive and runs it when its own behaviours have failed."""
import pytest

from llmnav_local.robotics.costgrid import CostGrid
from llmnav_local.robotics.grid import build_occupancy
from llmnav_local.robotics.scene import parse_scene
from llmnav_local.robotics.state import Pose
from llmnav_local.sim.drives import behaviours
from llmnav_local.sim.drives.behaviours import Behaviour, register_behaviour, replay
from llmnav_local.sim.drives.robust import RobustDrive
from llmnav_local.sim.settings import BRAKE_STEPS, CONTROL_HZ, TICKS_PER_CONTROL


class PinnedWorld:
    """A robot that never moves and touches something new on every other tick."""

    def __init__(self):
        self.sim_time, self.collisions, self.ticks = 0.0, 0, 0
        self.obstacles = {7: "wall", 8: "box"}
        self._touching = frozenset()

    def get_husky_position(self):
        return Pose(0.0, 0.0, 0.0, (0.0, 0.0, 0.0, 1.0))

    def speed(self):
        return 0.0

    def set_wheels(self, left, right):
        pass

    def step(self, n=1):
        self.sim_time += n / (TICKS_PER_CONTROL * CONTROL_HZ)
        self.ticks += 1
        self._touching = frozenset({7 + self.ticks % 2})
        self.collisions += 1

    def brake(self):
        self.step(BRAKE_STEPS)

    def touching(self):
        return self._touching

    def prime_contacts(self):
        return set(self._touching)

    def obstacle_names(self, bodies):
        return sorted(self.obstacles[b] for b in bodies)

    def scan(self):
        return []


def drive(world):
    scene = parse_scene({"name": "t", "size_m": [6.0, 4.0], "objects": [
        {"name": "box", "category": "x", "centre_m": [2.8, 1.8], "size_m": [0.2, 0.2, 0.3]}]})
    return RobustDrive(world, CostGrid.from_grid(build_occupancy(scene)), [(0.0, 0.0), (2.0, 1.0)], (2.0, 1.0),
                       timeout_s=120.0, scan=False)


@pytest.fixture
def registry():
    """The public registry, as it was again after the test."""
    before = dict(behaviours.BEHAVIOURS)
    yield behaviours.BEHAVIOURS
    behaviours.BEHAVIOURS.clear()
    behaviours.BEHAVIOURS.update(before)


def test_a_registered_behaviour_runs_when_the_others_fail(registry):
    @register_behaviour("wait")
    class Wait(Behaviour):
        """Stand still for 1 s, once per drive."""

        def __init__(self, drive):
            super().__init__(drive)
            self.waited = False

        def run(self, why, cmd=None):
            if self.waited:
                return False
            self.waited = True
            t0 = self.drive.t()
            replay(self.drive, 0.0, 0.0, n_on=0, n_all=CONTROL_HZ)
            self.drive.event("wait", why, waited_s=round(self.drive.t() - t0, 2))
            return True

    assert registry["wait"] is Wait and Wait.name == "wait"
    d = drive(PinnedWorld())
    r = d.run()
    kinds = [e["kind"] for e in r.recoveries]
    # three recovery rounds of the drive's own, then the new behaviour, then the drive gives up
    assert kinds.count("back_up") == d.s.max_rounds and kinds.count("wait") == 1, kinds
    first_wait = kinds.index("wait")
    assert kinds[:first_wait].count("back_up") == d.s.max_rounds
    assert r.recoveries[first_wait]["waited_s"] == 1.0
    assert r.reason == "stuck" and kinds[-1] == "gave_up"


def test_without_it_the_drive_gives_up_after_its_own_rounds(registry):
    r = drive(PinnedWorld()).run()
    kinds = [e["kind"] for e in r.recoveries]
    assert "wait" not in kinds and kinds.count("back_up") == 3 and kinds[-1] == "gave_up"


def test_a_third_drive_is_one_registered_class():
    # a drive that stands still for 1 s: World(planner=its name) runs it, nothing else changes
    from llmnav_local.robotics.control import ControllerParams
    from llmnav_local.sim.drives import DRIVES, register_drive
    from llmnav_local.sim.drives.recorder import DriveRecorder
    from llmnav_local.sim.world import World

    @register_drive("stand")
    class Stand:
        planner = "paper"

        def __init__(self, settings):
            pass

        def reset(self):
            pass

        def use_map(self, grid):
            pass

        def default_params(self):
            return ControllerParams()

        def run(self, world, waypoints, params, timeout_s, goal):
            rec = DriveRecorder(world, goal or waypoints[-1])
            for _ in range(CONTROL_HZ):
                rec.tick(0.0, 0.0)
            rec.stop()
            return rec.result("timeout", planner="stand")

    scene = parse_scene({"name": "t", "size_m": [6.0, 4.0], "objects": [
        {"name": "box", "category": "x", "centre_m": [2.8, 1.8], "size_m": [0.2, 0.2, 0.3]}]})
    try:
        with World(scene, start=(0.0, 0.0, 0.0), planner="stand") as w:
            assert w.planner == "stand" and w.path_planner == "paper"  # the agent's tools plan with its search
            r = w.drive([(0.0, 0.0), (2.0, 0.0)])
        assert r.planner == "stand" and not r.arrived and r.distance_m < 0.01
        assert abs(r.sim_time_s - (1.0 + BRAKE_STEPS / (TICKS_PER_CONTROL * CONTROL_HZ))) < 1e-9
    finally:
        DRIVES.pop("stand")
