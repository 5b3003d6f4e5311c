"""The Husky's collision footprint in its base frame, and its clearance to a scene's obstacles.

Measured from the simulator (`sim.kinematics.footprint_corners`, the links' boxes at rest,
facing +x; `tests/sim/test_footprint.py` holds these numbers against it):

* chassis box: x in [-0.504, 0.504], |y| <= 0.2865 (a 1.007 m x 0.571 m box centred on the base
  origin; its collision shape sits 0.087 m forward of the link's inertial frame, which itself
  sits 0.087 m behind the base origin);
* wheels: x in [-0.439, -0.075] and [0.073, 0.437], |y| in [0.225, 0.348].

Circumscribed radius (the farthest corner from the base origin): 0.580 m, the chassis corners.
"""
from __future__ import annotations

import functools
import math

import numpy as np

CHASSIS_X = (-0.504, 0.504)  # [m]
CHASSIS_HALF_Y = 0.2865  # [m]
WHEELS_X = ((-0.439, -0.075), (0.073, 0.437))  # [m] rear and front wheel extent along x
WHEEL_Y = (0.225, 0.348)  # [m] |y| extent of a wheel
RADIUS_M = math.hypot(max(abs(v) for v in CHASSIS_X), CHASSIS_HALF_Y)


def _ticks(a: float, b: float, step: float) -> list[float]:
    n = max(1, int(math.ceil((b - a) / step)))
    return [a + (b - a) * k / n for k in range(n + 1)]


def outline(step: float = 0.1) -> list[tuple[float, float]]:
    """Points [m] along the outline of the chassis and the wheels' outer sides, at most `step` apart."""
    (x0, x1), hy = CHASSIS_X, CHASSIS_HALF_Y
    pts = [(x, s * hy) for x in _ticks(x0, x1, step) for s in (-1, 1)]
    pts += [(x, y) for x in (x0, x1) for y in _ticks(-hy, hy, step)[1:-1]]
    for wx0, wx1 in WHEELS_X:
        pts += [(x, s * WHEEL_Y[1]) for x in _ticks(wx0, wx1, step) for s in (-1, 1)]
        pts += [(x, s * y) for x in (wx0, wx1) for y in _ticks(hy, WHEEL_Y[1], step)[1:] for s in (-1, 1)]
    return pts


def place(points, x: float, y: float, yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """Base-frame points moved to the pose (x, y, yaw) -> world X, Y arrays [m]."""
    p = np.asarray(points, dtype=float)
    c, s = math.cos(yaw), math.sin(yaw)
    return x + c * p[:, 0] - s * p[:, 1], y + s * p[:, 0] + c * p[:, 1]


def point_clearance(scene, X, Y) -> np.ndarray:
    """Least distance [m] from each point (arrays X, Y) to any object or wall of `scene`
    (exact geometry; 0 or less: on or inside one)."""
    X, Y = np.asarray(X, dtype=float), np.asarray(Y, dtype=float)
    xmin, ymin, xmax, ymax = scene.bounds
    best = np.minimum(np.minimum(X - xmin, xmax - X), np.minimum(Y - ymin, ymax - Y))
    for o in scene.obstacles:
        best = np.minimum(best, o.distance_array(X, Y))
    return best


def clearance(scene, x: float, y: float, yaw: float, points=None) -> float:
    """Least distance [m] from the footprint outline at (x, y, yaw) to any object or wall of
    `scene` (exact geometry; 0 or less: the footprint touches or overlaps one)."""
    return float(point_clearance(scene, *place(_fine_outline() if points is None else points, x, y, yaw)).min())


@functools.lru_cache(maxsize=1)
def _fine_outline() -> tuple[tuple[float, float], ...]:
    return tuple(outline(0.02))
