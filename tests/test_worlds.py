"""The bundled obstacle worlds: clear start and goal, a way through, and each world's shape.

Geometry only, in NumPy: no planning.
"""

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from helpers import flood_reaches

from jaxnav import scenarios

WORLDS = ("wall-detour", "slalom", "corridor", "reverse-bay", "clutter")
ROOT = Path(__file__).resolve().parents[1]


def _geometry(name):
    s = scenarios.load(name)
    obs = np.asarray(s.obstacles, float)
    radii = np.asarray(s.obstacle_radii, float)
    return s, obs, radii, float(s.vehicle_radius)


def _segment_distance(points, a, b):
    """Distance from each of ``points`` (M, 2) to the segment from ``a`` to ``b``."""
    ab = b - a
    t = np.clip((points - a) @ ab / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(points - (a + t[:, None] * ab), axis=1)


def _reachable(s, inflate, cell=0.05):
    """Whether a disk of radius ``inflate`` reaches the goal from the start inside the map.

    4-connected flood fill on a grid of ``cell`` over ``s.bounds``; a cell is free when its
    centre is farther than ``radius + inflate`` from every obstacle centre.
    """
    xmin, xmax, ymin, ymax = s.bounds
    xs, ys = np.arange(xmin, xmax, cell), np.arange(ymin, ymax, cell)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    free = np.ones(gx.shape, bool)
    for (ox, oy), r in zip(np.asarray(s.obstacles), np.asarray(s.obstacle_radii), strict=True):
        free &= (gx - ox) ** 2 + (gy - oy) ** 2 > (r + inflate) ** 2

    def cell_of(pose):
        return np.argmin(np.abs(xs - float(pose[0]))), np.argmin(np.abs(ys - float(pose[1])))

    return flood_reaches(free, cell_of(s.start), cell_of(s.goal))


def _walls(obs, radii, vehicle_radius):
    """Split the points, in file order, into walls: runs whose neighbours leave no gap.

    Two consecutive points belong to one wall when the gap between their disks is narrower
    than the vehicle's diameter.
    """
    gap = np.linalg.norm(np.diff(obs, axis=0), axis=1) - radii[:-1] - radii[1:]
    breaks = np.flatnonzero(gap >= 2 * vehicle_radius) + 1
    return np.split(obs, breaks)


@pytest.mark.parametrize("name", WORLDS)
def test_world_is_well_formed(name):
    s, obs, _, _ = _geometry(name)
    assert s.name == name
    np.testing.assert_allclose(np.sqrt(np.diag(np.asarray(s.start_cov))), 0.1)
    np.testing.assert_allclose(np.sqrt(np.diag(np.asarray(s.Q))), 0.1)
    np.testing.assert_allclose(np.sqrt(np.diag(np.asarray(s.R))), 0.1)
    assert float(s.goal_eps) == pytest.approx(0.09)
    assert float(s.v_max) == float(s.omega_max) == 1.0
    xmin, xmax, ymin, ymax = s.bounds
    assert 10 <= max(xmax - xmin, ymax - ymin) <= 20
    inside = np.concatenate([obs, [s.start[:2], s.goal[:2]]])
    lo, hi = inside.min(axis=0), inside.max(axis=0)
    assert lo[0] - xmin >= 0.99 and xmax - hi[0] >= 0.99  # about 1 m margin all round
    assert lo[1] - ymin >= 0.99 and ymax - hi[1] >= 0.99


@pytest.mark.parametrize("name", WORLDS)
def test_start_and_goal_are_clear(name):
    s, obs, radii, rv = _geometry(name)
    for pose in (s.start, s.goal):
        clearance = np.linalg.norm(obs - np.asarray(pose[:2]), axis=1) - radii - rv
        assert clearance.min() >= 0.4


@pytest.mark.parametrize("name", WORLDS)
def test_a_way_exists_with_margin(name):
    s, _, _, rv = _geometry(name)
    assert _reachable(s, rv + 0.3)


def test_clutter_is_dense_but_passable():
    s, obs, radii, rv = _geometry("clutter")
    assert _reachable(s, rv + 0.5)  # a way with 0.5 m clearance
    assert not _reachable(s, rv + 0.8)  # but none with 0.8 m
    a, b = np.asarray(s.start[:2]), np.asarray(s.goal[:2])
    assert np.any(_segment_distance(obs, a, b) < radii + rv)


@pytest.mark.parametrize(
    ("name", "walls"), [("wall-detour", 1), ("slalom", 2), ("corridor", 1), ("reverse-bay", 1)]
)
def test_walls_have_no_gaps(name, walls):
    _, obs, radii, rv = _geometry(name)
    found = _walls(obs, radii, rv)
    assert len(found) == walls  # every neighbour gap within a wall is narrower than the car
    assert all(len(wall) > 10 for wall in found)


@pytest.mark.parametrize("name", ["wall-detour", "slalom"])
def test_walls_block_the_straight_line(name):
    s, obs, radii, rv = _geometry(name)
    a, b = np.asarray(s.start[:2]), np.asarray(s.goal[:2])
    assert np.any(_segment_distance(obs, a, b) < radii)
    for wall in _walls(obs, radii, rv):  # each wall crosses it
        assert np.any(_segment_distance(wall, a, b) < radii.max())


def test_reverse_bay_goal_faces_out_of_the_bay():
    s, obs, radii, rv = _geometry("reverse-bay")
    goal = np.asarray(s.goal[:2])
    yaw = float(s.goal[2])
    forward = np.array([np.cos(yaw), np.sin(yaw)])
    left = np.array([-forward[1], forward[0]])

    def blocked(direction, reach):
        return np.any(_segment_distance(obs, goal, goal + reach * direction) < radii + rv)

    assert not blocked(forward, 5.0)  # ahead of the goal: the open side, and out
    assert blocked(-forward, 3.0) and blocked(left, 3.0) and blocked(-left, 3.0)
    assert (np.asarray(s.start[:2]) - goal) @ forward > 3  # the bay opens towards the start


def test_clutter_file_is_its_generator_output():
    path = ROOT / "experiments" / "make_clutter_world.py"
    spec = importlib.util.spec_from_file_location("make_clutter_world", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    points, radii = module.clutter_obstacles()
    s, obs, obs_radii, _ = _geometry("clutter")
    np.testing.assert_array_equal(obs, points)
    np.testing.assert_array_equal(obs_radii, radii)
    assert module.OUT.read_text() == module.world_toml()
    assert np.all((radii >= 0.1) & (radii <= 0.3))
    for pose in (s.start, s.goal):
        gaps = np.linalg.norm(points - np.asarray(pose[:2]), axis=1) - radii - module.VEHICLE_RADIUS
        assert gaps.min() >= 0.6
