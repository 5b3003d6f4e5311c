"""The simulator's settings, in one place: the physics mode (`LLMNAV_SIM`, read once per process
at import), the physics and control rates, the solver iterations, the wheel motors and joints.

Every sim module reads them from here (nothing else parses `LLMNAV_SIM`).
"""
from __future__ import annotations

import os
from dataclasses import dataclass, replace

from llmnav_local.errors import UserError

CONTROL_HZ = 30  # controller rate [1/s]


@dataclass(frozen=True)
class SimSettings:
    """How the physics is stepped; one setting per process (`LLMNAV_SIM`, read at import).

    * `faithful`: the first simulator (240 Hz, PyBullet's 50 solver
      iterations, plane.urdf's 200 m x 200 m x 10 m ground box). Kept to check the fast setting.
    * `fast` (default): 30 Hz physics (one step per control tick), PyBullet's 50
      solver iterations, the ground an infinite static plane with plane.urdf's friction. What
      each change gave (llmnav-local bench speed sim, the same kitchen trials, CPU time in stepSimulation,
      ratios within one run on a shared 2-core machine): the plane ground 1.5x (its contacts
      with the wheel hulls are cheaper than the box's polyhedral clipping; trajectories within
      0.014 m); 30 Hz about 8x fewer steps at a cost per step about as high (more contact work
      per step), 7-9x in all. Fewer iterations at 30 Hz are cheaper (30: 11x, 10: 16x) but let
      the robot slide past furniture it pushes against, where 240 Hz and 50 iterations leave it
      stuck (tests/sim/test_sim_equivalence.py's kitchen drives to the sink and the dishwasher);
      the step size is what changes the Husky's in-place turn (yaw rate 0.88 instead of
      0.84 rad/s, control.MEASURED).
      A step is mostly the articulated-body solver's contact rows (`perf`:
      btMultiBody::calcAccelerationDeltasMultiDof, cone friction), not collision detection;
      static furniture never pairs with static furniture in Bullet's broadphase (measured:
      10 boxes add 6 us a step with no robot), so there is nothing to filter there.
      `lumped=1` (sim.husky: the six fixed links lumped into the base, same mass properties,
      the same turn and drift to 0.002) gives another 1.3x (10x in all at 50 iterations); it is
      off by default because it renumbers the wheel joints and PyBullet then reports the base's
      centre of mass, not its frame: World converts, but sim.kinematics (link 0's box) and the
      robust drive's motion model (raw base poses) read PyBullet directly.

    `LLMNAV_SIM` is a mode name, optionally followed by overrides, e.g.
    `fast`, `faithful`, `fast,hz=60,iters=20`, `faithful,ground=plane`.
    """

    name: str
    physics_hz: int  # physics steps per simulated second (a multiple of CONTROL_HZ)
    solver_iterations: int  # PyBullet numSolverIterations
    ground: str  # "box": plane.urdf (a box); "plane": an infinite static plane (cheaper contacts)
    implicit_cylinders: bool = False  # wheels as Bullet cylinders instead of their convex hulls
    lumped: bool = False  # the Husky with its fixed links lumped into the base (sim.husky)

    def spec(self) -> str:
        return (f"{self.name},hz={self.physics_hz},iters={self.solver_iterations},ground={self.ground},"
                f"implicit={int(self.implicit_cylinders)},lumped={int(self.lumped)}")


FAITHFUL = SimSettings("faithful", 240, 50, "box")
FAST = SimSettings("fast", 30, 50, "plane")
SIM_MODES = {"faithful": FAITHFUL, "fast": FAST}


def parse_sim(text: str | None) -> SimSettings:
    """`LLMNAV_SIM`'s value -> SimSettings (None or empty: FAST)."""
    parts = [p.strip() for p in (text or "fast").split(",") if p.strip()]
    if not parts or parts[0] not in SIM_MODES:
        raise UserError(f"LLMNAV_SIM={text!r}: start with a mode, one of {', '.join(SIM_MODES)}")
    sim = SIM_MODES[parts[0]]
    keys = {"hz": ("physics_hz", int), "iters": ("solver_iterations", int), "ground": ("ground", str),
            "implicit": ("implicit_cylinders", lambda v: bool(int(v))), "lumped": ("lumped", lambda v: bool(int(v)))}
    for part in parts[1:]:
        k, _, v = part.partition("=")
        if k not in keys:
            raise UserError(f"LLMNAV_SIM={text!r}: unknown key {k!r}; known: {', '.join(keys)}")
        field_name, conv = keys[k]
        try:
            sim = replace(sim, **{field_name: conv(v)})
        except ValueError:
            raise UserError(f"LLMNAV_SIM={text!r}: bad value for {k}") from None
        sim = replace(sim, name=sim.name if sim.name.endswith("*") else sim.name + "*")
    if sim.physics_hz < CONTROL_HZ or sim.physics_hz % CONTROL_HZ or sim.solver_iterations < 1 \
            or sim.ground not in ("box", "plane"):
        raise UserError(f"LLMNAV_SIM={text!r}: hz must be a multiple of {CONTROL_HZ}, iters >= 1, "
                        "ground box or plane")
    return sim


SIM = parse_sim(os.environ.get("LLMNAV_SIM"))
PHYSICS_HZ = SIM.physics_hz  # fixed physics step [1/s]
WHEEL_FORCE_N = 60.0  # max motor torque per wheel [N m]
# front_left, front_right, rear_left, rear_right: joints 2-5 in husky.urdf, 0-3 in the lumped one
WHEEL_JOINTS = (0, 1, 2, 3) if SIM.lumped else (2, 3, 4, 5)
LEFT_WHEELS, RIGHT_WHEELS = WHEEL_JOINTS[0::2], WHEEL_JOINTS[1::2]
CHASSIS_LINK = -1 if SIM.lumped else 0  # the link holding the chassis collision box
TICKS_PER_CONTROL = PHYSICS_HZ // CONTROL_HZ  # physics steps per control tick
SETTLE_STEPS = PHYSICS_HZ // 4  # physics steps that let the robot settle on its wheels (0.25 s)
BRAKE_STEPS = PHYSICS_HZ // 10  # physics steps stopped at the end of a drive (0.1 s)
