"""Closed loop: determinism, consistent metrics, termination, and vmap over keys."""

import logging

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import blocked_world, padded

from jaxnav import closed_loop as sim
from jaxnav import scenarios
from jaxnav.planner import PlannerConfig
from jaxnav.status import Outcome, Status

# The config, step limit, obstacle count (padded) and batch size of tests/test_degenerate.py:
# the same compiled programs.
CONFIG = PlannerConfig(num_durations=32, rule="sequential")
MAX_STEPS = 25
KEYS = jax.random.split(jax.random.key(3), 4)


def one_obstacle_world(obstacle, goal, sigma, vehicle_radius):
    points, radii = padded([obstacle])
    return scenarios.make_scenario(
        [0.0, 0.0, 0.0],
        goal,
        start_std=[sigma] * 3,
        actuator_std=[sigma] * 2,
        sensor_std=[sigma] * 3,
        obstacles=points,
        obstacle_radii=radii,
        vehicle_radius=vehicle_radius,
        goal_eps=0.04,
    )


def open_world(sigma=0.05):
    return one_obstacle_world([2.0, -1.5], [4.0, 1.0, 0.5], sigma, vehicle_radius=0.1)


@pytest.fixture(scope="module")
def batch():
    return sim.simulate_many(KEYS, open_world(), CONFIG, max_steps=MAX_STEPS)


def test_same_key_same_episode_bit_for_bit(batch):
    again = sim.simulate_many(KEYS, open_world(), CONFIG, max_steps=MAX_STEPS)
    for a, b in zip(jax.tree.leaves(batch), jax.tree.leaves(again), strict=True):
        np.testing.assert_array_equal(a, b)


def test_vmap_over_keys_equals_single_runs(batch):
    for i in (0, len(KEYS) - 1):
        one = sim.simulate(KEYS[i], open_world(), CONFIG, max_steps=MAX_STEPS)
        for a, b in zip(jax.tree.leaves(one), jax.tree.leaves(batch), strict=True):
            np.testing.assert_allclose(a, b[i], rtol=1e-9, atol=1e-12)


def test_a_shorter_step_limit_reuses_the_program_and_cuts_the_same_episode(batch):
    """max_steps is traced: limits up to 64 share one program. An episode cut at k steps
    is the full one's first k steps, ending with STEP_LIMIT."""
    compiled = sim._simulate_group_jit._cache_size()
    k = int(np.min(np.asarray(batch.metrics.steps))) - 1
    cut = sim.simulate_many(KEYS, open_world(), CONFIG, max_steps=k)
    assert sim._simulate_group_jit._cache_size() == compiled
    assert cut.means.shape == (len(KEYS), k + 1, 3) and cut.controls.shape[1] == k
    np.testing.assert_array_equal(cut.metrics.outcome, Outcome.STEP_LIMIT)
    np.testing.assert_array_equal(cut.metrics.steps, k)
    np.testing.assert_array_equal(cut.means, batch.means[:, : k + 1])
    np.testing.assert_array_equal(cut.controls, batch.controls[:, :k])


def test_a_repeated_call_compiles_nothing_and_a_new_step_limit_one_small_program(batch, caplog):
    """The episodes are assembled by one program per call shape, not an operation per leaf
    of the episode: the batch's call again compiles nothing; a new step limit compiles that
    program alone (the group's program is the batch's: the limit is traced)."""

    def compiled(max_steps):
        caplog.clear()
        with jax.log_compiles(), caplog.at_level(logging.WARNING):
            sim.simulate_many(KEYS, open_world(), CONFIG, max_steps=max_steps)
        return [r.getMessage() for r in caplog.records if r.getMessage().startswith("Compiling")]

    assert compiled(MAX_STEPS) == []
    new = compiled(MAX_STEPS + 1)  # a limit no other test here uses (the same history size)
    assert len(new) == 1 and "_joined" in new[0], new


def test_key_counts_with_the_same_group_size_share_one_program():
    """6, 12 and 18 keys all run groups of 6, in one program, with the same episodes, bit
    for bit: the later groups run from the threads, two of the 18 keys' at once."""
    keys = jax.random.split(jax.random.key(4), 18)
    compiled = sim._simulate_group_jit._cache_size()
    six = sim.simulate_many(keys[:6], open_world(), CONFIG, max_steps=MAX_STEPS)
    twelve = sim.simulate_many(keys[6:], open_world(), CONFIG, max_steps=MAX_STEPS)
    eighteen = sim.simulate_many(keys, open_world(), CONFIG, max_steps=MAX_STEPS)
    assert sim._simulate_group_jit._cache_size() == compiled + 1
    assert eighteen.means.shape == (18, MAX_STEPS + 1, 3)
    for a, b, c in zip(*map(jax.tree.leaves, (six, twelve, eighteen)), strict=True):
        np.testing.assert_array_equal(np.concatenate([a, b]), c)
    one = sim.simulate(keys[-1], open_world(), CONFIG, max_steps=MAX_STEPS)
    for a, b in zip(jax.tree.leaves(one), jax.tree.leaves(eighteen), strict=True):
        np.testing.assert_allclose(a, b[-1], rtol=1e-9, atol=1e-12)


def test_open_world_episodes_reach_the_goal_with_consistent_metrics(batch):
    m = batch.metrics
    assert np.all(np.asarray(m.outcome) == Outcome.GOAL)
    assert np.all(np.asarray(m.success)) and not np.any(np.asarray(m.collision))
    steps = np.asarray(m.steps)
    np.testing.assert_allclose(m.time, steps * CONFIG.dt)
    for i, n in enumerate(steps):
        statuses = np.asarray(batch.statuses[i])
        assert np.all(statuses[:n] >= 0) and statuses[n] == Status.AT_GOAL
        assert np.all(statuses[n + 1 :] == -1)
        # commanded distance: |v| * fraction * dt over the executed pieces
        us = np.asarray(batch.controls[i, :n])
        np.testing.assert_allclose(m.path_length[i], np.sum(np.abs(us[..., 0]) * us[..., 2]))
        # the final estimate is in the goal area (that is what ended the episode)
        mean = np.asarray(batch.means[i, n])
        assert np.sum((mean[:2] - [4.0, 1.0]) ** 2) <= 0.04
        # histories repeat the final state after the end
        np.testing.assert_array_equal(batch.means[i, n:], np.broadcast_to(mean, (26 - n, 3)))


def test_covariances_stay_symmetric_positive_definite(batch):
    covs = np.asarray(batch.covs).reshape(-1, 3, 3)
    np.testing.assert_allclose(covs, np.swapaxes(covs, 1, 2), atol=1e-15)
    assert np.all(np.linalg.eigvalsh(covs) > 0)


def test_collision_between_step_ends_is_detected_and_never_a_success():
    # The reward (13) looks at the predicted beliefs at step ends only; the true vehicle is
    # checked inside every step too. An obstacle halfway between two step ends, 0.25 off
    # the straight path, is 0.56 from both ends (outside the vehicle radius 0.3, so the
    # planner keeps the straight path) but 0.25 from the vehicle at x = 1.5: a collision in
    # step 2. Same shapes and config as the other tests: no new compilation.
    s = one_obstacle_world([1.5, 0.25], [4.0, 0.0, 0.0], 1e-4, vehicle_radius=0.3)
    ep = sim.simulate(jax.random.key(0), s, CONFIG, max_steps=MAX_STEPS)
    assert int(ep.statuses[0]) == 0  # the Reeds-Shepp optimum (a straight) was free
    assert int(ep.metrics.outcome) == Outcome.COLLISION
    assert bool(ep.metrics.collision) and not bool(ep.metrics.success)
    assert int(ep.metrics.steps) == 2
    np.testing.assert_allclose(ep.metrics.min_clearance, 0.25 - 0.3, atol=1e-3)


def test_blocked_start_ends_with_no_feasible_or_keeps_the_fallback():
    s = blocked_world()
    ep = sim.simulate(jax.random.key(1), s, CONFIG, max_steps=MAX_STEPS)
    assert Outcome(int(ep.metrics.outcome)) == Outcome.NO_FEASIBLE
    assert int(ep.metrics.steps) == 0 and int(ep.statuses[0]) == Status.NO_FEASIBLE
    compiled = sim._simulate_jit._cache_size()
    kept = sim.simulate(jax.random.key(1), s, CONFIG, max_steps=MAX_STEPS, stop_on_infeasible=False)
    assert sim._simulate_jit._cache_size() == compiled  # traced: the same program
    # the fallback (stand still, braked) is executed to the step limit, and nothing moves
    statuses = np.asarray(kept.statuses[: int(kept.metrics.steps)])
    assert np.all(statuses == Status.NO_FEASIBLE) and len(statuses) == MAX_STEPS
    assert int(kept.metrics.outcome) == Outcome.STEP_LIMIT
    poses = np.asarray(kept.true_poses)
    np.testing.assert_array_equal(poses, np.broadcast_to(poses[0], poses.shape))


def test_float32_scenario_runs_in_float32():
    s = open_world().astype(jnp.float32)
    ep = sim.simulate(jax.random.key(0), s, CONFIG, max_steps=MAX_STEPS)
    assert ep.means.dtype == jnp.float32 and ep.metrics.time.dtype == jnp.float32
    assert np.all(np.isfinite(np.asarray(ep.covs)))


def test_by_default_only_the_reward_rules_stop_on_no_feasible():
    """stop_on_infeasible=None: the paper's rules hand NO_FEASIBLE to a higher level (the
    episode ends), rule "chance" and MPPI execute their fallback and go on; a bool wins."""
    from jaxnav.mppi import MPPIConfig

    s = open_world()
    for config, stops in (
        (CONFIG, True),
        (PlannerConfig(rule="paper"), True),
        (PlannerConfig(), False),
        (MPPIConfig(), False),
    ):
        assert sim._check(s, config, MAX_STEPS, None) is stops
        assert sim._check(s, config, MAX_STEPS, not stops) is (not stops)
    with pytest.raises(ValueError, match="stop_on_infeasible must be a bool or None"):
        sim._check(s, CONFIG, MAX_STEPS, 0)
