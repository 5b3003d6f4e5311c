"""Known answers for the continuous-space shortest-path reference (visibility graph)."""
from __future__ import annotations

import math
import random

import networkx as nx
import numpy as np
import pytest

from llmnav_local.bench.reference import ReferencePlanner
from llmnav_local.robotics.scene import parse_scene

R = 0.40  # robot radius [m]


def box(name, centre, size, yaw=0.0):
    return {"name": name, "category": "furniture", "shape": "box", "centre_m": list(centre),
            "size_m": [size[0], size[1], 0.5], "yaw_deg": yaw}


def cyl(name, centre, diameter):
    return {"name": name, "category": "furniture", "shape": "cylinder", "centre_m": list(centre),
            "size_m": [diameter, diameter, 0.5]}


def scene(objects, size=(10.0, 8.0)):
    return parse_scene({"name": "test", "size_m": list(size), "objects": objects})


def random_scene(seed, n=10, size=(10.0, 8.0)):
    rng = random.Random(seed)
    objs = []
    while len(objs) < n:
        w, h = rng.uniform(0.3, 1.5), rng.uniform(0.3, 1.5)
        c = (rng.uniform(-size[0] / 2 + 0.8, size[0] / 2 - 0.8),
             rng.uniform(-size[1] / 2 + 0.8, size[1] / 2 - 0.8))
        if rng.random() < 0.2:
            objs.append(cyl(f"obj{len(objs)}", c, min(w, h)))
        else:
            objs.append(box(f"obj{len(objs)}", c, (w, h), rng.uniform(0, 90)))
    return scene(objs, size)


def random_point(rng, sc):
    return (rng.uniform(-sc.width / 2, sc.width / 2), rng.uniform(-sc.depth / 2, sc.depth / 2))


def path_length(path):
    return sum(math.dist(a, b) for a, b in zip(path, path[1:]))


# ---- known answers ------------------------------------------------------------------------

def test_empty_room_is_straight_line():
    # parse_scene needs one object: a small one tucked into a far corner, out of the way
    sc = scene([box("stool", (4.9, 3.9), (0.1, 0.1))])
    rp = ReferencePlanner(sc, radius_m=R)
    s, g = (-3.0, -2.0), (3.0, 1.5)
    assert rp.shortest_length(s, g) == pytest.approx(math.dist(s, g), rel=1e-12)
    assert rp.shortest_path(s, g) == [s, g]
    assert rp.shortest_length(s, s) == 0.0


def test_box_detour_matches_tangent_plus_arc():
    a, b = 1.0, 0.6  # box size [m], centred on the origin
    sc = scene([box("table", (0.0, 0.0), (a, b))])
    rp = ReferencePlanner(sc, radius_m=R)
    s, g = (-3.0, 0.0), (3.0, 0.0)
    # Exact: tangent from S to the arc of radius R around the corner C=(-a/2, b/2), the arc up to
    # the flat top (angle 90°), the top edge of length a, and the mirror image on the right.
    cx, cy = -a / 2, b / 2
    d = math.hypot(s[0] - cx, s[1] - cy)
    alpha = math.atan2(s[1] - cy, s[0] - cx) % (2 * math.pi)  # direction C -> S
    beta = math.acos(R / d)  # angle at C between C->S and C->tangent point
    tangent_angle = alpha - beta
    assert math.pi / 2 <= tangent_angle <= math.pi  # tangent point lies on the corner arc
    exact = 2 * (math.sqrt(d * d - R * R) + R * (tangent_angle - math.pi / 2)) + a
    got = rp.shortest_length(s, g)
    assert exact <= got <= exact * 1.01
    assert got > math.dist(s, g)


def test_cylinder_detour_matches_tangent_plus_arc():
    sc = scene([cyl("plant", (0.0, 0.0), 0.6)])
    rp = ReferencePlanner(sc, radius_m=R)
    s, g = (-3.0, 0.0), (3.0, 0.0)
    rho, d = 0.3 + R, 3.0
    beta = math.acos(rho / d)
    exact = 2 * math.sqrt(d * d - rho * rho) + rho * (math.pi - 2 * beta)
    got = rp.shortest_length(s, g)
    assert exact <= got <= exact * 1.01


def test_enclosed_goal_is_unreachable():
    # four walls of a closed 2.4 m pen around the origin; the grown walls overlap at the corners
    ring = [box("wall n", (0.0, 1.2), (2.6, 0.2)), box("wall s", (0.0, -1.2), (2.6, 0.2)),
            box("wall e", (1.2, 0.0), (0.2, 2.6)), box("wall w", (-1.2, 0.0), (0.2, 2.6))]
    rp = ReferencePlanner(scene(ring), radius_m=R)
    assert rp.is_free(0.0, 0.0)
    assert rp.shortest_length((-4.0, -3.0), (0.0, 0.0)) == math.inf
    assert rp.shortest_path((-4.0, -3.0), (0.0, 0.0)) == []
    assert rp.shortest_length((0.0, 0.0), (-4.0, -3.0)) == math.inf
    # inside the pen and outside it everything is still connected
    assert rp.shortest_length((0.1, 0.1), (-0.2, 0.3)) == pytest.approx(math.hypot(0.3, 0.2))
    assert math.isfinite(rp.shortest_length((-4.0, -3.0), (4.0, 3.0)))


def test_overlapping_obstacles_drop_hidden_vertices():
    # an L of two overlapping boxes: vertices of one inside the other must not become nodes
    sc = scene([box("desk", (0.0, 0.0), (2.0, 0.5)), box("shelf", (0.8, 0.8), (0.5, 2.0))])
    rp = ReferencePlanner(sc, radius_m=R)
    for x, y in rp.nodes:
        assert all(o.distance_to(x, y) >= R - 1e-9 for o in sc.objects)
    path = rp.shortest_path((0.0, 2.5), (0.0, -2.0))
    assert path and path_length(path) > 4.5
    assert_path_clear(sc, path)


def test_nearest_free_moves_out_of_obstacles_and_walls():
    sc = scene([box("table", (0.0, 0.0), (1.0, 0.6))])
    rp = ReferencePlanner(sc, radius_m=R)
    assert not rp.is_free(0.0, 0.2)
    assert rp.nearest_free(0.0, 0.2) == pytest.approx((0.0, 0.3 + R), abs=1e-9)
    assert rp.nearest_free(4.9, 0.0) == pytest.approx((5.0 - R, 0.0), abs=1e-9)
    assert rp.nearest_free(1.0, 2.0) == (1.0, 2.0)
    path = rp.shortest_path((0.0, 0.2), (0.0, 3.0))
    assert path[0] == pytest.approx((0.0, 0.3 + R), abs=1e-9)
    assert rp.shortest_length((0.0, 0.2), (0.0, 3.0)) == pytest.approx(3.0 - 0.3 - R, abs=1e-9)


def test_nearest_free_in_a_notch_between_overlapping_obstacles():
    # two discs whose grown circles overlap; a point between their centres is in both, and the
    # nearest free point is where the grown boundaries cross (above or below the gap)
    sc = scene([cyl("pot a", (-0.5, 0.0), 0.4), cyl("pot b", (0.5, 0.0), 0.4)])
    rp = ReferencePlanner(sc, radius_m=R)
    x, y = rp.nearest_free(0.0, 0.05)
    assert rp.is_free(x, y)
    rho = 0.2 + R
    assert abs(x) < 1e-6 and y == pytest.approx(math.sqrt(rho * rho - 0.25), rel=0.02)


def test_bad_radius_rejected():
    with pytest.raises(ValueError, match="radius_m"):
        ReferencePlanner(scene([box("table", (0, 0), (1, 1))]), radius_m=-0.1)


# ---- properties on random scenes ----------------------------------------------------------

def assert_path_clear(sc, path, step_m=0.01):
    x0, y0, x1, y1 = sc.bounds
    for a, b in zip(path, path[1:]):
        k = max(2, int(math.dist(a, b) / step_m) + 1)
        for t in np.linspace(0.0, 1.0, k):
            x, y = a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])
            assert x0 + R - 1e-6 <= x <= x1 - R + 1e-6 and y0 + R - 1e-6 <= y <= y1 - R + 1e-6
            for o in sc.objects:
                assert o.distance_to(x, y) >= R - 1e-6, (o.name, x, y)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_paths_clear_and_never_shorter_than_straight_line(seed):
    sc = random_scene(seed)
    rp = ReferencePlanner(sc, radius_m=R)
    rng = random.Random(100 + seed)
    found = 0
    for _ in range(40):
        s, g = random_point(rng, sc), random_point(rng, sc)
        path = rp.shortest_path(s, g)
        length = rp.shortest_length(s, g)
        if not path:
            assert length == math.inf
            continue
        found += 1
        assert path[0] == pytest.approx(rp.nearest_free(*s))
        assert path[-1] == pytest.approx(rp.nearest_free(*g))
        assert length == pytest.approx(path_length(path), rel=1e-9, abs=1e-12)
        assert length >= math.dist(path[0], path[-1]) - 1e-12
        assert_path_clear(sc, path)
    assert found >= 20


@pytest.mark.parametrize("seed", [3, 4])
def test_symmetry_and_triangle_inequality(seed):
    sc = random_scene(seed)
    rp = ReferencePlanner(sc, radius_m=R)
    rng = random.Random(200 + seed)
    for _ in range(30):
        a, b, c = (random_point(rng, sc) for _ in range(3))
        ab, ba = rp.shortest_length(a, b), rp.shortest_length(b, a)
        assert ab == pytest.approx(ba, rel=1e-9, abs=1e-12)
        ac, bc = rp.shortest_length(a, c), rp.shortest_length(b, c)
        if math.isfinite(ab) and math.isfinite(bc):
            assert ac <= ab + bc + 1e-9


def test_not_longer_than_fine_grid_and_grid_within_9_percent():
    # a small room with overlapping boxes and a cylinder; 8-connected grid at 0.02 m over the
    # EXACT inflated region (SceneObject.distance_to), no corner cutting, Dijkstra via networkx
    sc = scene([box("sofa", (-0.3, 0.2), (1.2, 0.4), yaw=20.0),
                box("side table", (0.45, 0.0), (0.3, 0.6)),
                cyl("lamp", (-0.9, -0.7), 0.3)], size=(4.0, 3.0))
    res = 0.02
    x0, y0, x1, y1 = sc.bounds
    nx_, ny_ = round(sc.width / res), round(sc.depth / res)

    def centre(i, j):
        return x0 + (i + 0.5) * res, y0 + (j + 0.5) * res

    def cell(x, y):
        return int((x - x0) / res), int((y - y0) / res)

    free = np.zeros((nx_, ny_), dtype=bool)
    for i in range(nx_):
        for j in range(ny_):
            x, y = centre(i, j)
            free[i, j] = (x0 + R <= x <= x1 - R and y0 + R <= y <= y1 - R
                          and all(o.distance_to(x, y) > R for o in sc.objects))
    g = nx.Graph()
    for i in range(nx_):
        for j in range(ny_):
            if not free[i, j]:
                continue
            for di, dj in ((1, 0), (0, 1), (1, 1), (1, -1)):
                a, b = i + di, j + dj
                if not (0 <= a < nx_ and 0 <= b < ny_ and free[a, b]):
                    continue
                if di and dj and not (free[i + di, j] and free[i, j + dj]):
                    continue
                g.add_edge((i, j), (a, b), weight=res * math.hypot(di, dj))
    rp = ReferencePlanner(sc, radius_m=R)
    pairs = [((-1.5, -1.0), (1.5, 1.0)), ((-1.5, 1.0), (1.5, -1.0)), ((0.0, -1.0), (0.0, 1.0)),
             ((-1.5, 0.0), (1.5, 0.3))]
    for s_xy, g_xy in pairs:
        sa, ga = cell(*s_xy), cell(*g_xy)
        assert free[sa] and free[ga]
        grid = nx.dijkstra_path_length(g, sa, ga, weight="weight")
        ref = rp.shortest_length(centre(*sa), centre(*ga))
        assert ref > math.dist(centre(*sa), centre(*ga)) + 1e-3  # the pair needs a detour
        assert ref <= grid <= ref * 1.09, (sa, ga, ref, grid)
        assert_path_clear(sc, rp.shortest_path(centre(*sa), centre(*ga)))
