"""Occupancy grid from a scene (the paper's Map section).

Cell (i, j) is row i (along y) and column j (along x); g_ij = 1 is an obstacle, 0 free space.
`world_to_grid` floors, `grid_to_world` returns the cell centre, so they round-trip on centres:

>>> world_to_grid((0.12, -0.03), 0.05, origin=(0.0, -0.1))
(1, 2)
>>> grid_to_world((1, 2), 0.05, origin=(0.0, -0.1))
(0.125, -0.025)
"""
from __future__ import annotations

import hashlib
import json
import math
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from llmnav_local.errors import UserError
from llmnav_local.fileio import write_atomic
from llmnav_local.robotics.scene import Scene

DEFAULT_RESOLUTION_M = 0.05
# Husky: 0.99 m x 0.67 m. Half its width (0.335 m) plus 0.115 m: the body swings out when it turns
# near a corner (0.40 m left it touching furniture corners in PyBullet). The planner treats
# the robot as a disc of this radius; turning in place sweeps more, which the controller avoids by
# driving along the path rather than spinning near furniture.
DEFAULT_INFLATION_M = 0.45
# In a doorway the planner may come this close to the frame: half the Husky's width (0.335 m) plus
# 2.5 cm, so 0.8 m doorways (the least a scene may have) pass. The band it applies in is short
# (DOORWAY_REACH_M past the opening), so outside it the full inflation of the jambs' corners leaves
# a funnel that makes the path meet the doorway head on, where the body's half-width is what counts.
DOORWAY_INFLATION_M = 0.36
DOORWAY_REACH_M = 0.3  # [m] the reduced inflation's band reaches this far into each room


def world_to_grid(pos, resolution: float = DEFAULT_RESOLUTION_M, origin=(0.0, 0.0)) -> tuple[int, int]:
    """World (x, y) [m] -> grid (i, j): i is the row (y), j the column (x)."""
    # math.floor of a float is an int already (called ~10^6 times a bench run: kept lean)
    return (math.floor((float(pos[1]) - origin[1]) / resolution + 1e-9),
            math.floor((float(pos[0]) - origin[0]) / resolution + 1e-9))


def grid_to_world(cell, resolution: float = DEFAULT_RESOLUTION_M, origin=(0.0, 0.0)) -> tuple[float, float]:
    """Grid (i, j) -> world (x, y) [m] of the cell centre."""
    i, j = cell
    return (round(origin[0] + (j + 0.5) * resolution, 9), round(origin[1] + (i + 0.5) * resolution, 9))


@dataclass
class OccupancyGrid:
    """A 2-D occupancy grid. `cells` is the inflated map the planner uses; `lethal` the raw one."""

    cells: np.ndarray  # uint8 (rows, cols): 1 obstacle or inflation, 0 free
    lethal: np.ndarray  # uint8 (rows, cols): 1 where a wall or furniture actually is
    resolution: float  # [m / cell]
    origin: tuple[float, float]  # world (x, y) [m] of the corner of cell (0, 0)
    inflation_m: float = DEFAULT_INFLATION_M
    doorway: np.ndarray | None = None  # bool (rows, cols): cells where DOORWAY_INFLATION_M applies
    doorway_inflation_m: float = DOORWAY_INFLATION_M
    doorways: tuple = ()  # a home's robotics.rooms.Doorway list: the robust planner lines its paths up with them

    @property
    def shape(self) -> tuple[int, int]:
        return self.cells.shape

    def to_cell(self, pos) -> tuple[int, int]:
        res, (ox, oy) = self.resolution, self.origin  # world_to_grid, inlined
        return (math.floor((float(pos[1]) - oy) / res + 1e-9), math.floor((float(pos[0]) - ox) / res + 1e-9))

    def to_cells(self, points) -> tuple[np.ndarray, np.ndarray]:
        """`to_cell` of an (n, 2) array of world points [m] at once (the same float operations,
        so the same cells): row and column index arrays."""
        P = np.asarray(points, dtype=float).reshape(-1, 2)
        res, (ox, oy) = self.resolution, self.origin
        return (np.floor((P[:, 1] - oy) / res + 1e-9).astype(np.int64),
                np.floor((P[:, 0] - ox) / res + 1e-9).astype(np.int64))

    def to_world(self, cell) -> tuple[float, float]:
        return grid_to_world(cell, self.resolution, self.origin)

    def in_bounds(self, cell) -> bool:
        rows, cols = self.cells.shape
        return 0 <= cell[0] < rows and 0 <= cell[1] < cols

    def is_free(self, cell) -> bool:
        return self.in_bounds(cell) and self.cells[cell] == 0

    @property
    def free_ratio(self) -> float:
        return float((self.cells == 0).mean())

    # --- the paper's two text forms -------------------------------------------------------
    def to_text_rows(self, max_cols: int = 64) -> str:
        """Rows of 0/1 (row 0 = lowest y printed last, so the text reads like a top-down map).

        Grids wider than `max_cols` are downsampled by blocks: a block is 1 if any cell is.
        """
        factor = max(1, math.ceil(self.cells.shape[1] / max_cols))
        rows, cols = self.cells.shape
        pad = np.zeros((math.ceil(rows / factor) * factor, math.ceil(cols / factor) * factor), np.uint8)
        pad[:rows, :cols] = self.cells
        blocks = pad.reshape(pad.shape[0] // factor, factor, pad.shape[1] // factor, factor).max(axis=(1, 3))
        return "\n".join("".join(str(v) for v in row) for row in blocks[::-1])

    def to_obstacle_code(self, max_cells: int | None = None) -> str:
        """`obstacles.append((i1, j1), ..., (in, jn))` over the lethal (uninflated) cells."""
        ij = np.argwhere(self.lethal == 1)
        if max_cells is not None:
            ij = ij[:max_cells]
        return "obstacles.append(" + ", ".join(f"({i}, {j})" for i, j in ij) + ")"

    # --- JSON export / import --------------------------------------------------------------
    def to_json(self) -> dict:
        rows, cols = self.cells.shape
        return {
            "resolution_m": self.resolution,
            "origin_m": list(self.origin),
            "rows": rows,
            "cols": cols,
            "inflation_m": self.inflation_m,
            # run-length rows keep the file small: "0x12,1x3,..."
            "cells": [_rle(r) for r in self.cells],
            "lethal": [_rle(r) for r in self.lethal],
            **({} if self.doorway is None else {"doorway_inflation_m": self.doorway_inflation_m,
                                                "doorway": [_rle(r) for r in self.doorway.astype(np.uint8)]}),
        }

    @classmethod
    def from_json(cls, data: dict) -> "OccupancyGrid":
        try:
            rows, cols = int(data["rows"]), int(data["cols"])
            cells = np.array([_unrle(r, cols) for r in data["cells"]], np.uint8)
            lethal = np.array([_unrle(r, cols) for r in data["lethal"]], np.uint8)
            if cells.shape != (rows, cols) or lethal.shape != (rows, cols):
                raise ValueError(f"expected {rows}x{cols} cells")
            doorway = None
            if "doorway" in data:
                doorway = np.array([_unrle(r, cols) for r in data["doorway"]], np.uint8).astype(bool)
                if doorway.shape != (rows, cols):
                    raise ValueError(f"expected {rows}x{cols} doorway cells")
            return cls(cells, lethal, float(data["resolution_m"]), tuple(map(float, data["origin_m"])),
                       float(data.get("inflation_m", DEFAULT_INFLATION_M)), doorway,
                       float(data.get("doorway_inflation_m", DOORWAY_INFLATION_M)))
        except (KeyError, ValueError, TypeError) as exc:
            raise UserError(f"not a grid map JSON: {exc}") from None

    def save(self, path: str | Path) -> Path:
        return write_atomic(Path(path), json.dumps(self.to_json()))  # whole or not at all, and named

    @classmethod
    def load(cls, path: str | Path) -> "OccupancyGrid":
        try:
            return cls.from_json(json.loads(Path(path).read_text()))
        except (OSError, json.JSONDecodeError) as exc:
            raise UserError(f"{path}: cannot read grid map: {exc}") from None


def _rle(row: np.ndarray) -> str:
    out, start = [], 0
    for k in range(1, len(row) + 1):
        if k == len(row) or row[k] != row[start]:
            out.append(f"{int(row[start])}x{k - start}")
            start = k
    return ",".join(out)


def _unrle(text: str, cols: int) -> list[int]:
    vals: list[int] = []
    for part in text.split(","):
        v, n = part.split("x")
        if v not in ("0", "1"):
            raise ValueError(f"cell value {v!r}")
        vals += [int(v)] * int(n)
    if len(vals) != cols:
        raise ValueError(f"row has {len(vals)} cells, expected {cols}")
    return vals


def disc_offsets(radius_cells: float) -> list[tuple[int, int]]:
    r = int(math.floor(radius_cells))
    return [(di, dj) for di in range(-r, r + 1) for dj in range(-r, r + 1) if di * di + dj * dj <= radius_cells ** 2]


def inflate(lethal: np.ndarray, radius_cells: float) -> np.ndarray:
    """Cells within `radius_cells` (centre to centre) of an obstacle cell become obstacles."""
    out = lethal.copy()
    rows, cols = lethal.shape
    for di, dj in disc_offsets(radius_cells):
        if di == 0 and dj == 0:
            continue
        src = lethal[max(0, -di):rows - max(0, di), max(0, -dj):cols - max(0, dj)]
        out[max(0, di):rows - max(0, -di), max(0, dj):cols - max(0, -dj)] |= src
    return out


def build_occupancy(scene: Scene, resolution: float = DEFAULT_RESOLUTION_M,
                    inflation_m: float = DEFAULT_INFLATION_M) -> OccupancyGrid:
    """Rasterise walls and furniture footprints, then inflate by `inflation_m`.

    The grid covers the interior plus one cell of wall on each side. A cell is lethal when its
    centre lies inside a footprint (furniture or a home's interior wall) or outside the interior.
    In a home's doorways (and DOORWAY_REACH_M beyond) the inflation is DOORWAY_INFLATION_M.
    """
    if not 0.005 <= resolution <= 0.5:
        raise UserError(f"resolution must be in [0.005, 0.5] m, got {resolution}")
    if not 0.0 <= inflation_m <= 2.0:
        raise UserError(f"inflation radius must be in [0, 2] m, got {inflation_m}")
    xmin, ymin, xmax, ymax = scene.bounds
    origin = (xmin - resolution, ymin - resolution)
    cols = int(math.ceil((xmax - xmin) / resolution)) + 2
    rows = int(math.ceil((ymax - ymin) / resolution)) + 2
    xs = origin[0] + (np.arange(cols) + 0.5) * resolution
    ys = origin[1] + (np.arange(rows) + 0.5) * resolution
    X, Y = np.meshgrid(xs, ys)
    lethal = ~((X > xmin) & (X < xmax) & (Y > ymin) & (Y < ymax))
    for obj in scene.obstacles:
        cx, cy = obj.centre
        # only the cells of the object's bounding box (one cell of slack) can be inside it; the
        # test per cell is the same as over the whole grid
        reach = math.hypot(obj.size[0], obj.size[1]) / 2 + resolution
        j0, j1 = np.searchsorted(xs, [cx - reach, cx + reach])
        i0, i1 = np.searchsorted(ys, [cy - reach, cy + reach])
        if i0 >= i1 or j0 >= j1:
            continue
        Xw, Yw, out = X[i0:i1, j0:j1], Y[i0:i1, j0:j1], lethal[i0:i1, j0:j1]
        if obj.shape == "cylinder":
            out |= (Xw - cx) ** 2 + (Yw - cy) ** 2 <= (obj.size[0] / 2) ** 2
        else:
            c, s = math.cos(math.radians(obj.yaw_deg)), math.sin(math.radians(obj.yaw_deg))
            lx, ly = c * (Xw - cx) + s * (Yw - cy), -s * (Xw - cx) + c * (Yw - cy)
            out |= (np.abs(lx) <= obj.size[0] / 2) & (np.abs(ly) <= obj.size[1] / 2)
    lethal = lethal.astype(np.uint8)
    cells = inflate(lethal, inflation_m / resolution)
    doorway = None
    if scene.doorways:
        doorway = np.zeros(lethal.shape, bool)
        for d in scene.doorways:
            x0, y0, x1, y1 = d.zone(DOORWAY_REACH_M)
            doorway |= (X > x0) & (X < x1) & (Y > y0) & (Y < y1)
        narrow = min(inflation_m, DOORWAY_INFLATION_M)
        cells = np.where(doorway, inflate(lethal, narrow / resolution), cells)
    return OccupancyGrid(cells, lethal, resolution, origin, inflation_m, doorway, doorways=tuple(scene.doorways))


# --- reachability: connected free regions, labelled once per distinct grid ----------------------

_LABELS: "OrderedDict[tuple, np.ndarray]" = OrderedDict()
_LABELS_KEPT = 32  # distinct grids remembered (a scene's map, its cost grid's blocked cells, ...)


def free_components(cells: np.ndarray) -> np.ndarray:
    """Label the 4-connected free regions (cells == 0) of a grid: int32 (rows, cols), 0 on
    occupied cells, 1.. one label per region.

    Works on runs of free cells per row (union-find over runs that overlap the previous row's), so
    it costs about one pass over the grid in numpy plus a loop over runs, not over cells. Results
    are cached by the grid's bytes: a scene's grid is labelled once per process however many
    plans use it. The returned array is shared: do not write to it.
    """
    occ = np.ascontiguousarray(cells != 0)
    key = (occ.shape, hashlib.blake2b(occ.tobytes(), digest_size=16).digest())
    hit = _LABELS.get(key)
    if hit is not None:
        _LABELS.move_to_end(key)
        return hit
    rows, cols = occ.shape
    free = ~occ
    # run starts/ends per row: where the padded row switches from occupied to free and back
    pad = np.zeros((rows, cols + 2), bool)
    pad[:, 1:-1] = free
    d = np.diff(pad.astype(np.int8), axis=1)
    si, sj = np.nonzero(d == 1)  # run start (row, col)
    ei, ej = np.nonzero(d == -1)  # run end, exclusive (row-major order matches the starts)
    n = len(si)
    parent = list(range(n))

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    row_first = np.searchsorted(si, np.arange(rows + 1))
    for r in range(1, rows):
        a0, a1 = int(row_first[r - 1]), int(row_first[r])  # runs of the previous row
        b0, b1 = a1, int(row_first[r + 1])
        a = a0
        for b in range(b0, b1):  # both rows' runs are sorted: a two-pointer sweep over overlaps
            while a < a1 and ej[a] <= sj[b]:
                a += 1
            k = a
            while k < a1 and sj[k] < ej[b]:
                ra, rb = find(k), find(b)
                if ra != rb:
                    parent[max(ra, rb)] = min(ra, rb)
                k += 1
    roots = {}
    labels = np.zeros((rows, cols), np.int32)
    for k in range(n):
        lab = roots.setdefault(find(k), len(roots) + 1)
        labels[si[k], sj[k]:ej[k]] = lab
    labels.setflags(write=False)
    _LABELS[key] = labels
    while len(_LABELS) > _LABELS_KEPT:
        _LABELS.popitem(last=False)
    return labels


def reachable_mask(cells: np.ndarray, start) -> np.ndarray:
    """Free cells connected to `start` (4-connected; a new bool array). Empty when start is occupied.

    4-connectivity gives exactly the components of the no-corner-cutting 8-connected graph: a
    legal diagonal move needs both orthogonal cells free, so it can be replaced by two moves.
    """
    labels = free_components(cells)
    lab = labels[int(start[0]), int(start[1])]
    if lab == 0:
        return np.zeros(labels.shape, bool)
    return labels == lab
