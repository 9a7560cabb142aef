r"""The receding-horizon loop (paper Algorithm 1's outer loop) and Monte Carlo runs.

The entry points are ``jaxnav.simulate`` and ``jaxnav.simulate_many``; the module has its
own name so that ``jaxnav.simulate`` stays the function.

One episode: sample the true start pose from the start belief; then, until it ends,

1. decide: ``d = plan(belief, scenario, config)`` (with an :class:`jaxnav.mppi.MPPIConfig`:
   ``d = mppi.decide(...)``, its nominal control sequence carried from step to step);
2. execute ``d.controls[0]`` on the TRUE pose, with an actuator error ``w ~ N(0, Q)`` drawn
   once per step and entering every piece's twist by the scenario's noise model
   (:func:`jaxnav.dynamics.noise_gains`: a braked piece stays put), exact arc motion;
3. observe ``z = x_true + v``, ``v ~ N(0, R(x_true))`` (the paper's absolute localisation
   sensor; ``R(p)`` is :meth:`Scenario.sensor_cov`, ``R`` itself without beacons);
4. update the belief: ``b⁻ = predict(belief, d.controls[0], dt, Q)``, then
   ``update(b⁻, z, R(b⁻.mean))``.

It ends when the planner reports ``AT_GOAL`` (the estimate is in the goal area: success),
when the true vehicle disk touches an obstacle (collision: checked at the sampled true
start, before any decision, and at :data:`COLLISION_SAMPLES` instants inside every step), when
nothing is feasible (with ``stop_on_infeasible``, by default for the reward rules only;
otherwise the fallback is executed and the episode goes on), or at ``max_steps``. So
``collision`` holds exactly when ``min_clearance < 0``. The whole episode is one
``lax.while_loop`` with fixed-size histories, so :func:`simulate_many` vmaps it over PRNG
keys (the batch runs until its last episode ends).
"""

from __future__ import annotations

import dataclasses
import functools
from concurrent.futures import ThreadPoolExecutor
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int, PRNGKeyArray

from jaxnav import belief as belief_lib
from jaxnav import dynamics, geometry, mppi
from jaxnav import planner as planner_lib
from jaxnav.belief import Belief
from jaxnav.mppi import MPPIConfig
from jaxnav.planner import PlannerConfig, scoring
from jaxnav.planner import reward as reward_lib
from jaxnav.scenarios import Scenario, check_scenario
from jaxnav.status import Outcome, Status

__all__ = [
    "COLLISION_SAMPLES",
    "DEFAULT_MAX_STEPS",
    "EPISODE_GROUP",
    "GROUP_THREADS",
    "Episode",
    "Metrics",
    "simulate",
    "simulate_core",
    "simulate_many",
]

_MOVER_STREAM = 0x6D6F7665
"""The movers' draws (true states, measurement noise) use ``fold_in(key, _MOVER_STREAM)``
of the start and sensor keys: a world without movers draws exactly what it did before."""

_MPPI_STREAM = 0x6D707069
"""MPPI's perturbations use ``fold_in(kw, _MPPI_STREAM)`` of the step's actuator key ``kw``:
counter block ``_MPPI_STREAM`` of its stream, far from the blocks the actuator draw reads
(0 and 1), so the noise draws are those of a PlannerConfig episode and independent of it."""

DEFAULT_MAX_STEPS = 60
"""The step limit of :func:`simulate`, sweeps and the command line unless told otherwise."""

COLLISION_SAMPLES = 8
"""Instants per step (evenly spaced, the step's end included) at which collision is checked."""


class Metrics(NamedTuple):
    """Summary of one episode.

    Attributes:
        outcome: an :class:`jaxnav.status.Outcome` code (never RUNNING).
        success: the episode ended at the goal (never together with a collision).
        collision: the true vehicle touched an obstacle.
        steps: decisions executed.
        time: ``steps · dt``, seconds.
        path_length: distance driven by the commanded controls, world units.
        cusps: changes of gear (forward <-> reverse) in the executed controls.
        min_clearance: least distance between the true vehicle disk and an obstacle
            over all checked instants (negative inside; ``finfo.max`` without obstacles).
        min_margin: least :func:`jaxnav.planner.reward.obstacle_margin` of the beliefs (after each
            update), the smallest Mahalanobis-type margin (≤ 1: an obstacle in the ellipse).
        goal_error: true distance to the goal position at the end, world units.
    """

    outcome: Int[Array, ""]
    success: Bool[Array, ""]
    collision: Bool[Array, ""]
    steps: Int[Array, ""]
    time: Float[Array, ""]
    path_length: Float[Array, ""]
    cusps: Int[Array, ""]
    min_clearance: Float[Array, ""]
    min_margin: Float[Array, ""]
    goal_error: Float[Array, ""]


class Episode(NamedTuple):
    """History and metrics of one closed-loop run (T = max_steps).

    Entries after the last executed step repeat the final state (controls: zeros,
    statuses: -1), so the arrays plot directly.

    Attributes:
        true_poses: (T+1, 3) true poses, index 0 the sampled true start.
        means: (T+1, 3) belief means (index 0 the start belief).
        covs: (T+1, 3, 3) belief covariances.
        controls: (T, P, 3) executed pieces (v, ω, fraction of dt) per step.
        statuses: (T,) decision statuses (:class:`jaxnav.status.Status`), -1 unused.
        first_arcs: (T,) first-arc duration of each decision, seconds.
        rewards: (T,) reward (13) of each decision.
        risks: (T,) predicted collision bound of each decision over its horizon
            (:attr:`jaxnav.planner.Decision.risk`).
        metrics: :class:`Metrics`.
        mover_positions: (T+1, K, 2) the movers' true positions (K = 0: none).
        mover_means: (T+1, K, 2) the vehicle's estimates of their positions.
        mover_covs: (T+1, K, 2, 2) the covariances of those estimates.
    """

    true_poses: Float[Array, "T1 3"]
    means: Float[Array, "T1 3"]
    covs: Float[Array, "T1 3 3"]
    controls: Float[Array, "T P 3"]
    statuses: Int[Array, " T"]
    first_arcs: Float[Array, " T"]
    rewards: Float[Array, " T"]
    risks: Float[Array, " T"]
    metrics: Metrics
    mover_positions: Float[Array, "T1 K 2"]
    mover_means: Float[Array, "T1 K 2"]
    mover_covs: Float[Array, "T1 K 2 2"]


def _clearance(poses: Float[Array, "K 3"], scenario: Scenario) -> Float[Array, ""]:
    """Least distance between vehicle disks at ``poses`` and the obstacles."""
    return jnp.min(geometry.clearance(poses[:, :2], scenario))


def _draw_movers(key, scenario: Scenario) -> Float[Array, "M 4"]:
    """True mover states drawn from the scenario's estimate (any PSD covariance)."""
    if scenario.movers.shape[0] == 0:
        return scenario.movers
    w, v = jnp.linalg.eigh(scenario.mover_covs)
    roots = v * jnp.sqrt(jnp.maximum(w, 0.0))[:, None, :]
    draws = jax.random.normal(key, scenario.movers.shape, scenario.movers.dtype)
    return scenario.movers + jnp.einsum("kij,kj->ki", roots, draws)


def _track_movers(belief, movers, key, dt, chol_r):
    """The vehicle's estimate of the movers one step on: predicted at constant velocity,
    then updated by their true positions seen with the sensor's position noise."""
    means, covs = belief
    if means.shape[0] == 0:
        return belief
    z = movers[:, :2] + jax.random.normal(key, movers[:, :2].shape, movers.dtype) @ chol_r[:2, :2].T
    R = chol_r[:2, :2] @ chol_r[:2, :2].T
    predicted = jax.vmap(belief_lib.predict_mover, (0, 0, None))(means, covs, dt)
    return jax.vmap(belief_lib.update_mover, (0, 0, 0, None))(*predicted, z, R)


def _mover_clearance(poses: Float[Array, "S 3"], movers: Float[Array, "S M 2"], scenario):
    """Least distance between the vehicle disks at ``poses`` and the movers there then."""
    if scenario.movers.shape[0] == 0:
        return jnp.asarray(jnp.finfo(poses.dtype).max, poses.dtype)
    gap = jnp.linalg.norm(poses[:, None, :2] - movers, axis=-1) - scenario.mover_radii[None, :]
    return jnp.min(gap) - scenario.vehicle_radius


def _step_samples(x: Float[Array, 3], pieces, dt) -> Float[Array, "K 3"]:
    """True poses at ``k/K`` of the step, k = 1..K (the pieces truncated at that time)."""

    def at(s):
        return dynamics.step(x, dynamics.truncate(pieces, s), dt)

    levels = jnp.arange(1, COLLISION_SAMPLES + 1, dtype=x.dtype) / COLLISION_SAMPLES
    return jax.vmap(at)(levels)


class _State(NamedTuple):
    t: Int[Array, ""]
    outcome: Int[Array, ""]
    key: PRNGKeyArray
    x: Float[Array, 3]
    b: Belief
    gear: Float[Array, ""]
    cusps: Int[Array, ""]
    length: Float[Array, ""]
    clearance: Float[Array, ""]
    margin: Float[Array, ""]
    nominal: Float[Array, "K 2"]
    movers: Float[Array, "M 4"]  # true states
    mover_belief: tuple  # (means (M, 4), covs (M, 4, 4)): the vehicle's estimate
    waited: Int[Array, ""]  # decisions in a row that stood still short of the goal
    history: tuple


def simulate_core(
    key: PRNGKeyArray,
    scenario: Scenario,
    config: PlannerConfig | MPPIConfig,
    max_steps=DEFAULT_MAX_STEPS,
    stop_on_infeasible: bool | Bool[Array, ""] = True,
    table=None,
    history: int | None = None,
) -> Episode:
    """:func:`simulate` without validation or jit (for use in other traced code).

    ``stop_on_infeasible`` may be traced.

    ``table``: the cost-to-go of every decision (:func:`jaxnav.planner.resolve_table`;
    for an :class:`~jaxnav.mppi.MPPIConfig`, :func:`jaxnav.mppi.resolve_table`).
    ``history``: the number of steps the histories hold (static, >= ``max_steps``, which
    may then be traced); default ``max_steps``. Entries after ``max_steps`` repeat the end.
    """
    start, step, episode = _loop(scenario, config, max_steps, stop_on_infeasible, table, history)
    return episode(jax.lax.while_loop(_running, step, start(key)))


def _running(s: _State):
    return s.outcome == Outcome.RUNNING


def _loop(scenario, config, max_steps, stop_on_infeasible, table, history):
    """The closed loop of :func:`simulate_core` as three pure functions of one episode:
    ``start(key)`` (the first state), ``step(state)`` (decide, execute, observe, update)
    and ``episode(state)`` (the :class:`Episode` of a final state)."""
    size = max_steps if history is None else history
    sampling = isinstance(config, MPPIConfig)
    dtype = scenario.start.dtype
    dt = jnp.asarray(config.dt, dtype)
    chol_start = jnp.linalg.cholesky(scenario.start_cov)
    chol_q, chol_r = jnp.linalg.cholesky(scenario.Q), jnp.linalg.cholesky(scenario.R)
    params = scoring.reward_params(scenario, config.k_sigma)

    def start(key: PRNGKeyArray) -> _State:
        key, k0 = jax.random.split(key)
        x0 = scenario.start + chol_start @ jax.random.normal(k0, (3,), dtype)
        b0 = scenario.belief
        movers = _draw_movers(jax.random.fold_in(k0, _MOVER_STREAM), scenario)
        records = (
            jnp.broadcast_to(x0, (size + 1, 3)),
            jnp.broadcast_to(b0.mean, (size + 1, 3)),
            jnp.broadcast_to(b0.cov, (size + 1, 3, 3)),
            jnp.zeros((size, mppi.NUM_PIECES, 3), dtype),
            jnp.full((size,), -1, jnp.int32),
            jnp.zeros((size,), dtype),
            jnp.zeros((size,), dtype),
            jnp.zeros((size,), dtype),
            jnp.broadcast_to(movers[:, :2], (size + 1, *movers[:, :2].shape)),
            jnp.broadcast_to(scenario.movers[:, :2], (size + 1, *movers[:, :2].shape)),
            jnp.broadcast_to(
                scenario.mover_covs[:, :2, :2], (size + 1, *scenario.mover_covs[:, :2, :2].shape)
            ),
        )
        margin0 = reward_lib.obstacle_margin(b0.mean[None], b0.cov[None], params, config.ellipse)
        clearance0 = jnp.minimum(
            _clearance(x0[None], scenario),
            _mover_clearance(x0[None], movers[None, :, :2], scenario),
        )
        init = _State(
            t=jnp.zeros((), jnp.int32),
            # a true start that already touches an obstacle is a collision before any decision
            outcome=jnp.where(clearance0 < 0, Outcome.COLLISION, Outcome.RUNNING).astype(jnp.int32),
            key=key,
            x=x0,
            b=b0,
            gear=jnp.zeros((), dtype),
            cusps=jnp.zeros((), jnp.int32),
            length=jnp.zeros((), dtype),
            clearance=clearance0,
            margin=margin0,
            # MPPI's warm start; a PlannerConfig carries nothing
            nominal=mppi.initial_nominal(config, dtype) if sampling else jnp.zeros((0, 2), dtype),
            movers=movers,
            mover_belief=(scenario.movers, scenario.mover_covs),
            waited=jnp.zeros((), jnp.int32),
            history=records,
        )
        return init

    def step(s: _State, running=True) -> _State:
        """One step; ``running=False``: a finished episode of a batch, whose step is
        discarded (its decision need not be searched for)."""
        key, kw, kv = jax.random.split(s.key, 3)
        # the world as the vehicle knows it now: the movers where it estimates them
        world = scenario
        if scenario.movers.shape[0]:
            world = dataclasses.replace(
                scenario, movers=s.mover_belief[0], mover_covs=s.mover_belief[1]
            )
        if sampling:
            k_mppi = jax.random.fold_in(kw, _MPPI_STREAM)
            d, nominal = mppi.decide(k_mppi, s.b, s.nominal, world, config, table)
        else:
            d = planner_lib.plan_core(s.b, world, config, table, running, s.waited)
            nominal = s.nominal
        status = d.status
        stop_here = (status == Status.AT_GOAL) | (
            stop_on_infeasible & (status == Status.NO_FEASIBLE)
        )
        pieces = d.controls[0]
        w = chol_q @ jax.random.normal(kw, (2,), dtype)
        noisy = pieces.at[:, :2].add(
            dynamics.noise_gains(pieces, scenario.noise_model) * w[None, :]
        )
        samples = _step_samples(s.x, noisy, dt)
        x = samples[-1]
        # the sensor's noise where the vehicle is; the filter's R where it believes it is
        z = x + scenario.sensor_scale(x[:2]) * (chol_r @ jax.random.normal(kv, (3,), dtype))
        predicted = belief_lib.predict(
            s.b, pieces, dt, scenario.Q, config.model, scenario.noise_model
        )
        b = belief_lib.update(predicted, z, scenario.sensor_cov(predicted.mean[:2]))
        # the movers at the same instants, then observed (position, with the sensor's noise)
        levels = jnp.arange(1, COLLISION_SAMPLES + 1, dtype=dtype) / COLLISION_SAMPLES
        mover_samples = s.movers[None, :, :2] + (levels * dt)[:, None, None] * s.movers[None, :, 2:]
        movers = s.movers.at[:, :2].add(dt * s.movers[:, 2:])
        mover_belief = _track_movers(
            s.mover_belief, movers, jax.random.fold_in(kv, _MOVER_STREAM), dt, chol_r
        )
        clearance = jnp.minimum(
            _clearance(samples, scenario), _mover_clearance(samples, mover_samples, scenario)
        )
        # gear changes, in the order the pieces are driven
        gear, cusps = s.gear, s.cusps
        for p in range(pieces.shape[0]):
            moving = (pieces[p, 0] != 0) & (pieces[p, 2] > 0)
            g = jnp.sign(pieces[p, 0])
            cusps = cusps + (moving & (gear != 0) & (g != gear)).astype(jnp.int32)
            gear = jnp.where(moving, g, gear)
        driven = jnp.sum(jnp.abs(pieces[:, 0]) * pieces[:, 2]) * dt
        margin = reward_lib.obstacle_margin(b.mean[None], b.cov[None], params, config.ellipse)
        t = s.t
        xs, means, covs, us, statuses, arcs, rewards, risks, mover_xy, mover_m, mover_c = s.history
        moved = (
            xs.at[t + 1].set(x),
            means.at[t + 1].set(b.mean),
            covs.at[t + 1].set(b.cov),
            us.at[t].set(pieces),
            statuses.at[t].set(status),
            arcs.at[t].set(d.first_arc),
            rewards.at[t].set(d.reward),
            risks.at[t].set(d.risk),
            mover_xy.at[t + 1].set(movers[:, :2]),
            mover_m.at[t + 1].set(mover_belief[0][:, :2]),
            mover_c.at[t + 1].set(mover_belief[1][:, :2, :2]),
        )
        # A decision that ends the episode is recorded but not executed.
        ended = (
            s.history[0],
            s.history[1],
            s.history[2],
            us,
            statuses.at[t].set(status),
            arcs.at[t].set(d.first_arc),
            rewards.at[t].set(d.reward),
            risks.at[t].set(d.risk),
            *s.history[8:],
        )
        collided = clearance < 0
        outcome = jnp.where(
            status == Status.AT_GOAL,
            Outcome.GOAL,
            jnp.where(
                stop_here,
                Outcome.NO_FEASIBLE,
                jnp.where(
                    collided,
                    Outcome.COLLISION,
                    jnp.where(t + 1 >= max_steps, Outcome.STEP_LIMIT, Outcome.RUNNING),
                ),
            ),
        ).astype(jnp.int32)

        def pick(a, b_):
            return jnp.where(stop_here, a, b_)

        # the planner's decisions that stood still short of the goal (MPPI has no family)
        stood_still = (d.family == -1) & (status != Status.AT_GOAL)

        return _State(
            t=jnp.where(stop_here, t, t + 1),
            outcome=outcome,
            key=key,
            x=pick(s.x, x),
            b=jax.tree.map(pick, s.b, b),
            gear=pick(s.gear, gear),
            cusps=jnp.where(stop_here, s.cusps, cusps),
            length=pick(s.length, s.length + driven),
            clearance=pick(s.clearance, jnp.minimum(s.clearance, clearance)),
            margin=pick(s.margin, jnp.minimum(s.margin, margin)),
            nominal=pick(s.nominal, nominal),
            movers=pick(s.movers, movers),
            mover_belief=jax.tree.map(pick, s.mover_belief, mover_belief),
            waited=s.waited if sampling else jnp.where(stood_still, s.waited + 1, 0),
            history=jax.tree.map(pick, ended, moved),
        )

    def episode(s: _State) -> Episode:
        xs, means, covs, us, statuses, arcs, rewards, risks, *mover_tracks = s.history
        # repeat the final state after the last executed step
        after = jnp.arange(size + 1) > s.t
        xs = jnp.where(after[:, None], s.x, xs)
        finals = (s.movers[:, :2], s.mover_belief[0][:, :2], s.mover_belief[1][:, :2, :2])
        mover_tracks = [
            jnp.where(after.reshape(-1, *(1,) * final.ndim), final, track)
            for final, track in zip(finals, mover_tracks, strict=True)
        ]
        means = jnp.where(after[:, None], s.b.mean, means)
        covs = jnp.where(after[:, None, None], s.b.cov, covs)
        metrics = Metrics(
            outcome=s.outcome,
            success=s.outcome == Outcome.GOAL,
            collision=s.outcome == Outcome.COLLISION,
            steps=s.t,
            time=s.t.astype(dtype) * dt,
            path_length=s.length,
            cusps=s.cusps,
            min_clearance=s.clearance,
            min_margin=s.margin,
            goal_error=jnp.linalg.norm(s.x[:2] - scenario.goal[:2]),
        )
        return Episode(xs, means, covs, us, statuses, arcs, rewards, risks, metrics, *mover_tracks)

    return start, step, episode


# The configs are pytrees (their static part selects the program); max_steps is traced
# under a history size rounded up (_history_size), so that nearby step limits share one,
# and stop_on_infeasible is traced (a mask of the loop's end: both share one program).
_STATIC = ("history",)
_simulate_jit = jax.jit(simulate_core, static_argnames=_STATIC)


EPISODE_GROUP = 8
"""Most episodes that :func:`simulate_many` steps together (one vmapped loop); the groups
run :data:`GROUP_THREADS` at a time. A decision is already thousands of candidates wide,
so a wider batch adds no vector width, only waiting: every member steps until the group's
longest episode ends, and rule "chance"'s search takes as many passes as its hardest
member. Measured on paper-fig4a, float32, 2 cores: the default config 116 decisions/s in
groups of 8 against 49 with all 100 episodes in one batch and 92 one by one; Algorithm 1
(1,024 candidates) 1,090 against 1,217 and 887."""


def _group_size(n: int) -> int:
    """Episodes per group for ``n`` keys: equal groups of at most :data:`EPISODE_GROUP`
    (the last padded by fewer than one per group)."""
    return -(-n // -(-n // EPISODE_GROUP))


@functools.partial(jax.jit, static_argnames=_STATIC)
def _simulate_group_jit(keys, scenario, config, max_steps, stop_on_infeasible, table, history):
    """One group of episodes, stepped together: a program per group size (at most
    :data:`EPISODE_GROUP` of them), not per number of keys."""
    # vmap(simulate_core) would batch the while loop, which traces its body again until
    # the batched carry settles; one loop over a group, stepping it with vmap(step) and
    # keeping the finished episodes as they are, is the same computation traced once.
    start, step, episode = _loop(scenario, config, max_steps, stop_on_infeasible, table, history)

    def step_running(states: _State) -> _State:
        running = _running(states)
        return jax.tree.map(
            lambda new, old: jnp.where(running.reshape((-1,) + (1,) * (old.ndim - 1)), new, old),
            jax.vmap(step)(states, running),
            states,
        )

    states = jax.vmap(start)(keys)
    states = jax.lax.while_loop(lambda s: jnp.any(_running(s)), step_running, states)
    return jax.vmap(episode)(states)


GROUP_THREADS = 2
"""Groups that :func:`simulate_many` runs at once, each from its own thread. One group's
program leaves the cores partly idle (its loops are many small steps). Measured on
paper-fig4a, float32, 2 cores, against one group at a time in the same run
(``experiments/bench.py simulate``): the default config 104 decisions/s against 81,
Algorithm 1 (1,024 candidates) 1,626 against 1,016. The episodes are the same, bit for
bit."""


def _simulate_groups(keys, *args) -> tuple[Episode, ...]:
    """:func:`_simulate_group_jit` over ``keys`` in groups of :func:`_group_size`, up to
    :data:`GROUP_THREADS` at once: the groups' episodes, in key order."""
    split = _key_groups(keys, _group_size(keys.shape[0]))

    def group(g: int) -> Episode:
        return _simulate_group_jit(split[g], *args)

    def done(g: int) -> Episode:
        return jax.block_until_ready(group(g))

    if any(isinstance(a, jax.core.Tracer) for a in jax.tree.leaves((split, args))):
        return tuple(group(g) for g in range(len(split)))  # in a caller's trace (thread-local)
    first = done(0)  # compiles, once rather than in each thread at the same time
    with ThreadPoolExecutor(GROUP_THREADS) as pool:
        return (first, *pool.map(done, range(1, len(split))))


@functools.partial(jax.jit, static_argnames=("size",))
def _key_groups(keys, size: int) -> tuple:
    """``keys`` in groups of ``size``, the last padded with copies of the last key."""
    n = keys.shape[0]
    groups = -(-n // size)
    padded = jnp.concatenate([keys, jnp.repeat(keys[-1:], groups * size - n, axis=0)])
    return tuple(padded[g * size : (g + 1) * size] for g in range(groups))


def _history_size(max_steps: int) -> int:
    """Steps the compiled histories hold: 64, or the next power of two above ``max_steps``."""
    return max(64, 1 << (max_steps - 1).bit_length())


def _trim(episode: Episode, max_steps: int, axis: int) -> Episode:
    """The first ``max_steps`` steps of an episode's histories (along ``axis``)."""

    def cut(a, n):
        return jax.lax.slice_in_dim(a, 0, n, axis=axis)

    poses = [cut(a, max_steps + 1) for a in episode[:3]]
    steps = [cut(a, max_steps) for a in episode[3:8]]
    movers = [cut(a, max_steps + 1) for a in episode[9:]]
    return Episode(*poses, *steps, episode.metrics, *movers)


# The outputs are assembled by one small program per call shape rather than an operation
# per leaf: a new shape compiled about 25 one-operation programs before (0.2 to 0.5 s).
@functools.partial(jax.jit, static_argnames=("max_steps",))
def _trimmed(episode: Episode, max_steps: int) -> Episode:
    """:func:`simulate`'s episode: its histories cut to ``max_steps``."""
    return _trim(episode, max_steps, axis=0)


@functools.partial(jax.jit, static_argnames=("n", "max_steps"))
def _joined(parts: tuple[Episode, ...], n: int, max_steps: int) -> Episode:
    """:func:`simulate_many`'s episodes: the groups' in key order, the first ``n`` (the
    last group's padding dropped), their histories cut to ``max_steps``."""
    joined = jax.tree.map(lambda *a: jnp.concatenate(a)[:n], *parts)
    return _trim(joined, max_steps, axis=1)


def _check_keys(key, batched: bool) -> None:
    """One PRNG key (shape ()), or a batch (K,) if ``batched``; raw uint32 keys add an axis."""
    dtype, shape = getattr(key, "dtype", None), getattr(key, "shape", None)
    if dtype is not None and jax.dtypes.issubdtype(dtype, jax.dtypes.prng_key):
        ok = len(shape) == int(batched)
    else:  # raw keys (jax.random.PRNGKey): uint32 key data on a trailing axis
        ok = dtype == jnp.uint32 and len(shape) == 1 + int(batched)
    if not ok:
        what = f"dtype {dtype}, shape {shape}" if dtype is not None else repr(key)
        if batched:
            raise ValueError(
                f"keys must be a batch of PRNG keys (jax.random.split(key, n)), got {what}"
            )
        raise ValueError(f"key must be one PRNG key (jax.random.key(seed)), got {what}")
    if batched and shape[0] == 0:
        raise ValueError("keys: an empty batch (jax.random.split(key, n) with n >= 1)")


def _check(scenario, config, max_steps, stop_on_infeasible) -> bool:
    """Validate :func:`simulate`'s arguments; ``stop_on_infeasible`` resolved (None: stop
    for the reward rules, whose ``NO_FEASIBLE`` hands the vehicle to a higher-level planner
    as in the paper, and go on for rule "chance" and MPPI, whose fallback is a move)."""
    check_scenario(scenario)
    if not isinstance(config, PlannerConfig | MPPIConfig):
        raise ValueError(
            f"config must be a PlannerConfig or an MPPIConfig, got {type(config).__name__}"
        )
    if isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1:
        raise ValueError(f"max_steps must be an int >= 1, got {max_steps!r}")
    if stop_on_infeasible is None:
        return isinstance(config, PlannerConfig) and config.rule != "chance"
    if not isinstance(stop_on_infeasible, bool):
        raise ValueError(f"stop_on_infeasible must be a bool or None, got {stop_on_infeasible!r}")
    return stop_on_infeasible


def _table(scenario: Scenario, config, table):
    """The cost-to-go of the config's decisions (None where a PlannerConfig needs none)."""
    if isinstance(config, MPPIConfig):
        return mppi.resolve_table(scenario, config, table, scenario.start.dtype)
    return planner_lib.resolve_table(scenario, config, table, scenario.start.dtype)


def simulate(
    key: PRNGKeyArray,
    scenario: Scenario,
    config: PlannerConfig | MPPIConfig | None = None,
    *,
    max_steps: int = DEFAULT_MAX_STEPS,
    stop_on_infeasible: bool | None = None,
    table=None,
) -> Episode:
    """Run one closed-loop episode (jit-compiled once per config's static part).

    Args:
        key: a PRNG key (``jax.random.key(seed)``); the same key gives the same episode.
        scenario: the world; its ``start_cov``, ``Q`` and ``R`` drive the noise.
        config: planner settings (default ``PlannerConfig()``), or an
            :class:`~jaxnav.mppi.MPPIConfig` (the MPPI baseline decides); ``config.dt`` is
            the period.
        max_steps: step limit (traced: step limits up to 64, or up to the same power of
            two, share one program).
        stop_on_infeasible: end the episode when no candidate is feasible (else execute
            the planner's fallback and go on). Default None: True for the reward rules
            (the paper hands that case to a higher-level planner; their fallback "stop"
            would stand still to the step limit), False for rule "chance" (its fallback
            is the least risky move, or standing still when that is less risky) and MPPI.
        table: the map's cost-to-go (:func:`jaxnav.costtogo.build`) when the config uses
            one (an MPPIConfig always does); default: built once for the call (memoised per
            world).

    Returns:
        An :class:`Episode` with histories and :class:`Metrics`.

    >>> import jax, jaxnav
    >>> s = jaxnav.scenarios.load("paper-fig4a")
    >>> algorithm1 = jaxnav.PlannerConfig(rule="sequential", num_durations=8)  # a small grid
    >>> ep = simulate(jax.random.key(0), s, algorithm1)
    >>> Outcome(int(ep.metrics.outcome)).label
    'goal'
    """
    config = PlannerConfig() if config is None else config
    _check_keys(key, batched=False)
    stop_on_infeasible = _check(scenario, config, max_steps, stop_on_infeasible)
    table = _table(scenario, config, table)
    history = _history_size(max_steps)
    args = (key, scenario.traced(), config, max_steps, stop_on_infeasible, table, history)
    return _trimmed(_simulate_jit(*args), max_steps)


def simulate_many(
    keys: PRNGKeyArray,
    scenario: Scenario,
    config: PlannerConfig | MPPIConfig | None = None,
    *,
    max_steps: int = DEFAULT_MAX_STEPS,
    stop_on_infeasible: bool | None = None,
    table=None,
) -> Episode:
    """:func:`simulate` over a batch of keys (Monte Carlo); leading axis = keys.

    The episodes run in equal groups of at most :data:`EPISODE_GROUP`, each group one
    vmapped loop, :data:`GROUP_THREADS` groups at a time (the fastest measured layout; the
    working memory is that of that many groups). The compiled program is one group's, so calls whose
    groups have the same size share it whatever their number of keys (100 keys and 1,000
    both run groups of 8; 5 and 10, of 5).

    The cost-to-go ``table`` (when the config uses one) is built once for all the keys.

    >>> import jax, jaxnav
    >>> s = jaxnav.scenarios.load("paper-fig5")
    >>> keys = jax.random.split(jax.random.key(0), 2)
    >>> algorithm1 = jaxnav.PlannerConfig(rule="sequential", num_durations=8)  # a small grid
    >>> eps = simulate_many(keys, s, algorithm1, max_steps=8)
    >>> eps.metrics.steps.shape
    (2,)
    """
    config = PlannerConfig() if config is None else config
    _check_keys(keys, batched=True)
    stop_on_infeasible = _check(scenario, config, max_steps, stop_on_infeasible)
    table = _table(scenario, config, table)
    history = _history_size(max_steps)
    args = (scenario.traced(), config, max_steps, stop_on_infeasible, table, history)
    return _joined(_simulate_groups(keys, *args), keys.shape[0], max_steps)
