"""plan(): selection rules against brute force and the sequential baseline, statuses, jit."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import blocked_world, pad, padded, uniform_world

import jaxnav
from jaxnav import baseline, planner, scenarios
from jaxnav._checks import is_option, register_config
from jaxnav.planner import PlannerConfig, decision, scoring
from jaxnav.planner import candidates as cand
from jaxnav.planner import reward as reward_lib
from jaxnav.planner.config import FALLBACKS, RULES
from jaxnav.status import Status

G = 32
PAPER = PlannerConfig(rule="paper", num_durations=G)
SEQUENTIAL = PlannerConfig(num_durations=G, rule="sequential")
RISK = PlannerConfig(num_durations=G, rule="risk")
NAMES = ("paper-fig4a", "paper-fig4b", "paper-fig5", "paper-fig2")


def world(obstacles, **kw):
    """uniform_world with ``obstacles`` padded to the tests' one obstacle count."""
    points, radii = padded(obstacles)
    return uniform_world(points, obstacle_radii=radii, **kw)


def load(name):
    """A shipped scenario, padded to the tests' one obstacle count (the same decisions)."""
    return pad(scenarios.load(name))


def all_scores(s, config):
    """Every candidate of the grid, scored one at a time by the NumPy baseline
    (:func:`jaxnav.baseline.score_path`, an independent prediction and reward): the
    brute-force reference. Returns the valid candidates and (reward, distance, length)."""
    step = cand.grid_step(s.omega_max, config.num_durations, config.first_arc_span)
    cs, _ = cand.generate(s.start, s.goal, s.turning_radius, s.v_max, config.num_durations, step)
    valid = np.flatnonzero(np.asarray(cs.valid))
    steer, lengths = np.asarray(cs.path.steer), np.asarray(cs.path.lengths)
    rows = [
        baseline.score_path(s.start, s.start_cov, steer[i], lengths[i], s, config) for i in valid
    ]
    return valid, np.array(rows)


@pytest.mark.parametrize("name", NAMES)
def test_paper_rule_picks_the_nearest_feasible_candidate(name):
    s = load(name)
    d = planner.plan(s.belief, s, PAPER)
    _, rows = all_scores(s, PAPER)
    value, distance = rows[:, 0], rows[:, 1]
    feasible = value >= 0
    assert int(d.num_feasible) == feasible.sum() > 0
    assert float(d.reward) >= 0
    dist = np.linalg.norm(np.asarray(d.beliefs.mean[-1, :2] - s.goal[:2]))
    np.testing.assert_allclose(dist, distance[feasible].min(), rtol=1e-12)


@pytest.mark.parametrize("name", NAMES)
def test_sequential_rule_equals_the_numpy_baseline_on_paper_scenarios(name):
    s = load(name)
    d = planner.plan(s.belief, s, SEQUENTIAL)
    ref = baseline.decide(s.start, s.start_cov, s, SEQUENTIAL)
    assert ref.feasible == (int(d.status) != Status.NO_FEASIBLE)
    np.testing.assert_allclose(d.path.lengths[:5], ref.lengths, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(d.first_arc, ref.first_arc, rtol=1e-12)
    assert float(d.reward) == ref.reward


def test_sequential_rule_equals_the_baseline_on_random_worlds():
    rng = np.random.default_rng(7)
    agree = 0
    for _ in range(12):
        goal = (rng.uniform(2, 5), rng.uniform(-2, 2), rng.uniform(-np.pi, np.pi))
        obstacles = rng.uniform([0.5, -2.0], [4.5, 2.0], size=(6, 2))
        s = world(obstacles, goal=goal, sigma=float(rng.uniform(0.05, 0.25)))
        d = planner.plan(s.belief, s, SEQUENTIAL)
        ref = baseline.decide(s.start, s.start_cov, s, SEQUENTIAL)
        assert ref.feasible == (int(d.status) != Status.NO_FEASIBLE)
        if ref.feasible:
            np.testing.assert_allclose(d.first_arc, ref.first_arc, rtol=1e-12)
            assert float(d.reward) == ref.reward
            agree += 1
    assert agree >= 6  # the random worlds exercise the feasible branch, not only fallbacks


# The options no other test runs end to end, together in one program: the paper's Euler
# model, a 2-sigma ellipse, a 2-step horizon of 0.5 s steps (k_sigma and dt are traced).
UNUSUAL = dataclasses.replace(SEQUENTIAL, model="euler", k_sigma=2.0, horizon=2, dt=0.5)


def test_unusual_options_equal_the_numpy_baseline():
    rng = np.random.default_rng(11)
    cases = [load(name) for name in NAMES]
    for _ in range(8):
        goal = (rng.uniform(1.5, 3.5), rng.uniform(-1.5, 1.5), rng.uniform(-np.pi, np.pi))
        obstacles = rng.uniform([0.5, -1.5], [3.5, 1.5], size=(6, 2))
        cases.append(world(obstacles, goal=goal, sigma=float(rng.uniform(0.05, 0.25))))
    decisions = [planner.plan(s.belief, s, UNUSUAL) for s in cases]
    feasible = 0
    for s, d in zip(cases, decisions, strict=True):
        ref = baseline.decide(s.start, s.start_cov, s, UNUSUAL)
        assert ref.feasible == (int(d.status) != Status.NO_FEASIBLE), s.name
        assert d.controls.shape[0] == 2 and d.beliefs.mean.shape == (2, 3)
        if ref.feasible:
            np.testing.assert_allclose(d.first_arc, ref.first_arc, rtol=1e-12, err_msg=s.name)
            assert float(d.reward) == ref.reward, s.name
            feasible += 1
    assert feasible >= 4  # the feasible branch is exercised, not only the fallbacks'
    # and the options matter: the default model and a 1-sigma ellipse decide otherwise
    plain = dataclasses.replace(UNUSUAL, model="arc", k_sigma=1.0)
    assert any(
        float(planner.plan(s.belief, s, plain).first_arc) != float(d.first_arc)
        for s, d in zip(cases, decisions, strict=True)
    )


def test_reference_status_when_the_optimum_is_free():
    s = world(np.zeros((0, 2)))
    d = planner.plan(s.belief, s, PAPER)
    ref = planner.plan(s.belief, s, SEQUENTIAL)
    assert int(ref.status) == Status.REFERENCE
    np.testing.assert_allclose(ref.path.lengths[:5], ref.reference.lengths, rtol=1e-12)
    valid, rows = all_scores(s, PAPER)
    assert np.all(rows[:, 0] >= 0)  # no obstacles: every candidate is feasible
    assert d.num_feasible.shape == () and int(d.num_feasible) == len(valid)
    assert float(d.reward) >= 0


def test_blocked_world_reports_no_feasible_and_stops():
    s = blocked_world()
    for config in (PAPER, SEQUENTIAL, RISK):
        d = planner.plan(s.belief, s, config)
        assert int(d.status) == Status.NO_FEASIBLE
        assert int(d.num_feasible) == 0
        np.testing.assert_array_equal(d.controls[..., :2], 0.0)
        np.testing.assert_allclose(d.controls[..., 2].sum(-1), 1.0)
        assert np.all(np.isfinite(np.asarray(d.beliefs.cov)))
        assert np.isfinite(float(d.reward))


def test_fallback_best_returns_the_highest_reward_candidate():
    """... from the program of fallback "stop": the choice is traced, as the numbers are."""
    s = blocked_world()
    stop = planner.plan(s.belief, s, PAPER)
    before = decision._plan_jit._cache_size()
    config = dataclasses.replace(PAPER, fallback="best")
    d = planner.plan(s.belief, s, config)
    assert decision._plan_jit._cache_size() == before
    _, rows = all_scores(s, config)
    assert int(d.status) == int(stop.status) == Status.NO_FEASIBLE
    assert float(d.reward) == rows[:, 0].max() < 0
    assert np.any(np.asarray(d.controls[..., 0]) != 0)
    np.testing.assert_array_equal(stop.controls[..., :2], 0.0)
    # the choice is a leaf as its index; a config rebuilt from concrete leaves has its name
    assert jax.tree.leaves(config) != jax.tree.leaves(PAPER)
    assert jax.tree.map(lambda x: x, config).fallback == "best"
    # a config closed over in a user's jit keeps its name: the test is a bool array too
    for value in ("best", np.int32(FALLBACKS.index("best"))):
        assert bool(~is_option(value, "stop", FALLBACKS))
        assert not bool(~is_option(value, "best", FALLBACKS))
    with pytest.raises(ValueError, match="PlannerConfig has no fields"):
        register_config(PlannerConfig, ("k_sigma",), choices={"colour": ("red",)})
    with pytest.raises(ValueError, match=r"choice fields \['rule'\] must be traced"):
        register_config(PlannerConfig, ("k_sigma",), choices={"rule": RULES})


def test_at_goal_stands_still():
    s = world(np.zeros((0, 2)), goal=(0.05, 0.0, 1.0))
    d = planner.plan(s.belief, s, PAPER)
    assert int(d.status) == Status.AT_GOAL
    np.testing.assert_array_equal(d.controls[..., :2], 0.0)


def test_risk_rule_picks_a_goal_reaching_candidate_away_from_obstacles():
    s = world(np.array([[2.0, 0.05]]))
    d = planner.plan(s.belief, s, RISK)
    end = jaxnav.reeds_shepp.integrate(s.start, (d.path.steer, d.path.lengths), 1.0)
    np.testing.assert_allclose(end[:2], s.goal[:2], atol=1e-9)
    params = scoring.reward_params(s, 1.0)
    margin = reward_lib.obstacle_margin(d.beliefs.mean, d.beliefs.cov, params)
    assert float(d.reward) >= 0 and float(margin) > 1


def test_decision_reward_is_the_reward_of_its_beliefs():
    s = load("paper-fig4b")
    d = planner.plan(s.belief, s, PAPER)
    params = scoring.reward_params(s, 1.0)
    assert float(reward_lib.reward(d.beliefs.mean, d.beliefs.cov, params)) == float(d.reward)
    us = jaxnav.reeds_shepp.controls((d.path.steer, d.path.lengths), 1.0, 1.0, 1.0, 3)
    np.testing.assert_allclose(us, d.controls, rtol=1e-12, atol=1e-15)


def test_second_call_compiles_nothing():
    s = load("paper-fig4a")
    planner.plan(s.belief, s, PAPER)
    before = decision._plan_jit._cache_size()
    moved = jaxnav.Belief(s.start + jnp.array([0.1, 0.0, 0.0]), s.start_cov)
    planner.plan(moved, s.with_uncertainty(0.3), PAPER)
    assert decision._plan_jit._cache_size() == before


def test_changing_a_number_compiles_nothing_and_the_new_number_is_used():
    """The traced numbers (k_sigma, risk_weight, span) reuse the program, and its decision
    is bit for bit that of a program compiled with the numbers as constants."""
    s = load("paper-fig4b")
    planner.plan(s.belief, s, RISK)
    before = decision._plan_jit._cache_size()
    config = dataclasses.replace(RISK, k_sigma=2.5, risk_weight=4.0, first_arc_span=3.0)
    d = planner.plan(s.belief, s, config)
    assert decision._plan_jit._cache_size() == before
    args = decision._boundary(s.belief, s, config)
    folded = jax.jit(lambda b, s_, t: planner.plan_core(b, s_, config, t))(*args[:2], args[3])
    assert not np.array_equal(d.controls, planner.plan(s.belief, s, RISK).controls)
    for a, b in zip(jax.tree.leaves(d), jax.tree.leaves(folded), strict=True):
        np.testing.assert_array_equal(a, b)
    # the static fields are the pytree's structure (a new program), the numbers its leaves
    structure = jax.tree.structure
    assert structure(config) == structure(RISK) != structure(dataclasses.replace(RISK, horizon=2))


def test_float32_in_float32_out():
    s = load("paper-fig4a").astype(jnp.float32)
    d = planner.plan(s.belief, s, PAPER)
    assert d.controls.dtype == jnp.float32 and d.beliefs.cov.dtype == jnp.float32
    d64 = planner.plan(load("paper-fig4a").belief, load("paper-fig4a"), PAPER)
    assert d64.controls.dtype == jnp.float64
    assert int(d.status) == int(d64.status)


def test_vmap_over_beliefs_equals_a_loop():
    s = load("paper-fig4a")
    means = s.start[None, :] + jnp.array([[0.0, 0.0, 0.0], [0.2, -0.1, 0.1], [-0.3, 0.2, -0.2]])
    covs = jnp.broadcast_to(s.start_cov, (3, 3, 3))
    _, traced, _, _ = decision._boundary(s.belief, s, PAPER)

    def one_plan(m, c, s_):
        return planner.plan_core(jaxnav.Belief(m, c), s_, PAPER)

    batched = jax.jit(jax.vmap(one_plan, in_axes=(0, 0, None)))(means, covs, traced)
    for i in range(3):
        one = planner.plan(jaxnav.Belief(means[i], covs[i]), s, PAPER)
        np.testing.assert_allclose(batched.controls[i], one.controls, rtol=1e-9, atol=1e-12)
        assert int(batched.status[i]) == int(one.status)
