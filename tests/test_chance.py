"""Rule "chance" (the default): a budget on the collision bound, least progress within it.

Every world here is padded to :data:`COUNT` obstacles and planned with :data:`CHANCE`, so the
whole file shares one compiled program per rule.
"""

import dataclasses
import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import PADDED_OBSTACLES, blocked_world, padded, uniform_world

import jaxnav
from jaxnav import dynamics, planner, scenarios
from jaxnav import reeds_shepp as rs
from jaxnav.planner import PlannerConfig, decision, risk, scoring
from jaxnav.status import Status

# The rule's mechanics against oracles written here: the Reeds-Shepp cost-to-go and the
# open-loop bound (tests/test_navigation.py checks the lattice and the expected updates).
# 16 bounds a pass (the default is 64): on these worlds the search takes several passes,
# as the default config's does on its thousands of candidates.
CHANCE = PlannerConfig(
    num_durations=16,
    cost_to_go="reeds-shepp",
    families=("words", "arc"),
    risk_updates=False,
    risk_chunk=16,
)
PAPER = dataclasses.replace(CHANCE, rule="paper")
SEQUENTIAL = dataclasses.replace(CHANCE, rule="sequential")


def world(points, radii=None, sigma=0.1, **kw):
    obstacles, radii = padded(points, radii)
    return uniform_world(obstacles, obstacle_radii=radii, sigma=sigma, vehicle_radius=0.1, **kw)


def wall_at(x, spacing=0.1, half_height=3.0):
    """A wall of points across the straight line from (0, 0) to (4, 0), at ``x``."""
    ys = np.arange(-half_height, half_height + 1e-9, spacing)
    return np.column_stack([np.full_like(ys, x), ys])


def test_default_rule_is_chance_with_a_budget():
    config = PlannerConfig()
    assert config.rule == "chance" and 0 < config.risk_budget <= 0.05


def test_chance_picks_the_least_progress_within_budget_brute_force():
    """Recomputed outside plan: each candidate's bound (risk.collision_bound on its own
    controls) and progress (horizon time + Reeds-Shepp time from the predicted end)."""
    s = world([[2.0, 0.4], [1.2, -0.5], [3.0, 1.5]], goal=(4.0, 0.0, 0.0), sigma=0.15)
    d = planner.plan(s.belief, s, CHANCE)
    cs, sc = planner.evaluate(s.belief, s, dataclasses.replace(CHANCE, rule="paper"))
    bound = jax.jit(jax.vmap(lambda us: risk.collision_bound(s.belief, us, 1.0, s)))(sc.controls)
    end = sc.beliefs.mean[:, -1]
    rest = jax.vmap(lambda p: rs.distance(p, s.goal, 1.0))(end)
    length = jnp.sum(jnp.abs(cs.path.lengths), axis=1)
    progress = np.asarray(jnp.minimum(length, 3.0) + rest)
    moves = np.asarray(jnp.sum(jnp.abs(sc.controls[:, 0, :, 0]) * sc.controls[:, 0, :, 2], 1) > 0)
    feasible = np.asarray(cs.valid) & moves & (np.asarray(bound) <= CHANCE.risk_budget)
    # the search in progress order bounds a prefix of them (the full count: test below)
    assert 0 < int(d.num_feasible) <= feasible.sum()
    assert int(d.status) in (Status.REFERENCE, Status.MODIFIED)
    assert float(d.risk) <= CHANCE.risk_budget
    best = progress[feasible].min()
    tied = feasible & (progress <= best + 1e-9)  # equal paths from two families: lower risk
    np.testing.assert_allclose(float(d.risk), np.asarray(bound)[tied].min(), rtol=1e-9)
    np.testing.assert_allclose(
        float(scoring.progress(jnp.sum(jnp.abs(d.path.lengths)), d.beliefs.mean[-1], s, CHANCE)),
        progress[feasible].min(),
        rtol=1e-9,
    )


# The search in progress order, 16 bounds a pass, and every candidate bounded in one pass.
PASSES = CHANCE
FULL = dataclasses.replace(CHANCE, risk_chunk=None)


def first_feasible_rank(s):
    """The place in progress order of the first candidate within budget (None: none)."""
    cs, sc = planner.evaluate(s.belief, s, CHANCE)
    usable = np.asarray(cs.valid) & np.asarray(decision._moves_first(sc.controls))
    feasible = usable & (np.asarray(sc.risk) <= CHANCE.risk_budget)
    by_progress = np.argsort(np.where(usable, np.asarray(sc.progress), np.inf), kind="stable")
    ranks = np.flatnonzero(feasible[by_progress])
    return (int(ranks[0]) if ranks.size else None), int(feasible.sum())


def assert_same_decision(a, b):
    """The same decision bit for bit; its risk to a few ulps: the bound's log and exp are
    vectorised differently for different batch sizes (a vmap of 300 differs from one of 16
    in the last bit of the same candidate's bound), and the two searches batch differently."""
    for field in scoring.Decision._fields:
        if field not in ("num_feasible", "risk"):
            for x, y in zip(
                jax.tree.leaves(getattr(a, field)), jax.tree.leaves(getattr(b, field)), strict=True
            ):
                np.testing.assert_array_equal(np.asarray(x), np.asarray(y), err_msg=field)
    np.testing.assert_allclose(float(a.risk), float(b.risk), rtol=1e-14, atol=0)


def test_the_search_in_progress_order_decides_as_bounding_every_candidate():
    """Bounds taken 16 at a time in progress order against every bound in one pass: the
    same decision bit for bit, on worlds whose first feasible candidate in progress order
    lies in the first pass and several passes on; ``num_feasible`` counts those bounded,
    and in one pass equals the count over every candidate's own bound."""
    passes, full = PASSES, FULL
    ranks = []
    for points, sigma in (
        ([[2.0, 2.0]], 0.1),  # off the way
        (wall_at(1.0), 0.1),
    ):
        s = world(points, goal=(4.0, 0.0, 0.0), sigma=sigma)
        ordered, every = planner.plan(s.belief, s, passes), planner.plan(s.belief, s, full)
        assert_same_decision(ordered, every)
        rank, count = first_feasible_rank(s)
        assert int(every.num_feasible) == count > 0
        assert 0 < int(ordered.num_feasible) < count
        ranks.append(rank)
    # the first pass holds standing still and 15 candidates
    assert min(ranks) < 15 and max(ranks) > 3 * 16


def ring(radius):
    """The tests' obstacle count on a circle round the start: a vehicle wedged in."""
    angles = np.linspace(0, 2 * np.pi, PADDED_OBSTACLES, endpoint=False)
    return radius * np.column_stack([np.cos(angles), np.sin(angles)])


@pytest.mark.parametrize(
    ("points", "status"),
    [(ring(0.6), Status.WAIT), (ring(0.45), Status.NO_FEASIBLE), (wall_at(1.0), Status.MODIFIED)],
    ids=["wait", "none", "late"],
)
def test_a_wedged_search_decides_as_bounding_every_candidate(points, status):
    """Past four passes without a feasible candidate: nothing moving is within budget in
    the ring (standing still is at radius 0.6, not at 0.45), the first feasible candidate
    comes later behind the wall. The decision, fallback included, is the one of bounding
    every candidate, bit for bit."""
    s = world(points, goal=(4.0, 0.0, 0.0), sigma=0.1)
    rank, count = first_feasible_rank(s)
    assert (rank is None) == (count == 0) and (rank is None or rank >= 4 * 16)
    every = planner.plan(s.belief, s, FULL)
    assert Status(int(every.status)) == status
    assert_same_decision(planner.plan(s.belief, s, PASSES), every)


def test_a_bad_risk_chunk_is_refused():
    for bad in (0, -4, 2.5, True):
        with pytest.raises(ValueError, match="risk_chunk"):
            PlannerConfig(risk_chunk=bad)


@pytest.mark.parametrize("config", [CHANCE, PAPER, SEQUENTIAL], ids=lambda c: c.rule)
def test_decision_risk_is_the_bound_of_its_controls_for_every_rule(config):
    s = world(wall_at(2.5, half_height=0.6), goal=(4.0, 0.0, 0.0), sigma=0.2)
    d = planner.plan(s.belief, s, config)
    again = risk.collision_bound(s.belief, d.controls, config.dt, s, beliefs=None)
    np.testing.assert_allclose(float(d.risk), float(again), rtol=1e-9, atol=1e-15)


def test_a_wall_crossed_between_step_ends_is_avoided_by_chance_not_by_the_paper():
    """The wall at x = 1.5 lies between the step ends 1 and 2 of the straight path."""
    s = world(wall_at(1.5), goal=(4.0, 0.0, 0.0), sigma=0.05)
    paper = planner.plan(s.belief, s, PAPER)
    chance = planner.plan(s.belief, s, CHANCE)
    assert float(paper.reward) >= 0 and float(paper.risk) > 0.99  # the paper's rule drives in
    assert float(chance.risk) <= CHANCE.risk_budget
    # the chance decision's noise-free path stays clear of the wall over the whole horizon
    x = s.start
    for pieces in np.asarray(chance.controls):
        xs = jax.vmap(lambda t, p=pieces, x=x: dynamics.step(x, dynamics.truncate(p, t), 1.0))(
            jnp.linspace(0, 1, 65)
        )
        gaps = np.linalg.norm(np.asarray(xs)[:, None, :2] - s.obstacles[None], axis=-1)
        assert gaps.min() > 0.1
        x = xs[-1]


def test_no_feasible_move_waits_and_reports_it():
    """Surrounded at 0.6 m: every moving candidate exceeds the budget, standing still does
    not: the decision is to wait, braked for the whole horizon (controls all zero)."""
    angles = np.linspace(0, 2 * np.pi, PADDED_OBSTACLES, endpoint=False)
    ring = 0.6 * np.column_stack([np.cos(angles), np.sin(angles)])
    s = world(ring, goal=(4.0, 0.0, 0.0), sigma=0.1)
    d = planner.plan(s.belief, s, CHANCE)
    assert int(d.status) == Status.WAIT and int(d.num_feasible) == 0
    assert float(d.risk) <= CHANCE.risk_budget
    np.testing.assert_array_equal(np.asarray(d.controls[:, :, :2]), 0.0)
    stop_risk = risk.collision_bound(s.belief, d.controls, 1.0, s)
    np.testing.assert_allclose(float(d.risk), float(stop_risk))
    np.testing.assert_array_equal(
        np.asarray(d.beliefs.cov), np.broadcast_to(s.start_cov, (3, 3, 3))
    )


def least_risky_move(s, config):
    """The least bound over the candidates that drive in their first step (an oracle from
    every candidate's own bound, :func:`jaxnav.planner.evaluate`)."""
    cs, sc = planner.evaluate(s.belief, s, config)
    usable = np.asarray(cs.valid) & np.asarray(decision._moves_first(sc.controls))
    return float(np.min(np.asarray(sc.risk)[usable]))


def beside_an_obstacle():
    """Stopped 0.1 m from an obstacle, a quarter of a step's length: every coarse window
    of every first step touches it, so nothing moving is within the budget; standing
    still is."""
    return world([[0.0, 0.25]], radii=[0.05], goal=(4.0, 0.0, 0.0), sigma=0.02)


def test_after_wait_limit_decisions_standing_still_the_least_risky_candidate_moves():
    """Up to ``wait_limit`` decisions in a row wait; the next drives the least risky moving
    candidate (NO_FEASIBLE, reporting its own horizon bound), whose executed step is within
    the budget when bounded with four times the windows."""
    s = beside_an_obstacle()
    config = dataclasses.replace(PASSES, wait_limit=3)
    for waited in range(3):
        d = planner.plan(s.belief, s, config, waited=waited)
        assert Status(int(d.status)) == Status.WAIT and int(d.family) == -1
    d = planner.plan(s.belief, s, config, waited=3)
    assert Status(int(d.status)) == Status.NO_FEASIBLE and int(d.family) >= 0
    assert float(jnp.sum(jnp.abs(d.controls[0, :, 0]) * d.controls[0, :, 2])) > 0
    oracle = least_risky_move(s, FULL)
    assert oracle > config.risk_budget
    np.testing.assert_allclose(float(d.risk), oracle, rtol=1e-12)
    np.testing.assert_allclose(
        float(d.risk), float(risk.collision_bound(s.belief, d.controls, 1.0, s)), rtol=1e-12
    )
    step = risk.collision_bound(s.belief, d.controls[:1], 1.0, s, substeps=16)
    assert (
        float(step)
        <= config.risk_budget
        < float(risk.collision_bound(s.belief, d.controls[:1], 1.0, s))
    )


@pytest.mark.parametrize(
    ("points", "status"), [(ring(0.6), Status.WAIT), (ring(0.45), Status.NO_FEASIBLE)]
)
def test_an_impatient_vehicle_does_not_drive_into_a_wall(points, status):
    """Wedged in a ring, every first step crosses it: past ``wait_limit`` the decision
    still stands still (waiting, or as the least risky)."""
    s = world(points, goal=(4.0, 0.0, 0.0), sigma=0.1)
    d = planner.plan(s.belief, s, dataclasses.replace(PASSES, wait_limit=0), waited=5)
    assert Status(int(d.status)) == status and int(d.family) == -1


def test_wait_limit_zero_never_waits_and_bad_limits_are_refused():
    s = beside_an_obstacle()
    d = planner.plan(s.belief, s, dataclasses.replace(PASSES, wait_limit=0))
    assert Status(int(d.status)) == Status.NO_FEASIBLE and int(d.family) >= 0
    for bad in (-1, 2.5, True, "3"):
        with pytest.raises(ValueError, match="wait_limit"):
            PlannerConfig(wait_limit=bad)
    for bad in (-1, 1.0, None):
        with pytest.raises(ValueError, match="waited"):
            planner.plan(s.belief, s, PASSES, waited=bad)


def test_a_decision_that_is_not_no_feasible_always_moves():
    """Never a stand-still loop called MODIFIED: over random worlds, a chance decision with
    status REFERENCE or MODIFIED drives in its first step."""
    rng = np.random.default_rng(3)
    for _ in range(6):
        s = world(rng.uniform([0.5, -2.0], [4.0, 2.0], (10, 2)), goal=(4.0, 0.0, 0.0), sigma=0.2)
        d = planner.plan(s.belief, s, CHANCE)
        driven = float(jnp.sum(jnp.abs(d.controls[0, :, 0]) * d.controls[0, :, 2]))
        if int(d.status) in (Status.REFERENCE, Status.MODIFIED):
            assert driven > 0 and float(d.risk) <= CHANCE.risk_budget
        else:
            assert int(d.status) in (Status.NO_FEASIBLE, Status.WAIT) and driven == 0


def test_a_larger_budget_never_makes_less_progress():
    s = world(wall_at(2.0, half_height=1.0), goal=(4.0, 0.0, 0.0), sigma=0.15)
    progress = []
    for budget in (1e-4, 1e-3, 1e-2, 0.1):
        d = planner.plan(s.belief, s, dataclasses.replace(CHANCE, risk_budget=budget))
        assert float(d.risk) <= budget or int(d.status) == Status.NO_FEASIBLE
        if int(d.status) != Status.NO_FEASIBLE:
            length = jnp.sum(jnp.abs(d.path.lengths))
            progress.append(float(scoring.progress(length, d.beliefs.mean[-1], s, CHANCE)))
    assert progress and all(b <= a + 1e-9 for a, b in itertools.pairwise(progress))


@pytest.mark.parametrize(
    "value", [0.0, -0.1, 1.5, float("nan"), True, "0.01"], ids=lambda v: repr(v)
)
def test_bad_risk_budget_is_refused_naming_the_field(value):
    with pytest.raises(ValueError, match="risk_budget"):
        PlannerConfig(risk_budget=value)


def test_bad_risk_substeps_is_refused():
    with pytest.raises(ValueError, match="risk_substeps"):
        PlannerConfig(risk_substeps=0)


# Every rule brakes when nothing is feasible. Algorithm 1 at tests/test_closed_loop.CONFIG in
# that module's blocked world compiles the program of its blocked-start episode (additive).
BRAKING = PlannerConfig(num_durations=32, rule="sequential")


@pytest.mark.parametrize("noise", dynamics.NOISE_MODELS)
def test_a_braked_vehicle_holds_its_true_pose_in_closed_loop(noise):
    """Nothing is feasible, the fallback (standing still) is executed three times: with the
    actuator noise drawn every step, the true pose does not move at all."""
    s = dataclasses.replace(blocked_world(), noise_model=noise)
    ep = jaxnav.simulate(jax.random.key(1), s, BRAKING, max_steps=3, stop_on_infeasible=False)
    assert np.all(np.asarray(ep.statuses[:3]) == Status.NO_FEASIBLE)
    poses = np.asarray(ep.true_poses)
    np.testing.assert_array_equal(poses, np.broadcast_to(poses[0], poses.shape))
    assert not bool(ep.metrics.collision)


def test_in_closed_loop_the_vehicle_waits_wait_limit_decisions_then_moves():
    """Beside an obstacle, the episode goes on (rule "chance" does not stop on NO_FEASIBLE
    by default): two decisions wait with the true pose held, the third drives the least
    risky candidate, and the count of waits starts again after it."""
    s = beside_an_obstacle()
    ep = jaxnav.simulate(
        jax.random.key(2), s, dataclasses.replace(PASSES, wait_limit=2), max_steps=4
    )
    statuses = [Status(int(x)) for x in ep.statuses if int(x) >= 0]
    assert statuses[:3] == [Status.WAIT, Status.WAIT, Status.NO_FEASIBLE], statuses
    poses = np.asarray(ep.true_poses)
    np.testing.assert_array_equal(poses[:3], np.broadcast_to(poses[0], (3, 3)))
    assert np.linalg.norm(poses[3, :2] - poses[2, :2]) > 0.1
    if len(statuses) == 4:  # still in the ring after the move: the count starts again
        assert statuses[3] in (Status.WAIT, Status.MODIFIED, Status.REFERENCE), statuses


def test_noise_model_round_trips_through_toml_and_bad_models_are_refused(tmp_path):
    s = dataclasses.replace(scenarios.load("paper-fig5"), noise_model="proportional")
    scenarios.save(s, tmp_path / "s.toml")
    assert scenarios.load(tmp_path / "s.toml").noise_model == "proportional"
    assert scenarios.load("paper-fig5").noise_model == "additive"  # the paper's, by default
    text = (tmp_path / "s.toml").read_text().replace('"proportional"', '"gaussian"')
    (tmp_path / "bad.toml").write_text(text)
    with pytest.raises(ValueError, match=r"noise\.model"):
        scenarios.load(tmp_path / "bad.toml")
    with pytest.raises(ValueError, match="noise_model"):
        scenarios.check_scenario(dataclasses.replace(s, noise_model="gaussian"))
