"""How close the Husky's real footprint is to furniture or walls at each bench start pose.

    .venv/bin/python scripts/start_clearance.py [--out DIR]

The trials' start poses are drawn for a 0.45 m disc; the Husky's box (chassis 1.01 m x 0.57 m,
centred on the base, wheels out to 0.348 m) can be much closer at some headings. Prints, per
scene and start, the least distance [m] from the footprint outline to any object or wall, and
for starts closer than 2 cm how many of 12 open-loop 2-s moves (straight, arcs, pivots, spins,
forward and back at 0.3-0.35 m/s) leave it without touching anything in PyBullet. A start with
none is one no controller can leave without a collision.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

from llmnav_local.bench.trials import load_or_generate
from llmnav_local.robotics import footprint
from llmnav_local.robotics.scene import load_scene
from llmnav_local.sim.settings import PHYSICS_HZ
from llmnav_local.sim.world import World

MOVES = {"back": (-0.3, -0.3), "forward": (0.3, 0.3), "back-left": (-0.35, -0.1), "back-right": (-0.1, -0.35),
         "forward-left": (0.1, 0.35), "forward-right": (0.35, 0.1), "spin-left": (-0.3, 0.3),
         "spin-right": (0.3, -0.3), "pivot-left": (0.0, 0.35), "pivot-right": (0.35, 0.0),
         "back-pivot-left": (-0.35, 0.0), "back-pivot-right": (0.0, -0.35)}


def contact_free_moves(world: World, start) -> list[str]:
    free = []
    for name, (left, right) in MOVES.items():
        world.reset_pose(*start)
        world.prime_contacts()
        c0 = world.collisions
        for _ in range(60):
            world.set_wheels(left, right)
            world.step(max(1, PHYSICS_HZ // 30))
        if world.collisions == c0:
            free.append(name)
    return free


def main(out: Path) -> None:
    for name in ("living_room", "kitchen", "bedroom"):
        scene = load_scene(name)
        st = load_or_generate(scene, 0, out / "trials")
        with World(scene, planner="paper") as world:
            for k, start in enumerate(st.starts):
                d = footprint.clearance(scene, *start)
                extra = ""
                if d < 0.02:
                    free = contact_free_moves(world, start)
                    extra = f"  <- touching; contact-free moves: {len(free)} of {len(MOVES)}"
                print(f"{name:12s} start {k}: ({start[0]:.3f}, {start[1]:.3f}, {start[2]:.3f})  "
                      f"footprint clearance {d:.3f} m{extra}")


if __name__ == "__main__":
    main(Path(sys.argv[sys.argv.index("--out") + 1]) if "--out" in sys.argv else Path("runs/bench-robust"))
