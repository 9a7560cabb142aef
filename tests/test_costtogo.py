"""The cost-to-go table (jaxnav.costtogo): Reeds-Shepp on an empty map, +inf where nothing
leads to the goal, greedy descent, reverse-only worlds, dtypes, and refusals.

Tables here share two lattice shapes (an open 10 m square and the bundled worlds at their
own bounds), so the sweeps compile a few times only.
"""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxnav
from jaxnav import costtogo as ctg
from jaxnav import reeds_shepp as rs

STD = dict(start_std=[0.1] * 3, actuator_std=[0.1] * 2, sensor_std=[0.1] * 3)
LATTICE = ctg.Lattice()
BOXES = ((-5.0, 5.0, -5.0, 5.0), (-5.1, 5.05, -4.9, 5.0))  # 51 x 51 and 51 x 50 points


def _open(goal=(0.0, 0.0, 0.0), obstacles=(), vehicle_radius=0.1):
    return jaxnav.scenarios.make_scenario(
        [-3.0, -3.0, 0.0], list(goal), goal_eps=0.09, obstacles=obstacles,
        vehicle_radius=vehicle_radius, bounds=(-5.0, 5.0, -5.0, 5.0), **STD,
    )  # fmt: skip


_lookup_many = jax.jit(jax.vmap(ctg.lookup, in_axes=(None, 0)))


def _values(table, poses):
    return np.asarray(_lookup_many(table, jnp.asarray(poses)))


@pytest.fixture(scope="module")
def open_table():
    return ctg.build(_open())


def _goal_set_distance(poses, table, lattice, rng):
    """Least Reeds-Shepp time from each pose to samples of the table's own goal set."""
    cell = float(table.cell)
    radius = max(0.3 - cell, 0.75 * cell)  # as the lattice's goal set (module docstring)
    half_bin = math.pi / lattice.headings
    # headings of the goal bins: within tolerance, rounded to bins
    bins = np.arange(lattice.headings) * 2 * half_bin
    bins = np.angle(np.exp(1j * bins))
    bins = bins[np.abs(bins) <= lattice.heading_tolerance]
    n = 400
    rr, aa = radius * np.sqrt(rng.uniform(0, 1, n)), rng.uniform(0, 2 * np.pi, n)
    goals = np.c_[rr * np.cos(aa), rr * np.sin(aa), rng.choice(bins, n)]

    @jax.jit
    def least(p):
        return jnp.min(jax.vmap(lambda g: rs.distance(p, g, 1.0))(jnp.asarray(goals)))

    return np.asarray(jax.vmap(least)(jnp.asarray(poses)))


def test_empty_map_is_reeds_shepp_within_the_discretisation(open_table):
    # Bound tested: 0 <= V - D <= 3 (cell + r Δ) / v_max, D the Reeds-Shepp time to the
    # lattice's goal set (V over-estimates: a semi-Lagrangian scheme's interpolation).
    rng = np.random.default_rng(0)
    poses = np.c_[rng.uniform(-3, 3, (200, 2)), rng.uniform(-np.pi, np.pi, 200)]
    d = _goal_set_distance(poses, open_table, LATTICE, rng)
    v = _values(open_table, poses)
    bound = 3 * (float(open_table.cell) + 2 * math.pi / LATTICE.headings)
    assert np.all(np.isfinite(v))
    assert np.min(v - d) >= -0.05
    assert np.max(v - d) <= bound
    # and it is a distance: far poses cost more than near ones
    assert np.corrcoef(v, d)[0, 1] > 0.98


def test_values_are_finite_or_inf_never_nan_and_zero_only_in_the_goal_area(open_table):
    values = np.asarray(open_table.values)
    assert not np.any(np.isnan(values))
    assert np.all(values[np.isfinite(values)] >= 0)
    at_goal = ctg.lookup(open_table, jnp.zeros(3))
    assert float(at_goal) == 0.0
    assert float(ctg.lookup(open_table, jnp.array([0.6, 0.0, 0.0]))) > 0


def test_outside_the_lattice_adds_the_distance_at_v_max(open_table):
    edge = float(open_table.origin[0]) + float(open_table.cell) * (open_table.values.shape[1] - 1)
    inside = float(ctg.lookup(open_table, jnp.array([edge, 0.0, math.pi])))
    outside = float(ctg.lookup(open_table, jnp.array([edge + 3.0, 0.0, math.pi])))
    assert outside == pytest.approx(inside + 3.0, rel=1e-6)


def test_the_lattice_covers_the_map_on_its_grid_in_sides_of_a_multiple_of_16(open_table):
    # the map (-5, 5) at cell 0.2 has 51 points a side; the lattice 64, 6 cells before it
    cell, origin = float(open_table.cell), np.asarray(open_table.origin)
    assert open_table.values.shape[1:] == (64, 64)
    np.testing.assert_allclose(origin, [-5.0 - 6 * cell] * 2, rtol=0, atol=1e-12)
    for extent in ((0.0, 3.0, 0.0, 0.1), (-2.5, 30.1, 1.0, 17.0), (0.0, 32 * 0.2, 0.0, 15 * 0.2)):
        (x0, y0), (nx, ny) = ctg._grid(extent, 0.2)
        assert nx % 16 == 0 and ny % 16 == 0
        for lo, hi, start, n in ((*extent[:2], x0, nx), (*extent[2:], y0, ny)):
            assert start <= lo and start + 0.2 * (n - 1) >= hi - 1e-9  # covers the map
            assert (lo - start) / 0.2 == pytest.approx(round((lo - start) / 0.2), abs=1e-9)
            assert n - 16 < math.floor((hi - lo) / 0.2 + 1e-9) + 1  # rounded up, not more


def test_maps_of_about_the_same_size_share_the_compiled_sweeps_and_lookups():
    # two worlds whose boxes differ by less than a cell round up to one lattice shape: the
    # table's shape is the only part of a program's signature that follows the map's size
    worlds = [_open(obstacles=[[1.0, 1.0]]), _open(obstacles=[[-1.0, 2.0]])]
    worlds = [dataclasses.replace(w, bounds=b) for w, b in zip(worlds, BOXES, strict=True)]
    ctg._solve.clear_cache()
    tables = [ctg.build(w) for w in worlds]
    assert ctg._solve._cache_size() == 1
    assert tables[0].values.shape == tables[1].values.shape
    assert not np.array_equal(np.asarray(tables[0].values), np.asarray(tables[1].values))
    lookup = jax.jit(jax.vmap(ctg.lookup, in_axes=(None, 0)))
    poses = jnp.array([[1.0, 1.0, 0.0], [-1.0, 2.0, 0.0], [-3.0, -3.0, 0.0]])
    values = [np.asarray(lookup(t, poses)) for t in tables]
    assert lookup._cache_size() == 1
    assert np.isinf(values[0][0]) and np.isinf(values[1][1])  # each table has its obstacle
    assert np.isfinite(values[0][1]) and np.isfinite(values[1][0])


def _box(centre, side, spacing=0.15):
    """Points of a closed square wall round ``centre``."""
    t = np.arange(0, side + 1e-9, spacing) - side / 2
    cx, cy = centre
    edges = [np.c_[t, np.full_like(t, -side / 2)], np.c_[t, np.full_like(t, side / 2)]]
    edges += [np.c_[np.full_like(t, -side / 2), t], np.c_[np.full_like(t, side / 2), t]]
    return np.concatenate(edges) + np.array([cx, cy])


@pytest.fixture(scope="module")
def boxed():
    s = _open(obstacles=_box((2.5, 2.5), 2.0))
    return s, ctg.build(s)


def test_inf_inside_obstacles_and_behind_a_closed_wall(boxed):
    s, table = boxed
    obstacle = np.asarray(s.obstacles[0])
    assert np.isinf(ctg.lookup(table, jnp.array([*obstacle, 0.0])))
    # inside the closed box: no way out, whatever the heading
    inside = [[2.5, 2.5, h] for h in np.linspace(-np.pi, np.pi, 9)]
    assert np.all(np.isinf(_values(table, inside)))
    # outside the box: finite
    assert np.all(np.isfinite(_values(table, [[-2.0, 2.0, 0.0], [4.5, -1.0, 1.0]])))
    assert not np.any(np.isnan(np.asarray(table.values)))


@pytest.fixture(scope="module")
def detour():
    s = jaxnav.scenarios.load("wall-detour")
    return s, ctg.build(s)


def test_greedy_path_descends_the_table_and_reaches_the_goal(detour):
    s, table = detour
    moves, poses = ctg.greedy(table, s.start, 200)
    n = int(np.sum(np.asarray(moves) >= 0))
    v = _values(table, np.asarray(poses[: n + 1]))
    assert np.all(np.diff(v) < 0)
    end = np.asarray(poses[n])
    assert np.sum((end[:2] - np.asarray(s.goal[:2])) ** 2) <= float(s.goal_eps)
    # the way round the wall's lower end: the straight line (the RS optimum) is blocked
    assert float(ctg.lookup(table, s.start)) > float(rs.distance(s.start, s.goal, 1.0)) + 1.0
    assert np.min(np.asarray(poses[:n, 1])) < 1.0


def test_a_bay_that_only_opens_in_reverse_is_entered_in_reverse():
    s = jaxnav.scenarios.load("reverse-bay")
    table = ctg.build(s)
    moves, poses = ctg.greedy(table, s.start, 200)
    moves = np.asarray(moves)
    n = int(np.sum(moves >= 0))
    end = np.asarray(poses[n])
    assert np.sum((end[:2] - np.asarray(s.goal[:2])) ** 2) <= float(s.goal_eps)
    gears = np.array([ctg.PRIMITIVES[m][1] for m in moves[:n]])
    # inside the bay (x > 7) the car moves in reverse only
    inside = np.asarray(poses[1 : n + 1, 0]) > 7.2
    assert inside.any() and np.all(gears[inside] == -1)


def test_float32_and_float64_agree_within_the_resolution(detour):
    s, t64 = detour
    t32 = ctg.build(s.astype(jnp.float32))
    assert t32.values.dtype == jnp.float32 and t64.values.dtype == jnp.float64
    v32, v64 = np.asarray(t32.values, np.float64), np.asarray(t64.values)
    assert np.array_equal(np.isfinite(v32), np.isfinite(v64))
    finite = np.isfinite(v64)
    # far below a primitive's duration (the resolution of the table)
    assert np.max(np.abs(v32[finite] - v64[finite])) < 0.05 * t64.tau


def test_segments_merge_runs_of_equal_moves(open_table):
    moves = jnp.array([0, 0, 1, 1, 1, 4, 2, -1, -1], jnp.int32)
    steer, lengths = ctg.segments(open_table, moves, 5)
    step = open_table.tau * float(open_table.v_max)
    assert np.asarray(steer).tolist() == [1, 0, 0, -1, 0]
    np.testing.assert_allclose(np.asarray(lengths), [2 * step, 3 * step, -step, step, 0])
    # more runs than segments: the rest is dropped
    steer, lengths = ctg.segments(open_table, jnp.array([0, 1, 0, 1, 0, 1, 0], jnp.int32), 3)
    assert np.count_nonzero(np.asarray(lengths)) == 3


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("cell", 0.0),
        ("cell", -1.0),
        ("cell", float("nan")),
        ("headings", 3),
        ("headings", 32.0),
        ("headings", True),
        ("band_weight", -1.0),
        ("band_sigma", 0.0 - 1.0),
        ("padding", float("inf")),
        ("heading_tolerance", 0.01),
        ("max_sweeps", 0),
    ],
)
def test_bad_lattice_settings_are_refused(field, value):
    with pytest.raises(ValueError, match=field):
        ctg.Lattice(**{field: value})


def test_goal_outside_the_map_or_inside_an_obstacle_is_refused():
    with pytest.raises(ValueError, match="outside the map"):
        ctg.build(_open(goal=(7.0, 0.0, 0.0)))
    with pytest.raises(ValueError, match="inside an obstacle"):
        ctg.build(_open(obstacles=[[0.05, 0.0]]))
    with pytest.raises(ValueError, match="poses"):
        ctg.build(_open(), ctg.Lattice(cell=1e-3))
    with pytest.raises(ValueError, match="lattice"):
        ctg.build(_open(), lattice="fine")


@pytest.mark.parametrize(
    ("change", "what"),
    [
        (lambda s: _open(goal=(0.5, 0.0, 0.0)), "goal"),
        (lambda s: _open(obstacles=[[1.0, 1.0]]), "map"),
        (lambda s: _open(vehicle_radius=0.2), "vehicle radius"),
        (lambda s: s.with_uncertainty(0.3), "band sigma"),
    ],
)
def test_a_table_for_another_world_is_refused_naming_what_differs(open_table, change, what):
    s = _open()
    other = change(s)
    with pytest.raises(ValueError, match=what):
        ctg.check_table(open_table, other)
    ctg.check_table(open_table, s)  # the world it was built for passes


def test_a_table_at_another_resolution_is_refused(open_table):
    with pytest.raises(ValueError, match="resolution"):
        ctg.check_table(open_table, _open(), ctg.Lattice(headings=16))
    with pytest.raises(ValueError, match="CostToGo"):
        ctg.check_table("table", _open())


def test_table_for_memoises_per_world():
    s = _open()
    assert ctg.table_for(s) is ctg.table_for(s)
    assert ctg.table_for(s) is not ctg.table_for(_open(goal=(0.5, 0.0, 0.0)))
