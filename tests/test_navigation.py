"""The default planner navigates: the cost-to-go in rule "chance", the lattice family, the
expected updates of the collision bound, WAIT, and closed-loop success with binomial bands.
"""

import dataclasses
import logging
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import pad, padded, uniform_world

import jaxnav
from jaxnav import costtogo as ctg
from jaxnav import planner
from jaxnav.planner import PlannerConfig, rules, scoring
from jaxnav.planner import candidates as cand
from jaxnav.status import Outcome

SMALL = PlannerConfig(num_durations=16)


@pytest.fixture(scope="module")
def detour():
    s = jaxnav.scenarios.load("wall-detour")
    return s, ctg.build(s, SMALL.lattice)


def test_plan_with_a_prebuilt_table_is_plan_with_the_memoised_one(detour):
    s, table = detour
    built = planner.plan(s.belief, s, SMALL, table=table)
    memo = planner.plan(s.belief, s, SMALL)
    np.testing.assert_array_equal(np.asarray(built.controls), np.asarray(memo.controls))
    assert float(built.risk) == float(memo.risk)


def test_plan_refuses_a_table_built_for_another_world(detour):
    s, table = detour
    other = jaxnav.scenarios.load("slalom")
    with pytest.raises(ValueError, match="table was built for another"):
        planner.plan(other.belief, other, SMALL, table=table)
    with pytest.raises(ValueError, match="resolution"):
        coarse = dataclasses.replace(SMALL, lattice=ctg.Lattice(headings=16))
        planner.plan(s.belief, s, coarse, table=table)
    with pytest.raises(ValueError, match="CostToGo"):
        planner.plan(s.belief, s, SMALL, table=np.zeros(3))


def test_the_paper_rules_need_no_table_and_keep_their_families():
    paper = PlannerConfig(rule="paper")
    assert paper.families == ("words", "arc") and not planner.uses_table(paper)
    assert PlannerConfig().families == cand.FAMILIES and planner.uses_table(PlannerConfig())
    rs_only = PlannerConfig(cost_to_go="reeds-shepp", families=("words", "arc"))
    assert not planner.uses_table(rs_only)
    with pytest.raises(ValueError, match="cost_to_go"):
        PlannerConfig(cost_to_go="dijkstra")
    with pytest.raises(ValueError, match="lattice"):
        PlannerConfig(lattice=0.2)
    with pytest.raises(ValueError, match="risk_updates"):
        PlannerConfig(risk_updates=1)


def test_lattice_family_starts_with_each_first_arc_then_follows_the_table(detour):
    s, table = detour
    g, step = 16, cand.grid_step(1.0, 16, 2 * math.pi)
    cs, _ = cand.generate(s.start, s.goal, 1.0, 1.0, g, step, ("arc", "lattice"), table, 3.0)
    arc, lattice = cs.family == 1, cs.family == 2
    assert int(arc.sum()) == int(lattice.sum()) == 6 * g
    np.testing.assert_array_equal(
        np.asarray(cs.path.lengths[arc][:, 0]), np.asarray(cs.path.lengths[lattice][:, 0])
    )
    # the candidate with no first arc is the table's greedy path over the horizon
    pure = np.flatnonzero(np.asarray(lattice & (cs.offset == 0)))[0]
    length = float(jnp.sum(jnp.abs(cs.path.lengths[pure])))
    assert length >= 3.0 * float(s.v_max)  # it covers the horizon
    end = jaxnav.reeds_shepp.integrate(s.start, (cs.path.steer[pure], cs.path.lengths[pure]), 1.0)
    assert float(ctg.lookup(table, end)) < float(ctg.lookup(table, s.start)) - 2.5


def test_chance_progress_is_the_table_not_reeds_shepp(detour):
    """Recomputed outside plan: horizon time + the table's value at the predicted end."""
    s, table = detour
    cs, sc = planner.evaluate(s.belief, s, SMALL, table=table)
    length = jnp.sum(jnp.abs(cs.path.lengths), axis=1)
    rest = jax.jit(jax.vmap(ctg.lookup, in_axes=(None, 0)))(table, sc.beliefs.mean[:, -1])
    want = np.asarray(jnp.minimum(length / s.v_max, 3.0) + rest)
    finite = np.isfinite(want)
    np.testing.assert_allclose(np.asarray(sc.progress)[finite], want[finite], rtol=1e-9)
    assert np.all(np.isinf(np.asarray(sc.progress)[~finite]))


def _three_obstacle_world():
    obstacles, radii = padded([[2.0, 0.5], [1.4, -0.6], [3.0, 1.2]], None)
    return uniform_world(
        obstacles, obstacle_radii=radii, sigma=0.15, vehicle_radius=0.1, goal=(4.0, 0.0, 0.0)
    )


def test_expected_updates_change_only_the_steps_after_the_first():
    s = _three_obstacle_world()
    config = dataclasses.replace(SMALL, cost_to_go="reeds-shepp", families=("words", "arc"))
    d = planner.plan(s.belief, s, config)

    def replace(**kw):
        return dataclasses.replace(config, **kw)

    horizon_risk = jax.jit(scoring.horizon_risk)  # one program per config, not op by op
    bs = jaxnav.belief.rollout(s.belief, d.controls, 1.0, s.Q)
    with_updates = horizon_risk(s.belief, d.controls, bs, s, config)
    open_loop = horizon_risk(s.belief, d.controls, bs, s, replace(risk_updates=False))
    assert float(with_updates) <= float(open_loop)
    one = d.controls[:1]
    bs1 = jaxnav.belief.rollout(s.belief, one, 1.0, s.Q)
    first = [
        float(horizon_risk(s.belief, one, bs1, s, replace(horizon=1, risk_updates=flag)))
        for flag in (True, False)
    ]
    assert first[0] == first[1]


def test_expected_update_rollout_keeps_the_means_and_shrinks_the_covariances():
    s = _three_obstacle_world()
    us = jnp.array([[1.0, 0.3], [1.0, -0.2], [1.0, 0.0]])
    open_loop = jaxnav.belief.rollout(s.belief, us, 1.0, s.Q)
    updated = jaxnav.belief.rollout(s.belief, us, 1.0, s.Q, R=s.R)
    np.testing.assert_allclose(np.asarray(updated.mean), np.asarray(open_loop.mean), rtol=1e-12)
    b = s.belief
    for k in range(3):  # the oracle: predict then update with the predicted mean
        b = jaxnav.belief.predict(b, us[k], 1.0, s.Q)
        b = jaxnav.belief.update(b, b.mean, s.R)
        np.testing.assert_allclose(np.asarray(updated.cov[k]), np.asarray(b.cov), atol=1e-12)
    assert np.all(np.linalg.eigvalsh(np.asarray(updated.cov)) > 0)
    with pytest.raises(ValueError, match="R"):
        jaxnav.belief.rollout(s.belief, us, 1.0, s.Q, R=jnp.eye(2))


def _select(risk, progress, stop_risk, impatient=False):
    usable = jnp.ones(len(risk), bool)
    return rules.select_chance(
        usable, jnp.asarray(risk), jnp.asarray(progress), jnp.asarray(stop_risk), SMALL, impatient
    )


def test_wait_when_nothing_moving_is_within_budget_but_standing_still_is():
    risky = ([0.2, 0.05, 0.3], [3.0, 4.0, 2.0])
    _, _, any_feasible, stop, wait = _select(*risky, 0.001)
    assert not bool(any_feasible) and bool(stop) and bool(wait)
    # standing still over budget too: NO_FEASIBLE with the safest move (less risky than stopping)
    _, _, _, stop, wait = _select(*risky, 0.5)
    assert not bool(stop) and not bool(wait)
    # a feasible move: no wait
    index, _, any_feasible, stop, wait = _select([0.2, 0.005, 0.3], [3.0, 4.0, 2.0], 0.001)
    assert bool(any_feasible) and int(index) == 1 and not bool(stop) and not bool(wait)
    # impatient (wait_limit reached): the safest move whether or not standing still is
    # within the budget or less risky; a feasible move is taken as before
    for stop_risk in (0.001, 0.04, 0.5):
        index, _, _, stop, wait = _select(*risky, stop_risk, impatient=True)
        assert int(index) == 1 and not bool(stop) and not bool(wait)
    index, _, _, stop, _ = _select([0.2, 0.005, 0.3], [3.0, 4.0, 2.0], 0.001, impatient=True)
    assert int(index) == 1 and not bool(stop)


@pytest.mark.parametrize("name", ["wall-detour", "reverse-bay", "room"])
def test_default_planner_reaches_goals_the_reeds_shepp_optimum_cannot(name):
    """8 fixed seeds at the default config. Bands: with a true success rate >= 0.95, 6 or
    fewer goals of 8 has probability < 0.6 %; with a collision rate <= 0.01, 2 or more
    collisions of 8 has probability < 0.3 %. The worlds of point obstacles are padded to
    the suite's count, far outside their maps (the same episodes, bit for bit, measured),
    so that wall-detour and reverse-bay, of the same lattice shape, compile one program
    (the room has none: padding would only add work to its own)."""
    s = jaxnav.scenarios.load(name)
    s = pad(s, keep_map=True) if s.obstacles.shape[0] else s
    keys = jax.random.split(jax.random.key(20261216), 8)
    eps = jaxnav.simulate_many(keys, s, PlannerConfig(), max_steps=40)
    outcome = np.asarray(eps.metrics.outcome)
    assert np.sum(outcome == Outcome.GOAL) >= 7
    assert np.sum(outcome == Outcome.COLLISION) <= 1


def test_the_lattice_family_without_a_table_is_refused():
    with pytest.raises(ValueError, match="needs a cost-to-go table"):
        cand.generate(jnp.zeros(3), jnp.array([2.0, 1.0, 0.0]), 1.0, 1.0, 4, 0.25, ("lattice",))


def test_scoring_without_the_table_it_needs_is_refused_before_any_work(caplog):
    s = jaxnav.scenarios.load("paper-fig5")
    path = jaxnav.reeds_shepp.shortest(s.start, s.goal, 1.0)
    steer, lengths = jnp.pad(path.steer, (0, 1)), jnp.pad(path.lengths, (0, 1))
    refused = pytest.raises(ValueError, match="needs the cost-to-go table")
    with jax.log_compiles(), caplog.at_level(logging.WARNING), refused:
        scoring.score_path(s.belief, steer, lengths, s, SMALL)
    assert not [r for r in caplog.records if r.getMessage().startswith("Compiling")]
