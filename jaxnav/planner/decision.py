r"""One decision (Algorithm 1, ``docs/method.md`` §3.2b): score every candidate, select, report.

``plan(belief, scenario, config)`` builds the candidates of :mod:`jaxnav.planner.candidates`
from the belief mean to the goal, predicts the N-step beliefs of all of them with
:func:`jaxnav.belief.rollout` (one vmap), scores them with the reward (13) of
:mod:`jaxnav.planner.reward`, and applies a selection rule:

``"chance"`` (default)
    A chance constraint on the collision probability: among candidates whose bound
    :func:`jaxnav.planner.risk.collision_bound` over the whole horizon (between step ends included)
    is ≤ ``risk_budget`` and whose first step moves, the least ``progress``: the time driven
    within the horizon plus the cost-to-go from the predicted mean at the horizon's end
    (:func:`jaxnav.planner.scoring.progress`: the lattice table's, or the Reeds-Shepp time); ties
    to the lower risk. The bound, most of a decision's cost, is taken in ascending
    progress and only until the decision is settled (``risk_chunk``). When none is
    within budget but standing still (braked) is, the
    status is ``WAIT`` and the decision is to stand still
    (the next update may make a way feasible); when not even that is, ``NO_FEASIBLE`` with
    the least risky candidate, or standing still if that is less risky still. After
    ``wait_limit`` decisions in a row that stood still (``waited``), the least risky
    candidate moves in either case (status ``NO_FEASIBLE``) if the step it executes, bounded
    with four times the windows, is within the budget (the vehicle can brake at the next
    decision): a converged belief in front of a gap the bound will not pass would
    otherwise wait for ever.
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
    ``length + risk_weight / margin`` (``margin`` = :func:`jaxnav.planner.reward.obstacle_margin`,
    > 1 outside every inflated ellipse): short paths that keep away from obstacles.

For the reward rules, when no candidate passes, the status is ``NO_FEASIBLE`` (the paper
leaves this case to a higher-level planner) and the decision is the configured fallback:
``"stop"`` (default, zero velocity for the whole horizon) or ``"best"`` (the candidate of
highest reward, ties by the paper rule). Nothing is ever NaN: the reported reward and
beliefs are those of the sequence actually returned, and every decision reports ``risk``,
the collision bound of its controls, so that the rules compare on one scale.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax
from jaxtyping import Array, Bool, Float, Int

from jaxnav import belief as belief_lib
from jaxnav import costtogo as ctg
from jaxnav import reeds_shepp as rs
from jaxnav._checks import is_int, is_option
from jaxnav.belief import Belief
from jaxnav.planner import candidates as cand
from jaxnav.planner import refine as refine_lib
from jaxnav.planner import risk as risk_lib
from jaxnav.planner import rules
from jaxnav.planner.config import (
    COSTS_TO_GO,
    FALLBACKS,
    RULES,
    PlannerConfig,
    RefineConfig,
    num_candidates,
    uses_table,
)
from jaxnav.planner.scoring import (
    Decision,
    Scores,
    horizon_risk,
    path_controls,
    progress,
    reward_and_risk,
    score,
    score_path,
)
from jaxnav.scenarios import Scenario, check_scenario
from jaxnav.status import Status

__all__ = [
    "COSTS_TO_GO",
    "FALLBACKS",
    "RULES",
    "Decision",
    "PlannerConfig",
    "RefineConfig",
    "evaluate",
    "evaluate_core",
    "num_candidates",
    "plan",
    "plan_core",
    "resolve_table",
    "uses_table",
]


class _Picked(NamedTuple):
    """What a decision reports of one sequence: its controls, beliefs, reward and risk."""

    controls: Array
    beliefs: Belief
    reward: Array
    risk: Array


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


def _moves_first(us: Float[Array, "C N P 3"]) -> Bool[Array, " C"]:
    """Candidates whose first step drives somewhere (a zero first step is standing still)."""
    return jnp.sum(jnp.abs(us[:, 0, :, 0]) * us[:, 0, :, 2], axis=-1) > 0


def _first_step_bound(b: Belief, us, scenario: Scenario, config: PlannerConfig, substeps):
    """The collision bound of the first step of ``us`` alone (the step executed before
    the next decision), with ``substeps`` windows. Its windows start from ``b``; the
    step-end belief is not used, ``b`` stands in for it."""
    end = jax.tree.map(lambda a: a[None], b)
    return risk_lib.collision_bound_core(
        b, us[:1], config.dt, scenario, config.model, substeps, beliefs=end
    )


_CLOSER_LOOK = 4
"""The impatient move's executed step is bounded with this many times the windows per step:
a vehicle that stopped within half a window's length of an obstacle has every coarse
window touching it (a bound near 1 whatever the true probability, which the finer windows
find near 0), which is how a converged belief comes to wait for ever."""


def _score_chance(b: Belief, cs: cand.Candidates, scenario, config: PlannerConfig, table, settle):
    """Rule "chance"'s scores, the collision bound taken in order of progress.

    Every candidate's progress needs only its predicted end pose (the means, cheap); the
    covariances, reward and bound (most of a decision's cost) are computed for standing
    still and then the usable candidates in ascending progress, ``config.risk_chunk`` at a
    time (None: all at once), until the decision is settled: a feasible candidate is found
    and the next unbounded one is beyond its tie limit, or every usable one is bounded, or
    ``settle`` (at the goal, or the decision unused). The selection is then that of
    bounding everything, bit for bit (only ``num_feasible`` counts fewer); the bound stays
    +inf where it was not needed.

    Returns the candidates' usable mask, risk, progress and controls, a function from a
    candidate's index to its beliefs, reward and risk, and standing still's ``_Picked``.
    """
    paths = jax.tree.map(lambda a, z: jnp.concatenate([a, z[None]]), cs.path, _standstill(cs.path))
    us = jax.vmap(lambda s, ell: path_controls(s, ell, scenario, config))(
        paths.steer, paths.lengths
    )
    length = jnp.sum(jnp.abs(paths.lengths), axis=-1)
    ends = jax.vmap(lambda u: belief_lib.rollout_means(b, u, config.dt, config.model)[-1])(us)
    prog = jax.vmap(lambda ell, e: progress(ell, e, scenario, config, table))(length, ends)
    n = prog.shape[0]  # the candidates, then standing still
    usable = jnp.append(cs.valid & _moves_first(us[:-1]), False)
    k = n if config.risk_chunk is None else min(config.risk_chunk, n)

    def bound(u):
        return reward_and_risk(b, u, scenario, config)

    inf = jnp.asarray(jnp.inf, prog.dtype)
    # pass order: standing still first, then the unbounded usable ones by progress (an
    # unreachable end's +inf clipped so that they still come before everything bounded)
    urgency = -jnp.minimum(prog, jnp.finfo(prog.dtype).max)
    horizon = us.shape[1]
    beliefs = Belief(
        jnp.zeros((n, horizon, 3), prog.dtype), jnp.zeros((n, horizon, 3, 3), prog.dtype)
    )
    # (bounded, (beliefs, reward, risk))
    init = (jnp.zeros(n, bool), (beliefs, jnp.zeros(n, prog.dtype), jnp.full((n,), inf)))

    def settled(carry):
        bounded, (_, _, risk) = carry
        left = usable & ~bounded
        feasible = usable & (risk <= config.risk_budget)
        best = jnp.min(jnp.where(feasible, prog, inf))
        upcoming = jnp.min(jnp.where(left, prog, inf))
        return ~jnp.any(left) | (upcoming > rules.tie_limit(best)) | settle

    def one_pass(carry):
        bounded, done = carry
        order = jnp.where(usable & ~bounded, urgency, -inf)
        order = order.at[-1].set(jnp.where(bounded[-1], -inf, inf))
        rows = lax.top_k(order, k)[1]  # past the usable ones: repeats, same values
        new = jax.vmap(bound)(us[rows])
        done = jax.tree.map(lambda a, b_: a.at[rows].set(b_), done, new)
        return bounded.at[rows].set(True), done

    # at least one pass (standing still is always bounded)
    carry = lax.while_loop(lambda c: ~c[0][-1] | ~settled(c), one_pass, init)
    beliefs, reward, risk = carry[-1]

    def picked_at(index):  # beliefs, reward and risk of candidate ``index``
        return jax.tree.map(lambda a: a[index], beliefs), reward[index], risk[index]

    return (
        usable[:-1],
        risk[:-1],
        prog[:-1],
        us[:-1],
        picked_at,
        _Picked(us[-1], *picked_at(n - 1)),
    )


def plan_core(
    b: Belief,
    scenario: Scenario,
    config: PlannerConfig,
    table: ctg.CostToGo | None = None,
    used: bool | Bool[Array, ""] = True,
    waited: int | Int[Array, ""] = 0,
) -> Decision:
    """:func:`plan` without input validation or jit (for use inside other traced code).

    ``table`` is the cost-to-go when :func:`uses_table` (cast to the belief's dtype).
    ``used=False`` (traced) says that the decision will be discarded (a finished episode
    of a batch that still steps): rule "chance"'s search in progress order then stops
    after its first pass, so that it does not hold up the others under vmap.
    ``waited`` (traced): the decisions just before this one that stood still, in a row (the
    closed loop counts them); from ``config.wait_limit`` on, rule "chance" moves on its
    least risky candidate rather than stand still again when nothing is within the budget.
    """
    dtype = b.mean.dtype
    chance = config.rule == "chance"
    cs, reference = _candidates(b, scenario, config, table)
    at_goal = jnp.sum((b.mean[:2] - scenario.goal[:2]) ** 2) <= scenario.goal_eps
    if chance:
        impatient = jnp.asarray(waited) >= config.wait_limit
        usable, risk, prog, us, picked_at, still = _score_chance(
            b, cs, scenario, config, table, at_goal | ~jnp.asarray(used)
        )
        # impatient, the least risky move is taken only if the step it executes, bounded
        # closer, is within the budget (the vehicle can brake at the next decision)
        safest = rules.lexmin(usable, risk, prog)
        closer = _CLOSER_LOOK * config.risk_substeps
        step_risk = _first_step_bound(b, us[safest], scenario, config, closer)
        step_ok = step_risk <= config.risk_budget
        index, feasible, any_feasible, stop_fallback, wait = rules.select_chance(
            usable, risk, prog, still.risk, config, impatient & step_ok
        )
        picked = _Picked(us[index], *picked_at(index))
    else:
        # Standing still is the path of zero lengths, scored apart (appended to the
        # candidates, it made these rules' decision 2x slower).
        zero = _standstill(cs.path)
        s = score(b, cs.path, scenario, config, False, table)
        still = score_path(b, zero.steer, zero.lengths, scenario, config, False, table)
        still = _Picked(still.controls, still.beliefs, still.reward, still.risk)
        feasible = cs.valid & (s.reward >= 0)
        if config.rule == "sequential":
            index = rules.select_sequential(feasible, s, cs.offset)
        elif config.rule == "risk":
            weight = config.risk_weight / jnp.maximum(s.margin, jnp.finfo(dtype).tiny)
            index = rules.lexmin(feasible & cs.reaches_goal, s.length + weight, s.distance)
        else:
            index = rules.lexmin(feasible, s.distance, s.length)
        any_feasible = feasible[index]
        if config.rule == "risk":
            any_feasible = jnp.any(feasible & cs.reaches_goal)
        # the fallback's choice is traced (one program for both): its index is cheap
        to_best = is_option(config.fallback, "best", FALLBACKS)
        best = jnp.max(jnp.where(cs.valid, s.reward, -jnp.inf))
        fallback_index = rules.lexmin(cs.valid & (s.reward >= best), s.distance, s.length)
        index = jnp.where(any_feasible | ~to_best, index, fallback_index)
        stop_fallback = ~any_feasible & ~to_best
        wait = jnp.zeros((), bool)
        picked = jax.tree.map(lambda a: a[index], _Picked(s.controls, s.beliefs, s.reward, s.risk))
    chosen = jax.tree.map(lambda a: a[index], cs)
    # Stand still when already at the goal, or when the fallback is to stop; the reported
    # beliefs, reward and risk are then those of standing still.
    stop = at_goal | stop_fallback
    is_reference = (
        (chosen.family == 0) & (chosen.offset == 0) & (chosen.path.word == reference.word)
    )
    status = jnp.where(
        at_goal,
        Status.AT_GOAL,
        jnp.where(
            wait,
            Status.WAIT,
            jnp.where(
                ~any_feasible,
                Status.NO_FEASIBLE,
                jnp.where(is_reference, Status.REFERENCE, Status.MODIFIED),
            ),
        ),
    )
    if not chance:  # the reward rules score without risk: bound the two sequences needed
        pair = jax.tree.map(lambda a, z: jnp.stack([a, z]), picked, still)
        risks = jax.vmap(lambda us, bs: horizon_risk(b, us, bs, scenario, config))(
            pair.controls, pair.beliefs
        )
        picked, still = picked._replace(risk=risks[0]), still._replace(risk=risks[1])
    out = jax.tree.map(lambda a, b_: jnp.where(stop, a, b_), still, picked)
    zero_path = jax.tree.map(jnp.zeros_like, chosen.path)
    decision = Decision(
        controls=out.controls,
        path=jax.tree.map(lambda a, b_: jnp.where(stop, a, b_), zero_path, chosen.path),
        family=jnp.where(stop, -1, chosen.family),
        first_arc=jnp.where(stop, jnp.zeros((), dtype), chosen.first_arc),
        reward=out.reward,
        beliefs=out.beliefs,
        num_feasible=jnp.sum(feasible).astype(jnp.int32),
        status=status.astype(jnp.int32),
        reference=reference,
        reference_first_arc=jnp.abs(reference.lengths[0]) / scenario.v_max,
        risk=out.risk,
    )
    if config.refine is not None:
        decision = refine_lib.refine_decision(b, scenario, decision, config, table)
    return decision


_plan_jit = jax.jit(plan_core)  # config: a pytree, its static part selects the program
_evaluate_jit = jax.jit(evaluate_core, static_argnames="with_risk")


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
        belief_lib.check_belief(b.mean, b.cov)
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
    >>> c = PlannerConfig(rule="paper", num_durations=8)
    >>> cs, scores = evaluate(s.belief, s, c)
    >>> cs.valid.shape == scores.reward.shape == (num_candidates(c),)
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
    waited: int = 0,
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
        waited: decisions in a row just before this one that stood still (a loop of your
            own counts them, as :func:`jaxnav.simulate` does): from ``config.wait_limit``
            on, rule "chance" moves on its least risky candidate when nothing is within
            the budget, instead of waiting again.

    Returns:
        A :class:`Decision`; ``decision.controls[0]`` is the control to execute now.

    Raises:
        ValueError: a bad belief, scenario, config or table (naming the field), before
            tracing.

    >>> import jaxnav
    >>> s = jaxnav.scenarios.load("paper-fig4a")
    >>> d = plan(s.belief, s, PlannerConfig(rule="sequential", num_durations=8))  # Algorithm 1
    >>> Status(int(d.status)).label, d.controls.shape
    ('reference', (3, 7, 3))
    """
    if not is_int(waited) or waited < 0:
        raise ValueError(f"waited must be an int >= 0, got {waited!r}")
    return _plan_jit(*_boundary(b, scenario, config, table), waited=jnp.int32(waited))
