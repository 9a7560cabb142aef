r"""One decision (paper section 3.2, Algorithm 1): score every candidate, select, report.

``plan(belief, scenario, config)`` builds the candidates of :mod:`jaxnav.candidates` from the
belief mean to the goal, predicts the N-step beliefs of all of them with
:func:`jaxnav.belief.rollout` (one vmap), scores them with the reward (13) of
:mod:`jaxnav.reward`, and applies a selection rule:

``"chance"`` (default)
    A chance constraint on the collision probability: among candidates whose bound
    :func:`jaxnav.risk.collision_bound` over the whole horizon (between step ends included)
    is ≤ ``risk_budget`` and whose first step moves, the least ``progress``: the time driven
    within the horizon plus the Reeds-Shepp time from the predicted mean at the horizon's
    end to the goal (a cost-to-go); ties to the lower risk. When none is within budget but
    standing still (braked) is, the status is ``WAIT`` and the decision is to stand still
    (the next update may make a way feasible); when not even that is, ``NO_FEASIBLE`` with
    the least risky candidate, or standing still if that is less risky still.
``"paper"``
    Candidates with reward ≥ 0 first; among them the one whose predicted mean after N steps
    is nearest the goal position (the paper's ``whichDirection``, min norm); ties to the
    shorter total path.
``"sequential"``
    Algorithm 1 as written: only the Reeds-Shepp optimum; if its reward is < 0, the first
    arc is lengthened step by step until the reward is ≥ 0 and, separately, shortened step
    by step; of the two, the one nearest the goal (ties: shorter). This is what
    :mod:`jaxnav.baseline` does sequentially, evaluated here on the same grid at once.
``"risk"``
    Among candidates with reward ≥ 0 that reach the goal, the least
    ``length + risk_weight / margin`` (``margin`` = :func:`jaxnav.reward.obstacle_margin`,
    > 1 outside every inflated ellipse): short paths that keep away from obstacles.

For the reward rules, when no candidate passes, the status is ``NO_FEASIBLE`` (the paper
leaves this case to a higher-level planner) and the decision is the configured fallback:
``"stop"`` (default, zero velocity for the whole horizon) or ``"best"`` (the candidate of
highest reward, ties by the paper rule). Nothing is ever NaN: the reported reward and
beliefs are those of the sequence actually returned, and every decision reports ``risk``,
the collision bound of its controls, so that the rules compare on one scale.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from jaxnav import belief as belief_lib
from jaxnav import candidates as cand
from jaxnav import costtogo as ctg
from jaxnav import dynamics
from jaxnav import reeds_shepp as rs
from jaxnav import reward as reward_lib
from jaxnav import risk as risk_lib
from jaxnav.belief import Belief
from jaxnav.scenarios import Scenario, check_scenario

RULES = ("chance", "paper", "sequential", "risk")
FALLBACKS = ("stop", "best")
COSTS_TO_GO = ("lattice", "reeds-shepp")
_DEFAULT_LATTICE = ctg.Lattice()

# Decision statuses.
REFERENCE = 0
"""The Reeds-Shepp optimum itself was selected (its reward is ≥ 0)."""
MODIFIED = 1
"""Another candidate (a changed first arc) was selected."""
NO_FEASIBLE = 2
"""No candidate is feasible (reward ≥ 0; rule "chance": risk ≤ budget): the fallback."""
AT_GOAL = 3
"""The belief mean is already inside the goal area: the decision is to stand still."""
WAIT = 4
"""Rule "chance": no moving candidate is within the budget but standing still is: stand
still (and observe) this step, decide again at the next."""
STATUS_NAMES = ("reference", "modified", "no_feasible", "at_goal", "wait")

# PlannerConfig's real-valued fields, by the bound they must respect.
_POSITIVE = ("dt", "first_arc_span", "k_sigma", "risk_budget", "refine_learning_rate")
_NONNEGATIVE = ("risk_weight", "refine_temperature", "refine_time_weight", "refine_goal_weight")


@dataclasses.dataclass(frozen=True)
class PlannerConfig:
    """Static planner settings (hashable: one compilation per distinct config).

    Attributes:
        horizon: N, number of predicted steps (paper: 3).
        dt: T, seconds per step (paper: 1).
        num_durations: G, first-arc durations per word and per first arc (default 128; the
            paper's Algorithm 1 is reproduced at 1024, ``jaxnav.sweep.VARIANTS``).
        first_arc_span: heading range of the duration grid, radians: family "words" varies
            each first arc by ±span/2 around its own, family "arc" from 0 to span.
        families: candidate families (:data:`jaxnav.candidates.FAMILIES`); default: all
            three for rule ``"chance"``, ``("words", "arc")`` (the paper's) for the others.
        rule: selection rule, one of :data:`RULES`.
        cost_to_go: rule ``"chance"``'s time from the horizon's end to the goal, one of
            :data:`COSTS_TO_GO`: ``"lattice"`` (default, :mod:`jaxnav.costtogo`: round the
            obstacles, heading- and reverse-aware) or ``"reeds-shepp"`` (obstacle-blind).
        lattice: resolution and costs of the cost-to-go table (:class:`~jaxnav.costtogo.Lattice`).
        risk_budget: rule ``"chance"``: the largest collision probability (the bound of
            :func:`jaxnav.risk.collision_bound` over the horizon) a decision may take, in
            (0, 1]. Default 0.01: measured in closed loop (README), the rate of collisions
            per episode stays below 1 % because only the first of the N steps is executed
            before the next decision, and the bound exceeds the true probability.
        risk_substeps: windows per step of the collision bound (``substeps`` there).
        risk_updates: the collision bound of steps 2 … N assumes the vehicle's expected
            measurement update at each step end (:func:`jaxnav.belief.rollout` with ``R``:
            the covariance the EKF will have when it gets there, as it observes every
            step and decides again); the first step, the one executed, is the same either
            way. ``False``: the open-loop prediction of the paper (12) for every step,
            whose 3-σ ellipse at the horizon's end is about 1 m across at σ = 0.1, so that
            no decision passes a wall within 1 % (README: the measured effect).
        risk_weight: weight of the risk term of rule ``"risk"`` (world units).
        model: motion model of the prediction, ``"arc"`` (exact) or ``"euler"`` (paper).
        ellipse: reward ellipse, ``"diag"`` (paper) or ``"full"`` (Mahalanobis).
        k_sigma: ellipse boundary in standard deviations (paper: 1).
        fallback: decision when nothing is feasible, one of :data:`FALLBACKS`.
        refine: run the optax refinement of :mod:`jaxnav.refine` on the selected candidate.
        refine_steps: optimiser steps.
        refine_optimizer: an optax optimiser name (e.g. ``"adam"``, ``"sgd"``).
        refine_learning_rate: its learning rate.
        refine_temperature: temperature of the smooth reward surrogate.
        refine_time_weight: weight of the total path time in the refinement loss (per s).
        refine_goal_weight: weight of the squared terminal error to the goal in the
            refinement loss (per unit² / rad²).
    """

    horizon: int = 3
    dt: float = 1.0
    num_durations: int = 128
    first_arc_span: float = 2 * math.pi
    families: tuple[str, ...] | None = None
    rule: str = "chance"
    cost_to_go: str = "lattice"
    lattice: ctg.Lattice = _DEFAULT_LATTICE
    risk_budget: float = 0.01
    risk_substeps: int = risk_lib.SUBSTEPS
    risk_updates: bool = True
    risk_weight: float = 1.0
    model: str = "arc"
    ellipse: str = "diag"
    k_sigma: float = 1.0
    fallback: str = "stop"
    refine: bool = False
    refine_steps: int = 50
    refine_optimizer: str = "adam"
    refine_learning_rate: float = 0.05
    refine_temperature: float = 0.05
    refine_time_weight: float = 0.01
    refine_goal_weight: float = 0.1

    def __post_init__(self):
        for name in ("horizon", "num_durations", "refine_steps", "risk_substeps"):
            value = getattr(self, name)
            if not _is_int(value) or value < 1:
                raise ValueError(f"PlannerConfig.{name} must be an int >= 1, got {value!r}")
            object.__setattr__(self, name, int(value))
        if self.num_durations % 2:
            raise ValueError(
                f"PlannerConfig.num_durations must be even (a grid centred on each word's "
                f"own duration), got {self.num_durations}"
            )
        for name in _POSITIVE + _NONNEGATIVE:
            _check_number(name, getattr(self, name), positive=name in _POSITIVE)
            object.__setattr__(self, name, float(getattr(self, name)))
        if self.risk_budget > 1:
            raise ValueError(
                "PlannerConfig.risk_budget must be a probability in (0, 1], "
                f"got {self.risk_budget!r}"
            )
        choices = {
            "rule": RULES,
            "fallback": FALLBACKS,
            "model": dynamics.MODELS,
            "ellipse": reward_lib.ELLIPSE_VARIANTS,
            "cost_to_go": COSTS_TO_GO,
        }
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ValueError(
                    f"PlannerConfig.{name} must be one of {allowed}, got {getattr(self, name)!r}"
                )
        if not isinstance(self.lattice, ctg.Lattice):
            raise ValueError(
                f"PlannerConfig.lattice must be a costtogo.Lattice, got {self.lattice!r}"
            )
        families = self.families
        if families is None:
            families = cand.FAMILIES if self.rule == "chance" else ("words", "arc")
        if (
            isinstance(families, str)
            or not isinstance(families, tuple | list)
            or not families
            or not all(isinstance(f, str) and f in cand.FAMILIES for f in families)
        ):
            raise ValueError(
                f"PlannerConfig.families must be a non-empty tuple from {cand.FAMILIES}, "
                f"got {families!r}"
            )
        object.__setattr__(self, "families", tuple(f for f in cand.FAMILIES if f in families))
        for name in ("refine", "risk_updates"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(
                    f"PlannerConfig.{name} must be a bool, got {getattr(self, name)!r}"
                )
        if self.refine_optimizer not in _optax_names():
            raise ValueError(
                f"PlannerConfig.refine_optimizer: unknown optax optimiser {self.refine_optimizer!r}"
            )


def num_candidates(config: PlannerConfig) -> int:
    """Number of candidates that :func:`plan` scores per decision under ``config``.

    >>> num_candidates(PlannerConfig())
    7680
    """
    if config.rule == "sequential":
        return config.num_durations
    per_family = {"words": rs.NUM_WORDS, "arc": 6, "lattice": 6}
    return config.num_durations * sum(per_family[f] for f in config.families)


def uses_table(config: PlannerConfig) -> bool:
    """Whether decisions under ``config`` need a :class:`jaxnav.costtogo.CostToGo` table."""
    return _lattice_progress(config) or "lattice" in config.families


def _lattice_progress(config: PlannerConfig) -> bool:
    """Rule "chance" with the lattice cost-to-go (other rules do not select on progress)."""
    return config.rule == "chance" and config.cost_to_go == "lattice"


def _is_int(value) -> bool:
    """A Python or NumPy integer, not a bool."""
    return isinstance(value, numbers.Integral) and not isinstance(value, bool | np.bool_)


def _check_number(name: str, value, positive: bool) -> None:
    """A finite real number (not a bool), ``> 0`` or ``>= 0``, else ValueError."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
        raise ValueError(f"PlannerConfig.{name} must be a number, got {value!r}")
    bound = "> 0" if positive else ">= 0"
    if not math.isfinite(value) or value < 0 or (positive and value == 0):
        raise ValueError(f"PlannerConfig.{name} must be finite and {bound}, got {value!r}")


def _optax_names() -> tuple[str, ...]:
    import optax

    return tuple(
        n
        for n in ("adam", "adamw", "sgd", "rmsprop", "adabelief", "lion", "nadam")
        if hasattr(optax, n)
    )


class Decision(NamedTuple):
    """The outcome of one :func:`plan` call (all arrays; batch with vmap).

    Attributes:
        controls: (N, P, 3) pieces (v, ω, fraction of dt) for the whole horizon; execute
            ``controls[0]`` now (P = 7: the 6 path segments and an idle piece).
        path: the selected path (steer (6,), signed lengths (6,), word of its RS part).
        family: candidate family index (:data:`jaxnav.candidates.FAMILIES`).
        first_arc: the selected first-arc duration, seconds.
        reward: reward (13) of the returned controls.
        beliefs: the N predicted beliefs of the returned controls.
        num_feasible: number of feasible candidates (reward ≥ 0; rule "chance": moving,
            risk ≤ budget).
        status: one of REFERENCE, MODIFIED, NO_FEASIBLE, AT_GOAL, WAIT.
        reference: the Reeds-Shepp optimum from the mean (the paper's planner path).
        reference_first_arc: its first-arc duration, seconds.
        risk: the collision bound (:func:`jaxnav.risk.collision_bound`) of the returned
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
    )


class Scores(NamedTuple):
    """Per-candidate predictions and scores (C leading axis).

    ``distance``: predicted mean after N steps to the goal position; ``length``: the path's
    length; ``margin``: :func:`jaxnav.reward.obstacle_margin`; ``risk``: the collision bound
    over the horizon (0 where not computed); ``progress``: the time driven within the
    horizon plus the Reeds-Shepp time from the horizon's end to the goal, seconds.
    """

    controls: Float[Array, "C N P 3"]
    beliefs: Belief
    reward: Float[Array, " C"]
    distance: Float[Array, " C"]
    length: Float[Array, " C"]
    margin: Float[Array, " C"]
    risk: Float[Array, " C"]
    progress: Float[Array, " C"]


def _controls(steer, lengths, scenario: Scenario, config: PlannerConfig):
    """Controls ``(N, P, 3)`` of ONE path ``(steer, lengths)`` over the horizon."""
    r = scenario.turning_radius
    return rs.controls((steer, lengths), r, scenario.v_max, config.dt, config.horizon)


def predict(b: Belief, steer, lengths, scenario: Scenario, config: PlannerConfig):
    """Controls ``(N, P, 3)`` of ONE path ``(steer, lengths)`` and its N predicted beliefs."""
    us = _controls(steer, lengths, scenario, config)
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
                b, us, config.dt, scenario.Q, config.model, scenario.noise_model, R=scenario.R
            )
    return risk_lib.collision_bound(
        b, us, config.dt, scenario, config.model, config.risk_substeps, beliefs=bs
    )


def progress(length, bs: Belief, scenario: Scenario, config: PlannerConfig, table=None):
    """Time driven within the horizon plus the cost-to-go from its end, seconds.

    The cost-to-go is ``table``'s (:func:`jaxnav.costtogo.lookup`) for rule ``"chance"``
    with ``cost_to_go="lattice"``, else the Reeds-Shepp time to the goal pose.
    """
    horizon_time = config.horizon * config.dt
    driven = jnp.minimum(length / scenario.v_max, horizon_time)
    if _lattice_progress(config):
        if table is None:
            raise ValueError(
                'cost_to_go="lattice" needs the cost-to-go table (jaxnav.planner.resolve_table)'
            )
        return driven + ctg.lookup(table, bs.mean[-1])
    rest = rs.distance(bs.mean[-1], scenario.goal, scenario.turning_radius)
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
    params = reward_params(scenario, config.k_sigma)
    if with_risk and config.risk_updates:  # one scan for both covariances
        us = _controls(steer, lengths, scenario, config)
        args = (config.dt, scenario.Q, config.model, scenario.noise_model, scenario.R)
        bs, updated = belief_lib.rollout_pair(b, us, *args)
    else:
        (us, bs), updated = predict(b, steer, lengths, scenario, config), None
    value = reward_lib.reward(bs.mean, bs.cov, params, config.ellipse)
    margin = reward_lib.obstacle_margin(bs.mean, bs.cov, params, config.ellipse)
    dist = jnp.linalg.norm(bs.mean[-1, :2] - scenario.goal[:2])
    length = jnp.sum(jnp.abs(lengths))
    if with_risk:
        risk = horizon_risk(b, us, bs, scenario, config, updated)
        prog = progress(length, bs, scenario, config, table)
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


def _lexmin(mask: Bool[Array, " C"], primary, secondary) -> Int[Array, ""]:
    """Index of the least ``primary`` among ``mask``, ties (to rounding) by ``secondary``."""
    inf = jnp.asarray(jnp.inf, primary.dtype)
    p = jnp.where(mask, primary, inf)
    best = jnp.min(p)
    tol = 64 * jnp.finfo(primary.dtype).eps * (1 + jnp.abs(best))
    return jnp.argmin(jnp.where(mask & (p <= best + tol), secondary, inf))


def _select_sequential(feasible, s: Scores, offsets) -> Int[Array, ""]:
    """Algorithm 1 on one word's grid: nearest feasible duration on each side, then nearest."""
    big = jnp.iinfo(jnp.int32).max
    up = jnp.argmin(jnp.where(feasible & (offsets >= 0), offsets, big))
    down = jnp.argmax(jnp.where(feasible & (offsets < 0), offsets, -big))
    both = jnp.zeros_like(feasible).at[up].set(feasible[up]).at[down].set(feasible[down])
    return jnp.where(feasible[up] & (offsets[up] == 0), up, _lexmin(both, s.distance, s.length))


def _candidates(b: Belief, scenario: Scenario, config: PlannerConfig, table=None):
    """Candidates of ``config`` from ``b`` and the reference path (the Reeds-Shepp optimum)."""
    r = scenario.turning_radius
    step = cand.grid_step(scenario.omega_max, config.num_durations, config.first_arc_span)
    if config.rule == "sequential":
        paths, totals = rs.all_paths(b.mean, scenario.goal, r)
        reference = cand.shortest_of(paths, totals)
        cs = cand.word_variants(
            paths, totals, scenario.v_max, config.num_durations, step, reference.word[None]
        )
        return cs, reference
    return cand.generate(
        b.mean,
        scenario.goal,
        r,
        scenario.v_max,
        config.num_durations,
        step,
        config.families,
        table,
        config.horizon * config.dt,
    )


def evaluate_core(
    b: Belief,
    scenario: Scenario,
    config: PlannerConfig,
    with_risk: bool = True,
    table: ctg.CostToGo | None = None,
):
    """Candidates of ``config`` from ``b``, their :class:`Scores`, and the reference path."""
    cs, reference = _candidates(b, scenario, config, table)
    return cs, score(b, cs.path, scenario, config, with_risk, table), reference


def _standstill(paths: rs.Path) -> rs.Path:
    """The path of standing still in the layout of ``paths``: every length 0, which
    :func:`rs.controls` turns into zero velocity for the whole horizon."""
    return jax.tree.map(lambda a: jnp.zeros_like(a[0]), paths)


def _split_last(tree):
    """(every row but the last, the last row) of a batched pytree."""
    return jax.tree.map(lambda a: a[:-1], tree), jax.tree.map(lambda a: a[-1], tree)


def _moves_first(us: Float[Array, "C N P 3"]) -> Bool[Array, " C"]:
    """Candidates whose first step drives somewhere (a zero first step is standing still)."""
    return jnp.sum(jnp.abs(us[:, 0, :, 0]) * us[:, 0, :, 2], axis=-1) > 0


def _select_chance(cs: cand.Candidates, s: Scores, stop_risk, config: PlannerConfig):
    """Rule "chance": (index, feasible mask, any feasible, stop instead of the index, wait)."""
    usable = cs.valid & _moves_first(s.controls)
    feasible = usable & (s.risk <= config.risk_budget)
    any_feasible = jnp.any(feasible)
    safest = _lexmin(usable, s.risk, s.progress)
    index = jnp.where(any_feasible, _lexmin(feasible, s.progress, s.risk), safest)
    stop = ~any_feasible & ((stop_risk <= s.risk[safest]) | ~jnp.any(usable))
    wait = ~any_feasible & (stop_risk <= config.risk_budget)
    return index, feasible, any_feasible, stop | wait, wait


def plan_core(
    b: Belief, scenario: Scenario, config: PlannerConfig, table: ctg.CostToGo | None = None
) -> Decision:
    """:func:`plan` without input validation or jit (for use inside other traced code).

    ``table`` is the cost-to-go when :func:`uses_table` (cast to the belief's dtype).
    """
    dtype = b.mean.dtype
    chance = config.rule == "chance"
    cs, reference = _candidates(b, scenario, config, table)
    # Standing still is the path of zero lengths. Rule "chance" scores it as one more
    # candidate (one program for both; its risk enters the selection); the reward rules,
    # whose scoring is light, score it apart (appended, it made their decision 2x slower).
    zero = _standstill(cs.path)
    if chance:
        paths = jax.tree.map(lambda a, z: jnp.concatenate([a, z[None]]), cs.path, zero)
        s, still = _split_last(score(b, paths, scenario, config, True, table))
    else:
        s = score(b, cs.path, scenario, config, False, table)
        still = score_path(b, zero.steer, zero.lengths, scenario, config, False, table)
    stop_us, stop_bs = still.controls, still.beliefs
    if chance:
        index, feasible, any_feasible, stop_fallback, wait = _select_chance(
            cs, s, still.risk, config
        )
    else:
        feasible = cs.valid & (s.reward >= 0)
        if config.rule == "sequential":
            index = _select_sequential(feasible, s, cs.offset)
        elif config.rule == "risk":
            weight = config.risk_weight / jnp.maximum(s.margin, jnp.finfo(dtype).tiny)
            index = _lexmin(feasible & cs.reaches_goal, s.length + weight, s.distance)
        else:
            index = _lexmin(feasible, s.distance, s.length)
        any_feasible = feasible[index]
        if config.rule == "risk":
            any_feasible = jnp.any(feasible & cs.reaches_goal)
        if config.fallback == "best":
            best = jnp.max(jnp.where(cs.valid, s.reward, -jnp.inf))
            fallback_index = _lexmin(cs.valid & (s.reward >= best), s.distance, s.length)
            index = jnp.where(any_feasible, index, fallback_index)
        stop_fallback = ~any_feasible & (config.fallback == "stop")
        wait = jnp.zeros((), bool)
    pick = jax.tree.map(lambda a: a[index], (cs, s))
    chosen, chosen_scores = pick
    # Stand still when already at the goal, or when the fallback is to stop; the reported
    # beliefs, reward and risk are then those of standing still.
    at_goal = jnp.sum((b.mean[:2] - scenario.goal[:2]) ** 2) <= scenario.goal_eps
    stop = at_goal | stop_fallback
    stop_reward = still.reward
    is_reference = (
        (chosen.family == 0) & (chosen.offset == 0) & (chosen.path.word == reference.word)
    )
    status = jnp.where(
        at_goal,
        AT_GOAL,
        jnp.where(
            wait,
            WAIT,
            jnp.where(~any_feasible, NO_FEASIBLE, jnp.where(is_reference, REFERENCE, MODIFIED)),
        ),
    )
    zero_path = jax.tree.map(jnp.zeros_like, chosen.path)

    def choose(a, b_):
        return jnp.where(stop, a, b_)

    stop_risk, chosen_risk = still.risk, chosen_scores.risk
    if not chance:  # the reward rules score without risk: bound the two sequences needed
        pair = jax.tree.map(lambda a, z: jnp.stack([a, z]), chosen_scores, still)
        chosen_risk, stop_risk = jax.vmap(lambda us, bs: horizon_risk(b, us, bs, scenario, config))(
            pair.controls, pair.beliefs
        )
    decision = Decision(
        controls=choose(stop_us, chosen_scores.controls),
        path=jax.tree.map(choose, zero_path, chosen.path),
        family=jnp.where(stop, -1, chosen.family),
        first_arc=choose(jnp.zeros((), dtype), chosen.first_arc),
        reward=choose(stop_reward, chosen_scores.reward),
        beliefs=jax.tree.map(choose, stop_bs, chosen_scores.beliefs),
        num_feasible=jnp.sum(feasible).astype(jnp.int32),
        status=status.astype(jnp.int32),
        reference=reference,
        reference_first_arc=jnp.abs(reference.lengths[0]) / scenario.v_max,
        risk=choose(stop_risk, chosen_risk),
    )
    if config.refine:
        from jaxnav import refine  # refine imports this module

        decision = refine.refine_decision(b, scenario, decision, config, table)
    return decision


_plan_jit = jax.jit(plan_core, static_argnames="config")
_evaluate_jit = jax.jit(evaluate_core, static_argnames=("config", "with_risk"))


def resolve_table(scenario: Scenario, config: PlannerConfig, table, dtype):
    """The cost-to-go ``config`` needs (built and memoised when None), checked, in ``dtype``.

    None when the config needs none. A table for another world is refused (ValueError).
    """
    if not uses_table(config):
        return None
    if table is None:
        table = ctg.table_for(scenario, config.lattice)
    else:
        ctg.check_table(table, scenario, config.lattice)
    return table.astype(dtype)


def _boundary(b: Belief, scenario: Scenario, config: PlannerConfig | None, table=None):
    """Validate the public arguments; the belief in its own dtype, the scenario traced."""
    config = PlannerConfig() if config is None else config
    if not isinstance(config, PlannerConfig):
        raise ValueError(f"config must be a PlannerConfig, got {type(config).__name__}")
    check_scenario(scenario)
    if not isinstance(b, Belief):
        raise ValueError(f"b must be a Belief(mean, cov), got {type(b).__name__}")
    if isinstance(b.mean, jax.core.Tracer) or isinstance(b.cov, jax.core.Tracer):
        if jnp.shape(b.mean) != (3,) or jnp.shape(b.cov) != (3, 3):
            raise ValueError(
                f"b: expected mean (3,) and cov (3, 3) (vmap for batches), got "
                f"{jnp.shape(b.mean)} and {jnp.shape(b.cov)}"
            )
    else:
        belief_lib.make_belief(b.mean, b.cov)
    dtype = jnp.asarray(b.mean).dtype
    if not jnp.issubdtype(dtype, jnp.floating):  # an integer mean: JAX's default float
        dtype = jnp.result_type(float)
    b = Belief(jnp.asarray(b.mean, dtype), jnp.asarray(b.cov, dtype))
    table = resolve_table(scenario, config, table, dtype)
    return b, scenario.astype(dtype).traced(), config, table


def evaluate(
    b: Belief,
    scenario: Scenario,
    config: PlannerConfig | None = None,
    table: ctg.CostToGo | None = None,
) -> tuple[cand.Candidates, Scores]:
    """Every candidate :func:`plan` considers from ``b``, and its :class:`Scores`.

    For looking inside a decision (plots of the candidates coloured by reward, analyses);
    only ``candidates.valid`` entries are real paths. Jit-compiled once per config.

    >>> import jaxnav
    >>> s = jaxnav.scenarios.load("paper-fig4a")
    >>> cs, scores = evaluate(s.belief, s, PlannerConfig(num_durations=8))
    >>> cs.valid.shape == scores.reward.shape == (num_candidates(PlannerConfig(num_durations=8)),)
    True
    """
    b, scenario, config, table = _boundary(b, scenario, config, table)
    cs, scores, _ = _evaluate_jit(b, scenario, config, config.rule == "chance", table)
    return cs, scores


def plan(
    b: Belief,
    scenario: Scenario,
    config: PlannerConfig | None = None,
    table: ctg.CostToGo | None = None,
) -> Decision:
    """Decide what to do from belief ``b`` in ``scenario`` (jit-compiled once per config).

    Args:
        b: current belief (mean (3,), cov (3, 3)); validated when concrete.
        scenario: the world (goal, obstacles, vehicle, noise); checked again by
            :func:`jaxnav.scenarios.check_scenario`.
        config: planner settings; default ``PlannerConfig()``.
        table: the map's cost-to-go (:func:`jaxnav.costtogo.build`), when the config uses
            one: build it once to plan many decisions in one map. Default: built on first
            use and memoised per world. A table built for another world is refused.

    Returns:
        A :class:`Decision`; ``decision.controls[0]`` is the control to execute now.

    Raises:
        ValueError: a bad belief, scenario, config or table (naming the field), before
            tracing.

    >>> import jaxnav
    >>> s = jaxnav.scenarios.load("paper-fig4a")
    >>> d = plan(s.belief, s, PlannerConfig(num_durations=64))
    >>> STATUS_NAMES[int(d.status)] in STATUS_NAMES, d.controls.shape
    (True, (3, 7, 3))
    """
    return _plan_jit(*_boundary(b, scenario, config, table))
