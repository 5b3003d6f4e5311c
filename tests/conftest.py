"""Shared fixtures and fakes. `FakeWorld` stands in for sim.World where a test is about the
agent's logic, not the physics: a pose, and a drive that arrives exactly at its goal."""
import math
import os
import tempfile

import pytest

from llmnav_local.agent.session import Session
from llmnav_local.robotics.scene import Scene, load_scene
from llmnav_local.robotics.state import DriveResult, Pose

SCENES = ("living_room", "kitchen", "bedroom")

# the KV prompt cache of every model the tests load (and of the CLI subprocesses they start)
# goes to a folder of this test session, not the user's ~/.cache
os.environ["LLMNAV_LOCAL_KV_DIR"] = tempfile.mkdtemp(prefix="llmnav-kv-")
# `run` and `chat` without --model take the best model present, the 1.5B where it is pulled: the
# tests (and the CLI subprocesses they start) get the embedded one unless a test says otherwise
os.environ["LLMNAV_MODEL"] = "smollm2-135m"


class FakeWorld:
    """Just enough of sim.World for the tools (agent.session.ToolWorld): a pose, the paper's
    planner, and a drive that arrives at its goal."""

    path_planner = "paper"

    def __init__(self, x: float, y: float, yaw: float = 0.0):
        self.pose = Pose(x, y, yaw, (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)))

    def get_husky_position(self) -> Pose:
        return self.pose

    def drive(self, waypoints, params, goal=None) -> DriveResult:
        length = sum(math.dist(a, b) for a, b in zip(waypoints, waypoints[1:]))
        self.pose = Pose(goal[0], goal[1], self.pose.yaw, self.pose.quaternion)
        return DriveResult(arrived=True, reason="arrived", final=self.pose, distance_m=length, sim_time_s=10.0,
                           wall_time_s=0.0, collisions=0, trajectory=[waypoints[0], tuple(goal)])


def fake_session(scene: Scene | str = "kitchen") -> Session:
    """A session on a scene with a FakeWorld at the scene's robot start."""
    scene = load_scene(scene) if isinstance(scene, str) else scene
    x, y, yaw_deg = scene.robot_start
    return Session(scene, FakeWorld(x, y, math.radians(yaw_deg)))


@pytest.fixture(scope="session", params=SCENES)
def any_scene(request):
    return load_scene(request.param)


def terminate_after_records(cmd: list[str], env: dict, records, n: int = 2, wait_s: float = 240, cwd=None) -> str:
    """Start a bench command as a non-interactive shell starts a background job (SIGINT ignored),
    wait until `records` holds n lines, send SIGTERM; assert it exits 130 with the resume hint,
    and return its stderr."""
    import signal
    import subprocess
    import time

    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=cwd,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    deadline = time.time() + wait_s
    while time.time() < deadline and not (records.exists() and records.read_text().count("\n") >= n):
        time.sleep(0.1)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "rerun the same command to resume" in err, err[-3000:]
    return err
