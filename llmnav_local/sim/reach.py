"""Which obstacles the robot could touch, or come within a distance of, from where its base is:
a raster over the room, one bit per obstacle, so the per-step contact and clearance queries ask
PyBullet only about obstacles that can answer (the same answers, fewer calls).

Every collision shape of the robot lies within `robot_radius` (horizontally) of its base
position: the farthest corner of its links' bounding boxes at rest (PyBullet's boxes include
the collision margins), plus REACH_SLACK_M for tilt, wheel rotation and Bullet's contact
threshold. An obstacle whose footprint is farther than robot_radius + d from the base cannot
be closer than d to any part of the robot, so a query "contacts" (d = 0) or "closest points
within d" returns nothing for it. The raster keeps, per cell, the obstacles within that reach
of some point of the cell (reach plus half a cell diagonal from its centre); a base outside the
raster gets every obstacle.
"""
from __future__ import annotations

import math

import numpy as np

from llmnav_local.sim.quiet import quiet_fds

with quiet_fds():
    import pybullet as pb

REACH_SLACK_M = 0.1  # [m] on top of the robot's measured horizontal radius
RESOLUTION_M = 0.05


def robot_radius(client: int, robot: int) -> float:
    """Horizontal distance [m] from the base position to the farthest corner of any link's AABB, now."""
    (bx, by, _), _ = pb.getBasePositionAndOrientation(robot, physicsClientId=client)
    r = 0.0
    for link in range(-1, pb.getNumJoints(robot, physicsClientId=client)):
        (x0, y0, _), (x1, y1, _) = pb.getAABB(robot, link, physicsClientId=client)
        for x in (x0, x1):
            for y in (y0, y1):
                r = max(r, math.hypot(x - bx, y - by))
    return r


def footprint_distance(fp: tuple, X, Y):
    """Distance [m] from points (X, Y) to a footprint (World.footprints' tuples); 0 inside."""
    kind, x, y, yaw, hx, hy = fp
    X, Y = X - x, Y - y
    if kind == "cylinder":
        return np.maximum(np.hypot(X, Y) - hx, 0.0)
    c, s = math.cos(yaw), math.sin(yaw)
    u, v = np.abs(c * X + s * Y) - hx, np.abs(-s * X + c * Y) - hy
    return np.hypot(np.maximum(u, 0.0), np.maximum(v, 0.0))


class ReachMap:
    """For one world: per raster cell, the obstacles (body ids) within `reach(d)` of a base there."""

    def __init__(self, footprints: dict, radius: float, distance: float, bounds):
        self.bodies = list(footprints)
        self.reach = radius + REACH_SLACK_M + distance
        xmin, ymin, xmax, ymax = bounds
        pad = self.reach + 1.0
        self.origin = (xmin - pad, ymin - pad)
        res = RESOLUTION_M
        self.cols = int(math.ceil((xmax - xmin + 2 * pad) / res))
        self.rows = int(math.ceil((ymax - ymin + 2 * pad) / res))
        X = self.origin[0] + (np.arange(self.cols) + 0.5) * res
        Y = (self.origin[1] + (np.arange(self.rows) + 0.5) * res)[:, None]
        near = self.reach + res * math.sqrt(2) / 2
        if not self.bodies:
            self._sets, self.index = [()], np.zeros((self.rows, self.cols), dtype=np.int64)
            return
        # per cell, which bodies are near; cells share few distinct sets: number them
        flat = np.stack([footprint_distance(footprints[b], X, Y) <= near for b in self.bodies]).reshape(len(self.bodies), -1)
        if len(self.bodies) <= 62:  # one int64 bit per body
            code = (flat.astype(np.int64) << np.arange(len(self.bodies), dtype=np.int64)[:, None]).sum(axis=0)
            keys, inverse = np.unique(code, return_inverse=True)
            self._sets = [tuple(b for k, b in enumerate(self.bodies) if c >> k & 1) for c in keys.tolist()]
        else:
            keys, inverse = np.unique(flat.T, axis=0, return_inverse=True)
            self._sets = [tuple(b for b, on in zip(self.bodies, k) if on) for k in keys.tolist()]
        self.index = inverse.reshape(self.rows, self.cols)

    def bodies_near(self, x: float, y: float) -> tuple:
        """The obstacles within reach of a base at (x, y) (every one outside the raster)."""
        j = math.floor((x - self.origin[0]) / RESOLUTION_M)
        i = math.floor((y - self.origin[1]) / RESOLUTION_M)
        if 0 <= i < self.rows and 0 <= j < self.cols:
            return self._sets[self.index[i, j]]
        return tuple(self.bodies)
