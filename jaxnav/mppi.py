r"""MPPI: a sampling baseline controller (Nav2's MPPI algorithm) for jaxnav's closed loop.

One decision, from the belief mean: ``rollouts`` control sequences of ``horizon_time``
seconds in periods of ``dt / pieces_per_step`` are sampled as Gaussian perturbations of the
nominal sequence and clipped to the vehicle (``|v| ≤ v_max``, ``|ω| ≤ |v| / r``: Nav2's
Ackermann constraint, ``r`` the turning radius, so ``|ω| ≤ ω_max``); each is rolled out
noise-free (exact arcs) and costed; the new nominal is the average of the samples weighted
by ``exp(−(J − min J) / λ)``; the next decision starts from it shifted by one step. The cost
``J`` (seconds) of a rollout is the time to the goal, ``t_goal`` if a step end lies in the
goal area (the closed loop checks there; nothing counts after it), else ``horizon_time +
V(end)`` with ``V`` the cost-to-go table (:func:`jaxnav.costtogo.lookup`); plus
``collision_cost`` if the vehicle disk leaves free space (the table's clearance, bilinear,
and the movers where their estimated mean will be, at every control period's end),
``margin_weight ∫ (1 − clearance / safety_margin)⁺ dt``, and
``smooth_weight Σ (Δv / v_max)² + (Δω / ω_max)²``. :func:`decide` reports a
:class:`jaxnav.planner.Decision` (the EKF prediction, reward and collision bound of the
first ``horizon`` steps), so :func:`jaxnav.simulate` runs it under its own semantics.

Tuned once, on the paper's scenarios only (16 seeds ``jax.random.key(0 .. 15)``, 60 steps,
256 rollouts, one iteration), ranked by goals, then collisions; goals / collisions of 16::

    setting (changes to the setting named)            fig4a σ 0.1  fig4b σ 0.2  fig5 σ 0.1
    A: λ 0.3, stds (0.3, 0.5), smooth 0.1,
       margin 0.3 at weight 5                                14/0          2/2         16/0
    B: A, smooth 0.01, λ 0.1                                 16/0         12/4         16/0
    B, stds (0.8, 1.5)                                       15/1         13/3         15/1
    B, margin 0.4 at weight 20                               15/1         13/3         15/1
    C: B, stds (0.5, 1.0)                                    16/0         11/5         16/0
    C, λ 0.03                                                16/0         11/5         16/0
    C, collision cost 1000                                   16/0         11/5         16/0
    C, margin weight 20                                      16/0         12/4         16/0
    C, margin 0.5                                            15/1         14/2         15/1
    C, margin 0.5 at weight 20                                6/0         16/0         16/0
    C, margin 0.4 at weight 20 (picked: the defaults)        16/0         16/0         16/0

A's smoothness cost held the samples near the nominal (the rollout of least cost stood still).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, PRNGKeyArray

from jaxnav import belief as belief_lib
from jaxnav import costtogo as ctg
from jaxnav import dynamics
from jaxnav import reeds_shepp as rs
from jaxnav._checks import check_choice, check_int, check_number, register_config
from jaxnav.belief import Belief
from jaxnav.planner import candidates as cand
from jaxnav.planner import reward as reward_lib
from jaxnav.planner import risk as risk_lib
from jaxnav.planner import scoring
from jaxnav.planner.config import PlannerConfig
from jaxnav.planner.scoring import Decision
from jaxnav.scenarios import Scenario
from jaxnav.status import Status

__all__ = ["NUM_PIECES", "MPPIConfig", "decide", "initial_nominal", "resolve_table"]

NUM_PIECES = cand.NUM_SEGMENTS + 1
"""Pieces per step of a :class:`~jaxnav.planner.Decision` (7); a step's controls fill the
first ``pieces_per_step`` of them, the rest are empty (fraction 0)."""

_POSITIVE = (
    "dt",
    "k_sigma",
    "horizon_time",
    "v_std",
    "omega_std",
    "temperature",
    "collision_cost",
    "safety_margin",
)
_NONNEGATIVE = ("margin_weight", "smooth_weight")
_LATTICE = ctg.Lattice()
_SHARED = ("horizon", "dt", "model", "ellipse", "k_sigma", "risk_substeps", "lattice")


@dataclasses.dataclass(frozen=True)
class MPPIConfig:
    """MPPI settings (a pytree: its numbers are traced, one compilation per static part).

    The first seven fields are shared with :class:`jaxnav.PlannerConfig` (the same names
    and defaults): the closed loop reads them, and the reported decision.

    Attributes:
        horizon: N, steps of the reported decision (its beliefs, reward and risk).
        dt: seconds per step (the closed loop's period).
        model: motion model of the EKF prediction (``"arc"`` or ``"euler"``); the rollouts
            are exact arcs.
        ellipse: reward ellipse of the reported reward, ``"diag"`` or ``"full"``.
        k_sigma: its boundary in standard deviations.
        risk_substeps: windows per step of the reported collision bound.
        lattice: resolution and costs of the cost-to-go table.
        rollouts: sampled control sequences per iteration (the nominal itself is one).
        horizon_time: length of the sampled sequences, seconds (rounded to whole periods).
        pieces_per_step: control periods per step, 1 .. 7 (period ``dt / pieces_per_step``).
        iterations: sample-and-average passes per decision.
        v_std: standard deviation of the speed perturbation, relative to ``v_max``.
        omega_std: standard deviation of the turn-rate perturbation, relative to
            ``omega_max``.
        temperature: λ of the weights ``exp(−(J − min J) / λ)``, seconds.
        collision_cost: added to a rollout that leaves free space, seconds.
        safety_margin: width of the costly band round obstacles, world units.
        margin_weight: cost rate at an obstacle's edge (0 at ``safety_margin``), per second.
        smooth_weight: weight of the squared control changes between periods.
    """

    horizon: int = 3
    dt: float = 1.0
    model: str = "arc"
    ellipse: str = "diag"
    k_sigma: float = 1.0
    risk_substeps: int = risk_lib.SUBSTEPS
    lattice: ctg.Lattice = _LATTICE
    rollouts: int = 256
    horizon_time: float = 8.0
    pieces_per_step: int = 7
    iterations: int = 1
    v_std: float = 0.5
    omega_std: float = 1.0
    temperature: float = 0.1
    collision_cost: float = 100.0
    safety_margin: float = 0.4
    margin_weight: float = 20.0
    smooth_weight: float = 0.01

    def __post_init__(self):
        for name in ("horizon", "risk_substeps", "rollouts", "pieces_per_step", "iterations"):
            object.__setattr__(self, name, check_int("MPPIConfig", name, getattr(self, name)))
        if self.pieces_per_step > NUM_PIECES:
            raise ValueError(
                f"MPPIConfig.pieces_per_step must be at most {NUM_PIECES} (the pieces of a "
                f"decision's step), got {self.pieces_per_step}"
            )
        for name in _POSITIVE + _NONNEGATIVE:
            value = check_number("MPPIConfig", name, getattr(self, name), name in _POSITIVE)
            object.__setattr__(self, name, value)
        check_choice("MPPIConfig", "model", self.model, dynamics.MODELS)
        check_choice("MPPIConfig", "ellipse", self.ellipse, reward_lib.ELLIPSE_VARIANTS)
        if not isinstance(self.lattice, ctg.Lattice):
            raise ValueError(f"MPPIConfig.lattice must be a costtogo.Lattice, got {self.lattice!r}")
        if self.num_controls < self.horizon * self.pieces_per_step:
            raise ValueError(
                f"MPPIConfig.horizon_time must cover the horizon ({self.horizon} steps of "
                f"{self.dt} s), got {self.horizon_time}"
            )

    @property
    def planner_view(self) -> PlannerConfig:
        """The :class:`~jaxnav.PlannerConfig` of the shared fields (the rest default): the
        decisions' collision bound is reported as that planner's."""
        return PlannerConfig(**{name: getattr(self, name) for name in _SHARED})

    @property
    def num_controls(self) -> int:
        """K, control periods in a sampled sequence (``horizon_time`` in periods)."""
        return round(self.horizon_time * self.pieces_per_step / self.dt)


# Static: the sizes, models, lattice, and dt and horizon_time (they set the sequence length).
_TRACED = ("k_sigma", "v_std", "omega_std", "temperature", "collision_cost", "safety_margin")
register_config(MPPIConfig, (*_TRACED, "margin_weight", "smooth_weight"))


def initial_nominal(config: MPPIConfig, dtype=None) -> Float[Array, "K 2"]:
    """The nominal sequence of an episode's first decision: standing still, (K, 2).

    >>> initial_nominal(MPPIConfig()).shape
    (56, 2)
    """
    return jnp.zeros((config.num_controls, 2), dtype)


def resolve_table(scenario: Scenario, config: MPPIConfig, table, dtype) -> ctg.CostToGo:
    """The cost-to-go of ``scenario`` (built and memoised when None), checked, in ``dtype``.

    A table built for another world or lattice is refused (ValueError).
    """
    if table is None:
        table = ctg.table_for(scenario, config.lattice)
    else:
        ctg.check_table(table, scenario, config.lattice)
    return table.astype(dtype)


def _constrain(us: Float[Array, "K 2"], scenario: Scenario) -> Float[Array, "K 2"]:
    """Clip ``(v, ω)`` to ``|v| ≤ v_max`` and ``|ω| ≤ |v| ω_max / v_max`` (Ackermann)."""
    v = jnp.clip(us[:, 0], -scenario.v_max, scenario.v_max)
    w_max = jnp.abs(v) * (scenario.omega_max / scenario.v_max)
    return jnp.stack([v, jnp.clip(us[:, 1], -w_max, w_max)], axis=-1)


def _poses(x0: Float[Array, 3], us: Float[Array, "K 2"], period) -> Float[Array, "K 3"]:
    """Poses after each period of ``us`` from ``x0``: exact arcs, headings not wrapped."""
    v, w = us[:, 0], us[:, 1]
    turn = w * period
    after = x0[2] + jnp.cumsum(turn)
    before = jnp.concatenate([x0[2:3], after[:-1]])
    chord = v * period * jnp.sinc(turn / (2 * math.pi))  # jnp.sinc(x) = sin(πx) / (πx)
    alpha = before + turn / 2
    x = x0[0] + jnp.cumsum(chord * jnp.cos(alpha))
    y = x0[1] + jnp.cumsum(chord * jnp.sin(alpha))
    return jnp.stack([x, y, after], axis=-1)


def _clearance(table: ctg.CostToGo, xy: Float[Array, "K 2"]) -> Float[Array, " K"]:
    """The table's vehicle-disk clearance at positions ``xy``, bilinear (clamped to the map).

    The clearance grid starts at the lattice's origin and ends at its last point, so its
    spacing is ``cell (X - 1) / (FX - 1)`` (finer than the lattice where FX > X).
    """
    nx, ny = table.clearance.shape
    spacing = table.cell * (table.values.shape[1] - 1) / (nx - 1)
    u = jnp.clip((xy[:, 0] - table.origin[0]) / spacing, 0, nx - 1)
    w = jnp.clip((xy[:, 1] - table.origin[1]) / spacing, 0, ny - 1)
    i = jnp.clip(jnp.floor(u).astype(jnp.int32), 0, nx - 2)
    j = jnp.clip(jnp.floor(w).astype(jnp.int32), 0, ny - 2)
    fu, fw = u - i, w - j
    c = table.clearance
    return (1 - fu) * ((1 - fw) * c[i, j] + fw * c[i, j + 1]) + fu * (
        (1 - fw) * c[i + 1, j] + fw * c[i + 1, j + 1]
    )


def _mover_clearance(poses: Float[Array, "K 3"], period, scenario: Scenario) -> Float[Array, " K"]:
    """The vehicle disk's clearance to the movers at each period's end, the movers where
    the estimate's mean puts them then (constant velocity); ``finfo.max`` without movers."""
    dtype = poses.dtype
    if scenario.movers.shape[0] == 0:
        return jnp.full(poses.shape[:1], jnp.finfo(dtype).max, dtype)
    t = period * jnp.arange(1, poses.shape[0] + 1, dtype=dtype)
    movers = scenario.movers.astype(dtype)
    at = movers[None, :, :2] + t[:, None, None] * movers[None, :, 2:]
    gap = jnp.linalg.norm(poses[:, None, :2] - at, axis=-1) - scenario.mover_radii[None, :]
    return jnp.min(gap, axis=1) - scenario.vehicle_radius


def _cost(
    us: Float[Array, "K 2"],
    x0: Float[Array, 3],
    scenario: Scenario,
    config: MPPIConfig,
    table: ctg.CostToGo,
) -> tuple[Float[Array, ""], Bool[Array, ""]]:
    """Cost (seconds) of ONE control sequence from ``x0``, and whether it collides."""
    dtype = x0.dtype
    per, k = config.pieces_per_step, config.num_controls
    period = config.dt / per
    poses = _poses(x0, us, period)
    ends = poses[per - 1 :: per]  # (S, 3): the ends of whole steps
    in_goal = jnp.sum((ends[:, :2] - scenario.goal[None, :2]) ** 2, axis=-1) <= scenario.goal_eps
    done = jnp.any(in_goal)
    steps = jnp.argmax(in_goal) + 1  # steps to the first end in the goal area
    active = jnp.arange(k) < jnp.where(done, steps * per, k)  # periods that count
    clearance = jnp.minimum(
        _clearance(table, poses[:, :2]), _mover_clearance(poses, period, scenario)
    )
    collided = jnp.any(active & (clearance < 0))
    # times the reciprocal: the bits XLA gave when the margin was a folded constant
    band = jnp.clip(1 - clearance * (1 / config.safety_margin), 0, 1)
    proximity = period * jnp.sum(jnp.where(active, band, 0))
    rest = ctg.lookup(table, poses[-1])
    rest = jnp.where(jnp.isfinite(rest), rest, config.collision_cost)
    to_goal = jnp.where(done, steps.astype(dtype) * config.dt, k * period + rest)
    scale = jnp.stack([scenario.v_max, scenario.omega_max])
    change = jnp.sum((jnp.diff(us, axis=0) / scale[None, :]) ** 2, axis=-1)
    smooth = jnp.sum(jnp.where(active[1:], change, 0))
    cost = (
        to_goal
        + config.collision_cost * collided.astype(dtype)
        + config.margin_weight * proximity
        + config.smooth_weight * smooth
    )
    return cost, collided


def _iterate(nominal, key, x0, scenario: Scenario, config: MPPIConfig, table):
    """One MPPI pass: sample round ``nominal``, roll out, cost, average by the weights."""
    dtype = x0.dtype
    std = jnp.stack([config.v_std * scenario.v_max, config.omega_std * scenario.omega_max])
    noise = jax.random.normal(key, (config.rollouts, config.num_controls, 2), dtype)
    noise = (noise * std[None, None, :]).at[0].set(0)  # rollout 0: the nominal itself
    us = jax.vmap(lambda e: _constrain(nominal + e, scenario))(noise)
    cost, collided = jax.vmap(lambda u: _cost(u, x0, scenario, config, table))(us)
    weights = jax.nn.softmax(-(cost - jnp.min(cost)) / config.temperature)
    new = _constrain(jnp.einsum("r,rkc->kc", weights, us), scenario)
    return new, jnp.sum(~collided).astype(jnp.int32)


def _step_pieces(us: Float[Array, "K 2"], config: MPPIConfig) -> Float[Array, "N P 3"]:
    """The first ``horizon`` steps of ``us`` in the (N, 7, 3) piece layout of a Decision."""
    n, per = config.horizon, config.pieces_per_step
    head = us[: n * per].reshape(n, per, 2)
    frac = jnp.full((n, per, 1), 1 / per, us.dtype)
    pieces = jnp.concatenate([head, frac], axis=-1)
    return jnp.pad(pieces, ((0, 0), (0, NUM_PIECES - per), (0, 0)))


def decide(
    key: PRNGKeyArray,
    b: Belief,
    nominal: Float[Array, "K 2"],
    scenario: Scenario,
    config: MPPIConfig,
    table: ctg.CostToGo,
) -> tuple[Decision, Float[Array, "K 2"]]:
    """One MPPI decision from ONE belief (pure; jit- and vmap-safe, ``config`` static).

    Args:
        key: PRNG key of the perturbations.
        b: the current belief; the rollouts start at its mean.
        nominal: (K, 2) warm start (:func:`initial_nominal` first, then the previous
            decision's second output), ``K = config.num_controls``.
        scenario: the world.
        config: MPPI settings.
        table: the world's cost-to-go (:func:`resolve_table`), in the belief's dtype.

    Returns:
        ``(decision, next_nominal)``: a :class:`jaxnav.planner.Decision` whose ``controls``
        (N, 7, 3) are the improved nominal's first N steps (standing still, status
        ``AT_GOAL``, when the mean is in the goal area; else status ``MODIFIED``), with
        their EKF prediction, reward (13) and collision bound; ``num_feasible`` counts the
        last iteration's rollouts that stay in free space. ``next_nominal`` is the
        improved nominal shifted by one step (its last control repeated): the warm start
        after executing ``controls[0]``.

    >>> import jax, jaxnav
    >>> s = jaxnav.scenarios.load("paper-fig5")
    >>> cfg = MPPIConfig(rollouts=16, horizon_time=3.0)
    >>> run = jax.jit(decide, static_argnames="config")
    >>> d, nxt = run(jax.random.key(0), s.belief, initial_nominal(cfg), s, config=cfg,
    ...              table=resolve_table(s, cfg, None, s.start.dtype))
    >>> d.controls.shape, nxt.shape, jaxnav.status.Status(int(d.status)).label
    ((3, 7, 3), (21, 2), 'modified')
    """
    dtype = b.mean.dtype
    x0 = b.mean
    keys = jax.random.split(key, config.iterations)

    best, feasible = jax.lax.scan(
        lambda us, k: _iterate(us, k, x0, scenario, config, table),
        jnp.asarray(nominal, dtype),
        keys,
    )
    per = config.pieces_per_step
    next_nominal = jnp.concatenate([best[per:], jnp.repeat(best[-1:], per, axis=0)])
    at_goal = jnp.sum((x0[:2] - scenario.goal[:2]) ** 2) <= scenario.goal_eps
    stop = jnp.zeros((config.horizon, NUM_PIECES, 3), dtype).at[:, -1, 2].set(1)
    us = jnp.where(at_goal, stop, _step_pieces(best, config))
    bs = belief_lib.rollout(b, us, config.dt, scenario.Q, config.model, scenario.noise_model)
    params = scoring.reward_params(scenario, config.k_sigma)

    def zero_path(segments):
        return rs.Path(
            jnp.zeros(segments, jnp.int32), jnp.zeros(segments, dtype), jnp.zeros((), jnp.int32)
        )

    decision = Decision(
        controls=us,
        path=zero_path(cand.NUM_SEGMENTS),
        family=jnp.asarray(-1, jnp.int32),
        first_arc=jnp.zeros((), dtype),
        reward=reward_lib.reward(bs.mean, bs.cov, params, config.ellipse),
        beliefs=bs,
        num_feasible=feasible[-1],
        status=jnp.where(at_goal, Status.AT_GOAL, Status.MODIFIED).astype(jnp.int32),
        reference=zero_path(rs.NUM_SEGMENTS),
        reference_first_arc=jnp.zeros((), dtype),
        risk=scoring.horizon_risk(b, us, bs, scenario, config.planner_view),
    )
    return decision, next_nominal
