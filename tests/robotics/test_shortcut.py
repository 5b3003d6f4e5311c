"""Path shortening: 5-step look-ahead, straight segments stay free, endpoints kept."""
import numpy as np
import pytest

from llmnav_local.robotics.astar import a_star, plan
from llmnav_local.robotics.grid import build_occupancy
from llmnav_local.robotics.shortcut import line_is_free, reduction, segment_cells, shorten_path


def test_segment_cells_known():
    assert segment_cells((0, 0), (0, 3)) == [(0, 0), (0, 1), (0, 2), (0, 3)]
    # an exact diagonal passes through cell corners and touches both side cells
    assert set(segment_cells((0, 0), (2, 2))) >= {(0, 0), (1, 1), (2, 2), (0, 1), (1, 0)}


def test_line_blocked_by_corner():
    cells = np.zeros((3, 3), np.uint8)
    cells[1, 0] = 1
    assert not line_is_free(cells, (0, 0), (2, 2))
    assert line_is_free(cells, (0, 1), (2, 1))


def test_straight_corridor_keeps_every_fifth():
    cells = np.zeros((3, 21), np.uint8)
    path = [(1, j) for j in range(21)]
    short = shorten_path(path, cells)
    assert short == [(1, 0), (1, 5), (1, 10), (1, 15), (1, 20)]
    assert reduction(path, short) == pytest.approx(1 - 5 / 21)


def test_shortened_scene_paths_are_free(any_scene):
    grid = build_occupancy(any_scene)
    rng = np.random.default_rng(3)
    free = np.argwhere(grid.cells == 0)
    for _ in range(10):
        s, g = (tuple(int(v) for v in free[k]) for k in rng.choice(len(free), 2, replace=False))
        path = a_star(grid.cells, s, g)
        short = shorten_path(path, grid.cells)
        assert short[0] == path[0] and short[-1] == path[-1]
        assert [c for c in path if c in set(short)] == short  # an ordered subset
        for a, b in zip(short, short[1:]):
            assert line_is_free(grid.cells, a, b)
            assert path.index(b) - path.index(a) <= 5


def test_start_in_inflation_may_leave_it(any_scene):
    grid = build_occupancy(any_scene)
    obj = any_scene.objects[0]
    p = plan(grid, (obj.centre[0], obj.centre[1] + obj.size[1] / 2 + 0.15), any_scene.robot_start[:2])
    if p.start_escaped:
        short = shorten_path(p.cells, grid.cells)
        assert short[0] == p.cells[0] and short[-1] == p.cells[-1]
