r"""The paper's reward (13), its k-σ / Mahalanobis / radius variants, and a smooth surrogate.

For each of the N predicted beliefs: +1 when the mean is in the goal area, −1 per obstacle
inside the k-σ ellipse inflated (conservatively) by the obstacle and vehicle radii (a wall or
polygon counts once, by its point nearest the mean in the ellipse's own metric); ellipse
``"diag"`` (the paper's) or ``"full"`` (Mahalanobis); :func:`obstacle_margin` and a smooth
surrogate for gradients. Written for ONE candidate (vmap over candidates), jit- and
vmap-safe, never NaN.

The method, with its derivation: ``docs/reward.md``.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jaxnav import geometry

__all__ = [
    "ELLIPSE_VARIANTS",
    "RewardParams",
    "make_reward_params",
    "obstacle_margin",
    "reward",
    "smooth_reward",
    "step_rewards",
]

ELLIPSE_VARIANTS = ("diag", "full")


class RewardParams(NamedTuple):
    """Parameters of the reward (13) and its variants. Array leaves only (vmap-able).

    Build with :func:`make_reward_params`, which validates concrete inputs.

    Attributes:
        goal: Goal position ``(x, y)``, world units.
        goal_eps: ε of the goal area ``‖p − goal‖² ≤ ε``, world units² (> 0).
        obstacles: Obstacle points ``(M, 2)``, world units; ``M = 0`` is allowed.
        obstacle_radii: Radius of each obstacle ``(M,)``, world units (≥ 0).
        vehicle_radius: Radius of the vehicle, world units (≥ 0).
        k_sigma: Ellipse boundary at ``k_sigma`` standard deviations (paper: 1; > 0).
        segments: Walls ``(S, 4)`` (:class:`jaxnav.scenarios.Scenario`), or None.
        segment_radii: Their half-thickness ``(S,)``, or None.
        polygons: Filled polygons ``(P, V, 2)``, or None.
    """

    goal: Float[Array, "2"]
    goal_eps: Float[Array, ""]
    obstacles: Float[Array, "M 2"]
    obstacle_radii: Float[Array, " M"]
    vehicle_radius: Float[Array, ""]
    k_sigma: Float[Array, ""]
    segments: Float[Array, "S 4"] | None = None
    segment_radii: Float[Array, " S"] | None = None
    polygons: Float[Array, "P V 2"] | None = None


def _as_field(name, value, dtype, shape=None, positive=False, nonnegative=False):
    """Converts one input to a ``dtype`` array, checking shape and (if concrete) values."""
    try:
        concrete = np.asarray(value, dtype=np.float64)
    except jax.errors.TracerArrayConversionError:
        concrete = None
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name}: expected real numbers, got {value!r}") from err
    arr = jnp.asarray(value if concrete is None else concrete, dtype=dtype)
    if shape is not None and arr.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {arr.shape}")
    if concrete is not None:
        if not np.all(np.isfinite(concrete)):
            raise ValueError(f"{name}: must be finite, got {value!r}")
        if positive and not np.all(concrete > 0):
            raise ValueError(f"{name}: must be > 0, got {value!r}")
        if nonnegative and not np.all(concrete >= 0):
            raise ValueError(f"{name}: must be >= 0, got {value!r}")
    return arr


def make_reward_params(
    goal,
    goal_eps,
    obstacles,
    obstacle_radii=None,
    vehicle_radius=0.0,
    k_sigma=1.0,
    *,
    dtype=None,
) -> RewardParams:
    """Validates inputs and builds :class:`RewardParams`.

    Concrete inputs are checked (shapes, finiteness, signs); traced inputs (inside jit) are
    checked for shape only.

    Args:
        goal: Goal position, shape ``(2,)``, world units.
        goal_eps: ε > 0 of the goal area ``‖p − goal‖² ≤ ε``, world units².
        obstacles: Obstacle points, shape ``(M, 2)``, M ≥ 0 (an empty sequence means none).
        obstacle_radii: Radii ≥ 0, shape ``(M,)`` or a scalar for all; ``None``: points.
        vehicle_radius: Vehicle radius ≥ 0, world units.
        k_sigma: Ellipse boundary in standard deviations, > 0 (paper: 1).
        dtype: Float dtype of the leaves; default: JAX's default float. The reward
            functions cast the leaves to the dtype of the beliefs anyway.

    Returns:
        The parameters.

    Raises:
        ValueError: Naming the offending field.

    >>> p = make_reward_params(goal=[10.0, 0.0], goal_eps=0.25, obstacles=[[5.0, 1.0]])
    >>> p.obstacles.shape, p.obstacle_radii.tolist()
    ((1, 2), [0.0])
    >>> make_reward_params([0.0, 0.0], goal_eps=0.0, obstacles=[])
    Traceback (most recent call last):
    ...
    ValueError: goal_eps: must be > 0, got 0.0
    """
    dtype = jax.dtypes.canonicalize_dtype(jnp.float64 if dtype is None else dtype)
    if not jnp.issubdtype(dtype, jnp.floating):
        raise ValueError(f"dtype: expected a float dtype, got {dtype}")
    goal = _as_field("goal", goal, dtype, shape=(2,))
    goal_eps = _as_field("goal_eps", goal_eps, dtype, shape=(), positive=True)
    obstacles = _as_field("obstacles", obstacles, dtype)
    if obstacles.size == 0:
        obstacles = jnp.zeros((0, 2), dtype)
    if obstacles.ndim != 2 or obstacles.shape[1] != 2:
        raise ValueError(f"obstacles: expected shape (M, 2), got {obstacles.shape}")
    m = obstacles.shape[0]
    if obstacle_radii is None:
        obstacle_radii = jnp.zeros((m,), dtype)
    else:
        obstacle_radii = _as_field("obstacle_radii", obstacle_radii, dtype, nonnegative=True)
        if obstacle_radii.ndim == 0:
            obstacle_radii = jnp.broadcast_to(obstacle_radii, (m,))
        if obstacle_radii.shape != (m,):
            raise ValueError(
                f"obstacle_radii: expected shape ({m},) or a scalar, got {obstacle_radii.shape}"
            )
    vehicle_radius = _as_field("vehicle_radius", vehicle_radius, dtype, (), nonnegative=True)
    k_sigma = _as_field("k_sigma", k_sigma, dtype, shape=(), positive=True)
    no_walls = (jnp.zeros((0, 4), dtype), jnp.zeros((0,), dtype), jnp.zeros((0, 3, 2), dtype))
    return RewardParams(
        goal, goal_eps, obstacles, obstacle_radii, vehicle_radius, k_sigma, *no_walls
    )


def _check_inputs(means, covs, ellipse):
    """Trace-time checks of the static ``ellipse`` and of shapes; returns arrays and dtype."""
    if ellipse not in ELLIPSE_VARIANTS:
        raise ValueError(f"ellipse: expected one of {ELLIPSE_VARIANTS}, got {ellipse!r}")
    means = jnp.asarray(means)
    covs = jnp.asarray(covs)
    if means.ndim != 2 or means.shape[1] < 2:
        raise ValueError(f"means: expected shape (N, D) with D >= 2, got {means.shape}")
    n, d = means.shape
    if covs.shape != (n, d, d):
        raise ValueError(f"covs: expected shape {(n, d, d)} to match means, got {covs.shape}")
    dtype = jnp.result_type(means.dtype, covs.dtype, float)
    return means.astype(dtype), covs.astype(dtype), dtype


def _geometry(means, covs, params, ellipse):
    """Squared goal distances ``(N,)``, ε, and squared normalised distances ``q (N, M)``.

    ``q[j, o] = d^T Q^{-1} d`` with the inflated shape matrix ``Q`` of ``docs/reward.md``;
    obstacle ``o`` is hit at step ``j`` iff ``q[j, o] <= 1``.
    """
    means, covs, dtype = _check_inputs(means, covs, ellipse)
    goal = jnp.asarray(params.goal, dtype)
    eps = jnp.asarray(params.goal_eps, dtype)
    obs = jnp.asarray(params.obstacles, dtype)
    rho = jnp.asarray(params.obstacle_radii, dtype) + jnp.asarray(params.vehicle_radius, dtype)
    k = jnp.asarray(params.k_sigma, dtype)
    finfo = jnp.finfo(dtype)
    tiny = jnp.asarray(finfo.tiny, dtype)
    # Floors (active only for degenerate, non-PD covariances): for quantities of the scale
    # of a variance, and of a length; their squares (in gradients) do not underflow.
    floor = jnp.sqrt(tiny)
    floor_len = 2.0 * jnp.sqrt(floor)

    x, y = means[:, 0], means[:, 1]
    gx, gy = x - goal[0], y - goal[1]
    goal_d2 = gx * gx + gy * gy

    # Per step (N,): k^2 S, its ratio to the RMS semi-axis r, and r itself.
    pxx, pyy = covs[:, 0, 0], covs[:, 1, 1]
    pxy = 0.5 * (covs[:, 0, 1] + covs[:, 1, 0])
    k2 = k * k
    k11, k22 = jnp.maximum(k2 * pxx, floor), jnp.maximum(k2 * pyy, floor)
    r = jnp.maximum(k * jnp.sqrt(jnp.maximum(0.5 * (pxx + pyy), tiny)), floor_len)
    g11, g22 = k11 / r, k22 / r

    # Per (step, obstacle) pair (N, M). Q = (1 + rho/r)(k^2 S + r rho I), expanded so that
    # rho = 0 gives exactly k^2 S and r -> 0 (zero covariance) gives rho^2 I.
    col = lambda v: v[:, None]  # noqa: E731
    k12 = k2 * pxy
    g12 = k12 / r
    # det Q = (r + rho)^2 (det(k^2 S)/r^2 + rho (2 r + rho)): non-negative terms only.
    # Divide in two stages by quantities of the scale of a variance (no underflow of
    # det^2 in the gradient for tiny covariances).
    h = k2 * k2 * jnp.maximum(pxx * pyy - pxy * pxy, 0.0) / r / r

    def shape(rho):
        """Entries (q11, q12, q22) of Q per pair, for radii ``rho`` (1, K)."""
        c = rho * (col(r) + rho)
        q11 = col(k11) + col(g11) * rho + c
        q22 = col(k22) + col(g22) * rho + c
        return q11, (col(k12) + col(g12) * rho if ellipse == "full" else 0.0), q22

    def quadratic(dx, dy, rho, q11, q12, q22):
        """``dᵀ Q⁻¹ d`` per pair."""
        if ellipse == "diag":
            return dx * dx / q11 + dy * dy / q22
        rr = col(r) + rho
        det_rest = jnp.maximum(col(h) + rho * (2.0 * col(r) + rho), floor)
        num = q22 * dx * dx - 2.0 * q12 * dx * dy + q11 * dy * dy
        return jnp.maximum(num, 0.0) / (rr * rr) / det_rest

    def nearest(rho, segments):
        """q of each wall: its point that minimises ``dᵀ Q⁻¹ d`` (metric adj Q ∝ Q⁻¹)."""
        q11, q12, q22 = shape(rho)
        dx, dy = geometry.segment_offsets(col(x), col(y), segments, (q22, -q12, q11))
        return quadratic(dx, dy, rho, q11, q12, q22)

    rho = rho[None, :]
    qs = [quadratic(obs[None, :, 0] - col(x), obs[None, :, 1] - col(y), rho, *shape(rho))]
    vehicle = jnp.asarray(params.vehicle_radius, dtype)
    if params.segments is not None and params.segments.shape[0]:
        seg_rho = jnp.asarray(params.segment_radii, dtype)[None, :] + vehicle
        qs.append(nearest(seg_rho, jnp.asarray(params.segments, dtype)))
    if params.polygons is not None and params.polygons.shape[0]:
        polygons = jnp.asarray(params.polygons, dtype)
        p, v = polygons.shape[:2]
        edges = geometry.polygon_edges(polygons).reshape(p * v, 4)
        q_edges = nearest(jnp.broadcast_to(vehicle, (1, p * v)), edges).reshape(-1, p, v)
        inside = geometry.inside_polygons(x, y, polygons)
        qs.append(jnp.where(inside, 0.0, jnp.min(q_edges, axis=-1)))
    q = qs[0] if len(qs) == 1 else jnp.concatenate(qs, axis=1)
    return goal_d2, eps, q


def step_rewards(
    means: Float[Array, "N D"],
    covs: Float[Array, "N D D"],
    params: RewardParams,
    ellipse: str = "diag",
) -> Float[Array, " N"]:
    r"""Per-step reward of eq. (13): +1 in the goal area, −1 per obstacle inside the ellipse.

    .. math::

        R_j = [\lVert \hat p_j - p_{goal}\rVert^2 \le \varepsilon]
              - \textstyle\sum_o [\, d_{jo}^\top Q_{jo}^{-1} d_{jo} \le 1 \,]

    (see ``docs/reward.md`` for :math:`Q`; with ``k_sigma = 1``, zero radii and
    ``ellipse="diag"`` this is the paper's test
    :math:`d_x^2/\sigma_{xx}^2 + d_y^2/\sigma_{yy}^2 \le 1`).

    Args:
        means: Predicted means ``(N, D)``; columns 0, 1 are the position, world units.
        covs: Predicted covariances ``(N, D, D)``, symmetric positive definite.
        params: The reward parameters.
        ellipse: ``"diag"`` (paper) or ``"full"`` (Mahalanobis with the full 2×2 block).

    Returns:
        ``(N,)`` integer-valued rewards in the float dtype of ``means``/``covs``.

    Raises:
        ValueError: Unknown ``ellipse`` or inconsistent shapes (at trace time).

    >>> import jax.numpy as jnp
    >>> p = make_reward_params(goal=[10.0, 0.0], goal_eps=1.0, obstacles=[[5.0, 0.5]])
    >>> means = jnp.array([[4.0, 0.0, 0.0], [5.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    >>> covs = jnp.broadcast_to(jnp.eye(3), (3, 3, 3))
    >>> step_rewards(means, covs, p).tolist()
    [0.0, -1.0, 1.0]
    """
    goal_d2, eps, q = _geometry(means, covs, params, ellipse)
    dtype = goal_d2.dtype
    hits = jnp.sum((q <= 1.0).astype(dtype), axis=-1)
    return (goal_d2 <= eps).astype(dtype) - hits


def reward(
    means: Float[Array, "N D"],
    covs: Float[Array, "N D D"],
    params: RewardParams,
    ellipse: str = "diag",
) -> Float[Array, ""]:
    """Reward (13) of one predicted sequence: the sum of :func:`step_rewards` over steps.

    A sequence is rejected by the planner while this is < 0.

    Args:
        means: Predicted means ``(N, D)``, world units.
        covs: Predicted covariances ``(N, D, D)``.
        params: The reward parameters.
        ellipse: ``"diag"`` (paper) or ``"full"``.

    Returns:
        Integer-valued scalar in the float dtype of the input.

    >>> import jax.numpy as jnp
    >>> p = make_reward_params(goal=[0.0, 0.0], goal_eps=1.0, obstacles=[[0.5, 0.0]])
    >>> means, covs = jnp.zeros((1, 3)), jnp.eye(3)[None]
    >>> float(reward(means, covs, p))  # in the goal area next to an obstacle: neutral
    0.0
    """
    return jnp.sum(step_rewards(means, covs, params, ellipse))


def obstacle_margin(
    means: Float[Array, "N D"],
    covs: Float[Array, "N D D"],
    params: RewardParams,
    ellipse: str = "diag",
) -> Float[Array, ""]:
    r"""Smallest normalised obstacle distance over steps and obstacles (clearance metric).

    .. math::

        s = \min_{j, o} \sqrt{d_{jo}^\top Q_{jo}^{-1} d_{jo}},

    the factor by which the (radius-inflated) k-σ ellipse must be scaled about the mean to
    reach the nearest obstacle; dimensionless, ``s <= 1`` iff :func:`step_rewards` counts a
    hit (exactly: at the one-ulp boundary the value is nudged to agree). With ``ρ = 0`` it is
    the Mahalanobis distance divided by ``k_sigma``.

    Args:
        means: Predicted means ``(N, D)``, world units.
        covs: Predicted covariances ``(N, D, D)``.
        params: The reward parameters.
        ellipse: ``"diag"`` (paper) or ``"full"``.

    Returns:
        Scalar in the dtype of the input; ``jnp.finfo(dtype).max`` when there are no
        obstacles (finite, never inf). Differentiable; its gradient is 0 where the mean is
        exactly on an obstacle point.

    >>> import jax.numpy as jnp
    >>> p = make_reward_params(goal=[9.0, 9.0], goal_eps=1.0, obstacles=[[3.0, 0.0]])
    >>> means, covs = jnp.zeros((1, 3)), 4.0 * jnp.eye(3)[None]  # sigma = 2
    >>> float(obstacle_margin(means, covs, p))
    1.5
    """
    _, _, q = _geometry(means, covs, params, ellipse)
    dtype = q.dtype
    big = jnp.asarray(jnp.finfo(dtype).max, dtype)
    if q.size == 0:
        return big
    q_min = jnp.min(q)
    positive = q_min > 0.0
    s = jnp.where(positive, jnp.sqrt(jnp.where(positive, q_min, 1.0)), 0.0)
    # sqrt(1 + ulp) rounds to 1: keep "s <= 1 iff q <= 1" exact.
    s = jnp.where(q_min > 1.0, jnp.maximum(s, 1.0 + jnp.finfo(dtype).eps), s)
    return jnp.minimum(s, big)


def smooth_reward(
    means: Float[Array, "N D"],
    covs: Float[Array, "N D D"],
    params: RewardParams,
    temperature: Float[Array, ""] | float,
    ellipse: str = "diag",
) -> Float[Array, ""]:
    r"""Differentiable surrogate of :func:`reward`, for gradient refinement.

    Each indicator of (13) is replaced by a logistic sigmoid of its dimensionless boundary
    function (positive inside, 0 on the boundary):

    .. math::

        \tilde R = \sum_j \Big( \mathrm{sigmoid}\big((1 - \lVert \hat p_j - p_{goal}\rVert^2
        / \varepsilon)/\tau\big) - \sum_o \mathrm{sigmoid}\big((1 - q_{jo})/\tau\big)\Big),

    with :math:`q_{jo} = d^\top Q^{-1} d` as in :func:`step_rewards`. As :math:`\tau \to 0`
    it converges to :func:`reward` wherever no step or obstacle is exactly on a boundary
    (error ≲ (number of terms)·exp(−|distance to boundary|/τ)); on a boundary a term is ½.
    Both boundary functions are polynomial in the mean (no square roots), so gradients are
    finite everywhere, also with the mean exactly on an obstacle point or on the goal.

    Args:
        means: Predicted means ``(N, D)``, world units.
        covs: Predicted covariances ``(N, D, D)``.
        params: The reward parameters.
        temperature: τ > 0, dimensionless (fractions of the boundary level; e.g. 0.1).
            May be traced; values ≤ 0 act as the smallest positive float (a step function).
        ellipse: ``"diag"`` (paper) or ``"full"``.

    Returns:
        Scalar in the dtype of the input.

    >>> import jax.numpy as jnp
    >>> p = make_reward_params(goal=[10.0, 0.0], goal_eps=1.0, obstacles=[[5.0, 0.5]])
    >>> means = jnp.array([[4.0, 0.0, 0.0], [5.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    >>> covs = jnp.broadcast_to(jnp.eye(3), (3, 3, 3))
    >>> round(float(smooth_reward(means, covs, p, temperature=0.01)), 6)
    0.0
    """
    goal_d2, eps, q = _geometry(means, covs, params, ellipse)
    dtype = q.dtype
    tau = jnp.maximum(jnp.asarray(temperature, dtype), jnp.finfo(dtype).tiny)
    goal_term = jax.nn.sigmoid((1.0 - goal_d2 / eps) / tau)
    obstacle_term = jax.nn.sigmoid((1.0 - q) / tau)
    return jnp.sum(goal_term) - jnp.sum(obstacle_term)
