"""A*: optimal against an independent Dijkstra (networkx), no corner cutting, goal/start handling."""
import math

import networkx as nx
import numpy as np
import pytest

from llmnav_local.robotics.astar import a_star, get_neighbors, octile, path_cost, plan, reachable_mask
from llmnav_local.robotics.grid import build_occupancy


def reference_graph(cells):
    """The 8-connected no-corner-cutting graph, built without any code from llmnav_local."""
    rows, cols = cells.shape
    g = nx.Graph()
    for i in range(rows):
        for j in range(cols):
            if cells[i, j]:
                continue
            g.add_node((i, j))
            for di, dj in ((0, 1), (1, 0), (1, 1), (1, -1)):
                a, b = i + di, j + dj
                if not (0 <= a < rows and 0 <= b < cols) or cells[a, b]:
                    continue
                if di and dj:
                    if cells[i + di, j] or cells[i, j + dj]:
                        continue
                    g.add_edge((i, j), (a, b), weight=math.sqrt(2))
                else:
                    g.add_edge((i, j), (a, b), weight=1.0)
    return g


def assert_valid_path(path, cells, start, goal):
    assert path[0] == tuple(start) and path[-1] == tuple(goal)
    for (i, j), (a, b) in zip(path, path[1:]):
        assert max(abs(a - i), abs(b - j)) == 1, "consecutive cells must be neighbours"
        assert cells[a, b] == 0, "path enters an obstacle"
        if a != i and b != j:
            assert cells[a, j] == 0 and cells[i, b] == 0, "path cuts a corner"


def test_octile_known():
    assert octile((0, 0), (3, 5)) == pytest.approx(3 * math.sqrt(2) + 2)
    assert octile((2, 2), (2, 2)) == 0


def test_get_neighbors_no_corner_cutting():
    cells = np.zeros((3, 3), np.uint8)
    cells[0, 1] = 1  # blocks the moves up and the two upward diagonals
    n = {c for c, _ in get_neighbors((1, 1), cells)}
    assert n == {(1, 0), (1, 2), (2, 0), (2, 1), (2, 2)}
    cost = dict(get_neighbors((1, 1), cells))
    assert cost[(2, 2)] == pytest.approx(math.sqrt(2)) and cost[(2, 1)] == 1.0


@pytest.mark.parametrize("seed", range(60))
def test_random_grids_optimal(seed):
    rng = np.random.default_rng(seed)
    rows, cols = rng.integers(8, 30, 2)
    cells = (rng.random((rows, cols)) < rng.uniform(0.1, 0.4)).astype(np.uint8)
    free = np.argwhere(cells == 0)
    start, goal = (tuple(free[k]) for k in rng.choice(len(free), 2, replace=False))
    g = reference_graph(cells)
    path = a_star(cells, start, goal)
    if nx.has_path(g, start, goal):
        assert path, "A* missed a path the reference found"
        assert_valid_path(path, cells, start, goal)
        assert path_cost(path) == pytest.approx(nx.dijkstra_path_length(g, start, goal), abs=1e-9)
    else:
        assert path == []


def test_scene_grids_optimal(any_scene):
    grid = build_occupancy(any_scene)
    g = reference_graph(grid.cells)
    rng = np.random.default_rng(1)
    free = np.argwhere(grid.cells == 0)
    for _ in range(3):
        start, goal = (tuple(int(v) for v in free[k]) for k in rng.choice(len(free), 2, replace=False))
        path = a_star(grid.cells, start, goal)
        assert_valid_path(path, grid.cells, start, goal)
        assert path_cost(path) == pytest.approx(nx.dijkstra_path_length(g, start, goal), abs=1e-9)


def test_unreachable_is_empty():
    cells = np.zeros((5, 5), np.uint8)
    cells[:, 2] = 1
    assert a_star(cells, (0, 0), (4, 4)) == []


def test_diagonal_wall_blocks_corner_cutting():
    cells = np.zeros((2, 2), np.uint8)
    cells[0, 1] = cells[1, 0] = 1
    assert a_star(cells, (0, 0), (1, 1)) == []
    assert not reachable_mask(cells, (0, 0))[1, 1]


def test_goal_inside_furniture_snaps_to_nearest_reachable(any_scene):
    grid = build_occupancy(any_scene)
    obj = any_scene.objects[0]
    p = plan(grid, any_scene.robot_start[:2], obj.centre)
    assert p.ok and p.goal_snapped
    assert grid.cells[p.cells[-1]] == 0
    assert "moved" in p.notes[-1]
    # the snapped goal is the nearest reachable free cell: no reachable free cell is closer
    reach = reachable_mask(grid.cells, p.cells[0])
    d_used = math.dist(p.goal_used, obj.centre)
    ij = np.argwhere(reach)
    xs = grid.origin[0] + (ij[:, 1] + 0.5) * grid.resolution
    ys = grid.origin[1] + (ij[:, 0] + 0.5) * grid.resolution
    assert d_used <= np.hypot(xs - obj.centre[0], ys - obj.centre[1]).min() + 1e-9


def test_start_inside_inflation_still_plans(any_scene):
    grid = build_occupancy(any_scene)
    obj = any_scene.objects[0]
    # a point 0.2 m outside the object's footprint: inside the 0.40 m inflation
    X, Y = np.meshgrid(np.linspace(*any_scene.bounds[::2], 200), np.linspace(*any_scene.bounds[1::2], 200))
    d = obj.distance_array(X, Y)
    k = np.argmin(np.abs(d - 0.2))
    start = (float(X.flat[k]), float(Y.flat[k]))
    assert grid.cells[grid.to_cell(start)] == 1
    p = plan(grid, start, any_scene.robot_start[:2])
    assert p.ok and p.start_escaped
    assert p.cells[0] == grid.to_cell(start)
    assert all(grid.cells[c] == 0 for c in p.cells[-5:])
