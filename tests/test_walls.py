"""Walls (segments) and filled polygons: geometry against NumPy oracles, TOML, validation,
the paper's reward, the plots and the bundled room world."""

import dataclasses

import jax.numpy as jnp
import matplotlib
import numpy as np
import pytest
from helpers import flood_reaches
from matplotlib.path import Path as MplPath

matplotlib.use("Agg")
import matplotlib.pyplot as plt

import jaxnav
from jaxnav import geometry, plotting, scenarios
from jaxnav.planner import reward

DENSE = 20001  # samples per segment in the brute-force oracles


def dense(segment, n=DENSE):
    """``n`` points evenly along ``segment`` (x0, y0, x1, y1), ends included."""
    t = np.linspace(0.0, 1.0, n)[:, None]
    a, b = np.asarray(segment[:2], float), np.asarray(segment[2:], float)
    return a + t * (b - a)


def segment_distance(points, segment):
    """Distance of each point (K, 2) to ``segment`` (x0, y0, x1, y1), in closed form (the
    nearest point of the segment's line, clipped to its ends)."""
    a, b = np.asarray(segment[:2], float), np.asarray(segment[2:], float)
    t = np.clip((points - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
    return np.linalg.norm(points - (a + t[:, None] * (b - a)), axis=1)


def star_polygon(rng, centre, vertices):
    """A random simple polygon: vertices at sorted angles and random radii round ``centre``."""
    angles = np.sort(rng.uniform(0, 2 * np.pi, vertices))
    radii = rng.uniform(0.3, 1.5, vertices)
    return np.asarray(centre) + radii[:, None] * np.stack([np.cos(angles), np.sin(angles)], -1)


def world(**obstacles):
    return scenarios.make_scenario(
        [0.0, 0.0, 0.0],
        [6.0, 0.0, 0.0],
        start_std=[0.1] * 3,
        actuator_std=[0.1] * 2,
        sensor_std=[0.1] * 3,
        vehicle_radius=0.1,
        dtype=np.float64,
        **obstacles,
    )


def test_segment_offsets_reach_the_nearest_point_of_a_dense_sampling():
    rng = np.random.default_rng(0)
    segments = rng.uniform(-3, 3, (40, 4))
    segments[0, 2:] = segments[0, :2]  # zero length
    segments[1, 2:] = segments[1, :2] + 1e-9  # tiny
    points = rng.uniform(-4, 4, (40, 2))
    points[2] = segments[2, :2] + 2.0 * (segments[2, 2:] - segments[2, :2])  # on the line, beyond
    dx, dy = geometry.segment_offsets(
        jnp.asarray(points[:, 0:1]), jnp.asarray(points[:, 1:2]), jnp.asarray(segments)
    )
    got = np.hypot(np.asarray(dx), np.asarray(dy))
    for j, seg in enumerate(segments):
        brute = np.linalg.norm(dense(seg)[None] - points[:, None], axis=-1).min(axis=1)
        step = np.linalg.norm(seg[2:] - seg[:2]) / (DENSE - 1)
        assert np.all(got[:, j] <= brute + 1e-12)  # no sample is nearer than the closest point
        assert np.all(got[:, j] >= brute - step - 1e-12)  # no nearer than the sampling allows
    # the zero-length segment is its point, exactly
    np.testing.assert_array_equal(np.asarray(dx)[:, 0], segments[0, 0] - points[:, 0])


def test_segment_offsets_minimise_the_quadratic_form_given():
    rng = np.random.default_rng(1)
    for _ in range(20):
        a = rng.standard_normal((2, 2))
        metric = a @ a.T + 0.1 * np.eye(2)
        seg, p = rng.uniform(-3, 3, 4), rng.uniform(-3, 3, 2)
        dx, dy = geometry.segment_offsets(
            p[0], p[1], jnp.asarray(seg), (metric[0, 0], metric[0, 1], metric[1, 1])
        )
        d = np.array([float(dx), float(dy)])
        offsets = dense(seg) - p
        brute = np.einsum("ki,ij,kj->k", offsets, metric, offsets).min()
        assert brute - 1e-6 * (1 + brute) <= d @ metric @ d <= brute + 1e-12


def test_inside_polygons_agrees_with_matplotlib():
    rng = np.random.default_rng(2)
    polygons = [star_polygon(rng, (0.0, 0.0), 7), star_polygon(rng, (0.5, -0.5), 4)]
    v = max(len(p) for p in polygons)
    padded = np.stack([np.concatenate([p, np.repeat(p[:1], v - len(p), 0)]) for p in polygons])
    points = rng.uniform(-2, 2, (4000, 2))
    got = np.asarray(geometry.inside_polygons(points[:, 0], points[:, 1], jnp.asarray(padded)))
    assert got.shape == (4000, 2)
    for k, polygon in enumerate(polygons):
        want = MplPath(polygon).contains_points(points)
        edges = np.concatenate([polygon, np.roll(polygon, -1, 0)], axis=1)
        near_edge = np.min([segment_distance(points, e) for e in edges], axis=0) < 1e-6
        np.testing.assert_array_equal(got[~near_edge, k], want[~near_edge])
        assert 100 < want.sum() < 3900  # both answers occur


def np_clearance(s, points, n=DENSE):
    """Brute force: ``n`` samples per wall and polygon edge, and matplotlib's inside test."""
    best = np.full(len(points), np.inf)
    for o, r in zip(np.asarray(s.obstacles), np.asarray(s.obstacle_radii), strict=True):
        best = np.minimum(best, np.linalg.norm(points - o, axis=1) - r)
    for seg, r in zip(np.asarray(s.segments), np.asarray(s.segment_radii), strict=True):
        best = np.minimum(
            best, np.linalg.norm(dense(seg, n)[None] - points[:, None], axis=-1).min(1) - r
        )
    for polygon in np.asarray(s.polygons):
        edges = np.concatenate([polygon, np.roll(polygon, -1, 0)], axis=1)
        boundary = np.min(
            [np.linalg.norm(dense(e, n)[None] - points[:, None], axis=-1).min(1) for e in edges], 0
        )
        inside = MplPath(polygon).contains_points(points)
        best = np.minimum(best, np.where(inside, -boundary, boundary))
    return best - float(s.vehicle_radius)


def test_clearance_of_every_kind_matches_brute_force():
    rng = np.random.default_rng(3)
    s = world(
        obstacles=[[3.0, 1.0]],
        obstacle_radii=[0.2],
        segments=[[1.0, -1.0, 1.0, 1.0], [2.0, 2.0, 4.0, 2.5]],
        segment_radius=[0.05, 0.15],
        polygons=[star_polygon(rng, (4.0, -1.0), 6), [[5, 1], [6, 1], [5.5, 2]]],
    )
    assert s.polygons.shape == (2, 6, 2)  # the triangle padded with its first vertex
    points = rng.uniform([-0.5, -2.5], [6.5, 3.0], (300, 2))
    got = np.asarray(geometry.clearance(jnp.asarray(points), s))
    step = 7.0 / (DENSE - 1)  # the longest edge's sample spacing bounds the oracle's error
    np.testing.assert_allclose(got, np_clearance(s, points), rtol=0, atol=step)
    assert np.sum(got < 0) >= 10 and np.sum(got > 0) >= 100
    assert float(geometry.clearance(jnp.zeros(2), world())) == np.finfo(np.float64).max


def wall_world_toml():
    return {
        "name": "walls",
        "start": {"pose": [0.0, 0.0, 0.0], "std": [0.1, 0.1, 0.1]},
        "goal": {"pose": [6.0, 0.0, 0.0]},
        "noise": {"actuator_std": [0.1, 0.1], "sensor_std": [0.1, 0.1, 0.1]},
        "obstacles": {
            "segments": [[1.0, -1.0, 1.0, 1.0], [2.0, 2.0, 4.0, 2.5]],
            "segment_radius": [0.05, 0.15],
            "polygons": [[[3, -1], [4, -1], [4, 0], [3, 0]], [[5, 1], [6, 1], [5.5, 2], [5, 1]]],
        },
    }


def test_walls_and_polygons_round_trip_through_toml(tmp_path):
    walls = scenarios.from_dict(wall_world_toml())
    assert walls.has_walls and not scenarios.load("corridor").has_walls
    # the closing vertex given again is dropped; the triangle is padded to 4
    np.testing.assert_array_equal(np.asarray(walls.polygons[1]), [[5, 1], [6, 1], [5.5, 2], [5, 1]])
    for original in (walls, scenarios.load("room")):
        path = tmp_path / f"{original.name}.toml"
        scenarios.save(original, path)
        again = scenarios.load(path)
        for field in ("segments", "segment_radii", "polygons", "obstacles"):
            np.testing.assert_array_equal(
                np.asarray(getattr(again, field)), np.asarray(getattr(original, field))
            )
        assert scenarios.to_dict(again) == scenarios.to_dict(original)
    doc = scenarios.to_dict(scenarios.load("room"))["obstacles"]
    assert doc["segment_radius"] == pytest.approx(0.05) and len(doc["polygons"][0]) == 5
    assert scenarios.to_dict(walls)["obstacles"]["segment_radius"] == pytest.approx([0.05, 0.15])


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (dict(polygons=[[[0, 0], [1, 0]]]), r"obstacles\.polygons\[0\] must have at least 3"),
        (
            dict(polygons=[[[3, -1], [4, -1], [4, 0]], [[0, 0], [1, 1], [1, 0], [0, 1]]]),
            r"obstacles\.polygons\[1\] intersects itself",
        ),
        (dict(polygons=[[[0, 0], [1, 0], [2, 0]]]), r"obstacles\.polygons\[0\] intersects itself"),
        (dict(polygons=[[[0, 0], [1, 0], [1, 0], [0, 1]]]), r"obstacles\.polygons\[0\] repeats"),
        (
            dict(polygons=[[[0, 0], [1, 0], [0, float("nan")]]]),
            r"obstacles\.polygons\[0\] must be finite",
        ),
        (dict(polygons=[[0, 0], [1, 0], [0, 1]]), r"obstacles\.polygons\[0\] must have shape"),
        (dict(segment_radius=-0.1), r"obstacles\.segment_radius must be >= 0"),
        (dict(segment_radius=[0.1, 0.1, 0.1]), r"obstacles\.segment_radius must have shape \(2,\)"),
        (dict(segments=[[0, 0, 1]]), r"obstacles\.segments must have shape \(M, 4\)"),
        (dict(segments="wall"), r"obstacles\.segments must be numeric"),
        (dict(walls=[[0, 0, 1, 1]]), r"unknown key\(s\) \['walls'\] in \[obstacles\]"),
    ],
)
def test_bad_wall_tables_are_refused_naming_the_toml_path(tmp_path, change, message):
    import tomli_w

    doc = wall_world_toml()
    doc["obstacles"].update(change)
    path = tmp_path / "bad.toml"
    path.write_text(tomli_w.dumps(doc))
    with pytest.raises(ValueError, match=message) as err:
        scenarios.load(path)
    assert str(path) in str(err.value)


def test_check_scenario_refuses_walls_of_the_wrong_shape_or_sign():
    s = scenarios.from_dict(wall_world_toml())
    with pytest.raises(ValueError, match=r"scenario\.segments must have shape \(2, 4\)"):
        scenarios.check_scenario(dataclasses.replace(s, segments=jnp.zeros((2, 3))))
    with pytest.raises(ValueError, match=r"scenario\.polygons must have shape \(M, 3, 2\)"):
        scenarios.check_scenario(dataclasses.replace(s, polygons=jnp.zeros((1, 2, 2))))
    with pytest.raises(ValueError, match=r"scenario\.segment_radii must be >= 0"):
        scenarios.check_scenario(dataclasses.replace(s, segment_radii=-s.segment_radii))


@pytest.mark.parametrize("ellipse", ["diag", "full"])
def test_the_paper_reward_sees_a_wall_as_its_nearest_point(ellipse):
    """One wall against the same wall as 4001 points: the wall's margin is the points' least
    one (within the sampling), and it counts as one obstacle where any of the points hits."""
    rng = np.random.default_rng(4)
    seg = np.array([2.0, -1.0, 2.5, 1.5])
    pts = dense(seg, 4001)
    n = 64
    means = np.concatenate(
        [rng.uniform(0.5, 4.0, (n, 1)), rng.uniform(-2, 3, (n, 1)), np.zeros((n, 1))], 1
    )
    a = rng.standard_normal((n, 3, 3))
    covs = 0.05 * (a @ a.transpose(0, 2, 1)) + 0.01 * np.eye(3)
    common = dict(
        goal=jnp.array([9.0, 9.0]),
        goal_eps=jnp.asarray(0.1),
        vehicle_radius=jnp.asarray(0.1),
        k_sigma=jnp.asarray(1.0),
    )
    wall = reward.RewardParams(
        obstacles=jnp.zeros((0, 2)),
        obstacle_radii=jnp.zeros(0),
        segments=jnp.asarray(seg[None]),
        segment_radii=jnp.array([0.05]),
        **common,
    )
    points = reward.RewardParams(
        obstacles=jnp.asarray(pts), obstacle_radii=jnp.full(len(pts), 0.05), **common
    )
    for m, c in zip(means, covs, strict=True):
        args = (jnp.asarray(m[None]), jnp.asarray(c[None]))
        got = float(reward.obstacle_margin(*args, wall, ellipse))
        want = float(reward.obstacle_margin(*args, points, ellipse))
        assert want - 1e-3 * want <= got <= want * (1 + 1e-9)
        hits = float(reward.step_rewards(*args, points, ellipse)[0])
        if abs(want - 1.0) > 1e-3:  # away from the boundary, where sampling decides
            assert float(reward.step_rewards(*args, wall, ellipse)[0]) == -float(hits < 0)


def test_the_paper_reward_counts_a_mean_inside_a_polygon_as_a_hit():
    square = jnp.array([[[1.0, -1.0], [3.0, -1.0], [3.0, 1.0], [1.0, 1.0]]])
    params = reward.RewardParams(
        goal=jnp.array([9.0, 9.0]),
        goal_eps=jnp.asarray(0.1),
        obstacles=jnp.zeros((0, 2)),
        obstacle_radii=jnp.zeros(0),
        vehicle_radius=jnp.asarray(0.0),
        k_sigma=jnp.asarray(1.0),
        polygons=square,
    )
    means = jnp.array(
        [[2.0, 0.0, 0.0], [5.0, 0.0, 0.0]]
    )  # deep inside (1 from every edge), outside
    covs = jnp.broadcast_to(1e-4 * jnp.eye(3), (2, 3, 3))
    np.testing.assert_array_equal(np.asarray(reward.step_rewards(means, covs, params)), [-1.0, 0.0])
    assert float(reward.obstacle_margin(means[1:], covs[1:], params)) == pytest.approx(2.0 / 0.01)


def test_plot_map_draws_every_wall_and_polygon():
    s = scenarios.load("room")
    fig, ax = plt.subplots()
    plotting.plot_map(ax, s)
    outlines = [p for p in ax.patches if isinstance(p, matplotlib.patches.Polygon)]
    assert len(outlines) == s.segments.shape[0] + s.polygons.shape[0]
    for outline, seg, r in zip(
        outlines, np.asarray(s.segments), np.asarray(s.segment_radii), strict=False
    ):
        xy = outline.get_xy()
        # the capsule's outline lies at its half-thickness from the wall
        d = np.linalg.norm(dense(seg, 2001)[None] - xy[:, None], axis=-1).min(1)
        np.testing.assert_allclose(d, r, atol=1e-3)
    np.testing.assert_allclose(outlines[-1].get_xy()[:5], np.asarray(s.polygons[0]))
    plt.close(fig)


def test_the_baseline_refuses_walls():
    s = scenarios.load("room")
    with pytest.raises(ValueError, match="point obstacles only"):
        jaxnav.baseline.decide(s.start, s.start_cov, s, jaxnav.PlannerConfig(num_durations=16))


CORRIDOR_WALLS = [  # the corridor's five rows of points, as walls of the points' radius
    [3.1, 1.1, 10.9, 1.1],
    [10.9, 1.1, 10.9, 9.2],
    [10.9, 9.2, 9.1, 9.2],
    [9.1, 9.2, 9.1, 2.9],
    [9.1, 2.9, 3.1, 2.9],
]


def test_a_point_wall_and_its_segments_decide_alike():
    """The corridor as 201 points (radius 0.05, 0.15 apart) and as 5 walls of half-thickness
    0.05 through them. Every point lies on a wall, so the walls cover the points' disks; the
    union bound counts a wall once instead of once per nearby point, so the walls' bound is
    lower, and where it is far below the budget both give the same first step."""
    points = scenarios.load("corridor")
    doc = scenarios.to_dict(points)
    assert np.all(np.asarray(points.obstacle_radii) == 0.05)
    np.testing.assert_allclose(
        geometry.clearance(points.obstacles, world(segments=CORRIDOR_WALLS)) + 0.1, -0.0, atol=1e-9
    )  # every point is on a wall
    doc["obstacles"] = {"segments": CORRIDOR_WALLS, "segment_radius": 0.05}
    walls = scenarios.from_dict(doc, "corridor-walls")
    config = jaxnav.PlannerConfig()
    poses = [(1, 2, 0), (3, 2, 0), (5, 2.2, 0.1), (6, 2, 0), (10, 4, 1.57), (10.2, 6, 1.5)]
    for pose in poses:
        b = jaxnav.Belief(jnp.asarray(pose, points.start.dtype), points.start_cov)
        d_points, d_walls = jaxnav.plan(b, points, config), jaxnav.plan(b, walls, config)
        assert float(d_walls.risk) <= float(d_points.risk) < config.risk_budget / 3, pose
        ends = [jaxnav.dynamics.step(b.mean, d.controls[0], config.dt) for d in (d_points, d_walls)]
        np.testing.assert_allclose(ends[0], ends[1], atol=1e-5)


def test_room_start_and_goal_are_clear_and_a_way_goes_through_the_doorway():
    s = scenarios.load("room")
    assert s.segments.shape == (5, 4) and s.polygons.shape == (1, 5, 2)
    start_goal = np.stack([np.asarray(s.start[:2]), np.asarray(s.goal[:2])])
    assert np.all(np_clearance(s, start_goal, 2001) >= 0.4)
    # the straight line to the goal crosses the west wall
    line = start_goal[0] + np.linspace(0, 1, 201)[:, None] * (start_goal[1] - start_goal[0])
    assert np.min(np_clearance(s, line, 2001)) < 0
    # a way with 0.3 m to spare exists (flood fill on a 0.05 grid), and none with 0.7
    xs, ys = np.arange(0.0, 11.0, 0.05), np.arange(-1.0, 7.0, 0.05)
    grid = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2)
    clear = geometry.clearance(jnp.asarray(grid), s.astype(np.float64))
    np.testing.assert_allclose(clear[::97], np_clearance(s, grid[::97], 2001), atol=4e-3)
    clear = np.asarray(clear).reshape(len(xs), len(ys))

    def reachable(margin):
        free = clear >= margin
        at = [
            tuple(np.argmin(np.abs(g - v)) for g, v in zip((xs, ys), p, strict=True))
            for p in start_goal
        ]
        return flood_reaches(free, *at)

    assert reachable(0.3) and not reachable(0.7)


def test_the_geometry_refuses_bad_shapes():
    s = world(segments=[[1.0, -1.0, 1.0, 1.0]])
    with pytest.raises(ValueError, match=r"segments: expected \(\.\.\., 4\)"):
        geometry.segment_offsets(0.0, 0.0, jnp.zeros(3))
    with pytest.raises(ValueError, match=r"metric: expected \(a11, a12, a22\)"):
        geometry.segment_offsets(0.0, 0.0, jnp.zeros(4), (1.0, 1.0))
    with pytest.raises(ValueError, match=r"polygons: expected \(P, V, 2\) with V >= 3"):
        geometry.inside_polygons(0.0, 0.0, jnp.zeros((1, 2, 2)))
    with pytest.raises(ValueError, match=r"xy: expected positions \(\.\.\., 2\)"):
        geometry.clearance(jnp.zeros(3), s)
    with pytest.raises(ValueError, match="scenario: expected a Scenario"):
        geometry.clearance(jnp.zeros(2), {"segments": []})
