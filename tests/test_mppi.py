"""MPPI baseline: config validation, one decision, the closed loop's semantics, the sweep."""

import dataclasses
import functools
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import pad

import jaxnav
from jaxnav import belief as belief_lib
from jaxnav import cli, dynamics, mppi, scenarios, sweep
from jaxnav.belief import Belief
from jaxnav.mppi import MPPIConfig
from jaxnav.planner import PlannerConfig
from jaxnav.status import Outcome, Status

SIGMA = 0.05
CONFIG = MPPIConfig(rollouts=64, horizon_time=4.0)
MAX_STEPS = 30
OBSTACLE = (2.0, -1.5)


def world(dtype=None):
    """An open world: one big obstacle well off the way from (0, 0, 0) to (4, 1, 0.5)."""
    return scenarios.make_scenario(
        [0.0, 0.0, 0.0],
        [4.0, 1.0, 0.5],
        start_std=[SIGMA] * 3,
        actuator_std=[SIGMA] * 2,
        sensor_std=[SIGMA] * 3,
        obstacles=[OBSTACLE],
        obstacle_radii=[0.5],
        vehicle_radius=0.1,
        goal_eps=0.09,
        name="mppi-open",
        dtype=dtype,
    )


@functools.partial(jax.jit, static_argnames="config")
def _decide_many(keys, beliefs, scenario, table, config):
    nominal = mppi.initial_nominal(config, beliefs.mean.dtype)
    return jax.vmap(lambda k, b: mppi.decide(k, b, nominal, scenario, config, table))(keys, beliefs)


@pytest.fixture(scope="module")
def table():
    """The world's cost-to-go (memoised: a closed loop without a table finds it again)."""
    return mppi.resolve_table(world(), CONFIG, None, jnp.float64)


@pytest.fixture(scope="module")
def decisions(table):
    """Decisions from the start, at the goal, and inside the obstacle (one program)."""
    s = world()
    cov = s.start_cov
    means = jnp.stack([s.start, s.goal, jnp.array([*OBSTACLE, 0.0])])
    beliefs = Belief(means, jnp.broadcast_to(cov, (3, 3, 3)))
    keys = jax.random.split(jax.random.key(0), 3)
    return _decide_many(keys, beliefs, s, table, CONFIG)


@pytest.fixture(scope="module")
def batch(table):
    keys = sweep.chunk_keys(0, 8)
    return jaxnav.simulate_many(keys, world(), CONFIG, max_steps=MAX_STEPS, table=table)


@pytest.mark.parametrize(
    "field, value",
    [
        ("rollouts", 0),
        ("rollouts", 2.0),
        ("rollouts", True),
        ("horizon", 0),
        ("iterations", 0),
        ("pieces_per_step", 8),
        ("pieces_per_step", 0),
        ("temperature", 0.0),
        ("temperature", float("nan")),
        ("v_std", float("inf")),
        ("omega_std", -0.1),
        ("collision_cost", True),
        ("safety_margin", "0.3"),
        ("margin_weight", -1.0),
        ("dt", 0.0),
        ("model", "rk4"),
        ("ellipse", "round"),
        ("lattice", None),
        ("horizon_time", 2.5),  # shorter than the 3 steps of the horizon
    ],
)
def test_bad_config_values_are_refused_naming_the_field(field, value):
    with pytest.raises(ValueError, match=rf"MPPIConfig\.{field}\b"):
        MPPIConfig(**{field: value})


def test_config_is_hashable_and_counts_whole_control_periods():
    assert hash(MPPIConfig()) == hash(MPPIConfig())
    assert MPPIConfig().num_controls == 56  # 8 s in periods of 1/7 s
    assert MPPIConfig(horizon_time=3.0, pieces_per_step=2, dt=0.5).num_controls == 12
    assert MPPIConfig(margin_weight=0, smooth_weight=0).margin_weight == 0.0
    assert MPPIConfig(rollouts=np.int64(8)).rollouts == 8
    # the shared fields carry the PlannerConfig's names and defaults
    plain = PlannerConfig()
    for name in ("horizon", "dt", "model", "ellipse", "k_sigma", "risk_substeps", "lattice"):
        assert getattr(MPPIConfig(), name) == getattr(plain, name)


def test_decision_shapes_limits_and_the_warm_start_shift(decisions):
    d, nxt = decisions
    s, per = world(), CONFIG.pieces_per_step
    assert d.controls.shape == (3, CONFIG.horizon, mppi.NUM_PIECES, 3)
    assert nxt.shape == (3, CONFIG.num_controls, 2)
    assert d.beliefs.mean.shape == (3, CONFIG.horizon, 3)
    for leaf in jax.tree.leaves(decisions):
        assert np.all(np.isfinite(np.asarray(leaf)))
    us = np.asarray(d.controls)
    v, w = us[..., 0], us[..., 1]
    assert np.all(np.abs(v) <= float(s.v_max) + 1e-12)
    # Ackermann: |ω| ≤ |v| / r, so also |ω| ≤ ω_max
    assert np.all(np.abs(w) <= np.abs(v) * float(s.omega_max / s.v_max) + 1e-12)
    np.testing.assert_allclose(us[..., 2].sum(-1), 1.0, rtol=1e-12)
    assert np.all(np.asarray(d.risk) >= 0) and np.all(np.asarray(d.risk) <= 1)
    # the next warm start is the improved nominal shifted by one step: its head is step 2
    np.testing.assert_array_equal(nxt[0, :per], us[0, 1, :per, :2])
    np.testing.assert_array_equal(nxt[0, -per:], np.broadcast_to(nxt[0, -1], (per, 2)))


def test_status_and_feasible_count_from_the_start_the_goal_and_an_obstacle(decisions):
    d, _ = decisions
    assert np.asarray(d.status).tolist() == [Status.MODIFIED, Status.AT_GOAL, Status.MODIFIED]
    # at the goal: stand still, braked
    np.testing.assert_array_equal(d.controls[1, ..., :2], 0.0)
    # inside the obstacle (radius 0.5) no rollout gets out within a period
    feasible = np.asarray(d.num_feasible)
    assert feasible[2] == 0 and 0 < feasible[0] <= CONFIG.rollouts
    assert np.all(np.asarray(d.family) == -1) and np.all(np.asarray(d.first_arc) == 0)


@jax.jit
def _assess(b, us, s):
    """EKF prediction, reward and collision bound of controls ``us``, as the planner's."""
    bs = belief_lib.rollout(b, us, CONFIG.dt, s.Q, CONFIG.model, s.noise_model)
    params = jaxnav.planner.scoring.reward_params(s, CONFIG.k_sigma)
    value = jaxnav.planner.reward.reward(bs.mean, bs.cov, params, CONFIG.ellipse)
    return bs, value, jaxnav.planner.scoring.horizon_risk(b, us, bs, s, CONFIG.planner_view)


def test_reported_beliefs_reward_and_risk_are_those_of_the_controls(decisions):
    d, _ = decisions
    s = world()
    bs, value, risk = _assess(s.belief, d.controls[0], s)
    np.testing.assert_allclose(d.beliefs.mean[0], bs.mean, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(d.beliefs.cov[0], bs.cov, rtol=1e-10, atol=1e-14)
    assert float(d.reward[0]) == float(value)
    np.testing.assert_allclose(d.risk[0], risk, rtol=1e-9, atol=1e-15)


def test_float32_world_and_fewer_pieces_per_step(table):
    # 2 periods per step fill the first 2 of the 7 pieces; the rest are empty
    config = MPPIConfig(rollouts=8, horizon_time=3.0, pieces_per_step=2)
    s = world(jnp.float32)
    t32 = mppi.resolve_table(s, config, table, jnp.float32)
    d, nxt = _decide_many(
        jax.random.split(jax.random.key(1), 1),
        Belief(s.start[None], s.start_cov[None]),
        s,
        t32,
        config,
    )
    for leaf in (d.controls, d.reward, d.risk, d.beliefs.mean, nxt):
        assert leaf.dtype == jnp.float32
    us = np.asarray(d.controls[0])
    np.testing.assert_array_equal(us[:, 2:], 0.0)
    np.testing.assert_allclose(us[:, :2, 2], 0.5)
    assert nxt.shape == (1, 6, 2)


def test_open_world_episodes_mostly_reach_the_goal(batch):
    m = batch.metrics
    # P(at most 5 of 8 | success rate 0.9) = 4 %: a regression, not bad luck, fails this
    assert int(np.sum(np.asarray(m.outcome) == Outcome.GOAL)) >= 6
    assert not np.any(np.asarray(m.collision))
    for i, n in enumerate(np.asarray(m.steps)):
        statuses = np.asarray(batch.statuses[i])
        assert np.all(statuses[:n] == Status.MODIFIED)
        if m.success[i]:
            assert statuses[n] == Status.AT_GOAL


def test_vmap_over_keys_equals_single_runs(batch):
    keys = sweep.chunk_keys(0, 8)
    for i in (0, 7):
        one = jaxnav.simulate(keys[i], world(), CONFIG, max_steps=MAX_STEPS)
        for a, b in zip(jax.tree.leaves(one), jax.tree.leaves(batch), strict=True):
            np.testing.assert_allclose(a, b[i], rtol=1e-9, atol=1e-12)


@jax.jit
def _actuator_draw(x0, x1, pieces, gains):
    """The velocity error w that moves ``x0`` to ``x1`` under ``pieces`` (Gauss-Newton)."""

    def moved(w):
        return dynamics.step(x0, pieces.at[:, :2].add(gains * w[None, :]), 1.0)

    w = jnp.zeros(2)
    for _ in range(8):
        w = w - jnp.linalg.lstsq(jax.jacfwd(moved)(w), moved(w) - x1)[0]
    return w


def _first_step_draws(ep, s: scenarios.Scenario, model: str):
    """The actuator error w and the sensor error v of an episode's first step, recovered
    from its true poses and beliefs (Gauss-Newton on the step; the EKF update inverted)."""
    pieces = ep.controls[0]
    x0, x1 = ep.true_poses[0], ep.true_poses[1]
    w = _actuator_draw(x0, x1, pieces, dynamics.noise_gains(pieces, s.noise_model))
    prior = belief_lib.predict(s.belief, pieces, 1.0, s.Q, model, s.noise_model)
    gain_inv = (prior.cov + s.R) @ jnp.linalg.inv(prior.cov)
    z = prior.mean + gain_inv @ (ep.means[1] - prior.mean)
    return np.asarray(w), np.asarray(z - x1)


def test_same_key_same_start_actuator_and_sensor_draws_as_the_planner(table):
    s, key = world(), jax.random.key(5)
    # the padded world and config of tests/test_closed_loop.py: its compiled program
    planner_ep = jaxnav.simulate(
        key, pad(s), PlannerConfig(num_durations=32, rule="sequential"), max_steps=2
    )
    mppi_ep = jaxnav.simulate(key, s, CONFIG, max_steps=MAX_STEPS, table=table)
    np.testing.assert_array_equal(planner_ep.true_poses[0], mppi_ep.true_poses[0])
    w_planner, v_planner = _first_step_draws(planner_ep, s, "arc")
    w_mppi, v_mppi = _first_step_draws(mppi_ep, s, CONFIG.model)
    assert np.linalg.norm(w_mppi) > 0
    np.testing.assert_allclose(w_mppi, w_planner, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(v_mppi, v_planner, rtol=1e-8, atol=1e-10)


def test_a_table_of_another_world_and_a_foreign_config_are_refused(table):
    other = dataclasses.replace(world(), goal=jnp.array([4.0, 2.0, 0.5]))
    with pytest.raises(ValueError, match="another goal"):
        jaxnav.simulate(jax.random.key(0), other, CONFIG, table=table)
    with pytest.raises(ValueError, match="PlannerConfig or an MPPIConfig"):
        jaxnav.simulate(jax.random.key(0), world(), "mppi")


def test_sweep_runs_the_mppi_variant_and_records_it(batch, tmp_path):
    rows = sweep.run(
        tmp_path,
        [world()],
        {"mppi": CONFIG},
        sigmas=[SIGMA],
        seeds=2,
        chunk=8,
        max_steps=MAX_STEPS,
        progress=False,
    )
    assert [(r["variant"], r["seed"]) for r in rows] == [("mppi", 0), ("mppi", 1)]
    for r in rows:
        for field in sweep.METRIC_COLUMNS:
            value = getattr(batch.metrics, field)[r["seed"]].item()
            expected = Outcome(value).label if field == "outcome" else value
            assert r[field] == expected
    recorded = json.loads((tmp_path / sweep.MANIFEST).read_text())["variants"]["mppi"]
    assert recorded["controller"] == "mppi" and recorded["rollouts"] == CONFIG.rollouts
    assert sweep.resolve_variants(["default", "mppi"])["mppi"] == MPPIConfig()
    with pytest.raises(ValueError, match="PlannerConfig or an MPPIConfig"):
        sweep.resolve_variants({"x": mppi})
    args = cli.parser().parse_args(["sweep", "--variants", "default", "mppi"])
    assert args.variants == ["default", "mppi"]


def test_clearance_of_the_table_is_the_exact_distance_to_within_its_grid(table):
    # inside the map (the box of start, goal and obstacle, padded by 2)
    lo, hi = np.array([-2.0, -3.5]), np.array([6.0, 3.0])
    xy = lo + (hi - lo) * np.asarray(jax.random.uniform(jax.random.key(2), (200, 2)))
    exact = np.linalg.norm(np.asarray(xy) - OBSTACLE, axis=1) - 0.5 - 0.1
    spacing = float(table.cell) * (table.values.shape[1] - 1) / (table.clearance.shape[0] - 1)
    np.testing.assert_allclose(mppi._clearance(table, jnp.asarray(xy)), exact, atol=spacing)
