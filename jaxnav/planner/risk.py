r"""Collision probability of a candidate over its whole swept path: an upper bound.

:func:`collision_bound` bounds the probability that the vehicle disk touches an obstacle
(a disk, a wall or a polygon) at any time of the horizon: the predicted belief at window
midpoints inside each step, a Gaussian-against-obstacle bound per window and obstacle (the
smaller of a half-plane and a density bound), and a union bound. Written for ONE
candidate; jit- and vmap-safe, never NaN.

The method, with its derivation: ``docs/risk.md``.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from jaxnav import belief as belief_lib
from jaxnav import dynamics, geometry
from jaxnav.belief import Belief

__all__ = ["SUBSTEPS", "collision_bound", "disk_bound", "window_beliefs"]

SUBSTEPS = 4
"""Default windows per step (:func:`collision_bound`)."""

_SPEED_SIGMAS = 3.0  # speed-error tail covered by the window inflation


def disk_bound(
    mean: Float[Array, 2],
    cov: Float[Array, "2 2"],
    centre: Float[Array, 2],
    radius: Float[Array, ""],
) -> Float[Array, ""]:
    r"""Upper bound on ``P(‖p − centre‖ ≤ radius)`` for ``p ~ N(mean, cov)`` (module doc, 2).

    >>> import jax.numpy as jnp
    >>> b = disk_bound(jnp.zeros(2), jnp.eye(2), jnp.array([3.0, 0.0]), jnp.asarray(1.0))
    >>> 0.0228 < float(b) < 0.06  # Monte Carlo: 0.0205
    True
    """
    dtype = jnp.result_type(mean, cov, float)
    mean, cov = jnp.asarray(mean, dtype), jnp.asarray(cov, dtype)
    dx, dy = jnp.asarray(centre, dtype)[0] - mean[0], jnp.asarray(centre, dtype)[1] - mean[1]
    rho = jnp.asarray(radius, dtype)
    sxx, syy, sxy = cov[0, 0], cov[1, 1], 0.5 * (cov[0, 1] + cov[1, 0])
    return _pair_bound(dx, dy, *_inverse_parts(sxx, sxy, syy), rho)


def _inverse_parts(sxx, sxy, syy):
    """``(syy, sxy, sxx, √det, det)``: the adjugate entries of S and its determinant.

    ``S + eps² I`` in place of S (eps the dtype's, in world units²): a zero covariance then
    acts as the point mass it is (bound 0 outside the disk, 1 inside) instead of 0/0.
    """
    floor = jnp.finfo(jnp.result_type(sxx, float)).eps ** 2
    sxx, syy = sxx + floor, syy + floor
    det = jnp.maximum(sxx * syy - sxy * sxy, 0.0)
    return syy, sxy, sxx, jnp.sqrt(det), det


def _pair_bound(dx, dy, ayy, axy, axx, sqrt_det, det, rho, length=None, density=True):
    """The bound of :func:`disk_bound` from offsets and the adjugate of S (broadcasting).

    With ``a = adj(S) d = det(S) S⁻¹ d`` every quantity is scaled by det(S), so nothing
    overflows for tiny covariances: ``t = (dᵀa − ρ‖a‖) / (√det · √(dᵀa))``.

    For a wall of ``length`` (a capsule of half-thickness ρ), ``d`` must point to its
    Mahalanobis-closest point: its half-plane then holds the whole capsule, whose area
    ``πρ² + 2ρ·length`` enters the density bound. ``density=False`` keeps the half-plane
    bound alone (polygon edges, whose union must cover the polygon's inside).
    """
    dtype = jnp.result_type(dx, float)
    tiny = jnp.finfo(dtype).tiny
    ax = ayy * dx - axy * dy
    ay = axx * dy - axy * dx
    m2 = jnp.maximum(dx * ax + dy * ay, 0.0)  # det · (Mahalanobis distance)²
    num = m2 - rho * jnp.sqrt(ax * ax + ay * ay)
    den = sqrt_det * jnp.sqrt(m2)
    inside = num <= 0  # the mean's half-plane reaches the disk: no exponential decay
    t = jnp.where(inside, 0.0, num / jnp.where(den > tiny, den, tiny))
    half_plane = jnp.where(inside, 1.0, jnp.minimum(0.5, 1.0 / (jnp.sqrt(2 * math.pi) * t)))
    if density:
        area = rho * rho if length is None else rho * (rho + (2 / math.pi) * length)
        half_plane = jnp.minimum(
            half_plane, area / (2.0 * jnp.where(sqrt_det > tiny, sqrt_det, tiny))
        )
    # a point mass (det = 0) outside the disk has t = +inf: exp gives exactly 0
    return jnp.exp(-0.5 * t * t) * jnp.minimum(half_plane, 1.0)


def window_beliefs(
    us: Float[Array, "N P 3"],
    starts: Belief,
    dt,
    Q: Float[Array, "2 2"],
    model: str = "arc",
    noise: str = "additive",
    substeps: int = SUBSTEPS,
) -> tuple[Belief, Float[Array, " NK"]]:
    """Beliefs at the window midpoints and how far the vehicle can get from them.

    Args:
        us: the candidate's pieces per step.
        starts: the beliefs at the start of each step, ``(N,)`` batched.
        dt, Q, model, noise: as for :func:`jaxnav.belief.predict`.
        substeps: K, windows per step (static).

    Returns:
        ``(beliefs (N K,), reach (N K,))`` in step-major order: ``reach`` bounds the
        distance driven between the midpoint and either end of its window, with each
        piece's speed bounded by its commanded |v| plus three standard deviations of its
        speed error (a braked piece: 0), so 0 for a window braked throughout.
    """
    k = substeps
    dtype = us.dtype
    dt = jnp.asarray(dt, dtype)
    edges = jnp.arange(2 * k + 1, dtype=dtype) / (2 * k)  # window ends and midpoints
    mids = edges[1::2]
    sd_v = jnp.sqrt(jnp.asarray(Q, dtype)[0, 0])

    def one_step(start: Belief, pieces):
        fracs = pieces[:, 2]
        before = jnp.cumsum(fracs) - fracs
        gains = dynamics.noise_gains(pieces, noise)
        speed = jnp.abs(pieces[:, 0]) + _SPEED_SIGMAS * sd_v * gains[:, 0]  # (P,)
        # time each piece spends in each half-window, (2K, P)
        lo, hi = edges[:-1, None], edges[1:, None]
        inside = jnp.clip(
            jnp.minimum(hi, (before + fracs)[None, :]) - jnp.maximum(lo, before[None, :]), 0.0
        )
        halves = (inside @ speed).reshape(k, 2)
        reach = dt * jnp.max(halves, axis=1)
        within = belief_lib.predict_within(start, pieces, mids, dt, Q, model, noise)
        return within, reach

    bs, reach = jax.vmap(one_step)(starts, us)
    flat = jax.tree.map(lambda a: a.reshape(-1, *a.shape[2:]), bs)
    return flat, reach.reshape(-1)


def _check_shapes(b: Belief, us, substeps) -> None:
    """Shapes and the static ``substeps``, known while tracing: a ValueError naming them."""
    if not isinstance(b, Belief):
        raise ValueError(f"b: expected a Belief(mean, cov), got {type(b).__name__}")
    if jnp.shape(b.mean) != (3,) or jnp.shape(b.cov) != (3, 3):
        raise ValueError(
            f"b: expected mean (3,) and cov (3, 3) (vmap for batches), got "
            f"{jnp.shape(b.mean)} and {jnp.shape(b.cov)}"
        )
    shape = jnp.shape(us)
    if len(shape) != 3 or shape[0] < 1 or shape[1] < 1 or shape[2] != 3:
        raise ValueError(f"us: expected pieces (N, P, 3) = (v, ω, fraction), got {shape}")
    if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
        raise ValueError(f"substeps: expected an int >= 1, got {substeps!r}")


def collision_bound(
    b: Belief,
    us: Float[Array, "N P 3"],
    dt,
    scenario,
    model: str = "arc",
    substeps: int = SUBSTEPS,
    beliefs: Belief | None = None,
) -> Float[Array, ""]:
    r"""Upper bound on the probability of touching an obstacle at any time of the horizon.

    Args:
        b: the belief at the start of the horizon.
        us: the candidate's controls ``(N, P, 3)`` (pieces per step, as ``plan`` returns).
        dt: seconds per step.
        scenario: the world (obstacles, radii, vehicle radius, ``Q`` and its noise model).
        model: the prediction's motion model, ``"arc"`` or ``"euler"`` (static).
        substeps: K, windows per step (static); finer windows inflate the disks less
            (by at most ``v̄ dt / 2K``) but count a near pass more often.
        beliefs: the N predicted step-end beliefs of ``us`` if already computed
            (:func:`jaxnav.belief.rollout`), else they are computed here.

    Returns:
        A probability in [0, 1] (the dtype of ``b.mean``); 0 without obstacles.

    Raises:
        ValueError: ``b`` is no single Belief, ``us`` is not (N, P, 3), or ``substeps`` is
            not an int >= 1 (checked while tracing, so also under jit).

    >>> import jax.numpy as jnp, jaxnav
    >>> s = jaxnav.scenarios.load("paper-fig4a")
    >>> d = jaxnav.plan(s.belief, s, jaxnav.PlannerConfig(num_durations=64))
    >>> 0.0 <= float(collision_bound(s.belief, d.controls, 1.0, s)) <= 1.0
    True
    """
    _check_shapes(b, us, substeps)
    dtype = jnp.asarray(b.mean).dtype
    us = jnp.asarray(us, dtype)
    movers = scenario.movers.shape[0]
    if scenario.obstacles.shape[0] == 0 and not scenario.has_walls and not movers:
        return jnp.zeros((), dtype)
    Q = jnp.asarray(scenario.Q, dtype)
    if beliefs is None:
        beliefs = belief_lib.rollout(b, us, dt, Q, model, scenario.noise_model)
    starts = jax.tree.map(lambda s0, s: jnp.concatenate([s0[None], s[:-1]]), b, beliefs)
    bs, reach = window_beliefs(us, starts, dt, Q, model, scenario.noise_model, substeps)
    # the first window always counts (the current pose); a braked window adds nothing new
    counts = (reach > 0).astype(dtype).at[0].set(1.0)
    inflation = reach
    cov = bs.cov
    parts = _inverse_parts(cov[:, 0, 0], 0.5 * (cov[:, 0, 1] + cov[:, 1, 0]), cov[:, 1, 1])
    parts = tuple(p[:, None] for p in parts)
    vehicle = jnp.asarray(scenario.vehicle_radius, dtype)
    x, y = bs.mean[:, 0:1], bs.mean[:, 1:2]
    pairs = []  # (NK, ·) per kind of obstacle
    if scenario.obstacles.shape[0]:
        obs = jnp.asarray(scenario.obstacles, dtype)
        rho = jnp.asarray(scenario.obstacle_radii, dtype)[None, :] + vehicle + inflation[:, None]
        pairs.append(_pair_bound(obs[None, :, 0] - x, obs[None, :, 1] - y, *parts, rho))
    metric = (parts[0], -parts[1], parts[2])  # adj(S), ∝ S⁻¹: Mahalanobis-closest points
    if scenario.segments.shape[0]:
        segs = jnp.asarray(scenario.segments, dtype)
        dx, dy = geometry.segment_offsets(x, y, segs, metric)
        rho = jnp.asarray(scenario.segment_radii, dtype)[None, :] + vehicle + inflation[:, None]
        length = jnp.hypot(segs[:, 2] - segs[:, 0], segs[:, 3] - segs[:, 1])[None, :]
        pairs.append(_pair_bound(dx, dy, *parts, rho, length))
    if scenario.polygons.shape[0]:
        polygons = jnp.asarray(scenario.polygons, dtype)
        edges = geometry.polygon_edges(polygons).reshape(-1, 4)
        dx, dy = geometry.segment_offsets(x, y, edges, metric)
        edge_pairs = _pair_bound(dx, dy, *parts, vehicle + inflation[:, None], density=False)
        # the edges' half-planes cover the inside only for a mean outside the polygon
        inside = jnp.any(geometry.inside_polygons(x[:, 0], y[:, 0], polygons), axis=-1)
        pairs.append(jnp.where(inside[:, None], 1.0, edge_pairs))
    total = jnp.zeros((), dtype)
    if pairs:
        pair = pairs[0] if len(pairs) == 1 else jnp.concatenate(pairs, axis=1)
        total = jnp.sum(counts[:, None] * pair)
    if movers:  # every window counts: a mover moves while the vehicle is braked
        n = us.shape[0]
        total = total + jnp.sum(_mover_pairs(bs, reach, n, substeps, dt, scenario))
        # and past the horizon, braked at its end for as long again: a plan must not end
        # where a mover is about to be (no decision after it could then get away)
        end = jax.tree.map(lambda a: jnp.broadcast_to(a[-1], (n * substeps, *a.shape[1:])), beliefs)
        braked = jnp.zeros_like(reach)
        after = n * jnp.asarray(dt, dtype)
        total = total + jnp.sum(_mover_pairs(end, braked, n, substeps, dt, scenario, after))
    return jnp.minimum(total, 1.0)


def _mover_pairs(bs: Belief, reach, n: int, k: int, dt, scenario, after=0.0):
    """The bound per (window, mover): the relative position's Gaussian (vehicle and mover
    independent, covariances summed) against the summed radii, inflated by how far either
    can move within the window (the mover: its speed plus three standard deviations); the
    windows of the horizon, ``after`` seconds later. (NK, K)."""
    dtype = bs.mean.dtype
    dt = jnp.asarray(dt, dtype)
    times = after + dt * (
        jnp.arange(n, dtype=dtype)[:, None]
        + ((2 * jnp.arange(k, dtype=dtype) + 1) / (2 * k))[None, :]
    )
    states = jnp.asarray(scenario.movers, dtype)
    covs = jnp.asarray(scenario.mover_covs, dtype)
    means, mcovs = jax.vmap(jax.vmap(belief_lib.predict_mover, (0, 0, None)), (None, None, 0))(
        states, covs, times.reshape(-1)
    )  # (NK, K, 4), (NK, K, 4, 4)
    speed = jnp.linalg.norm(states[:, 2:], axis=-1) + _SPEED_SIGMAS * jnp.sqrt(
        covs[:, 2, 2] + covs[:, 3, 3]
    )
    rho = (
        jnp.asarray(scenario.mover_radii, dtype)[None, :]
        + jnp.asarray(scenario.vehicle_radius, dtype)
        + reach[:, None]
        + (0.5 * dt / k) * speed[None, :]
    )
    cov = bs.cov[:, None, :2, :2] + mcovs[..., :2, :2]
    parts = _inverse_parts(cov[..., 0, 0], 0.5 * (cov[..., 0, 1] + cov[..., 1, 0]), cov[..., 1, 1])
    dx = means[..., 0] - bs.mean[:, 0:1]
    dy = means[..., 1] - bs.mean[:, 1:2]
    return _pair_bound(dx, dy, *parts, rho)
