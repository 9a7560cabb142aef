"""Scoring of candidate paths: controls, predicted beliefs, reward (13), collision bound, progress.

Written for ONE path (:func:`score_path`) and vmapped over the candidates (:func:`score`);
:mod:`jaxnav.planner` selects among the :class:`Scores` and reports a :class:`Decision`,
:mod:`jaxnav.planner.refine` improves one.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from jaxnav import belief as belief_lib
from jaxnav import costtogo as ctg
from jaxnav import reeds_shepp as rs
from jaxnav.belief import Belief
from jaxnav.planner import reward as reward_lib
from jaxnav.planner import risk as risk_lib
from jaxnav.planner.config import PlannerConfig, lattice_progress
from jaxnav.scenarios import Scenario

__all__ = [
    "Decision",
    "Scores",
    "horizon_risk",
    "path_controls",
    "predict",
    "progress",
    "reward_and_risk",
    "reward_params",
    "score",
    "score_controls",
    "score_path",
]


class Decision(NamedTuple):
    """The outcome of one :func:`jaxnav.plan` call (all arrays; batch with vmap).

    Attributes:
        controls: (N, P, 3) pieces (v, ω, fraction of dt) for the whole horizon; execute
            ``controls[0]`` now (P = 7: the 6 path segments and an idle piece).
        path: the selected path (steer (6,), signed lengths (6,), word of its RS part).
        family: candidate family index (:data:`jaxnav.planner.candidates.FAMILIES`).
        first_arc: the selected first-arc duration, seconds.
        reward: reward (13) of the returned controls.
        beliefs: the N predicted beliefs of the returned controls.
        num_feasible: number of feasible candidates (reward ≥ 0; rule "chance": moving,
            risk ≤ budget, among those bounded: all of them under ``risk_chunk=None``).
        status: a :class:`jaxnav.status.Status` code.
        reference: the Reeds-Shepp optimum from the mean (the paper's planner path).
        reference_first_arc: its first-arc duration, seconds.
        risk: the collision bound (:func:`jaxnav.planner.risk.collision_bound`) of the returned
            controls over the horizon, whatever the rule.
    """

    controls: Float[Array, "N P 3"]
    path: rs.Path
    family: Int[Array, ""]
    first_arc: Float[Array, ""]
    reward: Float[Array, ""]
    beliefs: Belief
    num_feasible: Int[Array, ""]
    status: Int[Array, ""]
    reference: rs.Path
    reference_first_arc: Float[Array, ""]
    risk: Float[Array, ""]


def reward_params(scenario: Scenario, k_sigma) -> reward_lib.RewardParams:
    """The reward parameters of a scenario (traceable; the scenario is already validated)."""
    return reward_lib.RewardParams(
        goal=scenario.goal[:2],
        goal_eps=scenario.goal_eps,
        obstacles=scenario.obstacles,
        obstacle_radii=scenario.obstacle_radii,
        vehicle_radius=scenario.vehicle_radius,
        k_sigma=jnp.asarray(k_sigma, scenario.goal.dtype),
        segments=scenario.segments,
        segment_radii=scenario.segment_radii,
        polygons=scenario.polygons,
    )


class Scores(NamedTuple):
    """Per-candidate predictions and scores (C leading axis).

    ``distance``: predicted mean after N steps to the goal position; ``length``: the path's
    length; ``margin``: :func:`jaxnav.planner.reward.obstacle_margin`; ``risk``: the collision bound
    over the horizon (0 where not computed); ``progress``: the time driven within the
    horizon plus the cost-to-go from the horizon's end (:func:`progress`), seconds.
    """

    controls: Float[Array, "C N P 3"]
    beliefs: Belief
    reward: Float[Array, " C"]
    distance: Float[Array, " C"]
    length: Float[Array, " C"]
    margin: Float[Array, " C"]
    risk: Float[Array, " C"]
    progress: Float[Array, " C"]


def path_controls(steer, lengths, scenario: Scenario, config: PlannerConfig):
    """Controls ``(N, P, 3)`` of ONE path ``(steer, lengths)`` over the horizon."""
    r = scenario.turning_radius
    return rs.controls((steer, lengths), r, scenario.v_max, config.dt, config.horizon)


def predict(b: Belief, steer, lengths, scenario: Scenario, config: PlannerConfig):
    """Controls ``(N, P, 3)`` of ONE path ``(steer, lengths)`` and its N predicted beliefs."""
    us = path_controls(steer, lengths, scenario, config)
    return us, belief_lib.rollout(b, us, config.dt, scenario.Q, config.model, scenario.noise_model)


def horizon_risk(
    b: Belief, us, bs: Belief, scenario: Scenario, config: PlannerConfig, updated=None
):
    """The collision bound of controls ``us`` with predicted beliefs ``bs`` from ``b``.

    Under ``config.risk_updates`` the beliefs are those with the expected updates instead
    (same means, the posterior covariances): ``updated`` when given, else computed here.
    """
    if config.risk_updates:
        bs = updated
        if bs is None:
            bs = belief_lib.rollout(
                b,
                us,
                config.dt,
                scenario.Q,
                config.model,
                scenario.noise_model,
                R=scenario.sensor_cov,
            )
    return risk_lib.collision_bound_core(
        b, us, config.dt, scenario, config.model, config.risk_substeps, beliefs=bs
    )


def _require_table(config: PlannerConfig, table) -> None:
    """A ValueError when ``config``'s progress needs the cost-to-go table and there is none."""
    if lattice_progress(config) and table is None:
        raise ValueError(
            'cost_to_go="lattice" needs the cost-to-go table (jaxnav.planner.resolve_table)'
        )


def progress(length, end, scenario: Scenario, config: PlannerConfig, table=None):
    """Time driven within the horizon plus the cost-to-go from its end, seconds.

    ``length`` is the path's length and ``end`` (3,) the predicted mean at the horizon's
    end. The cost-to-go is ``table``'s (:func:`jaxnav.costtogo.lookup`) for rule
    ``"chance"`` with ``cost_to_go="lattice"``, else the Reeds-Shepp time to the goal pose.
    """
    horizon_time = config.horizon * config.dt
    driven = jnp.minimum(length / scenario.v_max, horizon_time)
    _require_table(config, table)
    if lattice_progress(config):
        return driven + ctg.lookup(table, end)
    rest = rs.distance(end, scenario.goal, scenario.turning_radius)
    return driven + rest / scenario.v_max


def score_path(
    b: Belief,
    steer,
    lengths,
    scenario: Scenario,
    config: PlannerConfig,
    with_risk: bool = True,
    table: ctg.CostToGo | None = None,
) -> Scores:
    """:class:`Scores` of ONE path (no candidate axis); :func:`score` vmaps it.

    ``with_risk=False`` (static) leaves ``risk`` and ``progress`` at 0 (the reward rules
    select without them); ``table`` is the cost-to-go of ``progress`` (``cost_to_go="lattice"``).
    """
    if with_risk:
        _require_table(config, table)  # before any work
    us = path_controls(steer, lengths, scenario, config)
    return score_controls(b, us, jnp.sum(jnp.abs(lengths)), scenario, config, with_risk, table)


def _predicted(b: Belief, us, scenario: Scenario, config: PlannerConfig, with_risk: bool):
    """The N predicted beliefs of ``us``, and those with the expected updates when the risk
    needs them (``config.risk_updates``; else None): one scan for both covariances."""
    args = (config.dt, scenario.Q, config.model, scenario.noise_model)
    if with_risk and config.risk_updates:
        return belief_lib.rollout_pair(b, us, *args, scenario.sensor_cov)
    return belief_lib.rollout(b, us, *args), None


def reward_and_risk(b: Belief, us: Float[Array, "N P 3"], scenario: Scenario, config):
    """The predicted beliefs, reward (13) and collision bound of controls ``us``: what rule
    "chance"'s search computes per candidate (its progress is known before)."""
    bs, updated = _predicted(b, us, scenario, config, True)
    value = reward_lib.reward(
        bs.mean, bs.cov, reward_params(scenario, config.k_sigma), config.ellipse
    )
    return bs, value, horizon_risk(b, us, bs, scenario, config, updated)


def score_controls(
    b: Belief,
    us: Float[Array, "N P 3"],
    length: Float[Array, ""],
    scenario: Scenario,
    config: PlannerConfig,
    with_risk: bool = True,
    table: ctg.CostToGo | None = None,
) -> Scores:
    """:func:`score_path` of a path already turned into its controls ``us`` (its length
    ``length``)."""
    if with_risk:
        _require_table(config, table)  # before any work
    params = reward_params(scenario, config.k_sigma)
    bs, updated = _predicted(b, us, scenario, config, with_risk)
    value = reward_lib.reward(bs.mean, bs.cov, params, config.ellipse)
    margin = reward_lib.obstacle_margin(bs.mean, bs.cov, params, config.ellipse)
    dist = jnp.linalg.norm(bs.mean[-1, :2] - scenario.goal[:2])
    if with_risk:
        risk = horizon_risk(b, us, bs, scenario, config, updated)
        prog = progress(length, bs.mean[-1], scenario, config, table)
    else:
        risk = prog = jnp.zeros((), value.dtype)
    return Scores(us, bs, value, dist, length, margin, risk, prog)


def score(
    b: Belief,
    paths: rs.Path,
    scenario: Scenario,
    config: PlannerConfig,
    with_risk: bool = True,
    table: ctg.CostToGo | None = None,
) -> Scores:
    """Controls, predicted beliefs, reward and selection keys of every path in ``paths``."""
    return jax.vmap(lambda s, ell: score_path(b, s, ell, scenario, config, with_risk, table))(
        paths.steer, paths.lengths
    )
