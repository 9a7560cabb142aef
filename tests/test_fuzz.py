"""Property tests over random worlds and beliefs (hypothesis; profiles in conftest.py).

``plan`` and ``simulate`` on random scenarios: start, goal, up to 8 obstacles near them with
random radii, vehicle radius and limits, and start / actuator / sensor standard deviations
from 1e-4 to 3, independently; ``plan`` also from a random belief (mean off the start, a
random full covariance) and in float32 as in float64. Every world is padded to
:data:`helpers.PADDED_OBSTACLES` obstacles and run with Algorithm 1 (the configs of
tests/test_degenerate.py), so the whole file compiles ``plan`` twice (float64, float32) and
``simulate`` twice (``stop_on_infeasible`` on and off), and each example only runs.

Covered elsewhere, not repeated here: ``reeds_shepp.shortest`` reaches its goal with a finite
length (tests/test_reeds_shepp.py, ``test_hypothesis_pairs``), and the EKF keeps covariances
symmetric positive definite over long random runs (tests/test_belief.py,
``test_covariances_stay_symmetric_positive_definite``).
"""

import dataclasses

import jax
import numpy as np
from helpers import padded
from hypothesis import given
from hypothesis import strategies as st

import jaxnav
from jaxnav import planner
from jaxnav.belief import Belief
from jaxnav.planner import PlannerConfig, scoring
from jaxnav.planner import reward as rw
from jaxnav.scenarios import make_scenario
from jaxnav.status import Outcome, Status

# The configs of tests/test_degenerate.py: simulate with fallback "stop", plan with "best".
SEQ = PlannerConfig(num_durations=32, rule="sequential")
PLAN = dataclasses.replace(SEQ, fallback="best")
T = 25  # step limit, as tests/test_degenerate.py

coordinate = st.floats(-6.0, 6.0)
yaw = st.floats(-2 * np.pi, 2 * np.pi)
log_std = st.floats(-4.0, np.log10(3.0))  # std from 1e-4 to 3, log-uniform


@st.composite
def worlds(draw):
    """A random scenario: poses, up to 8 obstacles near them, limits, noise, goal area."""
    start = [draw(coordinate), draw(coordinate), draw(yaw)]
    goal = [draw(coordinate), draw(coordinate), draw(yaw)]
    m = draw(st.integers(0, 8))
    points = [[draw(coordinate), draw(coordinate)] for _ in range(m)]
    radii = [draw(st.floats(0.0, 0.5)) for _ in range(m)]
    obstacles, obstacle_radii = padded(points, radii)
    stds = {name: 10.0 ** draw(log_std) for name in ("start", "actuator", "sensor")}
    return make_scenario(
        start,
        goal,
        start_std=[stds["start"]] * 3,
        actuator_std=[stds["actuator"]] * 2,
        sensor_std=[stds["sensor"]] * 3,
        obstacles=obstacles,
        obstacle_radii=obstacle_radii,
        vehicle_radius=draw(st.floats(0.0, 0.3)),
        v_max=draw(st.floats(0.3, 2.0)),
        omega_max=draw(st.floats(0.3, 2.0)),
        goal_eps=draw(st.floats(0.01, 1.0)),
    )


@st.composite
def beliefs(draw, scenario):
    """A belief near the start: mean off by up to 1, covariance L Lᵀ with a random L."""
    mean = np.asarray(scenario.start) + [draw(st.floats(-1.0, 1.0)) for _ in range(3)]
    scale = 10.0 ** draw(st.floats(-4.0, 0.0))
    lower = np.zeros((3, 3))
    for i in range(3):  # condition number of L Lᵀ at most ~50
        lower[i, i] = draw(st.floats(0.3, 1.0))
        for j in range(i):
            lower[i, j] = draw(st.floats(-0.5, 0.5))
    return Belief(mean, scale**2 * lower @ lower.T)


def assert_finite(tree):
    for leaf in jax.tree.leaves(tree):
        leaf = np.asarray(leaf)
        if np.issubdtype(leaf.dtype, np.floating):
            assert np.all(np.isfinite(leaf)), leaf


def assert_consistent_decision(d, b, s):
    """A decision's status, feasible count, reward and controls agree with each other."""
    assert_finite(d)
    status = int(d.status)
    assert status in (Status.REFERENCE, Status.MODIFIED, Status.NO_FEASIBLE, Status.AT_GOAL)
    assert 0 <= int(d.num_feasible) <= planner.num_candidates(PLAN)
    # the reward reported is that of the returned controls' predicted beliefs
    params = scoring.reward_params(s.astype(d.controls.dtype), PLAN.k_sigma)
    assert float(d.reward) == float(rw.reward(d.beliefs.mean, d.beliefs.cov, params))
    assert float(d.reward) == round(float(d.reward))
    # at the goal exactly when the belief mean is in the goal area (same dtype as plan)
    mean = np.asarray(b.mean, d.controls.dtype)
    goal = np.asarray(s.goal, d.controls.dtype)
    in_goal = np.sum((mean[:2] - goal[:2]) ** 2) <= np.asarray(s.goal_eps, d.controls.dtype)
    assert (status == Status.AT_GOAL) == bool(in_goal)
    if status != Status.AT_GOAL:
        assert (status == Status.NO_FEASIBLE) == (int(d.num_feasible) == 0)
    if status in (Status.REFERENCE, Status.MODIFIED):
        assert float(d.reward) >= 0
    if status == Status.NO_FEASIBLE:  # fallback "best": the best candidate, still below 0
        assert float(d.reward) < 0
    if status == Status.AT_GOAL:  # done: stand still
        np.testing.assert_array_equal(d.controls[..., :2], 0.0)
    fractions = np.asarray(d.controls[..., 2], np.float64)
    assert np.all(fractions >= 0) and np.all(fractions <= 1)
    np.testing.assert_allclose(fractions.sum(-1), 1.0, atol=1e-5)


@given(
    scenario=worlds(),
    data=st.data(),
    dtype=st.sampled_from([np.float64, np.float32]),
)
def test_plan_is_finite_and_consistent(scenario, data, dtype):
    s = scenario.astype(dtype)
    b = data.draw(beliefs(s))
    b = Belief(np.asarray(b.mean, dtype), np.asarray(b.cov, dtype))
    d = jaxnav.plan(b, s, PLAN)
    assert d.controls.dtype == dtype
    assert_consistent_decision(d, b, s)


@given(scenario=worlds(), seed=st.integers(0, 2**32 - 1), stop=st.booleans())
def test_simulate_terminates_with_consistent_metrics(scenario, seed, stop):
    ep = jaxnav.simulate(jax.random.key(seed), scenario, SEQ, max_steps=T, stop_on_infeasible=stop)
    assert_finite(ep)
    m = ep.metrics
    outcome, steps = int(m.outcome), int(m.steps)
    assert outcome in (Outcome.GOAL, Outcome.COLLISION, Outcome.NO_FEASIBLE, Outcome.STEP_LIMIT)
    assert bool(m.success) == (outcome == Outcome.GOAL)
    assert bool(m.collision) == (outcome == Outcome.COLLISION) == (float(m.min_clearance) < 0)
    assert not (bool(m.success) and bool(m.collision))
    assert 0 <= steps <= T and float(m.time) == steps * SEQ.dt
    assert (outcome == Outcome.STEP_LIMIT) == (steps == T and outcome != Outcome.COLLISION)
    if not stop:
        assert outcome != Outcome.NO_FEASIBLE
    statuses = np.asarray(ep.statuses)
    # one decision per executed step, and the final one (if any) that ended the episode
    assert np.all(statuses[:steps] >= 0) and np.all(statuses[steps + 1 :] == -1)
    if outcome == Outcome.GOAL:
        assert statuses[steps] == Status.AT_GOAL
    if outcome == Outcome.NO_FEASIBLE:
        assert statuses[steps] == Status.NO_FEASIBLE
    assert np.all(statuses[:steps] != Status.AT_GOAL)  # Status.AT_GOAL ends the episode
    us = np.asarray(ep.controls)
    np.testing.assert_array_equal(us[steps:], 0.0)  # nothing executed after the end
    driven = np.sum(np.abs(us[..., 0]) * us[..., 2]) * SEQ.dt
    assert float(m.path_length) >= 0
    np.testing.assert_allclose(float(m.path_length), driven, rtol=1e-12, atol=1e-12)
    assert 0 <= int(m.cusps) <= max(0, 7 * steps - 1)
    covs = np.asarray(ep.covs)
    np.testing.assert_array_equal(covs, np.swapaxes(covs, 1, 2))
    for P in covs:
        np.linalg.cholesky(P)  # raises unless positive definite
    goal_error = np.linalg.norm(np.asarray(ep.true_poses[steps, :2] - scenario.goal[:2]))
    np.testing.assert_allclose(float(m.goal_error), goal_error, rtol=1e-12, atol=1e-12)
