"""The fast simulator (default) drives like the faithful one (LLMNAV_SIM=faithful, 240 Hz).

tests/data/sim_equivalence_faithful.json holds fixed conventional drives (paper planner: the
robot's start pose of each scene to its first four objects) recorded in the faithful simulator:

    LLMNAV_SIM=faithful .venv/bin/python tests/sim/test_sim_equivalence.py   # rewrites the file

The fast simulator must reach the same outcome on every drive, with trajectories within
TRAJ_TOL_M (symmetric Hausdorff distance) of the recorded ones and final positions within
FINAL_TOL_M. The faithful simulator must still reproduce the recording (a subprocess, since the
setting is per process). `llmnav-local bench speed sim` measures the same on the benchmark's trials.
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from llmnav_local.robotics.polyline import hausdorff

DATA = Path(__file__).resolve().parents[1] / "data" / "sim_equivalence_faithful.json"
SCENES = ("living_room", "kitchen", "bedroom")
OBJECTS_PER_SCENE = 4
TRAJ_TOL_M = 0.15  # every drive (measured: 0.014-0.052 m)
TRAJ_TYPICAL_M = 0.06  # ... and most of them (TYPICAL_SHARE)
TYPICAL_SHARE = 0.75
FINAL_TOL_M = 0.05  # (measured: at most 0.009 m)
FAITHFUL_TOL_M = 1e-3  # the faithful simulator: the same numbers (to 1 mm: another CPU or libm may round differently)


def drives() -> list[dict]:
    """Run the fixed drives in this process's simulator."""
    from llmnav_local.robotics.goals import Target
    from llmnav_local.robotics.scene import load_scene
    from llmnav_local.sim.navigate import Navigator
    from llmnav_local.sim.settings import SIM

    out = []
    for name in SCENES:
        scene = load_scene(name)
        x, y, yaw_deg = scene.robot_start
        with Navigator(scene, planner="paper") as nav:
            for obj in scene.objects[:OBJECTS_PER_SCENE]:
                r = nav.go(Target(obj=obj), start=(x, y, math.radians(yaw_deg)))
                d = r.drive
                out.append({"scene": name, "object": obj.name, "success": r.success, "drive": d.reason,
                            "final": [round(d.final.x, 6), round(d.final.y, 6), round(d.final.yaw, 6)],
                            "trajectory_m": round(d.distance_m, 6), "collisions": d.collisions,
                            "trajectory": [[round(px, 4), round(py, 4)] for px, py in d.trajectory],
                            "sim": SIM.spec()})
    return out


@pytest.fixture(scope="module")
def reference() -> list[dict]:
    return json.loads(DATA.read_text())


def test_hausdorff_of_a_shifted_line():
    assert hausdorff([(0, 0), (1, 0)], [(0, 0.1), (1, 0.1)]) == pytest.approx(0.1)
    assert hausdorff([(0, 0), (1, 0)], [(0, 0), (0.5, 0), (1, 0)]) == 0.0


def test_fast_simulator_drives_like_the_faithful_one(reference):
    from llmnav_local.sim.settings import SIM

    if SIM.name != "fast":
        pytest.skip(f"this process runs the {SIM.name} simulator")
    got = drives()
    assert [(g["scene"], g["object"]) for g in got] == [(r["scene"], r["object"]) for r in reference]
    dists = []
    for g, r in zip(got, reference):
        what = f"{g['scene']} -> {g['object']}"
        assert g["success"] == r["success"] and g["drive"] == r["drive"], what
        h = hausdorff(g["trajectory"], r["trajectory"])
        assert h <= TRAJ_TOL_M, f"{what}: trajectories {h:.3f} m apart"
        assert math.dist(g["final"][:2], r["final"][:2]) <= FINAL_TOL_M, what
        assert abs(g["trajectory_m"] - r["trajectory_m"]) <= 0.1 * r["trajectory_m"] + 0.05, what
        dists.append(h)
    assert sum(h <= TRAJ_TYPICAL_M for h in dists) >= TYPICAL_SHARE * len(dists), sorted(dists)


def test_faithful_simulator_still_reproduces_the_recording(reference):
    env = dict(os.environ, LLMNAV_SIM="faithful")
    code = ("import json, sys; sys.path.insert(0, %r); import test_sim_equivalence as t; "
            "t.SCENES = ('kitchen',); t.OBJECTS_PER_SCENE = 2; print(json.dumps(t.drives()))"
            % str(Path(__file__).parent))
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    ref = [r for r in reference if r["scene"] == "kitchen"][:2]
    assert len(got) == len(ref) == 2
    for g, r in zip(got, ref):
        assert g["sim"].startswith("faithful,") and g["success"] == r["success"]
        assert math.dist(g["final"][:2], r["final"][:2]) <= FAITHFUL_TOL_M
        assert hausdorff(g["trajectory"], r["trajectory"]) <= FAITHFUL_TOL_M


if __name__ == "__main__":
    from llmnav_local.sim.settings import SIM

    if SIM.name != "faithful":
        sys.exit("record the reference in the faithful simulator: LLMNAV_SIM=faithful")
    DATA.write_text(json.dumps(drives(), indent=1) + "\n")
    print(f"wrote {DATA}")
