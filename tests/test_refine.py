"""Gradient refinement (jaxnav.planner.refine): gradients, clearance, acceptance rule, dtypes.

Compile budget: every world here has the same number M of obstacles (the largest count of
the paper worlds used; smaller worlds are padded with obstacles 1 km away, which change no
score and no gradient) and the same name, so that ``plan`` compiles once per config: the
plain one and one refine config.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import FINITE_DIFF, assert_close, pad, uniform_world

from jaxnav import belief as belief_lib
from jaxnav import planner, scenarios
from jaxnav import reeds_shepp as rs
from jaxnav.planner import PlannerConfig, RefineConfig, refine, scoring
from jaxnav.planner import reward as reward_lib
from jaxnav.status import Status

G = 32
PAPER = ("paper-fig4a", "paper-fig4b", "paper-fig5")
BASE = PlannerConfig(rule="paper", num_durations=G)
REFINE = PlannerConfig(rule="paper", num_durations=G, refine=RefineConfig())
WRECK = dataclasses.replace(REFINE, refine=RefineConfig(learning_rate=1e3))
SGD = dataclasses.replace(REFINE, refine=RefineConfig(optimizer="sgd"))

refine_decision = jax.jit(refine.refine_decision)


def world(obstacles, start=(0.0, 0.0, 0.0), goal=(4.0, 1.5, 0.0), sigma=0.1):
    obstacles = np.asarray(obstacles, float).reshape(-1, 2)
    return pad(uniform_world(obstacles, start=start, goal=goal, sigma=sigma))


_obstacle_margin = jax.jit(reward_lib.obstacle_margin)


def margin(s, d):
    return float(_obstacle_margin(d.beliefs.mean, d.beliefs.cov, scoring.reward_params(s, 1.0)))


def terminal(s, path):
    return float(refine.terminal_error(s.start, path, s.goal, s.turning_radius))


def tolerance(s, path):
    return float(
        refine.goal_tolerance(s.start, s.goal, jnp.sum(jnp.abs(path.lengths)), s.start.dtype)
    )


def assert_self_consistent(s, d, config):
    """controls, beliefs, reward and first_arc of a decision are those of its path."""
    us, bs = scoring.predict(s.belief, d.path.steer, d.path.lengths, s, config)
    np.testing.assert_array_equal(us, d.controls)
    # the beliefs to rounding: XLA fuses the rollout differently in the decision's program
    # and in this eager call, so their last bits may differ (an eager and a vmapped rollout
    # of the same controls differed so in 163 of 200 random cases before the pieces' scan)
    assert_close(bs.mean, d.beliefs.mean)
    assert_close(bs.cov, d.beliefs.cov)
    params = scoring.reward_params(s, config.k_sigma)
    assert float(reward_lib.reward(bs.mean, bs.cov, params)) == float(d.reward)
    assert float(d.first_arc) == float(jnp.abs(d.path.lengths[0]) / s.v_max)


@pytest.fixture(scope="module")
def grazing():
    """A world whose selected candidate grazes an obstacle: margin 1.05, just outside.

    Without obstacles the plan from (0, 0, 0) to (4, 1.5, 0) is the word L+S+L+ at its own
    first arc (it reaches the goal); an obstacle is then put beside its second predicted
    mean, on the right, at 1.05 of the diagonal 1-σ ellipse. The candidate stays feasible and
    nearest to the goal, so it is still the one selected.
    """
    free = world([])
    d0 = planner.plan(free.belief, free, BASE)
    mean, cov = np.asarray(d0.beliefs.mean[1]), np.asarray(d0.beliefs.cov[1])
    normal = -np.array([-np.sin(mean[2]), np.cos(mean[2])])  # right of the heading
    t = 1.05 / np.sqrt(normal[0] ** 2 / cov[0, 0] + normal[1] ** 2 / cov[1, 1])
    s = world([mean[:2] + t * normal])
    d = planner.plan(s.belief, s, BASE)
    np.testing.assert_array_equal(d.path.lengths, d0.path.lengths)  # the same candidate
    return s, d


def test_loss_gradient_matches_central_differences(grazing):
    s, d = grazing
    # A generic point: every duration > 0.1 s and no segment boundary within 0.05 s of a
    # step boundary (1, 2, 3 s), where the controls have kinks; the obstacle term is active
    # (q about 1.1, temperature 0.05), so all three loss terms contribute.
    durations = jnp.abs(d.path.lengths) / s.v_max + jnp.array([0.13, 0.07, 0.11, 0.3, 0.2, 0.1])
    bounds = np.cumsum(np.asarray(durations))
    assert np.min(np.abs(bounds[:, None] - np.arange(1, 4)[None, :])) > 0.05
    value_and_grad = jax.jit(refine._value_and_grad, static_argnames="config")
    loss = jax.jit(refine.loss, static_argnames="config")
    value, grad = value_and_grad(durations, s.belief, s, d.path, REFINE)
    assert float(value) == pytest.approx(float(loss(durations, s.belief, s, d.path, REFINE)))
    h = 1e-5
    fd = []
    for i in range(6):
        e = jnp.zeros(6).at[i].set(h)
        plus = loss(durations + e, s.belief, s, d.path, REFINE)
        minus = loss(durations - e, s.belief, s, d.path, REFINE)
        fd.append((plus - minus) / (2 * h))
    assert np.max(np.abs(np.asarray(grad))) > 0.1  # not a flat point
    np.testing.assert_allclose(grad, np.array(fd), **FINITE_DIFF)


def test_refinement_clears_a_grazed_obstacle(grazing):
    s, d = grazing
    before = margin(s, d)
    assert 1.0 < before < 1.06
    assert terminal(s, d.path) <= tolerance(s, d.path)  # the original reaches the goal
    r = planner.plan(s.belief, s, REFINE)
    after = margin(s, r)
    print(f"grazing margin before {before:.4f}, after {after:.4f}")
    assert after > before + 0.5
    assert float(r.reward) >= float(d.reward)
    assert terminal(s, r.path) <= tolerance(s, d.path)
    assert int(r.status) == Status.MODIFIED
    assert_self_consistent(s, r, REFINE)


def test_refinement_never_makes_a_decision_worse():
    worlds = [pad(scenarios.load(n)) for n in PAPER]
    rng = np.random.default_rng(3)
    for _ in range(5):
        goal = (rng.uniform(2, 5), rng.uniform(-2, 2), rng.uniform(-np.pi, np.pi))
        obstacles = rng.uniform([0.5, -2.0], [4.5, 2.0], size=(6, 2))
        worlds.append(world(obstacles, goal=goal, sigma=float(rng.uniform(0.05, 0.25))))
    changed = 0
    for s in worlds:
        d = planner.plan(s.belief, s, BASE)
        r = planner.plan(s.belief, s, REFINE)
        assert float(r.reward) >= float(d.reward)
        assert terminal(s, r.path) <= max(terminal(s, d.path), tolerance(s, d.path))
        assert np.all(np.isfinite(np.asarray(r.path.lengths)))
        assert_self_consistent(s, r, REFINE)
        signs = np.sign(np.asarray(r.path.lengths))
        assert np.all((signs == 0) | (signs == np.asarray(refine.gears(d.path))))
        if not np.array_equal(r.path.lengths, d.path.lengths):
            changed += 1
            assert int(r.status) == Status.MODIFIED
        else:
            assert int(r.status) == int(d.status)
    assert changed >= len(worlds) // 2  # the acceptance branch is exercised


def test_acceptance_rule_rejects_a_wrecked_path(grazing):
    s, d = grazing
    # Adam at learning rate 1e3 moves every duration by ~1e3 s per step: the proposal is
    # far longer (loss up by ~0.01/s), so the rule must keep the original, bit for bit.
    refine_decision(s.belief, s, d, REFINE)
    compiled = refine_decision._cache_size()
    kept = refine_decision(s.belief, s, d, WRECK)
    for a, b in zip(jax.tree.leaves(kept), jax.tree.leaves(d), strict=True):
        np.testing.assert_array_equal(a, b)
    # the learning rate is traced: REFINE's program ran WRECK
    assert refine_decision._cache_size() == compiled


def as32(tree):
    return jax.tree.map(
        lambda x: x.astype(jnp.float32) if jnp.issubdtype(x.dtype, jnp.floating) else x, tree
    )


@pytest.fixture(scope="module")
def grazing32(grazing):
    """The grazing world and decision in float32, refined by SGD."""
    s, d = grazing
    s32, d32 = s.astype(jnp.float32), as32(d)
    b32 = belief_lib.Belief(s32.start, s32.start_cov)
    return s32, b32, d32, refine_decision(b32, s32, d32, SGD)


def test_sgd_in_float32_keeps_dtype_and_durations_nonnegative(grazing32):
    s, _, d, r = grazing32
    for new, old in zip(jax.tree.leaves(r), jax.tree.leaves(d), strict=True):
        assert new.dtype == old.dtype
        assert np.all(np.isfinite(np.asarray(new)))
    assert int(r.status) == Status.MODIFIED  # SGD refined it
    signs = np.sign(np.asarray(r.path.lengths))
    assert np.all((signs == 0) | (signs == np.asarray(refine.gears(d.path))))  # durations >= 0
    print(f"float32 SGD: grazing margin before {margin(s, d):.4f}, after {margin(s, r):.4f}")
    assert margin(s, r) > margin(s, d) + 0.1
    assert float(r.reward) >= float(d.reward)
    assert terminal(s, r.path) <= max(terminal(s, d.path), tolerance(s, d.path))


@pytest.mark.parametrize("status", [Status.NO_FEASIBLE, Status.AT_GOAL])
def test_no_feasible_and_at_goal_decisions_are_not_refined(grazing32, status):
    s, b, d, _ = grazing32  # the same decision as MODIFIED is refined (test above)
    d = d._replace(status=jnp.asarray(status, jnp.int32))
    kept = refine_decision(b, s, d, SGD)
    for a, b_ in zip(jax.tree.leaves(kept), jax.tree.leaves(d), strict=True):
        np.testing.assert_array_equal(a, b_)


def test_config_accepts_zero_weights():
    """Zero weights are allowed (bad ones are refused: tests/test_bad_input.py)."""
    settings = RefineConfig(time_weight=0, goal_weight=0)
    assert (settings.time_weight, settings.goal_weight) == (0.0, 0.0)
    assert PlannerConfig().refine is None


def test_gears_fill_zero_segments_without_cusps():
    p = rs.Path(jnp.array([1, 0, 1, 0, 0, 0]), jnp.array([0.0, -2.0, 0.0, 1.0, 0.0, 0.0]), 0)
    assert refine.gears(p).tolist() == [-1, -1, -1, 1, 1, 1]
    assert refine.gears(p._replace(lengths=jnp.zeros(6))).tolist() == [1] * 6
