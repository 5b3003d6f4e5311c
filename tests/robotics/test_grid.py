"""Grid map: coordinate transforms, rasterisation, inflation, JSON and the paper's text forms."""
import json

import numpy as np
import pytest

from llmnav_local.errors import UserError
from llmnav_local.robotics.grid import OccupancyGrid, build_occupancy, grid_to_world, inflate, world_to_grid
from llmnav_local.robotics.scene import parse_scene

ROOM = {"name": "t", "size_m": [4.0, 3.0],
        "objects": [{"name": "box", "category": "x", "centre_m": [0.0, 0.0], "size_m": [1.0, 0.6, 0.5]}]}


@pytest.mark.parametrize("pos,res,origin,cell", [
    ((0.0, 0.0), 0.05, (0.0, 0.0), (0, 0)),
    ((0.12, -0.03), 0.05, (0.0, -0.1), (1, 2)),
    ((-1.0, 2.0), 0.1, (-2.0, 0.0), (20, 10)),
    ((0.049999, 0.05), 0.05, (0.0, 0.0), (1, 0)),
])
def test_world_to_grid_known(pos, res, origin, cell):
    assert world_to_grid(pos, res, origin) == cell


def test_grid_world_round_trip_on_centres():
    rng = np.random.default_rng(0)
    for _ in range(200):
        cell = tuple(int(v) for v in rng.integers(0, 300, 2))
        assert world_to_grid(grid_to_world(cell, 0.05, (-5, -4)), 0.05, (-5, -4)) == cell


def test_build_occupancy_marks_furniture_inflation_and_walls():
    g = build_occupancy(parse_scene(ROOM), 0.05, 0.40)
    assert g.shape == (62, 82)  # 3.0 / 0.05 + 2 border rows, 4.0 / 0.05 + 2 border columns
    centre = g.to_cell((0.0, 0.0))
    assert g.lethal[centre] == 1 and g.cells[centre] == 1
    near = g.to_cell((0.8, 0.0))  # 0.3 m from the box's right face: inflated, not lethal
    assert g.lethal[near] == 0 and g.cells[near] == 1
    far = g.to_cell((1.2, 0.0))  # 0.7 m away, 0.8 m from the wall
    assert g.cells[far] == 0
    assert g.cells[g.to_cell((1.75, 1.0))] == 1  # 0.25 m from the right wall
    assert g.lethal[0].all() and g.lethal[:, 0].all()  # the wall border


def test_inflate_is_a_disc():
    lethal = np.zeros((21, 21), np.uint8)
    lethal[10, 10] = 1
    out = inflate(lethal, 3.0)
    assert out.sum() == 29  # lattice points with di^2 + dj^2 <= 9
    assert out[10, 13] == 1 and out[12, 12] == 1 and out[12, 13] == 0


def test_json_round_trip(tmp_path):
    g = build_occupancy(parse_scene(ROOM))
    path = g.save(tmp_path / "map.json")
    back = OccupancyGrid.load(path)
    assert np.array_equal(back.cells, g.cells) and np.array_equal(back.lethal, g.lethal)
    assert back.origin == g.origin and back.resolution == g.resolution


def test_corrupt_json_is_a_clear_error(tmp_path):
    g = build_occupancy(parse_scene(ROOM)).to_json()
    g["cells"][3] = "0x5"
    (tmp_path / "bad.json").write_text(json.dumps(g))
    with pytest.raises(UserError, match="row has 5 cells, expected 82"):
        OccupancyGrid.load(tmp_path / "bad.json")


def test_text_rows_downsample_and_orientation():
    g = build_occupancy(parse_scene(ROOM))
    rows = g.to_text_rows(max_cols=41).splitlines()
    assert len(rows[0]) == 41 and len(rows) == 31  # 82 x 62 by blocks of 2
    assert set("".join(rows)) == {"0", "1"}
    assert rows[0] == "1" * 41 and rows[-1] == "1" * 41  # top and bottom walls
    full = g.to_text_rows(max_cols=1000).splitlines()
    assert full[::-1][5] == "".join(str(v) for v in g.cells[5])  # row 0 is printed last


def test_obstacle_code_lists_lethal_cells():
    g = build_occupancy(parse_scene(ROOM))
    code = g.to_obstacle_code()
    assert code.startswith("obstacles.append((0, 0), (0, 1)")
    assert code.count("(") - 1 == int(g.lethal.sum())


def test_bad_resolution_rejected():
    with pytest.raises(UserError, match="resolution must be in"):
        build_occupancy(parse_scene(ROOM), resolution=0.0)
