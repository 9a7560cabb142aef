"""Selection rules: which candidate a decision takes, given its scores.

The paper's rules pick by reward (eq. 13 of ``docs/method.md``): ``"paper"`` the feasible
candidate whose mean ends nearest the goal, ``"sequential"`` Algorithm 1's nearest feasible
durations on either side of the reference. Rule ``"chance"`` picks by progress among the
candidates within the risk budget. Pure functions of the score arrays, so that
:mod:`jaxnav.planner.decision` reads as "score, then select".
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from jaxnav.planner.config import PlannerConfig
from jaxnav.planner.scoring import Scores

__all__ = ["lexmin", "select_chance", "select_sequential", "tie_limit"]


def tie_limit(best: Float[Array, ""]) -> Float[Array, ""]:
    """The largest value that ties with ``best`` to rounding (+inf when ``best`` is)."""
    return best + 64 * jnp.finfo(best.dtype).eps * (1 + jnp.abs(best))


def lexmin(mask: Bool[Array, " C"], primary, secondary) -> Int[Array, ""]:
    """Index of the least ``primary`` among ``mask``, ties (to rounding) by ``secondary``."""
    inf = jnp.asarray(jnp.inf, primary.dtype)
    p = jnp.where(mask, primary, inf)
    return jnp.argmin(jnp.where(mask & (p <= tie_limit(jnp.min(p))), secondary, inf))


def select_sequential(feasible, s: Scores, offsets) -> Int[Array, ""]:
    """Algorithm 1 on one word's grid: nearest feasible duration on each side, then nearest."""
    big = jnp.iinfo(jnp.int32).max
    up = jnp.argmin(jnp.where(feasible & (offsets >= 0), offsets, big))
    down = jnp.argmax(jnp.where(feasible & (offsets < 0), offsets, -big))
    both = jnp.zeros_like(feasible).at[up].set(feasible[up]).at[down].set(feasible[down])
    return jnp.where(feasible[up] & (offsets[up] == 0), up, lexmin(both, s.distance, s.length))


def select_chance(usable, risk, progress, stop_risk, config: PlannerConfig, impatient=False):
    """Rule "chance" among the ``usable`` candidates (valid, first step moving), given their
    ``risk`` (+inf where not bounded) and ``progress``: (index, feasible mask, any feasible,
    stop instead of the index, wait).

    ``impatient`` (traced bool): the vehicle has stood still for ``config.wait_limit``
    decisions in a row; when nothing is feasible it then moves on the least risky usable
    candidate instead of standing still again (a converged belief does not make waiting
    pay)."""
    feasible = usable & (risk <= config.risk_budget)
    any_feasible = jnp.any(feasible)
    safest = lexmin(usable, risk, progress)
    index = jnp.where(any_feasible, lexmin(feasible, progress, risk), safest)
    prefer_still = ~impatient & (stop_risk <= risk[safest])
    stop = ~any_feasible & (prefer_still | ~jnp.any(usable))
    wait = ~any_feasible & ~impatient & (stop_risk <= config.risk_budget)
    return index, feasible, any_feasible, stop | wait, wait
