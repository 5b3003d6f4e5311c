"""The --gui window made for watching: PyBullet's debug panels off, the room framed from above,
each object's name over it, and the path drawn as the robot drives. Only a GUI world calls these."""
from __future__ import annotations

import math

from llmnav_local.sim.quiet import quiet_fds

with quiet_fds():  # pybullet prints its build time on import, straight to fd 1
    import pybullet as pb

TRAIL_RGB = (0.1, 0.75, 0.3)
TRAIL_MIN_M = 0.03  # a trail segment once the robot has moved this far: few lines, a smooth path
LABEL_RGB = (0.1, 0.1, 0.1)


def decorate(client: int, scene) -> None:
    """Hide the panels, frame the room, label the furniture."""
    pb.configureDebugVisualizer(pb.COV_ENABLE_GUI, 0, physicsClientId=client)
    span = max(scene.width, scene.depth)
    pb.resetDebugVisualizerCamera(cameraDistance=0.9 * span + 1.0, cameraYaw=0, cameraPitch=-70,
                                  cameraTargetPosition=[0, -0.1 * scene.depth, 0], physicsClientId=client)
    for o in scene.objects:
        pb.addUserDebugText(o.name, [o.centre[0], o.centre[1], o.size[2] + 0.15], textColorRGB=LABEL_RGB,
                            textSize=1.2, physicsClientId=client)


class Trail:
    """The robot's path so far, as debug lines on the floor."""

    def __init__(self, client: int):
        self.client, self.last = client, None

    def add(self, x: float, y: float) -> None:
        if self.last is not None and math.dist(self.last, (x, y)) < TRAIL_MIN_M:
            return
        if self.last is not None:
            pb.addUserDebugLine([*self.last, 0.02], [x, y, 0.02], TRAIL_RGB, lineWidth=3, physicsClientId=self.client)
        self.last = (x, y)
