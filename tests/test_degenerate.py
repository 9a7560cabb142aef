"""Degenerate worlds: what jaxnav does, not only that it does not crash.

Start = goal, a start inside an obstacle's ellipse (and overlapping an obstacle), a goal
enclosed by obstacles (no feasible candidate; the episode ends or falls back as configured),
no obstacles, a thousand far-away obstacles, huge coordinates (1e4), huge (1e2) and tiny
(1e-9) uncertainty, and determinism of the closed loop.

Compilation dominates (each distinct config, obstacle count, step limit and dtype compiles
``plan`` / ``simulate`` again), so every world here has one of two obstacle counts: none, or
:data:`helpers.PADDED_OBSTACLES` (real obstacles, then far-away padding points that never
enter an ellipse); and there are two configs, both Algorithm 1 (``rule="sequential"``: only
the Reeds-Shepp optimum's first arc is varied, G = 32 durations, N = 3 steps of dt = 1 s):
``simulate`` runs with the default fallback "stop" (:data:`SEQ`), ``plan`` with fallback
"best" (:data:`PLAN`), which changes only decisions where nothing is feasible (they return
the highest-reward candidate instead of standing still).
"""

import dataclasses

import jax
import numpy as np
import pytest
from helpers import FAR, PADDED_OBSTACLES, RS_FLOAT32, padded, tol, uniform_world

import jaxnav
from jaxnav import baseline
from jaxnav import closed_loop as sim
from jaxnav import reeds_shepp as rs
from jaxnav.planner import PlannerConfig, scoring
from jaxnav.planner import reward as rw
from jaxnav.status import Outcome, Status

SEQ = PlannerConfig(num_durations=32, rule="sequential")  # = tests/test_closed_loop.CONFIG
PLAN = dataclasses.replace(SEQ, fallback="best")
N = SEQ.horizon
T = 25  # step limit (= tests/test_closed_loop.MAX_STEPS)
KEY = jax.random.key(7)

# Two obstacles near the straight from (0, 0) to (4, 0): the first one (radius 0.2, 0.1 off
# the line) blocks the Reeds-Shepp optimum, so Algorithm 1 changes its first arc.
NEAR = np.array([[2.0, 0.1], [1.0, 1.5]])
NEAR_RADII = np.array([0.2, 0.1])


def world(points=(), radii=None, *, pad=True, shift=(0.0, 0.0), **kw):
    """uniform_world with ``points`` (padded to PADDED_OBSTACLES), all moved by ``shift``."""
    shift3 = np.array([*shift, 0.0])
    start = np.add(kw.pop("start", (0.0, 0.0, 0.0)), shift3)
    goal = np.add(kw.pop("goal", (4.0, 0.0, 0.0)), shift3)
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2) + np.asarray(shift)
    if pad:
        points, radii = padded(points, radii, offset=shift)
    return uniform_world(points, start=start, goal=goal, obstacle_radii=radii, **kw)


def params(s):
    return scoring.reward_params(s, SEQ.k_sigma)


def recomputed_reward(d, s):
    """Reward (13) of the decision's own predicted beliefs."""
    return float(rw.reward(d.beliefs.mean, d.beliefs.cov, params(s)))


def assert_finite(tree):
    for leaf in jax.tree.leaves(tree):
        leaf = np.asarray(leaf)
        if np.issubdtype(leaf.dtype, np.floating):
            assert np.all(np.isfinite(leaf))


def outcome(ep) -> str:
    return Outcome(int(ep.metrics.outcome)).label


# ---------------------------------------------------------------------------------------
# start = goal


def test_start_equals_goal_is_done_at_once():
    """The first decision is Status.AT_GOAL, to stand still (+1 at each of the N steps: the mean
    stays in the goal area, no obstacle near); it is not executed: success after 0 steps."""
    pose = (1.0, 2.0, 0.3)
    s = world(start=pose, goal=pose)
    ep = jaxnav.simulate(KEY, s, SEQ, max_steps=T)
    m = ep.metrics
    assert outcome(ep) == "goal" and bool(m.success) and not bool(m.collision)
    assert int(m.steps) == 0 and float(m.time) == 0.0 and float(m.path_length) == 0.0
    assert int(m.cusps) == 0
    statuses = np.asarray(ep.statuses)
    assert statuses[0] == Status.AT_GOAL and np.all(statuses[1:] == -1)  # decided once
    assert float(ep.rewards[0]) == N and float(ep.first_arcs[0]) == 0.0
    np.testing.assert_array_equal(ep.controls, 0.0)  # nothing executed
    np.testing.assert_array_equal(ep.true_poses, np.broadcast_to(ep.true_poses[0], (T + 1, 3)))
    np.testing.assert_array_equal(ep.means, np.broadcast_to(s.start, (T + 1, 3)))
    # success is the estimate's: the sampled true start is off the goal by its own error
    error = np.linalg.norm(np.asarray(ep.true_poses[0, :2]) - pose[:2])
    np.testing.assert_allclose(m.goal_error, error, **tol(np.float64))


# ---------------------------------------------------------------------------------------
# start inside an obstacle's ellipse


def test_start_inside_an_obstacle_ellipse_is_not_scored():
    """Reward (13) scores the N *predicted* beliefs, not the current one.

    The obstacle lies 0.05 ahead of the start, inside its 1-sigma ellipse (sigma 0.1), so
    the start belief itself would score -1; the straight to the goal leaves it behind: at
    step 1 the mean is at (1, 0) with sigma_x ~ 0.14, 0.95 from the obstacle. The reference
    path is feasible and is taken.
    """
    s = world([[0.05, 0.0]])
    start_score = rw.step_rewards(s.start[None], s.start_cov[None], params(s))
    assert float(start_score[0]) == -1.0
    d = jaxnav.plan(s.belief, s, PLAN)
    assert int(d.status) == Status.REFERENCE and int(d.num_feasible) >= 1
    assert float(d.reward) == recomputed_reward(d, s) == 0.0
    margin = rw.obstacle_margin(d.beliefs.mean, d.beliefs.cov, params(s))
    assert float(margin) > 1


def test_start_overlapping_an_obstacle_is_a_collision_before_any_decision():
    """An obstacle of radius 1 at 0.05 from the start (sigma 0.1): the true start lies in it.

    Planner: every Algorithm 1 candidate is a straight along +x, whose mean after step 1 is
    within 0.95 of the obstacle (speed 1, dt 1), inside its radius: nothing is feasible.
    Closed loop: the sampled true start already touches the obstacle, so the episode is a
    collision at step 0, before any decision.
    """
    s = world([[0.05, 0.0]], radii=[1.0])
    d = jaxnav.plan(s.belief, s, PLAN)
    assert int(d.status) == Status.NO_FEASIBLE and int(d.num_feasible) == 0
    assert float(d.reward) == recomputed_reward(d, s) < 0

    ep = jaxnav.simulate(KEY, s, SEQ, max_steps=T)
    m = ep.metrics
    assert outcome(ep) == "collision" and bool(m.collision) and not bool(m.success)
    assert int(m.steps) == 0 and np.all(np.asarray(ep.statuses) == -1)
    x0 = np.asarray(ep.true_poses[0])
    np.testing.assert_allclose(m.min_clearance, np.linalg.norm(x0[:2] - [0.05, 0.0]) - 1.0)
    assert float(m.min_clearance) < 0


# ---------------------------------------------------------------------------------------
# goal enclosed by obstacles


DELTA = jaxnav.planner.candidates.grid_step(1.0, SEQ.num_durations, SEQ.first_arc_span)  # 0.196 s
FACE = 0.25  # distance from the start to the enclosure


def enclosed_world():
    """The goal inside a solid square band of obstacles, the start 0.25 before its face.

    Band: grid nodes 0.25 apart around the goal (minus a hole of radius 0.6 around it),
    2.5 thick, vehicle radius 0.2: every point of the band is within 0.177 < 0.2 of a node,
    so the vehicle cannot enter it without touching one, and a predicted mean in it is a hit.

    Algorithm 1's candidates are the optimum (a straight of tau0 = 16 delta - 0.09 s at speed
    1) with its duration changed by multiples of delta; the shortest valid one lasts
    L = delta - 0.09 = 0.106 s, and its step-1 end is 0.144 < 0.2 from the face's middle
    node. Every other one ends step 1 in the band (steps are at most 1 long): nothing is
    feasible, at any uncertainty. All std are 1e-3, so the vehicle (0.05 from touching the
    band) stays put while it stands still.
    """
    tau0 = 16 * DELTA - 0.09
    half = tau0 - FACE
    axis = np.arange(-half, half, 0.25)
    grid = np.stack(np.meshgrid(axis, axis), -1).reshape(-1, 2)
    band = np.array([tau0, 0.0]) + grid[np.linalg.norm(grid, axis=1) > 0.6]
    # 510 nodes: more than PADDED_OBSTACLES, so these tests share their own programs
    return world(band, goal=(tau0, 0.0, 0.0), sigma=1e-3, vehicle_radius=0.2, pad=False)


def test_enclosed_goal_episode_ends_with_no_feasible():
    """stop_on_infeasible=True: the first decision is Status.NO_FEASIBLE and ends the episode."""
    ep = jaxnav.simulate(KEY, enclosed_world(), SEQ, max_steps=T)
    m = ep.metrics
    assert outcome(ep) == "no_feasible"
    assert not bool(m.success) and not bool(m.collision)
    assert int(m.steps) == 0 and float(m.path_length) == 0.0
    statuses = np.asarray(ep.statuses)
    assert statuses[0] == Status.NO_FEASIBLE and np.all(statuses[1:] == -1)
    # the recorded decision is the fallback "stop": standing still, inside no ellipse
    assert float(ep.rewards[0]) == 0.0 and float(ep.first_arcs[0]) == 0.0


def test_enclosed_goal_without_stopping_ends_at_the_step_limit():
    """stop_on_infeasible=False, fallback "stop": the vehicle stands still, deciding again
    every step (nothing becomes feasible: it does not move), until the step limit."""
    ep = jaxnav.simulate(KEY, enclosed_world(), SEQ, max_steps=T, stop_on_infeasible=False)
    m = ep.metrics
    assert outcome(ep) == "step_limit" and int(m.steps) == T
    assert not bool(m.success) and not bool(m.collision) and float(m.min_clearance) > 0
    np.testing.assert_allclose(m.time, T * SEQ.dt)
    np.testing.assert_array_equal(ep.statuses, Status.NO_FEASIBLE)
    # every decision executed the fallback: zero velocity for the whole step
    np.testing.assert_array_equal(np.asarray(ep.controls)[..., :2], 0.0)
    assert float(m.path_length) == 0.0


def numpy_candidate_scores(s, config, ref):
    """(reward, distance to goal, first arc) of every Algorithm 1 candidate from the start,
    by the NumPy baseline's predict/reward: the optimum ``ref``'s first arc lasting
    tau0 + k delta, tau >= 0."""
    mean, cov = np.asarray(s.start), np.asarray(s.start_cov)
    goal, r, v = np.asarray(s.goal), float(s.turning_radius), float(s.v_max)
    # the padding (1e3 away) is never hit: leave it out of the pure-Python reward loop
    near = np.linalg.norm(np.asarray(s.obstacles) - mean[:2], axis=1) < FAR / 2
    steer, lengths = np.asarray(ref.steer), np.asarray(ref.lengths)
    gear = 1.0 if rs.WORDS[int(ref.word)][1] == "+" else -1.0
    step = jaxnav.planner.candidates.grid_step(
        float(s.omega_max), config.num_durations, config.first_arc_span
    )
    tau0 = abs(lengths[0]) / v
    rho = np.asarray(s.obstacle_radii)[near] + float(s.vehicle_radius)
    rows = []
    for k in range(-config.num_durations // 2, config.num_durations // 2):
        tau = tau0 + k * step
        if tau < 0:
            continue
        ells = lengths.copy()
        ells[0] = gear * v * tau
        m, P, means, covs = mean, cov, [], []
        for pieces in baseline.controls(steer, ells, r, v, config.dt, config.horizon):
            m, P = baseline.predict(m, P, pieces, config.dt, np.asarray(s.Q), config.model)
            means.append(m)
            covs.append(P)
        value = baseline.reward(
            means, covs, goal, float(s.goal_eps), np.asarray(s.obstacles)[near], rho, config.k_sigma
        )
        rows.append((value, float(np.hypot(*(means[-1][:2] - goal[:2]))), tau))
    return np.array(rows)


def test_enclosed_goal_with_fallback_best_returns_the_highest_reward_candidate():
    """Fallback "best": Status.NO_FEASIBLE still, and the decision (what simulate would execute) is
    the candidate of highest reward, ties to the one nearest the goal (the NumPy baseline's
    scores of the same candidates are the reference)."""
    s = enclosed_world()
    d = jaxnav.plan(s.belief, s, PLAN)
    assert int(d.status) == Status.NO_FEASIBLE and int(d.num_feasible) == 0
    assert_finite(d)
    scores = numpy_candidate_scores(s, PLAN, d.reference)
    assert np.all(scores[:, 0] < 0)  # the NumPy baseline agrees: nothing feasible
    best = scores[scores[:, 0] == scores[:, 0].max()]
    nearest = best[np.argmin(best[:, 1])]
    assert float(d.reward) == nearest[0] == recomputed_reward(d, s)
    np.testing.assert_allclose(d.first_arc, nearest[2], **tol(np.float64))
    # it moves (the stop would not): the first step drives the candidate's first arc
    assert int(d.family) == 0 and np.any(np.asarray(d.controls[0, :, 0]) != 0)


# ---------------------------------------------------------------------------------------
# no obstacles, and a thousand far-away ones

GOAL_IN_REACH = (2.5, 0.5, 0.3)  # the optimum (about 2.55 long) ends within N = 3 steps


def test_no_obstacles_takes_the_reference_path_to_the_goal():
    s = world(goal=GOAL_IN_REACH, pad=False)
    assert s.obstacles.shape == (0, 2)
    d = jaxnav.plan(s.belief, s, PLAN)
    assert int(d.status) == Status.REFERENCE and int(d.family) == 0
    np.testing.assert_array_equal(d.path.lengths[:5], d.reference.lengths)
    assert float(d.path.lengths[5]) == 0.0 and float(d.first_arc) == float(d.reference_first_arc)
    # the predicted mean ends on the goal (the path reaches it), and the reward counts
    # exactly the step ends in the goal area
    np.testing.assert_allclose(d.beliefs.mean[-1], s.goal, atol=1e-9)
    in_goal = np.sum((np.asarray(d.beliefs.mean[:, :2]) - GOAL_IN_REACH[:2]) ** 2, 1) <= 0.25
    assert float(d.reward) == in_goal.sum() >= 1
    margin = rw.obstacle_margin(d.beliefs.mean, d.beliefs.cov, params(s))
    assert float(margin) == np.finfo(np.float64).max  # finite, never inf


def test_far_obstacles_change_nothing():
    """PADDED_OBSTACLES (64) points 1e3 away: the same decision, bit for bit."""
    none = world(goal=GOAL_IN_REACH, pad=False)
    far = world(goal=GOAL_IN_REACH)
    assert far.obstacles.shape == (PADDED_OBSTACLES, 2)
    d0, d1 = jaxnav.plan(none.belief, none, PLAN), jaxnav.plan(far.belief, far, PLAN)
    for a, b in zip(jax.tree.leaves(d0), jax.tree.leaves(d1), strict=True):
        np.testing.assert_array_equal(a, b)


def test_far_obstacles_episode_reaches_the_goal():
    ep = jaxnav.simulate(KEY, world(goal=GOAL_IN_REACH, sigma=0.05), SEQ, max_steps=T)
    m = ep.metrics
    assert outcome(ep) == "goal" and bool(m.success) and not bool(m.collision)
    assert 1 <= int(m.steps) < T
    assert float(m.min_clearance) > 900  # the padding, 1e3 away, is the nearest obstacle


# ---------------------------------------------------------------------------------------
# huge coordinates

SHIFT = (1e4, 1e4)


def test_huge_coordinates_give_the_same_decision():
    """The world translated by (1e4, 1e4) decides as the original.

    float64: same status, feasible count and reward; first arc and predicted means (moved
    back) to the project's float64 tolerance: a translation by 1e4 costs 13 of 52 bits, the
    positions keep ~2e-12 absolute resolution.

    float32: the decision is kept too (same status, count and reward; the first arc to the
    project's float32 Reeds-Shepp bound), but positions are only resolved to ulp(1e4) ~ 1e-3:
    each of the N steps rounds the predicted mean by up to half of that.
    """
    base = world(NEAR, NEAR_RADII)
    d = jaxnav.plan(base.belief, base, PLAN)
    assert int(d.status) == Status.MODIFIED  # the obstacles matter in this world
    moved = world(NEAR, NEAR_RADII, shift=SHIFT)
    shift3 = np.array([*SHIFT, 0.0])
    for dtype, first_arc_tol, mean_atol in [
        (np.float64, tol(np.float64), tol(np.float64)["atol"]),
        (np.float32, RS_FLOAT32, N * float(np.spacing(np.float32(2e4)))),
    ]:
        s = moved.astype(dtype)
        dm = jaxnav.plan(s.belief, s, PLAN)
        assert dm.controls.dtype == dtype
        assert int(dm.status) == int(d.status)
        assert int(dm.num_feasible) == int(d.num_feasible)
        assert float(dm.reward) == float(d.reward)
        np.testing.assert_allclose(float(dm.first_arc), float(d.first_arc), **first_arc_tol)
        back = np.asarray(dm.beliefs.mean, np.float64) - shift3
        np.testing.assert_allclose(back, d.beliefs.mean, rtol=0, atol=mean_atol)


# ---------------------------------------------------------------------------------------
# huge and tiny uncertainty


def test_huge_uncertainty_is_reported_infeasible_without_nan():
    """std 1e2: both near obstacles are inside every predicted ellipse at every step, and no
    candidate reaches the goal area (4 away) within N = 3 steps at speed 1: every candidate
    scores -2 N, so does the best one returned, and the episode stops at once."""
    s = world(NEAR, NEAR_RADII, sigma=1e2)
    d = jaxnav.plan(s.belief, s, PLAN)
    assert int(d.status) == Status.NO_FEASIBLE and int(d.num_feasible) == 0
    assert_finite(d)
    assert float(d.reward) == -N * len(NEAR) == recomputed_reward(d, s)

    ep = jaxnav.simulate(KEY, s, SEQ, max_steps=T)
    assert outcome(ep) == "no_feasible" and int(ep.metrics.steps) == 0
    assert int(ep.statuses[0]) == Status.NO_FEASIBLE
    assert float(ep.rewards[0]) == -N * len(NEAR)  # standing still scores the same
    assert_finite(ep)


def assert_spd(covs):
    covs = np.asarray(covs).reshape(-1, 3, 3)
    np.testing.assert_array_equal(covs, np.swapaxes(covs, 1, 2))
    for P in covs:
        np.linalg.cholesky(P)  # raises unless positive definite
    assert np.all(np.linalg.eigvalsh(covs) > 0)


def test_tiny_uncertainty_decides_deterministically():
    """std 1e-9: the ellipses shrink to the obstacle disks (radius + vehicle radius).

    Covariances stay symmetric positive definite; the reward equals the deterministic count
    (goal-area step ends minus obstacle disks containing a step end) on the predicted means;
    and the decision is the one at std 1e-7, which is deterministic as well.
    """
    s = world(NEAR, NEAR_RADII, sigma=1e-9)
    d = jaxnav.plan(s.belief, s, PLAN)
    assert_finite(d)
    assert_spd(d.beliefs.cov)
    means = np.asarray(d.beliefs.mean)[:, :2]
    in_goal = np.sum((means - np.asarray(s.goal[:2])) ** 2, 1) <= float(s.goal_eps)
    dist = np.linalg.norm(means[:, None, :] - np.asarray(s.obstacles)[None], axis=-1)
    hits = dist <= np.asarray(s.obstacle_radii)[None] + float(s.vehicle_radius)
    assert float(d.reward) == in_goal.sum() - hits.sum()
    assert int(d.status) in (Status.REFERENCE, Status.MODIFIED) and float(d.reward) >= 0
    other = world(NEAR, NEAR_RADII, sigma=1e-7)
    d7 = jaxnav.plan(other.belief, other, PLAN)
    assert int(d7.status) == int(d.status) and int(d7.num_feasible) == int(d.num_feasible)
    assert float(d7.first_arc) == float(d.first_arc)


def test_tiny_uncertainty_episode_drives_the_straight_exactly():
    """std 1e-9, goal 4 ahead, nothing near: four steps of the straight at speed 1, then the
    mean is on the goal (after three it is 1 away, outside the goal area of radius 0.5)."""
    ep = jaxnav.simulate(KEY, world(sigma=1e-9), SEQ, max_steps=T)
    m = ep.metrics
    assert outcome(ep) == "goal" and int(m.steps) == 4
    assert np.all(np.asarray(ep.statuses[:4]) == Status.REFERENCE)
    # commanded lengths follow the estimated means, which are off by O(std) = O(1e-9)
    np.testing.assert_allclose(m.path_length, 4.0, rtol=0, atol=1e-8)
    assert float(m.goal_error) < 1e-6 and int(m.cusps) == 0
    assert_finite(ep)
    assert_spd(ep.covs)


# ---------------------------------------------------------------------------------------
# determinism

DETERMINISM_KEYS = jax.random.split(jax.random.key(11), 4)


@pytest.fixture(scope="module")
def near_world():
    return world(NEAR, NEAR_RADII, goal=(4.0, 1.0, 0.5))


def test_same_key_gives_a_bit_identical_episode(near_world):
    for key in DETERMINISM_KEYS[:2]:
        a = jaxnav.simulate(key, near_world, SEQ, max_steps=T)
        b = jaxnav.simulate(key, near_world, SEQ, max_steps=T)
        for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
            assert np.array_equal(x, y)


def test_simulate_many_equals_simulate_per_key(near_world):
    """Discrete leaves (outcome, steps, statuses, cusps) agree exactly; floating leaves to
    a few ulp (float64 tolerance), not bit for bit: the batched episode is a different XLA
    program (vmap batches the EKF's small matrix products and reductions), whose rounding
    differs in the last bits (2 ulp measured)."""
    many = sim.simulate_many(DETERMINISM_KEYS, near_world, SEQ, max_steps=T)
    assert len(set(np.asarray(many.true_poses[:, 0, 0]).tolist())) == len(DETERMINISM_KEYS)
    for i, key in enumerate(DETERMINISM_KEYS):
        one = jaxnav.simulate(key, near_world, SEQ, max_steps=T)
        for a, b in zip(jax.tree.leaves(one), jax.tree.leaves(many), strict=True):
            a, b = np.asarray(a), np.asarray(b[i])
            if np.issubdtype(a.dtype, np.floating):
                np.testing.assert_allclose(a, b, **tol(np.float64))
            else:
                np.testing.assert_array_equal(a, b)
