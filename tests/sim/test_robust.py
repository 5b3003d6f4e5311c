"""The robust drive in PyBullet: recovering from a wall, replanning around a new obstacle, and
recovery sequences that always end (bounded attempts and time)."""
import math
import time
from dataclasses import replace

import pytest

from llmnav_local.robotics.costgrid import CostGrid
from llmnav_local.robotics.goals import Target
from llmnav_local.robotics.grid import build_occupancy
from llmnav_local.robotics.scene import parse_scene
from llmnav_local.robotics.state import Pose
from llmnav_local.sim.drive_settings import DriveSettings, RobustSettings
from llmnav_local.sim.drives.robust import RobustDrive
from llmnav_local.sim.drives.tight_spots import follow_after
from llmnav_local.sim.escape_search import PRIMITIVES
from llmnav_local.sim.motion_model import MotionModel
from llmnav_local.sim.navigate import Navigator
from llmnav_local.sim.settings import BRAKE_STEPS, CONTROL_HZ, PHYSICS_HZ
from llmnav_local.sim.world import World


S = RobustSettings()  # the defaults
NO_MODEL = DriveSettings(robust=RobustSettings(use_motion_model=False))  # the geometric checks alone


def room(w=6.0, d=4.0, objects=None):
    return parse_scene({"name": "t", "size_m": [w, d], "objects": objects or [
        {"name": "box", "category": "x", "centre_m": [w / 2 - 0.2, d / 2 - 0.2], "size_m": [0.2, 0.2, 0.3]}]})


def test_robot_against_a_wall_facing_it_leaves_it_and_arrives():
    # the robot's collision shapes ~2 cm from the wall (x = 3), and a stale path that runs into
    # the wall first: the start is a tight spot, so the drive first leaves it (the escape found on
    # the motion model), plans again from there, and arrives without touching the wall
    with World(room(), start=(2.48, -0.6, 0.0), planner="robust") as w:
        w.reset_pose(2.48, -0.6, 0.0)
        m = MotionModel.of(w)
        m.sync(w)
        assert 0.0 < m.clearance() < 0.03
        r = w.drive([(2.48, -0.6), (2.9, -0.6), (2.2, 1.3)], goal=(2.2, 1.3))
        kinds = [e["kind"] for e in r.recoveries]
        assert r.arrived and math.dist((r.final.x, r.final.y), (2.2, 1.3)) < 0.5, r.recoveries
        assert kinds[:2] == ["escape", "replan"], kinds
        esc = r.recoveries[0]
        assert esc["clearance_m"][0] < S.escape_below_m <= esc["clearance_m"][1], esc
        assert r.collisions == 0 and esc["new_contacts"] == 0


def test_robot_against_a_wall_facing_it_recovers_and_arrives():
    # the same without the motion model: the drive touches the wall, backs up, turns toward free
    # space, replans from where it is, and arrives
    with World(room(), start=(2.41, -0.6, 0.0), planner="robust", settings=NO_MODEL) as w:
        r = w.drive([(2.41, -0.6), (2.9, -0.6), (2.2, 1.3)], goal=(2.2, 1.3))
        kinds = [e["kind"] for e in r.recoveries]
        assert r.arrived and math.dist((r.final.x, r.final.y), (2.2, 1.3)) < 0.5, r.recoveries
        assert kinds[:3] == ["back_up", "turn", "replan"], kinds
        assert "contact with wall" in r.recoveries[0]["why"]
        assert r.planner == "robust"


@pytest.mark.parametrize("model", [True, False])
def test_robot_facing_a_wall_turns_without_touching_it(model):
    # planned from scratch, the goal behind it: with the motion model the follower's own turn is
    # tried there first and kept only if it clears the wall (else a careful turn or room first);
    # without it, it backs off the wall or picks the turn whose swept footprint clears it
    with Navigator(room(), planner="robust", settings=None if model else NO_MODEL) as nav:
        res = nav.go(Target(xy=(2.2, 1.3)), start=(2.41, -0.6, 0.0))
        assert res.success and res.drive.arrived and res.drive.collisions == 0, res.drive.recoveries
        kinds = {e["kind"] for e in res.drive.recoveries}
        assert kinds <= {"make_room", "careful_turn", "escape", "replan"}, kinds
        if not model:
            assert res.drive.recoveries[0]["kind"] in ("make_room", "careful_turn")


def pocket():
    """A 0.62 m wide pocket between two boxes, open to the south; the robot stands in it facing
    east, its wheels ~1 cm off the north box and its front ~1 cm off the east box."""
    return parse_scene({"name": "t", "size_m": [6.0, 4.0], "objects": [
        {"name": "north box", "category": "x", "centre_m": [0.0, 0.66], "size_m": [2.0, 0.6, 0.5]},
        {"name": "east box", "category": "x", "centre_m": [0.90, 0.0], "size_m": [0.6, 0.8, 0.5]}]})


def test_trapped_start_leaves_along_the_most_clearance_without_touching():
    with Navigator(pocket(), planner="robust") as nav:
        nav.world.reset_pose(0.0, 0.0, 0.0)
        m = MotionModel.of(nav.world)
        m.sync(nav.world)
        assert m.clearance() < S.escape_below_m  # a tight spot: the footprint nearly touches
        res = nav.go(Target(xy=(-2.0, -1.2)), start=(0.0, 0.0, 0.0))
        kinds = [e["kind"] for e in res.drive.recoveries]
        assert kinds[0] == "escape" and res.drive.recoveries[0]["ok"], res.drive.recoveries
        assert res.success and res.drive.collisions == 0, res.drive.recoveries


def test_motion_model_predicts_the_world():
    # the model, synced to the world, predicts where a primitive takes the robot (to a few mm)
    with World(pocket(), start=(-1.0, -1.0, 0.7), planner="robust") as w:
        w.reset_pose(-1.0, -1.0, 0.7)
        m = MotionModel.of(w)
        for name in ("spin left", "back arc right", "forward"):
            m.sync(w)
            left, right = PRIMITIVES[name]
            m.rollout(left, right)
            n_on = round(S.primitive_s * CONTROL_HZ)
            for k in range(round((S.primitive_s + S.primitive_brake_s) * CONTROL_HZ)):
                w.set_wheels(*((left, right) if k < n_on else (0.0, 0.0)))
                w.step(PHYSICS_HZ // CONTROL_HZ)
            p = w.get_husky_position()
            mx, my, myaw = m.pose()
            assert math.dist((p.x, p.y), (mx, my)) < 0.005 and abs(p.yaw - myaw) < 0.01, name


def test_robot_against_a_wall_paper_planner_is_unchanged():
    # the same start with the paper's pipeline: no supervisor, nothing logged
    with Navigator(room(), planner="paper") as nav:
        res = nav.go(Target(xy=(2.2, 1.3)), start=(2.41, -0.6, 0.0))
        assert res.drive.planner == "paper" and res.drive.recoveries == [] and res.drive.replans == 0


def test_a_blocked_path_triggers_a_replan_and_the_robot_goes_around():
    scene = room(8.0, 4.0)
    with Navigator(scene, planner="robust") as nav:
        start, goal = (-3.0, 0.0, 0.0), (3.0, 0.0)
        nav.world.reset_pose(*start)
        p, _ = nav.plan_to(Target(xy=goal), start[:2])
        assert p.ok and max(abs(y) for _, y in p.waypoints) < 0.2  # straight along y = 0
        # an obstacle the map does not know, across that path
        nav.world.add_box((0.0, 0.0), (0.5, 1.2, 0.5), "crate")
        res = nav.go(Target(xy=goal), start=start)
        why = [e["why"] for e in res.drive.recoveries if e["kind"] == "replan"]
        assert any("blocked" in w for w in why), res.drive.recoveries
        assert res.success, (res.final_dist_m, res.drive.recoveries)
        assert max(abs(y) for _, y in res.drive.trajectory) > 0.5  # it went around the crate


def test_walled_in_robot_gives_up_within_bounded_attempts_and_time():
    # four boxes around the robot: every way out is blocked; the drive must end, stuck, and say what it tried
    boxes = [{"name": "pen side " + "abcd"[k], "category": "x", "centre_m": list(c), "size_m": list(s)} for k, (c, s) in enumerate([
        ((0.0, 0.85), (2.0, 0.3, 0.5)), ((0.0, -0.85), (2.0, 0.3, 0.5)),
        ((0.85, 0.0), (0.3, 1.4, 0.5)), ((-0.85, 0.0), (0.3, 1.4, 0.5))])]
    scene = parse_scene({"name": "t", "size_m": [6.0, 6.0], "objects": boxes})
    with World(scene, start=(0.0, 0.0, 0.0), planner="robust") as w:
        t0 = time.perf_counter()
        r = w.drive([(0.0, 0.0), (2.5, 2.5)], goal=(2.5, 2.5), timeout_s=60)
        assert not r.arrived and r.reason in ("stuck", "timeout")
        assert r.sim_time_s <= 60 + 1
        assert time.perf_counter() - t0 < 120
        rounds = sum(e["kind"] == "back_up" for e in r.recoveries)
        assert rounds <= S.max_rounds and r.replans <= S.max_replans


class StuckWorld:
    """A robot that never moves and touches something new on every other tick: the worst case."""

    def __init__(self):
        self.sim_time, self.collisions, self.ticks = 0.0, 0, 0
        self.obstacles = {7: "wall", 8: "box"}
        self._touching = set()

    def touching(self):
        return frozenset(self._touching)

    def prime_contacts(self):
        return set(self._touching)

    def obstacle_names(self, bodies):
        return sorted(self.obstacles[b] for b in bodies)

    def scan(self):
        return []

    def brake(self):
        self.set_wheels(0, 0)
        self.step(BRAKE_STEPS)

    def get_husky_position(self):
        return Pose(0.0, 0.0, 0.0, (0.0, 0.0, 0.0, 1.0))

    def speed(self):
        return 0.0

    def set_wheels(self, left, right):
        pass

    def step(self, n=1):
        self.sim_time += n / 240
        self.ticks += 1
        self._touching = {7 + self.ticks % 2}
        self.collisions += 1


@pytest.mark.parametrize("timeout_s", [5.0, 30.0, 300.0])
def test_no_recovery_sequence_loops_forever(timeout_s):
    cg = CostGrid.from_grid(build_occupancy(room()))
    w = StuckWorld()
    t0 = time.perf_counter()
    r = RobustDrive(w, cg, [(0.0, 0.0), (2.0, 1.0)], (2.0, 1.0), timeout_s=timeout_s, scan=False).run()
    assert not r.arrived and r.reason in ("stuck", "timeout")
    assert r.sim_time_s <= timeout_s + 0.5  # bounded time ...
    assert sum(e["kind"] == "back_up" for e in r.recoveries) <= S.max_rounds  # ... and bounded attempts
    assert r.replans <= S.max_replans
    assert time.perf_counter() - t0 < 30
    if r.reason == "stuck":
        assert r.recoveries[-1]["kind"] == "gave_up"


def test_each_recovery_step_is_bounded_in_time():
    cg = CostGrid.from_grid(build_occupancy(room()))
    d = RobustDrive(StuckWorld(), cg, [(0.0, 0.0), (2.0, 1.0)], (2.0, 1.0), timeout_s=1000, scan=False)
    d.run()
    t = [e["t"] for e in d.log]
    # every step of a round ends within its own limit: back up + turn + replan <= BACKUP_S + TURN_S (+ ticks)
    assert t[-1] <= S.max_rounds * (S.backup_s + S.turn_s + 1.0) + S.progress_window_s + 1.0


@pytest.mark.parametrize("planner", ["paper", "robust"])
def test_walled_in_object_says_the_goal_moved(planner):
    # a chest in the corner behind a cabinet: the nearest reachable point is ~1.2 m from it
    scene = parse_scene({"name": "t", "size_m": [6.0, 4.0], "objects": [
        {"name": "chest", "category": "x", "centre_m": [2.85, 1.85], "size_m": [0.3, 0.3, 0.5]},
        {"name": "cabinet", "category": "x", "centre_m": [2.2, 1.5], "size_m": [1.0, 1.0, 0.9]}]})
    with Navigator(scene, planner=planner) as nav:
        res = nav.go(Target(obj=scene.object("chest")), start=(-2.0, -1.0, 0.0))
        s = res.summary()
        assert s["target_reachable"] is False and s["goal_moved"]["by_m"] > 1.0
        assert "walled in" in s["goal_moved"]["why"]
        assert any(n.startswith("goal moved") for n in res.notes)
        # an object that can be reached is not reported as moved
        res2 = nav.go(Target(obj=scene.object("cabinet")), start=(-2.0, -1.0, 0.0))
        assert res2.goal_moved is None and res2.summary()["target_reachable"] is True


def test_point_inside_furniture_says_the_goal_moved():
    with Navigator(room(), planner="robust") as nav:
        res = nav.go(Target(xy=(2.8, 1.8)), start=(-2.0, -1.0, 0.0))  # inside the box's inflation
        assert res.goal_moved is not None and res.goal_moved["by_m"] > 0.3
        assert not res.summary()["target_reachable"]


def test_an_in_place_turn_depends_on_the_world_heading():
    # why the drive tries manoeuvres on a physics model: the same turn from rest at two headings
    # moves the base differently (friction in PyBullet acts along the world's axes)
    from llmnav_local.sim.kinematics import measure_turn_by_heading

    a, b = measure_turn_by_heading((0.0, 0.7))
    assert math.dist((a["forward_m"], a["left_m"]), (b["forward_m"], b["left_m"])) > 0.05, (a, b)


def test_motion_model_scratch_files_are_removed_and_dead_processes_folders_swept(tmp_path, monkeypatch):
    # the model's .bullet state files go to one folder per process; a folder left by a process
    # that was killed (the bench stops its workers with a signal) goes when the next one starts
    import os
    import subprocess
    import sys
    import tempfile

    from llmnav_local.sim import scratch

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    monkeypatch.setattr(scratch, "_SCRATCH", None)
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True, check=True).stdout.strip()
    stale = tmp_path / f"{scratch.SCRATCH_PREFIX}{dead}"
    (stale / "escape-x").mkdir(parents=True)
    (stale / "escape-x" / "0.bullet").write_bytes(b"x")
    alive = tmp_path / f"{scratch.SCRATCH_PREFIX}{os.getppid()}"  # a running process's folder
    alive.mkdir()
    other = tmp_path / f"{scratch.SCRATCH_PREFIX}notapid"
    other.mkdir()
    with World(pocket(), start=(0.0, 0.0, 0.0), planner="robust") as w:
        w.reset_pose(0.0, 0.0, 0.0)  # the trapped start: the escape search saves and reads states
        m = MotionModel.of(w)
        m.sync(w)
        seq, _, _ = m.plan_escape(target_m=0.05, depth=2)
        assert seq
        mine = tmp_path / f"{scratch.SCRATCH_PREFIX}{os.getpid()}"
        assert mine.is_dir() and list(mine.iterdir()) == []  # every state file read and removed
    assert not stale.exists() and alive.is_dir() and other.is_dir()



def test_a_turn_is_checked_with_the_drive_after_it():
    # the check of a turn near furniture runs the follower on for turn_check_after_s (2 s) on the
    # motion model: a drive that reaches a crate within 2 s shows up, one cut off after 0.5 s
    # does not (contacts came seconds after turns that had slid the base toward furniture)
    scene = room(6.0, 4.0, [{"name": "crate", "category": "x", "centre_m": [1.2, 0.0], "size_m": [0.4, 1.0, 0.5]}])
    assert S.turn_check_after_s == 2.0
    with World(scene, start=(-0.6, 0.0, 0.0), planner="robust") as w:
        w.reset_pose(-0.6, 0.0, 0.0)  # its front 1.1 m from the crate
        model = MotionModel.of(w)
        got = {}
        for after in (0.5, S.turn_check_after_s):
            d = RobustDrive(w, CostGrid.from_grid(build_occupancy(scene)), [(-0.6, 0.0), (2.5, 0.0)], (2.5, 0.0),
                            settings=replace(S, turn_check_after_s=after), scan=False)
            model.sync(w)
            got[after] = follow_after(d, model)
        assert got[0.5] >= 0.2 and got[2.0] < 0.0, got  # 2 s on, the robot is in the crate
