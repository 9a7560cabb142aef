r"""Optional gradient refinement of the selected candidate's segment durations (optax).

Keeps the selected path's steer and directions and optimises its segment durations:
projected optax steps on a smooth reward plus time and goal terms, damped Gauss-Newton
steps that close the goal after the horizon, and acceptance only when the exact reward
does not drop (otherwise the original, bit for bit). Settings: :class:`RefineConfig`.

The method, with its derivation: ``docs/refine.md``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax
from jax import lax
from jaxtyping import Array, Bool, Float

from jaxnav import reeds_shepp as rs
from jaxnav.belief import Belief
from jaxnav.planner import reward as reward_lib
from jaxnav.planner import scoring
from jaxnav.planner.config import PlannerConfig, RefineConfig
from jaxnav.planner.scoring import Decision
from jaxnav.scenarios import Scenario
from jaxnav.status import Status

__all__ = [
    "CLOSURE_STEPS",
    "INSIDE_WEIGHT",
    "RefineResult",
    "gears",
    "goal_tolerance",
    "loss",
    "refine_decision",
    "refine_path",
    "terminal_error",
]

CLOSURE_STEPS = 8
"""Gauss-Newton goal-closure steps after the optimiser (static)."""

INSIDE_WEIGHT = 1e-4
"""Closure weight of the segments that end inside the horizon (1 for those after it)."""

_DEFAULT_SETTINGS = RefineConfig()

_BACKTRACK = (1.0, 0.5, 0.25, 0.125)


class RefineResult(NamedTuple):
    """Outcome of :func:`refine_path`.

    Attributes:
        path: the returned path (the refined one if accepted, else the original, unchanged).
        durations: the returned path's segment durations (6,), seconds, ≥ 0.
        accepted: whether the refined path was kept.
        proposal: the refined path before the acceptance test (for diagnostics).
        losses: loss before each optimiser step (``RefineConfig.steps``,).
        loss_before: loss of the original path.
        loss_after: loss of the proposal.
        scores: :class:`jaxnav.planner.scoring.Scores` (no candidate axis) of the returned path.
        terminal_error: :func:`terminal_error` of the returned path.
    """

    path: rs.Path
    durations: Float[Array, " S"]
    accepted: Bool[Array, ""]
    proposal: rs.Path
    losses: Float[Array, " K"]
    loss_before: Float[Array, ""]
    loss_after: Float[Array, ""]
    scores: scoring.Scores
    terminal_error: Float[Array, ""]


def _wrap(a):
    """Angle wrapped to (-π, π]."""
    return jnp.arctan2(jnp.sin(a), jnp.cos(a))


def _residual(start, goal, steer, lengths, turning_radius):
    end = rs.integrate(start, (steer, lengths), turning_radius)
    return jnp.stack([end[0] - goal[0], end[1] - goal[1], _wrap(end[2] - goal[2])])


def terminal_error(
    start: Float[Array, 3], path: rs.Path, goal: Float[Array, 3], turning_radius
) -> Float[Array, ""]:
    r"""Squared distance of the path's end pose from the goal pose.

    .. math::

        e = (x_{end} - x_g)^2 + (y_{end} - y_g)^2 + \mathrm{wrap}(\theta_{end} - \theta_g)^2,

    world units² plus rad², with :math:`(x, y, \theta)_{end}` =
    :func:`jaxnav.reeds_shepp.integrate` ``(start, path, turning_radius)``.

    >>> import jax.numpy as jnp
    >>> p = rs.Path(jnp.array([0]), jnp.array([2.0]), jnp.array(0))
    >>> float(terminal_error(jnp.zeros(3), p, jnp.array([3.0, 0.0, 0.0]), 1.0))
    1.0
    """
    r = _residual(start, goal, path.steer, path.lengths, turning_radius)
    return jnp.sum(r * r)


def goal_tolerance(start, goal, path_length, dtype) -> Float[Array, ""]:
    r"""Terminal error below which a path counts as reaching the goal.

    :math:`e_{tol} = \big(c\,(1 + \max(\lVert p_{start}\rVert_\infty,
    \lVert p_{goal}\rVert_\infty) + L)\big)^2` with :math:`c = \max(10^{-6},
    256\,\epsilon_{dtype})` and :math:`L` the path length: a position error of about
    :math:`10^{-6}` of the problem's scale in float64 (``3e-5`` in float32), well above the
    rounding of :func:`jaxnav.reeds_shepp.integrate` at those coordinates.

    >>> import jax.numpy as jnp
    >>> tol = goal_tolerance(jnp.zeros(3), jnp.array([3.0, 0.0, 0.0]), 4.0, jnp.float32)
    >>> float(tol)  # (256 eps · (1 + 3 + 4))², a position error of 2.4e-4
    5.96e-08
    """
    c = max(1e-6, 256 * float(jnp.finfo(dtype).eps))
    scale = 1.0 + jnp.maximum(jnp.max(jnp.abs(start[:2])), jnp.max(jnp.abs(goal[:2]))) + path_length
    return jnp.asarray((c * scale) ** 2, dtype)


def gears(path: rs.Path) -> Float[Array, " S"]:
    """Direction of travel (+1 forward, -1 reverse) of every segment of ``path``.

    The sign of each length; a zero-length segment continues in the direction of the
    nearest non-zero segment before it (after it, for leading ones; forward if there is
    none), so that lengthening it adds no cusp.

    >>> import jax.numpy as jnp
    >>> p = rs.Path(jnp.array([1, 1, 0, 0]), jnp.array([0.0, -1.0, 2.0, 0.0]), jnp.array(0))
    >>> gears(p).tolist()
    [-1.0, -1.0, 1.0, 1.0]
    """
    sign = jnp.sign(path.lengths)
    n = sign.shape[-1]
    fwd = [sign[..., 0]]
    for i in range(1, n):
        fwd.append(jnp.where(sign[..., i] != 0, sign[..., i], fwd[-1]))
    back = [fwd[-1]]
    for i in range(n - 2, -1, -1):
        back.append(jnp.where(fwd[i] != 0, fwd[i], back[-1]))
    g = jnp.stack(back[::-1], axis=-1)
    return jnp.where(g != 0, g, 1).astype(path.lengths.dtype)


def _settings(config: PlannerConfig) -> RefineConfig:
    """The refinement settings of ``config`` (the defaults when it names none)."""
    return config.refine if config.refine is not None else _DEFAULT_SETTINGS


def _lengths(path: rs.Path, durations, v_max):
    return gears(path) * v_max * durations


def loss(
    durations: Float[Array, " S"],
    b: Belief,
    scenario: Scenario,
    path: rs.Path,
    config: PlannerConfig,
) -> Float[Array, ""]:
    r"""Refinement loss :math:`L(d)` of ``docs/refine.md``, for ONE path.

    Args:
        durations: segment durations :math:`d` (S,), seconds.
        b: current belief (the path starts at ``b.mean``).
        scenario: the world.
        path: gives the steer and the direction of each segment (:func:`gears`); its
            lengths are replaced by ``gears · v_max · durations``.
        config: planner settings: the prediction settings and ``refine``'s temperature
            and weights (:class:`RefineConfig`; ``None``: the defaults).

    Returns:
        Scalar loss, dtype of ``b.mean``.

    >>> import jax.numpy as jnp, jaxnav
    >>> s = jaxnav.scenarios.make_scenario([0, 0, 0], [4, 1, 0], start_std=[0.1] * 3,
    ...     actuator_std=[0.1] * 2, sensor_std=[0.1] * 3, obstacles=[[2.01, 0.22]])
    >>> p = rs.shortest(s.start, s.goal, s.turning_radius)  # L+S+R+, reaches the goal
    >>> p = rs.Path(jnp.pad(p.steer, (0, 1)), jnp.pad(p.lengths, (0, 1)), p.word)  # 6 segments
    >>> c = PlannerConfig(rule="paper")
    >>> round(float(loss(jnp.abs(p.lengths) / s.v_max, s.belief, s, p, c)), 3)
    0.123
    """
    lengths = _lengths(path, durations, scenario.v_max)
    _, bs = scoring.predict(b, path.steer, lengths, scenario, config)
    err = terminal_error(
        b.mean, rs.Path(path.steer, lengths, path.word), scenario.goal, scenario.turning_radius
    )
    return _loss_of(bs, durations, err, scenario, config)


def _loss_of(bs: Belief, durations, err, scenario, config):
    """:func:`loss` from the predicted beliefs and the terminal error."""
    params = scoring.reward_params(scenario, config.k_sigma)
    settings = _settings(config)
    smooth = reward_lib.smooth_reward(bs.mean, bs.cov, params, settings.temperature, config.ellipse)
    time = jnp.sum(durations)
    return -smooth + settings.time_weight * time + settings.goal_weight * err


def _all_finite(tree) -> Bool[Array, ""]:
    leaves = [x for x in jax.tree.leaves(tree) if jnp.issubdtype(x.dtype, jnp.inexact)]
    flags = [jnp.all(jnp.isfinite(x)) for x in leaves]
    return jnp.all(jnp.stack(flags)) if flags else jnp.asarray(True)


def _value_and_grad(d, b, scenario, path, config):
    """:func:`loss` and its gradient in ``d``, by forward mode (one tangent per segment).

    With 6 parameters this costs what reverse mode costs at run time and half its compile
    time (no transposed rollout scan).
    """
    basis = jnp.eye(d.shape[0], dtype=d.dtype)
    values, grads = jax.vmap(
        lambda t: jax.jvp(lambda x: loss(x, b, scenario, path, config), (d,), (t,))
    )(basis)
    return values[0], grads


def _optimise(d0, b, scenario, path, config):
    """Projected optax steps in a scan; returns durations, loss history, all-finite flag."""
    settings = _settings(config)
    opt = getattr(optax, settings.optimizer)(settings.learning_rate)

    def body(carry, _):
        d, state, ok = carry
        value, grad = _value_and_grad(d, b, scenario, path, config)
        finite = jnp.isfinite(value) & jnp.all(jnp.isfinite(grad))
        grad = jnp.where(finite, grad, 0)
        updates, new_state = opt.update(grad, state, d)
        new_d = jnp.maximum(optax.apply_updates(d, updates), 0)
        finite = finite & jnp.all(jnp.isfinite(new_d))
        d = jnp.where(finite, new_d, d)
        state = jax.tree.map(lambda n, o: jnp.where(finite, n, o), new_state, state)
        return (d, state, ok & finite), value

    (d, _, ok), losses = lax.scan(body, (d0, opt.init(d0), jnp.asarray(True)), None, settings.steps)
    return d, losses, ok


def _close_goal(d0, b, scenario, path, config, target):
    """Damped, weighted Gauss-Newton steps on the terminal residual (``docs/refine.md``, step 2).

    Steps are taken only while the terminal error exceeds ``target``.
    """
    dtype = d0.dtype
    horizon_time = config.horizon * config.dt
    eps = jnp.finfo(dtype).eps

    def res(d):
        lengths = _lengths(path, d, scenario.v_max)
        return _residual(b.mean, scenario.goal, path.steer, lengths, scenario.turning_radius)

    def err(d):
        r = res(d)
        return jnp.sum(r * r)

    def body(d, _):
        r = res(d)
        jac = jax.jacfwd(res)(d)  # (3, S)
        after = jnp.cumsum(d) > horizon_time
        w = jnp.where(after, 1.0, INSIDE_WEIGHT).astype(dtype)

        def solve(w):
            a = (jac * w[None, :]) @ jac.T
            lam = 16 * eps * (1 + jnp.trace(a))
            return -w * (jac.T @ jnp.linalg.solve(a + lam * jnp.eye(3, dtype=dtype), r))

        delta = solve(w)
        for _ in range(2):  # active set: a segment at 0 that the step would shorten is held
            w = jnp.where((d <= 0) & (delta < 0), 0.0, w).astype(dtype)
            delta = solve(w)
        trials = jnp.stack([jnp.maximum(d + a_ * delta, 0) for a_ in _BACKTRACK])
        errs = jax.vmap(err)(trials)
        e = jnp.sum(r * r)
        better = jnp.isfinite(errs) & (errs < e) & _all_finite(trials)
        first = jnp.argmax(better)
        return jnp.where(better[first] & (e > target), trials[first], d), None

    d, _ = lax.scan(body, d0, None, CLOSURE_STEPS)
    return d


def _refine(b, scenario, path, config, base: scoring.Scores, table=None):
    """Refinement with the original path's scores ``base`` given (see :func:`refine_path`)."""
    dtype = b.mean.dtype
    v_max = scenario.v_max
    d0 = jnp.abs(path.lengths) / v_max
    r = scenario.turning_radius
    err0 = terminal_error(b.mean, path, scenario.goal, r)
    tol = goal_tolerance(b.mean, scenario.goal, jnp.sum(jnp.abs(path.lengths)), dtype)
    d, losses, ok = _optimise(d0, b, scenario, path, config)
    # Close to well inside the tolerance when the original reaches the goal; otherwise only
    # back to the original's error (closing further is not asked for and costs reward).
    d = _close_goal(d, b, scenario, path, config, jnp.where(err0 <= tol, tol / 100, err0))
    proposal = rs.Path(path.steer, _lengths(path, d, v_max), path.word)
    new = scoring.score_path(b, proposal.steer, proposal.lengths, scenario, config, table=table)
    err1 = terminal_error(b.mean, proposal, scenario.goal, r)
    loss0 = _loss_of(base.beliefs, d0, err0, scenario, config)
    loss1 = _loss_of(new.beliefs, d, err1, scenario, config)
    accepted = (
        ok
        & jnp.any(d != d0)
        & _all_finite((proposal.lengths, new, err1, loss1))
        & (new.reward >= base.reward)
        & (err1 <= jnp.maximum(err0, tol))
        & (loss1 < loss0)
    )
    if config.rule == "chance":  # and it may not spend more risk than the budget allows
        accepted = accepted & (new.risk <= jnp.maximum(base.risk, config.risk_budget))

    def pick(a, o):
        return jnp.where(accepted, a, o)

    return RefineResult(
        path=jax.tree.map(pick, proposal, path),
        durations=pick(d, d0),
        accepted=accepted,
        proposal=proposal,
        losses=losses,
        loss_before=loss0,
        loss_after=loss1,
        scores=jax.tree.map(pick, new, base),
        terminal_error=pick(err1, err0),
    )


def refine_path(
    b: Belief, scenario: Scenario, path: rs.Path, config: PlannerConfig, table=None
) -> RefineResult:
    """Refine the segment durations of ONE path (``docs/refine.md``: loss, steps, acceptance).

    Jit-safe and vmap-safe; keeps the dtype of ``b.mean`` (cast the
    scenario to it, as :func:`jaxnav.plan` does). Never NaN: a run meeting a non-finite
    value returns the original path.

    Args:
        b: current belief; the path starts at ``b.mean``.
        scenario: the world.
        path: the path to refine (``steer``, signed ``lengths`` (S,), ``word``).
        config: planner settings: its prediction settings, and its ``refine``
            (:class:`RefineConfig`; ``None``: the defaults).
        table: the cost-to-go (:func:`jaxnav.planner.uses_table`), if the config uses one.

    Returns:
        A :class:`RefineResult`.

    >>> import jax, jax.numpy as jnp, jaxnav
    >>> s = jaxnav.scenarios.make_scenario([0, 0, 0], [4, 1, 0], start_std=[0.1] * 3,
    ...     actuator_std=[0.1] * 2, sensor_std=[0.1] * 3, obstacles=[[2.01, 0.22]])
    >>> p = rs.shortest(s.start, s.goal, s.turning_radius)  # grazes the obstacle at step 2
    >>> p = rs.Path(jnp.pad(p.steer, (0, 1)), jnp.pad(p.lengths, (0, 1)), p.word)
    >>> c = PlannerConfig(rule="paper")
    >>> before = jax.jit(scoring.score_path)(s.belief, p.steer, p.lengths, s, c)
    >>> out = jax.jit(refine_path)(s.belief, s, p, c)
    >>> bool(out.accepted), round(float(before.margin), 2), round(float(out.scores.margin), 1)
    (True, 1.06, 2.4)
    >>> bool(out.scores.reward >= before.reward), bool(out.terminal_error < 1e-6)
    (True, True)
    """
    base = scoring.score_path(b, path.steer, path.lengths, scenario, config, table=table)
    return _refine(b, scenario, path, config, base, table)


def refine_decision(
    b: Belief,
    scenario: Scenario,
    decision: Decision,
    config: PlannerConfig,
    table=None,
) -> Decision:
    """The decision with its path refined by :func:`refine_path`, when that is accepted.

    The returned decision is self-consistent: ``controls``, ``path``, ``beliefs``, ``reward``
    and ``first_arc`` (the first segment's duration) are those of the returned path, and
    ``status`` becomes ``MODIFIED`` when a refined path is kept. Decisions with status
    ``NO_FEASIBLE``, ``AT_GOAL`` or ``WAIT`` are returned unchanged, as is any decision whose
    refinement is rejected (bit for bit). ``num_feasible``, ``family`` and the reference are
    never changed.

    Args:
        b: the belief the decision was made from.
        scenario: the world (dtype of ``b.mean``).
        decision: the output of :func:`jaxnav.planner.plan_core` for ``b``.
        config: planner settings.
        table: the cost-to-go of the decision (:func:`jaxnav.planner.plan_core`), if any.

    Returns:
        A :class:`jaxnav.Decision`.

    >>> import jax, jaxnav
    >>> s = jaxnav.scenarios.load("paper-fig4a")
    >>> d = jaxnav.plan(s.belief, s, PlannerConfig(num_durations=32))
    >>> c = PlannerConfig(num_durations=32, refine=RefineConfig())
    >>> table = jaxnav.planner.resolve_table(s, c, None, s.start.dtype)
    >>> r = jax.jit(refine_decision)(s.belief, s, d, c, table)
    >>> bool(r.reward >= d.reward), Status(int(r.status)).label
    (True, 'modified')
    """
    base = scoring.Scores(
        controls=decision.controls,
        beliefs=decision.beliefs,
        reward=decision.reward,
        distance=jnp.linalg.norm(decision.beliefs.mean[-1, :2] - scenario.goal[:2]),
        length=jnp.sum(jnp.abs(decision.path.lengths)),
        margin=reward_lib.obstacle_margin(
            decision.beliefs.mean,
            decision.beliefs.cov,
            scoring.reward_params(scenario, config.k_sigma),
            config.ellipse,
        ),
        risk=decision.risk,
        progress=scoring.progress(
            jnp.sum(jnp.abs(decision.path.lengths)),
            decision.beliefs.mean[-1],
            scenario,
            config,
            table,
        ),
    )
    out = _refine(b, scenario, decision.path, config, base, table)
    use = (
        out.accepted
        & (decision.status != Status.NO_FEASIBLE)
        & (decision.status != Status.AT_GOAL)
        & (decision.status != Status.WAIT)
    )

    def pick(a, o):
        return jnp.where(use, a, o)

    return decision._replace(
        controls=pick(out.scores.controls, decision.controls),
        path=jax.tree.map(pick, out.path, decision.path),
        first_arc=pick(out.durations[0], decision.first_arc),
        reward=pick(out.scores.reward, decision.reward),
        beliefs=jax.tree.map(pick, out.scores.beliefs, decision.beliefs),
        status=pick(jnp.asarray(Status.MODIFIED, decision.status.dtype), decision.status),
        risk=pick(out.scores.risk, decision.risk),
    )
