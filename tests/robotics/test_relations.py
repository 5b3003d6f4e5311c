"""Places named by relations to objects: known answers on a box seen from fixed viewpoints."""
import math

import pytest

from llmnav_local.robotics.relations import CLEARANCE_M, half_extent, relation_point, split_relation
from llmnav_local.robotics.scene import SceneObject

BED = SceneObject("bed", ("mattress",), "furniture", "box", (2.0, 0.0), (2.0, 1.0, 0.5))  # 2 m along x, 1 m along y
LAMP = SceneObject("lamp", (), "light", "cylinder", (0.0, 3.0), (0.4, 0.4, 1.5))


@pytest.mark.parametrize("relation, viewer, expected", [
    ("in front of", (0.0, 0.0), (2.0 - 1.0 - CLEARANCE_M, 0.0)),  # between the viewer and the bed
    ("behind", (0.0, 0.0), (2.0 + 1.0 + CLEARANCE_M, 0.0)),
    ("left of", (0.0, 0.0), (2.0, 0.5 + CLEARANCE_M)),  # looking along +x, left is +y
    ("right of", (0.0, 0.0), (2.0, -0.5 - CLEARANCE_M)),
    ("left of", (4.0, 0.0), (2.0, -0.5 - CLEARANCE_M)),  # from the other side, left and right swap
    ("in front of", (2.0, -3.0), (2.0, -0.5 - CLEARANCE_M)),  # seen from below, the long side faces the viewer
])
def test_one_object_relations_are_seen_from_the_viewer(relation, viewer, expected):
    x, y = relation_point(relation, BED, viewer_xy=viewer)
    assert math.dist((x, y), expected) < 1e-3


def test_between_is_the_midpoint_of_the_centres():
    assert relation_point("between", BED, LAMP, viewer_xy=(9.0, 9.0)) == (1.0, 1.5)
    with pytest.raises(ValueError, match="needs two objects"):
        relation_point("between", BED, viewer_xy=(0.0, 0.0))
    with pytest.raises(ValueError, match="unknown relation 'under'"):
        relation_point("under", BED, viewer_xy=(0.0, 0.0))


def test_half_extent_of_a_rotated_box_and_a_cylinder():
    turned = SceneObject("bed", (), "furniture", "box", (0.0, 0.0), (2.0, 1.0, 0.5), yaw_deg=90.0)
    assert half_extent(turned, 1.0, 0.0) == pytest.approx(0.5)  # its long side now runs along y
    assert half_extent(LAMP, 0.6, 0.8) == pytest.approx(0.2)


@pytest.mark.parametrize("text, parsed", [
    ("between the sofa and the tv", ("between", "sofa", "tv")),
    ("the space between sofa and the tv stand.", ("between", "sofa", "tv stand")),
    ("left of the bed", ("left of", "bed", None)),
    ("space in front of the fridge", ("in front of", "fridge", None)),
    ("fridge", None),
    ("1.2, -0.5", None),
    ("between the sofa", None),  # "between" needs "and"
])
def test_split_relation(text, parsed):
    assert split_relation(text) == parsed
