r"""Collision probability of a candidate over its whole swept path: an upper bound.

The paper's reward (13) looks at N step ends and a 1-σ ellipse. :func:`collision_bound`
instead bounds the probability that the vehicle disk touches any obstacle disk at ANY time
of the horizon, between step ends included, for the Gaussian belief the EKF predicts:

1. **Windows.** Each step is cut into ``K = substeps`` windows of ``Δ = dt / K``. At the
   midpoint of window k the belief is the exact prediction of the step truncated there
   (:func:`jaxnav.belief.predict_within`: drive up to that time, then brake). Within the window
   the vehicle moves at most ``v̄ Δ / 2`` from that midpoint pose, with ``v̄`` the largest
   commanded speed plus three standard deviations of the speed error; so a touch anywhere
   in the window implies a touch at the midpoint by a disk inflated by ``v̄ Δ / 2``
   (the 3-σ speed tail, < 0.3 % of steps, is the one approximation). A window in which the
   vehicle is braked throughout adds nothing new (the pose is that of the window before)
   and is skipped, so standing still costs the risk of the current pose once.
2. **One Gaussian against one disk** (:func:`disk_bound`). With ``d`` the offset of the
   obstacle from the mean, ``S`` the 2×2 position covariance and ``ρ`` the summed radii,
   ``t = (dᵀS⁻¹d − ρ‖S⁻¹d‖) / √(dᵀS⁻¹d)`` is the Mahalanobis distance from the mean to the
   half-plane through the disk's near side, normal to ``S⁻¹d``, which contains the disk.
   Hence ``P ≤ Φ(−t) ≤ e^{−t²/2} min(½, 1/(t√(2π)))`` (half-plane, tight for big disks), and
   ``P ≤ πρ² · max density ≤ ρ²/(2√det S) · e^{−t²/2}`` (tight for disks small against σ,
   the point walls of the paper's maps). The smaller of the two is used: one exponential.
3. **Union** over windows and obstacles (Boole), clipped to 1. Disks of a point wall barely
   overlap, so the sum over obstacles is nearly exact; the sum over windows counts the
   same near pass in neighbouring windows, which is where the bound is loose (a few times,
   measured against Monte Carlo in ``tests/test_risk.py`` and ``experiments/calibration.py``).

Written for ONE candidate (vmap over candidates); jit- and vmap-safe, keeps the dtype of
the belief, never NaN (a zero covariance acts as a point: the bound is then 0 or 1).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from jaxnav import belief as belief_lib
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
    """``(syy, sxy, sxx, √det, det)``: the adjugate entries of S and its determinant."""
    det = jnp.maximum(sxx * syy - sxy * sxy, 0.0)
    return syy, sxy, sxx, jnp.sqrt(det), det


def _pair_bound(dx, dy, ayy, axy, axx, sqrt_det, det, rho):
    """The bound of :func:`disk_bound` from offsets and the adjugate of S (broadcasting).

    With ``a = adj(S) d = det(S) S⁻¹ d`` every quantity is scaled by det(S), so nothing
    overflows for tiny covariances: ``t = (dᵀa − ρ‖a‖) / (√det · √(dᵀa))``.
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
    density = rho * rho / (2.0 * jnp.where(sqrt_det > tiny, sqrt_det, tiny))
    # a point mass (det = 0) outside the disk has t = +inf: exp gives exactly 0
    return jnp.exp(-0.5 * t * t) * jnp.minimum(jnp.minimum(half_plane, density), 1.0)


def window_beliefs(
    us: Float[Array, "N P 3"],
    starts: Belief,
    dt,
    Q: Float[Array, "2 2"],
    model: str = "arc",
    noise: str = "additive",
    substeps: int = SUBSTEPS,
) -> tuple[Belief, Float[Array, " NK"], Float[Array, " NK"]]:
    """Beliefs at the window midpoints, each window's motion, and its commanded speed.

    Args:
        us: the candidate's pieces per step.
        starts: the beliefs at the start of each step, ``(N,)`` batched.
        dt, Q, model, noise: as for :func:`jaxnav.belief.predict`.
        substeps: K, windows per step (static).

    Returns:
        ``(beliefs (N K,), moving (N K,) 0/1, speed (N K,))`` in step-major order, where
        ``moving`` says some piece with a non-zero twist overlaps the window and ``speed``
        is the largest commanded |v| over the window's pieces.
    """
    k = substeps
    dtype = us.dtype
    mids = (jnp.arange(k, dtype=dtype) + 0.5) / k
    lows, highs = jnp.arange(k, dtype=dtype) / k, jnp.arange(1, k + 1, dtype=dtype) / k

    def one_step(start: Belief, pieces):
        fracs = pieces[:, 2]
        before = jnp.cumsum(fracs) - fracs
        overlap = (
            (before[None, :] < highs[:, None])
            & (before[None, :] + fracs[None, :] > lows[:, None])
            & (fracs[None, :] > 0)
        )  # (K, P)
        twist = (pieces[:, 0] != 0) | (pieces[:, 1] != 0)
        moving = jnp.any(overlap & twist[None, :], axis=1).astype(dtype)
        speed = jnp.max(jnp.where(overlap, jnp.abs(pieces[None, :, 0]), 0.0), axis=1)

        within = belief_lib.predict_within(start, pieces, mids, dt, Q, model, noise)
        return within, moving, speed

    bs, moving, speed = jax.vmap(one_step)(starts, us)
    flat = jax.tree.map(lambda a: a.reshape(-1, *a.shape[2:]), bs)
    return flat, moving.reshape(-1), speed.reshape(-1)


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
            (by ``v̄ dt / 2K``) but count a near pass more often.
        beliefs: the N predicted step-end beliefs of ``us`` if already computed
            (:func:`jaxnav.belief.rollout`), else they are computed here.

    Returns:
        A probability in [0, 1] (the dtype of ``b.mean``); 0 without obstacles.

    >>> import jax.numpy as jnp, jaxnav
    >>> s = jaxnav.scenarios.load("paper-fig4a")
    >>> d = jaxnav.plan(s.belief, s, jaxnav.PlannerConfig(num_durations=64))
    >>> 0.0 <= float(collision_bound(s.belief, d.controls, 1.0, s)) <= 1.0
    True
    """
    dtype = jnp.asarray(b.mean).dtype
    us = jnp.asarray(us, dtype)
    if scenario.obstacles.shape[0] == 0:
        return jnp.zeros((), dtype)
    Q = jnp.asarray(scenario.Q, dtype)
    if beliefs is None:
        beliefs = belief_lib.rollout(b, us, dt, Q, model, scenario.noise_model)
    starts = jax.tree.map(lambda s0, s: jnp.concatenate([s0[None], s[:-1]]), b, beliefs)
    bs, moving, speed = window_beliefs(us, starts, dt, Q, model, scenario.noise_model, substeps)
    gain_v = speed if scenario.noise_model == "proportional" else 1.0
    v_bar = speed + _SPEED_SIGMAS * jnp.sqrt(Q[0, 0]) * gain_v
    inflation = moving * v_bar * (jnp.asarray(dt, dtype) / (2 * substeps))  # (NK,)
    # the first window always counts (the current pose); a braked window adds nothing new
    counts = moving.at[0].set(1.0)
    cov = bs.cov
    parts = _inverse_parts(cov[:, 0, 0], 0.5 * (cov[:, 0, 1] + cov[:, 1, 0]), cov[:, 1, 1])
    obs = jnp.asarray(scenario.obstacles, dtype)
    rho = (
        jnp.asarray(scenario.obstacle_radii, dtype)[None, :]
        + jnp.asarray(scenario.vehicle_radius, dtype)
        + inflation[:, None]
    )
    dx = obs[None, :, 0] - bs.mean[:, 0:1]
    dy = obs[None, :, 1] - bs.mean[:, 1:2]
    pair = _pair_bound(dx, dy, *(p[:, None] for p in parts), rho)  # (NK, M)
    return jnp.minimum(jnp.sum(counts[:, None] * pair), 1.0)
