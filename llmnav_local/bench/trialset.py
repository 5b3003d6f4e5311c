"""The benchmark's trial set: start poses and targets per scene, seeded, and its trial file (JSON, `FORMAT`).

The paper's protocol (Results, Implementation Details): per scene 10 start poses and 60 random
target positions, every start with every target, 600 trials. Here:

* Starts: farthest-point sampling over the free cells the robot can reach (the planner's
  inflated grid, connected to the scene's `robot_start`) where it can also turn in place: the
  centre keeps the Husky's circumscribed radius (robotics.footprint.RADIUS_M, 0.58 m) plus
  START_MARGIN_M off every object and wall (exact geometry). Each start gets a random yaw, and
  every yaw is a pose the robot can stand in and leave. (Trial format 1 used a 0.55 m disc on
  the grid: 9 of its 30 starts put the footprint partly inside a table or a wall, and one, facing
  along a 1.1 m gap between sofa and coffee table, could not be left at any heading it could
  turn to without touching.)
* Targets: uniform random points in the room interior, i.e. the floor the robot's centre can
  occupy with respect to the walls (the room shrunk by the robot radius). Some land inside or
  against furniture, as in the paper (18.3 % in its living room; 19 % in ours). They are kept
  and labelled: `reachable` means the target is a free point of the continuous reference space
  (`ReferencePlanner(scene, radius_m=DEFAULT_INFLATION_M).is_free`) with a finite shortest path
  from the start. `shortest_m` is that reference length, the target first moved to the nearest
  free point when it lies inside an obstacle (so a near-miss success still earns SPL credit).
* Object trials: every object from every start. The ground-truth point is the approach point the
  conventional planner uses (`Navigator.plan_to(Target(obj=...), start)[1]`).

A run of more than 600 point trials (`bench --trials N`) draws more targets from the same
stream (`targets_for`); its first 600 trials are the paper's set, unchanged.

Trial order is round-robin over starts, so the first N trials of a set cover every start:
point trial k uses start k % S and target k // S; object trial k uses start s = k % S and
object (s + k // S) % n_objects (a Latin square: every start meets every object once).
"""
from __future__ import annotations

import json
import math
import zlib
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from llmnav_local.robotics import footprint
from llmnav_local.robotics.astar import snap_goal, cell_centres, plan, reachable_mask
from llmnav_local.errors import UserError
from llmnav_local.robotics.grid import DEFAULT_INFLATION_M, OccupancyGrid, build_occupancy
from llmnav_local.robotics.scene import Scene, SceneObject
from llmnav_local.bench.reference import ReferencePlanner
from llmnav_local.fileio import write_atomic

N_STARTS = 10
N_TARGETS = 60
MAX_POINT_TRIALS = 100_000  # a scene's point trials in one bench (--trials): 10,000 targets
START_MARGIN_M = 0.02  # clearance of a start's turning circle [m] (the base settles ~1 cm)
FORMAT = 2  # version of the saved JSON layout and of the start rule


@dataclass(frozen=True)
class Trial:
    """One start and one goal; `goal_xy` is the point success is judged against [m]."""

    id: str
    scene: str
    kind: str  # "point" | "object"
    start_index: int
    start: tuple[float, float, float]  # x [m], y [m], yaw [rad]
    goal_xy: tuple[float, float]  # point trials: the random target; object trials: approach point
    reachable: bool
    shortest_m: float | None  # reference shortest length [m]; None when there is no path
    object: str | None = None  # object trials: the object's name (in a home, "<room> <name>" where it repeats)

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, d: dict) -> "Trial":
        return cls(d["id"], d["scene"], d["kind"], int(d["start_index"]), tuple(d["start"]),
                   tuple(d["goal_xy"]), bool(d["reachable"]), d["shortest_m"], d.get("object"))


@dataclass
class SceneTrials:
    """All trials of one scene for one seed."""

    scene: str
    seed: int
    starts: list[tuple[float, float, float]]
    point: list[Trial]
    object: list[Trial]
    wall_margin_m: float = DEFAULT_INFLATION_M
    meta: dict = field(default_factory=dict)

    @property
    def unreachable_share(self) -> float:
        """Share of the paper's point trials (the first 600, however long the set) whose target is
        not reachable (the paper: 18.3 %)."""
        paper = self.point[: len(self.starts) * N_TARGETS]
        return sum(not t.reachable for t in paper) / len(paper) if paper else 0.0

    def to_json(self) -> dict:
        return {"format": FORMAT, "scene": self.scene, "seed": self.seed, "wall_margin_m": self.wall_margin_m,
                "starts": [list(s) for s in self.starts], "meta": self.meta,
                "point": [t.to_json() for t in self.point], "object": [t.to_json() for t in self.object]}

    @classmethod
    def from_json(cls, d: dict) -> "SceneTrials":
        if d.get("format") != FORMAT:
            raise UserError(f"trial file format {d.get('format')!r} is not {FORMAT}; regenerate it")
        return cls(d["scene"], int(d["seed"]), [tuple(s) for s in d["starts"]],
                   [Trial.from_json(t) for t in d["point"]], [Trial.from_json(t) for t in d["object"]],
                   float(d.get("wall_margin_m", DEFAULT_INFLATION_M)), d.get("meta", {}))

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        return write_atomic(path, json.dumps(self.to_json(), indent=1))  # never a half-written trial file

    @classmethod
    def load(cls, path: str | Path) -> "SceneTrials":
        try:
            return cls.from_json(json.loads(Path(path).read_text()))
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise UserError(f"{path}: cannot read trial file: {exc}") from None


def scene_rng(seed: int, scene: str, *parts: str | int) -> np.random.Generator:
    """An independent, stable random stream for (seed, scene, parts...)."""
    words = [int(seed), zlib.crc32(scene.encode())] + [p if isinstance(p, int) else zlib.crc32(p.encode())
                                                        for p in parts]
    return np.random.default_rng(words)


def start_region(scene: Scene, grid: OccupancyGrid) -> np.ndarray:
    """Boolean mask of the cells a start may use: reachable, and room to turn in place."""
    start_cell = grid.to_cell(scene.robot_start[:2])
    reach = reachable_mask(grid.cells, start_cell)
    if not reach.any():  # robot_start inside the inflation: take the largest free component
        free = np.argwhere(grid.cells == 0)
        best = max((reachable_mask(grid.cells, tuple(c)) for c in free[:: max(1, len(free) // 50)]),
                   key=lambda m: int(m.sum()))
        reach = best
    X, Y = cell_centres(grid)
    roomy = footprint.point_clearance(scene, X, Y) >= footprint.RADIUS_M + START_MARGIN_M
    region = reach & roomy
    return region if region.sum() >= N_STARTS else reach  # a room too small to turn in: any free cell


def farthest_point_starts(scene: Scene, grid: OccupancyGrid, ref: ReferencePlanner, n: int,
                          rng: np.random.Generator) -> list[tuple[float, float, float]]:
    """`n` start poses spread over the reachable free space (farthest-point sampling)."""
    cells = np.argwhere(start_region(scene, grid))
    xy = np.array([grid.to_world(c) for c in cells])
    xy = xy[ref._free_mask(xy)]  # vectorised is_free
    if len(xy) < n:
        raise UserError(f"scene '{scene.name}': only {len(xy)} free start cells, need {n}")
    chosen = [int(rng.integers(len(xy)))]
    d = np.linalg.norm(xy - xy[chosen[0]], axis=1)
    for _ in range(n - 1):
        k = int(np.argmax(d))
        chosen.append(k)
        d = np.minimum(d, np.linalg.norm(xy - xy[k], axis=1))
    yaws = rng.uniform(-math.pi, math.pi, size=n)
    return [(round(float(xy[k, 0]), 3), round(float(xy[k, 1]), 3), round(float(yaw), 4))
            for k, yaw in zip(chosen, yaws)]


def random_targets(scene: Scene, n: int, rng: np.random.Generator,
                   wall_margin_m: float = DEFAULT_INFLATION_M) -> list[tuple[float, float]]:
    """`n` uniform points [m] in the room shrunk by `wall_margin_m`, rounded to 1 cm."""
    xmin, ymin, xmax, ymax = scene.bounds
    m = wall_margin_m
    pts = rng.uniform([xmin + m, ymin + m], [xmax - m, ymax - m], size=(n, 2))
    return [(round(float(x), 2), round(float(y), 2)) for x, y in pts]


class ApproachPoints:
    """The point the conventional planner drives to for an object goal, from a start.

    Exactly `Navigator.plan_to(Target(obj=obj), start)[1]` (= `astar.plan(...).goal_used`: the
    reachable free cell nearest the footprint, ties broken by distance to the start), with the
    reachability mask computed once per start cell instead of once per query.
    """

    def __init__(self, grid: OccupancyGrid):
        self.grid = grid
        self.X, self.Y = cell_centres(grid)
        self._reach: dict[tuple[int, int], np.ndarray] = {}

    def __call__(self, obj: SceneObject, start_xy) -> tuple[float, float] | None:
        return self.to_distance(obj.distance_array, start_xy)

    def to_point(self, xy, start_xy) -> tuple[float, float] | None:
        """The reachable free point nearest `xy` (the planner's snapped goal)."""
        return self.to_distance(lambda X, Y: np.hypot(X - xy[0], Y - xy[1]), start_xy)

    def to_distance(self, distance, start_xy) -> tuple[float, float] | None:
        grid = self.grid
        cell = grid.to_cell(start_xy)
        if not grid.is_free(cell):  # plan() first escapes the inflation: let it do the work
            p = plan(grid, start_xy, goal_distance=distance)
            return tuple(p.goal_used) if p.ok else None
        if cell not in self._reach:
            self._reach[cell] = reachable_mask(grid.cells, cell)
        sx, sy = grid.to_world(cell)
        goal = snap_goal(grid, self._reach[cell], distance(self.X, self.Y), np.hypot(self.X - sx, self.Y - sy))
        return grid.to_world(goal) if goal is not None else None


def _length(ref: ReferencePlanner, a, b) -> float | None:
    length = ref.shortest_length(a, b)
    return round(length, 4) if math.isfinite(length) else None


def generate_trials(scene: Scene, seed: int = 0, n_starts: int = N_STARTS, n_targets: int = N_TARGETS,
                    wall_margin_m: float = DEFAULT_INFLATION_M, grid: OccupancyGrid | None = None,
                    ref: ReferencePlanner | None = None) -> SceneTrials:
    """Start poses, point trials (every start x every target) and object trials for one scene."""
    grid = grid or build_occupancy(scene)
    ref = ref or ReferencePlanner(scene, radius_m=DEFAULT_INFLATION_M)
    starts = farthest_point_starts(scene, grid, ref, n_starts, scene_rng(seed, scene.name, "starts"))
    targets = random_targets(scene, n_targets, scene_rng(seed, scene.name, "targets"), wall_margin_m)
    point = []
    for k in range(n_starts * n_targets):
        s, t = k % n_starts, k // n_starts
        start, target = starts[s], targets[t]
        length = _length(ref, start[:2], target)
        point.append(Trial(f"{scene.name}-p{k:03d}", scene.name, "point", s, start, target,
                           ref.is_free(*target) and length is not None, length))
    objs = scene.objects
    approach = ApproachPoints(grid)
    obj_trials = []
    for k in range(n_starts * len(objs)):
        s = k % n_starts
        obj = objs[(s + k // n_starts) % len(objs)]
        start = starts[s]
        goal = approach(obj, start[:2])
        length = _length(ref, start[:2], goal) if goal else None
        obj_trials.append(Trial(f"{scene.name}-o{k:03d}", scene.name, "object", s, start,
                                tuple(round(v, 4) for v in goal) if goal else (math.nan, math.nan),
                                goal is not None and length is not None, length, scene.label(obj)))
    return SceneTrials(scene.name, seed, starts, point, obj_trials, wall_margin_m,
                       {"n_starts": n_starts, "n_targets": n_targets, "inflation_m": grid.inflation_m,
                        "resolution_m": grid.resolution, "start_clearance_m": round(footprint.RADIUS_M + START_MARGIN_M, 4)})


def targets_for(point_trials: int) -> int:
    """The targets a scene's set needs for `point_trials` point trials: the paper's 60 (600 trials
    over 10 starts), or more for a longer run. More targets keep the first ones (the targets are
    one seeded stream, and trial k uses target k // N_STARTS), so a longer set begins with the
    paper's 600 trials, unchanged."""
    return max(N_TARGETS, -(-point_trials // N_STARTS))


def load_or_generate(scene: Scene, seed: int, folder: str | Path, n_targets: int = N_TARGETS, **kw) -> SceneTrials:
    """The saved trials of `scene` in `folder` (same seed), else generate and save them. A saved
    set with fewer than `n_targets` targets is extended (its own trials first, checked)."""
    path = Path(folder) / f"trials_{scene.name}.json"
    if path.exists():
        trials = SceneTrials.load(path)
        if trials.seed != seed or trials.scene != scene.name:
            raise UserError(f"{path} holds trials for seed {trials.seed}, not {seed}; "
                            "use another --out folder or the same --seed")
        if int(trials.meta.get("n_targets", N_TARGETS)) >= n_targets:
            return trials
        longer = generate_trials(scene, seed, n_targets=n_targets, **kw)
        if longer.point[: len(trials.point)] != trials.point or longer.object != trials.object:
            raise UserError(f"{path} does not hold the trials this code generates for seed {seed}; "
                            "use another --out folder")
        longer.save(path)
        return longer
    trials = generate_trials(scene, seed, n_targets=n_targets, **kw)
    trials.save(path)
    return trials
